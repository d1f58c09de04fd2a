"""The quick-start notebook (``experiments/quickstart.ipynb``): committed with its outputs, and
its code runs against the current API, writing only to a temporary directory."""

import importlib.util
import json
import sys
import tempfile
import types
from pathlib import Path

import numpy as np
import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "experiments" / "quickstart.ipynb"


def cells(kind: str) -> list[dict]:
    return [c for c in json.loads(NOTEBOOK.read_text())["cells"] if c["cell_type"] == kind]


def code_cells() -> list[str]:
    return ["".join(c["source"]) for c in cells("code")]


def test_the_committed_notebook_holds_its_outputs():
    """Every code cell was run in order and kept its output: no errors, the learning curve as
    a PNG (not a printed array) and the episode as an inline GIF."""
    code = cells("code")
    assert [c["execution_count"] for c in code] == list(range(1, len(code) + 1))
    outputs = [o for c in code for o in c["outputs"]]
    assert all(c["outputs"] for c in code)
    assert not [o for o in outputs if o["output_type"] == "error"]
    mimes = {m for o in outputs for m in o.get("data", {})}
    assert {"image/png", "image/gif"} <= mimes
    curve_cell = next(c for c in code if "plot_learning_curve" in "".join(c["source"]))
    assert "image/png" in curve_cell["outputs"][0]["data"]


@pytest.mark.slow
def test_quickstart_notebook_runs_cell_by_cell(tmp_path, monkeypatch):
    """Every code cell, in order, in one namespace, as a kernel would run them (a few minutes
    on two shared cores: the notebook's own 2-seed training, the default run's 30k steps)."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where mkdtemp puts its files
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

    assert not any(cwd.iterdir())  # nothing written outside the temporary directory
    work = namespace["work"]
    assert work.parent == tmp_path
    assert namespace["run_dir"].parent == work
    assert namespace["curve_png"].stat().st_size > 0 and namespace["gif"].stat().st_size > 0
    result = namespace["result"]
    assert result["episodes"] == 64 and np.isfinite(result["mean_return"])
    assert namespace["episode"]["steps"] == namespace["policy"].env.max_steps
    jax, u = namespace["jax"], namespace["u"]
    det = jax.numpy.linalg.det(jax.jacfwd(namespace["flat"])(u.reshape(-1)))
    assert float(det) == pytest.approx(1.0, abs=1e-3)  # the cell that shows det J = 1
    assert namespace["obs"].shape[0] == 512
