"""The benchmarks' shared pieces: a measurement run in a child process, and the peer's step
count."""

import sys

from experiments.bench import child, ignt_speed, peer_jaxmarl


def test_a_function_runs_in_a_fresh_child_process_and_returns_its_json():
    out = child.run_function("child:rounded", {"a": 1.23456, "b": "x"}, timeout=60)
    assert out["result"] == {"a": 1.235, "b": "x"}
    assert out["child"]["rc"] == 0
    assert out["child"]["maxrss_mb"] > 0  # the child's own peak memory, from os.wait4


def test_a_failing_or_hanging_child_is_an_error_not_a_result():
    failed = child.run_function("child:no_such_function", {}, timeout=60)
    assert "error" in failed and "result" not in failed
    assert "no_such_function" in failed["error"]
    slow = child.run_child([sys.executable, "-c", "import time; time.sleep(30)"], ".", {}, 0.5)
    assert slow["timed_out"] and slow["wall_s"] < 10


def test_a_bench_script_run_as_a_file_imports_the_envs_package_not_itself():
    # Run as a file, experiments/bench/ is first on sys.path, where envs.py (the env
    # benchmark) would shadow the envs package unless the script puts the root there.
    script = str(child.ROOT / "experiments" / "bench" / "envs.py")
    record = child.run_child([sys.executable, script, "--help"], child.ROOT, {}, 120)
    assert record["rc"] == 0, record["stderr"][-500:]
    assert "--focus-fire" in record["stdout"]


def test_jaxmarl_counts_whole_updates_only():
    per_update = 26 * 8  # NUM_STEPS x NUM_ENVS of ql_rnn_mpe
    assert peer_jaxmarl.jaxmarl_steps(per_update * 3 + per_update - 1) == per_update * 3
    assert peer_jaxmarl.jaxmarl_steps(per_update - 1) == 0


def test_hours_per_1e6_steps_count_every_seed():
    # 1000 env steps/s summed over 4 seeds: each seed takes 250/s, 1e6 steps in 4000 s.
    assert ignt_speed.hours_per_1e6(1000.0, 4) == round(4000 / 3600, 2)
    assert ignt_speed.hours_per_1e6(1000.0, 1) == round(1000 / 3600, 2)
