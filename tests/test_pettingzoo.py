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


def _first_step(pz: ParallelEnvAdapter, actions: dict) -> dict:
    pz.reset(seed=5)
    return pz.step(actions)[0]


@pytest.mark.parametrize("bad", [99, 5, -1, 2.7, 2.0, "1", None, np.array([1]), np.float32(1)])
def test_discrete_actions_outside_the_space_raise(bad):
    """Discrete(5): anything ``Discrete(5).contains`` refuses raises, naming the agent; the
    episode does not advance, so the next valid step is the same as a fresh one."""
    env = envs.make("mpe:simple_spread")
    pz = ParallelEnvAdapter(env, seed=0)
    pz.reset(seed=5)
    first = pz.possible_agents[0]
    assert pz.action_space(first).n == 5
    good = dict.fromkeys(pz.possible_agents, 1)
    with pytest.raises(ValueError, match=f"{first}.*not in its action space"):
        pz.step({**good, first: bad})
    fresh = _first_step(ParallelEnvAdapter(env, seed=0), good)
    for agent, obs in pz.step(good)[0].items():
        np.testing.assert_array_equal(obs, fresh[agent])


def test_discrete_integer_types_in_range_are_accepted():
    env = envs.make("mpe:simple_spread")
    want = _first_step(ParallelEnvAdapter(env, seed=0), dict.fromkeys(env.agent_names, 3))
    for three in (np.int64(3), np.int32(3), np.array(3)):
        pz = ParallelEnvAdapter(env, seed=0)
        got = _first_step(pz, dict.fromkeys(pz.possible_agents, three))
        for agent in want:
            np.testing.assert_array_equal(got[agent], want[agent])


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(4),
        np.zeros((1, 5)),
        np.full(5, np.nan),
        np.array([0.5, np.nan, 0, 0, 0]),
        np.array(["a"] * 5),
        "abcde",
        [0.1] * 6,
    ],
    ids=["short", "2-D", "all-nan", "one-nan", "strings", "str", "long-list"],
)
def test_box_actions_of_wrong_shape_type_or_nan_raise(bad):
    env = envs.make("mpe:simple_spread", continuous_actions=True)
    pz = ParallelEnvAdapter(env, seed=0)
    pz.reset(seed=5)
    first = pz.possible_agents[0]
    assert pz.action_space(first).shape == (5,)
    good = {a: np.full(5, 0.5, np.float32) for a in pz.possible_agents}
    with pytest.raises(ValueError, match=first):
        pz.step({**good, first: bad})


def test_box_actions_outside_the_box_are_clipped_with_a_warning():
    """As MPE2's ClipOutOfBoundsWrapper: out of [0, 1] (finite or inf) acts as its clip."""
    env = envs.make("mpe:simple_spread", continuous_actions=True)
    agents = env.agent_names
    wild = np.array([2.0, -1.0, np.inf, -np.inf, 0.25])
    clipped = np.array([1.0, 0.0, 1.0, 0.0, 0.25], np.float32)
    pz = ParallelEnvAdapter(env, seed=0)
    with pytest.warns(RuntimeWarning, match="clipped"):
        got = _first_step(pz, dict.fromkeys(agents, wild))
    want = _first_step(ParallelEnvAdapter(env, seed=0), dict.fromkeys(agents, clipped))
    for agent in agents:
        np.testing.assert_array_equal(got[agent], want[agent])


def test_actions_for_unknown_agents_raise():
    env = envs.make("mpe:simple_spread")
    pz = ParallelEnvAdapter(env, seed=0)
    pz.reset(seed=5)
    with pytest.raises(ValueError, match="not live"):
        pz.step({**dict.fromkeys(pz.possible_agents, 0), "agent_99": 0})
