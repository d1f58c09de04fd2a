"""Our training throughput against JaxMARL's QMIX, the peer, at the same settings.

Prints one JSON object (``--out FILE`` also writes it).

* ``peer``: JaxMARL's QMIX (``baselines/QLearning/qmix_rnn.py +alg=ql_rnn_mpe``) on
  ``MPE_simple_spread_v3``, run by JaxMARL's own interpreter (``--jaxmarl-python``, else
  ``$JAXMARL_PYTHON``: a venv of its own, since JaxMARL pins an older jax than this project).
  In process (``jaxmarl_timer.py``: trace, XLA compile and run of ``jit(vmap(train))`` timed
  apart) as the headline; and, as a cross-check, the unmodified script as a whole process at
  two budgets: the steady rate is ``Δsteps / Δwall`` and the fixed cost
  ``wall(small) - small / rate`` is startup plus compile (the interpreter's start and imports
  are timed apart and subtracted for ``compile_s``).
* ``algos``: ours (``train.py``'s measurement, default ``qmix``) at JaxMARL's settings
  mapped onto our Config (``settings.py``).
* ``paired`` (``--paired-rounds R``, default 3): the peer's in-process run and our ``qmix``
  run in turn, R times, each in a fresh process. A shared machine's speed drifts between
  processes (the same QMIX run took 15.8k to 21.9k env-steps/s in three runs minutes apart),
  so the ratio within a round, and its median over the rounds, is the comparison to read.

    python experiments/bench/peer_jaxmarl.py --jaxmarl-repo JAXMARL_CHECKOUT \
        --jaxmarl-python JAXMARL_VENV/bin/python --out peer.json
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
import tempfile
import time
from typing import Any

from experiments.bench.child import rounded, run_child
from experiments.bench.settings import (
    JAXMARL_ENVS,
    JAXMARL_EPISODE_STEPS,
    add_common_args,
    bench_settings,
    finish,
    machine,
)
from experiments.bench.train import log, measure_ours

JAXMARL_SCRIPT = "baselines/QLearning/qmix_rnn.py"
TIMER = Path(__file__).resolve().with_name("jaxmarl_timer.py")
WHAT = "JaxMARL QMIX (baselines/QLearning/qmix_rnn.py +alg=ql_rnn_mpe, MPE_simple_spread_v3)"


def jaxmarl_steps(total_timesteps: int) -> int:
    """Env steps JaxMARL actually takes for a TOTAL_TIMESTEPS budget (whole updates only)."""
    per_update = JAXMARL_EPISODE_STEPS * JAXMARL_ENVS
    return (total_timesteps // per_update) * per_update


def peer_env() -> dict[str, str]:
    """The peer's child environment: no wandb, full Hydra errors, none of our PYTHONPATH."""
    env = dict(os.environ, WANDB_MODE="disabled", HYDRA_FULL_ERROR="1")
    env.pop("PYTHONPATH", None)
    return env


def measure_peer_inprocess(
    repo: str, python: str, total: int, seed: int, timeout: float
) -> dict[str, Any]:
    """JaxMARL's train at one budget with compile and run timed apart (``jaxmarl_timer.py``)."""
    cmd = [python, str(TIMER), str(Path(repo).resolve()), str(total), str(seed)]
    with tempfile.TemporaryDirectory() as tmp:
        child = run_child(cmd, Path(tmp), peer_env(), timeout)
    if child["rc"] != 0:
        return {
            "skipped": f"in-process timer failed (exit {child['rc']}): {child['stderr'][-1500:]}"
        }
    r = json.loads(child["stdout"].strip().splitlines()[-1])
    return rounded(
        {
            "method": "one process: .lower() / .compile() / run of jit(vmap(train)) timed apart "
            "(run includes its evaluation every 5% on 512 envs)",
            "total_timesteps": total,
            "env_steps": r["env_steps"],
            "compile_s": r["trace_s"] + r["xla_compile_s"],
            "trace_s": r["trace_s"],
            "xla_compile_s": r["xla_compile_s"],
            "run_s": r["run_s"],
            "env_steps_per_s": r["env_steps"] / r["run_s"],
            "peak_memory_mb": round(child["maxrss_mb"], 1),
            "process_wall_s": child["wall_s"],
            "loadavg": child["loadavg_before"],
        }
    )


def script_two_budgets(
    repo: str, python: str, budgets: tuple[int, int], seed: int, timeout: float
) -> dict[str, Any]:
    """The unmodified script as a whole process at two budgets: rate and fixed cost."""
    env = peer_env()
    imports = "import jax, jaxmarl, hydra, omegaconf, wandb, flashbax, chex, optax, flax"
    with tempfile.TemporaryDirectory() as tmp:
        startup = run_child([python, "-c", imports], Path(tmp), env, timeout)
        if startup["rc"] != 0:
            return {"skipped": f"imports failed: {startup['stderr'][-1500:]}", "what": WHAT}
        runs = []
        for total in budgets:
            cmd = [
                python,
                str(Path(repo) / JAXMARL_SCRIPT),
                "+alg=ql_rnn_mpe",
                f"alg.TOTAL_TIMESTEPS={total}",
                "NUM_SEEDS=1",
                f"SEED={seed}",
                "WANDB_MODE=disabled",
                "SAVE_PATH=null",
                f"hydra.run.dir={tmp}/hydra",
                "hydra.output_subdir=null",
            ]
            child = run_child(cmd, Path(tmp), env, timeout)
            if child["rc"] != 0:
                why = f"run failed (exit {child['rc']}): {child['stderr'][-1500:]}"
                return {"skipped": why, "what": WHAT}
            runs.append(
                {
                    "total_timesteps": total,
                    "env_steps": jaxmarl_steps(total),
                    "wall_s": round(child["wall_s"], 3),
                    "peak_memory_mb": round(child["maxrss_mb"], 1),
                    "loadavg": child["loadavg_before"],
                }
            )
    small, big = runs
    if big["wall_s"] <= small["wall_s"]:
        why = "the larger budget did not take longer (load noise)"
        return {"what": WHAT, "skipped": why, "runs": runs}
    rate = (big["env_steps"] - small["env_steps"]) / (big["wall_s"] - small["wall_s"])
    fixed = small["wall_s"] - small["env_steps"] / rate
    return rounded(
        {
            "what": WHAT,
            "method": (
                "wall clock of the whole child process at two budgets; env_steps_per_s = "
                "Δsteps/Δwall (steady, includes its evaluation every 5% on 512 envs); "
                "fixed_cost_s = wall(small) - steps(small)/rate = startup + compile; "
                "compile_s = fixed_cost_s - startup_s (python start + imports, timed alone)"
            ),
            "runs": runs,
            "env_steps_per_s": rate,
            "fixed_cost_s": fixed,
            "startup_s": startup["wall_s"],
            "compile_s": fixed - startup["wall_s"],
            "peak_memory_mb": max(r["peak_memory_mb"] for r in runs),
        }
    )


def measure_peer(
    repo: str | None, python: str | None, budgets: tuple[int, int], seed: int, timeout: float
) -> dict[str, Any]:
    """The in-process numbers are the headline (compile apart from the run); the two-budget
    whole-process timing of the unmodified script is the cross-check."""
    if not repo or not python:
        return {"skipped": "no --jaxmarl-repo / --jaxmarl-python given", "what": WHAT}
    script = Path(repo) / JAXMARL_SCRIPT
    if not script.is_file() or not Path(python).exists():
        return {"skipped": f"{script} or {python} not found", "what": WHAT}
    inproc = measure_peer_inprocess(repo, python, budgets[-1], seed, timeout)
    two = script_two_budgets(repo, python, budgets, seed, timeout)
    out = {"what": WHAT, "in_process": inproc, "script_two_budgets": two}
    for name, source in (("in_process", inproc), ("script_two_budgets", two)):
        if "env_steps_per_s" in source:
            out |= {k: source[k] for k in ("env_steps_per_s", "compile_s", "peak_memory_mb")}
            out["headline_from"] = name
            break
    return out


def paired_rounds(fields: dict[str, Any], args: argparse.Namespace, budget: int) -> dict[str, Any]:
    """Our QMIX and the peer's, ``args.paired_rounds`` times in turn (each a fresh process):
    on a machine whose speed drifts between processes, the ratio within a round is the
    comparison, and the median over rounds the headline."""

    def run_peer() -> dict[str, Any]:
        python, repo = args.jaxmarl_python, args.jaxmarl_repo
        return measure_peer_inprocess(repo, python, budget, args.seed, args.timeout)

    def run_ours() -> dict[str, Any]:
        return measure_ours(fields | {"algo": "qmix", "seeds": 1}, args.timeout)

    rows = []
    for k in range(args.paired_rounds):
        # Alternate which goes first, so that a drift within a round favours neither.
        if k % 2 == 0:
            peer, ours = run_peer(), run_ours()
        else:
            ours, peer = run_ours(), run_peer()
        if "env_steps_per_s" not in peer or "env_steps_per_s" not in ours:
            return {"skipped": "a paired run failed", "peer": peer, "qmix": ours}
        row = {
            "peer": peer["env_steps_per_s"],
            "qmix": ours["env_steps_per_s"],
            "peer_first": k % 2 == 0,
        }
        row["ratio"] = round(row["qmix"] / row["peer"], 3)
        row["loadavg"] = ours["loadavg"]
        rows.append(row)
        log(f"paired round: {row}")
    ratios = [r["ratio"] for r in rows]
    return {
        "method": "per round: the peer's in-process run and our qmix (bench settings), each in "
        "its own process, the peer first in even rounds and second in odd ones; ratio = ours / "
        "peer within the round",
        "rounds": rows,
        "median_ratio": statistics.median(ratios),
        "min_ratio": min(ratios),
        "max_ratio": max(ratios),
    }


def targets(report: dict[str, Any]) -> dict[str, Any]:
    """The issue's target: at least 1.5x JaxMARL's QMIX env-steps/s."""
    peer = report.get("peer", {})
    if "env_steps_per_s" not in peer:
        return {}
    ratios = {
        a: round(r["env_steps_per_s"] / peer["env_steps_per_s"], 3)
        for a, r in report["algos"].items()
        if "env_steps_per_s" in r
    }
    out = {
        "ratio_by_algo": ratios,
        "met_by": sorted(a for a, v in ratios.items() if v >= 1.5),
        "missed_by": sorted(a for a, v in ratios.items() if v < 1.5),
    }
    paired = report.get("paired", {})
    if "median_ratio" in paired:
        out["qmix_paired_median"] = {
            "ratio": paired["median_ratio"],
            "met": paired["median_ratio"] >= 1.5,
            "rounds": len(paired["rounds"]),
        }
    return {"at_least_1.5x_jaxmarl_qmix": out}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jaxmarl-repo", help="a checkout of JaxMARL")
    p.add_argument(
        "--jaxmarl-python",
        default=os.environ.get("JAXMARL_PYTHON"),
        help="the interpreter of a venv with JaxMARL installed (default: $JAXMARL_PYTHON)",
    )
    p.add_argument("--algos", nargs="+", default=["qmix"], help="ours, at the same settings")
    p.add_argument("--steps", type=float, default=1e5, help="env steps per seed, our runs")
    p.add_argument(
        "--peer-steps",
        type=float,
        nargs=2,
        default=[1e5, 2e5],
        help="JaxMARL's two TOTAL_TIMESTEPS budgets; the larger sets the shared settings",
    )
    p.add_argument(
        "--paired-rounds",
        type=int,
        default=3,
        help="rounds of (peer, our qmix) timed in turn, for the drift-robust ratio (0: skip)",
    )
    add_common_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    steps = int(args.steps)
    budgets = tuple(sorted(int(b) for b in args.peer_steps))
    if args.quick:
        steps, budgets = 10_000, (10_000, 20_000)
    fields, mapping = bench_settings(steps, budgets[-1], args.quick, args.seed)
    report: dict[str, Any] = {
        "bench": "training throughput against JaxMARL's QMIX (experiments/bench/peer_jaxmarl.py)",
        "machine": machine(),
        "steps_per_seed": {"algos": steps, "peer": budgets},
        "settings": {"config": fields, "jaxmarl_ql_rnn_mpe_to_config": mapping},
    }
    started = time.perf_counter()
    # The peer and its counterpart back to back.
    report["peer"] = measure_peer(
        args.jaxmarl_repo, args.jaxmarl_python, budgets, args.seed, args.timeout
    )
    log(f"peer: {report['peer'].get('env_steps_per_s', report['peer'].get('skipped'))}")
    report["algos"] = {}
    for algo in args.algos:
        report["algos"][algo] = measure_ours(fields | {"algo": algo, "seeds": 1}, args.timeout)
    if args.paired_rounds and "env_steps_per_s" in report["peer"] and "qmix" in args.algos:
        report["paired"] = paired_rounds(fields, args, budgets[-1])
    report["targets"] = targets(report)
    finish(report, started, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
