"""MPE episode renders: frames, GIFs, and the driver's ``--render``."""

import jax
import numpy as np
import pytest
from PIL import Image

import envs
from envs.mpe.render import (
    ADVERSARY_COLOR,
    AGENT_COLOR,
    GOAL_COLOR,
    episode_states,
    render_frames,
    save_gif,
)
from ignt_jax.config import Config
from ignt_jax.train import main, run


def random_states(env, steps: int, seed: int = 0):
    """One env's states ``[steps + 1, ...]`` under random actions."""
    obs, state = env.reset(jax.random.PRNGKey(seed))
    del obs
    states = [state]
    for key in jax.random.split(jax.random.PRNGKey(seed + 1), steps):
        key_act, key_step = jax.random.split(key)
        _, state, _, _, _ = env.step(key_step, state, env.sample_actions(key_act, state))
        states.append(state)
    return jax.tree.map(lambda *xs: np.stack(xs), *states)


def pixels_of(frame: np.ndarray, color) -> int:
    target = np.round(np.asarray(color) * 255)
    return int(np.sum(np.all(np.abs(frame.astype(float) - target) <= 2, axis=-1)))


def test_frames_show_each_kind_of_entity():
    env = envs.make("mpe:simple_adversary")  # one adversary, two good agents, a goal landmark
    frames = render_frames(env, episode_states(random_states(env, 3)))
    assert len(frames) == 4
    assert frames[0].shape == (320, 320, 3) and frames[0].dtype == np.uint8
    for color in (AGENT_COLOR, ADVERSARY_COLOR, GOAL_COLOR):
        assert pixels_of(frames[0], color) > 20, color
    spread = envs.make("mpe:simple_spread")  # no adversaries, no goals
    plain = render_frames(spread, episode_states(random_states(spread, 1)))[0]
    assert pixels_of(plain, AGENT_COLOR) > 20
    assert pixels_of(plain, ADVERSARY_COLOR) == 0 and pixels_of(plain, GOAL_COLOR) == 0


def test_moving_agents_change_the_frames():
    env = envs.make("mpe:simple_spread")
    frames = render_frames(env, episode_states(random_states(env, 10)))
    assert np.any(frames[0] != frames[-1])


def test_mask_keeps_the_live_steps_and_the_final_state():
    env = envs.make("mpe:simple_spread")
    states = random_states(env, 5)
    kept = episode_states(states, mask=np.array([True, True, True, False, False]))
    assert len(kept) == 4
    np.testing.assert_array_equal(kept[-1].p_pos, states.p_pos[3])
    with pytest.raises(ValueError, match="live steps"):
        episode_states(states, mask=np.ones(9, bool))


def test_gif_round_trip(tmp_path):
    frames = [np.full((8, 8, 3), v, np.uint8) for v in (0, 120, 250)]
    path = save_gif(frames, tmp_path / "a.gif", fps=5)
    with Image.open(path) as gif:
        assert gif.n_frames == 3
        assert gif.info["duration"] == 200
    with pytest.raises(ValueError, match="no frames"):
        save_gif([], tmp_path / "b.gif")


def test_non_mpe_env_is_refused():
    with pytest.raises(TypeError, match="expected an MPE env"):
        render_frames(envs.make("games:matrix"), [])
    assert main(["--algo", "vdn", "--env", "games:matrix", "--render", "--quiet"]) == 2


def test_driver_writes_a_greedy_episode_of_the_trained_policy(tmp_path):
    config = Config(
        algo="vdn",
        env="mpe:predator_prey",  # a team view: scripted prey are drawn too
        n_envs=2,
        batch_size=2,
        buffer_size=4,
        eval_interval=50,
        eval_episodes=1,
        total_steps=50,
        hidden_dim=8,
    )
    out = run(config, tmp_path / "r", quiet=True, render=True)
    with Image.open(out / "episode.gif") as gif:
        assert gif.n_frames == envs.make("mpe:predator_prey").max_steps + 1
