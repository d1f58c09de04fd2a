"""Fig. 2 and Appendix G: VDN, QMIX, QTRAN and FOP with their +IGNT forms and X_mac ablations on SMAC.

What runs (tasks, algorithms, preset, budget) is ``experiments/configs/smac.json``; the
defaults are the full budget stated there. The driver (``driver.py``) skips finished runs,
resumes interrupted ones and writes each run's metrics into ``--results`` as it trains.

    python experiments/reproduce/smac.py --estimate     # hours on the measured CPU; runs nothing
    python experiments/reproduce/smac.py                # the full budget
    python experiments/reproduce/smac.py --tasks 1c3s5z --algos fop,fop_ignt,fop_mac --total-steps 2e5 --preset pymarl-parallel
"""

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

from experiments.reproduce.driver import main

if __name__ == "__main__":
    sys.exit(main("smac", __doc__.split("\n\n")[0]))
