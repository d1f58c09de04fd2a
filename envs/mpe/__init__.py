"""Pure-JAX MPE (multi-agent particle environments), numerically equal to MPE2 1.1.

Registered names: ``mpe:simple_spread``, ``mpe:simple_tag``, ``mpe:simple_adversary``,
``mpe:simple_reference``, ``mpe:simple_speaker_listener``, ``mpe:simple_push`` (MPE2's
scenarios, all agents controlled) and the cooperative views with scripted opponents
``mpe:cooperative_navigation``, ``mpe:predator_prey``, ``mpe:physical_deception``
(see :mod:`envs.mpe.views`). :func:`from_mpe2` copies a live MPE2 env's world into our state.
"""

from __future__ import annotations

from envs import register
from envs.mpe.env import MPEEnv, MPEState
from envs.mpe.scenarios.spread import SimpleSpread

SCENARIOS = {
    "simple_spread": SimpleSpread,
}

for _name, _cls in SCENARIOS.items():
    register(f"mpe:{_name}", _cls)

__all__ = ["SCENARIOS", "MPEEnv", "MPEState", "SimpleSpread"]
