"""What one update costs, counted and timed: the multiply-accumulates of its matmuls, read off
its jaxpr, beside its wall time, for X and its IGNT-MAC forms and their options.

Each variant's update (loss, gradient and optimiser step, as trained) is traced on one
synthetic batch of ``--batch`` full-length episodes. :func:`count_ops` walks the jaxpr: a
``dot_general``'s multiply-accumulates are its output's size times its contracted size, and a
``scan``'s body counts ``length`` times, so the recurrent unrolls and the transform's sequence
of bijections are counted at their real trip counts (XLA's own cost analysis counts a loop's
body once). The other primitives' output elements are summed apart, a rough measure of the
elementwise work. The updates are then compiled and timed in turn for ``--rounds`` rounds.
Prints JSON: per variant the counts, the median milliseconds, and both as ratios of X's
(``x_over_this``: X's cost over the variant's, the speed ratio the update alone allows).

    python experiments/bench/update_cost.py --env smac:8m --x vdn
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json
from typing import Any

import jax
import numpy as np
from jax.extend import core as jax_core

import envs
from experiments.bench.cost_variants import cost_variants
from experiments.bench.soft_values import synthetic_batch, time_in_turn, update_call


def _sub_jaxprs(params: dict[str, Any]) -> list[jax_core.Jaxpr]:
    """The jaxprs an equation's parameters hold (a scan's body, a cond's branches, a call)."""
    found = []
    for value in params.values():
        for item in value if isinstance(value, (tuple, list)) else (value,):
            if isinstance(item, jax_core.ClosedJaxpr):
                found.append(item.jaxpr)
            elif isinstance(item, jax_core.Jaxpr):
                found.append(item)
    return found


def count_ops(jaxpr: jax_core.Jaxpr, times: float = 1.0) -> dict[str, float]:
    """``{"macs", "other_elements", "uncounted_loops"}`` of ``jaxpr`` run ``times`` times.

    ``macs``: every ``dot_general``'s output size times its contracted size. A ``scan``'s body
    counts ``length`` times; a ``cond`` counts its costliest branch; a ``while_loop``'s trip
    count is unknown, so its body counts once and ``uncounted_loops`` says how many there were.
    ``other_elements``: the output elements of every other primitive."""
    total = {"macs": 0.0, "other_elements": 0.0, "uncounted_loops": 0}
    for eqn in jaxpr.eqns:
        name, subs = eqn.primitive.name, _sub_jaxprs(eqn.params)
        if name == "dot_general":
            (contracted, _), _ = eqn.params["dimension_numbers"]
            lhs = eqn.invars[0].aval.shape
            k = int(np.prod([lhs[d] for d in contracted]))
            total["macs"] += times * float(np.prod(eqn.outvars[0].aval.shape)) * k
            continue
        if name == "cond":
            parts = [max((count_ops(s, times) for s in subs), key=lambda c: c["macs"])]
        elif subs:
            inner = times * (eqn.params["length"] if name == "scan" else 1)
            parts = [count_ops(s, inner) for s in subs]
            total["uncounted_loops"] += name == "while"
        else:
            size = sum(float(np.prod(v.aval.shape)) for v in eqn.outvars)
            parts = [{"other_elements": times * size}]
        for part in parts:
            for key, value in part.items():
                total[key] += value
    return total


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="smac:8m")
    p.add_argument("--preset", default="pymarl")
    p.add_argument("--x", default="vdn", help="X: vdn, qmix, qtran or fop")
    p.add_argument("--estimator", default="sample", help="the IGNT-MAC forms' actor_estimator")
    p.add_argument("--narrow", type=int, default=64, help="the narrower transform width")
    p.add_argument("--batch", type=int, default=32, help="episodes per update (PyMARL's 32)")
    p.add_argument("--rounds", type=int, default=5, help="timed rounds (0: count only)")
    args = p.parse_args(argv)
    batch = synthetic_batch(envs.make(args.env), args.batch)
    counts, updates = {}, {}
    for name, (algo, overrides) in cost_variants(args.x, args.estimator, args.narrow).items():
        algorithm, call = update_call(args.preset, args.env, algo, overrides, batch)
        counts[name] = count_ops(jax.make_jaxpr(algorithm.update)(*call).jaxpr)
        if args.rounds:
            updates[name] = (jax.jit(algorithm.update).lower(*call).compile(), call)
    times = time_in_turn(updates, args.rounds) if args.rounds else {}
    base = counts[args.x]
    report = {}
    for name, c in counts.items():
        row = {
            "gmacs": round(c["macs"] / 1e9, 3),
            "other_gelements": round(c["other_elements"] / 1e9, 3),
            "x_over_this_macs": round(base["macs"] / c["macs"], 3),
            "uncounted_loops": c["uncounted_loops"],
        }
        if times:
            ms = 1e3 * float(np.median(times[name]))
            row |= {
                "ms": round(ms, 1),
                "x_over_this_ms": round(np.median(times[args.x]) * 1e3 / ms, 3),
            }
        report[name] = row
    header = {"env": args.env, "preset": args.preset, "x": args.x, "estimator": args.estimator}
    print(
        json.dumps(
            header | {"batch": args.batch, "rounds": args.rounds, "updates": report}, indent=1
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
