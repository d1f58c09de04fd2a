"""MetricsWriter, per_seed_rows, aggregate and plot_learning_curve on small fixed data."""

from __future__ import annotations

import csv
import json

import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.io.metrics import MetricsWriter, aggregate, per_seed_rows, read_csv_rows
from ignt_jax.io.plotting import plot_learning_curve


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def read_jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


# ---------------------------------------------------------------- MetricsWriter


def test_writer_header_once_and_missing_keys_empty(tmp_path):
    w = MetricsWriter(tmp_path)
    w.write({"env_steps": 100, "seed": 0, "eval_return": 1.5})
    w.write({"env_steps": 200, "seed": 0})  # eval_return missing -> empty cell
    w.write_rows([{"seed": 1, "env_steps": 300, "eval_return": np.float32(0.25)}])
    assert read_csv(tmp_path / "metrics.csv") == [
        ["env_steps", "seed", "eval_return"],
        ["100", "0", "1.5"],
        ["200", "0", ""],
        ["300", "1", "0.25"],
    ]
    assert read_jsonl(tmp_path / "metrics.jsonl") == [
        {"env_steps": 100, "seed": 0, "eval_return": 1.5},
        {"env_steps": 200, "seed": 0},
        {"seed": 1, "env_steps": 300, "eval_return": 0.25},
    ]


def test_writer_rejects_unknown_keys_without_writing(tmp_path):
    w = MetricsWriter(tmp_path)
    w.write({"env_steps": 1, "loss": 0.5})
    with pytest.raises(ValueError, match=r"\['extra'\]"):
        w.write_rows([{"env_steps": 2, "loss": 0.1}, {"env_steps": 3, "extra": 1}])
    assert len(read_csv(tmp_path / "metrics.csv")) == 2
    assert len(read_jsonl(tmp_path / "metrics.jsonl")) == 1


def test_writer_rejects_non_scalar(tmp_path):
    with pytest.raises(ValueError, match="scalars"):
        MetricsWriter(tmp_path).write({"x": np.zeros(2)})


def test_writer_resume_keeps_header_and_appends(tmp_path):
    MetricsWriter(tmp_path).write({"env_steps": 1, "ret": 0.5})
    w = MetricsWriter(tmp_path)  # resumed process
    assert w.columns == ["env_steps", "ret"]
    w.write({"ret": 0.75, "env_steps": 2})  # key order does not matter
    with pytest.raises(ValueError):
        w.write({"env_steps": 3, "new": 1})
    assert read_csv(tmp_path / "metrics.csv") == [["env_steps", "ret"], ["1", "0.5"], ["2", "0.75"]]


def test_truncate_after_drops_later_rows_and_torn_lines(tmp_path):
    w = MetricsWriter(tmp_path)
    for step in (100, 200, 300):
        w.write_rows([{"env_steps": step, "seed": s, "ret": step / 100 + s} for s in (0, 1)])
    # Simulate a crash mid-row after the checkpoint at step 200.
    with open(tmp_path / "metrics.csv", "a") as f:
        f.write("400,0")
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"env_steps": 400, "se')

    w = MetricsWriter(tmp_path)
    assert w.truncate_after(200) == 3  # two rows at 300, one torn row
    w.write({"env_steps": 300, "seed": 0, "ret": 9.0})
    assert read_csv(tmp_path / "metrics.csv") == [
        ["env_steps", "seed", "ret"],
        ["100", "0", "1.0"],
        ["100", "1", "2.0"],
        ["200", "0", "2.0"],
        ["200", "1", "3.0"],
        ["300", "0", "9.0"],
    ]
    assert [r["env_steps"] for r in read_jsonl(tmp_path / "metrics.jsonl")] == [
        100,
        100,
        200,
        200,
        300,
    ]


def test_truncate_after_on_fresh_dir_is_noop(tmp_path):
    assert MetricsWriter(tmp_path).truncate_after(0) == 0
    assert not (tmp_path / "metrics.csv").exists()


def three_steps(tmp_path):
    """Rows at steps 1-3 for seeds 0 and 1, one with NaN, as a run would write them."""
    rows = [
        {
            "algo": "vdn",
            "seed": s,
            "chunk": c,
            "ret": c / 4 + s,
            "loss": float("nan") if c == 2 else c,
        }
        for c in (1, 2, 3)
        for s in (0, 1)
    ]
    MetricsWriter(tmp_path, step_key="chunk").write_rows(rows)
    return rows


@pytest.mark.parametrize("damage", ["csv_deleted", "jsonl_deleted", "csv_header_torn", "none"])
def test_restore_to_rebuilds_either_file_from_the_other(tmp_path, damage):
    rows = three_steps(tmp_path)
    expected_csv = read_csv(tmp_path / "metrics.csv")[:5]  # header + the rows up to step 2
    csv_path, jsonl_path = tmp_path / "metrics.csv", tmp_path / "metrics.jsonl"
    if damage == "csv_deleted":
        csv_path.unlink()
    elif damage == "jsonl_deleted":
        jsonl_path.unlink()
    elif damage == "csv_header_torn":
        csv_path.write_text("alg" + csv_path.read_text()[11:])
    notes = MetricsWriter(tmp_path, step_key="chunk").restore_to(2)
    assert (
        notes
        == {
            "csv_deleted": ["metrics.csv rebuilt from metrics.jsonl (4 rows)"],
            "csv_header_torn": ["metrics.csv rebuilt from metrics.jsonl (4 rows)"],
            "jsonl_deleted": ["metrics.jsonl rebuilt from metrics.csv (4 rows)"],
            "none": [],
        }[damage]
    )
    assert read_csv(csv_path) == expected_csv
    restored = read_jsonl(jsonl_path)
    assert len(restored) == 4
    for got, want in zip(restored, rows[:4]):
        assert got.keys() == want.keys()
        for k in want:
            assert got[k] == want[k] or (got[k] != got[k] and want[k] != want[k]), k  # NaN
    w = MetricsWriter(tmp_path, step_key="chunk")
    w.write_rows(rows[4:])  # the resumed run appends step 3 again
    assert len(read_csv(csv_path)) == 7


# ---------------------------------------------------------------- per_seed_rows


def test_per_seed_rows_exact():
    metrics = {
        "env_steps": jnp.array([[10, 20], [10, 20]], jnp.int32),
        "eval_return": jnp.array([[1.0, 2.0], [3.0, 4.5]], jnp.float32),
    }
    rows = per_seed_rows(metrics, seeds=[7, 9], extra={"algo": "vdn", "update": np.int32(5)})
    assert rows == [
        {"algo": "vdn", "update": 5, "seed": 7, "env_steps": 10, "eval_return": 1.0},
        {"algo": "vdn", "update": 5, "seed": 9, "env_steps": 10, "eval_return": 3.0},
        {"algo": "vdn", "update": 5, "seed": 7, "env_steps": 20, "eval_return": 2.0},
        {"algo": "vdn", "update": 5, "seed": 9, "env_steps": 20, "eval_return": 4.5},
    ]
    assert type(rows[0]["env_steps"]) is int and type(rows[0]["eval_return"]) is float


def test_per_seed_rows_nested_pytree_names():
    rows = per_seed_rows({"loss": {"td": np.array([[0.5]])}}, seeds=[0], extra={})
    assert rows == [{"seed": 0, "loss/td": 0.5}]


@pytest.mark.parametrize(
    ("metrics", "extra", "message"),
    [
        ({"r": np.zeros((3, 2))}, {}, r"'r' has shape \(3, 2\); expected \[S=2"),
        ({"r": np.zeros(2)}, {}, "expected"),
        ({"r": np.zeros((2, 2)), "q": np.zeros((2, 3))}, {}, "2 evaluations, others 3"),
        ({"r": np.zeros((2, 1))}, {"r": 1}, "collide"),
        ({"r": np.zeros((2, 1))}, {"seed": 1}, "collide"),
        ({"seed": np.zeros((2, 1))}, {}, "reserved"),
    ],
)
def test_per_seed_rows_errors(metrics, extra, message):
    with pytest.raises(ValueError, match=message):
        per_seed_rows(metrics, seeds=[0, 1], extra=extra)


# ---------------------------------------------------------------- aggregate


def test_aggregate_exact():
    rows = [
        {"env_steps": "20", "seed": "0", "ret": "4"},
        {"env_steps": 10, "seed": 0, "ret": 1.0},
        {"env_steps": 10, "seed": 1, "ret": 3.0},
        {"env_steps": 10, "seed": 2, "ret": 8.0},
        {"env_steps": 20, "seed": 1, "ret": ""},  # missing value: skipped
        {"env_steps": 30, "seed": 0},  # key absent: skipped
    ]
    agg = aggregate(rows, "ret")
    np.testing.assert_array_equal(agg["env_steps"], [10, 20])
    assert agg["env_steps"].dtype == np.int64
    np.testing.assert_allclose(agg["mean"], [4.0, 4.0])
    np.testing.assert_allclose(agg["std"], [np.sqrt(26 / 3), 0.0])  # ddof=0
    np.testing.assert_array_equal(agg["min"], [1.0, 4.0])
    np.testing.assert_array_equal(agg["max"], [8.0, 4.0])
    np.testing.assert_array_equal(agg["count"], [3, 1])


def test_aggregate_custom_by_and_empty():
    agg = aggregate([{"t": 0.5, "y": 2}, {"t": 0.5, "y": 4}], "y", by="t")
    np.testing.assert_array_equal(agg["t"], [0.5])
    np.testing.assert_array_equal(agg["mean"], [3.0])
    assert aggregate([], "y")["mean"].size == 0


# ---------------------------------------------------------------- plotting


def write_curves(run_dir, algos=("qmix", "qmix_ignt"), seeds=(0, 1, 2)):
    w = MetricsWriter(run_dir)
    for a, algo in enumerate(algos):
        for step in range(0, 50_001, 5_000):
            for s in seeds:
                ret = -40 + 30 * (1 - np.exp(-step / (15_000 + 5_000 * a))) + 2.0 * (s - 1)
                w.write({"algo": algo, "env_steps": step, "seed": s, "eval_return": ret})
    return w.csv_path


def _is_png(path):
    return path.stat().st_size > 1000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_learning_curve_groups(tmp_path):
    csv_path = write_curves(tmp_path)
    out = plot_learning_curve(
        csv_path, tmp_path / "plots" / "curve.png", group="algo", title="simple_spread"
    )
    assert out == tmp_path / "plots" / "curve.png"
    assert _is_png(out)


def test_plot_learning_curve_single_seed_std_no_group(tmp_path):
    csv_path = write_curves(tmp_path, algos=("vdn",), seeds=(0,))
    out = plot_learning_curve(csv_path, tmp_path / "one.png", spread="std")
    assert _is_png(out)


def test_plot_learning_curve_errors(tmp_path):
    csv_path = write_curves(tmp_path, algos=("vdn",), seeds=(0,))
    with pytest.raises(ValueError, match="'nope'"):
        plot_learning_curve(csv_path, tmp_path / "x.png", y="nope")
    with pytest.raises(ValueError, match="spread"):
        plot_learning_curve(csv_path, tmp_path / "x.png", spread="iqr")
    assert not (tmp_path / "x.png").exists()


def test_read_csv_rows_roundtrip(tmp_path):
    csv_path = write_curves(tmp_path, algos=("vdn",), seeds=(0, 1))
    rows = read_csv_rows(csv_path)
    assert len(rows) == 22 and rows[0] == {
        "algo": "vdn",
        "env_steps": "0",
        "seed": "0",
        "eval_return": "-42.0",
    }


def test_plotting_imports_matplotlib_lazily():
    import subprocess
    import sys

    code = "import sys, ignt_jax.io.plotting; assert 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
