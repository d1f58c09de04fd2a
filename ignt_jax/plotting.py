"""Learning-curve plots from a run's ``metrics.csv`` (matplotlib, Agg, imported lazily).

matplotlib is imported inside the function and drawn on an explicit Agg canvas, so importing
``ignt_jax`` stays light and no global pyplot/backend state is touched.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from ignt_jax.metrics import aggregate, read_csv_rows

Spread = Literal["minmax", "std"]
_SPREAD_LABEL = {"minmax": "min–max over seeds", "std": "±1 std over seeds"}


def plot_learning_curve(
    metrics_csv: str | os.PathLike[str],
    out_png: str | os.PathLike[str],
    y: str = "eval_return",
    x: str = "env_steps",
    title: str | None = None,
    group: str | None = None,
    spread: Spread = "minmax",
) -> Path:
    """Plot the across-seed mean of ``y`` against ``x``, with the seed spread shaded.

    One line per distinct value of the ``group`` column (e.g. ``"algo"``) when given, else one
    line. ``spread`` picks the band: ``"minmax"`` (default; honest with few seeds) or ``"std"``
    (population std); the legend says which and how many seeds. With a single seed the band
    collapses to the line. Writes ``out_png`` (parents created) and returns its path.
    """
    if spread not in _SPREAD_LABEL:
        raise ValueError(f"spread must be one of {sorted(_SPREAD_LABEL)}, got {spread!r}")
    rows = read_csv_rows(metrics_csv)
    if not rows:
        raise ValueError(f"{metrics_csv} has no data rows")
    for col in (x, y) + ((group,) if group else ()):
        if col not in rows[0]:
            raise ValueError(f"column {col!r} not in {metrics_csv}; columns: {list(rows[0])}")

    by_group: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by_group.setdefault(r[group] if group else y, []).append(r)

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plotted, max_seeds = 0, 0
    for name in sorted(by_group):
        stats = aggregate(by_group[name], y, by=x)
        if stats[x].size == 0:
            continue
        xs, mean = stats[x], stats["mean"]
        if spread == "minmax":
            lo, hi = stats["min"], stats["max"]
        else:
            lo, hi = mean - stats["std"], mean + stats["std"]
        n = int(stats["count"].max())
        marker = "o" if xs.size <= 20 else None
        (line,) = ax.plot(
            xs, mean, marker=marker, markersize=3, label=f"{name} (mean of {n} seed{'s' * (n > 1)})"
        )
        if n > 1:
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
        plotted += 1
        max_seeds = max(max_seeds, n)
    if not plotted:
        raise ValueError(f"no rows of {metrics_csv} have both {x!r} and {y!r}")

    # The spread is stated once, in the legend title, however many lines there are.
    legend_title = f"shaded: {_SPREAD_LABEL[spread]}" if max_seeds > 1 else "single seed"
    ax.legend(title=legend_title, fontsize="small", title_fontsize="small")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title if title is not None else f"{y} vs {x}")
    ax.grid(True, alpha=0.3)
    ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))

    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out
