"""Atomic, verified, pickle-free checkpoints of arbitrary pytrees (flax msgpack + a JSON
sidecar).

Layout of a checkpoint directory::

    ckpt_000012000.msgpack   # {"format": 2, "step", "sha256", "compression", "body": bytes}
    ckpt_000012000.json      # {"format": 2, "step", "sha256", "compression", "metadata"}

``body`` is the msgpack of ``{"typed_keys": {...}, "state": ...}``, zlib-compressed unless
``compression`` is ``"none"`` (a replay's padded steps repeat their last observation, which
compresses well, losslessly), and ``sha256`` the digest of the stored body, recorded in both
files. :func:`restore_checkpoint` verifies before it decodes anything: the
digest (one flipped bit anywhere in the state is caught), the step in the file against the step
in its name (a checkpoint renamed into another's place), and the sidecar's step and digest
against the msgpack's (a msgpack from another save beside this sidecar). Every failure is a
:class:`CheckpointError` naming the file and the reason. Format 1 files (no digest) still load.

The msgpack file is the commit point: the sidecar is written first, so a visible checkpoint
always has its metadata, and both are written to a temp file in the same directory, fsynced
and ``os.replace``d, so a crash mid-write never leaves a partial file under a checkpoint name.

Typed PRNG keys (``jax.random.key``) cannot be serialised directly; they are stored as
``jax.random.key_data`` and their leaf paths and implementations are recorded, so that
``restore_checkpoint`` can ``wrap_key_data`` them back.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

FORMAT_VERSION = 2
_READABLE_FORMATS = (1, 2)
_CKPT_RE = re.compile(r"^ckpt_(\d{9,})\.msgpack$")
_SCALARS = (bool, int, float, complex, np.generic)

PyTree = Any
_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once: umask can only be read by setting it


class CheckpointError(ValueError):
    """A checkpoint file that cannot be trusted; the message names the file and the reason."""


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
        os.fchmod(fd, 0o666 & ~_UMASK)  # as open() would create it (mkstemp makes it 0600)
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
    keep: int = 1,
    compress: bool = True,
) -> Path:
    """Atomically write ``tree`` (and JSON ``metadata``) as the checkpoint for ``step``.

    Keeps the newest ``keep`` checkpoints up to ``step`` and deletes older ones; checkpoints
    of later steps are never touched (they are not this save's predecessors). Everything is
    serialised in memory before any file is touched, so a bad leaf or non-JSON metadata writes
    nothing. ``compress``: zlib at level 1 (fast; most of a replay is padding). Returns the
    msgpack path.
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
    body = serialization.msgpack_serialize({"typed_keys": typed_keys, "state": state})
    body = zlib.compress(body, 1) if compress else body
    digest = hashlib.sha256(body).hexdigest()
    compression = "zlib" if compress else "none"
    header = {"format": FORMAT_VERSION, "step": step, "sha256": digest, "compression": compression}
    data = serialization.msgpack_serialize(header | {"body": body})
    sidecar = header | {"metadata": dict(metadata)}
    sidecar_bytes = json.dumps(sidecar, indent=2, sort_keys=True).encode()

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = checkpoint_path(directory, step)
    atomic_write(_sidecar_path(path), sidecar_bytes)  # sidecar first: msgpack is the commit
    atomic_write(path, data)
    _prune(directory, step, keep)
    return path


def _prune(directory: Path, step: int, keep: int) -> None:
    """Delete all but the newest ``keep`` checkpoints of steps ``<= step`` (msgpack first, so
    none lacks a sidecar); later steps are left alone.

    Also removes sidecars (of steps ``<= step``) orphaned by a crash between the two renames
    of an earlier save.
    """
    ckpts = [(s, p) for s, p in list_checkpoints(directory) if s <= step]
    for _, old in ckpts[:-keep]:
        old.unlink(missing_ok=True)
        _sidecar_path(old).unlink(missing_ok=True)
    kept = {p.with_suffix(".json").name for _, p in ckpts[-keep:]}
    for sidecar in directory.glob("ckpt_*.json"):
        m = _CKPT_RE.match(sidecar.with_suffix(".msgpack").name)
        if m and int(m.group(1)) <= step and sidecar.name not in kept:
            sidecar.unlink(missing_ok=True)


def _read_sidecar(path: Path) -> dict[str, Any]:
    sidecar = _sidecar_path(path)
    try:
        saved = json.loads(sidecar.read_text())
    except FileNotFoundError:
        raise CheckpointError(
            f"checkpoint {path.name}: its sidecar {sidecar.name} is missing"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        raise CheckpointError(
            f"checkpoint {path.name}: sidecar {sidecar.name} is unreadable ({err})"
        ) from err
    if not isinstance(saved, dict) or not isinstance(saved.get("metadata"), dict):
        raise CheckpointError(f"checkpoint {path.name}: sidecar {sidecar.name} has no metadata")
    return saved


def load_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata dict saved with the checkpoint at ``path`` (the .msgpack or its .json)."""
    return _read_sidecar(Path(path).with_suffix(".msgpack"))["metadata"]


def _step_in_name(path: Path) -> int | None:
    m = _CKPT_RE.match(path.name)
    return int(m.group(1)) if m else None


def read_verified(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The decoded ``{"typed_keys", "state"}`` of the checkpoint at ``path``, after checking
    its digest, its step against its name and its sidecar; a :class:`CheckpointError` names
    the file and what is wrong."""
    path = Path(path)
    name = path.name
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise CheckpointError(f"checkpoint {name} is unreadable ({err.strerror or err})") from err
    try:
        payload = serialization.msgpack_restore(raw)
    except Exception as err:  # msgpack raises several types for truncated or garbled input
        raise CheckpointError(f"checkpoint {name} is damaged (not msgpack: {err})") from err
    if not isinstance(payload, dict) or payload.get("format") not in _READABLE_FORMATS:
        raise CheckpointError(f"{name} is not an ignt_jax checkpoint (format {FORMAT_VERSION})")
    step = payload.get("step")
    if _step_in_name(path) is not None and step != _step_in_name(path):
        raise CheckpointError(
            f"checkpoint {name} holds step {step}, not the step {_step_in_name(path)} its name "
            "says (a checkpoint moved into another's place)"
        )
    if payload["format"] == 1:
        return payload  # written before digests existed
    body = payload.get("body")
    if not isinstance(body, bytes) or hashlib.sha256(body).hexdigest() != payload.get("sha256"):
        raise CheckpointError(f"checkpoint {name} is damaged (its sha256 does not match)")
    sidecar = _read_sidecar(path)
    if (sidecar.get("step"), sidecar.get("sha256")) != (step, payload["sha256"]):
        raise CheckpointError(
            f"checkpoint {name} does not belong to its sidecar {_sidecar_path(path).name} "
            "(different step or sha256)"
        )
    try:
        if payload.get("compression", "none") == "zlib":
            body = zlib.decompress(body)
        return serialization.msgpack_restore(body)
    except Exception as err:
        raise CheckpointError(f"checkpoint {name} is damaged ({err})") from err


def _describe(x: Any) -> str:
    return "None" if x is None else f"{x.dtype}{list(x.shape)}"


def impl_shape(key: jax.Array) -> tuple[int, ...]:
    """The trailing shape of a typed key array's raw data (``(2,)`` for threefry)."""
    return jax.eval_shape(jax.random.key_data, key).shape[key.ndim :]


def restore_checkpoint(path: str | os.PathLike[str], target_tree: PyTree) -> PyTree:
    """Load the checkpoint at ``path`` into the structure of ``target_tree``.

    The file is verified first (:func:`read_verified`, a :class:`CheckpointError` if it fails).
    The saved tree must have the same leaf paths, dtypes and shapes as ``target_tree`` and the
    same leaves must be typed PRNG keys (of the same implementation); otherwise a ValueError
    names the first offending leaf path. Leaves come back as the target's kind: jax arrays
    (placed like the target leaf), numpy arrays or Python scalars; a ``ShapeDtypeStruct``
    target leaf (shape and dtype only) comes back as a host numpy array.
    """
    path = Path(path)
    payload = read_verified(path)
    saved = _flatten_state(payload["state"])
    saved_typed: dict[str, str] = payload["typed_keys"]

    target_state = serialization.to_state_dict(target_tree)
    target = _flatten_state(target_state)
    missing = sorted(set(target) - set(saved))
    extra = sorted(set(saved) - set(target))
    if missing or extra:
        raise CheckpointError(
            f"checkpoint {path.name} does not match the target tree: "
            f"leaves missing from checkpoint {missing}, unexpected leaves in checkpoint {extra}"
        )

    def decode(leaf_path: str, t: Any) -> Any:
        s = saved[leaf_path]
        where = f"checkpoint {path.name}, leaf {leaf_path!r}"
        typed = _is_typed_key(t)
        if typed != (leaf_path in saved_typed):
            kinds = ("raw array", "typed PRNG key")
            raise CheckpointError(
                f"{where}: target is a {kinds[typed]} but checkpoint holds a "
                f"{kinds[leaf_path in saved_typed]}"
            )
        if typed:
            impl = str(jax.random.key_impl(t))
            if impl != saved_typed[leaf_path]:
                raise CheckpointError(
                    f"{where}: key impl {saved_typed[leaf_path]} != target {impl}"
                )
            t_arr = jax.ShapeDtypeStruct(t.shape + impl_shape(t), np.uint32)
        elif isinstance(t, (jax.Array, jax.ShapeDtypeStruct)):
            t_arr = t  # compared by shape and dtype: no host copy of a large leaf
        else:
            t_arr = _leaf_to_numpy(leaf_path, t)
        if (t_arr is None) != (s is None) or (
            t_arr is not None
            and (np.dtype(t_arr.dtype) != s.dtype or tuple(t_arr.shape) != s.shape)
        ):
            raise CheckpointError(
                f"{where}: checkpoint has {_describe(s)}, target {_describe(t_arr)}"
            )
        if typed:
            key = jax.random.wrap_key_data(s, impl=saved_typed[leaf_path])
            return jax.device_put(key, t.sharding)
        if isinstance(t, jax.ShapeDtypeStruct):
            return s  # on the host: the caller places it
        if isinstance(t, jax.Array):
            return jax.device_put(s, t.sharding)
        if t is None or isinstance(t, np.ndarray):
            return s
        if isinstance(t, np.generic):
            return s[()]
        return type(t)(s.item())  # Python scalar

    restored = _map_state(target_state, decode)
    return serialization.from_state_dict(target_tree, restored)
