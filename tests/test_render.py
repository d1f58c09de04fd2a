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


def test_mpe_scale_is_fixed_whatever_else_the_episode_holds():
    """A frame depends only on its own state: the same state draws the same pixels in an
    episode where an agent flies far away (a per-episode camera would zoom out)."""
    env = envs.make("mpe:simple_spread")
    states = episode_states(random_states(env, 2))
    p_pos = np.array(states[1].p_pos)
    p_pos[0] = (9.0, 9.0)
    far = states[1].replace(p_pos=p_pos)
    alone = render_frames(env, [states[0]])[0]
    with_far = render_frames(env, [states[0], far])
    np.testing.assert_array_equal(alone[40:], with_far[0][40:])  # below the title
    # the agent beyond the arena is still shown (an edge marker in its colour)
    assert pixels_of(with_far[1], AGENT_COLOR) > 0


def test_mpe_title_shows_the_return_so_far():
    env = envs.make("mpe:simple_spread")
    state = episode_states(random_states(env, 1))[:1]
    a = render_frames(env, state, returns=[0.0])[0]
    b = render_frames(env, state, returns=[-12.5])[0]
    rows = np.flatnonzero(np.any(a != b, axis=(1, 2)))
    assert rows.size and rows.max() < 40  # only the title differs


# ----- SMAC
def smac_states(env, steps: int = 1):
    obs, state = env.reset(jax.random.PRNGKey(0))
    del obs
    states = [state]
    for key in jax.random.split(jax.random.PRNGKey(1), steps):
        _, state, _, _, _ = env.step(key, state, env.sample_actions(key, state))
        states.append(state)
    return [jax.tree.map(np.asarray, s) for s in states]


def test_smac_frames_show_teams_bars_deaths_and_attacks():
    from envs.smac.render import ALLY_COLOR, ENEMY_COLOR, HEALTH_COLOR, SHIELD_COLOR
    from envs.smac.render import render_frames as smac_frames
    from envs.smac.world import ORDER_ATTACK

    env = envs.make("smac:3s_vs_5z")  # stalkers (shields) against zealots
    start = smac_states(env, 0)[0]
    frame = smac_frames(env, [start])[0]
    assert frame.shape == (480, 480, 3)
    for color in (ALLY_COLOR, ENEMY_COLOR, HEALTH_COLOR, SHIELD_COLOR):
        assert pixels_of(frame, color) > 10, color
    world = start.world
    # Half of every unit's health: about half the green of the bars.
    half = start.replace(world=world.replace(health=world.health / 2))
    green = pixels_of(frame, HEALTH_COLOR)
    assert 0.3 * green < pixels_of(smac_frames(env, [half])[0], HEALTH_COLOR) < 0.7 * green
    # A dead stalker: one blue marker fewer, a grey cross instead.
    dead = start.replace(world=world.replace(health=world.health.copy()))
    dead.world.health[0] = 0.0
    blue = pixels_of(frame, ALLY_COLOR)
    assert pixels_of(smac_frames(env, [dead])[0], ALLY_COLOR) < 0.8 * blue
    # Stalker 0 attacks enemy 3 (unit 6): a blue line across the gap between the teams.
    order, target = world.order.copy(), world.target.copy()
    order[0], target[0] = ORDER_ATTACK, env.num_agents + 3
    attack = start.replace(world=world.replace(order=order, target=target))
    changed = np.any(smac_frames(env, [attack])[0] != frame, axis=-1)
    drawn = smac_frames(env, [attack])[0][changed].astype(int)
    bluish = drawn[:, 2] > drawn[:, 0] + 50  # the attacker's team colour, antialiased
    assert bluish.sum() > 100 and bluish.mean() > 0.5  # a line, not a dot, and blue


def test_a_smac_episode_gif_from_a_saved_policy(tmp_path):
    from ignt_jax.algos import make_algorithm
    from ignt_jax.episode_gif import check_renderable, write_episode_gif

    config = Config(algo="vdn", env="smac:3s_vs_5z", hidden_dim=8)
    env = envs.make(config.env)
    check_renderable(env)
    params = make_algorithm(config, env).init(jax.random.PRNGKey(0)).params
    path = write_episode_gif(config, env, {"agent": params["agent"]}, tmp_path / "smac.gif")
    with Image.open(path) as gif:
        assert 2 <= gif.n_frames <= env.max_steps + 1
        assert gif.size == (480, 480)
    with pytest.raises(TypeError, match="MPE or SMAC"):
        check_renderable(envs.make("games:matrix"))
