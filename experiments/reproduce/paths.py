"""Where the reproduction scripts keep what they write: the repository root, and the metrics
and plots under ``experiments/results/<experiment>/`` (``smac``, ``qtran_gap``, ...)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "experiments" / "results"
