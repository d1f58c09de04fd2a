"""The env contract (docs/design.md §3) for every registered env, and the base-class rules
(flags, auto-reset, out-of-range actions) on a tiny inline env."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

import envs
from envs.core import AutoReset, Box, Discrete, Env

BATCH = 1024
ALL_NAMES = envs.names()
MPE_NAMES = [n for n in ALL_NAMES if n.startswith("mpe:")]


def test_mpe_family_registered():
    assert {
        "mpe:simple_spread",
        "mpe:simple_tag",
        "mpe:simple_adversary",
        "mpe:simple_reference",
        "mpe:simple_speaker_listener",
        "mpe:simple_push",
        "mpe:cooperative_navigation",
        "mpe:predator_prey",
        "mpe:physical_deception",
    } <= set(MPE_NAMES)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_jit_vmap_shapes(name):
    env = AutoReset(envs.make(name))
    n = env.num_agents
    keys = jax.random.split(jax.random.PRNGKey(0), BATCH)

    @jax.jit
    def run(keys):
        """reset, random actions, one auto-reset step, global state and masks: one compile."""
        obs0, state0 = jax.vmap(env.reset)(keys)
        actions = jax.vmap(env.sample_actions)(keys, state0)
        stepped = jax.vmap(env.step)(keys, state0, actions)
        state = stepped[1]
        return (
            obs0,
            state0,
            actions,
            stepped,
            jax.vmap(env.global_state)(state),
            jax.vmap(env.avail_actions)(state),
        )

    obs0, state0, actions, (obs, _, reward, done, info), gs, avail = run(keys)
    assert obs0.shape == (BATCH, n, env.obs_dim) and obs0.dtype == jnp.float32
    assert state0.time.shape == (BATCH,) and jnp.issubdtype(state0.time.dtype, jnp.integer)
    assert obs.shape == (BATCH, n, env.obs_dim) and obs.dtype == jnp.float32
    assert reward.shape == (BATCH,) and reward.dtype == jnp.float32
    for flag in (done, info["terminated"], info["truncated"]):
        assert flag.shape == (BATCH,) and flag.dtype == jnp.bool_
    assert info["agent_rewards"].shape == (BATCH, n)
    assert info["final_obs"].shape == obs.shape
    assert bool(jnp.isfinite(obs).all()) and bool(jnp.isfinite(reward).all())
    assert gs.shape == (BATCH, env.state_dim)
    assert avail.dtype == jnp.bool_
    if env.discrete:
        assert avail.shape == (BATCH, n, env.n_actions)
        # every agent has a legal action; padding beyond an agent's true count is unavailable
        assert bool(avail.any(-1).all())
        sizes = env.action_sizes
        pad = np.arange(env.n_actions)[None, :] >= sizes[:, None]
        assert not bool(avail[:, pad].any())
        assert bool((actions < jnp.asarray(sizes)).all())
    else:
        assert actions.shape == (BATCH, n, env.action_dim)
    assert len(env.agent_observation_spaces) == n == len(env.agent_action_spaces)
    assert env.obs_dim == max(s.shape[0] for s in env.agent_observation_spaces)


# the raw scenarios' flags are compared with MPE2's at every step in test_mpe_parity.py
@pytest.mark.parametrize(
    "name", ["mpe:cooperative_navigation", "mpe:predator_prey", "mpe:physical_deception"]
)
def test_mpe_episode_is_truncated_at_max_steps(name):
    env = envs.make(name)
    assert env.max_steps == 25  # MPE2's max_cycles; not JaxMARL's 26
    _, state = env.reset(jax.random.PRNGKey(1))

    @jax.jit
    def step(key, state):
        return env.step(key, state, env.sample_actions(jax.random.fold_in(key, 1), state))

    for t in range(env.max_steps):
        _, state, _, done, info = step(jax.random.PRNGKey(t), state)
        assert bool(done) == (t == env.max_steps - 1)
        assert not bool(info["terminated"])
    assert bool(info["truncated"])


# ----- a tiny inline env for the base-class and AutoReset contract ---------------------------
@struct.dataclass
class WalkState:
    pos: jax.Array
    last_action: jax.Array
    time: jax.Array


class Walk(Env):
    """One agent on a line from 0; action 0/1/2 moves -1/0/+1; reaching +2 terminates;
    ``max_steps`` truncates. Observation = [pos, time]."""

    num_agents = 1

    def __init__(self, max_steps: int = 4):
        self.max_steps = max_steps

    agent_observation_spaces = (Box(-np.inf, np.inf, (2,)),)
    agent_action_spaces = (Discrete(3),)
    state_dim = 2

    def _obs(self, s):
        return jnp.stack([s.pos, s.time]).astype(jnp.float32)[None]

    def reset_env(self, key):
        s = WalkState(
            pos=jnp.zeros((), jnp.int32),
            last_action=jnp.zeros((), jnp.int32),
            time=jnp.zeros((), jnp.int32),
        )
        return self._obs(s), s

    def step_env(self, key, state, actions):
        pos = state.pos + actions[0] - 1
        s = WalkState(pos=pos, last_action=actions[0], time=state.time + 1)
        return self._obs(s), s, pos.astype(jnp.float32), pos >= 2, {"agent_rewards": pos[None]}

    def global_state(self, state):
        return self._obs(state)[0]


def test_terminated_and_truncated_kept_apart():
    env = Walk(max_steps=4)
    _, s = env.reset(jax.random.PRNGKey(0))
    flags = []
    for a in [2, 2]:  # reaches +2 at step 2: a true end
        _, s, _, done, info = env.step(jax.random.PRNGKey(0), s, jnp.array([a]))
        flags.append((bool(done), bool(info["terminated"]), bool(info["truncated"])))
    assert flags == [(False, False, False), (True, True, False)]
    _, s = env.reset(jax.random.PRNGKey(0))
    for _ in range(4):  # stays: the time limit
        _, s, _, done, info = env.step(jax.random.PRNGKey(0), s, jnp.array([1]))
    assert bool(done) and bool(info["truncated"]) and not bool(info["terminated"])
    # both at the last step: it is a true end, not a truncation
    env = Walk(max_steps=2)
    _, s = env.reset(jax.random.PRNGKey(0))
    for _ in range(2):
        _, s, _, done, info = env.step(jax.random.PRNGKey(0), s, jnp.array([2]))
    assert bool(info["terminated"]) and not bool(info["truncated"])


def test_out_of_range_discrete_actions_are_clipped():
    env = Walk()
    _, s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    _, s1, _, _, _ = step(jax.random.PRNGKey(0), s, jnp.array([99]))
    assert int(s1.last_action) == 2 and int(s1.pos) == 1
    _, s2, _, _, _ = step(jax.random.PRNGKey(0), s, jnp.array([-5]))
    assert int(s2.last_action) == 0 and int(s2.pos) == -1


@pytest.mark.parametrize(
    "actions",
    [
        np.array([2**32], np.int64),  # wraps to 0 if cast to int32 before the clip
        np.array([2**32 + 1], np.int64),  # wraps to 1
        np.array([2**64 - 1], np.uint64),
        np.array([2**31], np.uint32),  # a negative int32 if cast first
        jnp.array([2**31], jnp.uint32),
        np.array([127], np.int8),
        [2**40],  # a Python list: numpy makes it int64
    ],
    ids=lambda a: f"{type(a).__name__}-{np.asarray(a).dtype}:{np.asarray(a)[0]}",
)
def test_huge_integer_actions_clip_to_the_top_action_whatever_the_dtype(actions):
    env = Walk()
    _, s = env.reset(jax.random.PRNGKey(0))
    _, s1, _, _, _ = env.step(jax.random.PRNGKey(0), s, actions)
    top = env.agent_action_spaces[0].n - 1
    assert int(s1.last_action) == top and int(s1.pos) == top - 1


@pytest.mark.parametrize("dtype", [np.int64, np.int16, np.int8])
def test_very_negative_integer_actions_clip_to_action_0(dtype):
    env = Walk()
    _, s = env.reset(jax.random.PRNGKey(0))
    low = np.iinfo(dtype).min  # int64's is 0 modulo 2**32: action 0 by luck if wrapped
    for a in (low, low + 2, -1):
        _, s1, _, _, _ = env.step(jax.random.PRNGKey(0), s, np.array([a], dtype))
        assert int(s1.last_action) == 0


@struct.dataclass
class SlideState:
    received: jax.Array  # the actions step_env was given
    time: jax.Array


class Slide(Env):
    """Two agents with boxes ``[-1, 2]^2`` and ``[0.5, 1]^1`` (padded to width 2); ``step_env``
    records the actions it receives and returns them as the observation."""

    num_agents = 2
    max_steps = 5
    agent_observation_spaces = (Box(-np.inf, np.inf, (2,)),) * 2
    agent_action_spaces = (Box(-1.0, 2.0, (2,)), Box(0.5, 1.0, (1,)))
    state_dim = 4

    def reset_env(self, key):
        s = SlideState(received=jnp.zeros((2, 2)), time=jnp.zeros((), jnp.int32))
        return s.received, s

    def step_env(self, key, state, actions):
        s = SlideState(received=actions, time=state.time + 1)
        return actions, s, jnp.sum(actions), jnp.bool_(False), {"agent_rewards": actions[:, 0]}

    def global_state(self, state):
        return state.received.reshape(-1)


def test_non_finite_continuous_actions_follow_one_rule():
    """NaN -> 0 then into the box; +-inf -> the box's bound; out of the box -> clipped;
    padding -> 0: what ``step_env`` receives is finite and inside each agent's box."""
    env = Slide()
    _, s = env.reset(jax.random.PRNGKey(0))
    nan, inf = np.nan, np.inf
    sent = np.array([[nan, inf], [nan, nan]], np.float32)  # agent 1's 2nd entry is padding
    # agent 0's box holds 0; agent 1's [0.5, 1] does not: its NaN goes to the nearest point
    expected = np.array([[0.0, 2.0], [0.5, 0.0]], np.float32)
    for step in (env.step, jax.jit(env.step)):
        obs, s1, reward, _, _ = step(jax.random.PRNGKey(0), s, sent)
        np.testing.assert_array_equal(s1.received, expected)
        np.testing.assert_array_equal(obs, expected)
        assert float(reward) == float(expected.sum())
    sent = np.array([[-inf, 7.5], [-inf, inf]], np.float64)  # float64 host input too
    _, s1, _, _, _ = env.step(jax.random.PRNGKey(0), s, sent)
    np.testing.assert_array_equal(s1.received, [[-1.0, 2.0], [0.5, 0.0]])
    inside = np.array([[-0.25, 1.5], [0.75, 0.0]], np.float32)  # finite, in range: unchanged
    _, s1, _, _, _ = env.step(jax.random.PRNGKey(0), s, inside)
    np.testing.assert_array_equal(s1.received, inside)


def test_mpe_non_finite_continuous_actions_step_as_their_rule_image():
    """MPE (continuous, boxes [0, 1]): a NaN action steps exactly as 0 and +-inf as the
    bounds, so observations stay finite (they went NaN before the rule)."""
    env = envs.make("mpe:simple_spread", continuous_actions=True)
    _, s = env.reset(jax.random.PRNGKey(2))
    step = jax.jit(env.step)
    key = jax.random.PRNGKey(3)
    shape = (env.num_agents, env.action_dim)
    col = np.arange(env.action_dim)[None, :]
    sent = np.where(col % 3 == 0, np.nan, np.where(col % 3 == 1, np.inf, -np.inf))
    image = np.where(col % 3 == 1, 1.0, 0.0)  # NaN -> 0, +inf -> 1, -inf -> 0
    got = step(key, s, np.broadcast_to(sent, shape).astype(np.float32))
    want = step(key, s, np.broadcast_to(image, shape).astype(np.float32))
    assert np.all(np.isfinite(np.asarray(got[0])))
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_wrong_action_shape_or_dtype_is_an_error():
    env = Walk()
    _, s = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError):
        env.step(jax.random.PRNGKey(0), s, jnp.array([1, 1]))
    with pytest.raises(TypeError):
        env.step(jax.random.PRNGKey(0), s, jnp.array([1.0]))
    with pytest.raises(TypeError):
        env.step(jax.random.PRNGKey(0), s, np.array([True]))
    env = Slide()
    _, s = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(TypeError):
        env.step(jax.random.PRNGKey(0), s, np.zeros((2, 2), np.int32))
    with pytest.raises(ValueError):
        env.step(jax.random.PRNGKey(0), s, np.zeros((2, 1), np.float32))


def test_auto_reset_returns_final_obs_and_resets():
    env = AutoReset(Walk(max_steps=3))
    obs, s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    _, s, _, done, info = step(jax.random.PRNGKey(1), s, jnp.array([2]))
    assert not bool(done)
    np.testing.assert_array_equal(info["final_obs"], [[1.0, 1.0]])  # equals obs when not done
    obs, s, reward, done, info = step(jax.random.PRNGKey(2), s, jnp.array([2]))
    assert bool(done) and bool(info["terminated"]) and not bool(info["truncated"])
    np.testing.assert_array_equal(info["final_obs"], [[2.0, 2.0]])  # the true last obs
    np.testing.assert_array_equal(info["final_global_state"], [2.0, 2.0])
    np.testing.assert_array_equal(obs, [[0.0, 0.0]])  # a fresh episode
    assert int(s.time) == 0 and int(s.pos) == 0
    assert float(reward) == 2.0  # the reward of the finishing step is kept
    # truncation path under vmap: three envs, different actions
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    _, s = jax.vmap(env.reset)(keys)
    vstep = jax.jit(jax.vmap(env.step))
    for _ in range(3):
        obs, s, _, done, info = vstep(keys, s, jnp.array([[1], [0], [1]]))
    assert done.tolist() == [True, True, True]
    assert info["truncated"].tolist() == [True, True, True]
    np.testing.assert_array_equal(info["final_obs"][:, 0, 0], [0.0, -3.0, 0.0])
    assert s.time.tolist() == [0, 0, 0]
