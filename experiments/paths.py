"""Where the experiment and benchmark scripts keep what they write: the repository root, the
reproductions' metrics and plots under ``experiments/results/<experiment>/`` (``smac``,
``qtran_gap``, ...) and the benchmarks' measured rates under ``experiments/bench/results/``.

(``experiments/bench/child.py`` finds the root on its own: run as a file, it needs the root
before anything of ``experiments`` can be imported.)"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
BENCH_RESULTS = ROOT / "experiments" / "bench" / "results"
MPE_RATES = BENCH_RESULTS / "mpe_rates.json"  # written by bench/mpe_rates.py, read by --estimate
