"""Drivers for the paper's comparisons, at a budget you choose.

    python experiments/reproduce.py mpe  --total-steps 2e5 --seeds 4   # Fig. 3
    python experiments/reproduce.py smac --total-steps 2e6 --seeds 4   # Fig. 2 / Appendix G
    python experiments/reproduce.py qtran-gap --total-steps 2e5        # Fig. 1c

Each (task, algorithm) pair is one run directory under ``--out`` (``python -m ignt_jax.train``
underneath); started again with the same arguments, the driver resumes unfinished runs from
their checkpoints and skips finished ones. At the end a JSON summary of the final evaluation
(mean and spread over seeds) is printed and a learning-curve plot per task is written, one
line per algorithm. Every X is run next to X+IGNT and X_mac (IGNT-MAC without the transform)
so that the transform's own contribution can be read off.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from ignt_jax.config import PRESETS, default_preset, preset
from ignt_jax.plotting import plot_learning_curve
from ignt_jax.train import run

MPE_TASKS = {
    "cooperative_navigation": ("mpe:cooperative_navigation", {}),
    "predator_prey": ("mpe:predator_prey", {}),
    "physical_deception_2": ("mpe:physical_deception", {"N": 2}),
    "physical_deception_4": ("mpe:physical_deception", {"N": 4}),
}
SMAC_TASKS = {
    name: (f"smac:{name}", {}) for name in ("1c3s5z", "3s_vs_5z", "MMM2", "8m", "2c_vs_64zg", "25m")
}
FIGURES = {
    "mpe": (MPE_TASKS, ["vdn", "vdn_ignt", "vdn_mac", "qtran", "qtran_ignt", "qtran_mac"]),
    "smac": (
        SMAC_TASKS,
        [
            "vdn",
            "vdn_ignt",
            "qmix",
            "qmix_ignt",
            "qtran",
            "qtran_ignt",
            "fop",
            "fop_ignt",
            "fop_mac",
        ],
    ),
    "qtran-gap": (
        {
            "3s_vs_5z": SMAC_TASKS["3s_vs_5z"],  # the paper's Fig. 1c map
            "cooperative_navigation": MPE_TASKS["cooperative_navigation"],
        },
        ["qtran", "qtran_ignt"],
    ),
}


def final_summary(run_dir: Path, column: str) -> dict:
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    last = max(int(r["chunk"]) for r in rows)
    values = [float(r[column]) for r in rows if int(r["chunk"]) == last and r.get(column)]
    return {
        "mean": float(np.mean(values)),
        "min": float(np.min(values)),
        "max": float(np.max(values)),
        "per_seed": values,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("figure", choices=sorted(FIGURES))
    parser.add_argument("--total-steps", type=float, default=2e5)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--algos", help="comma-separated subset")
    parser.add_argument("--tasks", help="comma-separated subset")
    parser.add_argument("--out", default="runs/reproduce")
    parser.add_argument(
        "--preset",
        choices=PRESETS,
        help="the preset of every run (default: pymarl on SMAC maps, mpe on MPE)",
    )
    args = parser.parse_args()
    tasks, algos = FIGURES[args.figure]
    algos = args.algos.split(",") if args.algos else algos
    task_names = args.tasks.split(",") if args.tasks else list(tasks)
    summary: dict = {}
    for task in task_names:
        env, env_params = tasks[task]
        preset_name = args.preset or default_preset(env)
        merged = Path(args.out) / task / "all_metrics.csv"
        merged_rows = []
        for algo in algos:
            config = preset(
                preset_name,
                algo=algo,
                env=env,
                env_params=env_params,
                seeds=args.seeds,
                total_steps=int(args.total_steps),
            )
            run_dir = Path(args.out) / task / algo
            # An interrupted driver, started again, continues each run from its checkpoint and
            # skips finished ones (a run's config must not have changed: run() checks it).
            run(config, run_dir, resume=(run_dir / "checkpoints").is_dir(), quiet=True)
            column = "eval_win_rate" if env.startswith("smac:") else "eval_return"
            summary.setdefault(task, {})[algo] = final_summary(run_dir, column)
            if args.figure == "qtran-gap":
                summary[task][algo]["qtran_gap"] = final_summary(run_dir, "qtran_gap")
            with open(run_dir / "metrics.csv") as f:
                merged_rows += list(csv.DictReader(f))
            print(json.dumps({task: {algo: summary[task][algo]}}), flush=True)
        with open(merged, "w", newline="") as f:
            columns = list(dict.fromkeys(k for row in merged_rows for k in row))
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            writer.writerows(merged_rows)
        y = "eval_win_rate" if env.startswith("smac:") else "eval_return"
        plot_learning_curve(
            merged, merged.with_name("learning_curves.png"), y=y, title=task, group="algo"
        )
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
