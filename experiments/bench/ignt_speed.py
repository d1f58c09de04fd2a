"""X+IGNT's training speed against X's, and hours per 1e6 env steps for every algorithm.

Prints one JSON object (``--out FILE`` also writes it).

* Default (``ratios``): for each X in VDN, QMIX, QTRAN, FOP and each setting (``smac:8m`` under
  the ``pymarl`` preset, MPE cooperative navigation under the ``mpe`` preset), X and X_ignt
  with each actor estimator are compiled in one child process and their training chunks
  timed in turn (``--rounds`` each, after ``--warmup`` chunks that fill the replay), so that
  the drift of a shared machine hits them alike. A chunk's rate is its real env steps over
  its wall time; ``ratio`` is the median over the rounds of X_ignt's rate over X's in the same
  round. Targets (issue 14): smac:8m ``sample`` >= 0.5x, ``exact`` >= 0.2x; MPE ``sample``
  >= 0.7x. Beside it, ``<estimator>_chunk_time``: X's chunk time over X_ignt's, the cost of
  the same episodes and updates, and each variant's mean episode length (a variant whose
  episodes are shorter takes fewer env steps for the same work).
* ``--hours-table``: hours per 1e6 env steps (per seed: a 4-seed run's wall time until every
  seed has taken 1e6 steps) for every algorithm on ``smac:1c3s5z``, ``3s_vs_5z``, ``MMM2``,
  ``8m``, with 1 and 4 vmapped seeds, under ``pymarl`` (8 updates per 8 episodes) and
  ``pymarl-parallel`` (1 update per 8 episodes), the two settings alternating in one process.
  The default timing window is short (``--rounds 2`` chunks of ``--chunk-iterations 2``),
  so the figures are rough: they are rates early in training, where SMAC episodes are
  short (random policies), and the update's cost per env step grows as episodes shorten
  (updates are per episode, and each runs over the padded episode limit).

Chunks include the training's greedy tests of ``eval_episodes`` (8 here) episodes where one
is due, as every training chunk does (at each multiple of ``eval_interval`` env steps, set to
the chunk's full-length step count: every chunk on MPE, some on SMAC). The CPU may be shared: ``os.getloadavg()`` is recorded with each group,
and medians are reported.

    python experiments/bench/ignt_speed.py --out ignt_speed.json
    python experiments/bench/ignt_speed.py --hours-table --out hours.json
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json
import os
import statistics
import time
from typing import Any

from experiments.bench.child import loadavg, run_function

GROUPS = ("vdn", "qmix", "qtran", "fop")
ESTIMATORS = ("sample", "exact")
RATIO_SETTINGS = {"smac:8m": "pymarl", "mpe:cooperative_navigation": "mpe"}
# Iterations per timed chunk: about 4k env steps on MPE (25-step episodes), 4 iterations
# (32 episodes, 32 updates under pymarl) on SMAC.
RATIO_CHUNK_ITERATIONS = {"smac:8m": 4, "mpe:cooperative_navigation": 20}
TARGETS = {("smac:8m", "sample"): 0.5, ("smac:8m", "exact"): 0.2}
TARGETS |= {("mpe:cooperative_navigation", "sample"): 0.7}
HOURS_MAPS = ("smac:1c3s5z", "smac:3s_vs_5z", "smac:MMM2", "smac:8m")
HOURS_SETTINGS = ("pymarl", "pymarl-parallel")
# Every algorithm but the *_mac ablations, which cost what *_ignt does without the transform:
# vdn_mac stands for them.
HOURS_ALGOS = (*GROUPS, *(f"{x}_ignt" for x in GROUPS), "vdn_mac")
EVAL_EPISODES = 8


def fields_for(preset_name: str, algo: str, env: str, chunk_iterations: int, **overrides) -> dict:
    """``preset(preset_name, algo, env)`` with chunks of ``chunk_iterations`` iterations."""
    import envs
    from ignt_jax.config import preset

    overrides = {k: v for k, v in overrides.items() if v is not None}
    base = preset(preset_name, algo=algo, env=env, **overrides)
    limit = envs.make(env, **base.env_params).max_steps
    return base.replace(
        eval_interval=chunk_iterations * base.n_envs * limit,
        eval_episodes=EVAL_EPISODES,
        total_steps=10**9,
    ).to_dict()


# ----- the child: variants compiled together, chunks timed in turn ------------------------
def worker(spec: dict[str, Any]) -> dict[str, Any]:
    """``spec = {"variants": {name: config fields}, "rounds": R, "warmup": W}`` -> per
    variant its compile time, chunk times, env steps and rates, in the order timed."""
    import jax
    import numpy as np

    from ignt_jax.config import Config
    from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds

    runs = {}
    for name, fields in spec["variants"].items():
        config = Config.from_dict(fields)
        init, step, _ = make_train(config)
        start = time.perf_counter()
        carry = jax.jit(vmap_seeds(init))(seed_keys(config))
        step = jax.jit(vmap_seeds(step), donate_argnums=0).lower(carry).compile()
        compile_s = time.perf_counter() - start
        last = (0, 0)  # env steps and episodes so far, summed over the seeds
        for _ in range(spec["warmup"]):  # the replay fills; updates start
            carry, metrics = step(carry)
            metrics = jax.device_get(metrics)
            last = (int(np.sum(metrics["env_steps"])), int(np.sum(metrics["episodes"])))
        runs[name] = {
            "step": step,
            "carry": carry,
            "compile_s": compile_s,
            "seeds": config.seeds,
            "last": last,
            "chunk_s": [],
            "env_steps": [],
            "episodes": [],
        }
    for _ in range(spec["rounds"]):
        for run in runs.values():
            start = time.perf_counter()
            run["carry"], metrics = run["step"](run["carry"])
            metrics = jax.device_get(metrics)
            run["chunk_s"].append(time.perf_counter() - start)
            steps, episodes = int(np.sum(metrics["env_steps"])), int(np.sum(metrics["episodes"]))
            run["env_steps"].append(steps - run["last"][0])
            run["episodes"].append(episodes - run["last"][1])
            run["last"] = (steps, episodes)
    return {
        name: {
            "compile_s": round(r["compile_s"], 1),
            "seeds": r["seeds"],
            "chunk_s": [round(t, 3) for t in r["chunk_s"]],
            "env_steps": r["env_steps"],
            "rates": [s / t for s, t in zip(r["env_steps"], r["chunk_s"])],
            "mean_episode_length": sum(r["env_steps"]) / max(1, sum(r["episodes"])),
        }
        for name, r in runs.items()
    }


def run_worker(spec: dict[str, Any], timeout: float) -> dict[str, Any]:
    """:func:`worker` in a fresh child process (its own compile cache and memory)."""
    out = run_function("ignt_speed:worker", spec, timeout)
    load = out["child"]["loadavg_before"]
    if "error" in out:
        return {"error": out["error"], "load_before": load}
    return out["result"] | {"load_before": load, "load_after": loadavg()}


def median_rate(run: dict[str, Any]) -> float:
    return statistics.median(run["rates"])


def hours_per_1e6(rate: float, seeds: int) -> float:
    """Hours for every one of ``seeds`` vmapped seeds to take 1e6 env steps, at ``rate`` env
    steps/s summed over the seeds (so a seed's 1e6 steps take ``seeds / rate`` s)."""
    return round(1e6 * seeds / rate / 3600, 2)


def paired_ratio(run: dict[str, Any], base: dict[str, Any]) -> float:
    """The median over rounds of ``run``'s rate over ``base``'s in the same round."""
    return statistics.median(a / b for a, b in zip(run["rates"], base["rates"]))


def chunk_time_ratio(run: dict[str, Any], base: dict[str, Any]) -> float:
    """The median over rounds of ``base``'s chunk time over ``run``'s in the same round: the
    cost of the same episodes and updates, whatever the env steps those episodes hold."""
    return statistics.median(b / a for a, b in zip(run["chunk_s"], base["chunk_s"]))


# ----- the two reports ----------------------------------------------------------------------
def ratios_report(args: argparse.Namespace) -> dict[str, Any]:
    table: dict[str, Any] = {}
    raw: dict[str, Any] = {}
    for env, preset_name in RATIO_SETTINGS.items():
        if env not in args.envs:
            continue
        table[env], raw[env] = {}, {}
        chunk = args.chunk_iterations or RATIO_CHUNK_ITERATIONS[env]
        for x in args.groups:
            buf = {"buffer_size": args.buffer_size}
            variants = {x: fields_for(preset_name, x, env, chunk, **buf)}
            for est in args.estimators:
                variants[f"{x}_ignt:{est}"] = fields_for(
                    preset_name, f"{x}_ignt", env, chunk, actor_estimator=est, **buf
                )
            spec = {"variants": variants, "rounds": args.rounds, "warmup": args.warmup}
            _log(f"{env} {x}: {', '.join(variants)}")
            result = run_worker(spec, args.timeout)
            raw[env][x] = result
            if "error" in result:
                table[env][x] = {"error": result["error"][-300:]}
                continue
            row = {
                f"{x}_steps_per_s": round(median_rate(result[x])),
                f"{x}_mean_episode_length": round(result[x]["mean_episode_length"], 1),
            }
            for est in args.estimators:
                run = result[f"{x}_ignt:{est}"]
                row[f"ignt_{est}_steps_per_s"] = round(median_rate(run))
                row[est] = round(paired_ratio(run, result[x]), 3)
                row[f"{est}_chunk_time"] = round(chunk_time_ratio(run, result[x]), 3)
                row[f"{est}_mean_episode_length"] = round(run["mean_episode_length"], 1)
            table[env][x] = row
            _log(json.dumps(row))
    targets = {
        f"{env} {est}": {
            "target": t,
            "met": {x: row[est] >= t for x, row in table.get(env, {}).items() if est in row},
        }
        for (env, est), t in TARGETS.items()
        if env in table
    }
    return {"ratios": table, "targets": targets, "runs": raw}


def hours_report(args: argparse.Namespace) -> dict[str, Any]:
    """Hours per 1e6 env steps (per seed) for each map, algorithm, seed count and setting."""
    table: dict[str, Any] = {}
    raw: dict[str, Any] = {}
    for env in args.maps:
        table[env], raw[env] = {}, {}
        for algo in args.algos:
            for seeds in args.seeds:
                over = {"seeds": seeds, "buffer_size": args.buffer_size}
                if algo.endswith(("_ignt", "_mac")) and args.estimator:
                    over["actor_estimator"] = args.estimator
                variants = {
                    s: fields_for(s, algo, env, args.chunk_iterations, **over)
                    for s in args.settings
                }
                spec = {"variants": variants, "rounds": args.rounds, "warmup": args.warmup}
                _log(f"{env} {algo} seeds={seeds}")
                result = run_worker(spec, args.timeout)
                key = f"{algo} x{seeds}"
                raw[env][key] = result
                if "error" in result:
                    table[env][key] = {"error": result["error"][-300:]}
                    continue
                first = result[args.settings[0]]
                table[env][key] = {
                    s: hours_per_1e6(median_rate(result[s]), seeds) for s in args.settings
                } | {"mean_episode_length": round(first["mean_episode_length"], 1)}
                _log(json.dumps(table[env][key]))
                if args.out:  # partial results survive an interrupted table
                    _write(args.out, {"hours_per_1e6_env_steps": table})
    return {"hours_per_1e6_env_steps": table, "runs": raw}


def _write(path: str, report: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(report, indent=1) + "\n")


def _log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours-table", action="store_true")
    p.add_argument("--groups", nargs="+", default=list(GROUPS), choices=GROUPS)
    p.add_argument("--estimators", nargs="+", default=list(ESTIMATORS))
    p.add_argument("--envs", nargs="+", default=list(RATIO_SETTINGS))
    p.add_argument("--maps", nargs="+", default=list(HOURS_MAPS))
    p.add_argument("--algos", nargs="+", default=list(HOURS_ALGOS))
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 4])
    p.add_argument(
        "--settings",
        nargs="+",
        default=list(HOURS_SETTINGS),
        choices=HOURS_SETTINGS,
        help="hours table: the presets timed in one child (default: both; one alone where "
        "both in one child would pass --timeout)",
    )
    p.add_argument(
        "--estimator", default=None, help="hours table: X_ignt's actor_estimator (Config's)"
    )
    p.add_argument("--rounds", type=int, default=None, help="timed chunks per variant")
    p.add_argument("--warmup", type=int, default=2, help="chunks before timing")
    p.add_argument(
        "--chunk-iterations", type=int, default=None, help="default: 2 (hours), per env (ratios)"
    )
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per child process")
    p.add_argument(
        "--buffer-size",
        type=int,
        default=None,
        help="replay capacity (default: the preset's); a short timing run stores fewer "
        "episodes than either, so a smaller one changes nothing but the memory",
    )
    p.add_argument("--out")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.rounds is None:
        args.rounds = 2 if args.hours_table else 3
    if args.chunk_iterations is None and args.hours_table:
        args.chunk_iterations = 2
    start = time.time()
    report = hours_report(args) if args.hours_table else ratios_report(args)
    report = {
        "mode": "hours_table" if args.hours_table else "ratios",
        "settings": {
            k: getattr(args, k)
            for k in (
                "rounds",
                "warmup",
                "chunk_iterations",
                "estimators",
                "estimator",
                "buffer_size",
            )
        }
        | {"eval_episodes": EVAL_EPISODES, "cpu_count": os.cpu_count()},
        "wall_s": round(time.time() - start),
    } | report
    print(json.dumps(report, indent=1))
    if args.out:
        _write(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
