"""SMAC mechanics against SC2/SMAC facts: weapon firing periods and move availability.

References: shared/SMAC_REFERENCE.md §1b (weapon cooldowns, game-s) and §2 (time base);
oxwhirl/smac ``smac/env/starcraft2/starcraft2.py`` @d6aab33 (``step_mul=8`` at line 69,
``can_move`` at lines 883-899, ``check_bounds`` at lines 924-926).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.smac import simulation as S
from envs.smac import units as U
from envs.smac import world as W
from envs.smac.maps import MapSpec

# SC2 stock weapon cooldowns in game-s (SMAC_REFERENCE §1b, from TT/WD), written out here so
# that the expected periods do not come from the code under test.
REFERENCE_COOLDOWN = {
    "marine": 0.8608,
    "marauder": 1.5,
    "stalker": 1.87,
    "zealot": 1.2,
    "colossus": 1.5,
    "zergling": 0.696,
}
LOOPS_PER_GAME_S = 16  # SC2 game loops per game second at Normal speed (SMAC_REFERENCE §0)
SMAC_STEP_MUL = 8  # game loops per agent step: SMAC's step_mul (starcraft2.py line 69)
HORIZON_STEPS = 12  # agent steps simulated per duel: at least 3 volleys of the slowest weapon


def expected_period(cooldown_game_s: float) -> int:
    """Ticks between volleys in SC2: the cooldown counts down once per loop and the weapon
    fires on the first loop where it has run out, so a cooldown of ``c`` loops (not a whole
    number) fires every ``ceil(c)`` loops (a marine's 13.77 loops: every 14)."""
    return math.ceil(cooldown_game_s * LOOPS_PER_GAME_S)


def duel_sim(name: str) -> W.Sim:
    """A 1-v-1 of two ``name`` units on the open map (enemy attack-moves to the ally)."""
    spec = MapSpec("duel", (name,), (name,), (9.0, 16.0), (23.0, 16.0), 100, "duel", (), "open")
    return W.make_sim(spec)


def volley_ticks(name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(ally_ticks, enemy_ticks)``: the ticks on which each side's volley landed.

    Both units stand within weapon range of each other (edges 0.05 apart for melee), the ally
    ordered to attack the enemy, the enemy AI targeting the ally; the cooldown jitter is 0.
    After every tick both are healed back to full, so nobody dies or regenerates and a hit
    is any loss of health + shield on that tick.
    """
    sim = duel_sim(name)
    ro = sim.roster
    gap = ro.radius[0] + ro.radius[1] + min(0.05, float(ro.range[0]) / 2)
    pos = jnp.array([[12.0, 16.0], [12.0 + gap, 16.0]])
    full_hp, full_sh = jnp.asarray(ro.health), jnp.asarray(ro.shield)
    world = W.World(
        pos=pos,
        health=full_hp,
        shield=full_sh,
        energy=jnp.zeros(2),
        cooldown=jnp.zeros(2),
        since_damage=jnp.zeros(2),
        order=jnp.array([W.ORDER_ATTACK, W.ORDER_ATTACK_MOVE]),
        target=jnp.array([1, 0], jnp.int32),
        dest=pos,
        healing=jnp.zeros(2, bool),
    )
    no_jitter = jnp.zeros(2)

    def body(w: W.World, _):
        nxt = S.tick(sim, w, no_jitter)
        lost = (w.health + w.shield) - (nxt.health + nxt.shield)
        return nxt.replace(health=full_hp, shield=full_sh), lost

    ticks = HORIZON_STEPS * W.TICKS_PER_STEP
    _, lost = jax.jit(lambda w: jax.lax.scan(body, w, None, length=ticks))(world)
    hit = np.asarray(lost) > U.ARMOR_FLOOR / 2  # [ticks, 2]; regen per tick is < 0.02
    return np.flatnonzero(hit[:, 1]), np.flatnonzero(hit[:, 0])


def test_reference_cooldowns_and_step_are_the_code_s():
    assert W.TICKS_PER_STEP == SMAC_STEP_MUL and W.DT == 1.0 / LOOPS_PER_GAME_S
    for name, cooldown in REFERENCE_COOLDOWN.items():
        assert U.UNIT_TYPES[name].cooldown == pytest.approx(cooldown)
    armed = {n for n, u in U.UNIT_TYPES.items() if u.hits > 0}
    assert armed == set(REFERENCE_COOLDOWN)  # the medivac has no weapon (it heals)


@pytest.mark.parametrize("name", sorted(REFERENCE_COOLDOWN))
def test_weapon_fires_every_ceil_cooldown_loops(name):
    """Every armed unit type, in a mirror 1-v-1 with the jitter off, fires on tick 0 and then
    every ``ceil(cooldown * 16)`` ticks: marine 14, marauder 24, stalker 30, zealot 20,
    colossus 24, zergling 12 (before the fix every one of them was one tick slower)."""
    period = expected_period(REFERENCE_COOLDOWN[name])
    n_volleys = (HORIZON_STEPS * SMAC_STEP_MUL - 1) // period + 1
    expected = np.arange(n_volleys) * period
    for side in volley_ticks(name):
        np.testing.assert_array_equal(side, expected)


# ----- move availability ---------------------------------------------------------------------
def smac_can_move(grid: np.ndarray, x: float, y: float) -> list[bool]:
    """SMAC's ``can_move`` (starcraft2.py lines 883-899) for N, S, E, W with move_amount 2:
    the cell ``int()`` of one unit ahead, in bounds (``check_bounds``) and pathable."""
    probes = [(x, y + 1.0), (x, y - 1.0), (x + 1.0, y), (x - 1.0, y)]
    cells = [(int(px), int(py)) for px, py in probes]  # int(): truncation toward zero
    n_x, n_y = grid.shape
    return [bool(0 <= cx < n_x and 0 <= cy < n_y and grid[cx, cy]) for cx, cy in cells]


@pytest.mark.parametrize("map_name", ["8m", "3s_vs_5z", "2c_vs_64zg"])
def test_move_availability_truncates_as_smac(map_name):
    """Move bits equal SMAC's rule at points that include x in [0, 1), where a west probe
    at x - 1 in (-1, 0) truncates to cell 0 (available on open ground) but floors to -1
    (x = 0 itself probes -1.0 exactly: out of bounds either way)."""
    env = envs.make(f"smac:{map_name}")
    grid = env.sim.path_grid
    xs = [0.0, 0.25, 0.5, 0.75, 0.9375, 1.0, 1.5, 15.25, 30.5, 31.0, 31.75]
    ys = [0.5, 6.5, 8.0, 10.5, 12.25, 16.0, 19.75, 23.5, 31.5]
    points = np.array([(x, y) for x in xs for y in ys], np.float32)
    _, state = env.reset(jax.random.PRNGKey(0))
    n = env.num_agents
    avail_fn = jax.jit(env.avail_actions)
    moves = []
    for start in range(0, len(points), n):
        chunk = points[start : start + n]
        pos = state.world.pos.at[: len(chunk)].set(jnp.asarray(chunk))
        avail = avail_fn(state.replace(world=state.world.replace(pos=pos)))
        moves.append(np.asarray(avail)[: len(chunk), 2:6])
    moves = np.concatenate(moves)
    expected = np.array([smac_can_move(grid, float(x), float(y)) for x, y in points])
    np.testing.assert_array_equal(moves, expected)
    # the case the rule is about: from x in (0, 1) on a walkable row, west stays available
    west = 3
    row = next(y for y in ys if grid[0, int(y)])
    at = {(float(x), float(y)): k for k, (x, y) in enumerate(points)}
    assert not moves[at[0.0, row], west]
    for x in (0.25, 0.5, 0.75, 0.9375):
        assert moves[at[x, row], west]
