"""Learning-curve plots from runs' ``metrics.csv`` (matplotlib, Agg, imported lazily).

Seeds are aligned on env steps before they are averaged: each seed's curve is interpolated
linearly onto a common grid (:func:`align_seeds`), because seeds need not evaluate at the same
env steps (SMAC episodes end early, so each seed's chunks end at its own step count). A figure
shows, per run or group, the across-seed mean, a band (min–max or ±1 std) and every seed as a
thin line, against "environment steps", with an optional random-policy reference line; where
the CSV has win rates (SMAC) a second panel shows the test win rate.

matplotlib is imported inside the functions and drawn on an explicit Agg canvas, so importing
``ignt_jax`` stays light and no global pyplot/backend state is touched.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from ignt_jax.io.metrics import CSV_NAME, read_csv_rows

Spread = Literal["minmax", "std"]
SPREADS = get_args(Spread)
_SPREAD_LABEL = {"minmax": "min–max over seeds", "std": "±1 std over seeds"}
# Where each panel's legend goes: matplotlib's least-crowded spot inside the axes, or to the
# right of them, where it can never cover a curve (runs of different lengths leave "best" no
# empty corner).
Legend = Literal["best", "outside"]
LEGEND_PLACES = get_args(Legend)

# Axis labels for the metrics the training loop logs; other columns are labelled by name.
AXIS_LABELS = {
    "env_steps": "environment steps",
    "eval_return": "greedy evaluation return",
    "eval_win_rate": "test win rate",
    "eval_return_transformed": "greedy evaluation return, F(u) executed",
    "eval_win_rate_transformed": "test win rate, F(u) executed",
    "train_return": "training episode return",
    "train_win_rate": "training win rate",
    "loss": "loss",
    "qtran_gap": "QTRAN's gap, mean |Q_jt − Σ_i Q_i|",
}
WIN_RATE = "eval_win_rate"


def axis_label(column: str) -> str:
    return AXIS_LABELS.get(column, column.replace("_", " "))


@dataclass(frozen=True)
class SeedCurves:
    """Seeds aligned on a common grid: ``grid [G]``, ``values [S, G]`` (seed ``seeds[s]``)."""

    grid: np.ndarray
    values: np.ndarray
    seeds: tuple[str, ...]

    @property
    def mean(self) -> np.ndarray:
        return self.values.mean(axis=0)

    def band(self, spread: Spread) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the seeds at each grid point: min–max or mean ± population std."""
        if spread == "minmax":
            return self.values.min(axis=0), self.values.max(axis=0)
        std = self.values.std(axis=0)
        return self.mean - std, self.mean + std


def seed_curves(
    rows: Sequence[Mapping[str, Any]],
    y: str,
    x: str = "env_steps",
    seed_col: str = "seed",
    budget: float | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{seed: (x [n], y [n])}`` sorted by ``x``. Rows missing ``x`` or ``y`` are skipped; a
    seed's repeated ``x`` keeps its last row (a run written twice into one directory).

    With ``budget``, each seed's curve ends at its first point at or past ``budget``
    (:func:`cut_at_budget`)."""
    points: dict[str, dict[float, float]] = {}
    for r in rows:
        xv, yv = r.get(x), r.get(y)
        if xv in (None, "") or yv in (None, ""):
            continue
        points.setdefault(str(r.get(seed_col, "")), {})[float(xv)] = float(yv)
    curves = {
        seed: (np.array(sorted(p)), np.array([p[k] for k in sorted(p)]))
        for seed, p in points.items()
    }
    if budget is None:
        return curves
    return {seed: cut_at_budget(xs, ys, budget) for seed, (xs, ys) in curves.items()}


def cut_at_budget(xs: np.ndarray, ys: np.ndarray, budget: float) -> tuple[np.ndarray, np.ndarray]:
    """A curve (``xs`` sorted) up to and including its first point at or past ``budget``;
    the whole curve if it never gets there.

    Vmapped seeds whose episodes are shorter take more env steps per chunk and go on training
    until the slowest seed has its budget, so their later points compare seeds trained for
    different numbers of steps; a seed's test at its budget is the first one at or past it
    (``ignt_jax.training.loop.evaluation_due``)."""
    if not budget > 0:
        raise ValueError(f"budget must be a positive number of env steps, got {budget!r}")
    past = np.flatnonzero(xs >= budget)
    end = past[0] + 1 if past.size else xs.size
    return xs[:end], ys[:end]


def align_seeds(curves: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> SeedCurves:
    """Interpolate every seed's curve linearly onto one grid: every seed's ``x`` inside the
    range all seeds cover (from the largest first ``x`` to the smallest last one), so nothing
    is extrapolated. Seeds logged at the same steps keep their values exactly."""
    if not curves:
        raise ValueError("align_seeds: no curves")
    start = max(xs[0] for xs, _ in curves.values())
    stop = min(xs[-1] for xs, _ in curves.values())
    if start > stop:
        raise ValueError(
            f"align_seeds: the seeds' env-step ranges do not overlap ({start:g} > {stop:g})"
        )
    every = np.unique(np.concatenate([xs for xs, _ in curves.values()]))
    grid = every[(every >= start) & (every <= stop)]
    values = np.stack([np.interp(grid, xs, ys) for xs, ys in curves.values()])
    return SeedCurves(grid=grid, values=values, seeds=tuple(curves))


def group_colors(n: int) -> list:
    """``n`` colours, one per group of a panel: matplotlib's default cycle (``C0`` ... ``C9``)
    for up to 10 groups, else the 20 of ``tab20`` (a task's overview draws all 12 of Fig. 2's
    algorithms), repeating only past 20."""
    if n <= 10:
        return [f"C{k}" for k in range(n)]
    import matplotlib

    palette = matplotlib.colormaps["tab20"]
    return [palette(k % 20) for k in range(n)]


def draw_curves(ax, curves: SeedCurves, label: str, color, spread: Spread) -> None:
    """The mean (thick), the band (shaded) and each seed (thin) on ``ax``."""
    n = len(curves.seeds)
    marker = "o" if curves.grid.size <= 20 else None
    ax.plot(
        curves.grid,
        curves.mean,
        color=color,
        lw=2.0,
        marker=marker,
        markersize=3,
        label=f"{label} ({n} seed{'s' * (n > 1)})",
    )
    if n > 1:
        lo, hi = curves.band(spread)
        ax.fill_between(curves.grid, lo, hi, color=color, alpha=0.18, linewidth=0)
        for row in curves.values:
            ax.plot(curves.grid, row, color=color, lw=0.6, alpha=0.45)


def new_figure(panels: int, legend_outside: bool = False, rows: int = 1):
    """A figure of ``rows`` rows of ``panels`` side by side (its axes row by row); each panel
    is wider by a legend's width when its legend goes outside the axes, so the axes keep their
    size."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width = 6.4 + 2.6 * legend_outside
    fig = Figure(figsize=(width * panels, 4.2 * rows), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(rows, panels, k + 1) for k in range(rows * panels)]


def finish_axes(
    ax,
    x: str,
    y: str,
    random: float | None,
    spread: Spread,
    max_seeds: int,
    legend: Legend = "best",
):
    if random is not None:
        ax.axhline(random, color="0.4", ls="--", lw=1.0, label=f"random policy ({random:.3g})")
    if y.endswith("win_rate"):
        ax.set_ylim(-0.03, 1.03)
    legend_title = f"shaded: {_SPREAD_LABEL[spread]}" if max_seeds > 1 else None
    place = (
        {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}
        if legend == "outside"
        else {"loc": "best"}
    )
    ax.legend(title=legend_title, fontsize="small", title_fontsize="small", **place)
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    ax.grid(True, alpha=0.3)
    ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))


def has_values(rows: Sequence[Mapping[str, Any]], column: str) -> bool:
    return any(r.get(column) not in (None, "") for r in rows)


def draw_panel(
    ax,
    groups: Mapping[str, Sequence[Mapping[str, Any]]],
    y: str,
    x: str = "env_steps",
    spread: Spread = "minmax",
    random: float | None = None,
    legend: Legend = "best",
    budget: float | None = None,
) -> None:
    """One metric on ``ax``: each group of rows in its own colour (:func:`group_colors`),
    each seed's curve cut at ``budget`` when given (:func:`cut_at_budget`)."""
    max_seeds = 0
    colors = group_colors(len(groups))
    for color, (name, rows) in zip(colors, groups.items()):
        curves = seed_curves(rows, y, x, budget=budget)
        if not curves:
            continue
        aligned = align_seeds(curves)
        draw_curves(ax, aligned, name, color, spread)
        max_seeds = max(max_seeds, len(aligned.seeds))
    if not max_seeds:
        raise ValueError(f"no rows have both {x!r} and {y!r}")
    finish_axes(ax, x, y, random, spread, max_seeds, legend)


def plot_groups(
    groups: Mapping[str, Sequence[Mapping[str, Any]]],
    out_png: str | os.PathLike[str],
    metrics: Sequence[str],
    x: str = "env_steps",
    title: str | None = None,
    spread: Spread = "minmax",
    random: float | None = None,
    legend: Legend = "best",
    budget: float | None = None,
) -> Path:
    """One panel per metric in ``metrics``, one colour per group of rows (legend = the group's
    name, placed by ``legend``); ``random`` draws a reference line on the first panel;
    ``budget`` cuts each seed's curve at its first point at or past it. Writes ``out_png``."""
    if spread not in SPREADS:
        raise ValueError(f"spread must be one of {list(SPREADS)}, got {spread!r}")
    if legend not in LEGEND_PLACES:
        raise ValueError(f"legend must be one of {list(LEGEND_PLACES)}, got {legend!r}")
    fig, axes = new_figure(len(metrics), legend_outside=legend == "outside")
    for panel, (ax, y) in enumerate(zip(axes, metrics)):
        draw_panel(ax, groups, y, x, spread, random if panel == 0 else None, legend, budget)
    if title:
        fig.suptitle(title)
    return save_figure(fig, out_png)


def save_figure(fig, out_png: str | os.PathLike[str]) -> Path:
    """Write ``fig`` to ``out_png`` (parents created), through a temp file renamed into place,
    so that a kill mid-write leaves the old figure."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    fig.savefig(tmp, format=out.suffix.lstrip(".") or "png")
    os.replace(tmp, out)
    return out


def plot_learning_curve(
    metrics_csv: str | os.PathLike[str],
    out_png: str | os.PathLike[str],
    y: str = "eval_return",
    x: str = "env_steps",
    title: str | None = None,
    group: str | None = None,
    spread: Spread = "minmax",
    random: float | None = None,
    win_rate: bool | None = None,
    budget: float | None = None,
) -> Path:
    """Plot ``y`` against ``x`` from one ``metrics.csv``: seeds aligned on ``x``, their mean,
    band (``spread``) and thin lines; one colour per value of the ``group`` column when
    given. ``win_rate`` (default: whenever the CSV has ``eval_win_rate`` values and ``y`` is
    not it) adds a win-rate panel; ``budget`` ends each seed's curve at its first point at or
    past it (:func:`cut_at_budget`). Writes ``out_png`` (parents created), returns its path."""
    if spread not in _SPREAD_LABEL:
        raise ValueError(f"spread must be one of {sorted(_SPREAD_LABEL)}, got {spread!r}")
    rows = read_csv_rows(metrics_csv)
    if not rows:
        raise ValueError(f"{metrics_csv} has no data rows")
    for col in (x, y) + ((group,) if group else ()):
        if col not in rows[0]:
            raise ValueError(f"column {col!r} not in {metrics_csv}; columns: {list(rows[0])}")
    groups: dict[str, list] = {}
    for r in rows:
        groups.setdefault(r[group] if group else r.get("algo") or y, []).append(r)
    if win_rate is None:
        win_rate = y != WIN_RATE and has_values(rows, WIN_RATE)
    metrics = [y, WIN_RATE] if win_rate else [y]
    return plot_groups(
        dict(sorted(groups.items())), out_png, metrics, x, title, spread, random, budget=budget
    )


def run_label(run_dir: Path, rows: Sequence[Mapping[str, Any]]) -> str:
    """A run's legend entry: its algorithm (``algo`` column or ``config.json``), else the
    run's own name (``run_name``)."""
    algos = sorted({r["algo"] for r in rows if r.get("algo")})
    if algos:
        return "/".join(algos)
    config = run_dir / "config.json"
    if config.is_file():
        return json.loads(config.read_text()).get("algo", run_name(run_dir))
    return run_name(run_dir)


def run_env(run_dir: Path) -> str | None:
    config = run_dir / "config.json"
    return json.loads(config.read_text()).get("env") if config.is_file() else None


def run_name(run: Path) -> str:
    """A run's own name: its directory's, or its metrics CSV's without ``.csv``."""
    return run.stem if run.is_file() else run.name


def run_groups(
    run_dirs: Sequence[str | os.PathLike[str]], metric: str
) -> dict[str, list[dict[str, str]]]:
    """``{legend name: rows}`` of each run's ``metrics.csv`` (a run directory, or the CSV
    itself, as a run's results are kept in the repository): the run's algorithm, with the
    directory's or the CSV's name (without ``.csv``) added where two runs share one."""
    rows_of = {}
    for d in map(Path, run_dirs):
        csv_path = d / CSV_NAME if d.is_dir() else d
        if not csv_path.is_file():
            raise FileNotFoundError(f"no {CSV_NAME} in {d}")
        rows = read_csv_rows(csv_path)
        if not has_values(rows, metric):
            raise ValueError(f"{csv_path} has no {metric!r} values")
        rows_of[d] = rows
    labels = {d: run_label(d, rows) for d, rows in rows_of.items()}
    counts = list(labels.values())
    return {
        (label if counts.count(label) == 1 else f"{label} ({run_name(d)})"): rows_of[d]
        for d, label in labels.items()
    }


def plot_runs(
    run_dirs: Sequence[str | os.PathLike[str]],
    out_png: str | os.PathLike[str],
    metric: str = "eval_return",
    random: float | None = None,
    title: str | None = None,
    spread: Spread = "minmax",
    legend: Legend = "best",
    budget: float | None = None,
) -> Path:
    """Several runs in one figure, one colour per run, legend = algorithm (the paper's
    Figs. 2-3), placed by ``legend``; ``title`` defaults to the runs' env names; ``budget``
    ends each seed's curve at its first point at or past that many env steps."""
    groups = run_groups(run_dirs, metric)
    if title is None:
        env_names = sorted({e for e in map(run_env, map(Path, run_dirs)) if e})
        title = ", ".join(env_names) or None
    return plot_groups(
        groups,
        out_png,
        [metric],
        title=title,
        spread=spread,
        random=random,
        legend=legend,
        budget=budget,
    )
