"""A greedy evaluation episode of a trained policy, rendered as an animated GIF (MPE and SMAC).

    python -m ignt_jax.train ... --render        # writes <run dir>/episode.gif (seed 0)
    python -m ignt_jax.evaluate RUN_DIR --gif episode.gif

or, in a notebook, ``write_episode_gif(config, env, params, "episode.gif")`` with one seed's
parameters (``jax.tree.map(lambda x: x[0], carry.learner.params)`` after ``train_seeds``, or
a loaded policy's ``policy.params``). Each agent executes its own greedy action, as in
decentralised evaluation. Frames come from ``envs.mpe.render`` or ``envs.smac.render``; each
frame's title shows the step and the return so far.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import Env
from envs.mpe.render import save_gif
from ignt_jax.algos import make_algorithm
from ignt_jax.config import Config
from ignt_jax.training.rollout import run_episodes_with_states


def renderer(env: Env):
    """The ``render_frames(env, states, returns=...)`` that draws ``env``: MPE worlds (or a
    team view of one) and SMAC maps; ``TypeError`` for anything else."""
    from envs.mpe.render import render_frames as mpe_frames
    from envs.mpe.render import world_of

    try:
        world_of(env)
        return mpe_frames
    except TypeError:
        pass
    from envs.smac.env import SMAC

    if isinstance(env, SMAC):
        from envs.smac.render import render_frames as smac_frames

        return smac_frames
    raise TypeError(f"render: expected an MPE or SMAC env, got {type(env).__name__}")


def check_renderable(env: Env) -> None:
    """Raise ``TypeError`` unless ``env`` can be rendered (an MPE world or view, a SMAC map)."""
    renderer(env)


def live_states(states, mask: np.ndarray) -> list:
    """One env's stacked states ``[T + 1, ...]`` -> a list: the state before every live step
    (``mask [T]``) and the one after the last."""
    live = int(np.sum(np.asarray(mask)))
    return [jax.tree.map(lambda x, t=t: np.asarray(x)[t], states) for t in range(live + 1)]


def returns_so_far(reward: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``[live + 1]``: the return before each live step and after the last (0 first)."""
    live = int(np.sum(np.asarray(mask)))
    return np.concatenate([[0.0], np.cumsum(np.asarray(reward, np.float64)[:live])])


def write_episode_gif(
    config: Config, env: Env, params, path: str | Path, seed: int = 0, fps: float = 10.0
) -> Path:
    """Run one greedy episode of ``params`` (one seed's) on ``env`` and write it to ``path``."""
    draw = renderer(env)
    algo = make_algorithm(config, env)
    episode, states = jax.jit(
        lambda p, key: run_episodes_with_states(
            env, algo.act, algo.init_hidden, p, key, 1, jnp.int32(0), False
        )
    )(params, jax.random.PRNGKey(seed))
    first = jax.device_get(jax.tree.map(lambda x: x[0], states))
    mask, reward = jax.device_get(episode.mask[0]), jax.device_get(episode.reward[0])
    frames = draw(env, live_states(first, mask), returns=returns_so_far(reward, mask))
    return save_gif(frames, path, fps=fps)
