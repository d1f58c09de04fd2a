"""Where the test suite's time goes: a pytest plugin that records, per test, its wall time and
the seconds JAX spent tracing, lowering and compiling (XLA's backend compile) for it.

    IGNT_JAX_XLA_CACHE=off python -m pytest -p tests.compile_report --compile-report T.jsonl
    python -m tests.compile_report T.jsonl          # the slowest tests and files

Each test process appends one JSON line per test to the file (xdist workers included). With
the persistent cache filled, executables loaded from it are not compiled, so a cold run
(``IGNT_JAX_XLA_CACHE=off``) is the one that shows what the compiles cost.
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import pytest

# jax.monitoring's duration events, by the phase each one times.
PHASES = {
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
    "/jax/core/compile/backend_compile_duration": "compile_s",
}


class CompileReport:
    def __init__(self, path: str):
        self.path = path
        self.current = collections.Counter()
        self.compiles = 0
        from jax import monitoring

        monitoring.register_event_duration_secs_listener(self._on_duration)

    def _on_duration(self, event: str, seconds: float, **_) -> None:
        phase = PHASES.get(event)
        if phase is not None:
            self.current[phase] += seconds
            self.compiles += phase == "compile_s"

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        self.current.clear()
        self.compiles = 0
        start = time.perf_counter()
        yield
        record = {"test": item.nodeid, "wall_s": time.perf_counter() - start}
        record |= {phase: self.current[phase] for phase in PHASES.values()}
        record["compiles"] = self.compiles
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")


def pytest_addoption(parser) -> None:
    parser.addoption(
        "--compile-report",
        metavar="PATH",
        help="append one JSON line per test (wall, trace, lower and compile seconds) to PATH",
    )


def pytest_configure(config) -> None:
    path = config.getoption("--compile-report")
    if path:
        config.pluginmanager.register(CompileReport(path), "compile_report")


def summarize(records: list[dict], top: int) -> str:
    """The ``top`` slowest tests and the files by total wall time, as a table."""
    keys = ("wall_s", "compile_s", "trace_s", "lower_s")
    files: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for r in records:
        files[r["test"].split("::")[0]].update({k: r[k] for k in keys} | {"tests": 1})
    totals = collections.Counter()
    for r in records:
        totals.update({k: r[k] for k in keys})
    lines = [
        f"{len(records)} tests: "
        + ", ".join(f"{k} {totals[k]:.0f}" for k in keys)
        + f", compiles {sum(r['compiles'] for r in records)}",
        "",
        f"{'wall':>7} {'compile':>8} {'trace':>6} {'n':>4}  test",
    ]
    for r in sorted(records, key=lambda r: -r["wall_s"])[:top]:
        lines.append(
            f"{r['wall_s']:7.1f} {r['compile_s']:8.1f} {r['trace_s']:6.1f} {r['compiles']:4d}  "
            + r["test"]
        )
    lines += ["", f"{'wall':>7} {'compile':>8} {'tests':>5}  file"]
    for name, c in sorted(files.items(), key=lambda kv: -kv[1]["wall_s"]):
        lines.append(f"{c['wall_s']:7.1f} {c['compile_s']:8.1f} {c['tests']:5d}  {name}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("path", help="the file --compile-report wrote")
    parser.add_argument("--top", type=int, default=30, help="how many of the slowest tests")
    args = parser.parse_args()
    with open(args.path) as f:
        records = [json.loads(line) for line in f if line.strip()]
    print(summarize(records, args.top))


if __name__ == "__main__":
    main()
