"""Draw several runs' learning curves in one figure (the paper's Figs. 2-3).

    python -m ignt_jax.plot RUN... --out FIG.png [--metric eval_return|eval_win_rate]
                            [--random R|auto] [--title T] [--spread minmax|std]
                            [--legend best|outside] [--budget STEPS]

RUN is a run directory or its ``metrics.csv`` (as the repository keeps runs' results). One
colour per run, legend = the run's algorithm; each run's seeds are aligned on env steps
(interpolated), drawn as their mean, a band and thin lines (:mod:`ignt_jax.io.plotting`).
``--budget`` ends each seed's curve at its first point at or past that many env steps, as
the reproduction tables' statistics do, so that a run resumed past a budget can be drawn at it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ignt_jax.io.plotting import LEGEND_PLACES, SPREADS, plot_runs

AUTO = "auto"
RANDOM_EPISODES = 256


def parse_random(text: str) -> float | str:
    if text == AUTO:
        return AUTO
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither a number nor 'auto'") from None


def parse_budget(text: str) -> float:
    try:
        budget = float(text)
    except ValueError:
        budget = float("nan")
    if not budget > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of env steps")
    return budget


def random_level(run_dirs, metric: str, episodes: int = RANDOM_EPISODES, seed: int = 0) -> float:
    """The uniformly random policy's ``metric`` (``eval_return`` or ``eval_win_rate``) on the
    env every run in ``run_dirs`` trained on (their ``config.json``)."""
    import envs

    found = set()
    for d in map(Path, run_dirs):
        config = d / "config.json"
        if not config.is_file():
            raise FileNotFoundError(
                f"--random auto: no config.json in {d} (it needs run directories; "
                "for metrics.csv files give the level as a number)"
            )
        saved = json.loads(config.read_text())
        found.add((saved["env"], json.dumps(saved.get("env_params", {}), sort_keys=True)))
    if len(found) != 1:
        raise ValueError(f"--random auto: the runs are on different envs: {sorted(found)}")
    name, params = found.pop()
    return env_random_level(envs.make(name, **json.loads(params)), metric, episodes, seed)


def env_random_level(env, metric: str, episodes: int = RANDOM_EPISODES, seed: int = 0) -> float:
    """The uniformly random policy's ``metric`` on ``env``: its win rate for a ``*win_rate``
    metric, else its mean return."""
    import jax

    from ignt_jax.evaluate import evaluate_random

    result = evaluate_random(env, episodes, jax.random.PRNGKey(seed))
    key = "win_rate" if metric.endswith("win_rate") else "mean_return"
    if key not in result:
        raise ValueError(f"--random auto: {type(env).__name__} reports no {metric}")
    return float(result[key])


# The columns --metric draws: the evaluations, the training episodes and QTRAN's gap (Fig. 1c).
PLOTTABLE = (
    "eval_return",
    "eval_win_rate",
    "eval_return_transformed",
    "train_return",
    "train_win_rate",
    "qtran_gap",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ignt_jax.plot",
        description="Learning curves of several runs in one figure, one colour per run.",
    )
    parser.add_argument(
        "run_dirs", nargs="+", metavar="RUN", help="run directories or their metrics.csv files"
    )
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument(
        "--metric",
        default="eval_return",
        choices=PLOTTABLE,
        help="the column to plot (default: eval_return)",
    )
    parser.add_argument(
        "--random",
        type=parse_random,
        metavar="R|auto",
        help="a random policy's level, drawn as a dashed line; 'auto' measures it on the "
        "runs' env (256 uniformly random episodes)",
    )
    parser.add_argument("--title", help="figure title (default: the runs' env names)")
    parser.add_argument(
        "--spread",
        default="minmax",
        choices=SPREADS,
        help="the band around the mean (default: minmax)",
    )
    parser.add_argument(
        "--legend",
        default="best",
        choices=LEGEND_PLACES,
        help="the legend inside the axes at its least crowded spot, or outside them on the "
        "right, where it covers no curve (default: best)",
    )
    parser.add_argument(
        "--budget",
        type=parse_budget,
        metavar="STEPS",
        help="end each seed's curve at its first point at or past STEPS env steps (e.g. "
        "1e5), as the reproduction tables do; default: every point",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        random = args.random
        if random == AUTO:
            random = random_level(args.run_dirs, args.metric)
        out = plot_runs(
            args.run_dirs,
            args.out,
            args.metric,
            random,
            args.title,
            args.spread,
            args.legend,
            args.budget,
        )
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
