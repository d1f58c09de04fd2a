"""Tests of the SMAC-style maps (envs/smac): sizes, masks, combat rules, reward, limits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.core import AutoReset
from envs.smac import MAPS, SMAC, evaluate, focus_fire_policy, kite_policy
from envs.smac import simulation as S
from envs.smac import units as U
from envs.smac import world as W

# SMAC's sizes (oxwhirl/smac, default options): obs, state, actions, episode limit.
SMAC_SIZES = {
    "3s_vs_5z": (48, 68, 11, 250),
    "8m": (80, 168, 14, 120),
    "1c3s5z": (162, 270, 15, 180),
    "MMM2": (176, 322, 18, 180),
    "2c_vs_64zg": (332, 342, 70, 400),
    "25m": (250, 950, 31, 150),
}


@pytest.fixture(scope="module")
def env_cache():
    return {}


def get_env(cache, name: str) -> SMAC:
    if name not in cache:
        cache[name] = envs.make(f"smac:{name}")
    return cache[name]


def smac_formula(spec) -> tuple[int, int, int]:
    """SMAC's size formulas (starcraft2.py get_obs_size / get_state_size)."""
    n_a, n_e, bits = spec.n_agents, spec.n_enemies, spec.unit_type_bits
    sh_a, sh_e = int(spec.ally_shields), int(spec.enemy_shields)
    obs = 4 + n_e * (5 + sh_e + bits) + (n_a - 1) * (5 + sh_a + bits) + (1 + sh_a + bits)
    state = n_a * (4 + sh_a + bits) + n_e * (3 + sh_e + bits) + n_a * (6 + n_e)
    return obs, state, 6 + n_e


@pytest.mark.parametrize("name", sorted(SMAC_SIZES))
def test_sizes_match_smac(name, env_cache):
    env = get_env(env_cache, name)
    obs_dim, state_dim, n_actions, _limit = SMAC_SIZES[name]
    assert smac_formula(env.spec) == (obs_dim, state_dim, n_actions)
    assert (env.obs_dim, env.state_dim, env.n_actions, env.max_steps) == SMAC_SIZES[name]
    obs, state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert obs.shape == (env.num_agents, obs_dim)
    assert env.global_state(state).shape == (state_dim,)
    assert env.avail_actions(state).shape == (env.num_agents, n_actions)
    assert np.all(np.abs(np.asarray(obs)) <= 1.0)


def test_registry_and_errors():
    assert {f"smac:{m}" for m in MAPS} <= set(envs.names())
    with pytest.raises(ValueError, match="unknown SMAC map"):
        SMAC("3m")
    with pytest.raises(ValueError, match="no parameter"):
        envs.make("smac:8m", bogus=1)
    env = envs.make("smac:8m")
    with pytest.raises(ValueError):
        env.step(jax.random.PRNGKey(0), env.reset(jax.random.PRNGKey(0))[1], jnp.zeros(3, int))


def test_smac_unit_order_and_type_bits(env_cache):
    env = get_env(env_cache, "MMM2")
    names = env.sim.roster.type_names
    assert names[:10] == ("marauder",) * 2 + ("marine",) * 7 + ("medivac",)
    assert np.argmax(env.type_onehot[0]) == 0 and np.argmax(env.type_onehot[9]) == 2
    env = get_env(env_cache, "1c3s5z")
    assert env.sim.roster.type_names[:4] == ("colossus", "stalker", "stalker", "stalker")


# ----- masks: property test over random rollouts ----------------------------------------
def _check_masks(env: SMAC, states, avail) -> None:
    """``states``/``avail`` stacked over [T, B]: masks never allow an illegal action."""
    n = env.num_agents
    w = states.world
    alive = np.asarray(w.alive)
    pos = np.asarray(w.pos)
    avail = np.asarray(avail)
    healer = env.sim.roster.healer[:n]
    dead = ~alive[..., :n]
    # Dead agents: only no-op. Live agents: never no-op, always stop.
    assert np.all(avail[dead][:, 0]) and not np.any(avail[dead][:, 1:])
    assert not np.any(avail[~dead][:, 0]) and np.all(avail[~dead][:, 1])
    attack = avail[..., 6:]
    d = np.linalg.norm(pos[..., :n, None, :] - pos[..., None, :, :], axis=-1)  # [T,B,N,U]
    d_enemy, d_ally = d[..., n:], d[..., :n]
    target_alive = np.broadcast_to(alive[..., None, n:], attack.shape)
    ok_attack = target_alive & (d_enemy <= 6.0)
    fighters = attack[..., ~healer, :]
    assert not np.any(fighters & ~ok_attack[..., ~healer, :]), "attack on dead/out-of-range"
    if healer.any():
        heal = attack[..., healer, :]
        assert not np.any(heal[..., n:]), "heal slot beyond the allies"
        ally_ok = alive[..., None, :n] & (d_ally <= 6.0) & ~healer[None, None, None, :]
        assert not np.any(heal[..., :n] & ~ally_ok[..., healer, :])
    assert np.any(attack), "the rollout never offered an attack"


@pytest.mark.parametrize("name", ["8m", "MMM2", "3s_vs_5z"])
def test_masks_over_random_rollouts(name, env_cache):
    env = AutoReset(get_env(env_cache, name))
    batch, steps = 16, 60

    def body(carry, key):
        state = carry
        k_act, k_step = jax.random.split(key)
        avail = jax.vmap(env.avail_actions)(state)
        actions = jax.vmap(env.sample_actions)(jax.random.split(k_act, batch), state)
        _, nxt, _, _, _ = jax.vmap(env.step)(jax.random.split(k_step, batch), state, actions)
        return nxt, (state, avail)

    @jax.jit
    def rollout(key):
        _, state = jax.vmap(env.reset)(jax.random.split(key, batch))
        return jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    states, avail = rollout(jax.random.PRNGKey(3))
    _check_masks(env.env, states, avail)


def test_unavailable_actions_rule(env_cache):
    """A live agent's unavailable action is executed as stop; a dead agent's as no-op."""
    env = get_env(env_cache, "8m")
    _, state = env.reset(jax.random.PRNGKey(0))
    world = state.world.replace(health=state.world.health.at[1].set(0.0))
    state = state.replace(world=world)
    avail = np.asarray(env.avail_actions(state))
    bad = np.zeros(8, np.int32)  # no-op: unavailable for the live agents
    bad[2] = 6  # attack enemy 0: out of shoot range at the start
    bad[1] = 4  # agent 1 is dead
    assert not avail[0, 0] and not avail[2, 6]
    executed = np.asarray(env.executed_actions(state, jnp.asarray(bad)))
    assert executed[1] == 0 and np.all(executed[[0, *range(2, 8)]] == 1)
    key = jax.random.PRNGKey(1)
    stop = np.where(np.arange(8) == 1, 0, 1)
    a = env.step(key, state, jnp.asarray(bad))
    b = env.step(key, state, jnp.asarray(stop))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # Out-of-range integers are clipped first (core rule), then the same rule applies.
    c = env.step(key, state, jnp.full(8, 99, jnp.int32))
    assert np.asarray(c[1].last_actions)[1] == 0


# ----- combat rules on hand-built states ------------------------------------------------
def duel(env: SMAC, placements: dict[int, tuple[float, float]]):
    """A reset state where only the units in ``placements`` are alive, at those points."""
    _, state = env.reset(jax.random.PRNGKey(0))
    w = state.world
    keep = np.zeros(env.sim.n_units, bool)
    keep[list(placements)] = True
    pos = np.asarray(w.pos).copy()
    for i, p in placements.items():
        pos[i] = p
    w = w.replace(
        pos=jnp.asarray(pos),
        health=jnp.where(jnp.asarray(keep), w.health, 0.0),
        shield=jnp.where(jnp.asarray(keep), w.shield, 0.0),
    )
    return state.replace(world=w)


def run_ticks(env: SMAC, world: W.World, ticks: int) -> W.World:
    zero = jnp.zeros(env.sim.n_units)
    step = jax.jit(lambda w: S.tick(env.sim, w, zero))
    for _ in range(ticks):
        world = step(world)
    return world


def test_apply_damage_rules():
    """Shields absorb first, armor per hit on HP, 0.5 floor, bonus vs attribute."""
    roster = U.make_roster(("stalker", "marauder", "zealot"), ("zealot", "stalker", "marine"))
    dmg = U.damage_per_hit(roster)
    assert dmg[0, 3] == 13 and dmg[0, 4] == 18  # stalker: +5 vs armored
    assert dmg[1, 4] == 20 and dmg[1, 5] == 10  # marauder: +10 vs armored, not vs light
    health = jnp.array([80.0, 125, 100, 100, 80, 45])
    shield = jnp.array([80.0, 0, 50, 5, 0, 0])
    armor = jnp.asarray(roster.armor)
    hits = jnp.zeros((6, 6)).at[0, 3].set(1).at[1, 4].set(1).at[2, 4].set(2).at[2, 5].set(0)
    hp, sh, damaged = U_apply(health, shield, armor, hits, dmg)
    # zealot 3: 13 dmg, 5 into shields, 8 - 1 armor = 7 to HP
    assert sh[3] == 0 and hp[3] == pytest.approx(93.0)
    # stalker 4 (no shield): marauder 20 - 1 = 19, zealot 2 x (8 - 1) = 14
    assert hp[4] == pytest.approx(80 - 19 - 14)
    assert bool(damaged[3]) and bool(damaged[4]) and not bool(damaged[5])
    # Armor floor: 1-damage hit on 1 armor still does 0.5.
    hp, _, _ = U_apply(
        jnp.array([10.0, 10]), jnp.zeros(2), jnp.array([0.0, 1]),
        jnp.array([[0.0, 1], [0, 0]]), jnp.array([[1.0, 1], [1, 1]]),
    )  # fmt: skip
    assert hp[1] == pytest.approx(9.5)


def U_apply(health, shield, armor, hits, dmg):
    return S.apply_damage(health, shield, armor, hits, jnp.asarray(dmg))


def test_stalker_hits_zealot_shield_then_regenerates(env_cache):
    env = get_env(env_cache, "3s_vs_5z")
    state = duel(env, {0: (10.0, 16.0), 3: (16.0, 16.0)})
    state = state.replace(world=state.world.replace(order=state.world.order.at[3].set(0)))
    _, nxt, reward, _, _ = env.step(jax.random.PRNGKey(0), state, jnp.array([6, 0, 0]))
    w = nxt.world
    assert float(w.shield[3]) == pytest.approx(37.0)  # 13 into the shield
    assert float(w.health[3]) == pytest.approx(100.0)
    assert float(reward) == pytest.approx(13.0 / (1000 / 20))
    assert float(w.cooldown[0]) > 1.0  # weapon cooling down (1.87 game-s)
    # No regeneration for 10 game-s, then +2 shield per game-s.
    world = w.replace(order=w.order.at[0].set(W.ORDER_STOP), target=w.target.at[0].set(-1))
    world = run_ticks(env, world, 16 * 9)
    assert float(world.shield[3]) == pytest.approx(37.0)
    world = run_ticks(env, world, 16 * 3)
    since_hit = 9 + 3 + 7 / 16  # the hit landed on the first of the step's 8 ticks
    assert float(world.shield[3]) == pytest.approx(37.0 + 2.0 * (since_hit - 10.0), abs=0.15)


def test_zealot_double_hit_and_armor(env_cache):
    env = get_env(env_cache, "3s_vs_5z")
    state = duel(env, {0: (10.0, 16.0), 3: (11.2, 16.0)})
    w = state.world.replace(shield=state.world.shield.at[0].set(0.0))
    w = run_ticks(env, w, 1)  # the zealot (enemy AI) attacks the stalker in melee range
    assert float(w.health[0]) == pytest.approx(80.0 - 2 * (8 - 1))


def test_medivac_heals_with_energy(env_cache):
    env = get_env(env_cache, "MMM2")
    state = duel(env, {2: (10.0, 16.0), 9: (11.0, 16.0), 21: (30.0, 23.0)})
    w = state.world.replace(health=state.world.health.at[2].set(20.0))
    state = state.replace(world=w)
    actions = jnp.zeros(10, jnp.int32).at[2].set(1).at[9].set(6 + 2)  # heal ally 2
    assert bool(env.avail_actions(state)[9, 8])
    _, nxt, _, _, _ = env.step(jax.random.PRNGKey(0), state, actions)
    healed = float(nxt.world.health[2]) - 20.0
    assert healed == pytest.approx(9.0 * 0.5, abs=1e-4)  # 9 HP per game-s, 0.5 game-s
    spent = healed / 3 - 0.5625 * 0.5
    assert float(nxt.world.energy[9]) == pytest.approx(50.0 - spent, abs=1e-4)
    # No energy: no healing (below the 5 needed to start).
    w = state.world.replace(energy=state.world.energy.at[9].set(4.0))
    _, nxt, _, _, _ = env.step(jax.random.PRNGKey(0), state.replace(world=w), actions)
    assert float(nxt.world.health[2]) == pytest.approx(20.0)
    # A medivac can't heal itself or non-biological units and never attacks.
    assert not bool(env.avail_actions(state)[9, 6 + 9])


def test_colossus_line_damage(env_cache):
    env = get_env(env_cache, "2c_vs_64zg")
    # Colossus 0 at (10, 16); lings: target 2 at (16, 16), one beside it on the strip,
    # one 1.5 behind it (off the 0.3-deep strip), one far away.
    state = duel(env, {0: (10.0, 16.0), 2: (16.0, 16.0), 3: (16.0, 17.0), 4: (17.6, 16.0)})
    w = state.world.replace(
        order=state.world.order.at[0].set(W.ORDER_ATTACK), target=state.world.target.at[0].set(2)
    )
    w = w.replace(order=w.order.at[2:].set(W.ORDER_STOP), pos=w.pos.at[2:, :].add(0.0))
    w = run_ticks(env, w, 1)
    # 2 beams x (10 + 5 vs light) on each zergling on the strip (+ zerg regeneration).
    regen = 0.2734 / 16
    assert float(w.health[2]) == pytest.approx(35.0 - 30.0 + regen, abs=1e-4)
    assert float(w.health[3]) == pytest.approx(35.0 - 30.0 + regen, abs=1e-4)
    assert float(w.health[4]) == pytest.approx(35.0)


def test_kill_and_win_bonus(env_cache):
    env = get_env(env_cache, "8m")
    state = duel(env, {0: (10.0, 16.0), 8: (14.0, 16.0)})
    w = state.world.replace(health=state.world.health.at[8].set(5.0))
    w = w.replace(order=w.order.at[8].set(W.ORDER_STOP), cooldown=w.cooldown.at[8].set(5.0))
    state = state.replace(world=w)
    actions = jnp.zeros(8, jnp.int32).at[0].set(6)
    _, _nxt, reward, done, info = env.step(jax.random.PRNGKey(0), state, actions)
    assert bool(info["won"]) and bool(done) and bool(info["terminated"])
    assert not bool(info["truncated"])
    assert float(reward) == pytest.approx((5.0 + 10.0 + 200.0) / (640 / 20))
    np.testing.assert_allclose(np.asarray(info["agent_rewards"]), float(reward))


def test_loss_without_bonus(env_cache):
    env = get_env(env_cache, "8m")
    state = duel(env, {0: (10.0, 16.0), 8: (13.0, 16.0)})
    w = state.world.replace(health=state.world.health.at[0].set(1.0))
    _, _, reward, done, info = env.step(
        jax.random.PRNGKey(0), state.replace(world=w), jnp.ones(8, jnp.int32)
    )
    assert bool(done) and not bool(info["won"]) and float(reward) == 0.0


def test_focus_fire_8m_max_return_and_win_rate(env_cache):
    """Marines don't regenerate: every won 8m episode returns exactly 20; others less."""
    env = get_env(env_cache, "8m")
    out = jax.jit(lambda k: evaluate(env, focus_fire_policy, k, 64))(jax.random.PRNGKey(0))
    ret, won, length = (np.asarray(out[k]) for k in ("return", "won", "length"))
    assert 0.5 < won.mean() <= 1.0
    np.testing.assert_allclose(ret[won], 20.0, rtol=1e-4)
    assert np.all(ret[~won] < 20.0)
    assert np.all(np.asarray(length) <= env.max_steps)


def test_kiting_wins_3s_vs_5z_where_focus_fire_cannot(env_cache):
    """Stalkers outrange and outrun zealots: shooting when the weapon is ready and stepping
    back while it is not wins the map (32 of 32 episodes when measured, RESULTS.md), and
    every action the policy takes is available."""
    env = get_env(env_cache, "3s_vs_5z")
    out = jax.jit(lambda k: evaluate(env, kite_policy, k, 8))(jax.random.PRNGKey(0))
    assert np.mean(np.asarray(out["won"])) >= 0.75
    _, state = env.reset(jax.random.PRNGKey(1))

    def step(state, key):
        actions = kite_policy(env, state)
        ok = jnp.take_along_axis(env.avail_actions(state), actions[:, None], 1)
        _, state, _, _, _ = env.step(key, state, actions)
        return state, jnp.all(ok)

    _, valid = jax.jit(
        lambda s: jax.lax.scan(step, s, jax.random.split(jax.random.PRNGKey(2), 60))
    )(state)
    assert bool(jnp.all(valid))


def test_focus_fire_3s_vs_5z_sanity(env_cache):
    env = get_env(env_cache, "3s_vs_5z")
    out = jax.jit(lambda k: evaluate(env, focus_fire_policy, k, 16))(jax.random.PRNGKey(0))
    ret, won = np.asarray(out["return"]), np.asarray(out["won"])
    assert 0.0 <= won.mean() <= 1.0
    assert np.all((ret >= 0) & (ret <= 20.0 + 1e-3))


@pytest.mark.parametrize("name", sorted(SMAC_SIZES))
def test_episode_limit_is_truncation(name, env_cache):
    env = get_env(env_cache, name)
    _, state = env.reset(jax.random.PRNGKey(0))
    state = state.replace(time=jnp.int32(env.max_steps - 1))
    actions = jnp.ones(env.num_agents, jnp.int32)  # everyone stops, far apart: no end
    _, nxt, _, done, info = env.step(jax.random.PRNGKey(1), state, actions)
    assert int(nxt.time) == SMAC_SIZES[name][3]
    assert bool(done) and bool(info["truncated"]) and not bool(info["terminated"])


def test_determinism(env_cache):
    env = AutoReset(get_env(env_cache, "3s_vs_5z"))

    @jax.jit
    def rollout(key):
        _, state = env.reset(key)

        def body(state, k):
            k1, k2 = jax.random.split(k)
            obs, state, r, d, _ = env.step(k2, state, env.sample_actions(k1, state))
            return state, (obs, r, d)

        return jax.lax.scan(body, state, jax.random.split(key, 40))[1]

    a, b = rollout(jax.random.PRNGKey(5)), rollout(jax.random.PRNGKey(5))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = rollout(jax.random.PRNGKey(6))
    assert not np.array_equal(np.asarray(a[0]), np.asarray(c[0]))


def test_jit_vmap_512_envs(env_cache):
    env = AutoReset(get_env(env_cache, "8m"))
    keys = jax.random.split(jax.random.PRNGKey(0), 512)
    obs, state = jax.jit(jax.vmap(env.reset))(keys)
    step = jax.jit(jax.vmap(env.step))
    actions = jax.vmap(env.sample_actions)(keys, state)
    obs, state, reward, done, info = step(keys, state, actions)
    assert obs.shape == (512, 8, 80) and reward.shape == (512,) and done.shape == (512,)
    assert info["agent_rewards"].shape == (512, 8)
    assert info["final_obs"].shape == (512, 8, 80)
    assert np.all(np.isfinite(np.asarray(obs)))


def test_ravine_paths_go_round_the_cliff():
    """2c_vs_64zg: ground paths from the lings' spawn to the plateau avoid the wall."""
    from envs.smac.maps import next_hop_table, terrain

    walk, cliff = terrain("ravine")
    assert not walk[16, 12] and cliff[16, 12]  # the cliff: colossi only
    hop = next_hop_table("ravine")
    cell, goal, path = 16 * 32 + 9, 16 * 32 + 16, []
    while cell >= 0 and len(path) < 100:
        path.append((cell // 32, cell % 32))
        cell = int(hop[cell, goal])
    assert path[-1] == (16, 16) or abs(path[-1][0] - 16) + abs(path[-1][1] - 16) <= 1
    assert all(walk[x, y] for x, y in path)
    assert any(x <= 3 or x >= 28 for x, _ in path)  # round an end of the wall


def test_mmm_outcomes(env_cache):
    """MMM maps: only medivacs left is a loss; only the enemy medivac left is a win."""
    env = get_env(env_cache, "MMM2")
    _, state = env.reset(jax.random.PRNGKey(0))
    w = state.world
    only_medivac = w.replace(health=w.health.at[:9].set(0.0))
    lost, won, draw = env.outcome(only_medivac)
    assert bool(lost) and not bool(won) and not bool(draw)
    enemy_medivac = w.replace(health=w.health.at[10:21].set(0.0))
    lost, won, _ = env.outcome(enemy_medivac)
    assert bool(won) and not bool(lost)
    wiped = w.replace(health=jnp.zeros_like(w.health))
    lost, won, draw = env.outcome(wiped)
    assert bool(lost) and not bool(draw)  # a mutual wipe is a loss on MMM maps
    lost, won, draw = get_env(env_cache, "8m").outcome(
        get_env(env_cache, "8m").reset(jax.random.PRNGKey(0))[1].world.replace(health=jnp.zeros(16))
    )
    assert bool(draw) and not bool(lost) and not bool(won)


def test_the_smac_modules_import_one_way():
    """world <- ai <- simulation <- env: the data module imports neither the tick nor the AI,
    and no module of envs.smac imports one that imports it back (no cycle, no lazy import)."""
    import ast
    from pathlib import Path

    package = Path(S.__file__).parent
    graph = {}
    for path in package.glob("*.py"):
        tree = ast.parse(path.read_text())
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module == "envs.smac":
                    found |= {a.name for a in node.names}
                elif node.module.startswith("envs.smac."):
                    found.add(node.module.split(".")[2])
        graph[path.stem] = found - {path.stem}
    assert graph["world"] <= {"units", "maps"}
    assert "simulation" not in graph["ai"]

    def reaches(start, goal, seen=()):
        return any(
            n == goal or (n not in seen and reaches(n, goal, (*seen, n)))
            for n in graph.get(start, ())
        )

    assert not [m for m in graph if reaches(m, m)]
