"""Run a benchmark's measurement in a fresh child process and time it.

Each measurement gets its own process, so that its peak memory (``ru_maxrss`` of that child,
from ``os.wait4``) is its own and no compile cache is shared. A measurement is a function
``spec -> JSON-able dict`` in a module of this folder; the child is this file run as a
script, which imports that module, calls the function and prints its result as one JSON line:

    python experiments/bench/child.py MODULE:FUNCTION SPEC_JSON

(``MODULE`` is a module of ``experiments.bench``, e.g. ``train:worker``).
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def run_child(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> dict[str, Any]:
    """Run ``cmd``; ``-> {rc, wall_s, maxrss_mb, stdout, stderr, loadavg_before, timed_out}``.

    A child still running after ``timeout`` seconds is killed (``rc`` is then its signal's)."""
    load = loadavg()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err)
        deadline = start + timeout
        timed_out = False
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                pid, status, usage = os.wait4(proc.pid, 0)
                timed_out = True
                break
            time.sleep(0.05)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {
            "rc": proc.returncode,
            "wall_s": wall,
            "maxrss_mb": usage.ru_maxrss / 1024,
            "stdout": out.read(),
            "stderr": err.read(),
            "loadavg_before": load,
            "timed_out": timed_out,
        }


def run_function(target: str, spec: Any, timeout: float) -> dict[str, Any]:
    """``target`` (``"module:function"`` of this folder) called on ``spec`` in a fresh child
    process; ``-> {"result": its dict, "child": run_child's record}`` or ``{"error": why,
    "child": ...}`` when it failed or ran past ``timeout`` seconds."""
    cmd = [sys.executable, str(Path(__file__).resolve()), target, json.dumps(spec)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = run_child(cmd, ROOT, env, timeout)
    record = {k: child[k] for k in ("rc", "wall_s", "maxrss_mb", "loadavg_before")}
    if child["timed_out"]:
        return {"error": f"timed out after {timeout:.0f} s", "child": record}
    if child["rc"] != 0:
        return {"error": f"exit {child['rc']}: {child['stderr'][-1500:]}", "child": record}
    return {"result": json.loads(child["stdout"].strip().splitlines()[-1]), "child": record}


def rounded(d: dict[str, Any]) -> dict[str, Any]:
    """``d`` with its float values rounded to 3 decimals."""
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in d.items()}


def main(argv: list[str]) -> int:
    target, spec = argv
    module_name, function = target.split(":")
    module = importlib.import_module(f"experiments.bench.{module_name}")
    print(json.dumps(getattr(module, function)(json.loads(spec))))
    return 0


if __name__ == "__main__":
    sys.path[0] = str(ROOT)  # run as a file: see experiments/__init__.py
    sys.exit(main(sys.argv[1:]))
