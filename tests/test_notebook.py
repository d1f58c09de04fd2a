"""The quick-start notebook (``experiments/quickstart.ipynb``) runs against the current API."""

import importlib.util
import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "experiments" / "quickstart.ipynb"


def code_cells() -> list[str]:
    cells = json.loads(NOTEBOOK.read_text())["cells"]
    return ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]


@pytest.mark.slow
def test_quickstart_notebook_runs_cell_by_cell(tmp_path, monkeypatch):
    """Every code cell, in order, in one namespace, as a kernel would run them (about 2 minutes:
    the notebook's own 4-seed, 20k-step training)."""
    monkeypatch.chdir(tmp_path)
    if importlib.util.find_spec("IPython") is None:  # Jupyter brings IPython; the tests do not
        ipython = types.ModuleType("IPython")
        ipython.version_info = (9, 0)  # matplotlib asks; >= 8.24 means nothing to patch
        display = types.ModuleType("IPython.display")
        display.Image = lambda filename: Path(filename)
        ipython.display = display
        monkeypatch.setitem(sys.modules, "IPython", ipython)
        monkeypatch.setitem(sys.modules, "IPython.display", display)
    namespace: dict = {}
    for k, source in enumerate(code_cells()):
        exec(compile(source, f"{NOTEBOOK.name}, code cell {k}", "exec"), namespace)

    curve = np.array(namespace["curve"])  # [chunks, seeds] eval returns
    assert curve.shape[1] == 4 and np.all(np.isfinite(curve))
    assert (tmp_path / "episode.gif").stat().st_size > 0
    jax, u = namespace["jax"], namespace["u"]
    det = jax.numpy.linalg.det(jax.jacfwd(namespace["flat"])(u.reshape(-1)))
    assert float(det) == pytest.approx(1.0, abs=1e-3)  # the cell that shows det J = 1
    assert namespace["obs"].shape[0] == 512
