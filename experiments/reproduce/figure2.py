"""Fig. 2's layout from kept metrics: one row per SMAC map, one column per group.

Each panel shows one group on one map: X, X+IGNT and X_mac (the actor-critic with the identity
in place of the transform), the mean over seeds with a band, as ``python -m ignt_jax.plot``
draws them. A run's metrics are read from ``DIR/MAP/ALGO.csv`` in the first ``--results``
directory that has it (what ``smac.py`` writes), or from the CSV a ``--run MAP/ALGO=CSV``
names; a panel without a run of the group says so.

    python experiments/reproduce/figure2.py --metric eval_win_rate --out fig2.png
    python experiments/reproduce/figure2.py --metric eval_return --random --out fig2.png \\
        --run MMM2/fop_ignt=experiments/results/smac_options/MMM2/fop_ignt_shared64.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

from experiments.paths import RESULTS
from ignt_jax.io.metrics import read_csv_rows
from ignt_jax.io.plotting import (
    AXIS_LABELS,
    SPREADS,
    draw_panel,
    has_values,
    new_figure,
    save_figure,
)
from ignt_jax.plot import parse_budget

MAPS = ("1c3s5z", "3s_vs_5z", "MMM2")  # the paper's rows: easy, hard, super hard
GROUPS = ("vdn", "qmix", "qtran", "fop")  # the paper's columns
FORMS = {"": "", "ignt": "+IGNT", "mac": "_mac"}  # each group's runs: X, X_ignt, X_mac
# smac.py's results, then qtran_gap.py's (the QTRAN group on 3s_vs_5z ran there, Fig. 1c)
DEFAULT_RESULTS = (RESULTS / "smac", RESULTS / "qtran_gap")


def label(algo: str) -> str:
    """The paper's name of ``algo``: ``vdn_ignt`` -> ``VDN+IGNT``, ``vdn_mac`` -> ``VDN_mac``."""
    base, _, form = algo.partition("_")
    return base.upper() + FORMS[form]


def parse_run(text: str) -> tuple[tuple[str, str], Path]:
    """``MAP/ALGO=CSV`` -> ``((map, algo), csv)``."""
    key, sep, path = text.partition("=")
    task, slash, algo = key.partition("/")
    if not (sep and slash and path):
        raise argparse.ArgumentTypeError(f"{text!r} is not MAP/ALGO=CSV")
    group, _, form = algo.partition("_")
    if task not in MAPS or group not in GROUPS or form not in FORMS:
        raise argparse.ArgumentTypeError(
            f"{text!r}: MAP is one of {MAPS}, ALGO a group {GROUPS} with a suffix {tuple(FORMS)}"
        )
    return (task, algo), Path(path)


def find_csv(task: str, algo: str, dirs, runs: dict) -> Path | None:
    if (task, algo) in runs:
        return runs[task, algo]
    return next(
        (d / task / f"{algo}.csv" for d in dirs if (d / task / f"{algo}.csv").is_file()), None
    )


def random_levels(metric: str) -> dict[str, float]:
    """Each map's uniformly random policy's ``metric`` (as ``ignt_jax.plot --random auto``)."""
    import envs
    from ignt_jax.plot import env_random_level

    return {m: env_random_level(envs.make(f"smac:{m}"), metric) for m in MAPS}


def draw_figure2(
    metric: str,
    dirs,
    runs: dict,
    spread: str = "std",
    random: dict | None = None,
    budget: float | None = None,
):
    """The grid as a matplotlib figure: panel ``r * len(GROUPS) + c`` is map ``MAPS[r]`` and
    group ``GROUPS[c]``; ``runs``: ``{(map, algo): csv}`` read before ``dirs``; ``random``: a
    level per map, drawn as a dashed line; ``budget``: each seed's curve ends at its first
    point at or past it."""
    for path in runs.values():
        if not path.is_file():
            raise FileNotFoundError(f"--run: no file {path}")
    fig, axes = new_figure(len(GROUPS), rows=len(MAPS))
    for r, task in enumerate(MAPS):
        for c, group in enumerate(GROUPS):
            ax = axes[r * len(GROUPS) + c]
            ax.set_title(f"{task}, the {label(group)} group", fontsize="medium")
            curves = {}
            for algo in (f"{group}_{form}".rstrip("_") for form in FORMS):
                path = find_csv(task, algo, dirs, runs)
                rows = read_csv_rows(path) if path else []
                if has_values(rows, metric):
                    curves[label(algo)] = rows
            if not curves:
                ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes)
                ax.set_axis_off()
                continue
            draw_panel(
                ax,
                curves,
                metric,
                spread=spread,
                random=random and random[task],
                budget=budget,
            )
    fig.suptitle(f"SMAC, {AXIS_LABELS.get(metric, metric)} (the layout of the paper's Fig. 2)")
    return fig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument(
        "--metric",
        default="eval_win_rate",
        choices=["eval_win_rate", "eval_return", "train_win_rate", "train_return"],
    )
    parser.add_argument(
        "--results",
        nargs="+",
        type=Path,
        default=list(DEFAULT_RESULTS),
        help="directories of MAP/ALGO.csv, searched in order (default: smac.py's and "
        "qtran_gap.py's results in experiments/results)",
    )
    parser.add_argument(
        "--run",
        action="append",
        type=parse_run,
        default=[],
        metavar="MAP/ALGO=CSV",
        help="read this run's metrics from CSV instead (repeatable)",
    )
    parser.add_argument("--spread", choices=SPREADS, default="std")
    parser.add_argument(
        "--random",
        action="store_true",
        help="draw each map's uniformly random policy's level (256 episodes per map)",
    )
    parser.add_argument(
        "--budget",
        type=parse_budget,
        metavar="STEPS",
        help="end each seed's curve at its first point at or past STEPS env steps",
    )
    args = parser.parse_args(argv)
    random = random_levels(args.metric) if args.random else None
    fig = draw_figure2(args.metric, args.results, dict(args.run), args.spread, random, args.budget)
    print(save_figure(fig, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
