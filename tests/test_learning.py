"""Short learning runs with thresholds taken from measured runs."""

import jax
import jax.numpy as jnp
import numpy as np

import envs
from ignt_jax.config import preset
from ignt_jax.training.loop import train_seeds
from ignt_jax.training.rollout import run_episodes


def random_policy_return(env_name: str, episodes: int = 1024) -> float:
    env = envs.make(env_name)

    def act(params, hidden, obs, last_action, avail, key, t_env, explore):
        return jax.random.categorical(key, jnp.where(avail, 0.0, -jnp.inf), axis=-1), hidden

    ep = jax.jit(
        lambda key: run_episodes(
            env, act, lambda b: jnp.zeros((b, 1)), None, key, episodes, jnp.int32(0), True
        )
    )(jax.random.PRNGKey(0))
    return float(jnp.mean(ep.episode_return))


def test_default_run_improves_cooperative_navigation_over_random():
    """Measured: random policy -26.2 (1024 episodes, s.e. 0.25); the default vdn_ignt run
    (30k env steps, 2 seeds, the `mpe` preset) ends at a mean greedy return of -21.3 (seeds
    -22.3 and -20.4, 2026-12-16; -21.0 and -22.0 on earlier code). Threshold: random + 2.5."""
    config = preset(
        "mpe", algo="vdn_ignt", env="mpe:cooperative_navigation", seeds=2, total_steps=30_000
    )
    _, history = train_seeds(config)
    final = float(np.mean(history[-1]["eval_return"]))
    baseline = random_policy_return(config.env)
    assert baseline < -24.0
    assert final >= baseline + 2.5, (final, baseline)
