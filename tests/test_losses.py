"""Algorithm losses on replayed batches: padded steps must not matter."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.config import Config
from tests.inline_envs import SMALL_NETS, CountdownEnv, learner_and_batch

SMALL = SMALL_NETS


def corrupt_padding(episodes):
    """Change everything a padded step holds (mask False): obs, state, rewards, actions."""
    pad_steps = ~episodes.mask  # [B, T]
    # obs[k] is padding when step k-1 is: obs[L] after the last real step is the final one.
    pad_obs = jnp.concatenate([jnp.zeros_like(pad_steps[:, :1]), pad_steps], axis=1)
    noise = lambda x, m: jnp.where(m.reshape(m.shape + (1,) * (x.ndim - m.ndim)), x + 7.0, x)  # noqa: E731
    return episodes.replace(
        obs=noise(episodes.obs, pad_obs),
        reward=jnp.where(pad_steps, 123.0, episodes.reward),
        actions=jnp.where(pad_steps[..., None], 1, episodes.actions),
        action_inputs=jnp.where(pad_steps[..., None, None], 0.5, episodes.action_inputs),
    )


@pytest.mark.parametrize(
    "algo",
    ["qtran", "fop", "qtran_ignt"]
    + [pytest.param(a, marks=pytest.mark.slow) for a in ("vdn", "qmix", "vdn_ignt", "fop_ignt")],
)
def test_losses_ignore_padded_steps(algo):
    env = CountdownEnv(max_steps=6, terminate_at=3)  # steps 3..5 are padding
    algo_fns, learner, episodes = learner_and_batch(Config(algo=algo, env="inline", **SMALL), env)
    assert not bool(episodes.mask[:, 3:].any())
    update = jax.jit(algo_fns.update)
    _, clean = update(learner, episodes, jax.random.PRNGKey(2), jnp.int32(0))
    _, dirty = update(learner, corrupt_padding(episodes), jax.random.PRNGKey(2), jnp.int32(0))
    for name in clean:
        np.testing.assert_allclose(clean[name], dirty[name], rtol=1e-5, atol=1e-6, err_msg=name)
