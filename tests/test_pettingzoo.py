"""The PettingZoo adapter passes PettingZoo's own parallel API test and keeps our numbers."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import envs
from envs.pettingzoo import ParallelEnvAdapter

CASES = [
    ("mpe:simple_spread", {}),
    ("mpe:simple_speaker_listener", {"continuous_actions": True}),
    ("mpe:simple_tag", {"num_good": 2}),
    ("mpe:predator_prey", {}),
    ("mpe:physical_deception", {"N": 4, "continuous_actions": True}),
]


@pytest.mark.parametrize(("name", "params"), CASES, ids=[c[0] + str(c[1]) for c in CASES])
def test_parallel_api(name, params):
    env = envs.make(name, **params)
    parallel_api_test(ParallelEnvAdapter(env, seed=0), num_cycles=60)


def test_true_sizes_names_and_episode_end():
    env = envs.make("mpe:simple_speaker_listener")
    pz = ParallelEnvAdapter(env, seed=1)
    assert pz.possible_agents == ["speaker_0", "listener_0"]
    assert pz.action_space("speaker_0").n == 3 and pz.action_space("listener_0").n == 5
    obs, infos = pz.reset(seed=3)
    assert obs["speaker_0"].shape == (3,) and obs["listener_0"].shape == (11,)
    assert infos["speaker_0"]["action_mask"].tolist() == [1, 1, 1]
    for t in range(env.max_steps):
        obs, rew, term, trunc, _ = pz.step({"speaker_0": 2, "listener_0": 1})
        assert rew["speaker_0"] == rew["listener_0"] < 0  # both get -|listener - goal|^2
        assert trunc["listener_0"] == (t == env.max_steps - 1) and not term["listener_0"]
    assert pz.agents == []
    assert pz.state().shape == (env.state_dim,)
    with pytest.raises(RuntimeError):
        pz.step({"speaker_0": 0, "listener_0": 0})


def test_same_seed_same_episode():
    env = envs.make("mpe:simple_adversary")
    a, b = ParallelEnvAdapter(env), ParallelEnvAdapter(env)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for agent in a.possible_agents:
        np.testing.assert_array_equal(oa[agent], ob[agent])
