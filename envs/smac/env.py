"""SMAC's interface (actions, masks, observations, state, reward, termination) over the
pure-JAX simulation. Sizes, layouts and the reward follow oxwhirl/smac's ``starcraft2.py``
with its default options (SMAC_REFERENCE §2).

Actions (``6 + n_enemies`` for every agent): 0 no-op, 1 stop, 2-5 move N/S/E/W by 2,
``6 + j`` attack enemy ``j`` (medivacs: heal ally ``j``). Unavailable actions inside jit (the
one rule): a dead unit's action is a no-op and a live unit's unavailable action is *stop*;
``last_actions`` (in the global state) record the action as executed. An available attack
on a unit the attacker's weapon cannot hit (a marauder on a medivac) is accepted, as in SMAC,
and the unit stands still, as SC2 rejects that order.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Discrete, Env, others_index
from envs.smac import simulation as S
from envs.smac import units as U
from envs.smac import world as W
from envs.smac.maps import MAP_SIZE, MAPS, formation, sort_allies

Array = jax.Array

N_NO_ATTACK = 6
SIGHT_RANGE = 9.0
SHOOT_RANGE = 6.0
MOVE_AMOUNT = 2.0
# North, south, east, west.
DIRECTIONS = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]], np.float32)
REWARD_DEATH, REWARD_WIN, REWARD_SCALE_RATE = 10.0, 200.0, 20.0


def distances(a: Array, b: Array) -> Array:
    """``[A, B]`` centre distances between ``a [A, 2]`` and ``b [B, 2]`` (x, y kept apart)."""
    dx = b[None, :, 0] - a[:, None, 0]
    dy = b[None, :, 1] - a[:, None, 1]
    return jnp.sqrt(dx * dx + dy * dy)


@struct.dataclass
class SMACState:
    """``world``: every unit (allies then enemies); ``last_actions [N]`` (-1 after reset);
    ``time``: steps taken."""

    world: W.World
    last_actions: Array
    time: Array


class SMAC(Env):
    """One SMAC map, re-simulated (see :mod:`envs.smac`). ``spawn_noise``: uniform jitter
    (in map units) added to every start position; SMAC's own starts are fixed (0)."""

    def __init__(self, map_name: str, spawn_noise: float = 0.0):
        if map_name not in MAPS:
            raise ValueError(f"unknown SMAC map {map_name!r}; known maps: {', '.join(MAPS)}")
        if spawn_noise < 0:
            raise ValueError(f"spawn_noise must be >= 0, got {spawn_noise}")
        self.spec = spec = MAPS[map_name]
        self.sim = W.make_sim(spec)
        self.spawn_noise = float(spawn_noise)
        self.num_agents = spec.n_agents
        self.n_enemies = spec.n_enemies
        self.max_steps = spec.episode_limit
        ro = self.sim.roster
        self.sh_a, self.sh_e = int(spec.ally_shields), int(spec.enemy_shields)
        bits = spec.unit_type_bits
        self.unit_type_bits = bits
        onehot = np.zeros((ro.n_units, bits), np.float32)
        for i, name in enumerate(ro.type_names):
            if bits:
                onehot[i, spec.type_order.index(name)] = 1.0
        self.type_onehot = onehot
        self.max_reward = float(
            REWARD_DEATH * spec.n_enemies
            + REWARD_WIN
            + np.sum((ro.health + ro.shield)[~ro.is_ally])
        )
        ally = formation(spec.allies, spec.ally_point, mirror=False)
        self.start_pos = np.concatenate(
            [ally[sort_allies(spec.allies, ally)], formation(spec.enemies, spec.enemy_point, True)]
        )
        point = spec.attack_point if spec.attack_point is not None else spec.ally_point
        self.start_dest = np.where(ro.is_ally[:, None], self.start_pos, np.asarray(point))
        n = self.num_agents
        self.others = others_index(n)

    # ----- sizes and spaces --------------------------------------------------------------
    @property
    def n_actions_total(self) -> int:
        return N_NO_ATTACK + self.n_enemies

    @property
    def enemy_feat_dim(self) -> int:
        return 5 + self.sh_e + self.unit_type_bits

    @property
    def ally_feat_dim(self) -> int:
        return 5 + self.sh_a + self.unit_type_bits

    @property
    def own_feat_dim(self) -> int:
        return 1 + self.sh_a + self.unit_type_bits

    @property
    def obs_size(self) -> int:
        return (
            4
            + self.n_enemies * self.enemy_feat_dim
            + (self.num_agents - 1) * self.ally_feat_dim
            + self.own_feat_dim
        )

    @property
    def state_dim(self) -> int:
        n, e, b = self.num_agents, self.n_enemies, self.unit_type_bits
        return n * (4 + self.sh_a + b) + e * (3 + self.sh_e + b) + n * self.n_actions_total

    @property
    def agent_observation_spaces(self) -> tuple[Box, ...]:
        return tuple(Box(-1.0, 1.0, (self.obs_size,)) for _ in range(self.num_agents))

    @property
    def agent_action_spaces(self) -> tuple[Discrete, ...]:
        return tuple(Discrete(self.n_actions_total) for _ in range(self.num_agents))

    # ----- reset and step ----------------------------------------------------------------
    def reset_env(self, key: Array) -> tuple[Array, SMACState]:
        ro = self.sim.roster
        n_units = ro.n_units
        pos = jnp.asarray(self.start_pos)
        if self.spawn_noise > 0:
            pos = pos + jax.random.uniform(
                key, pos.shape, minval=-self.spawn_noise, maxval=self.spawn_noise
            )
        world = W.World(
            pos=pos,
            health=jnp.asarray(ro.health),
            shield=jnp.asarray(ro.shield),
            energy=jnp.where(jnp.asarray(ro.healer), U.ENERGY_START, 0.0),
            cooldown=jnp.zeros(n_units),
            since_damage=jnp.full(n_units, 2 * U.SHIELD_REGEN_DELAY),
            order=jnp.where(jnp.asarray(ro.is_ally), W.ORDER_STOP, W.ORDER_ATTACK_MOVE),
            target=jnp.full(n_units, -1, jnp.int32),
            dest=jnp.asarray(self.start_dest, jnp.float32),
            healing=jnp.zeros(n_units, bool),
        )
        state = SMACState(
            world=world,
            last_actions=jnp.full(self.num_agents, -1, jnp.int32),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state), state

    def executed_actions(self, state: SMACState, actions: Array) -> Array:
        """``[N]``: the one rule for unavailable actions (dead: no-op, alive: stop)."""
        avail = self.avail_actions(state)
        ok = jnp.take_along_axis(avail, actions[:, None], axis=1)[:, 0]
        alive = state.world.alive[: self.num_agents]
        return jnp.where(ok, actions, jnp.where(alive, 1, 0)).astype(jnp.int32)

    def orders_from_actions(self, w: W.World, actions: Array) -> W.World:
        """Turn the agents' (executed) actions into this step's unit orders."""
        n = self.num_agents
        healer = jnp.asarray(self.sim.roster.healer[:n])
        move = (actions >= 2) & (actions < N_NO_ATTACK)
        attack = actions >= N_NO_ATTACK
        step = jnp.asarray(DIRECTIONS)[jnp.clip(actions - 2, 0, 3)] * MOVE_AMOUNT
        j = actions - N_NO_ATTACK
        target = jnp.where(attack, jnp.where(healer, j, n + j), -1)
        order = jnp.where(move, W.ORDER_MOVE, jnp.where(attack, W.ORDER_ATTACK, W.ORDER_STOP))
        dest = jnp.where(move[:, None], w.pos[:n] + step, w.pos[:n])
        return w.replace(
            order=w.order.at[:n].set(order),
            target=w.target.at[:n].set(target.astype(jnp.int32)),
            dest=w.dest.at[:n].set(dest),
        )

    def step_env(
        self, key: Array, state: SMACState, actions: Array
    ) -> tuple[Array, SMACState, Array, Array, dict[str, Array]]:
        actions = self.executed_actions(state, actions)
        before = state.world
        world = self.orders_from_actions(before, actions)
        world = S.run_step(self.sim, world, key)
        lost, won, draw = self.outcome(world)
        reward = self.reward(before, world, won)
        state = SMACState(world=world, last_actions=actions, time=state.time + 1)
        n = self.num_agents
        info = {
            "won": won,
            "agent_rewards": jnp.full((n,), reward),
            "dead_allies": jnp.sum(~world.alive[:n]),
            "dead_enemies": jnp.sum(~world.alive[n:]),
        }
        return self.get_obs(state), state, reward, lost | won | draw, info

    def outcome(self, w: W.World) -> tuple[Array, Array, Array]:
        """``(lost, won, draw)`` as SMAC's ``update_units`` (MMM: medivacs alone lose)."""
        n = self.num_agents
        ro = self.sim.roster
        alive = w.alive
        n_a, n_e = jnp.sum(alive[:n]), jnp.sum(alive[n:])
        lost = (n_a == 0) & (n_e > 0)
        won = (n_a > 0) & (n_e == 0)
        if self.spec.map_type == "MMM":
            lost = lost | ~jnp.any(alive[:n] & ~jnp.asarray(ro.healer[:n]))
            medivac_left = (n_e == 1) & jnp.any(alive[n:] & jnp.asarray(ro.healer[n:]))
            won = ~lost & (won | medivac_left)
        draw = (n_a == 0) & (n_e == 0) & ~lost
        return lost, won, draw

    def reward(self, before: W.World, after: W.World, won: Array) -> Array:
        """SMAC's dense reward, scaled so that a perfect episode returns 20."""
        n = self.num_agents
        was = before.alive[n:]
        hs0 = (before.health + before.shield)[n:]
        hs1 = (after.health + after.shield)[n:]
        delta = jnp.sum(jnp.where(was, hs0 - hs1, 0.0))
        deaths = jnp.sum(was & ~after.alive[n:])
        r = jnp.abs(delta + REWARD_DEATH * deaths) + REWARD_WIN * won
        return r / (self.max_reward / REWARD_SCALE_RATE)

    # ----- masks, observations, state ----------------------------------------------------
    def avail_actions(self, state: SMACState) -> Array:
        """``[N, 6 + n_enemies] bool`` (SMAC's ``get_avail_agent_actions``)."""
        n = self.num_agents
        w = state.world
        ro = self.sim.roster
        alive = w.alive
        pos = w.pos[:n]
        half = MOVE_AMOUNT / 2  # SMAC probes the cell one unit ahead
        # int() as SMAC's can_move (oxwhirl/smac starcraft2.py lines 887-894): truncation
        # toward zero, not floor, so from x in (0, 1) the west probe x - 1 lands in cell 0
        # (in bounds), not -1; the in-bounds test is check_bounds (lines 896, 924-926).
        cx = jnp.trunc(pos[:, 0:1] + DIRECTIONS[None, :, 0] * half).astype(jnp.int32)
        cy = jnp.trunc(pos[:, 1:2] + DIRECTIONS[None, :, 1] * half).astype(jnp.int32)
        inside = (cx >= 0) & (cx < MAP_SIZE) & (cy >= 0) & (cy < MAP_SIZE)
        box = W.as_box(self.sim.path_grid)
        if box is not None:  # rectangular pathable area: no gather needed
            (x0, y0), (x1, y1) = box
            moves = (cx >= x0) & (cx < x1) & (cy >= y0) & (cy < y1)
        else:
            grid = jnp.asarray(self.sim.path_grid)
            moves = inside & grid[jnp.clip(cx, 0, MAP_SIZE - 1), jnp.clip(cy, 0, MAP_SIZE - 1)]
        dist = distances(w.pos[:n], w.pos)
        dist_e = dist[:, n:]
        attack = alive[None, n:] & (dist_e <= SHOOT_RANGE)
        if np.any(ro.healer[:n]):
            dist_a = dist[:, :n]
            heal = alive[None, :n] & ~jnp.asarray(ro.healer[:n])[None] & (dist_a <= SHOOT_RANGE)
            heal = jnp.pad(heal, ((0, 0), (0, max(self.n_enemies - n, 0))))[:, : self.n_enemies]
            attack = jnp.where(jnp.asarray(ro.healer[:n])[:, None], heal, attack)
        live = jnp.concatenate(
            [jnp.zeros((n, 1), bool), jnp.ones((n, 1), bool), moves, attack], axis=1
        )
        dead = jnp.zeros_like(live).at[:, 0].set(True)
        return jnp.where(alive[:n, None], live, dead)

    def get_obs(self, state: SMACState) -> Array:
        """``[N, obs_size]`` (SMAC's ``get_obs_agent``; zeros for a dead agent)."""
        n = self.num_agents
        w = state.world
        ro = self.sim.roster
        alive = w.alive
        avail = self.avail_actions(state)
        hp = w.health / jnp.asarray(ro.health)
        sh = w.shield / jnp.maximum(jnp.asarray(ro.shield), 1.0)
        bits = jnp.asarray(self.type_onehot)

        def unit_feats(idx: np.ndarray, first: Array, shields: int) -> Array:
            """``[N, K, F]`` features of units ``idx [N, K]`` as seen by each agent."""
            rx = w.pos[idx, 0] - w.pos[:n, None, 0]
            ry = w.pos[idx, 1] - w.pos[:n, None, 1]
            dist = jnp.sqrt(rx * rx + ry * ry)
            seen = alive[idx] & (dist < SIGHT_RANGE) & alive[:n, None]
            cols = [first, dist / SIGHT_RANGE, rx / SIGHT_RANGE, ry / SIGHT_RANGE]
            cols.append(hp[idx])
            if shields:
                cols.append(sh[idx])
            feats = jnp.concatenate([jnp.stack(cols, -1), bits[idx]], -1)
            return jnp.where(seen[..., None], feats, 0.0)

        enemies = np.broadcast_to(np.arange(n, n + self.n_enemies), (n, self.n_enemies))
        enemy = unit_feats(enemies, avail[:, N_NO_ATTACK:].astype(jnp.float32), self.sh_e)
        ally = unit_feats(self.others, jnp.ones(self.others.shape), self.sh_a)
        own_cols = [hp[:n, None]] + ([sh[:n, None]] if self.sh_a else []) + [bits[:n]]
        own = jnp.concatenate(own_cols, -1) * alive[:n, None]
        move = avail[:, 2:N_NO_ATTACK].astype(jnp.float32)
        obs = jnp.concatenate([move, enemy.reshape(n, -1), ally.reshape(n, -1), own], axis=-1)
        return jnp.where(alive[:n, None], obs, 0.0)

    def global_state(self, state: SMACState) -> Array:
        """``[state_dim]`` (SMAC's ``get_state``: allies, enemies, last actions)."""
        n = self.num_agents
        w = state.world
        ro = self.sim.roster
        alive = w.alive
        hp = w.health / jnp.asarray(ro.health)
        sh = w.shield / jnp.maximum(jnp.asarray(ro.shield), 1.0)
        centre = MAP_SIZE / 2
        rel = (w.pos - centre) / MAP_SIZE
        cd = w.cooldown * 16.0 / jnp.asarray(ro.cooldown_divisor)
        cd = jnp.where(jnp.asarray(ro.healer), w.energy / U.ENERGY_MAX, cd)
        bits = jnp.asarray(self.type_onehot)
        a_cols = [hp[:n, None], cd[:n, None], rel[:n]] + ([sh[:n, None]] if self.sh_a else [])
        e_cols = [hp[n:, None], rel[n:]] + ([sh[n:, None]] if self.sh_e else [])
        allies = jnp.concatenate([*a_cols, bits[:n]], -1) * alive[:n, None]
        enemies = jnp.concatenate([*e_cols, bits[n:]], -1) * alive[n:, None]
        last = jax.nn.one_hot(state.last_actions, self.n_actions_total)
        return jnp.concatenate([allies.reshape(-1), enemies.reshape(-1), last.reshape(-1)])
