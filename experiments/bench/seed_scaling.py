"""Why vmapped seeds cost what they do: one gradient update for 1 and for S seeds, wall and CPU.

Prints one JSON object. ``train.py`` times whole training chunks; this times only the
update (most of a chunk) at the same settings (JaxMARL's ``ql_rnn_mpe`` mapped onto our
config, ``settings.py``), for each seed count under ``jax.vmap`` over the seed axis, all compiled in one process
and timed in interleaved rounds so that a shared machine's drift hits them alike. For each it
reports the median wall time, the CPU time of this process over the same calls, and their
ratio (how many cores were busy). ``cpu_work_ratio`` is S seeds' CPU time over one seed's:
batching pays where it is below S. ``wall_floor_ratio`` is the least S seeds' wall time could
be against one seed's if batching added no work and every core were busy.

    python experiments/bench/seed_scaling.py [--algo vdn_ignt] [--env ENV] [--seeds 1 8] [--rounds 6]
    taskset -c 0 python experiments/bench/seed_scaling.py     # the same on one core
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

import jax

import envs
from experiments.bench.settings import jaxmarl_settings
from ignt_jax.algos.build import make_algorithm
from ignt_jax.config import Config
from ignt_jax.training.buffer import buffer_sample
from ignt_jax.training.loop import iteration, make_train, seed_keys, vmap_seeds


def prepared_update(algo_name: str, seeds: int, env_name: str | None, fill_iterations: int = 5):
    """A jitted, vmapped update, its arguments (a batch from a replay filled by
    ``fill_iterations`` training iterations) and the env it runs on. ``env_name`` replaces the
    settings' env."""
    fields, _ = jaxmarl_settings(100_000, 200_000)
    if env_name is not None:
        fields["env"] = env_name
    config = Config(algo=algo_name, seeds=seeds, **fields)
    env = envs.make(config.env)
    init, _, _ = make_train(config, env)
    algo = make_algorithm(config, env)
    carry = jax.jit(vmap_seeds(init))(seed_keys(config))
    one_iteration = jax.jit(vmap_seeds(lambda c: iteration(algo, config, env, c)))
    for _ in range(fill_iterations):
        carry, _ = one_iteration(carry)
    keys = jax.random.split(jax.random.PRNGKey(1), 2 * seeds)
    sample = vmap_seeds(lambda b, k: buffer_sample(b, k, config.batch_size))
    batch = jax.jit(sample)(carry.buffer, keys[:seeds])
    update = jax.jit(vmap_seeds(algo.update))
    args = (carry.learner, batch, keys[seeds:], carry.t_env)
    jax.block_until_ready(update(*args))
    return update, args, config.env


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", default="vdn_ignt")
    parser.add_argument("--env", help="replaces the settings' env (cooperative navigation)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--calls", type=int, default=5, help="updates per timed round")
    args = parser.parse_args(argv)
    if args.seeds[0] != 1:
        parser.error("--seeds must start with 1 (the reference)")
    prepared = {s: prepared_update(args.algo, s, args.env) for s in args.seeds}
    rounds: dict[int, list[tuple[float, float]]] = {s: [] for s in args.seeds}
    for _ in range(args.rounds):
        for s, (update, update_args, _) in prepared.items():
            wall, cpu = time.perf_counter(), time.process_time()
            for _ in range(args.calls):
                out = update(*update_args)
            jax.block_until_ready(out)
            rounds[s].append(
                (
                    (time.perf_counter() - wall) / args.calls,
                    (time.process_time() - cpu) / args.calls,
                )
            )
    per_seeds = {}
    for s, times in rounds.items():
        wall = statistics.median(t[0] for t in times)
        cpu = statistics.median(t[1] for t in times)
        per_seeds[s] = {"wall_ms": wall * 1e3, "cpu_ms": cpu * 1e3, "cores_busy": cpu / wall}
    one = per_seeds[1]
    cores = len(os.sched_getaffinity(0))
    for s, row in list(per_seeds.items())[1:]:
        row["wall_ratio"] = row["wall_ms"] / one["wall_ms"]
        row["cpu_work_ratio"] = row["cpu_ms"] / one["cpu_ms"]
        row["wall_floor_ratio"] = s * one["cpu_ms"] / cores / one["wall_ms"]
    report = {
        "algo": args.algo,
        "env": prepared[1][2],
        "cores_available": cores,
        "rounds": args.rounds,
        "loadavg": os.getloadavg(),
        "seeds": {str(s): {k: round(v, 2) for k, v in row.items()} for s, row in per_seeds.items()},
    }
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
