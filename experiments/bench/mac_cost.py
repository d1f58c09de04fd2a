"""What IGNT-MAC's parts cost against X in training: ``cost_variants``' table (X_mac with
either actor torso, X_ignt at the default width and at ``--narrow``, with a shared g/h trunk
and with the critic's torso). All compiled in one child process and their chunks timed in turn
(``ignt_speed``'s worker). Prints JSON: each variant's env-steps/s per round, the median
over rounds of its rate over X's in the same round (``ratio``), its mean episode length, and
the median of X's chunk time over its own (``chunk_time_ratio``). Every chunk collects the same
number of episodes and makes the same number of updates, so the second ratio is the cost of
the same work; the first also counts the env steps those episodes hold, which differ where
the variants' policies end episodes sooner or later.

    python experiments/bench/mac_cost.py --env smac:8m --algo vdn
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json

from experiments.bench.cost_variants import cost_variants
from experiments.bench.ignt_speed import chunk_time_ratio, fields_for, paired_ratio, run_worker


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="smac:8m")
    p.add_argument("--algo", default="vdn", help="X: vdn, qmix, qtran or fop")
    p.add_argument("--preset", default="pymarl")
    p.add_argument("--narrow", type=int, default=64, help="the narrower transform width")
    p.add_argument("--estimator", default="sample", help="X_ignt's and X_mac's actor_estimator")
    p.add_argument("--chunk-iterations", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--warmup", type=int, default=4, help="chunks before timing (fill the replay)")
    p.add_argument("--buffer-size", type=int, default=500)
    p.add_argument("--timeout", type=float, default=3000.0)
    p.add_argument("--only", nargs="+", help="these variants (by name) beside X, not all")
    args = p.parse_args(argv)

    def fields(algo: str, **over) -> dict:
        return fields_for(
            args.preset, algo, args.env, args.chunk_iterations, buffer_size=args.buffer_size, **over
        )

    table = cost_variants(args.algo, args.estimator, args.narrow)
    unknown = sorted(set(args.only or ()) - set(table))
    if unknown:
        p.error(f"--only: no variant {', '.join(unknown)}; the variants are {', '.join(table)}")
    variants = {
        name: fields(algo, **overrides)
        for name, (algo, overrides) in table.items()
        if not args.only or name in args.only or name == args.algo
    }
    result = run_worker(
        {"variants": variants, "rounds": args.rounds, "warmup": args.warmup}, args.timeout
    )
    if "error" in result:
        print(json.dumps(result))
        return 1
    report = {
        name: {
            "steps_per_s": [round(r, 1) for r in run["rates"]],
            "ratio": round(paired_ratio(run, result[args.algo]), 3),
            "mean_episode_length": round(run["mean_episode_length"], 1),
            "chunk_time_ratio": round(chunk_time_ratio(run, result[args.algo]), 3),
            "compile_s": run["compile_s"],
        }
        for name, run in result.items()
        if isinstance(run, dict) and "rates" in run
    }
    print(json.dumps({"env": args.env, "preset": args.preset, "variants": report}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
