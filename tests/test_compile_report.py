"""The test-time report (``tests/compile_report.py``) attributes JAX's compile seconds to the test
that spent them and ranks tests and files by wall time."""

import jax
import jax.numpy as jnp

from tests.compile_report import CompileReport, summarize


def test_a_fresh_compile_is_counted_and_a_cached_call_is_not(tmp_path):
    x = jnp.ones(7).block_until_ready()  # before the report: making x compiles too
    report = CompileReport(str(tmp_path / "r.jsonl"))

    @jax.jit
    def f(x):
        return jnp.tanh(x) * 3.0

    f(x).block_until_ready()
    first = (report.compiles, report.current["compile_s"])
    f(x).block_until_ready()  # the same shapes: jit's own cache, no compile
    assert first[0] == 1 and first[1] > 0
    assert (report.compiles, report.current["compile_s"]) == first


def test_the_summary_ranks_tests_by_wall_time_and_totals_each_file():
    def record(test, wall, compile_s):
        return {"test": test, "wall_s": wall, "compile_s": compile_s, "trace_s": 0.5}

    records = [
        record("tests/test_a.py::fast", 1.0, 0.2) | {"lower_s": 0.1, "compiles": 1},
        record("tests/test_b.py::slow", 9.0, 7.0) | {"lower_s": 0.3, "compiles": 3},
        record("tests/test_a.py::middle", 4.0, 3.0) | {"lower_s": 0.2, "compiles": 2},
    ]
    text = summarize(records, top=2)
    assert text.splitlines()[0] == (
        "3 tests: wall_s 14, compile_s 10, trace_s 2, lower_s 1, compiles 6"
    )
    ranked = [line.split()[-1] for line in text.splitlines() if "::" in line]
    assert ranked == ["tests/test_b.py::slow", "tests/test_a.py::middle"]  # top 2 only
    files = [line.split() for line in text.splitlines() if line.endswith(".py")]
    assert files == [["9.0", "7.0", "1", "tests/test_b.py"], ["5.0", "3.2", "2", "tests/test_a.py"]]
