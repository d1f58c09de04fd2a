"""A greedy evaluation episode of a trained policy, rendered as an animated GIF (MPE envs).

    python -m ignt_jax.train ... --render        # writes <run dir>/episode.gif (seed 0)

or, in a notebook, ``write_episode_gif(config, env, params, "episode.gif")`` with one seed's
parameters (``jax.tree.map(lambda x: x[0], carry.learner.params)`` after ``train_seeds``).
Each agent executes its own greedy action, as in decentralised evaluation.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

from envs.core import Env
from envs.mpe.render import episode_states, render_frames, save_gif, world_of
from ignt_jax.algos.registry import make_algorithm
from ignt_jax.config import Config
from ignt_jax.rollout import run_episodes_with_states


def check_renderable(env: Env) -> None:
    """Raise ``TypeError`` unless ``env`` is an MPE world (or a team view of one)."""
    world_of(env)


def write_episode_gif(
    config: Config, env: Env, params, path: str | Path, seed: int = 0, fps: float = 10.0
) -> Path:
    """Run one greedy episode of ``params`` (one seed's) on ``env`` and write it to ``path``."""
    check_renderable(env)
    algo = make_algorithm(config, env)
    episode, states = jax.jit(
        lambda p, key: run_episodes_with_states(
            env, algo.act, algo.init_hidden, p, key, 1, jnp.int32(0), False
        )
    )(params, jax.random.PRNGKey(seed))
    first = jax.device_get(jax.tree.map(lambda x: x[0], states))
    frames = render_frames(env, episode_states(first, jax.device_get(episode.mask[0])))
    return save_gif(frames, path, fps=fps)
