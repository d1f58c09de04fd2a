"""The paper-reproduction driver (``experiments/reproduce/``): which runs it skips, resumes
and starts, the metrics it mirrors and merges, and ``--estimate``'s arithmetic.

``train.run``'s own resume (same final metrics; a finished run does nothing more) is tested in
``tests/test_train.py``; here ``run`` is replaced by a recorder that writes what a run writes.
"""

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest

from experiments.reproduce import driver
from ignt_jax.config import preset

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def write_metrics(path: Path, algo: str, chunks: range, steps_per_chunk: int, seeds=2) -> None:
    """metrics.csv as the training loop writes it: one row per (chunk, seed)."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["algo", "seed", "chunk", "env_steps", "eval_return"])
        for chunk in chunks:
            for seed in range(seeds):
                ret = -20.0 + chunk + 0.5 * seed + (algo == "vdn_ignt")
                writer.writerow([algo, seed, chunk, chunk * steps_per_chunk, ret])


class FakeRun:
    """Stands in for ``ignt_jax.train.run``: 4 chunks of 25 env steps per seed, from the
    chunk after the last one written when resumed; ``interrupt[algo]`` chunks, then stop as
    a killed process would (KeyboardInterrupt)."""

    def __init__(self):
        self.calls, self.interrupt = [], {}

    def __call__(self, config, run_dir, resume=False, quiet=False, preset=None):
        self.calls.append((config.algo, resume))
        run_dir.mkdir(parents=True, exist_ok=resume)
        done = 0
        if resume and (run_dir / "metrics.csv").is_file():
            done = max(int(r["chunk"]) for r in driver.read_rows(run_dir / "metrics.csv"))
        last = self.interrupt.pop(config.algo, config.total_steps // 25)
        write_metrics(run_dir / "metrics.csv", config.algo, range(1, last + 1), 25)
        if last < config.total_steps // 25:
            raise KeyboardInterrupt
        assert done < last
        return run_dir


def main(tmp_path, *extra):
    argv = ["--tasks", "cooperative_navigation", "--algos", "vdn,vdn_ignt", "--seeds", "2"]
    argv += ["--total-steps", "100", "--out", str(tmp_path / "runs")]
    return driver.main("mpe", "test", [*argv, "--results", str(tmp_path / "res"), *extra])


def test_an_interrupted_driver_skips_finished_runs_and_resumes_the_rest(
    tmp_path, monkeypatch, capsys
):
    fake = FakeRun()
    monkeypatch.setattr(driver, "run", fake)
    fake.interrupt["vdn_ignt"] = 2  # killed after 2 of its 4 chunks
    with pytest.raises(KeyboardInterrupt):
        main(tmp_path)
    # The interrupted run's metrics so far are in the results already.
    partial = driver.read_rows(tmp_path / "res" / "cooperative_navigation" / "vdn_ignt.csv")
    assert max(int(r["chunk"]) for r in partial) == 2
    main(tmp_path)
    assert fake.calls == [("vdn", False), ("vdn_ignt", False), ("vdn_ignt", True)]
    capsys.readouterr()
    main(tmp_path)  # everything finished: nothing runs
    assert len(fake.calls) == 3
    text = capsys.readouterr().out
    summary = json.loads(text[text.index("{\n") :])  # after one JSON line per run

    res = tmp_path / "res" / "cooperative_navigation"
    merged = driver.read_rows(res / "all_metrics.csv")
    assert len(merged) == 2 * 4 * 2  # algos x chunks x seeds
    assert (res / "learning_curves.png").stat().st_size > 0
    final = summary["cooperative_navigation"]["vdn_ignt"]
    assert final["status"] == "skipped"
    expected = [-20.0 + 4 + 0.5 * s + 1 for s in range(2)]  # write_metrics at chunk 4
    assert final["per_seed"] == expected
    assert final["mean"] == pytest.approx(np.mean(expected))
    # A later invocation for one algorithm still merges (and plots) every one with results.
    (res / "all_metrics.csv").unlink()
    argv = ["--tasks", "cooperative_navigation", "--algos", "vdn", "--seeds", "2"]
    argv += ["--total-steps", "100", "--out", str(tmp_path / "runs")]
    driver.main("mpe", "test", [*argv, "--results", str(tmp_path / "res")])
    assert {r["algo"] for r in driver.read_rows(res / "all_metrics.csv")} == {"vdn", "vdn_ignt"}


def test_a_run_is_finished_when_every_seed_has_reached_the_budget(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("algo,seed,chunk,env_steps\nvdn,0,3,100\nvdn,1,3,96\n")
    assert not driver.is_finished(tmp_path, 100)  # seed 1 is short (episodes end early)
    assert driver.is_finished(tmp_path, 96)
    assert not driver.is_finished(tmp_path / "absent", 1)


def test_the_mirror_copies_while_a_run_trains_and_once_at_its_end(tmp_path):
    src, dst = tmp_path / "run" / "metrics.csv", tmp_path / "res" / "vdn.csv"
    src.parent.mkdir()
    src.write_text("first\n")
    with driver.Mirror(src, dst, interval=0.01):
        deadline = time.monotonic() + 5
        while not dst.is_file() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert dst.read_text() == "first\n"
        src.write_text("first\nsecond\n")
    assert dst.read_text() == "first\nsecond\n"


def estimate(capsys, experiment, *argv):
    tables = ["--hours-table", str(FIXTURES / "hours_table.json")]
    tables += ["--mpe-rates", str(FIXTURES / "mpe_rates.json")]
    tables += ["--run-hours", str(FIXTURES / "run_hours.json")]
    assert driver.main(experiment, "test", [*argv, *tables, "--estimate"]) == 0
    return json.loads(capsys.readouterr().out)


def test_estimate_multiplies_the_table_by_the_budget_and_names_what_is_missing(capsys):
    out = estimate(
        capsys, "smac", "--tasks", "3s_vs_5z", "--algos", "fop,fop_ignt,fop_mac",
        "--seeds", "4", "--total-steps", "4e5",
    )  # fmt: skip
    hours = {r["algo"]: r["hours"] for r in out["runs"]}
    # 2.5 h per 1e6 steps of each seed under pymarl, 4e5 steps: 1.0 h; an entry that failed
    # to measure and an absent one are "not measured", not zero.
    # A learning run's rate (run_hours.json: fop_mac 5.0 h under pymarl) fills what the
    # bench lacks.
    assert hours == {"fop": 1.0, "fop_ignt": "not measured", "fop_mac": 2.0}
    assert out["total_hours_measured"] == 3.0
    assert out["not_measured"] == 1
    parallel = estimate(capsys, "smac", "--tasks", "3s_vs_5z", "--algos", "fop",
                        "--preset", "pymarl-parallel")  # fmt: skip
    # The default budget (2050000) and seeds (4) of configs/smac.json, at the learning run's
    # 0.6 h (run_hours.json) in place of the bench's 0.8 (its pymarl entry kept, above).
    assert parallel["runs"][0]["hours"] == pytest.approx(0.6 * 2.05)


def test_estimate_of_every_mpe_task_reads_cooperative_navigations_rates(capsys):
    out = estimate(
        capsys, "mpe", "--tasks", "physical_deception_4,cooperative_navigation",
        "--algos", "vdn,vdn_ignt,qtran", "--total-steps", "2e5",
    )  # fmt: skip
    hours = [r["hours"] for r in out["runs"]]
    assert hours == [0.12, 0.3, "not measured"] * 2
    assert out["total_hours_measured"] == pytest.approx(2 * (0.12 + 0.3))


@pytest.mark.parametrize("name", ["mpe", "smac", "qtran_gap", "matrix_game", "differential_game"])
def test_every_experiment_config_gives_valid_runs(name):
    exp = driver.load_experiment(name)
    runs = driver.plan_runs(exp, tasks=list(exp.tasks))
    assert len(runs) == len(exp.tasks) * len(exp.algos)
    assert {r.algo for r in runs} == set(exp.algos)
    for spec in runs:
        assert spec.config.env == exp.tasks[spec.task.name].env
        assert spec.config.seeds == exp.overrides["seeds"]


def test_smac_defaults_are_pymarls_full_budget():
    (spec,) = driver.plan_runs(driver.load_experiment("smac"), tasks=["MMM2"], algos=["qmix"])
    # PyMARL's sc2.yaml t_max, as the pymarl preset has it; the rest of the preset unchanged.
    assert spec.config == preset("pymarl", algo="qmix", env="smac:MMM2", seeds=4)
    assert spec.config.total_steps == 2_050_000


def test_an_unknown_task_is_refused():
    with pytest.raises(SystemExit, match="unknown task"):
        driver.plan_runs(driver.load_experiment("mpe"), tasks=["cooperative_nav"])


@pytest.mark.parametrize(
    "flag, field, value, default",
    [
        ("--buffer-size", "buffer_size", 2500, 5000),
        ("--length-buckets", "length_buckets", 4, 1),
        ("--transform-trunk", "transform_trunk", "shared", "separate"),
        ("--transform-hidden", "transform_hidden", 64, 0),
    ],
)
def test_a_flag_overrides_its_preset_field_alone(flag, field, value, default):
    exp = driver.load_experiment("smac")
    args = driver.build_parser(exp, "test").parse_args(
        ["--tasks", "1c3s5z", "--algos", "qmix_ignt", flag, str(value)]
    )
    (spec,) = driver.selected_runs(exp, args)
    assert spec.config == preset(
        "pymarl",
        algo="qmix_ignt",
        env="smac:1c3s5z",
        seeds=4,
        total_steps=2_050_000,
        **{field: value},
    )
    assert getattr(preset("pymarl", algo="qmix_ignt", env="smac:1c3s5z"), field) == default


def test_curve_statistics_are_each_seeds_final_and_mean_level():
    rows = [
        {"seed": "0", "env_steps": "0", "eval_win_rate": "0.0"},
        {"seed": "0", "env_steps": "100", "eval_win_rate": "1.0"},
        {"seed": "0", "env_steps": "300", "eval_win_rate": "1.0"},
        {"seed": "1", "env_steps": "0", "eval_win_rate": "0.0"},
        {"seed": "1", "env_steps": "290", "eval_win_rate": "0.5"},
        {"seed": "1", "env_steps": "150", "eval_win_rate": ""},  # a row without evaluation
    ]
    st = driver.curve_statistics(rows, "eval_win_rate")
    # seed 0: area 0.5*100 + 1*200 = 250 over 300 steps; seed 1: 0.25*290 over 290.
    assert st["auc_per_seed"] == pytest.approx([250 / 300, 0.25])
    assert st["final_per_seed"] == [1.0, 0.5]
    assert st["final_mean"] == pytest.approx(0.75) and st["final_std"] == pytest.approx(0.25)
    assert st["auc_std"] == pytest.approx(abs(250 / 300 - 0.25) / 2)
    assert st["env_steps"] == 290  # the budget every seed has reached


def test_each_seeds_curve_ends_at_its_budget():
    """Seed 1's shorter episodes take it past the budget of 100 steps first; its tests at
    150 and 300 steps, run while seed 0 catches up, are left out of its final and area."""
    rows = [
        {"seed": "0", "env_steps": "0", "eval_win_rate": "0.0"},
        {"seed": "0", "env_steps": "60", "eval_win_rate": "0.2"},
        {"seed": "0", "env_steps": "104", "eval_win_rate": "0.4"},  # the test at its budget
        {"seed": "1", "env_steps": "0", "eval_win_rate": "0.0"},
        {"seed": "1", "env_steps": "100", "eval_win_rate": "0.5"},
        {"seed": "1", "env_steps": "150", "eval_win_rate": "0.9"},
        {"seed": "1", "env_steps": "300", "eval_win_rate": "1.0"},
    ]
    st = driver.curve_statistics(rows, "eval_win_rate", budget=100)
    assert st["final_per_seed"] == [0.4, 0.5]
    # seed 0: (0.1 * 60 + 0.3 * 44) / 104; seed 1: 0.25 over its first 100 steps.
    assert st["auc_per_seed"] == pytest.approx([(6 + 13.2) / 104, 0.25])
    assert st["env_steps"] == 100
    assert driver.curve_statistics(rows, "eval_win_rate")["final_per_seed"] == [0.4, 1.0]


def test_the_tasks_figure_ends_each_seeds_curve_at_the_budget(tmp_path, monkeypatch):
    """Runs that go on past the budget (6 chunks of 25 steps for a budget of 100) are drawn
    to their tests at 100 steps, as the tables cut them; the figure is the saved one."""
    from ignt_jax.io import plotting

    def past_the_budget(config, run_dir, resume=False, quiet=False, preset=None):
        run_dir.mkdir(parents=True, exist_ok=True)
        write_metrics(run_dir / "metrics.csv", config.algo, range(1, 7), 25)
        return run_dir

    saved = []
    monkeypatch.setattr(driver, "run", past_the_budget)
    monkeypatch.setattr(plotting, "save_figure", lambda fig, out: saved.append(fig) or out)
    main(tmp_path)
    (figure,) = saved
    lines = figure.axes[0].lines
    assert len(lines) >= 2  # a mean line per algorithm at least
    assert max(np.max(line.get_xdata()) for line in lines) == 100
    res = tmp_path / "res" / "cooperative_navigation"
    assert max(int(r["env_steps"]) for r in driver.read_rows(res / "all_metrics.csv")) == 150


def test_table_prints_the_results_so_far_without_running(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(driver, "run", lambda *a, **k: pytest.fail("--table must not train"))
    res = tmp_path / "res" / "cooperative_navigation"
    res.mkdir(parents=True)
    write_metrics(res / "vdn.csv", "vdn", range(0, 3), 50)
    main(tmp_path, "--table")
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| task | algo | seeds | env steps | final | AUC |")
    # write_metrics: return -20 + chunk + 0.5 * seed; final at chunk 2: -18, -17.5;
    # the mean level over chunks 0-2 is the value at chunk 1: -19, -18.5.
    assert lines[2] == "| cooperative_navigation | vdn | 2 | 100 | -17.75 ± 0.25 | -18.75 ± 0.25 |"
    assert len(lines) == 3  # vdn_ignt has no metrics yet
    # --metric names another column: here env_steps (0, 50, 100 for both seeds).
    main(tmp_path, "--table", "--metric", "env_steps")
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[2] == "| cooperative_navigation | vdn | 2 | 100 | 100.00 ± 0.00 | 50.00 ± 0.00 |"
    # --up-to 50: chunks 0 and 1 only; final at chunk 1 (-19, -18.5), mean level -19.5, -19.
    main(tmp_path, "--table", "--up-to", "50")
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[2] == "| cooperative_navigation | vdn | 2 | 50 | -18.75 ± 0.25 | -19.25 ± 0.25 |"
