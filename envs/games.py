"""Small one-step cooperative games (docs/design.md §3.1): exact tests of the core claim.

* ``games:matrix`` — QTRAN's non-monotonic matrix game. Two agents pick rows/columns of
  ``payoff`` (default ``[[8, -12, -12], [-12, 0, 0], [-12, 0, 0]]``); the team reward is the
  entry. VDN/QMIX cannot represent it (they settle for 0), QTRAN can (8).
* ``games:differential`` — a continuous two-agent game, ``u_i ∈ [-10, 10]``; the reward is the
  larger of two Gaussian bumps in the joint action ``u = (u_1, u_2)``::

      r(u) = max( 10 · exp(-|u - (5, 5)|² / (2 · 1²)),      # global: narrow, height 10
                   5 · exp(-|u + (5, 5)|² / (2 · 4²)) )      # local: wide, height 5

  (heights, centres and widths are constructor parameters). The local bump has height 5: a
  local optimum clearly worse than the global one (a bump of height 0 would not be an
  optimum at all). Normalised gradient ascent from a
  20x20 grid of starts over the box ends at the local bump from ~85% of them and at the
  global one from ~15% (every start within 3.5 of ``(5, 5)``, and a few beyond it on the far
  side, where both bumps are nearly flat).

Both games: one step (``max_steps = 1``; the step is a true end, ``terminated = True``,
``truncated = False``); every agent observes the constant ``[1.0]`` and the global state is
the constant ``[1.0]`` (the games have a single state; the agent network adds the agent id);
``info["agent_rewards"]`` is the team reward broadcast to both agents.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import register
from envs.core import Box, Discrete, Env

Array = jax.Array

QTRAN_PAYOFF = ((8.0, -12.0, -12.0), (-12.0, 0.0, 0.0), (-12.0, 0.0, 0.0))


@struct.dataclass
class GameState:
    time: Array  # int32 scalar: 0 before the step, 1 after


class _OneStepGame(Env):
    """Shared pieces: two agents, one step, constant observation and state."""

    num_agents = 2
    max_steps = 1

    @property
    def agent_observation_spaces(self) -> tuple[Box, ...]:
        return (Box(1.0, 1.0, (1,)),) * 2

    @property
    def state_dim(self) -> int:
        return 1

    def _obs(self) -> Array:
        return jnp.ones((2, 1), jnp.float32)

    def reset_env(self, key: Array) -> tuple[Array, GameState]:
        del key
        return self._obs(), GameState(time=jnp.int32(0))

    def global_state(self, state: GameState) -> Array:
        del state
        return jnp.ones((1,), jnp.float32)

    def reward(self, actions: Array) -> Array:
        raise NotImplementedError

    def step_env(self, key: Array, state: GameState, actions: Array):
        del key
        reward = self.reward(actions)
        info = {"agent_rewards": jnp.full((2,), reward, jnp.float32)}
        return self._obs(), state.replace(time=state.time + 1), reward, jnp.bool_(True), info


def matrix_payoff(payoff: Array, actions: Array) -> Array:
    """``payoff [n1, n2]``, ``actions [..., 2]`` int ``-> [...]`` (indices clipped into range)."""
    payoff = jnp.asarray(payoff, jnp.float32)
    a0 = jnp.clip(actions[..., 0], 0, payoff.shape[0] - 1)
    a1 = jnp.clip(actions[..., 1], 0, payoff.shape[1] - 1)
    return payoff[a0, a1]


def payoff_table(payoff) -> np.ndarray:
    """``payoff`` (rows of numbers) ``-> [n1, n2]`` float64, or a one-line ``ValueError``
    naming the first problem (not a table, rows of unequal length, an entry that is not a
    finite number), raised before numpy or jax see a ragged or mixed list."""
    prefix = "MatrixGame: payoff must be a non-empty 2-D table of finite numbers"
    if isinstance(payoff, str | bytes) or not isinstance(payoff, Sequence | np.ndarray):
        raise ValueError(f"{prefix}, got {type(payoff).__name__} {payoff!r}")
    rows = list(payoff)
    for i, row in enumerate(rows):
        if isinstance(row, str | bytes) or not isinstance(row, Sequence | np.ndarray):
            raise ValueError(f"{prefix}: row {i} is {type(row).__name__} {row!r}, not a row")
        if len(row) != len(rows[0]):
            raise ValueError(
                f"{prefix}: rows of equal length; row 0 has {len(rows[0])} entries, "
                f"row {i} has {len(row)}"
            )
    try:
        table = np.array(rows, np.float64)
    except (TypeError, ValueError) as err:  # an entry that is not a number
        raise ValueError(f"{prefix}: {err}") from None
    if table.ndim != 2 or table.size == 0 or not np.all(np.isfinite(table)):
        raise ValueError(f"{prefix}, got {payoff!r}")
    return table


class MatrixGame(_OneStepGame):
    """QTRAN's one-step matrix game: agent 0 picks the row, agent 1 the column.

    ``payoff`` (optional): an ``[n1, n2]`` table, default :data:`QTRAN_PAYOFF`. Attributes:
    ``payoff`` (a tuple of tuples), ``optimum`` (its largest entry) and ``optimal_actions``
    (a row/column pair reaching it).
    """

    def __init__(self, payoff: Sequence[Sequence[float]] | None = None):
        table = payoff_table(QTRAN_PAYOFF if payoff is None else payoff)
        self.payoff = tuple(tuple(float(x) for x in row) for row in table)
        self.optimum = float(table.max())
        self.optimal_actions = tuple(int(i) for i in np.unravel_index(table.argmax(), table.shape))

    @property
    def agent_action_spaces(self) -> tuple[Discrete, ...]:
        return (Discrete(len(self.payoff)), Discrete(len(self.payoff[0])))

    def reward(self, actions: Array) -> Array:
        """Team reward of a joint action ``[..., 2]`` int."""
        return matrix_payoff(jnp.asarray(self.payoff, jnp.float32), actions)


def gaussian_bump(u: Array, height: float, center: Array, sigma: float) -> Array:
    """``height · exp(-|u - center|² / (2σ²))`` for ``u [..., 2] -> [...]``."""
    d2 = jnp.sum((u - jnp.asarray(center, u.dtype)) ** 2, axis=-1)
    return height * jnp.exp(-d2 / (2.0 * sigma**2))


class DifferentialGame(_OneStepGame):
    """Continuous one-step game: ``r(u) = max(global bump, local bump)`` (see the module doc).

    Actions ``[2, 1]`` float, clipped to ``[low, high]`` before the reward. Attributes:
    ``global_optimum`` / ``local_optimum`` (the bump centres, ``(u_1, u_2)``),
    ``global_value`` / ``local_value`` (the bump heights) and ``reward_fn``.
    """

    def __init__(
        self,
        global_height: float = 10.0,
        global_center: Sequence[float] = (5.0, 5.0),
        global_sigma: float = 1.0,
        local_height: float = 5.0,
        local_center: Sequence[float] = (-5.0, -5.0),
        local_sigma: float = 4.0,
        low: float = -10.0,
        high: float = 10.0,
    ):
        if not (global_sigma > 0 and local_sigma > 0):
            raise ValueError(
                f"DifferentialGame: sigmas must be > 0, got {global_sigma}, {local_sigma}"
            )
        if len(global_center) != 2 or len(local_center) != 2:
            raise ValueError("DifferentialGame: centres are (u_1, u_2) pairs")
        if not low < high:
            raise ValueError(f"DifferentialGame: need low < high, got {low}, {high}")
        if global_height <= local_height:
            raise ValueError("DifferentialGame: the global bump must be higher than the local one")
        self.global_value, self.local_value = float(global_height), float(local_height)
        self.global_optimum = tuple(float(c) for c in global_center)
        self.local_optimum = tuple(float(c) for c in local_center)
        self.global_sigma, self.local_sigma = float(global_sigma), float(local_sigma)
        self.low, self.high = float(low), float(high)

    @property
    def agent_action_spaces(self) -> tuple[Box, ...]:
        return (Box(self.low, self.high, (1,)),) * 2

    def reward_fn(self, u: Array) -> Array:
        """``r(u)`` for joint actions ``u [..., 2, 1]`` or ``[..., 2]`` (clipped) ``-> [...]``."""
        u = jnp.asarray(u, jnp.float32)
        if u.ndim >= 2 and u.shape[-2:] == (2, 1):
            u = u[..., 0]
        u = jnp.clip(u, self.low, self.high)
        g = gaussian_bump(u, self.global_value, self.global_optimum, self.global_sigma)
        loc = gaussian_bump(u, self.local_value, self.local_optimum, self.local_sigma)
        return jnp.maximum(g, loc)

    def reward(self, actions: Array) -> Array:
        return self.reward_fn(actions)

    def basin(self, joint_action) -> str:
        """``"global"`` where the narrow global bump is the larger term of ``r`` at the joint
        action ``[2]`` (gradient ascent on ``r`` from there climbs to the global optimum),
        else ``"local"``."""
        u = jnp.clip(jnp.asarray(joint_action, jnp.float32).reshape(2), self.low, self.high)
        g = gaussian_bump(u, self.global_value, self.global_optimum, self.global_sigma)
        loc = gaussian_bump(u, self.local_value, self.local_optimum, self.local_sigma)
        return "global" if float(g) > float(loc) else "local"

    def avail_actions(self, state: GameState) -> Array:
        """Continuous actions have no mask: all-True ``[N, 1]`` (so that ``AutoReset`` works)."""
        del state
        return jnp.ones((self.num_agents, 1), jnp.bool_)


register("games:matrix", MatrixGame)
register("games:differential", DifferentialGame)
