"""Training throughput: env-steps/s, compile time, seed scaling and peak memory per algorithm.

Prints one JSON object (``--out FILE`` also writes it). Every measurement runs in a fresh
subprocess, so that each one's peak memory (``ru_maxrss`` of that child, from ``os.wait4``)
is its own and no compile cache is shared.

* ``scaling``: ``vdn_ignt`` with 1 and with 8 vmapped seeds — compile time of
  ``jit(vmap(init))`` and of ``jit(vmap(step))`` (``.lower()`` = trace, ``.compile()`` = XLA,
  timed apart), then steady env-steps/s over the chunks after the first (env steps = real env
  steps summed over the seeds).
  Then ``interleaved``: both seed counts compiled in one process and their chunks timed in
  turn, so that the drift of a shared machine's speed (seen here: 2x within minutes) hits
  them alike; the 8-vs-1 target is judged on its median ratio.
* ``algos``: the same numbers for each algorithm with 1 seed.
* ``length_buckets`` (``--length-buckets K``): QMIX with PyMARL's defaults on ``smac:8m``,
  whose episodes mostly end well before the limit, with ``length_buckets`` 1 and K, chunks
  interleaved, and each compiled in its own process for its compile time.
* ``peer``: JaxMARL's QMIX (``baselines/QLearning/qmix_rnn.py +alg=ql_rnn_mpe``) on
  ``MPE_simple_spread_v3``, run as a child process of ``--jaxmarl-python``. It compiles and
  runs its whole training under one ``jit``, so it is timed at two budgets: the steady rate is
  ``Δsteps / Δwall`` and the fixed cost ``wall(small) - small / rate`` is startup plus compile
  (the interpreter's start and imports are timed apart and subtracted for ``compile_s``).
* ``paired`` (``--paired-rounds R``, default 3): the peer's in-process run and our ``qmix`` run
  in turn, R times, each in a fresh process. This machine's speed drifts between processes
  (the same QMIX run took 15.8k to 21.9k env-steps/s in three bench runs minutes apart), so
  the ratio within a round, and its median over the rounds, is the comparison to read.

The settings are JaxMARL's ``ql_rnn_mpe`` mapped onto our Config (``settings`` in the output
says how). The two CPU cores may be shared: ``os.getloadavg()`` is recorded with each number.

    python experiments/bench_train.py --jaxmarl-repo JAXMARL_CHECKOUT --out bench_train.json
    python experiments/bench_train.py --quick
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ignt_jax.config import ALGOS

ROOT = Path(__file__).resolve().parent.parent
# Every algorithm except the *_mac ablations, which cost what *_ignt does without the
# transform: vdn_mac stands for them.
ALL_ALGOS = (*(a for a in ALGOS if not a.endswith("_mac")), "vdn_mac")
# The peer's interpreter: --jaxmarl-python, else $JAXMARL_PYTHON (a venv of its own: JaxMARL pins
# an older jax than this project).
DEFAULT_JAXMARL_PYTHON = os.environ.get("JAXMARL_PYTHON")
JAXMARL_SCRIPT = "baselines/QLearning/qmix_rnn.py"
JAXMARL_EPISODE_STEPS = 26  # NUM_STEPS in ql_rnn_mpe: every step is a real env step (auto-reset)
JAXMARL_ENVS = 8
JAXMARL_LEARNING_STARTS = 10_000  # env steps before its first update


# ----- settings ---------------------------------------------------------------------------
def jaxmarl_settings(total_steps: int, budget: int) -> tuple[dict[str, Any], dict[str, str]]:
    """JaxMARL's ``ql_rnn_mpe`` at TOTAL_TIMESTEPS=``budget`` on our Config (a run of
    ``total_steps``): ``(config fields, how each was mapped)``. Schedules and the evaluation
    interval follow ``budget``, so the evaluation cost per env step matches JaxMARL's."""
    fields = {
        "env": "mpe:cooperative_navigation",
        "total_steps": total_steps,
        "n_envs": 8,
        "buffer_size": 5000,
        "batch_size": 32,
        "updates_per_iteration": 1,
        "hidden_dim": 64,
        "mixing_embed_dim": 32,
        "hypernet_embed": 128,
        "lr": 0.005,
        "actor_lr": 0.005,
        "optimizer": "adam",
        "grad_clip": 25.0,
        "gamma": 0.9,
        "target_update_interval": 200 * 8,
        "epsilon_start": 1.0,
        "epsilon_finish": 0.05,
        "epsilon_anneal_steps": int(0.1 * budget),
        "learning_starts": JAXMARL_LEARNING_STARTS,
        "eval_interval": max(1, budget // 20),
        "eval_episodes": 512,
    }
    mapping = {
        "ENV_NAME=MPE_simple_spread_v3": "env=mpe:cooperative_navigation (simple_spread, N=3)",
        "NUM_STEPS=26": "episode limit 25 (our env's; JaxMARL runs 26 auto-reset steps per rollout, all counted)",
        "NUM_ENVS=8": "n_envs=8",
        "BUFFER_SIZE=5000": "buffer_size=5000 episodes (JaxMARL: 5000 // 8 = 625 per env x 8)",
        "BUFFER_BATCH_SIZE=32": "batch_size=32 episodes",
        "NUM_EPOCHS=1": "updates_per_iteration=1",
        "HIDDEN_SIZE=64": "hidden_dim=64 (GRU)",
        "MIXER_EMBEDDING_DIM=32": "mixing_embed_dim=32",
        "MIXER_HYPERNET_HIDDEN_DIM=128": "hypernet_embed=128",
        "MIXER_INIT_SCALE=0.001": "not mapped (initialisation only)",
        "LR=0.005": "lr=0.005, actor_lr=0.005",
        "LR_LINEAR_DECAY=True": "not mapped (constant lr)",
        "optax.radam": "optimizer=adam (closest; same cost)",
        "MAX_GRAD_NORM=25": "grad_clip=25",
        "GAMMA=0.9": "gamma=0.9",
        "TARGET_UPDATE_INTERVAL=200 (updates), TAU=1": "target_update_interval=1600 episodes (200 iterations x 8), hard copy",
        "EPS_START=1.0, EPS_FINISH=0.05, EPS_DECAY=0.1": f"epsilon 1.0 -> 0.05 over epsilon_anneal_steps={int(0.1 * budget)} (10% of the budget)",
        "LEARNING_STARTS=10000": f"learning_starts={JAXMARL_LEARNING_STARTS} (no update before; at budget 2e5 that is the first chunk, which the steady rate leaves out)",
        "TEST_INTERVAL=0.05, TEST_NUM_ENVS=512, TEST_NUM_STEPS=30": f"eval_interval={max(1, budget // 20)} env steps (one chunk = 5% of the budget), eval_episodes=512 (25 steps each)",
        "TOTAL_TIMESTEPS": f"{budget} (the larger peer budget); ours run total_steps={total_steps} per measurement (the rate is steady-state, after compile)",
    }
    return fields, mapping


# ----- one measurement of ours (runs in a child process) ------------------------------------
def worker(fields: dict[str, Any]) -> dict[str, Any]:
    """Compile and train one config; ``-> timings``. Runs in its own process."""
    import resource

    import jax
    import numpy as np

    import envs
    from ignt_jax.config import Config
    from ignt_jax.loop import make_train, seed_keys, vmap_seeds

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
        "final_eval_return": float(np.mean(metrics["eval_return"])),
        "worker_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def interleaved_worker(fields: dict[str, Any], variants: dict[str, dict], rounds: int) -> dict:
    """Configs compared on a machine whose speed drifts: every variant (``fields`` with its
    overrides) compiled in one process, then their chunks timed in turn (``rounds`` each,
    after one chunk that fills the replay), so that a slow spell of the machine hits all of
    them alike. ``median_ratio`` / ``min_ratio``: the last variant's chunk time over the
    first's."""
    import statistics

    import jax

    from ignt_jax.config import Config
    from ignt_jax.loop import make_train, seed_keys, vmap_seeds

    runs = {}
    for name, overrides in variants.items():
        config = Config(**fields | overrides)
        init, step, _ = make_train(config)
        carry = jax.jit(vmap_seeds(init))(seed_keys(config))
        step = jax.jit(vmap_seeds(step), donate_argnums=0)
        carry, metrics = step(carry)
        jax.block_until_ready(metrics)
        runs[name] = {"step": step, "carry": carry, "chunk_s": []}
    for _ in range(rounds):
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


def run_interleaved(spec: dict[str, Any], timeout: float) -> dict[str, Any]:
    """:func:`interleaved_worker` in a child process."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--interleaved-worker", json.dumps(spec)]
    child = run_child(cmd, ROOT, dict(os.environ), timeout)
    if child["rc"] != 0:
        return {"error": f"exit {child['rc']}: {child['stderr'][-2000:]}"}
    return json.loads(child["stdout"].strip().splitlines()[-1])


# ----- child processes --------------------------------------------------------------------
def run_child(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> dict[str, Any]:
    """Run ``cmd``; ``-> {rc, wall_s, maxrss_mb, stdout, stderr, load_before}``."""
    load = os.getloadavg()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err)
        deadline = start + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {
            "rc": proc.returncode,
            "wall_s": wall,
            "maxrss_mb": usage.ru_maxrss / 1024,
            "stdout": out.read(),
            "stderr": err.read(),
            "loadavg_before": [round(x, 2) for x in load],
        }


def measure_ours(fields: dict[str, Any], timeout: float) -> dict[str, Any]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(fields)]
    child = run_child(cmd, ROOT, dict(os.environ), timeout)
    if child["rc"] != 0:
        return {
            "algo": fields["algo"],
            "error": f"exit {child['rc']}: {child['stderr'][-2000:]}",
            "loadavg": child["loadavg_before"],
        }
    result = json.loads(child["stdout"].strip().splitlines()[-1])
    result["peak_memory_mb"] = round(child["maxrss_mb"], 1)
    result["process_wall_s"] = child["wall_s"]
    result["loadavg"] = child["loadavg_before"]
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    return _rounded(result)


def _rounded(d: dict[str, Any]) -> dict[str, Any]:
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in d.items()}


# ----- the peer: JaxMARL's QMIX ---------------------------------------------------------------
def jaxmarl_steps(total_timesteps: int) -> int:
    """Env steps JaxMARL actually takes for a TOTAL_TIMESTEPS budget (whole updates only)."""
    per_update = JAXMARL_EPISODE_STEPS * JAXMARL_ENVS
    return (total_timesteps // per_update) * per_update


# Run inside the JaxMARL python: imports the baseline script from the checkout (nothing of it
# is copied here), builds its config as Hydra would (config.yaml merged with alg/ql_rnn_mpe.yaml),
# and times trace, XLA compile and the run of jit(vmap(train)) apart.
PEER_TIMER = r"""
import json, sys, time, resource
import yaml, jax
repo, total, seed = sys.argv[1], int(float(sys.argv[2])), int(sys.argv[3])
qdir = repo + "/baselines/QLearning"
sys.path.insert(0, qdir)
import qmix_rnn
base = yaml.safe_load(open(qdir + "/config/config.yaml"))
alg = yaml.safe_load(open(qdir + "/config/alg/ql_rnn_mpe.yaml"))
config = {**base, **alg, "TOTAL_TIMESTEPS": total, "SEED": seed, "NUM_SEEDS": 1,
          "WANDB_MODE": "disabled", "SAVE_PATH": None}
env, _ = qmix_rnn.env_from_config(dict(config))
rngs = jax.random.split(jax.random.PRNGKey(seed), 1)
t0 = time.perf_counter()
lowered = jax.jit(jax.vmap(qmix_rnn.make_train(config, env))).lower(rngs)
t1 = time.perf_counter()
compiled = lowered.compile()
t2 = time.perf_counter()
out = jax.block_until_ready(compiled(rngs))
t3 = time.perf_counter()
print(json.dumps({"trace_s": t1 - t0, "xla_compile_s": t2 - t1, "run_s": t3 - t2,
                  "env_steps": int(out["runner_state"][0].timesteps[0]),
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def measure_peer_inprocess(
    repo: str, python: str, total: int, seed: int, env: dict[str, str], timeout: float
) -> dict[str, Any]:
    """JaxMARL's train at one budget with compile and run timed apart (``PEER_TIMER``)."""
    with tempfile.TemporaryDirectory() as tmp:
        child = run_child(
            [python, "-c", PEER_TIMER, str(Path(repo).resolve()), str(total), str(seed)],
            Path(tmp),
            env,
            timeout,
        )
    if child["rc"] != 0:
        return {
            "skipped": f"in-process timer failed (exit {child['rc']}): {child['stderr'][-1500:]}"
        }
    r = json.loads(child["stdout"].strip().splitlines()[-1])
    return _rounded(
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


def peer_env() -> dict[str, str]:
    """The peer's child environment: no wandb, full Hydra errors, none of our PYTHONPATH."""
    env = dict(os.environ, WANDB_MODE="disabled", HYDRA_FULL_ERROR="1")
    env.pop("PYTHONPATH", None)
    return env


def paired_rounds(
    fields: dict[str, Any],
    repo: str,
    python: str,
    budget: int,
    seed: int,
    rounds: int,
    timeout: float,
) -> dict[str, Any]:
    """Our QMIX and the peer's, ``rounds`` times in turn (each a fresh process): on a machine
    whose speed drifts between processes, the ratio within a round is the comparison, and the
    median over rounds the headline."""
    import statistics

    def run_peer() -> dict[str, Any]:
        return measure_peer_inprocess(repo, python, budget, seed, peer_env(), timeout)

    def run_ours() -> dict[str, Any]:
        return measure_ours(fields | {"algo": "qmix", "seeds": 1}, timeout)

    rows = []
    for k in range(rounds):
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
        _log(f"paired round: {row}")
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


def measure_peer(
    repo: str | None, python: str | None, budgets: tuple[int, int], seed: int, timeout: float
) -> dict[str, Any]:
    note = "JaxMARL QMIX (baselines/QLearning/qmix_rnn.py +alg=ql_rnn_mpe, MPE_simple_spread_v3)"
    if not repo or not python:
        return {"skipped": "no --jaxmarl-repo / --jaxmarl-python given", "what": note}
    script = Path(repo) / JAXMARL_SCRIPT
    if not script.is_file() or not Path(python).exists():
        return {"skipped": f"{script} or {python} not found", "what": note}
    env = peer_env()
    imports = "import jax, jaxmarl, hydra, omegaconf, wandb, flashbax, chex, optax, flax"
    with tempfile.TemporaryDirectory() as tmp:
        startup = run_child([python, "-c", imports], Path(tmp), env, timeout)
        if startup["rc"] != 0:
            return {"skipped": f"imports failed: {startup['stderr'][-1500:]}", "what": note}
        inproc = measure_peer_inprocess(repo, python, budgets[-1], seed, env, timeout)
        runs = []
        for total in budgets:
            cmd = [
                python,
                str(script),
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
                return {
                    "skipped": f"run failed (exit {child['rc']}): {child['stderr'][-1500:]}",
                    "what": note,
                }
            runs.append(
                {
                    "total_timesteps": total,
                    "env_steps": jaxmarl_steps(total),
                    "wall_s": round(child["wall_s"], 3),
                    "peak_memory_mb": round(child["maxrss_mb"], 1),
                    "loadavg": child["loadavg_before"],
                }
            )
    (small, big) = runs
    if big["wall_s"] <= small["wall_s"]:
        return _peer_summary(
            inproc,
            {
                "what": note,
                "skipped": "the larger budget did not take longer (load noise)",
                "runs": runs,
            },
        )
    rate = (big["env_steps"] - small["env_steps"]) / (big["wall_s"] - small["wall_s"])
    fixed = small["wall_s"] - small["env_steps"] / rate
    return _peer_summary(
        inproc,
        _rounded(
            {
                "what": note,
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
        ),
    )


def _peer_summary(inproc: dict[str, Any], two_budgets: dict[str, Any]) -> dict[str, Any]:
    """The in-process numbers are the headline (compile apart from the run); the two-budget
    whole-process timing of the unmodified script is the cross-check."""
    out = {"what": two_budgets["what"], "in_process": inproc, "script_two_budgets": two_budgets}
    for source in (inproc, two_budgets):
        if "env_steps_per_s" in source:
            for key in ("env_steps_per_s", "compile_s", "peak_memory_mb"):
                out[key] = source[key]
            out["headline_from"] = "in_process" if source is inproc else "script_two_budgets"
            break
    return out


# ----- driver -----------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algos", nargs="*", default=None, help=f"default: {' '.join(ALL_ALGOS)}")
    parser.add_argument(
        "--steps", type=float, default=1e5, help="env steps per seed for each of our runs"
    )
    parser.add_argument(
        "--peer-steps",
        type=float,
        nargs=2,
        default=[1e5, 2e5],
        help="JaxMARL's two TOTAL_TIMESTEPS budgets; the larger sets the shared settings",
    )
    parser.add_argument("--scaling-seeds", type=int, nargs="+", default=[1, 8])
    parser.add_argument(
        "--scaling-steps", type=float, default=4e4, help="env steps per seed, scaling runs"
    )
    parser.add_argument(
        "--scaling-chunks", type=int, default=4, help="chunks per scaling run (a few s each)"
    )
    parser.add_argument("--quick", action="store_true", help="tiny budgets: a smoke check")
    parser.add_argument("--out", help="also write the JSON here")
    parser.add_argument("--jaxmarl-repo", help="a checkout of JaxMARL (for the peer)")
    parser.add_argument(
        "--jaxmarl-python",
        default=DEFAULT_JAXMARL_PYTHON,
    )
    parser.add_argument(
        "--paired-rounds",
        type=int,
        default=3,
        help="rounds of (peer, our qmix) timed in turn, for the drift-robust ratio (0: skip)",
    )
    parser.add_argument("--no-scaling", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=900.0, help="per child process, s")
    parser.add_argument(
        "--scaling-rounds", type=int, default=3, help="interleaved chunks per seed count"
    )
    parser.add_argument(
        "--length-buckets",
        type=int,
        default=0,
        help="also time QMIX on smac:8m with this many length buckets against 1 (0: skip)",
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--interleaved-worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0
    if args.interleaved_worker:
        spec = json.loads(args.interleaved_worker)
        print(json.dumps(interleaved_worker(spec["fields"], spec["variants"], spec["rounds"])))
        return 0

    steps, scaling_steps = int(args.steps), int(args.scaling_steps)
    peer_budgets = tuple(sorted(int(b) for b in args.peer_steps))
    algos = list(ALL_ALGOS if args.algos is None else args.algos)
    scaling_seeds = list(args.scaling_seeds)
    if args.quick:
        steps, scaling_steps, peer_budgets = 10_000, 10_000, (10_000, 20_000)
        algos = ["vdn", "vdn_ignt"] if args.algos is None else list(args.algos)
        scaling_seeds = [1, 2]
    fields, mapping = jaxmarl_settings(steps, peer_budgets[-1])
    if args.quick:
        fields["eval_episodes"] = 32
        fields["learning_starts"] = 0  # so that the short runs update at all
        mapping["quick"] = (
            "eval_episodes=32, learning_starts=0, small budgets: a smoke check, not a measurement"
        )
    fields["seed"] = args.seed

    import jax

    report: dict[str, Any] = {
        "bench": "training throughput (experiments/bench_train.py)",
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "jax": jax.__version__,
            "backend": jax.default_backend(),
            "loadavg_start": [round(x, 2) for x in os.getloadavg()],
        },
        "steps_per_seed": {"algos": steps, "scaling": scaling_steps, "peer": peer_budgets},
        "settings": {"config": fields, "jaxmarl_ql_rnn_mpe_to_config": mapping},
        "env_steps": "real env steps (padding after an episode's end not counted), summed over seeds",
    }
    started = time.perf_counter()

    # The peer and its counterpart (qmix) back to back, then everything else.
    report["peer"] = measure_peer(
        args.jaxmarl_repo, args.jaxmarl_python, peer_budgets, args.seed, args.timeout
    )
    _log(f"peer: {report['peer'].get('env_steps_per_s', report['peer'].get('skipped'))}")
    order = sorted(algos, key=lambda a: a != "qmix")
    results = {}
    for algo in order:
        results[algo] = measure_ours(fields | {"algo": algo, "seeds": 1}, args.timeout)
        _log(f"{algo}: {results[algo].get('env_steps_per_s', results[algo].get('error'))}")
    report["algos"] = {a: results[a] for a in algos}
    if args.paired_rounds and "env_steps_per_s" in report["peer"] and "qmix" in algos:
        report["paired"] = paired_rounds(
            fields,
            args.jaxmarl_repo,
            args.jaxmarl_python,
            peer_budgets[-1],
            args.seed,
            args.paired_rounds,
            args.timeout,
        )

    if not args.no_scaling:
        chunk = max(1, scaling_steps // args.scaling_chunks)
        scaling_fields = fields | {
            "algo": "vdn_ignt",
            "total_steps": scaling_steps,
            "eval_interval": chunk,
        }
        runs = {}
        for seeds in scaling_seeds:
            runs[seeds] = measure_ours(scaling_fields | {"seeds": seeds}, args.timeout)
            _log(
                f"vdn_ignt x{seeds}: {runs[seeds].get('env_steps_per_s', runs[seeds].get('error'))}"
            )
        report["scaling"] = scaling_summary(runs, chunk)
        spec = {
            "fields": scaling_fields,
            "variants": {str(k): {"seeds": k} for k in scaling_seeds},
            "rounds": args.scaling_rounds,
        }
        report["scaling"]["interleaved"] = run_interleaved(spec, args.timeout)
        _log(f"interleaved: {report['scaling']['interleaved'].get('median_ratio')}")

    if args.length_buckets:
        report["length_buckets"] = length_buckets_report(args, steps)
        _log(f"length buckets: {report['length_buckets'].get('median_ratio')}")

    report["targets"] = targets(report)
    report["machine"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    report["bench_wall_s"] = round(time.perf_counter() - started, 1)
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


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


def scaling_summary(runs: dict[int, dict[str, Any]], chunk: int) -> dict[str, Any]:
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
    return out


def targets(report: dict[str, Any]) -> dict[str, Any]:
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
    peer = report.get("peer", {})
    if "env_steps_per_s" in peer:
        ratios = {
            a: round(r["env_steps_per_s"] / peer["env_steps_per_s"], 3)
            for a, r in report["algos"].items()
            if "env_steps_per_s" in r
        }
        out["at_least_1.5x_jaxmarl_qmix"] = {
            "ratio_by_algo": ratios,
            "met_by": sorted(a for a, v in ratios.items() if v >= 1.5),
            "missed_by": sorted(a for a, v in ratios.items() if v < 1.5),
        }
        paired = report.get("paired", {})
        if "median_ratio" in paired:
            out["at_least_1.5x_jaxmarl_qmix"]["qmix_paired_median"] = {
                "ratio": paired["median_ratio"],
                "met": paired["median_ratio"] >= 1.5,
                "rounds": len(paired["rounds"]),
            }
    return out


def _log(message: str) -> None:
    print(re.sub(r"\s+", " ", message)[:300], file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
