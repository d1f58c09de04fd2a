"""Atomic, pickle-free checkpoints of arbitrary pytrees (flax msgpack + a JSON sidecar).

Layout of a checkpoint directory::

    ckpt_000012000.msgpack   # {"format": 1, "step": ..., "typed_keys": {...}, "state": ...}
    ckpt_000012000.json      # {"format": 1, "step": ..., "metadata": {...}}

The msgpack file is the commit point: the sidecar is written first, so a visible checkpoint
always has its metadata, and both are written to a temp file in the same directory, fsynced
and ``os.replace``d, so a crash mid-write never leaves a partial file under a checkpoint name.

Typed PRNG keys (``jax.random.key``) cannot be serialised directly; they are stored as
``jax.random.key_data`` and their leaf paths and implementations are recorded, so that
``restore_checkpoint`` can ``wrap_key_data`` them back.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

FORMAT_VERSION = 1
_CKPT_RE = re.compile(r"^ckpt_(\d{9,})\.msgpack$")
_SCALARS = (bool, int, float, complex, np.generic)

PyTree = Any


def checkpoint_path(directory: str | os.PathLike[str], step: int) -> Path:
    """Path of the checkpoint for ``step``: ``directory/ckpt_{step:09d}.msgpack``."""
    return Path(directory) / f"ckpt_{step:09d}.msgpack"


def _sidecar_path(path: str | os.PathLike[str]) -> Path:
    return Path(path).with_suffix(".json")


def _is_typed_key(x: Any) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _flatten_state(state: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten a nested state dict into ``{"a/b/c": leaf}``; empty dicts vanish, None is a leaf."""
    if isinstance(state, Mapping):
        flat: dict[str, Any] = {}
        for k, v in state.items():
            flat.update(_flatten_state(v, f"{prefix}/{k}" if prefix else str(k)))
        return flat
    return {prefix: state}


def _map_state(state: Any, fn: Callable[[str, Any], Any], prefix: str = "") -> Any:
    """Apply ``fn(path, leaf)`` to every leaf of a nested state dict, keeping its structure."""
    if isinstance(state, Mapping):
        return {
            k: _map_state(v, fn, f"{prefix}/{k}" if prefix else str(k)) for k, v in state.items()
        }
    return fn(prefix, state)


def _leaf_to_numpy(path: str, leaf: Any) -> np.ndarray | None:
    """Host copy of one leaf; typed keys must already be unwrapped."""
    if leaf is None:
        return None
    if isinstance(leaf, (jax.Array, np.ndarray, *_SCALARS)):
        arr = np.asarray(jax.device_get(leaf))
        if arr.dtype.kind in "OUS":  # objects and strings; ml_dtypes (bfloat16) are kind V
            raise TypeError(f"checkpoint leaf {path!r} has unsupported dtype {arr.dtype}")
        return arr
    raise TypeError(
        f"checkpoint leaf {path!r} is a {type(leaf).__name__}; only arrays, numeric "
        "scalars and None can be checkpointed"
    )


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers see either the old file or the whole new one."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    """Persist the rename itself; not every platform lets a directory be fsynced."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def list_checkpoints(directory: str | os.PathLike[str]) -> list[tuple[int, Path]]:
    """All complete checkpoints in ``directory`` as ``(step, path)``, oldest first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = []
    for p in directory.iterdir():
        m = _CKPT_RE.match(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    return sorted(found)


def latest_checkpoint(directory: str | os.PathLike[str]) -> tuple[int, Path] | None:
    """``(step, path)`` of the newest complete checkpoint, or None if there is none."""
    ckpts = list_checkpoints(directory)
    return ckpts[-1] if ckpts else None


def save_checkpoint(
    directory: str | os.PathLike[str],
    step: int,
    tree: PyTree,
    metadata: Mapping[str, Any],
    keep: int = 3,
) -> Path:
    """Atomically write ``tree`` (and JSON ``metadata``) as the checkpoint for ``step``.

    Keeps the newest ``keep`` checkpoints and deletes older ones. Everything is serialised in
    memory before any file is touched, so a bad leaf or non-JSON metadata writes nothing.
    Returns the msgpack path.
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    step = int(step)
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")

    typed_keys: dict[str, str] = {}

    def encode(path: str, leaf: Any) -> np.ndarray | None:
        if _is_typed_key(leaf):
            typed_keys[path] = str(jax.random.key_impl(leaf))
            leaf = jax.random.key_data(leaf)
        return _leaf_to_numpy(path, leaf)

    state = _map_state(serialization.to_state_dict(tree), encode)
    payload = {"format": FORMAT_VERSION, "step": step, "typed_keys": typed_keys, "state": state}
    data = serialization.msgpack_serialize(payload)
    sidecar = {"format": FORMAT_VERSION, "step": step, "metadata": dict(metadata)}
    sidecar_bytes = json.dumps(sidecar, indent=2, sort_keys=True).encode()

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = checkpoint_path(directory, step)
    atomic_write(_sidecar_path(path), sidecar_bytes)  # sidecar first: msgpack is the commit
    atomic_write(path, data)
    _prune(directory, keep)
    return path


def _prune(directory: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` checkpoints (msgpack first, so none lacks a sidecar).

    Also removes sidecars orphaned by a crash between the two renames of an earlier save.
    """
    ckpts = list_checkpoints(directory)
    for _, old in ckpts[:-keep]:
        old.unlink(missing_ok=True)
        _sidecar_path(old).unlink(missing_ok=True)
    kept = {p.with_suffix(".json").name for _, p in ckpts[-keep:]}
    for sidecar in directory.glob("ckpt_*.json"):
        if sidecar.name not in kept and _CKPT_RE.match(sidecar.with_suffix(".msgpack").name):
            sidecar.unlink(missing_ok=True)


def load_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata dict saved with the checkpoint at ``path`` (the .msgpack or its .json)."""
    sidecar = json.loads(_sidecar_path(path).read_text())
    return sidecar["metadata"]


def _describe(x: Any) -> str:
    return "None" if x is None else f"{x.dtype}{list(x.shape)}"


def restore_checkpoint(path: str | os.PathLike[str], target_tree: PyTree) -> PyTree:
    """Load the checkpoint at ``path`` into the structure of ``target_tree``.

    The saved tree must have the same leaf paths, dtypes and shapes as ``target_tree`` and the
    same leaves must be typed PRNG keys (of the same implementation); otherwise a ValueError
    names the first offending leaf path. Leaves come back as the target's kind: jax arrays
    (placed like the target leaf), numpy arrays or Python scalars.
    """
    path = Path(path)
    payload = serialization.msgpack_restore(path.read_bytes())
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path} is not an ignt_jax checkpoint (format {FORMAT_VERSION})")
    saved = _flatten_state(payload["state"])
    saved_typed: dict[str, str] = payload["typed_keys"]

    target_state = serialization.to_state_dict(target_tree)
    target = _flatten_state(target_state)
    missing = sorted(set(target) - set(saved))
    extra = sorted(set(saved) - set(target))
    if missing or extra:
        raise ValueError(
            f"checkpoint {path.name} does not match the target tree: "
            f"leaves missing from checkpoint {missing}, unexpected leaves in checkpoint {extra}"
        )

    def decode(leaf_path: str, t: Any) -> Any:
        s = saved[leaf_path]
        where = f"checkpoint {path.name}, leaf {leaf_path!r}"
        typed = _is_typed_key(t)
        if typed != (leaf_path in saved_typed):
            kinds = ("raw array", "typed PRNG key")
            raise ValueError(
                f"{where}: target is a {kinds[typed]} but checkpoint holds a "
                f"{kinds[leaf_path in saved_typed]}"
            )
        if typed:
            impl = str(jax.random.key_impl(t))
            if impl != saved_typed[leaf_path]:
                raise ValueError(f"{where}: key impl {saved_typed[leaf_path]} != target {impl}")
            t_arr = np.asarray(jax.random.key_data(t))
        else:
            t_arr = _leaf_to_numpy(leaf_path, t)
        if (t_arr is None) != (s is None) or (
            t_arr is not None and (t_arr.dtype != s.dtype or t_arr.shape != s.shape)
        ):
            raise ValueError(f"{where}: checkpoint has {_describe(s)}, target {_describe(t_arr)}")
        if typed:
            key = jax.random.wrap_key_data(s, impl=saved_typed[leaf_path])
            return jax.device_put(key, t.sharding)
        if isinstance(t, jax.Array):
            return jax.device_put(s, t.sharding)
        if t is None or isinstance(t, np.ndarray):
            return s
        if isinstance(t, np.generic):
            return s[()]
        return type(t)(s.item())  # Python scalar

    restored = _map_state(target_state, decode)
    return serialization.from_state_dict(target_tree, restored)
