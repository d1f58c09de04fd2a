"""The training framework: determinism, seed sweeps, resume, NaN stops, the CLI's outputs."""

import csv
import dataclasses
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ignt_jax.cli import TrainingDiverged, check_finite, check_loss_bound, run
from ignt_jax.config import ALGOS, Config, ConfigError
from ignt_jax.training.loop import train_seeds

# A tiny run: 2-agent spread, 2 envs x 25 steps per iteration, 2 iterations per chunk.
TINY = dict(
    env="mpe:simple_spread",
    env_params={"N": 2},
    n_envs=2,
    batch_size=4,
    buffer_size=16,
    eval_interval=100,
    eval_episodes=2,
    total_steps=200,
    target_update_interval=4,
    hidden_dim=16,
    transform_hidden=16,
)


def read_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def run_chunks(config: Config, n_chunks: int):
    return train_seeds(config, n_chunks=n_chunks)[1]


@pytest.fixture(scope="module")
def two_seed_metrics():
    return run_chunks(Config(algo="vdn_ignt", seeds=2, seed=3, **TINY), 2)


def test_same_seed_same_metrics_bit_for_bit(two_seed_metrics):
    again = run_chunks(Config(algo="vdn_ignt", seeds=2, seed=3, **TINY), 2)
    for a, b in zip(two_seed_metrics, again):
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_seed_k_of_a_sweep_equals_a_single_run_with_seed_k(two_seed_metrics):
    single = run_chunks(Config(algo="vdn_ignt", seeds=1, seed=4, **TINY), 2)
    for swept, alone in zip(two_seed_metrics, single):
        for name in ("eval_return", "train_return", "loss", "critic_loss", "env_steps"):
            np.testing.assert_allclose(swept[name][1], alone[name][0], rtol=1e-5, err_msg=name)
    # ... and the two seeds of the sweep really differ.
    assert two_seed_metrics[-1]["train_return"][0] != two_seed_metrics[-1]["train_return"][1]


def test_resume_reaches_the_same_final_metrics(tmp_path):
    config = Config(algo="vdn", seeds=2, **TINY)
    straight = run(config, tmp_path / "straight", quiet=True)
    interrupted = tmp_path / "interrupted"
    run(config, interrupted, quiet=True, stop_after=1)
    # The checkpoint holds the replay's filled slots only: 2 iterations x 2 envs = 4 of 16.
    (ckpt,) = (interrupted / "checkpoints").glob("*.msgpack")
    sidecar = json.loads(ckpt.with_suffix(".json").read_text())
    assert sidecar["metadata"]["buffer_filled"] == 4
    run(config, interrupted, resume=True, quiet=True)
    a, b = read_rows(straight), read_rows(interrupted)
    assert len(a) == len(b) == 6  # 2 seeds x 3 evaluations (step 0 too), no duplicated rows
    for ra, rb in zip(a, b):
        assert ra == rb


def test_a_resumed_run_names_the_preset_it_started_from(tmp_path, capsys):
    from ignt_jax.cli import main
    from ignt_jax.io.checkpoint import list_checkpoints, load_metadata

    out = tmp_path / "r"
    run(Config(algo="vdn", seeds=2, **TINY), out, quiet=True, stop_after=1, preset="pymarl")
    capsys.readouterr()
    assert main(["--resume", str(out)]) == 0
    said = capsys.readouterr().out.splitlines()
    assert said[0].startswith("resuming vdn on mpe:simple_spread {'N': 2} (preset: pymarl), ")
    # The resumed run's own checkpoint keeps the record for the next resume.
    step, newest = list_checkpoints(out / "checkpoints")[-1]
    assert step == 2 and load_metadata(newest)["preset"] == "pymarl"


def test_resume_accepts_a_run_saved_before_a_config_field_existed(tmp_path):
    config = Config(algo="vdn", **TINY)
    out = tmp_path / "r"
    run(config, out, quiet=True, stop_after=1)
    (sidecar,) = (out / "checkpoints").glob("*.json")
    saved = json.loads(sidecar.read_text())
    del saved["metadata"]["config"]["length_buckets"]  # as written before the field existed
    sidecar.write_text(json.dumps(saved))
    run(config, out, resume=True, quiet=True)
    assert [r["chunk"] for r in read_rows(out)] == ["0", "1", "2"]
    with pytest.raises(ConfigError, match=r"gamma: 0\.99 -> 0\.9"):
        run(config.replace(gamma=0.9), out, resume=True, quiet=True)


def test_run_directory_contents(tmp_path, capsys, two_seed_metrics):
    tb = importlib.util.find_spec("tensorboardX") is not None  # an optional extra
    config = Config(algo="vdn_ignt", seeds=2, seed=3, **TINY)
    out = run(config, tmp_path / "r", preset="test", tensorboard=tb)
    said = capsys.readouterr().out.splitlines()
    assert said[0] == (
        "training vdn_ignt on mpe:simple_spread {'N': 2} (preset: test), seeds 3-4, 200 env "
        "steps per seed"
    )
    assert said[1] == f"run directory: {out.resolve()}"
    assert said[2].startswith("compiling")
    assert said[4].startswith("untrained policy: eval return ")
    assert "env steps 100/200" in said[5] and "ETA" in said[5] and "win rate" not in said[5]
    assert "env steps 200/200" in said[6] and "ETA 0s" in said[6]
    assert json.loads((out / "config.json").read_text()) == json.loads(json.dumps(config.to_dict()))
    rows = read_rows(out)
    assert {"seed", "env_steps", "eval_return"} <= set(rows[0])
    assert "eval_win_rate" not in rows[0]  # MPE has no wins
    assert [int(r["seed"]) for r in rows] == [3, 4, 3, 4, 3, 4]
    assert [int(r["env_steps"]) for r in rows] == [0, 0, 100, 100, 200, 200]
    # Chunk 0: the untrained policy's greedy level, training metrics blank; it equals the
    # evaluation of the initial parameters, taken with a key folded from the carry's.
    untrained = _untrained_evaluation(config)
    for k, row in enumerate(rows[:2]):
        assert row["chunk"] == "0" and row["loss"] == row["train_return"] == ""
        assert float(row["eval_return"]) == float(untrained["eval_return"][k])
    # The driver trains exactly as loop.train_seeds does (same config, same metrics): the
    # step-0 evaluation leaves the training carry as it was.
    for k, row in enumerate(rows[2:]):
        for name in ("eval_return", "train_return", "loss", "updates"):
            assert float(row[name]) == float(two_seed_metrics[k // 2][name][k % 2]), name
    assert (out / "learning_curve.png").stat().st_size > 1000
    # A small policy per evaluation, the latest checkpoint only.
    policies = sorted(p.name for p in (out / "policies").iterdir())
    assert policies == ["policy_000000100.msgpack", "policy_000000200.msgpack"]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "ckpt_000000002.json",
        "ckpt_000000002.msgpack",
    ]
    assert not (out / ".lock").exists()
    if tb:  # --tensorboard: event files per seed (ignt_jax.io.sinks)
        assert sorted(p.name for p in (out / "tensorboard").iterdir()) == ["seed_3", "seed_4"]
        assert list((out / "tensorboard" / "seed_3").glob("events.out.tfevents.*"))


def _untrained_evaluation(config: Config) -> dict:
    import jax

    from ignt_jax.training.loop import make_train, make_untrained_evaluation, seed_keys, vmap_seeds

    init = make_train(config)[0]
    carry = jax.jit(vmap_seeds(init))(seed_keys(config))
    return jax.device_get(jax.jit(vmap_seeds(make_untrained_evaluation(config)))(carry))


def test_nan_loss_stops_with_seed_and_update():
    metrics = {"nan_update": np.array([-1, 7])}
    with pytest.raises(TrainingDiverged, match="seed 11, update 7"):
        check_finite(metrics, [10, 11])


def test_a_loss_beyond_the_bound_stops_naming_seed_and_updates():
    metrics = {"loss": np.array([3.0, 2e9]), "critic_loss": np.array([1.0, 1.0])}
    metrics["updates"] = np.array([40, 40])
    with pytest.raises(
        TrainingDiverged, match=r"loss 2e\+09 exceeded --max-loss 1e\+08 at seed 11"
    ):
        check_loss_bound(metrics, [10, 11], 1e8, np.array([20, 20]), chunk=3)
    with pytest.raises(TrainingDiverged, match="updates 21-40 \\(chunk 3\\)"):
        check_loss_bound(metrics, [10, 11], 1e8, np.array([20, 20]), chunk=3)
    check_loss_bound(metrics, [10, 11], 1e10, np.array([20, 20]), chunk=3)  # within bound


@pytest.mark.slow
def test_divergence_keeps_the_last_good_checkpoint(tmp_path, capsys):
    config = Config(algo="vdn", seeds=2, **TINY)
    out = tmp_path / "r"
    run(config, out, quiet=True, stop_after=1)
    before = {p.name: p.read_bytes() for p in (out / "checkpoints").iterdir()}
    with pytest.raises(TrainingDiverged, match="at seed 0, updates"):
        run(config, out, resume=True, quiet=True, max_loss=1e-12)  # every loss exceeds it
    assert {p.name: p.read_bytes() for p in (out / "checkpoints").iterdir()} == before


def test_help_gives_every_flag_its_help_and_every_field_its_default(capsys):
    from ignt_jax.cli import build_parser, main

    for action in build_parser()._actions:
        assert action.help, action.option_strings
        if action.dest in {f.name for f in dataclasses.fields(Config)}:
            assert "(default: " in action.help, action.dest
    assert main(["--list", "algos"]) == 0
    assert capsys.readouterr().out.split() == list(ALGOS)


def test_nan_is_detected_inside_the_compiled_loop():
    # An absurd learning rate makes the loss overflow; the loop records the first bad update.
    config = Config(algo="vdn", seeds=1, lr=1e30, **TINY)
    metrics = run_chunks(config, 2)
    first_bad = int(metrics[-1]["nan_update"][0])
    assert first_bad >= 0


def test_four_vmapped_seeds_finish_in_a_subprocess(tmp_path):
    """Guards against the XLA CPU hang of old jax in vmapped loops (docs/design.md §8)."""
    code = (
        "from ignt_jax.config import Config; from ignt_jax.cli import run;"
        f"run(Config(algo='vdn_ignt', seeds=4, **{TINY!r}), {str(tmp_path / 'r')!r}, quiet=True)"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    done = subprocess.run([sys.executable, "-c", code], env=env, timeout=600, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    rows = read_rows(tmp_path / "r")
    assert sorted({int(r["seed"]) for r in rows}) == [0, 1, 2, 3]


# Episodes of 3 real steps under a limit of 6: the step budget counts the real ones.
SHORT_EPISODES = dict(
    n_envs=2,
    batch_size=2,
    buffer_size=8,
    eval_interval=12,  # one iteration per chunk: at most 12 steps, really 6
    eval_episodes=2,
    total_steps=40,
    hidden_dim=8,
)


def test_budget_counts_real_env_steps_when_episodes_end_early():
    from tests.inline_envs import CountdownEnv

    config = Config(algo="vdn", env="inline", seeds=2, **SHORT_EPISODES)
    _, history = train_seeds(config, CountdownEnv(max_steps=6, terminate_at=3))
    steps = [int(np.min(m["env_steps"])) for m in history]
    assert steps == [6 * k for k in range(1, 8)]  # 7 chunks: 42 >= 40 > 36
    assert steps[-1] >= config.total_steps > steps[-2]


def test_learning_starts_holds_the_updates_back_until_more_steps_are_collected():
    from tests.inline_envs import CountdownEnv

    def updates_per_chunk(**overrides):
        config = Config(algo="vdn", env="inline", **(SHORT_EPISODES | overrides))
        _, history = train_seeds(config, CountdownEnv(max_steps=6, terminate_at=3))
        return [int(m["updates"][0]) for m in history]

    # 6 env steps per chunk (2 episodes of 3 steps, one iteration); the buffer holds a batch
    # after the first. With learning_starts=20 the first update follows the rollout that takes
    # the count past 20 (to 24), as JaxMARL's LEARNING_STARTS.
    assert updates_per_chunk() == [1, 2, 3, 4, 5, 6, 7]
    assert updates_per_chunk(learning_starts=20) == [0, 0, 0, 1, 2, 3, 4]


def test_cli_run_trains_to_the_real_step_budget(tmp_path):
    import envs
    from tests.inline_envs import CountdownEnv

    envs.register("test:countdown", lambda: CountdownEnv(max_steps=6, terminate_at=3))
    config = Config(algo="vdn", env="test:countdown", **SHORT_EPISODES)
    rows = read_rows(run(config, tmp_path / "r", quiet=True))
    assert [int(r["env_steps"]) for r in rows] == [6 * k for k in range(8)]  # step 0 first
    # Resuming a finished run does nothing more.
    run(config, tmp_path / "r", resume=True, quiet=True)
    assert len(read_rows(tmp_path / "r")) == 8


def test_resume_accepts_a_transform_width_that_resolves_the_same(tmp_path):
    """A run saved with ``transform_hidden`` 64 (the default before 0, "the width the input
    sets") resumes under 0 where that width is also 64, and is refused where it is not."""
    config = Config(algo="vdn_ignt", **{**TINY, "transform_hidden": 64})
    out = tmp_path / "r"
    run(config, out, quiet=True, stop_after=1)
    with pytest.raises(ConfigError, match=r"transform_hidden: 64 -> 32"):
        run(config.replace(transform_hidden=32), out, resume=True, quiet=True)
    run(config.replace(transform_hidden=0), out, resume=True, quiet=True)  # 2 agents: 64
    assert [r["chunk"] for r in read_rows(out)] == ["0", "1", "2"]
