"""Pure-JAX MPE (multi-agent particle environments), numerically equal to MPE2 1.1.

Registered names: ``mpe:simple_spread``, ``mpe:simple_tag``, ``mpe:simple_adversary``,
``mpe:simple_reference``, ``mpe:simple_speaker_listener``, ``mpe:simple_push`` (MPE2's
scenarios, all agents controlled) and the cooperative views with scripted opponents
``mpe:cooperative_navigation``, ``mpe:predator_prey``, ``mpe:physical_deception``
(see :mod:`envs.mpe.views`). :func:`from_mpe2` copies a live MPE2 env's world into our state.
"""

from __future__ import annotations

from envs import register
from envs.mpe.convert import from_mpe2
from envs.mpe.env import MPEEnv, MPEState
from envs.mpe.scenarios.adversary import SimpleAdversary
from envs.mpe.scenarios.push import SimplePush
from envs.mpe.scenarios.reference import SimpleReference
from envs.mpe.scenarios.speaker_listener import SimpleSpeakerListener
from envs.mpe.scenarios.spread import SimpleSpread
from envs.mpe.scenarios.tag import SimpleTag
from envs.mpe.views import VIEWS, CooperativeNavigation, PhysicalDeception, PredatorPrey, TeamView

SCENARIOS = {
    "simple_spread": SimpleSpread,
    "simple_tag": SimpleTag,
    "simple_adversary": SimpleAdversary,
    "simple_reference": SimpleReference,
    "simple_speaker_listener": SimpleSpeakerListener,
    "simple_push": SimplePush,
}

for _name, _cls in {**SCENARIOS, **VIEWS}.items():
    register(f"mpe:{_name}", _cls)

__all__ = [
    "SCENARIOS",
    "VIEWS",
    "CooperativeNavigation",
    "MPEEnv",
    "MPEState",
    "PhysicalDeception",
    "PredatorPrey",
    "SimpleAdversary",
    "SimplePush",
    "SimpleReference",
    "SimpleSpeakerListener",
    "SimpleSpread",
    "SimpleTag",
    "TeamView",
    "from_mpe2",
]
