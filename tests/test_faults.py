"""Fault injection for the training driver (issue 17): bad inputs, damaged and misplaced
checkpoints, torn or deleted metrics, concurrent runs, a full disk, memory beyond the machine,
Ctrl-C and kill -9 at random moments.

Each case asserts its outcome: the same metrics as an uninterrupted run after resuming, a
one-line ``error: ...`` naming the problem, or the newest valid checkpoint used. Every
subprocess runs under a timeout, so a hang fails the test instead of stalling it. The kill -9
trials and real concurrent runs are ``slow``.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ignt_jax.cli import main, run
from ignt_jax.config import Config
from ignt_jax.io.rundir import RunDirError, RunLock
from tests.test_train import TINY, read_rows  # the tiny run: 2 chunks of 100 env steps

ROOT = Path(__file__).resolve().parents[1]


def cli_flags(config: dict) -> list[str]:
    """``config`` as command-line flags (over the CLI's default preset)."""
    flags = []
    for name, value in config.items():
        text = json.dumps(value) if isinstance(value, dict) else str(value)
        flags += ["--" + name.replace("_", "-"), text]
    return flags


def config_args(directory: Path, **overrides) -> list[str]:
    """``--config FILE`` for the tiny vdn run that :func:`straight` trains in process (a file
    rather than flags, so that no preset is applied)."""
    config = Config(algo="vdn", seeds=2, **(TINY | overrides))
    path = directory / f"config_{abs(hash(json.dumps(config.to_dict(), sort_keys=True)))}.json"
    path.write_text(json.dumps(config.to_dict()))
    return ["--config", str(path)]


def subprocess_env() -> dict[str, str]:
    """The test process's environment plus the XLA cache it uses (conftest sets it through
    jax.config, which a child does not inherit)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cache = os.environ.get(
        "IGNT_JAX_XLA_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "ignt_jax_xla")
    )
    if cache != "off":
        env |= {
            "JAX_COMPILATION_CACHE_DIR": cache,
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1",
        }
    return env


def train_cli(
    args: list[str], timeout: float = 300, prefix: str = ""
) -> subprocess.CompletedProcess:
    """``python -m ignt_jax.train ARGS`` (after the shell ``prefix``, e.g. a ulimit)."""
    command = [sys.executable, "-m", "ignt_jax.train", *args]
    if prefix:
        command = ["bash", "-c", f'{prefix} && exec "$@"', "bash", *command]
    return subprocess.run(
        command, env=subprocess_env(), timeout=timeout, capture_output=True, text=True, cwd=ROOT
    )


def assert_one_line_error(stderr: str, *needles: str) -> None:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-2000:]
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory) -> Path:
    """An uninterrupted tiny run (do not change it): what every recovered run must reproduce."""
    return run(Config(algo="vdn", seeds=2, **TINY), tmp_path_factory.mktemp("s") / "r", quiet=True)


@pytest.fixture(scope="module")
def straight(straight_run) -> list[dict]:
    return read_rows(straight_run)


# ----- bad inputs: one line, exit 2, no directory left behind ---------------------------------
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--env", "mpe:simple_sprad"], ["unknown env", "did you mean 'mpe:simple_spread'"]),
        (["--algo", "qmx"], ["unknown algo", "did you mean 'qmix'"]),
        (["--preset", "pymral"], ["unknown preset", "did you mean 'pymarl'"]),
        (["--total-steps", "inf"], ["--total-steps", "not a finite integer"]),
        (["--seed", "inf"], ["--seed", "not a finite integer"]),
        (["--seed", "nan"], ["--seed"]),
        (["--seeds", "2.5"], ["--seeds", "not an integer"]),
        (["--seed", str(2**32)], ["'seed'", str(2**32 - 1)]),
        (["--seed", str(2**32 - 1), "--seeds", "2"], ["'seed'", "32-bit"]),
        (["--total-steps", str(2**31)], ["'total_steps'", str(2**31 - 1)]),
        (["--gam", "0.5"], ["unrecognized arguments: --gam"]),  # no abbreviations
        (["--lr", "nan"], ["'lr'", "finite"]),
        (["--env-params", '{"M": 3}'], ["no parameter(s) M"]),
        (["--env-params", "[1]"], ["--env-params", "not a JSON object"]),
        (["--max-memory", "lots"], ["--max-memory", "not a size"]),
        (["--max-loss", "-1"], ["--max-loss"]),
        (
            [
                "--algo",
                "vdn",
                "--env",
                "mpe:simple_spread",
                "--env-params",
                '{"continuous_actions": true}',
            ],
            ["'algo'", "discrete actions"],
        ),
        (["--algo", "vdn_ignt", "--execute", "transformed"], ["'execute'", "discrete env"]),
        (["--algo", "vdn", "--env", "games:matrix", "--render"], ["--render"]),
    ],
)
def test_bad_flags_are_one_line_errors(tmp_path, capsys, argv, needles):
    out = tmp_path / "never"
    assert main([*argv, "--out", str(out)]) == 2
    assert_one_line_error(capsys.readouterr().err, *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (b"[1, 2]", "holds an array"),
        (b"null", "holds null"),
        (b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "not a text file"),
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b'{"lr": ', "not valid JSON"),
        (b'{"lr": "fast"}', "'lr'"),
        (b'{"no_such_field": 1}', "no_such_field"),
    ],
)
def test_bad_config_files_are_one_line_errors_naming_the_file(tmp_path, capsys, content, needle):
    path = tmp_path / "my config.json"
    path.write_bytes(content)
    out = tmp_path / "never"
    assert main(["--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert_one_line_error(err, needle)
    if needle.startswith(("holds", "not", "nested")):
        assert str(path) in err
    assert not out.exists()


def test_missing_config_file_and_resume_directory(tmp_path, capsys):
    assert main(["--config", str(tmp_path / "none.json")]) == 2
    assert_one_line_error(capsys.readouterr().err, "none.json", "no such file")
    assert main(["--resume", str(tmp_path / "none")]) == 2
    assert_one_line_error(capsys.readouterr().err, "--resume", "no such run directory")


def test_memory_beyond_the_machine_is_refused_before_allocating(tmp_path):
    out = tmp_path / "big"
    started = time.time()
    done = train_cli(["--buffer-size", "1e9", "--out", str(out)], timeout=120)
    assert done.returncode == 2, done.stderr[-2000:]
    assert_one_line_error(done.stderr, "buffer_size", "GB")
    assert not out.exists()
    assert time.time() - started < 120


def test_max_memory_names_the_dominant_field(tmp_path, capsys):
    flags = cli_flags(TINY | {"hidden_dim": 4096})
    assert main([*flags, "--max-memory", "50MB", "--out", str(tmp_path / "r")]) == 2
    assert_one_line_error(capsys.readouterr().err, "lower hidden_dim", "--max-memory is 50.0 MB")


# ----- run-directory ownership ----------------------------------------------------------------
def test_a_fresh_run_refuses_a_run_directory(tmp_path, capsys, straight_run):
    before = {p.name: p.stat().st_mtime_ns for p in straight_run.rglob("*")}
    assert main([*config_args(tmp_path), "--quiet", "--out", str(straight_run)]) == 2
    assert_one_line_error(capsys.readouterr().err, "not empty", "--resume", "--overwrite")
    assert {p.name: p.stat().st_mtime_ns for p in straight_run.rglob("*")} == before


def test_a_resume_may_change_only_the_budget(capsys, straight_run):
    assert main(["--resume", str(straight_run), "--gamma", "0.9", "--lr", "0.1"]) == 2
    assert_one_line_error(capsys.readouterr().err, "only total_steps may change", "gamma, lr")
    assert main(["--resume", str(straight_run), "--preset", "mpe", "--out", "x"]) == 2
    assert_one_line_error(capsys.readouterr().err, "drop --preset, --out")


@pytest.mark.slow
def test_overwrite_replaces_a_run(tmp_path, capsys, straight):
    flags = [*config_args(tmp_path), "--quiet"]
    out = tmp_path / "r"
    assert main([*flags, "--out", str(out)]) == 0
    assert main([*flags, "--out", str(out), "--overwrite"]) == 0
    assert read_rows(out) == straight  # no duplicated rows
    (out / "notes.txt").write_text("mine")
    assert main([*flags, "--out", str(out), "--overwrite"]) == 2  # not a run's file: refused
    assert_one_line_error(capsys.readouterr().err, "notes.txt")
    assert (out / "notes.txt").exists()


HOLD_LOCK = (
    "import sys, time; from ignt_jax.io.rundir import RunLock\n"
    "with RunLock(sys.argv[1]):\n"
    "    print('locked', flush=True); time.sleep(600)\n"
)


def test_a_second_process_is_refused_naming_the_holder_and_a_dead_holder_is_taken_over(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(out)],
        env=subprocess_env(),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunDirError, match=f"in use by process {holder.pid}"):
            run(Config(algo="vdn", **TINY), out, quiet=True)
    finally:
        holder.kill()  # kill -9: the lock file stays, naming a dead pid
        holder.wait(timeout=30)
    assert (out / ".lock").read_text().strip() == str(holder.pid)
    with RunLock(out):
        assert (out / ".lock").read_text().strip() == str(os.getpid())
    assert not (out / ".lock").exists()


@pytest.mark.slow
def test_extending_a_run_cleans_temp_files_and_keeps_only_the_latest_checkpoint(tmp_path):
    out = tmp_path / "r"
    config = Config(algo="vdn", seeds=2, **TINY)
    run(config, out, quiet=True)  # checkpoint 2
    ckpts = out / "checkpoints"
    assert sorted(p.name for p in ckpts.glob("*.msgpack")) == ["ckpt_000000002.msgpack"]
    # A kill -9 mid-write leaves temp files; the next start removes them.
    (ckpts / ".ckpt_000000003.msgpack.x1.tmp").write_bytes(b"partial")
    (out / ".metrics.csv.x2.tmp").write_bytes(b"partial")
    run(config.replace(total_steps=300), out, resume=True, quiet=True)
    assert sorted(p.name for p in ckpts.iterdir()) == [
        "ckpt_000000003.json",
        "ckpt_000000003.msgpack",
    ]
    assert not list(out.glob(".*.tmp"))
    assert len(read_rows(out)) == 6


# ----- damaged state on resume ------------------------------------------------------------------
def interrupted_with_two_checkpoints(out: Path, config: Config) -> Path:
    """A finished 2-chunk run with chunk 1's checkpoint put back beside chunk 2's (only the
    latest is kept) ``-> its checkpoints directory``."""
    run(config, out, quiet=True, stop_after=1)
    ckpts = out / "checkpoints"
    keep = {p.name: p.read_bytes() for p in ckpts.iterdir()}
    run(config, out, resume=True, quiet=True)
    for name, data in keep.items():  # put chunk 1's checkpoint back beside chunk 2's
        (ckpts / name).write_bytes(data)
    return ckpts


def flip_a_byte_in_the_middle(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x40
    path.write_bytes(bytes(data))


def test_resume_skips_a_misplaced_checkpoint_and_rebuilds_a_deleted_csv(tmp_path, capsys, straight):
    config = Config(algo="vdn", seeds=2, **TINY)
    out = tmp_path / "r"
    run(config, out, quiet=True, stop_after=1)
    ckpts = out / "checkpoints"
    for suffix in (".msgpack", ".json"):  # chunk 1's checkpoint copied in as chunk 2's
        shutil.copy(ckpts / f"ckpt_000000001{suffix}", ckpts / f"ckpt_000000002{suffix}")
    (out / "metrics.csv").unlink()
    capsys.readouterr()
    run(config, out, resume=True)
    said = capsys.readouterr().out
    assert (
        "skipped checkpoint ckpt_000000002.msgpack: checkpoint ckpt_000000002.msgpack holds step 1"
        in said
    )
    assert "resuming from checkpoint 1" in said
    assert "metrics.csv rebuilt from metrics.jsonl (4 rows)" in said  # step 0 and chunk 1
    assert read_rows(out) == straight
    assert (ckpts / "ckpt_000000002.msgpack.bad").exists()


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["flipped", "truncated", "renamed", "no_sidecar"])
def test_resume_falls_back_to_the_newest_valid_checkpoint(tmp_path, capsys, straight, damage):
    config = Config(algo="vdn", seeds=2, **TINY)
    out = tmp_path / "r"
    ckpts = interrupted_with_two_checkpoints(out, config)
    newest = ckpts / "ckpt_000000002.msgpack"
    if damage == "flipped":
        flip_a_byte_in_the_middle(newest)
    elif damage == "truncated":
        newest.write_bytes(newest.read_bytes()[:1000])
    elif damage == "renamed":  # chunk 1's (same shapes) moved into chunk 2's place
        shutil.copy(ckpts / "ckpt_000000001.msgpack", newest)
        shutil.copy(ckpts / "ckpt_000000001.json", newest.with_suffix(".json"))
    else:
        newest.with_suffix(".json").unlink()
    capsys.readouterr()
    run(config, out, resume=True)
    said = capsys.readouterr().out
    assert "skipped checkpoint ckpt_000000002.msgpack" in said, said
    reason = {
        "flipped": "sha256",
        "truncated": "damaged",
        "renamed": "holds step 1",
        "no_sidecar": "missing",
    }
    assert reason[damage] in said
    assert "resuming from checkpoint 1" in said
    assert read_rows(out) == straight  # chunk 2 trained again, to the same rows
    assert (ckpts / "ckpt_000000002.msgpack.bad").exists()


@pytest.mark.slow
def test_every_checkpoint_bad_is_a_one_line_error(tmp_path, capsys):
    config = Config(algo="vdn", seeds=2, **TINY)
    out = tmp_path / "r"
    run(config, out, quiet=True, stop_after=1)
    (path,) = (out / "checkpoints").glob("*.msgpack")
    flip_a_byte_in_the_middle(path)
    assert main(["--resume", str(out), "--quiet"]) == 2
    assert_one_line_error(capsys.readouterr().err, "no valid checkpoint", path.name, "sha256")


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["csv_deleted", "csv_header_torn", "jsonl_deleted", "both_torn"])
def test_metrics_files_are_rebuilt_from_each_other(tmp_path, capsys, straight, damage):
    config = Config(algo="vdn", seeds=2, **TINY)
    out = tmp_path / "r"
    run(config, out, quiet=True, stop_after=1)
    csv_path, jsonl_path = out / "metrics.csv", out / "metrics.jsonl"
    if damage == "csv_deleted":
        csv_path.unlink()
    elif damage == "csv_header_torn":
        csv_path.write_text("alg" + csv_path.read_text()[10:])
    elif damage == "jsonl_deleted":
        jsonl_path.unlink()
    else:  # a kill mid-row after the checkpoint: both files end in a torn line
        with open(csv_path, "a") as f:
            f.write("vdn,0,2,")
        with open(jsonl_path, "a") as f:
            f.write('{"algo": "vd')
    capsys.readouterr()
    run(config, out, resume=True)
    said = capsys.readouterr().out
    if damage != "both_torn":
        assert "rebuilt from" in said, said
    assert read_rows(out) == straight
    jsonl = [json.loads(line) for line in jsonl_path.read_text().splitlines()]
    assert [(r["chunk"], r["seed"]) for r in jsonl] == [(c, s) for c in (1, 2) for s in (0, 1)]


@pytest.mark.slow
def test_config_json_missing_resumes_from_the_checkpoint_config(tmp_path, straight):
    out = tmp_path / "r"
    run(Config(algo="vdn", seeds=2, **TINY), out, quiet=True, stop_after=1)
    (out / "config.json").unlink()
    assert main(["--resume", str(out), "--quiet"]) == 0
    assert read_rows(out) == straight
    assert json.loads((out / "config.json").read_text())["algo"] == "vdn"


@pytest.mark.slow
def test_resume_extends_the_budget(tmp_path, straight):
    out = tmp_path / "r"
    assert main([*config_args(tmp_path, total_steps=100), "--quiet", "--out", str(out)]) == 0
    assert main(["--resume", str(out), "--total-steps", "200", "--quiet"]) == 0  # extended
    assert read_rows(out) == straight
    assert json.loads((out / "config.json").read_text())["total_steps"] == 200


# ----- a full disk, Ctrl-C ----------------------------------------------------------------------
@pytest.mark.slow
def test_a_file_size_limit_is_a_one_line_error_and_the_run_can_be_redone(tmp_path, straight):
    out = tmp_path / "r"
    flags = [*config_args(tmp_path), "--quiet", "--out", str(out)]
    # 24 KB per file: config, metrics and policies fit, a checkpoint or the plot may not.
    done = train_cli(flags, timeout=300, prefix="ulimit -f 24")
    assert done.returncode == 1, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and "File too large" in last, done.stderr[-2000:]
    if out.exists():  # a checkpoint was kept: the run resumes from it
        assert list(out.glob("checkpoints/ckpt_*.msgpack")), "kept a directory with no checkpoint"
        assert "--resume" in last
        done = train_cli(["--resume", str(out), "--quiet"], timeout=300)
    else:  # nothing was kept: the same command starts it again
        done = train_cli(flags, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert read_rows(out) == straight


def wait_for(predicate, timeout: float, proc: subprocess.Popen) -> None:
    deadline = time.time() + timeout
    while not predicate():
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.time() < deadline, "timed out"
        time.sleep(0.005)


@pytest.mark.slow
def test_ctrl_c_keeps_the_checkpoint_says_how_to_resume_and_exits_130(tmp_path, straight):
    out = tmp_path / "r"
    flags = [*config_args(tmp_path, total_steps=2000), "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "ignt_jax.train", *flags, "--quiet"],
        env=subprocess_env(), stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        wait_for(lambda: list((out / "checkpoints").glob("ckpt_*.msgpack")), 300, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"--resume {out}" in lines[0] and "intact" in lines[0], err
    # Resumed with the straight run's budget: its rows (a longer budget changes no chunk).
    done = train_cli(["--resume", str(out), "--total-steps", "200", "--quiet"])
    assert done.returncode == 0, done.stderr[-2000:]
    assert read_rows(out)[: len(straight)] == straight


# ----- kill -9 at random moments (slow) ----------------------------------------------------------
KILL_CONFIG = {"total_steps": 600}  # 6 chunks


@pytest.fixture(scope="module")
def straight_long(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("long") / "r"
    return read_rows(run(Config(algo="vdn", seeds=2, **(TINY | KILL_CONFIG)), out, quiet=True))


def start_killable(out: Path) -> subprocess.Popen:
    args = [*config_args(out.parent, **KILL_CONFIG), "--out", str(out)]
    return subprocess.Popen(
        [sys.executable, "-m", "ignt_jax.train", *args, "--quiet"],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip


def writing_a_checkpoint(out: Path) -> bool:
    return (
        any((out / "checkpoints").glob(".ckpt_*.tmp")) if (out / "checkpoints").is_dir() else False
    )


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(20))
def test_kill_9_at_a_random_moment_then_resume_gives_the_same_metrics(
    tmp_path, straight_long, trial
):
    rng = random.Random(trial)
    out = tmp_path / "r"
    proc = start_killable(out)
    try:
        if trial % 3 == 0:  # mid-write: as soon as a checkpoint's temp file appears
            wait_for(lambda: writing_a_checkpoint(out), 300, proc)
        else:
            time.sleep(rng.uniform(2.0, 25.0))
        proc.kill()
        proc.wait(timeout=30)
    finally:
        proc.kill()
    # Resume; killed before config.json was written, the same command starts it again.
    if (out / "config.json").exists():
        done = train_cli(["--resume", str(out), "--quiet"])
    else:
        done = train_cli([*config_args(tmp_path, **KILL_CONFIG), "--out", str(out), "--quiet"])
    assert done.returncode == 0, done.stderr[-2000:]
    assert read_rows(out) == straight_long
    assert len(list((out / "checkpoints").glob("ckpt_*.msgpack"))) == 1
    assert not list(out.rglob(".*.tmp"))


@pytest.mark.slow
def test_two_concurrent_runs_never_mix(tmp_path):
    out = tmp_path / "r"
    first = start_killable(out)
    try:
        wait_for(lambda: (out / "config.json").exists(), 300, first)
        second = train_cli([*config_args(tmp_path, **KILL_CONFIG), "--out", str(out), "--quiet"])
        _, err = first.communicate(timeout=600)
    finally:
        first.kill()
    assert second.returncode == 2
    assert_one_line_error(second.stderr, f"in use by process {first.pid}")
    assert first.returncode == 0, err[-2000:]
    text = (out / "metrics.csv").read_text()
    assert text.count("algo,seed,chunk") == 1 and len(read_rows(out)) == 12
