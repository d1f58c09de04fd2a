"""The resumable training state on disk: a compact checkpoint of the seeds' ``TrainCarry``.

A checkpoint is the whole vmapped carry (``[S, ...]`` leaves) except the replay buffer's
unfilled slots: only the first ``max(buffer.size)`` episodes of every seed's ``[S, capacity,
...]`` buffer are written (the slots at and after ``size`` have never been written since
``buffer_init`` zeroed them, and every seed of a sweep fills at the same rate). Restoring pads
them back with the target's zeros, so a resumed run continues bit for bit.

:func:`restore_latest` tries the checkpoints newest first and falls back past any that fails
verification or belongs to another configuration, moving each bad one aside as
``<name>.bad`` and saying why.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
from flax import serialization, traverse_util

from ignt_jax.io.checkpoint import (
    CheckpointError,
    list_checkpoints,
    load_metadata,
    restore_checkpoint,
    save_checkpoint,
)
from ignt_jax.training.loop import TrainCarry


def _with_buffer_slots(carry: TrainCarry, filled: int) -> TrainCarry:
    """``carry`` with every buffer leaf cut to its first ``filled`` slots (axis 1), as host
    views of the device buffer (no copy on CPU; the save streams them to the file)."""
    data = jax.tree.map(lambda x: np.asarray(x)[:, :filled], carry.buffer.data)
    return carry.replace(buffer=carry.buffer.replace(data=data))


def save_train_state(
    directory: str | os.PathLike[str], chunk: int, carry: TrainCarry, metadata: dict[str, Any]
) -> Path:
    """Write ``carry`` as the checkpoint of ``chunk``, its buffer cut to the filled slots; the
    latest checkpoint alone is kept."""
    filled = int(np.max(jax.device_get(carry.buffer.size)))
    compact = _with_buffer_slots(carry, filled)
    return save_checkpoint(directory, chunk, compact, {**metadata, "buffer_filled": filled})


def restore_template(target: TrainCarry, filled: int) -> TrainCarry:
    """What a checkpoint with ``filled`` buffer slots restores into: ``target`` (a carry or its
    ``jax.eval_shape``) with every buffer leaf an ``[S, filled, ...]`` shape to be read."""
    slots = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct((x.shape[0], filled, *x.shape[2:]), x.dtype),
        target.buffer.data,
    )
    return target.replace(buffer=target.buffer.replace(data=slots))


def restore_train_state(path: str | os.PathLike[str], target: TrainCarry) -> TrainCarry:
    """The carry saved at ``path``, its buffer padded back to ``target``'s capacity with
    ``target``'s (empty) slots. ``target`` is a freshly initialised carry of the same config."""
    capacity = target.buffer.data.reward.shape[1]  # [S, capacity]: a vmapped buffer
    filled = load_metadata(path).get("buffer_filled", capacity)
    if not isinstance(filled, int) or not 0 <= filled <= capacity:
        raise CheckpointError(
            f"checkpoint {Path(path).name}: buffer_filled {filled!r} is not in [0, {capacity}]"
        )
    # The buffer's saved slots are read in pieces of at most 64 MB and written into the
    # target's (donated) buffer in place: a resume holds the replay about once.
    template = restore_template(target, filled)
    full = traverse_util.flatten_dict(serialization.to_state_dict(target.buffer.data), sep="/")
    prefix = "buffer/data/"

    def fill(leaf_path: str, pieces) -> jax.Array:
        leaf = full.pop(leaf_path.removeprefix(prefix))
        for index, block in pieces:
            leaf = _set_block(leaf, block, *index)
        return leaf

    return restore_checkpoint(path, template, fill=fill)


@functools.partial(jax.jit, donate_argnums=0)
def _set_block(full: jax.Array, block: jax.Array, i, j) -> jax.Array:
    """``full`` with ``full[i, j : j + len(block)] = block``, updated in place."""
    start = (i, j) + (0,) * (full.ndim - 2)
    return jax.lax.dynamic_update_slice(full, block[None], start)


class Restored(NamedTuple):
    chunk: int
    carry: TrainCarry
    skipped: list[str]  # "<file>: <why>" for each newer checkpoint passed over


def restore_latest(
    directory: str | os.PathLike[str],
    target: TrainCarry,
    differences: Callable[[dict[str, Any]], list[str]],
) -> Restored | None:
    """The newest checkpoint in ``directory`` that verifies and whose saved config has no
    ``differences`` (a function of the saved config dict), or None when there is none.

    A newer one that fails is moved aside (``.bad``) and listed in ``skipped``. When every
    checkpoint fails only because its config differs, that is the caller's mistake rather than
    a bad file: a ``ValueError`` lists the differing fields and nothing is moved.
    """
    skipped: list[tuple[Path, str]] = []
    config_mismatch: list[str] | None = None
    for chunk, path in reversed(list_checkpoints(directory)):
        try:
            differ = differences(load_metadata(path).get("config", {}))
            if differ:
                config_mismatch = config_mismatch or differ
                raise CheckpointError(f"its config differs in {'; '.join(differ)}")
            carry = restore_train_state(path, target)
        except CheckpointError as err:
            skipped.append((path, str(err)))
            continue
        _move_aside(p for p, _ in skipped)
        return Restored(chunk, carry, [f"{p.name}: {why}" for p, why in skipped])
    if skipped and config_mismatch is not None and all("config differs" in w for _, w in skipped):
        raise ValueError("; ".join(config_mismatch))
    if skipped:
        raise CheckpointError(
            "no valid checkpoint: " + "; ".join(f"{p.name}: {why}" for p, why in skipped)
        )
    return None


def _move_aside(paths) -> None:
    for path in paths:
        for p in (path, path.with_suffix(".json")):
            if p.exists():
                os.replace(p, p.with_name(p.name + ".bad"))
