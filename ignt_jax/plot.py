"""Draw several runs' learning curves in one figure (the paper's Figs. 2-3).

    python -m ignt_jax.plot RUN_DIR... --out FIG.png [--metric eval_return|eval_win_rate]
                            [--random R] [--title T] [--spread minmax|std]

One colour per run, legend = the run's algorithm; each run's seeds are aligned on env steps
(interpolated), drawn as their mean, a band and thin lines (:mod:`ignt_jax.plotting`).
"""

from __future__ import annotations

import argparse
import sys

from ignt_jax.plotting import plot_runs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ignt_jax.plot",
        description="Learning curves of several runs in one figure, one colour per run.",
    )
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories")
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument(
        "--metric",
        default="eval_return",
        choices=("eval_return", "eval_win_rate", "eval_return_transformed", "train_return"),
        help="the column to plot (default: eval_return)",
    )
    parser.add_argument(
        "--random", type=float, help="a random policy's level, drawn as a dashed line"
    )
    parser.add_argument("--title", help="figure title (default: the runs' env names)")
    parser.add_argument(
        "--spread",
        default="minmax",
        choices=("minmax", "std"),
        help="the band around the mean (default: minmax)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        out = plot_runs(args.run_dirs, args.out, args.metric, args.random, args.title, args.spread)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
