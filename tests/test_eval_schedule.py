"""The greedy tests' schedule: at each multiple of ``eval_interval`` real env steps and at the
budget, as PyMARL's ``test_interval`` (``src/run.py`` lines 154 and 183), not after every chunk."""

import csv

import jax
import jax.numpy as jnp
import numpy as np

from ignt_jax.cli import chunk_rows, progress, run
from ignt_jax.config import Config
from ignt_jax.training.loop import evaluation_due, scheduled, train_seeds, vmap_seeds
from tests.inline_envs import CountdownEnv
from tests.test_train import SHORT_EPISODES

# Episodes of 3 steps, 2 per iteration, one iteration per chunk (``eval_interval`` 12 with a
# 6-step limit): every chunk takes 6 real env steps, and a test is due every other chunk.
SHORT = SHORT_EPISODES


def test_due_at_each_crossed_multiple_and_at_the_budget():
    config = Config(eval_interval=10, total_steps=100)
    start = jnp.array([0, 9, 10, 15, 38, 95, 97, 100, 108])
    end = jnp.array([9, 10, 19, 35, 41, 99, 103, 105, 121])
    # 0-9 crosses nothing; 9-10 reaches 10; 10-19 stays below 20; 15-35 crosses 20 and 30 (one
    # test); 38-41 crosses 40; 95-99 crosses nothing; 97-103 reaches the budget; past it,
    # 100-105 crosses no multiple and 108-121 crosses 110 and 120 (a seed that runs on tests on).
    expected = [False, True, False, True, True, False, True, False, True]
    assert np.asarray(evaluation_due(config, start, end)).tolist() == expected


def test_a_chunk_tests_only_where_due_and_training_does_not_depend_on_it():
    env = CountdownEnv(max_steps=6, terminate_at=3)
    _, sparse = train_seeds(Config(algo="vdn", env="inline", **SHORT), env)
    steps = [int(m["env_steps"][0]) for m in sparse]
    assert steps == [6, 12, 18, 24, 30, 36, 42]
    tested = [bool(m["evaluated"][0]) for m in sparse]
    assert tested == [False, True, False, True, False, True, True]  # 42: the budget's test
    for m, due in zip(sparse, tested):
        assert np.isfinite(m["eval_return"][0]) == due
    # eval_interval 1 keeps one iteration per chunk (make_plan) and tests after every chunk;
    # the training's numbers are the same, test or not (the evaluation key is split either way).
    _, dense = train_seeds(Config(algo="vdn", env="inline", **(SHORT | {"eval_interval": 1})), env)
    assert all(bool(m["evaluated"][0]) for m in dense)
    for a, b in zip(sparse, dense):
        for name in ("env_steps", "loss", "td_error_abs", "train_return"):
            np.testing.assert_array_equal(a[name], b[name])
    for m, n in zip(sparse, dense):
        if m["evaluated"][0]:
            np.testing.assert_array_equal(m["eval_return"], n["eval_return"])


class UnevenCountdownEnv(CountdownEnv):
    """Episodes end when agent 0 takes action 0 (or at the limit): their lengths, and so each
    seed's env steps per chunk, vary with the seed's exploration."""

    def step_env(self, key, state, actions):
        obs, state, reward, _, info = super().step_env(key, state, actions)
        return obs, state, reward, (state.time >= self.max_steps) | (actions[0] == 0), info


def test_a_seed_past_its_budget_goes_on_testing_at_the_multiples():
    config = Config(
        algo="vdn", env="inline", seeds=4, **(SHORT | {"eval_interval": 4, "total_steps": 24})
    )
    _, history = train_seeds(config, UnevenCountdownEnv(max_steps=6))
    steps = np.stack([m["env_steps"] for m in history])  # [chunks, seeds]
    tested = np.stack([m["evaluated"] for m in history])
    finite = np.stack([np.isfinite(m["eval_return"]) for m in history])
    np.testing.assert_array_equal(tested, finite)
    start = np.vstack([np.zeros((1, config.seeds), int), steps[:-1]])
    np.testing.assert_array_equal(tested, evaluation_due(config, start, steps))
    crossed = steps // config.eval_interval > start // config.eval_interval
    past = start >= config.total_steps
    assert (past & crossed).any()  # some seed ran on past its budget across a multiple...
    assert tested[past & crossed].all()  # ...and was tested there


def test_the_test_episodes_run_only_when_some_seed_is_due():
    calls = []

    def evaluate_fn():
        jax.debug.callback(lambda: calls.append(1))
        return {"eval_return": jnp.float32(5.0)}

    run_scheduled = jax.jit(vmap_seeds(lambda due: scheduled(due, evaluate_fn)))
    out = run_scheduled(jnp.array([False, False]))
    jax.effects_barrier()
    assert calls == [] and np.isnan(np.asarray(out["eval_return"])).all()
    out = run_scheduled(jnp.array([False, True]))
    jax.effects_barrier()
    assert calls  # one seed due: the branch ran
    assert np.isnan(out["eval_return"][0]) and out["eval_return"][1] == 5.0


def test_rows_leave_the_test_columns_empty_where_no_test_ran(tmp_path, capsys):
    metrics = {
        "env_steps": np.array([30, 36]),
        "loss": np.array([0.5, 0.25]),
        "eval_return": np.array([np.nan, 7.0]),
        "eval_win_rate": np.array([np.nan, 1.0]),
        "evaluated": np.array([False, True]),
    }
    rows = chunk_rows(metrics, [0, 1], 5, "vdn", has_win=True)
    assert rows[0] == {"algo": "vdn", "seed": 0, "chunk": 5, "env_steps": 30, "loss": 0.5}
    assert rows[1]["eval_return"] == 7.0 and rows[1]["eval_win_rate"] == 1.0
    assert "evaluated" not in rows[1]

    class Clock:
        def elapsed(self):
            return 1.0

        def eta(self, steps):
            return "?"

    progress(5, 40, metrics, Clock(), has_win=True)
    assert "eval return 7.00  win rate 1.00" in capsys.readouterr().out  # the tested seed's
    progress(6, 40, metrics | {"evaluated": np.array([False, False])}, Clock(), has_win=True)
    assert "eval return" not in capsys.readouterr().out


def test_the_cli_writes_every_chunk_and_the_tests_at_their_steps(tmp_path):
    import envs

    envs.register("test:countdown_schedule", lambda: CountdownEnv(max_steps=6, terminate_at=3))
    config = Config(algo="vdn", env="test:countdown_schedule", **SHORT)
    with open(run(config, tmp_path / "r", quiet=True) / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in rows] == [6 * k for k in range(8)]  # chunk 0 first
    tested = [int(r["env_steps"]) for r in rows if r["eval_return"]]
    assert tested == [0, 12, 24, 36, 42]  # the untrained level, each multiple of 12, the budget
