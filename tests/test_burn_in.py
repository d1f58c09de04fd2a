"""``burn_in_episodes``: updates wait until the replay holds that many episodes (the FOP
release's ``burn_in_period``, ``src/components/episode_buffer.py`` lines 232-233)."""

from ignt_jax.config import Config
from ignt_jax.training.loop import train_seeds
from tests.inline_envs import CountdownEnv
from tests.test_train import SHORT_EPISODES


def test_burn_in_holds_updates_back_until_the_replay_holds_that_many_episodes():
    def updates_per_chunk(**overrides):
        config = Config(algo="vdn", env="inline", **(SHORT_EPISODES | overrides))
        _, history = train_seeds(config, CountdownEnv(max_steps=6, terminate_at=3))
        return [int(m["updates"][0]) for m in history]

    # Two episodes per chunk; with a burn-in of 7 the replay first holds 7 (8) after chunk 4.
    assert updates_per_chunk(burn_in_episodes=7) == [0, 0, 0, 1, 2, 3, 4]
