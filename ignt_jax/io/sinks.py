"""Optional metric sinks beside ``metrics.csv``: TensorBoard event files and Weights & Biases.

Both are off by default and need their optional packages (``pip install 'ignt-jax[log]'``:
``tensorboardX``, ``wandb``), imported only when a sink is made. Every sink takes the rows the
training driver writes to ``metrics.csv`` (one per seed per evaluation, ``ignt_jax.io.metrics``)
and logs each numeric column against ``env_steps``, one stream per seed:

* :class:`TensorBoardSink`: ``run_dir/tensorboard/seed_{seed}/`` event files, one scalar tag
  per column, step = the row's ``env_steps`` (TensorBoard overlays the seeds as runs);
* :class:`WandbSink`: one W&B run per seed, grouped by the run directory's name, in offline
  mode unless ``mode`` says otherwise (``wandb sync run_dir/wandb/offline-run-*`` uploads
  later); ``env_steps`` is the x axis of every metric (``define_metric``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

STEP = "env_steps"
SEED = "seed"
# Identifier columns: not logged as metrics (the step is the x axis, the seed picks the stream).
SKIPPED = (STEP, SEED, "chunk")


class Sink(Protocol):
    def write(self, rows: Sequence[Mapping[str, Any]]) -> None: ...

    def close(self) -> None: ...


def optional_import(module: str, flag: str):
    """Import an optional package, or say in one line which flag needs it and how to get it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ImportError(
            f"{flag} needs the optional package {module!r}: pip install 'ignt-jax[log]' "
            f"(or pip install {module})"
        ) from err


def scalars(row: Mapping[str, Any]) -> dict[str, float]:
    """A row's numeric metric columns as floats (CSV strings parsed; identifiers, text such
    as the algorithm's name and blank cells left out)."""
    out = {}
    for name, value in row.items():
        if name in SKIPPED or value is None or isinstance(value, bool):
            continue
        try:
            out[name] = float(value)
        except (TypeError, ValueError):
            continue
    return out


def seed_and_step(row: Mapping[str, Any]) -> tuple[str, int]:
    seed = row.get(SEED, 0)
    step = row.get(STEP)
    if step in (None, ""):
        raise ValueError(f"metric row has no {STEP!r}: {dict(row)}")
    return str(int(float(seed))), int(float(step))


class TensorBoardSink:
    """TensorBoard event files, one directory per seed (see the module doc)."""

    def __init__(self, run_dir: str | os.PathLike[str]):
        self._tbx = optional_import("tensorboardX", "--tensorboard")
        self.root = Path(run_dir) / "tensorboard"
        self.writers: dict[str, Any] = {}

    def writer(self, seed: str):
        if seed not in self.writers:
            self.writers[seed] = self._tbx.SummaryWriter(str(self.root / f"seed_{seed}"))
        return self.writers[seed]

    def write(self, rows: Sequence[Mapping[str, Any]]) -> None:
        for row in rows:
            seed, step = seed_and_step(row)
            writer = self.writer(seed)
            for name, value in scalars(row).items():
                writer.add_scalar(name, value, step)
        for writer in self.writers.values():
            writer.flush()

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()
        self.writers.clear()


class WandbSink:
    """One W&B run per seed (offline by default), grouped by the run directory's name."""

    def __init__(
        self,
        run_dir: str | os.PathLike[str],
        config: Mapping[str, Any] | None = None,
        project: str = "ignt-jax",
        mode: str = "offline",
    ):
        self._wandb = optional_import("wandb", "--wandb")
        self.run_dir = Path(run_dir)
        self.config = dict(config or {})
        self.project, self.mode = project, mode
        self.runs: dict[str, Any] = {}

    def run(self, seed: str):
        if seed not in self.runs:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            run = self._wandb.init(
                project=self.project,
                dir=str(self.run_dir),
                mode=self.mode,
                group=self.run_dir.resolve().name,
                name=f"{self.run_dir.resolve().name}-seed{seed}",
                config={**self.config, "seed_index": seed},
                reinit="create_new",  # one concurrent run per seed
            )
            run.define_metric(STEP)
            run.define_metric("*", step_metric=STEP)
            self.runs[seed] = run
        return self.runs[seed]

    def write(self, rows: Sequence[Mapping[str, Any]]) -> None:
        for row in rows:
            seed, step = seed_and_step(row)
            values = {k: v for k, v in scalars(row).items() if math.isfinite(v)}
            self.run(seed).log({STEP: step, **values})

    def close(self) -> None:
        for run in self.runs.values():
            run.finish()
        if self.runs:
            # finish() can return before W&B's service has written every record of the run
            # files (seen under load); teardown waits for it, as wandb does at exit.
            self._wandb.teardown()
        self.runs.clear()


def make_sinks(
    run_dir: str | os.PathLike[str],
    tensorboard: bool = False,
    wandb: bool = False,
    config: Mapping[str, Any] | None = None,
) -> list[Sink]:
    """The sinks asked for (none by default); ``config`` (a dict) goes to W&B's run config.
    ``ImportError`` with the install line when a package is missing."""
    sinks: list[Sink] = []
    if tensorboard:
        sinks.append(TensorBoardSink(run_dir))
    if wandb:
        sinks.append(WandbSink(run_dir, config))
    return sinks
