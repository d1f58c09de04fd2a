"""MPE: bad input, action layouts, and the scripted opponents of the cooperative views."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.mpe import PhysicalDeception, PredatorPrey, SimpleAdversary, SimpleTag


# ----- bad input ----------------------------------------------------------------------------
def test_unknown_env_lists_valid_names():
    with pytest.raises(ValueError, match="mpe:simple_spread") as err:
        envs.make("mpe:simple_sprad")
    assert "mpe:predator_prey" in str(err.value)


def test_unknown_parameter_is_named():
    with pytest.raises(ValueError, match="num_agents") as err:
        envs.make("mpe:simple_spread", num_agents=3)
    assert "local_ratio" in str(err.value)  # lists the valid ones


@pytest.mark.parametrize(
    ("name", "params", "word"),
    [
        ("mpe:simple_spread", {"N": 0}, "N"),
        ("mpe:simple_spread", {"N": 2.5}, "N"),
        ("mpe:simple_spread", {"N": True}, "N"),
        ("mpe:simple_spread", {"local_ratio": 1.5}, "local_ratio"),
        ("mpe:simple_spread", {"max_cycles": 0}, "max_cycles"),
        ("mpe:simple_spread", {"continuous_actions": "yes"}, "continuous_actions"),
        ("mpe:simple_tag", {"num_good": 0}, "num_good"),
        ("mpe:simple_tag", {"num_adversaries": -1}, "num_adversaries"),
        ("mpe:simple_tag", {"num_obstacles": -1}, "num_obstacles"),
        ("mpe:simple_adversary", {"N": 0}, "N"),
        ("mpe:predator_prey", {"prey_policy": "hide"}, "prey_policy"),
        ("mpe:physical_deception", {"adversary_policy": "x"}, "adversary_policy"),
    ],
)
def test_bad_parameters(name, params, word):
    with pytest.raises(ValueError, match=word):
        envs.make(name, **params)


def test_policy_error_lists_choices():
    with pytest.raises(ValueError, match="'flee', 'random'"):
        envs.make("mpe:predator_prey", prey_policy="hide")


def test_wrong_action_shape_or_dtype():
    env = envs.make("mpe:simple_spread")
    _, state = env.reset(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        env.step(key, state, jnp.zeros((2,), jnp.int32))
    with pytest.raises(TypeError):
        env.step(key, state, jnp.zeros((3,), jnp.float32))
    cont = envs.make("mpe:simple_spread", continuous_actions=True)
    _, state = cont.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"\(3, 5\)"):
        cont.step(key, state, jnp.zeros((3, 4)))
    with pytest.raises(TypeError):
        cont.step(key, state, jnp.zeros((3, 5), jnp.int32))


# ----- action layouts -----------------------------------------------------------------------
def test_spaces_follow_mpe2():
    ref = envs.make("mpe:simple_reference")
    assert [s.n for s in ref.agent_action_spaces] == [50, 50]
    ref_c = envs.make("mpe:simple_reference", continuous_actions=True)
    assert [s.shape for s in ref_c.agent_action_spaces] == [(15,), (15,)]
    sl = envs.make("mpe:simple_speaker_listener")
    assert [s.n for s in sl.agent_action_spaces] == [3, 5]
    assert [s.shape[0] for s in sl.agent_observation_spaces] == [3, 11]
    _, state = sl.reset(jax.random.PRNGKey(0))
    avail = np.asarray(sl.avail_actions(state))
    assert avail.tolist() == [[True] * 3 + [False] * 2, [True] * 5]
    tag = envs.make("mpe:simple_tag", num_good=2)
    assert [s.shape[0] for s in tag.agent_observation_spaces] == [20, 20, 20, 18, 18]


def test_discrete_word_reaches_the_other_agent():
    """simple_reference: action = move + 5 * word; the other agent observes the word."""
    env = envs.make("mpe:simple_reference")
    _, state = env.reset(jax.random.PRNGKey(0))
    obs, state, *_ = env.step(jax.random.PRNGKey(1), state, jnp.array([2 + 5 * 7, 0 + 5 * 3]))
    assert np.argmax(obs[1, -10:]) == 7 and obs[1, -10:].sum() == 1  # agent 1 hears word 7
    assert np.argmax(obs[0, -10:]) == 3
    assert float(state.p_vel[0, 0]) > 0 and float(state.p_vel[1, 0]) == 0  # move 2 = +x


def test_continuous_actions_are_clipped_to_the_box():
    env = envs.make("mpe:simple_spread", continuous_actions=True)
    _, state = env.reset(jax.random.PRNGKey(0))
    a = jnp.array([[0.0, 0.0, 3.0, -2.0, 0.5]] * 3)
    clipped = jnp.clip(a, 0.0, 1.0)
    out_a = env.step(jax.random.PRNGKey(1), state, a)[1]
    out_c = env.step(jax.random.PRNGKey(1), state, clipped)[1]
    np.testing.assert_array_equal(out_a.p_vel, out_c.p_vel)
    np.testing.assert_allclose(out_a.p_vel[0], [0.5, 0.25])  # (1 - 0) * 5 * 0.1, (0.5 - 0) * 0.5


# ----- cooperative views and scripted opponents --------------------------------------------
def _rollout(env, batch, steps, team_action, key=0):
    """Run ``batch`` episodes with a constant team action; return p_pos over time [T+1, B, E, 2]."""
    keys = jax.random.split(jax.random.PRNGKey(key), batch)
    _, state = jax.vmap(env.reset)(keys)
    actions = jnp.full((batch, env.num_agents), team_action, jnp.int32)

    def body(state, t):
        ks = jax.vmap(jax.random.fold_in, (0, None))(keys, t)
        _, state, *_ = jax.vmap(env.step)(ks, state, actions)
        return state, state.p_pos

    _, traj = jax.lax.scan(body, state, jnp.arange(steps))
    return np.concatenate([np.asarray(state.p_pos)[None], np.asarray(traj)])


def _nearest_predator_distance(p_pos, a):
    prey, predators = p_pos[..., a, :], p_pos[..., :a, :]
    return np.linalg.norm(predators - prey[..., None, :], axis=-1).min(-1)


def test_flee_prey_gets_away_and_stays_in_the_arena():
    flee = PredatorPrey(prey_policy="flee")
    traj = _rollout(flee, 256, 10, team_action=0)  # predators stand still
    d = _nearest_predator_distance(traj, 3)
    # a standing prey would keep its distance exactly; cornered prey may lose a little
    assert np.mean(d[-1] > d[0]) > 0.75
    assert d[-1].mean() > d[0].mean() + 0.25
    rand = _rollout(PredatorPrey(prey_policy="random"), 256, 10, team_action=0)
    assert d[-1].mean() > _nearest_predator_distance(rand, 3)[-1].mean() + 0.1
    whole = _rollout(flee, 256, 25, team_action=0)
    inside = np.abs(whole[:, :, 3]).max(-1) < 1.0  # [T, B]
    # only prey shoved out by an obstacle they started in leave, and they come back
    assert inside[-1].mean() > 0.97 and inside.mean() > 0.97


def test_nearest_landmark_adversary_goes_to_the_crowded_landmark():
    env = PhysicalDeception(N=2)
    traj = _rollout(env, 256, 25, team_action=0)  # good agents stand still
    good, landmarks, adv = traj[:, :, 1:3], traj[:, :, 3:], traj[:, :, 0]
    centroid = good.mean(axis=2)
    k = np.argmin(np.linalg.norm(landmarks - centroid[:, :, None], axis=-1), axis=-1)[0]
    target = landmarks[0, np.arange(256), k]
    dist = np.linalg.norm(adv - target[None], axis=-1)
    assert np.mean(dist[-1] < 0.15) > 0.9
    assert np.all(dist[-1] <= dist[0] + 1e-6)


def test_views_slice_the_scenario():
    key = jax.random.PRNGKey(4)
    view, base = PredatorPrey(num_good=2), SimpleTag(num_good=2)
    obs_v, state = view.reset(key)
    obs_b, _ = base.reset(key)
    np.testing.assert_array_equal(obs_v, obs_b[:3])
    assert view.agent_names == ("adversary_0", "adversary_1", "adversary_2")
    assert view.global_state(state).shape == (base.state_dim,)
    _, state, reward, _, info = view.step(key, state, jnp.array([1, 2, 3]))
    assert info["agent_rewards"].shape == (3,) and info["opponent_rewards"].shape == (2,)
    assert float(reward) == pytest.approx(float(info["agent_rewards"].mean()))
    pd = PhysicalDeception(N=4)
    assert pd.num_agents == 4 and pd.obs_dim == SimpleAdversary(N=4).obs_dim == 18
    _, s = pd.reset(key)
    _, _, r, _, info = pd.step(key, s, jnp.zeros(4, jnp.int32))
    rewards = np.asarray(info["agent_rewards"])
    assert np.all(rewards == rewards[0]) and float(r) == pytest.approx(rewards[0])


def test_random_opponents_use_the_key():
    """Random prey: different step keys give different prey moves; flee ignores the key."""
    a = jnp.zeros(3, jnp.int32)
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    for policy, distinct in (("random", 5), ("flee", 1)):
        env = PredatorPrey(prey_policy=policy)
        _, s = env.reset(jax.random.PRNGKey(0))
        vel = jax.jit(jax.vmap(lambda k, env=env, s=s: env.step(k, s, a)[1].p_vel[3]))(keys)
        assert len({tuple(np.round(np.asarray(v), 6)) for v in vel}) == distinct
