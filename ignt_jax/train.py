"""``python -m ignt_jax.train``: the training command's entry point; the program is
:mod:`ignt_jax.cli`.

``run`` (train one config into a run directory, as the command does) and ``DEFAULTS`` (the
default run's config) are re-exported, so ``from ignt_jax.train import run`` keeps working.
"""

from __future__ import annotations

import sys

from ignt_jax.cli import DEFAULTS, main, run

__all__ = ["DEFAULTS", "main", "run"]

if __name__ == "__main__":
    sys.exit(main())
