"""One update alone and inside a loop of updates, as the presets run it, timed in turn.

Under the ``pymarl`` preset an iteration runs its 8 updates under ``lax.scan``; under
``pymarl-parallel`` its one update is a scan of length 1, which XLA compiles as straight-line
code. This bench asks what the loop itself costs: ``algo``'s update on one synthetic batch of
full-length episodes, vmapped over ``--seeds`` seeds as a sweep runs it, compiled twice in
one process, once alone and once as a scan of ``--updates`` updates, and called in turn for
``--rounds`` rounds. Prints JSON: seconds per update of each (the scan's call over its
length), their ratio, and each executable's temporary memory as XLA reports it (with
``--rounds 0`` only the memory: nothing runs).

    python experiments/bench/update_in_loop.py --env smac:1c3s5z --algo fop_ignt --seeds 4
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json
import resource

import jax
import jax.numpy as jnp
import numpy as np

import envs
from experiments.bench.soft_values import synthetic_batch, time_in_turn, update_call
from ignt_jax.training.loop import vmap_seeds
from ignt_jax.training.memory import compiled_temp_bytes


def updates_in_scan(update, length: int):
    """``update`` (``(learner, batch, key, t_env) -> (learner, metrics)``) run ``length``
    times under ``lax.scan`` on the same batch, one key each: ``-> learner``."""

    def run(learner, batch, key, t_env):
        def body(learner, key):
            learner, metrics = update(learner, batch, key, t_env)
            return learner, metrics["loss"]

        return jax.lax.scan(body, learner, jax.random.split(key, length))[0]

    return run


def temp_gb(compiled) -> float | None:
    """The executable's temporary buffers in GB, where the backend reports them."""
    temp = compiled_temp_bytes(compiled)
    return None if temp is None else round(temp / 1e9, 3)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="smac:1c3s5z")
    p.add_argument("--algo", default="fop_ignt")
    p.add_argument("--preset", default="pymarl")
    p.add_argument("--seeds", type=int, default=4, help="vmapped seeds")
    p.add_argument("--updates", type=int, default=2, help="updates in the scanned loop")
    p.add_argument("--batch", type=int, default=32, help="episodes per update (PyMARL's 32)")
    p.add_argument("--rounds", type=int, default=2, help="timed rounds (0: compile only)")
    args = p.parse_args(argv)
    batch = synthetic_batch(envs.make(args.env), args.batch)
    algorithm, (learner, batch, key, t_env) = update_call(
        args.preset, args.env, args.algo, {}, batch
    )
    seeded = lambda x: jnp.broadcast_to(x, (args.seeds, *jnp.shape(x)))  # noqa: E731
    call = (
        jax.tree.map(seeded, learner),
        jax.tree.map(seeded, batch),
        jax.random.split(key, args.seeds),
    )

    def alone(learner, batch, key):
        return algorithm.update(learner, batch, key, t_env)[0]

    def in_loop(learner, batch, key):
        return updates_in_scan(algorithm.update, args.updates)(learner, batch, key, t_env)

    compiled = {
        name: jax.jit(vmap_seeds(fn)).lower(*call).compile()
        for name, fn in (("alone", alone), ("in_loop", in_loop))
    }
    report = {
        "env": args.env,
        "algo": args.algo,
        "preset": args.preset,
        "seeds": args.seeds,
        "updates_in_loop": args.updates,
        "batch": args.batch,
        "rounds": args.rounds,
        "temp_gb": {name: temp_gb(c) for name, c in compiled.items()},
    }
    if args.rounds:
        times = time_in_turn({name: (c, call) for name, c in compiled.items()}, args.rounds)
        per_update = {
            "alone": float(np.median(times["alone"])),
            "in_loop": float(np.median(times["in_loop"])) / args.updates,
        }
        report |= {
            "s_per_update": {name: round(s, 3) for name, s in per_update.items()},
            "in_loop_over_alone": round(per_update["in_loop"] / per_update["alone"], 3),
        }
    report["peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
