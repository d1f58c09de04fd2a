"""experiments/reproduce/figure2.py: the paper's Fig. 2 grid drawn from kept metrics CSVs."""

import argparse
import csv

import pytest

from experiments.reproduce import figure2


def write_run(path, algo, wins):
    """A two-seed metrics CSV whose test win rates are ``wins`` at 0, 1e4, 2e4, ... steps."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["algo", "seed", "env_steps", "eval_win_rate"])
        w.writeheader()
        for seed in (0, 1):
            for k, win in enumerate(wins):
                w.writerow(
                    {"algo": algo, "seed": seed, "env_steps": 10_000 * k, "eval_win_rate": win}
                )
    return path


def legend(ax):
    return [t for t in ax.get_legend_handles_labels()[1] if not t.startswith("random")]


def panel(fig, task, group):
    return fig.axes[figure2.MAPS.index(task) * len(figure2.GROUPS) + figure2.GROUPS.index(group)]


def test_labels_are_the_papers_names():
    assert [figure2.label(a) for a in ("qmix", "qmix_ignt", "qmix_mac")] == [
        "QMIX",
        "QMIX+IGNT",
        "QMIX_mac",
    ]


def test_parse_run_reads_map_algo_and_rejects_what_is_not_a_cell():
    assert figure2.parse_run("MMM2/fop_ignt=a/b.csv") == (
        ("MMM2", "fop_ignt"),
        figure2.Path("a/b.csv"),
    )
    for bad in (
        "MMM2/fop_ignt",
        "MMM2=x.csv",
        "8m/vdn=x.csv",
        "MMM2/iql=x.csv",
        "MMM2/fop_x=y.csv",
    ):
        with pytest.raises(argparse.ArgumentTypeError):
            figure2.parse_run(bad)


def test_each_panel_draws_its_groups_runs_from_the_first_directory_that_has_them(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    write_run(first / "MMM2" / "vdn.csv", "vdn", [0.0, 0.5])
    write_run(second / "MMM2" / "vdn.csv", "vdn", [0.0, 0.9, 0.9, 0.9])  # shadowed by first
    write_run(second / "MMM2" / "vdn_mac.csv", "vdn_mac", [0.0, 0.1])
    override = write_run(tmp_path / "narrow.csv", "vdn_ignt", [0.0, 0.2, 0.3])
    fig = figure2.draw_figure2("eval_win_rate", [first, second], {("MMM2", "vdn_ignt"): override})
    ax = panel(fig, "MMM2", "vdn")
    assert legend(ax) == ["VDN (2 seeds)", "VDN+IGNT (2 seeds)", "VDN_mac (2 seeds)"]
    means = {line.get_label(): line.get_xydata() for line in ax.get_lines()}
    assert means["VDN (2 seeds)"][:, 0].max() == 10_000  # first's run, not second's
    assert means["VDN+IGNT (2 seeds)"][-1].tolist() == [20_000, 0.3]
    cut = figure2.draw_figure2("eval_win_rate", [second], {}, budget=1e4)
    ends = {
        line.get_label(): line.get_xydata()[-1].tolist()
        for line in panel(cut, "MMM2", "vdn").get_lines()
    }
    assert ends["VDN (2 seeds)"] == [10_000, 0.9]  # second's run, cut at its test at 1e4
    # a group with no run on a map says so and draws no axes
    empty = panel(fig, "1c3s5z", "qtran")
    assert not empty.axison and [t.get_text() for t in empty.texts] == ["not run"]


def test_main_writes_the_png_and_a_missing_run_file_is_an_error(tmp_path, capsys):
    write_run(tmp_path / "res" / "3s_vs_5z" / "fop.csv", "fop", [0.0, 0.1])
    out = tmp_path / "fig.png"
    figure2.main(["--out", str(out), "--results", str(tmp_path / "res")])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capsys.readouterr().out.strip() == str(out)
    with pytest.raises(FileNotFoundError, match="no file"):
        figure2.draw_figure2("eval_win_rate", [], {("MMM2", "fop"): tmp_path / "absent.csv"})
