"""Training env-steps/s of each MPE algorithm with 4 vmapped seeds: the MPE rows of the
throughput table that ``experiments/reproduce/*.py --estimate`` reads.

For each algorithm, the ``mpe`` preset on cooperative navigation with ``--seeds`` seeds is
compiled in a fresh child process (``child.py``, ``ignt_speed.worker``), ``--warmup`` chunks
fill the replay, then ``--rounds`` chunks of ``--chunk-iterations`` iterations are timed; the
median chunk's rate (real env steps summed over seeds, per second) gives the hours for every
seed to take 1e6 env steps. Each chunk evaluates 8 greedy episodes (``ignt_speed``'s
setting); a full run evaluates 32 every 5,000 steps, a small share of its time either way.
The rate is early training's; MPE episodes are all 25 steps long, so it does not drift as
SMAC's does. Writes the table as ``ignt_speed.py --hours-table`` writes its own (the setting
is the preset's name, ``mpe``), with the rates and the load beside it:

    python experiments/bench/mpe_rates.py          # -> experiments/bench/results/mpe_rates.json
    python experiments/bench/mpe_rates.py --update --algos qtran_ignt --chunk-iterations 5
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json
import os
import time
from typing import Any

from experiments.bench.ignt_speed import fields_for, hours_per_1e6, median_rate, run_worker
from experiments.paths import MPE_RATES

ENV = "mpe:cooperative_navigation"
PRESET = "mpe"
ALGOS = ("vdn", "vdn_ignt", "vdn_mac", "qtran", "qtran_ignt", "qtran_mac")  # Fig. 3's


def measure(algo: str, args: argparse.Namespace) -> dict[str, Any]:
    """One algorithm's timed chunks in its own child process; ``-> table row and raw``."""
    fields = fields_for(PRESET, algo, ENV, args.chunk_iterations, seeds=args.seeds)
    spec = {"variants": {PRESET: fields}, "rounds": args.rounds, "warmup": args.warmup}
    result = run_worker(spec, args.timeout)
    settings = {k: getattr(args, k) for k in ("seeds", "rounds", "warmup", "chunk_iterations")}
    result = result | {"settings": settings, "date": time.strftime("%Y-%m-%d")}
    if "error" in result:
        return {"row": {"error": result["error"][-300:]}, "raw": result}
    run = result[PRESET]
    rate = median_rate(run)
    row = {PRESET: hours_per_1e6(rate, args.seeds), "env_steps_per_s": round(rate)}
    return {"row": row, "raw": result}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algos", nargs="+", default=list(ALGOS))
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--rounds", type=int, default=3, help="timed chunks per algorithm")
    p.add_argument("--warmup", type=int, default=2, help="chunks before timing")
    p.add_argument("--chunk-iterations", type=int, default=20, help="8 x 25 env steps each")
    p.add_argument("--timeout", type=float, default=240.0, help="seconds per algorithm")
    p.add_argument("--out", default=str(MPE_RATES))
    p.add_argument(
        "--update", action="store_true", help="keep --out's rows of the algorithms not run"
    )
    args = p.parse_args(argv)
    start = time.time()
    rows, raw = {}, {}
    if args.update and Path(args.out).is_file():
        old = json.loads(Path(args.out).read_text())
        rows, raw = old["hours_per_1e6_env_steps"][ENV], old["runs"]
    for algo in args.algos:
        out = measure(algo, args)
        rows[f"{algo} x{args.seeds}"], raw[algo] = out["row"], out["raw"]
        print(json.dumps({algo: out["row"]}), file=sys.stderr, flush=True)
    report = {
        "hours_per_1e6_env_steps": {ENV: rows},
        "settings": {"preset": PRESET, "env": ENV, "cpu_count": os.cpu_count()},
        "wall_s": round(time.time() - start),
        "runs": raw,  # per algorithm: its chunks, its load, its settings and date
    }
    text = json.dumps(report, indent=1)
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
