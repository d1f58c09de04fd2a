"""What every algorithm gives the training loop: a small record of pure functions.

An algorithm file (``value.py``, ``fop.py``, ``mac.py``) builds one :class:`Algorithm`; the
loop (``ignt_jax.training.loop``) only wires rollouts, replay, target refreshes and evaluation around it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
from flax import struct

Array = jax.Array


@struct.dataclass
class LearnerState:
    """Parameters, their target copy and the optimiser state of one seed."""

    params: Any
    target_params: Any
    opt_state: Any


# act(params, hidden [B, N, H], obs [B, N, O], last_action [B, N, A], avail [B, N, n_actions],
#     key, t_env, explore) -> (actions [B, N] or [B, N, d], hidden)
ActFn = Callable[..., tuple[Array, Array]]

# update(learner, episodes [B, T(+1), ...], key, t_env) -> (learner, metrics): one gradient step
UpdateFn = Callable[..., tuple[LearnerState, dict[str, Array]]]

# execute(params, state [B, S], actions [B, N, d]) -> the joint action the env executes, of
# the same shape (centralised: it may mix the agents' actions)
ExecuteFn = Callable[[Any, Array, Array], Array]


@dataclass(frozen=True)
class Algorithm:
    """The pure functions of one algorithm, closed over its static configuration.

    * ``init(key) -> LearnerState``
    * ``init_hidden(batch) -> [batch, N, H]`` zero recurrent state for ``batch`` envs
    * ``act``: see :data:`ActFn`; ``explore`` is a Python bool (ε-greedy / sampling when
      True, greedy / deterministic when False)
    * ``update(learner, episodes [B, ...], key, t_env) -> (learner, metrics)``: one gradient
      step on a batch of replayed episodes; ``metrics`` is a dict of scalars, ``"loss"``
      among them
    * ``target_update_interval``: refresh ``target_params`` every this many episodes
    * ``transformed_execution``: see :data:`ExecuteFn`; what the env executes under
      ``execute: transformed`` (IGNT-MAC's ``F(u)``), ``None`` where an algorithm has no
      transform
    """

    init: Callable[[Array], LearnerState]
    init_hidden: Callable[[int], Array]
    act: ActFn
    update: UpdateFn
    target_update_interval: int
    transformed_execution: ExecuteFn | None = None
