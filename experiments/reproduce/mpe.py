"""Fig. 3: VDN and QTRAN with their +IGNT forms and X_mac ablations on the four MPE tasks.

What runs (tasks, algorithms, preset, budget) is ``experiments/configs/mpe.json``; the
defaults are the full budget stated there. The driver (``driver.py``) skips finished runs,
resumes interrupted ones and writes each run's metrics into ``--results`` as it trains.

    python experiments/reproduce/mpe.py --estimate     # hours on the measured CPU; runs nothing
    python experiments/reproduce/mpe.py                # the full budget
    python experiments/reproduce/mpe.py --tasks physical_deception_4 --algos vdn,vdn_ignt,vdn_mac --total-steps 2e5
"""

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

from experiments.reproduce.driver import main

if __name__ == "__main__":
    sys.exit(main("mpe", __doc__.split("\n\n")[0]))
