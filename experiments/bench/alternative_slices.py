"""The update's time against the size of the slices in which ``mac.over_time`` evaluates every
agent's alternatives (``mac.ALTERNATIVES_SLICE_BYTES``, per slice's layer and seed).

The slices bound the memory of the alternatives (FOP's soft values, the exact actor loss); the
numbers are the same for every size (``tests/test_alternatives.py``). What the size does to
the speed is a matter of the machine's caches and of ``lax.map``'s per-slice overhead, so it
is measured: each size's update is compiled once and timed on one synthetic batch of
``--batch`` full-length episodes (``soft_values.synthetic_batch``), the sizes in turn for
``--rounds`` rounds. Prints JSON: each size's milliseconds per round and their median, and the
median's ratio to the default size's.

    python experiments/bench/alternative_slices.py --env smac:3s_vs_5z --algo fop_ignt
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json

import numpy as np

import envs
from experiments.bench.soft_values import compiled_update, synthetic_batch, time_in_turn
from ignt_jax.algos import mac


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="smac:3s_vs_5z")
    p.add_argument("--algo", default="fop_ignt")
    p.add_argument("--estimator", default="sample", help="the IGNT-MAC form's actor_estimator")
    p.add_argument("--batch", type=int, default=32, help="episodes per update (PyMARL's 32)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument(
        "--sizes-mb",
        type=float,
        nargs="+",
        default=[0.5, 2, 8, 16, 64],
        help="slice sizes to time, MB per slice's layer and seed",
    )
    args = p.parse_args(argv)
    batch = synthetic_batch(envs.make(args.env), args.batch)
    sizes = {f"{mb:g}": int(mb * 2**20) for mb in args.sizes_mb}
    default = f"{mac.ALTERNATIVES_SLICE_BYTES / 2**20:g}"
    sizes.setdefault(default, mac.ALTERNATIVES_SLICE_BYTES)
    updates = {
        mb: compiled_update(
            args.env, args.algo, args.estimator, batch, {"ALTERNATIVES_SLICE_BYTES": size}
        )
        for mb, size in sizes.items()
    }
    times = time_in_turn(updates, args.rounds)
    base = float(np.median(times[default]))
    report = {
        mb: {
            "ms_per_round": [round(1e3 * t, 1) for t in ts],
            "ms": round(1e3 * float(np.median(ts)), 1),
            "default_over_this": round(base / float(np.median(ts)), 3),
        }
        for mb, ts in times.items()
    }
    out = {"env": args.env, "algo": args.algo, "estimator": args.estimator}
    out |= {"batch": args.batch, "rounds": args.rounds, "default_mb": default, "sizes_mb": report}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
