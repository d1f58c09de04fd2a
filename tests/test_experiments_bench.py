"""The benchmarks' shared pieces: a measurement run in a child process, and the peer's step
count."""

import sys

import envs
from experiments.bench import child, cost_variants, ignt_speed, peer_jaxmarl
from ignt_jax.config import preset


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
    assert "--scripted" in record["stdout"]


def test_jaxmarl_counts_whole_updates_only():
    per_update = 26 * 8  # NUM_STEPS x NUM_ENVS of ql_rnn_mpe
    assert peer_jaxmarl.jaxmarl_steps(per_update * 3 + per_update - 1) == per_update * 3
    assert peer_jaxmarl.jaxmarl_steps(per_update - 1) == 0


def test_hours_per_1e6_steps_count_every_seed():
    # 1000 env steps/s summed over 4 seeds: each seed takes 250/s, 1e6 steps in 4000 s.
    assert ignt_speed.hours_per_1e6(1000.0, 4) == round(4000 / 3600, 2)
    assert ignt_speed.hours_per_1e6(1000.0, 1) == round(1000 / 3600, 2)


def test_the_hours_table_times_only_the_settings_asked_for(monkeypatch):
    specs = []

    def fake_worker(spec, timeout):  # a 1-seed chunk of 2 s that took 100 env steps
        specs.append(spec)
        timed = {"chunk_s": [2.0], "rates": [50.0], "mean_episode_length": 25.0}
        return {name: timed for name in spec["variants"]}

    monkeypatch.setattr(ignt_speed, "run_worker", fake_worker)
    argv = ["--hours-table", "--maps", "smac:8m", "--algos", "qmix", "--seeds", "1"]
    argv += ["--chunk-iterations", "1"]
    args = ignt_speed.build_parser().parse_args([*argv, "--settings", "pymarl-parallel"])
    table = ignt_speed.hours_report(args)["hours_per_1e6_env_steps"]
    assert [list(spec["variants"]) for spec in specs] == [["pymarl-parallel"]]
    assert table["smac:8m"]["qmix x1"] == {
        "pymarl-parallel": ignt_speed.hours_per_1e6(50.0, 1),
        "mean_episode_length": 25.0,
    }
    both = ignt_speed.build_parser().parse_args(argv)
    assert both.settings == list(ignt_speed.HOURS_SETTINGS)


def test_the_chunk_time_ratio_compares_the_same_work_whatever_the_episode_lengths():
    # Round by round: X's chunks take 1 s and collect 30 steps; the variant's take 2 s, then
    # 4 s, then 2 s, and collect 20 steps (shorter episodes, the same episodes and updates).
    x = {"chunk_s": [1.0, 1.0, 1.0], "rates": [30.0, 30.0, 30.0]}
    variant = {"chunk_s": [2.0, 4.0, 2.0], "rates": [10.0, 5.0, 10.0]}
    assert ignt_speed.chunk_time_ratio(variant, x) == 0.5  # the median of 0.5, 0.25, 0.5
    assert ignt_speed.paired_ratio(variant, x) == 1 / 3  # per env step: 10/30


def test_an_updates_multiply_accumulates_count_every_trip_of_a_scan():
    import jax
    import jax.numpy as jnp

    from experiments.bench.update_cost import count_ops

    x, w = jnp.ones((3, 4)), jnp.ones((4, 2))

    def unrolled(w):  # 5 trips of a [3, 4] x [4, 2] matmul: 5 * 3 * 2 * 4 MACs
        return jax.lax.scan(lambda c, _: (c + jnp.sum(x @ w), None), 0.0, None, length=5)[0]

    assert count_ops(jax.make_jaxpr(unrolled)(w).jaxpr)["macs"] == 120

    def recurrent(v):  # c <- tanh(c v), [3, 4] x [4, 4], 5 trips: 5 * 48 MACs forward
        c = jax.lax.scan(lambda c, _: (jnp.tanh(c @ v), None), x, None, length=5)[0]
        return jnp.sum(c)

    # Its gradient adds, per trip, dc = g v^T and dv += c^T g (48 MACs each).
    assert count_ops(jax.make_jaxpr(jax.grad(recurrent))(0.1 * jnp.eye(4)).jaxpr)["macs"] == 720

    def branches(p, w):  # a cond counts its costliest branch: [3, 4] x [4, 2] = 24 MACs
        return jax.lax.cond(p, lambda: jnp.sum(x @ w), lambda: jnp.sum(w))

    assert count_ops(jax.make_jaxpr(branches)(True, w).jaxpr)["macs"] == 24

    def looped(w):  # a while loop's trip count is unknown: its body counts once, flagged
        return jax.lax.while_loop(lambda c: c[0] < 3, lambda c: (c[0] + 1, c[1] @ w @ w.T), (0, x))

    counted = count_ops(jax.make_jaxpr(looped)(w).jaxpr)
    assert counted["uncounted_loops"] == 1 and counted["macs"] == 3 * 2 * 4 + 3 * 4 * 2


def test_every_cost_variant_is_a_valid_config_of_its_x():
    for x in ("vdn", "qmix", "qtran", "fop"):
        variants = cost_variants.cost_variants(x, "sample", 48)
        assert variants[x] == (x, {})  # X itself, at its preset
        for name, (algo, overrides) in variants.items():
            config = preset("pymarl", algo=algo, env="smac:8m", **overrides)
            assert config.algo.startswith(x)
            if "width48" in name:
                assert config.transform_hidden == 48
            assert (config.actor_torso == "critic") == ("critic-torso" in name)
            assert (config.transform_trunk == "shared") == ("shared" in name)


def test_a_timing_without_warm_up_chunks_counts_the_env_steps_from_zero():
    # Compilation is ahead of time, so a chunk timed first runs the compiled program; its
    # steps are all the run's: one iteration of n_envs full-length MPE episodes.
    env = "mpe:cooperative_navigation"
    fields = ignt_speed.fields_for("mpe", "vdn", env, 1)
    limit = envs.make(env).max_steps  # MPE's episodes all run to the limit
    out = ignt_speed.worker({"variants": {"vdn": fields}, "rounds": 2, "warmup": 0})["vdn"]
    assert out["env_steps"] == [fields["n_envs"] * limit] * 2
    assert out["mean_episode_length"] == limit
    assert len(out["chunk_s"]) == 2 and out["compile_s"] > 0


def test_the_loop_bench_runs_the_same_updates_as_calling_them_in_turn():
    import jax
    import numpy as np

    from experiments.bench.soft_values import synthetic_batch, update_call
    from experiments.bench.update_in_loop import updates_in_scan

    env = "games:matrix"
    batch = synthetic_batch(envs.make(env), 4)
    algorithm, (learner, batch, key, t_env) = update_call("matrix", env, "vdn", {}, batch)
    looped = updates_in_scan(algorithm.update, 3)(learner, batch, key, t_env)
    in_turn = learner
    for k in jax.random.split(key, 3):
        in_turn, _ = algorithm.update(in_turn, batch, k, t_env)
    for a, b in zip(jax.tree.leaves(looped.params), jax.tree.leaves(in_turn.params)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    moved = [
        not np.allclose(a, b)
        for a, b in zip(jax.tree.leaves(looped.params), jax.tree.leaves(learner.params))
    ]
    assert any(moved)  # the updates did change the parameters
