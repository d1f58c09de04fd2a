"""Seed-aligned learning curves (``ignt_jax.io.plotting``) and ``python -m ignt_jax.plot``."""

import json

import numpy as np
import pytest
from PIL import Image

from ignt_jax.io.metrics import MetricsWriter, read_csv_rows
from ignt_jax.io.plotting import (
    align_seeds,
    cut_at_budget,
    draw_panel,
    plot_learning_curve,
    plot_runs,
    run_groups,
    seed_curves,
)
from ignt_jax.plot import main


def smac_like_run(run_dir, algo="qmix", seeds=2, slope=1e-3):
    """Seeds evaluated at different env steps (as SMAC's early episode ends make them):
    seed s at steps 0, 1000 + 300 s, 2000 + 600 s, ...; return = slope * steps exactly;
    win rate = the return / 10 (so both are straight lines in env steps)."""
    w = MetricsWriter(run_dir)
    for chunk in range(6):
        for s in range(seeds):
            steps = chunk * (1000 + 300 * s)
            ret = slope * steps
            w.write(
                {
                    "algo": algo,
                    "seed": s,
                    "chunk": chunk,
                    "env_steps": steps,
                    "eval_return": ret,
                    "eval_win_rate": ret / 10,
                }
            )
    (run_dir / "config.json").write_text(json.dumps({"algo": algo, "env": "smac:8m"}))
    return run_dir


def test_align_seeds_interpolates_onto_the_common_range():
    curves = {
        "0": (np.array([0.0, 10.0, 20.0]), np.array([0.0, 10.0, 20.0])),  # y = x
        "1": (np.array([5.0, 15.0, 25.0]), np.array([10.0, 30.0, 50.0])),  # y = 2x
    }
    aligned = align_seeds(curves)
    np.testing.assert_array_equal(aligned.grid, [5.0, 10.0, 15.0, 20.0])  # no extrapolation
    np.testing.assert_allclose(aligned.values, [aligned.grid, 2 * aligned.grid])
    np.testing.assert_allclose(aligned.mean, 1.5 * aligned.grid)
    lo, hi = aligned.band("std")
    np.testing.assert_allclose(hi - lo, aligned.grid)  # population std of (x, 2x) is x / 2
    with pytest.raises(ValueError, match="do not overlap"):
        align_seeds({"0": (np.array([0.0, 1.0]),) * 2, "1": (np.array([2.0, 3.0]),) * 2})


def test_seed_curves_sort_skip_blanks_and_keep_the_last_duplicate():
    rows = [
        {"seed": "0", "env_steps": "20", "y": "2"},
        {"seed": "0", "env_steps": "10", "y": "1"},
        {"seed": "0", "env_steps": "20", "y": "5"},  # the same step written again
        {"seed": "1", "env_steps": "10", "y": ""},
    ]
    curves = seed_curves(rows, "y")
    assert list(curves) == ["0"]
    np.testing.assert_array_equal(curves["0"][0], [10.0, 20.0])
    np.testing.assert_array_equal(curves["0"][1], [1.0, 5.0])


def test_a_budget_ends_each_seed_at_its_first_point_at_or_past_it():
    xs, ys = np.array([0.0, 90.0, 104.0, 150.0]), np.array([0.0, 1.0, 2.0, 3.0])
    for budget, end in ((100, 3), (104, 3), (90, 2), (1e6, 4), (1, 2)):
        cut_xs, cut_ys = cut_at_budget(xs, ys, budget)
        np.testing.assert_array_equal(cut_xs, xs[:end])
        np.testing.assert_array_equal(cut_ys, ys[:end])
    for bad in (0, -5.0, float("nan")):
        with pytest.raises(ValueError, match="positive number of env steps"):
            cut_at_budget(xs, ys, bad)


def test_cli_budget_draws_every_seed_to_its_test_at_the_budget(tmp_path, capsys):
    """Seed 0 is tested at 0, 1000, 2000, ... steps and seed 1 at 0, 1300, 2600, ...: at a
    budget of 2500 seed 0 ends at 3000 and seed 1 at 2600, so the mean ends at 2600, where
    without the budget it goes on to 5000."""
    from matplotlib.figure import Figure

    run = smac_like_run(tmp_path / "a")
    curves = seed_curves(read_csv_rows(run / "metrics.csv"), "eval_return", budget=2500)
    assert {s: xs.tolist() for s, (xs, _) in curves.items()} == {
        "0": [0, 1000, 2000, 3000],
        "1": [0, 1300, 2600],
    }
    ends = {}
    for budget in (None, 2500):
        ax = Figure().add_subplot()
        draw_panel(ax, {"qmix": read_csv_rows(run / "metrics.csv")}, "eval_return", budget=budget)
        ends[budget] = np.asarray(ax.lines[0].get_xdata()).max()
    assert ends == {None: 5000, 2500: 2600}
    out = tmp_path / "cut.png"
    assert main([str(run), "--out", str(out), "--budget", "2.5e3"]) == 0
    assert Image.open(out).size[0] > 0
    for bad in ("0", "-1e5", "many"):
        with pytest.raises(SystemExit):
            main([str(run), "--out", str(out), f"--budget={bad}"])
        assert "is not a positive number of env steps" in capsys.readouterr().err


def test_seeds_at_different_steps_give_one_straight_mean_not_a_zigzag(tmp_path):
    """The bug of grouping rows by env_steps: with every seed on y = slope * steps, the mean
    must be the same straight line, drawn over the steps both seeds cover."""
    from matplotlib.figure import Figure

    rows = read_csv_rows(smac_like_run(tmp_path) / "metrics.csv")
    ax = Figure().add_subplot()
    draw_panel(ax, {"qmix": rows}, "eval_return")
    mean = ax.lines[0]
    xs, ys = np.asarray(mean.get_xdata()), np.asarray(mean.get_ydata())
    np.testing.assert_allclose(ys, 1e-3 * xs)
    assert xs.max() == 5000.0  # seed 0's last step; seed 1 goes on to 6500
    assert mean.get_label() == "qmix (2 seeds)"
    assert len(ax.lines) == 3  # the mean and one thin line per seed
    assert ax.get_xlabel() == "environment steps"


def test_learning_curve_adds_a_win_rate_panel_when_the_env_has_wins(tmp_path):
    run = smac_like_run(tmp_path)
    both = plot_learning_curve(run / "metrics.csv", tmp_path / "lc.png", title="run")
    only = plot_learning_curve(run / "metrics.csv", tmp_path / "one.png", win_rate=False)
    wide, narrow = Image.open(both).size, Image.open(only).size
    assert wide[0] == 2 * narrow[0] and wide[1] == narrow[1]


def test_cli_draws_several_runs_and_errors_in_one_line(tmp_path, capsys):
    a = smac_like_run(tmp_path / "a", "qmix")
    b = smac_like_run(tmp_path / "b", "qmix_ignt", slope=2e-3)
    out = tmp_path / "fig.png"
    assert main([str(a), str(b), "--out", str(out), "--metric", "eval_win_rate"]) == 0
    assert Image.open(out).size[0] > 500
    assert main([str(a), str(tmp_path / "missing"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: no metrics.csv in") and "\n" not in err


def test_runs_of_one_algorithm_are_told_apart_and_random_is_in_the_legend(tmp_path):
    from matplotlib.figure import Figure

    a = smac_like_run(tmp_path / "lr_a")
    b = smac_like_run(tmp_path / "lr_b")
    c = smac_like_run(tmp_path / "other", "vdn")
    groups = run_groups([a, b, c], "eval_return")
    assert list(groups) == ["qmix (lr_a)", "qmix (lr_b)", "vdn"]
    ax = Figure().add_subplot()
    draw_panel(ax, groups, "eval_return", random=-1.0)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == [*(f"{g} (2 seeds)" for g in groups), "random policy (-1)"]
    colors = {line.get_color() for line in ax.lines[::3][:3]}
    assert len(colors) == 3  # one colour per run


def test_metrics_csv_files_plot_as_their_runs_and_are_told_apart_by_file_name(tmp_path, capsys):
    a = smac_like_run(tmp_path / "a")
    b = smac_like_run(tmp_path / "b")
    kept = tmp_path / "results"  # the repository keeps a run's metrics.csv under its own name
    kept.mkdir()
    (kept / "qmix.csv").write_bytes((a / "metrics.csv").read_bytes())
    (kept / "qmix_buffer1500.csv").write_bytes((b / "metrics.csv").read_bytes())
    csvs = [kept / "qmix.csv", kept / "qmix_buffer1500.csv"]
    groups = run_groups(csvs, "eval_return")
    assert list(groups) == ["qmix (qmix)", "qmix (qmix_buffer1500)"]
    assert groups["qmix (qmix)"] == run_groups([a], "eval_return")["qmix"]
    out = tmp_path / "f.png"
    assert main([*map(str, csvs), "--out", str(out), "--random", "6.51"]) == 0
    assert Image.open(out).size[0] > 0
    assert main([*map(str, csvs), "--out", str(out), "--random", "auto"]) == 2
    assert "give the level as a number" in capsys.readouterr().err


def test_a_csv_without_an_algo_column_is_labelled_by_its_file_name(tmp_path):
    w = MetricsWriter(tmp_path / "run")
    for chunk in range(3):
        w.write({"seed": 0, "chunk": chunk, "env_steps": 100 * chunk, "eval_return": chunk})
    kept = tmp_path / "lr_sweep_3e-4.csv"
    kept.write_bytes((tmp_path / "run" / "metrics.csv").read_bytes())
    assert list(run_groups([kept], "eval_return")) == ["lr_sweep_3e-4"]
    assert list(run_groups([tmp_path / "run"], "eval_return")) == ["run"]


def test_random_auto_measures_the_runs_env(tmp_path):
    from ignt_jax.plot import random_level

    runs = [smac_like_run(tmp_path / name) for name in ("a", "b")]
    for run in runs:  # both trained on QTRAN's matrix game: uniform play averages the payoffs
        (run / "config.json").write_text(json.dumps({"algo": "qmix", "env": "games:matrix"}))
    assert random_level(runs, "eval_return", episodes=4096) == pytest.approx(-40 / 9, abs=0.4)
    (runs[1] / "config.json").write_text(json.dumps({"algo": "qmix", "env": "mpe:simple_spread"}))
    with pytest.raises(ValueError, match="different envs"):
        random_level(runs, "eval_return")
    assert main([str(runs[0]), "--out", str(tmp_path / "f.png"), "--random", "auto"]) == 0


def test_cli_draws_qtrans_gap_skipping_the_untrained_row(tmp_path):
    run = tmp_path / "qtran"
    w = MetricsWriter(run)
    for chunk in range(4):
        for s in range(2):  # chunk 0, the untrained evaluation, logs no training metric
            gap = None if chunk == 0 else 0.1 * chunk + 0.01 * s
            w.write({"algo": "qtran", "seed": s, "chunk": chunk, "env_steps": 1000 * chunk,
                     "eval_return": 0.0, "qtran_gap": gap})  # fmt: skip
    (run / "config.json").write_text(json.dumps({"algo": "qtran", "env": "smac:3s_vs_5z"}))
    out = tmp_path / "gap.png"
    assert main([str(run), "--metric", "qtran_gap", "--out", str(out)]) == 0
    assert Image.open(out).size[0] > 0
    steps, _ = seed_curves(read_csv_rows(run / "metrics.csv"), "qtran_gap")["0"]
    assert list(steps) == [1000, 2000, 3000]


@pytest.mark.parametrize("legend", ["best", "outside"])
def test_legend_outside_sits_right_of_the_axes_and_best_inside(tmp_path, legend):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    groups = run_groups(
        [smac_like_run(tmp_path / "a"), smac_like_run(tmp_path / "b")], "eval_return"
    )
    draw_panel(ax, groups, "eval_return", legend=legend)
    renderer = fig.canvas.get_renderer()
    box = ax.get_legend().get_window_extent(renderer)
    axes = ax.get_window_extent(renderer)
    if legend == "outside":
        assert box.x0 >= axes.x1
    else:
        assert axes.x0 <= box.x0 and box.x1 <= axes.x1


def test_cli_takes_the_legend_place_and_the_library_rejects_an_unknown_one(tmp_path, capsys):
    run = smac_like_run(tmp_path / "a")
    inside, outside = tmp_path / "inside.png", tmp_path / "outside.png"
    assert main([str(run), "--out", str(inside)]) == 0
    assert main([str(run), "--out", str(outside), "--legend", "outside"]) == 0
    assert Image.open(outside).size[0] > Image.open(inside).size[0]
    with pytest.raises(ValueError, match="legend must be one of"):
        plot_runs([run], tmp_path / "x.png", legend="top")
    with pytest.raises(SystemExit):
        main([str(run), "--out", str(outside), "--legend", "top"])
    assert "invalid choice: 'top'" in capsys.readouterr().err


def test_a_panel_of_more_groups_than_the_default_cycle_still_tells_each_apart(tmp_path):
    from matplotlib.colors import to_rgba
    from matplotlib.figure import Figure

    # A task's overview draws every algorithm of Fig. 2: 12 groups, past the 10 of C0..C9.
    runs = [smac_like_run(tmp_path / f"run{k}", f"algo{k:02d}") for k in range(12)]
    groups = run_groups(runs, "eval_return")
    assert len(groups) == 12
    ax = Figure().add_subplot()
    draw_panel(ax, groups, "eval_return")
    means = ax.lines[::3]  # per group: the mean, then one thin line per seed (2 seeds)
    assert len({to_rgba(line.get_color()) for line in means}) == 12
