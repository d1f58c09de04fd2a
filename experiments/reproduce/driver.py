"""The driver every ``experiments/reproduce/*.py`` script shares.

An experiment is a JSON file of ``experiments/configs/`` (what runs: tasks, algorithms, the
preset and its overrides, the budget and where it comes from). The driver turns it into one
training run per (task, algorithm), each with ``config.seeds`` vmapped seeds
(``ignt_jax.train.run`` underneath), and:

* skips a finished run (its ``metrics.csv`` has reached ``total_steps`` on every seed),
  resumes an unfinished one from its checkpoints, starts the others;
* copies each run's ``metrics.csv`` into the results directory while it trains (every
  ``MIRROR_INTERVAL_S`` seconds and at its end: metrics only, no checkpoints), then merges a
  task's runs into ``all_metrics.csv`` and plots ``learning_curves.png``, one line per
  algorithm (mean and band over seeds, each seed's curve ending at the budget);
* prints a JSON summary of each run's final evaluation (mean, min, max over seeds);
* with ``--estimate``, runs nothing and prints the hours the selected runs would take on the
  machine that measured the throughput tables (``experiments/bench/results/hours.json``,
  from ``ignt_speed.py --hours-table``, and ``mpe_rates.json``, from ``mpe_rates.py``), with
  the rates of whole learning runs (``experiments/results/run_hours.json``: wall time over
  the budget, compilation and tests included) in place of the bench's where both have one.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np

from experiments.paths import BENCH_RESULTS, MPE_RATES, RESULTS, ROOT
from ignt_jax.config import ACTOR_ESTIMATORS, CHOICES, PRESETS, default_preset, preset
from ignt_jax.io.plotting import seed_curves
from ignt_jax.train import run

CONFIGS = ROOT / "experiments" / "configs"
RUN_HOURS = RESULTS / "run_hours.json"
MIRROR_INTERVAL_S = 60.0
# MPE tasks are estimated from cooperative navigation's measured rate (mpe_rates.py).
MPE_RATE_ENV = "mpe:cooperative_navigation"


@dataclasses.dataclass(frozen=True)
class Task:
    name: str
    env: str
    env_params: dict[str, Any]
    preset: str | None  # None: the experiment's, else ignt_jax.config.default_preset(env)


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One ``experiments/configs/NAME.json``."""

    name: str
    tasks: dict[str, Task]
    default_tasks: list[str]
    algos: list[str]
    preset: str | None
    overrides: dict[str, Any]
    extra_metrics: list[str]
    budget: str


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One (task, algorithm) run: its config, its preset's name and its directory name."""

    task: Task
    algo: str
    preset: str
    config: Any  # ignt_jax.config.Config

    @property
    def key(self) -> Path:
        return Path(self.task.name) / self.algo


def load_experiment(name_or_path: str | Path) -> Experiment:
    """The experiment of ``experiments/configs/NAME.json`` (or of a JSON file's path)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CONFIGS / f"{name_or_path}.json"
    raw = json.loads(path.read_text())
    tasks = {
        name: Task(name, t["env"], t.get("env_params", {}), t.get("preset"))
        for name, t in raw["tasks"].items()
    }
    return Experiment(
        name=path.stem,
        tasks=tasks,
        default_tasks=raw.get("default_tasks", list(tasks)),
        algos=raw["algos"],
        preset=raw.get("preset"),
        overrides=raw.get("overrides", {}),
        extra_metrics=raw.get("extra_metrics", []),
        budget=raw.get("budget", ""),
    )


def plan_runs(
    exp: Experiment,
    tasks: list[str] | None = None,
    algos: list[str] | None = None,
    preset_name: str | None = None,
    **overrides: Any,
) -> list[RunSpec]:
    """The runs of ``exp`` (its default tasks and all its algorithms unless named), each a
    validated Config: the preset (``preset_name``, else the task's, the experiment's, or the
    env's default), then the experiment's overrides, then ``overrides`` (None ones ignored)."""
    unknown = sorted(set(tasks or []) - set(exp.tasks))
    if unknown:
        raise SystemExit(f"unknown task(s) {unknown}; {exp.name} has {sorted(exp.tasks)}")
    given = {k: v for k, v in overrides.items() if v is not None}
    runs = []
    for task in (exp.tasks[t] for t in tasks or exp.default_tasks):
        name = preset_name or task.preset or exp.preset or default_preset(task.env)
        for algo in algos or exp.algos:
            fields = exp.overrides | given | {"algo": algo, "env": task.env}
            config = preset(name, env_params=task.env_params, **fields)
            runs.append(RunSpec(task, algo, name, config))
    return runs


# ----- state of a run directory -------------------------------------------------------------
def read_rows(metrics_csv: Path) -> list[dict[str, str]]:
    with open(metrics_csv, newline="") as f:
        return list(csv.DictReader(f))


def last_chunk(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """The rows (one per seed) of the last chunk logged."""
    last = max(int(r["chunk"]) for r in rows)
    return [r for r in rows if int(r["chunk"]) == last]


def is_finished(run_dir: Path, total_steps: int) -> bool:
    """Whether the run's metrics have reached ``total_steps`` real env steps on every seed
    (the training loop's stop rule, ``ignt_jax.training.loop.budget_reached``)."""
    metrics = run_dir / "metrics.csv"
    if not metrics.is_file():
        return False
    rows = read_rows(metrics)
    return bool(rows) and min(int(r["env_steps"]) for r in last_chunk(rows)) >= total_steps


class Mirror:
    """Copies ``src`` to ``dst`` every ``interval`` seconds while open, and once at the end,
    so that an interrupted run's metrics so far are in the results directory."""

    def __init__(self, src: Path, dst: Path, interval: float = MIRROR_INTERVAL_S):
        self.src, self.dst, self.interval = src, dst, interval
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.loop, daemon=True)

    def copy(self) -> None:
        if self.src.is_file():
            self.dst.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.dst.with_suffix(".tmp")
            shutil.copyfile(self.src, tmp)
            tmp.replace(self.dst)  # a reader never sees a half-copied file

    def loop(self) -> None:
        while not self.stop.wait(self.interval):
            self.copy()

    def __enter__(self) -> Mirror:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()
        self.copy()


def execute(spec: RunSpec, out: Path, results: Path) -> str:
    """Train ``spec`` into ``out / task / algo`` unless finished; ``-> "skipped"``,
    ``"resumed"`` or ``"started"``. Its metrics go to ``results / task / algo.csv``."""
    run_dir = out / spec.key
    mirror = Mirror(run_dir / "metrics.csv", results / spec.task.name / f"{spec.algo}.csv")
    if is_finished(run_dir, spec.config.total_steps):
        mirror.copy()
        return "skipped"
    # A directory left by an interrupted start continues from its newest checkpoint (or from
    # step 0 without one); its config must be the same but for the budget (run() checks).
    resume = run_dir.is_dir()
    with mirror:
        run(spec.config, run_dir, resume=resume, quiet=True, preset=spec.preset)
    return "resumed" if resume else "started"


# ----- results -------------------------------------------------------------------------------
def metric_for(env: str) -> str:
    return "eval_win_rate" if env.startswith("smac:") else "eval_return"


def final_summary(rows: list[dict[str, str]], column: str) -> dict[str, Any]:
    """Mean, min, max and per-seed values of ``column`` at the last chunk."""
    values = [float(r[column]) for r in last_chunk(rows) if r.get(column)]
    if not values:
        return {"per_seed": []}
    return {
        "mean": float(np.mean(values)),
        "min": float(np.min(values)),
        "max": float(np.max(values)),
        "per_seed": values,
    }


def curve_statistics(
    rows: list[dict[str, str]], column: str, budget: int | None = None
) -> dict[str, Any]:
    """Each seed's final value and normalised area under its curve of ``column`` against env
    steps (the trapezoid rule over its evaluations, divided by the steps they span: the
    curve's mean level), with their mean and standard deviation over seeds (``ddof=0``), and
    the env steps every seed has reached.

    With ``budget``, each seed's curve ends at its first evaluation at or past ``budget`` env
    steps (``ignt_jax.io.plotting.cut_at_budget``, the cut ``python -m ignt_jax.plot
    --budget`` draws): vmapped seeds whose episodes are shorter take more steps per chunk,
    and run on (up to 3x the budget) until the slowest seed has its budget; their later
    evaluations would compare seeds trained for different numbers of steps."""
    finals, areas, reached = [], [], []
    curves = seed_curves(rows, column, budget=budget)
    for seed in sorted(curves, key=int):
        steps, values = curves[seed]
        span = steps[-1] - steps[0]
        area = np.sum(np.diff(steps) * (values[1:] + values[:-1]) / 2)
        finals.append(values[-1])
        areas.append(area / span if span > 0 else values[-1])
        reached.append(int(steps[-1]))
    if not finals:
        return {"seeds": 0}
    return {
        "seeds": len(finals),
        "env_steps": min(reached),
        "final_mean": float(np.mean(finals)),
        "final_std": float(np.std(finals)),
        "auc_mean": float(np.mean(areas)),
        "auc_std": float(np.std(areas)),
        "final_per_seed": [float(v) for v in finals],
        "auc_per_seed": [float(v) for v in areas],
    }


def markdown_table(
    exp: Experiment,
    runs: list[RunSpec],
    results: Path,
    metric: str | None = None,
    up_to: int | None = None,
) -> str:
    """The final and area-under-curve table of ``metric`` (default: the task's, the test win
    rate on SMAC and the greedy return elsewhere) of every selected run with metrics in
    ``results`` (mean ± std over seeds), one row per run, each seed's curve ending at its run's
    budget (:func:`curve_statistics`); with ``up_to``, of the evaluations at most that many env
    steps in (runs compared at the budget the shortest has reached)."""
    lines = [
        "| task | algo | seeds | env steps | final | AUC |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for spec in runs:
        path = results / spec.task.name / f"{spec.algo}.csv"
        if not path.is_file():
            continue
        rows = read_rows(path)
        if up_to is not None:
            rows = [r for r in rows if int(r["env_steps"]) <= up_to]
        budget = None if up_to is not None else spec.config.total_steps
        st = curve_statistics(rows, metric or metric_for(spec.task.env), budget)
        if not st["seeds"]:
            continue
        lines.append(
            f"| {spec.task.name} | {spec.algo} | {st['seeds']} | {st['env_steps']:,} | "
            f"{st['final_mean']:.2f} ± {st['final_std']:.2f} | "
            f"{st['auc_mean']:.2f} ± {st['auc_std']:.2f} |"
        )
    return "\n".join(lines)


def merge_task(task: Task, algos: list[str], results: Path) -> Path | None:
    """Every algorithm's metrics of ``task`` in one ``all_metrics.csv``; None if none yet."""
    rows = []
    for algo in algos:
        path = results / task.name / f"{algo}.csv"
        if path.is_file():
            rows += read_rows(path)
    if not rows:
        return None
    merged = results / task.name / "all_metrics.csv"
    with open(merged, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        writer.writeheader()
        writer.writerows(rows)
    return merged


def plot_task(task: Task, merged: Path, budget: int) -> None:
    """``learning_curves.png`` beside ``merged``: one line per algorithm, each seed's curve
    ending at its first evaluation at or past ``budget``, as the tables cut it
    (:func:`curve_statistics`)."""
    from ignt_jax.io.plotting import plot_learning_curve

    plot_learning_curve(
        merged,
        merged.with_name("learning_curves.png"),
        y=metric_for(task.env),
        title=task.name,
        group="algo",
        budget=budget,
    )


# ----- the estimate ----------------------------------------------------------------------------
def load_tables(*paths: Path) -> dict[str, dict[str, Any]]:
    """The ``hours_per_1e6_env_steps`` tables of the files that exist, merged preset by
    preset: a later file's entry for an env, algorithm and preset replaces an earlier one's."""
    table: dict[str, dict[str, Any]] = {}
    for path in paths:
        if path.is_file():
            for env, rows in json.loads(path.read_text())["hours_per_1e6_env_steps"].items():
                for name, entry in rows.items():
                    table.setdefault(env, {}).setdefault(name, {}).update(entry)
    return table


def hours_for(spec: RunSpec, table: dict[str, dict[str, Any]]) -> tuple[float | None, str]:
    """``(hours, source)`` of one run: hours per 1e6 env steps of one seed (in a run of
    ``seeds`` vmapped seeds, under the run's preset) times the budget in 1e6 steps; ``None``
    where the table has no such entry."""
    c = spec.config
    env = c.env
    if env.startswith("mpe:") and env not in table:
        env = MPE_RATE_ENV
    entry = table.get(env, {}).get(f"{c.algo} x{c.seeds}", {})
    per_1e6 = entry.get(spec.preset) if isinstance(entry, dict) else None
    if not isinstance(per_1e6, int | float):
        return None, f"{env} / {c.algo} x{c.seeds} / {spec.preset}"
    return per_1e6 * c.total_steps / 1e6, f"{env} / {c.algo} x{c.seeds} / {spec.preset}"


def estimate(runs: list[RunSpec], table: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Each run's hours (or ``"not measured"``) and the total of the measured ones."""
    rows, total, missing = [], 0.0, 0
    for spec in runs:
        hours, source = hours_for(spec, table)
        if hours is None:
            missing += 1
        else:
            total += hours
        rows.append(
            {
                "task": spec.task.name,
                "algo": spec.algo,
                "seeds": spec.config.seeds,
                "total_steps": spec.config.total_steps,
                "hours": "not measured" if hours is None else round(hours, 2),
                "from": source,
            }
        )
    return {"runs": rows, "total_hours_measured": round(total, 2), "not_measured": missing}


# ----- the command ---------------------------------------------------------------------------
def build_parser(exp: Experiment, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument(
        "--total-steps",
        type=float,
        help=f"env steps per seed (default: {exp.overrides.get('total_steps', 'the preset')}; "
        f"{exp.budget})",
    )
    p.add_argument("--seeds", type=int, help=f"default: {exp.overrides.get('seeds', 1)}")
    p.add_argument("--algos", help=f"comma-separated (default: {','.join(exp.algos)})")
    p.add_argument(
        "--tasks", help=f"comma-separated of {','.join(exp.tasks)} (default: "
        f"{','.join(exp.default_tasks)})",
    )  # fmt: skip
    p.add_argument("--preset", choices=PRESETS, help="the preset of every run")
    p.add_argument(
        "--buffer-size",
        type=int,
        help="replay capacity in episodes (default: the preset's); for a machine whose memory "
        "cannot hold the preset's buffer for every seed, and every report of such runs says so",
    )
    p.add_argument(
        "--length-buckets",
        type=int,
        help="each update on the batch cut to the shortest of this many lengths that holds its "
        "longest episode, as PyMARL cuts a batch (config field length_buckets; the same losses, "
        "other random draws, one compiled update per length; default: 1, the whole limit)",
    )
    p.add_argument(
        "--transform-trunk",
        choices=CHOICES["transform_trunk"],
        help="the +IGNT forms' g_i and h_i as two MLPs or one shared trunk (config field "
        "transform_trunk; default: the preset's, separate); runs without a transform ignore it",
    )
    p.add_argument(
        "--transform-hidden",
        type=int,
        help="the width of g_i and h_i (config field transform_hidden; default: the preset's, "
        "the rule's power of two wider than their input); runs without a transform ignore it",
    )
    p.add_argument("--out", default=f"runs/reproduce/{exp.name}", help="run directories")
    p.add_argument(
        "--results",
        default=str(RESULTS / exp.name),
        help="where each run's metrics.csv and each task's plot go",
    )
    p.add_argument("--estimate", action="store_true", help="print the hours; run nothing")
    p.add_argument(
        "--table",
        action="store_true",
        help="print the final and area-under-curve table of the results so far; run nothing",
    )
    p.add_argument(
        "--metric",
        help="the column --table reports (default: eval_win_rate on SMAC, else eval_return); "
        "eval_return on SMAC maps where no test is won yet",
    )
    p.add_argument(
        "--up-to",
        type=float,
        help="--table of the evaluations at most this many env steps in (e.g. 1e5)",
    )
    p.add_argument("--hours-table", default=str(BENCH_RESULTS / "hours.json"))
    p.add_argument("--mpe-rates", default=str(MPE_RATES))
    p.add_argument(
        "--run-hours",
        default=str(RUN_HOURS),
        help="rates of whole learning runs; they replace the bench tables' entries",
    )
    return p


def game_parser(exp: Experiment, description: str) -> argparse.ArgumentParser:
    """The one-step games' flags (``matrix_game.py``, ``differential_game.py``): they train
    in process (seconds) and print JSON, so they have no run directories or estimate."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--algos", default=",".join(exp.algos), help="comma-separated")
    p.add_argument("--seeds", type=int, default=exp.overrides["seeds"])
    p.add_argument("--total-steps", type=int, help=f"default: {exp.budget}")
    p.add_argument(
        "--actor-estimator",
        choices=ACTOR_ESTIMATORS,
        help="the IGNT-MAC actors' gradient estimator (default: the preset's)",
    )
    p.add_argument("--out", help="also write the JSON here")
    return p


def write_json(data: Any, path: str | None) -> None:
    print(json.dumps(data, indent=2))
    if path:
        Path(path).write_text(json.dumps(data, indent=2) + "\n")


def selected_runs(exp: Experiment, args: argparse.Namespace) -> list[RunSpec]:
    return plan_runs(
        exp,
        tasks=args.tasks.split(",") if args.tasks else None,
        algos=args.algos.split(",") if args.algos else None,
        preset_name=args.preset,
        seeds=args.seeds,
        buffer_size=args.buffer_size,
        length_buckets=args.length_buckets,
        transform_trunk=args.transform_trunk,
        transform_hidden=args.transform_hidden,
        total_steps=None if args.total_steps is None else int(args.total_steps),
    )


def main(experiment: str, description: str, argv: list[str] | None = None) -> int:
    exp = load_experiment(experiment)
    args = build_parser(exp, description).parse_args(argv)
    runs = selected_runs(exp, args)
    if args.estimate:
        table = load_tables(Path(args.hours_table), Path(args.mpe_rates), Path(args.run_hours))
        print(json.dumps(estimate(runs, table), indent=1))
        return 0
    out, results = Path(args.out), Path(args.results)
    if args.table:
        up_to = None if args.up_to is None else int(args.up_to)
        print(markdown_table(exp, runs, results, args.metric, up_to))
        return 0
    summary: dict[str, dict[str, Any]] = {}
    for spec in runs:
        status = execute(spec, out, results)
        rows = read_rows(results / spec.task.name / f"{spec.algo}.csv")
        metric = metric_for(spec.task.env)
        row = {"status": status} | final_summary(rows, metric)
        row["curve"] = curve_statistics(rows, metric, spec.config.total_steps)
        for column in exp.extra_metrics:
            row[column] = final_summary(rows, column)
        summary.setdefault(spec.task.name, {})[spec.algo] = row
        print(json.dumps({spec.task.name: {spec.algo: row}}), flush=True)
    for name in summary:
        task = exp.tasks[name]
        # Every algorithm of the task with results, not only this invocation's: a group run
        # one algorithm at a time still gets one figure.
        merged = merge_task(task, list(dict.fromkeys([*exp.algos, *summary[name]])), results)
        if merged is not None:
            budget = max(spec.config.total_steps for spec in runs if spec.task.name == name)
            plot_task(task, merged, budget)
    print(json.dumps(summary, indent=2))
    return 0
