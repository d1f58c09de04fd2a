"""Host-side metric logging: per-seed rows to ``metrics.csv`` and ``metrics.jsonl``.

The training driver turns each chunk's metrics pytree (leading seed axis, then an evaluation
axis) into rows with ``per_seed_rows`` and appends them with ``MetricsWriter``. Nothing here
runs under ``jit``; seeds are never averaged inside training, only here via ``aggregate``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from ignt_jax.io.checkpoint import atomic_write

CSV_NAME = "metrics.csv"
JSONL_NAME = "metrics.jsonl"


def _to_python(value: Any) -> Any:
    """A JSON/CSV-friendly Python scalar for numpy/jax scalars and 0-d arrays."""
    if isinstance(value, jax.Array | np.ndarray | np.generic):
        arr = np.asarray(value)
        if arr.ndim != 0:
            raise ValueError(f"metric values must be scalars, got shape {arr.shape}")
        return arr.item()
    return value


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, text.encode("utf-8"))


def read_csv_rows(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """All complete rows of a metrics CSV as dicts of strings (a torn last line is skipped)."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return []
        return [dict(zip(header, r)) for r in reader if len(r) == len(header)]


def read_jsonl_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """All complete rows of a metrics JSONL file (torn or garbled lines are skipped)."""
    rows = []
    with open(path, errors="replace") as f:
        for line in f:
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                continue
            if isinstance(row, dict):
                rows.append(row)
    return rows


def _parse_cell(text: str) -> Any:
    """A CSV cell back as the Python value it was written from (int, float, else the text)."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def _typed_csv_rows(path: Path, step_key: str) -> tuple[list[str] | None, list[dict[str, Any]]]:
    """``(header, rows)`` of a metrics CSV with cells parsed back to numbers; ``(None, [])``
    when the file is missing or its header is torn (it lacks ``step_key``)."""
    if not path.exists():
        return None, []
    with open(path, newline="", errors="replace") as f:
        header = next(csv.reader(f), None)
    if not header or step_key not in header:
        return None, []
    rows = [{k: _parse_cell(v) for k, v in r.items() if v != ""} for r in read_csv_rows(path)]
    return header, rows


class MetricsWriter:
    """Appends metric rows to ``run_dir/metrics.csv`` and ``run_dir/metrics.jsonl``.

    The CSV columns are fixed by the first row ever written (or by the header of an existing
    file, on resume). Later rows may omit columns (written as empty cells) but may not add
    new ones (ValueError), so a CSV never silently changes shape. The JSONL file holds each
    row as given, with NaN/inf as Python's ``NaN``/``Infinity`` tokens. Every write is flushed.
    """

    def __init__(self, run_dir: str | os.PathLike[str], step_key: str = "env_steps") -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.run_dir / CSV_NAME
        self.jsonl_path = self.run_dir / JSONL_NAME
        self.step_key = step_key
        self.columns: list[str] | None = self._read_header()

    def _read_header(self) -> list[str] | None:
        if not self.csv_path.exists():
            return None
        with open(self.csv_path, newline="") as f:
            header = next(csv.reader(f), None)
        return header or None

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row."""
        self.write_rows([row])

    def write_rows(self, rows: Iterable[Mapping[str, Any]]) -> None:
        """Append rows to both files; all rows are checked before anything is written."""
        rows = [{k: _to_python(v) for k, v in r.items()} for r in rows]
        if not rows:
            return
        new_file = self.columns is None
        columns = list(rows[0]) if self.columns is None else self.columns
        for r in rows:
            unknown = [k for k in r if k not in columns]
            if unknown:
                raise ValueError(
                    f"metric row has keys {unknown} not among the CSV columns {columns}; "
                    "columns are fixed by the first row"
                )
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
        if new_file:
            writer.writeheader()
        writer.writerows(rows)
        lines = "".join(json.dumps(r) + "\n" for r in rows)
        # Each file is rewritten whole and renamed into place (metrics files are small), so a
        # reader or a kill mid-write sees the old file or the new one, never a torn row.
        for path, text in ((self.csv_path, buf.getvalue()), (self.jsonl_path, lines)):
            fresh = not path.exists() or (new_file and path == self.csv_path)
            old = "" if fresh else path.read_text()
            _atomic_write_text(path, old + text)
        self.columns = columns

    def restore_to(self, step: int | float) -> list[str]:
        """Make both files hold exactly the rows whose ``step_key`` is at most ``step`` (the
        checkpoint a run resumes from), rebuilding either file from the other where it is
        missing, has a torn header, or holds fewer of those rows ``-> notes on what was
        rebuilt``. Both files are rewritten atomically."""
        header, csv_rows = _typed_csv_rows(self.csv_path, self.step_key)
        json_rows = read_jsonl_rows(self.jsonl_path) if self.jsonl_path.exists() else []
        csv_rows = [r for r in csv_rows if not _beyond(r.get(self.step_key), step)]
        json_rows = [r for r in json_rows if not _beyond(r.get(self.step_key), step)]
        rows = json_rows if len(json_rows) >= len(csv_rows) else csv_rows
        notes = []
        if len(csv_rows) < len(rows):
            notes.append(f"{CSV_NAME} rebuilt from {JSONL_NAME} ({len(rows)} rows)")
        if len(json_rows) < len(rows):
            notes.append(f"{JSONL_NAME} rebuilt from {CSV_NAME} ({len(rows)} rows)")
        keys = list(dict.fromkeys(k for r in rows for k in r))
        columns = header if header and set(keys) <= set(header) else keys
        if not rows:
            self.csv_path.unlink(missing_ok=True)
            self.jsonl_path.unlink(missing_ok=True)
            self.columns = None
            return notes
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        _atomic_write_text(self.csv_path, buf.getvalue())
        _atomic_write_text(self.jsonl_path, "".join(json.dumps(r) + "\n" for r in rows))
        self.columns = columns
        return notes

    def truncate_after(self, env_steps: int | float) -> int:
        """Drop rows whose ``step_key`` exceeds ``env_steps`` (e.g. beyond the checkpoint that
        a run resumes from), so a resumed run does not log those steps twice.

        Torn rows from a crash mid-write are dropped too. Both files are rewritten atomically.
        Returns the number of CSV rows dropped.
        """
        dropped = 0
        if self.csv_path.exists() and self.columns is not None:
            rows = read_csv_rows(self.csv_path)
            with open(self.csv_path, newline="") as f:
                total = max(sum(1 for _ in csv.reader(f)) - 1, 0)
            keep = [r for r in rows if not _beyond(r.get(self.step_key), env_steps)]
            dropped = total - len(keep)
            buf = io.StringIO()
            writer = csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n")
            writer.writeheader()
            writer.writerows(keep)
            _atomic_write_text(self.csv_path, buf.getvalue())
        if self.jsonl_path.exists():
            kept_lines = []
            for line in self.jsonl_path.read_text().splitlines():
                try:
                    r = json.loads(line)
                except json.JSONDecodeError:
                    continue  # torn last line
                if not _beyond(r.get(self.step_key), env_steps):
                    kept_lines.append(line + "\n")
            _atomic_write_text(self.jsonl_path, "".join(kept_lines))
        return dropped


def _beyond(value: Any, env_steps: int | float) -> bool:
    """Whether a row's step value is past ``env_steps``; rows without one are kept."""
    if value is None or value == "":
        return False
    return float(value) > env_steps


def _path_name(path: tuple[Any, ...]) -> str:
    """``"a/b"`` for a pytree key path (dict keys, attribute names, sequence indices)."""
    parts = []
    for k in path:
        for attr in ("key", "name", "idx"):
            if hasattr(k, attr):
                parts.append(str(getattr(k, attr)))
                break
        else:
            parts.append(str(k))
    return "/".join(parts)


def per_seed_rows(
    metrics: Any, seeds: Sequence[int], extra: Mapping[str, Any] | None = None
) -> list[dict[str, Any]]:
    """One row per evaluation per seed from a metrics pytree of ``[S, E]`` arrays.

    ``metrics`` is a dict (or any pytree; nested names are joined with ``/``) whose leaves
    all have shape ``[S, E]``: S = ``len(seeds)`` vmapped seeds, E evaluations in the chunk.
    Each row is ``{**extra, "seed": seeds[s], name: metrics[name][s, e], ...}`` as Python
    scalars. Rows are ordered by evaluation, then seed, so the file stays in step order.
    """
    extra = dict(extra or {})
    leaves, _ = jax.tree_util.tree_flatten_with_path(metrics)
    named = {_path_name(p): np.asarray(jax.device_get(v)) for p, v in leaves}
    if not named:
        raise ValueError("metrics pytree has no leaves")
    if "seed" in named:
        raise ValueError("'seed' is reserved for the seed column; rename that metric")
    clash = sorted((set(named) | {"seed"}) & set(extra))
    if clash:
        raise ValueError(f"extra keys {clash} collide with metric names or 'seed'")
    n_seeds = len(seeds)
    n_evals = None
    for name, arr in named.items():
        if arr.ndim != 2 or arr.shape[0] != n_seeds:
            raise ValueError(
                f"metric {name!r} has shape {arr.shape}; expected [S={n_seeds}, E] "
                "(seed axis first, then evaluations)"
            )
        if n_evals is None:
            n_evals = arr.shape[1]
        elif arr.shape[1] != n_evals:
            raise ValueError(f"metric {name!r} has {arr.shape[1]} evaluations, others {n_evals}")
    extra = {k: _to_python(v) for k, v in extra.items()}
    return [
        {**extra, "seed": int(seed), **{n: a[s, e].item() for n, a in named.items()}}
        for e in range(n_evals or 0)
        for s, seed in enumerate(seeds)
    ]


def aggregate(
    rows: Iterable[Mapping[str, Any]], key: str, by: str = "env_steps"
) -> dict[str, np.ndarray]:
    """Across-seed statistics of ``key`` at each distinct value of ``by``.

    Returns arrays aligned on the sorted ``by`` values: ``{by, "mean", "std", "min", "max",
    "count"}``. ``std`` is the population std (ddof=0), so a single seed gives 0, not NaN.
    Rows whose ``key`` or ``by`` is missing or empty are skipped; values may be strings (as
    read from the CSV). NaN values propagate into that step's statistics, on purpose.
    """
    groups: dict[float, list[float]] = {}
    for r in rows:
        x, y = r.get(by), r.get(key)
        if x is None or x == "" or y is None or y == "":
            continue
        groups.setdefault(float(x), []).append(float(y))
    steps = sorted(groups)
    vals = [np.asarray(groups[s], dtype=np.float64) for s in steps]
    as_int = all(math.isfinite(s) and s == int(s) for s in steps)
    return {
        by: np.asarray(steps, dtype=np.int64 if as_int else np.float64),
        "mean": np.asarray([v.mean() for v in vals]),
        "std": np.asarray([v.std() for v in vals]),
        "min": np.asarray([v.min() for v in vals]),
        "max": np.asarray([v.max() for v in vals]),
        "count": np.asarray([v.size for v in vals], dtype=np.int64),
    }
