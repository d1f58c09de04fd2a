"""Fig. 1c: QTRAN's joint-vs-summed gap (metric qtran_gap) for qtran and qtran_ignt on 3s_vs_5z.

What runs (tasks, algorithms, preset, budget) is ``experiments/configs/qtran_gap.json``; the
defaults are the full budget stated there. The driver (``driver.py``) skips finished runs,
resumes interrupted ones and writes each run's metrics into ``--results`` as it trains.

    python experiments/reproduce/qtran_gap.py --estimate     # hours on the measured CPU; runs nothing
    python experiments/reproduce/qtran_gap.py                # the full budget
    python experiments/reproduce/qtran_gap.py --total-steps 2e5
"""

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

from experiments.reproduce.driver import main

if __name__ == "__main__":
    sys.exit(main("qtran_gap", __doc__.split("\n\n")[0]))
