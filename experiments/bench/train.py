"""Our training throughput: env-steps/s, compile time, seed scaling and peak memory.

Prints one JSON object (``--out FILE`` also writes it). Every measurement runs in a fresh
child process (``child.py``), so that each one's peak memory is its own and no compile cache
is shared. The settings are JaxMARL's ``ql_rnn_mpe`` mapped onto our Config (``settings.py``;
``settings`` in the output says how), so that ``peer_jaxmarl.py`` compares like for like.

* ``algos``: for each algorithm with 1 seed, the compile time of ``jit(vmap(init))`` and of
  ``jit(vmap(step))`` (``.lower()`` = trace, ``.compile()`` = XLA, timed apart), then steady
  env-steps/s over the chunks after the first (env steps = real env steps summed over seeds).
* ``scaling``: ``vdn_ignt`` with 1 and with 8 vmapped seeds, the same numbers; then
  ``interleaved``: both seed counts compiled in one process and their chunks timed in turn,
  so that the drift of a shared machine's speed (seen here: 2x within minutes) hits them
  alike; the 8-vs-1 target is judged on its median ratio.
* ``length_buckets`` (``--length-buckets K``): QMIX with PyMARL's defaults on ``smac:8m``,
  whose episodes mostly end well before the limit, with ``length_buckets`` 1 and K, chunks
  interleaved, and each compiled in its own process for its compile time.

The two CPU cores may be shared: ``os.getloadavg()`` is recorded with each number.

    python experiments/bench/train.py --out bench_train.json
    python experiments/bench/train.py --quick
    python experiments/bench/train.py --algos qmix --no-scaling --length-buckets 4
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import re
import statistics
import time
from typing import Any

from experiments.bench.child import loadavg, rounded, run_function
from experiments.bench.settings import (
    DEFAULT_BUDGET,
    add_common_args,
    bench_settings,
    finish,
    machine,
)
from ignt_jax.config import ALGOS

# Every algorithm except the *_mac ablations, which cost what *_ignt does without the
# transform: vdn_mac stands for them.
ALL_ALGOS = (*(a for a in ALGOS if not a.endswith("_mac")), "vdn_mac")


# ----- the measurements (each runs in a child process) ----------------------------------------
def worker(fields: dict[str, Any]) -> dict[str, Any]:
    """Compile and train one config; ``-> timings``."""
    import resource

    import jax
    import numpy as np

    import envs
    from ignt_jax.config import Config
    from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds

    config = Config(**fields)
    env = envs.make(config.env, **config.env_params)
    init, step, plan = make_train(config, env)
    keys = seed_keys(config)

    t0 = time.perf_counter()
    init_lowered = jax.jit(vmap_seeds(init)).lower(keys)
    t1 = time.perf_counter()
    init_compiled = init_lowered.compile()
    t2 = time.perf_counter()
    carry = jax.block_until_ready(init_compiled(keys))
    t3 = time.perf_counter()
    step_lowered = jax.jit(vmap_seeds(step), donate_argnums=0).lower(carry)
    t4 = time.perf_counter()
    step_compiled = step_lowered.compile()
    t5 = time.perf_counter()

    chunk_s, chunk_steps = [], []
    done_steps = 0
    for _ in range(plan.n_chunks):
        start = time.perf_counter()
        carry, metrics = step_compiled(carry)
        metrics = jax.device_get(metrics)
        chunk_s.append(time.perf_counter() - start)
        total = int(np.sum(metrics["env_steps"]))
        chunk_steps.append(total - done_steps)
        done_steps = total
    # Steady state: every chunk after the first (the first fills the replay before learning).
    steady = slice(1, None) if len(chunk_s) > 1 else slice(None)
    steady_s = sum(chunk_s[steady])
    return {
        "algo": config.algo,
        "seeds": config.seeds,
        "iterations_per_chunk": plan.iterations,
        "n_chunks": plan.n_chunks,
        "env_steps": done_steps,
        "init_trace_s": t1 - t0,
        "init_compile_s": t2 - t1,
        "init_run_s": t3 - t2,
        "step_trace_s": t4 - t3,
        "step_compile_s": t5 - t4,
        "compile_s": (t2 - t0) + (t5 - t3),
        "chunk_s_mean": steady_s / len(chunk_s[steady]),
        "train_s": sum(chunk_s),
        "env_steps_per_s": sum(chunk_steps[steady]) / steady_s,
        "env_steps_per_s_all_chunks": done_steps / sum(chunk_s),
        "final_eval_return": float(np.nanmean(metrics["eval_return"])),  # NaN: no test
        "worker_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def interleaved_worker(spec: dict[str, Any]) -> dict[str, Any]:
    """Configs compared on a machine whose speed drifts: every variant (``spec["fields"]``
    with its overrides in ``spec["variants"]``) compiled in one process, then their chunks
    timed in turn (``spec["rounds"]`` each, after one chunk that fills the replay), so that a
    slow spell of the machine hits all of them alike. ``median_ratio`` / ``min_ratio``: the
    last variant's chunk time over the first's."""
    import jax

    from ignt_jax.config import Config
    from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds

    runs = {}
    for name, overrides in spec["variants"].items():
        config = Config(**spec["fields"] | overrides)
        init, step, _ = make_train(config)
        carry = jax.jit(vmap_seeds(init))(seed_keys(config))
        step = jax.jit(vmap_seeds(step), donate_argnums=0)
        carry, metrics = step(carry)
        jax.block_until_ready(metrics)
        runs[name] = {"step": step, "carry": carry, "chunk_s": []}
    for _ in range(spec["rounds"]):
        for run in runs.values():
            start = time.perf_counter()
            run["carry"], metrics = run["step"](run["carry"])
            jax.block_until_ready(metrics)
            run["chunk_s"].append(time.perf_counter() - start)
    out = {
        name: {
            "chunk_s": [round(t, 3) for t in r["chunk_s"]],
            "median_chunk_s": round(statistics.median(r["chunk_s"]), 3),
        }
        for name, r in runs.items()
    }
    first, *_, last = runs
    out["median_ratio"] = round(
        statistics.median(runs[last]["chunk_s"]) / statistics.median(runs[first]["chunk_s"]), 3
    )
    out["min_ratio"] = round(min(runs[last]["chunk_s"]) / min(runs[first]["chunk_s"]), 3)
    return out


# ----- in the parent ----------------------------------------------------------------------------
def measure_ours(fields: dict[str, Any], timeout: float) -> dict[str, Any]:
    """:func:`worker` in a child process, with its peak memory and the load around it."""
    out = run_function("train:worker", fields, timeout)
    child = out["child"]
    if "error" in out:
        return {"algo": fields["algo"], "error": out["error"], "loadavg": child["loadavg_before"]}
    return rounded(
        out["result"]
        | {
            "peak_memory_mb": round(child["maxrss_mb"], 1),
            "process_wall_s": child["wall_s"],
            "loadavg": child["loadavg_before"],
            "loadavg_after": loadavg(),
        }
    )


def run_interleaved(spec: dict[str, Any], timeout: float) -> dict[str, Any]:
    """:func:`interleaved_worker` in a child process."""
    out = run_function("train:interleaved_worker", spec, timeout)
    return {"error": out["error"]} if "error" in out else out["result"]


def length_buckets_report(args: argparse.Namespace, steps: int) -> dict[str, Any]:
    """QMIX (PyMARL's SMAC defaults) on ``smac:8m``, whose episodes mostly end well before the
    limit of 120 steps: ``length_buckets`` 1 (every update over 120 steps) against
    ``args.length_buckets``, interleaved. Also the compile time of each (one process each)."""
    fields = {
        "algo": "qmix",
        "env": "smac:8m",
        "seed": args.seed,
        "total_steps": steps,
        "eval_interval": max(1, steps // args.scaling_chunks),
    }
    variants = {
        "1": {"length_buckets": 1},
        str(args.length_buckets): {"length_buckets": args.length_buckets},
    }
    spec = {"fields": fields, "variants": variants, "rounds": args.scaling_rounds}
    out = {"settings": fields} | run_interleaved(spec, args.timeout)
    out["note"] = (
        "median_ratio: chunk time with the buckets over chunk time without (< 1 is faster)"
    )
    for name, overrides in variants.items():
        single = measure_ours(fields | overrides, args.timeout)
        out.setdefault(name, {})["separate_process"] = single
    return out


def scaling_report(args: argparse.Namespace, fields: dict[str, Any], steps: int) -> dict:
    """``vdn_ignt`` at each seed count, each in its own process, then all interleaved."""
    chunk = max(1, steps // args.scaling_chunks)
    scaling_fields = fields | {"algo": "vdn_ignt", "total_steps": steps, "eval_interval": chunk}
    runs = {}
    for seeds in args.scaling_seeds:
        runs[seeds] = measure_ours(scaling_fields | {"seeds": seeds}, args.timeout)
        log(f"vdn_ignt x{seeds}: {runs[seeds].get('env_steps_per_s', runs[seeds].get('error'))}")
    out: dict[str, Any] = {
        "algo": "vdn_ignt",
        "eval_interval": chunk,
        "note": "JaxMARL settings with a longer chunk (a few seconds each)",
        "runs": {str(k): v for k, v in runs.items()},
    }
    one, *_, many = sorted(runs)
    if one != many and "error" not in runs[one] and "error" not in runs[many]:
        # Same env steps per seed, so the time ratio is the ratio of per-seed step rates.
        rate_one = runs[one]["env_steps_per_s"]
        rate_many = runs[many]["env_steps_per_s"] / many
        out[f"wall_time_ratio_{many}_vs_{one}_seeds"] = round(rate_one / rate_many, 3)
    spec = {
        "fields": scaling_fields,
        "variants": {str(k): {"seeds": k} for k in args.scaling_seeds},
        "rounds": args.scaling_rounds,
    }
    out["interleaved"] = run_interleaved(spec, args.timeout)
    log(f"interleaved: {out['interleaved'].get('median_ratio')}")
    return out


def targets(report: dict[str, Any]) -> dict[str, Any]:
    """The issue's targets: 8 seeds cost at most 4x one seed's wall time; compile < 30 s."""
    out: dict[str, Any] = {}
    scaling = report.get("scaling", {})
    for key, value in scaling.items():
        if key.startswith("wall_time_ratio_8_vs_1"):
            out["seeds_8_cost_at_most_4x"] = {"ratio": value, "met": value <= 4.0}
    interleaved = scaling.get("interleaved", {})
    if "median_ratio" in interleaved and {"1", "8"} <= set(interleaved):
        # Preferred: both seed counts timed in turn in one process (drift hits both).
        ratio = interleaved["median_ratio"]
        out["seeds_8_cost_at_most_4x"] = {
            "ratio": ratio,
            "met": ratio <= 4.0,
            "from": "interleaved chunks, median",
            "separate_processes_ratio": scaling.get("wall_time_ratio_8_vs_1_seeds"),
        }
    compiles = {
        f"vdn_ignt_x{k}": r["compile_s"]
        for k, r in scaling.get("runs", {}).items()
        if "compile_s" in r
    }
    compiles |= {a: r["compile_s"] for a, r in report["algos"].items() if "compile_s" in r}
    if compiles:
        worst = max(compiles, key=compiles.get)
        out["compile_under_30s"] = {
            "worst": worst,
            "compile_s": compiles[worst],
            "met": compiles[worst] < 30.0,
            "vdn_ignt_met": all(v < 30.0 for k, v in compiles.items() if k.startswith("vdn_ignt")),
        }
    return out


def log(message: str) -> None:
    print(re.sub(r"\s+", " ", message)[:300], file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algos", nargs="*", default=None, help=f"default: {' '.join(ALL_ALGOS)}")
    p.add_argument("--steps", type=float, default=1e5, help="env steps per seed, algos runs")
    p.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET,
        help="JaxMARL's TOTAL_TIMESTEPS that the schedules and evaluation interval follow "
        "(peer_jaxmarl.py's larger --peer-steps)",
    )
    p.add_argument("--scaling-seeds", type=int, nargs="+", default=[1, 8])
    p.add_argument("--scaling-steps", type=float, default=4e4, help="env steps per seed")
    p.add_argument("--scaling-chunks", type=int, default=4, help="chunks per scaling run")
    p.add_argument("--scaling-rounds", type=int, default=3, help="interleaved chunks per variant")
    p.add_argument("--no-scaling", action="store_true")
    p.add_argument(
        "--length-buckets",
        type=int,
        default=0,
        help="also time QMIX on smac:8m with this many length buckets against 1 (0: skip)",
    )
    add_common_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    steps, scaling_steps, budget = int(args.steps), int(args.scaling_steps), int(args.budget)
    algos = list(ALL_ALGOS if args.algos is None else args.algos)
    if args.quick:
        steps, scaling_steps, budget = 10_000, 10_000, 20_000
        algos = ["vdn", "vdn_ignt"] if args.algos is None else algos
        args.scaling_seeds = [1, 2]
    fields, mapping = bench_settings(steps, budget, args.quick, args.seed)

    report: dict[str, Any] = {
        "bench": "training throughput (experiments/bench/train.py)",
        "machine": machine(),
        "steps_per_seed": {"algos": steps, "scaling": scaling_steps, "budget": budget},
        "settings": {"config": fields, "jaxmarl_ql_rnn_mpe_to_config": mapping},
        "env_steps": "real env steps (padding after an episode's end not counted), summed over seeds",
    }
    started = time.perf_counter()
    report["algos"] = {}
    for algo in algos:
        report["algos"][algo] = measure_ours(fields | {"algo": algo, "seeds": 1}, args.timeout)
        result = report["algos"][algo]
        log(f"{algo}: {result.get('env_steps_per_s', result.get('error'))}")
    if not args.no_scaling:
        report["scaling"] = scaling_report(args, fields, scaling_steps)
    if args.length_buckets:
        report["length_buckets"] = length_buckets_report(args, steps)
        log(f"length buckets: {report['length_buckets'].get('median_ratio')}")
    report["targets"] = targets(report)
    finish(report, started, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
