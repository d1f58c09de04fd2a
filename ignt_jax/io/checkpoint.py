"""Atomic, verified, pickle-free checkpoints of arbitrary pytrees (a streamed file + a JSON
sidecar).

Layout of a checkpoint directory::

    ckpt_000012000.msgpack   # format 3: magic, leaf blobs, msgpack header, its length, sha256
    ckpt_000012000.json      # {"format": 3, "step", "sha256", "compression", "metadata"}

The ``.msgpack`` file (its name kept from formats 1-2) is ``b"IGNTCKP3"``, then every array
leaf's bytes in C order, zlib-compressed unless ``compression`` is ``"none"`` (a replay's
padded steps repeat their last observation, which compresses well, losslessly), then the
msgpack header (``format``, ``step``, ``compression``, ``typed_keys`` and each leaf's path,
dtype, shape, offset and stored length), its length as 8 little-endian bytes, and last the
sha256 of everything before it, also recorded in the sidecar. Leaves are written and read one
piece (at most 64 MB) at a time, so neither a save nor a restore holds a second copy of a
large replay: a save streams numpy views of the state, and :func:`restore_checkpoint` can hand
a leaf to the caller in pieces (``fill``).

:func:`restore_checkpoint` verifies before it decodes anything: the digest (one flipped bit
anywhere in the file is caught), the step in the file against the step in its name (a
checkpoint renamed into another's place), and the sidecar's step and digest against the
file's (a checkpoint from another save beside this sidecar). Every failure is a
:class:`CheckpointError` naming the file and the reason. Formats 1 (no digest) and 2 (one
msgpack map with a compressed body) still load.

The ``.msgpack`` file is the commit point: the sidecar is written first, so a visible checkpoint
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
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

FORMAT_VERSION = 3
_READABLE_FORMATS = (1, 2, 3)
_MAGIC = b"IGNTCKP3"  # format 3 files start with it; formats 1-2 are one msgpack map
_PIECE_BYTES = 64 << 20  # what a save or a restore holds of one leaf at a time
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
    _replace_atomically(path, lambda f: f.write(data))


def _replace_atomically(path: Path, write: Callable[[Any], Any], before_commit=None) -> Any:
    """``write(file)`` into a temp file beside ``path``, fsynced, then ``os.replace``d onto
    ``path`` (the commit), so readers see the old file or the whole new one; ``before_commit
    (write's result)`` runs between the two. The temp file is removed if anything fails.
    ``-> write's result``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # as open() would create it (mkstemp makes it 0600)
        with os.fdopen(fd, "wb") as f:
            result = write(f)
            f.flush()
            os.fsync(f.fileno())
        if before_commit is not None:
            before_commit(result)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return result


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


class _Digest:
    """A file being written, and the sha256 of what went into it so far."""

    def __init__(self, f):
        self.f, self.sha = f, hashlib.sha256()

    def write(self, data) -> None:
        self.sha.update(data)
        self.f.write(data)


def _bytes_of(arr: np.ndarray) -> memoryview:
    return memoryview(arr.reshape(-1).view(np.uint8))


def _leaf_pieces(arr: np.ndarray):
    """``arr``'s bytes in C order as memoryviews of at most ``_PIECE_BYTES`` each, without a
    copy of the whole leaf (a replay sliced to its filled slots is a strided view)."""
    if arr.ndim == 0:
        yield _bytes_of(np.ascontiguousarray(arr))
    elif arr.flags.c_contiguous:
        flat = _bytes_of(arr)
        for at in range(0, len(flat), _PIECE_BYTES):
            yield flat[at : at + _PIECE_BYTES]
    else:
        for row in arr:
            yield from _leaf_pieces(row)


def _write_leaf(out: _Digest, arr: np.ndarray, compress: bool) -> int:
    """Stream one leaf into ``out`` (zlib level 1 unless ``compress`` is off); ``-> bytes
    written``."""
    written = 0
    deflate = zlib.compressobj(1) if compress else None
    for piece in _leaf_pieces(arr):
        data = deflate.compress(piece) if deflate else piece
        out.write(data)
        written += len(data)
    if deflate:
        tail = deflate.flush()
        out.write(tail)
        written += len(tail)
    return written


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
    of later steps are never touched (they are not this save's predecessors). The tree and
    the metadata are checked before any file is touched, so a bad leaf or non-JSON metadata
    writes nothing. The leaves are streamed to the file one piece at a time (``compress``:
    zlib at level 1, fast; most of a replay is padding), so a save needs little memory beyond
    the tree itself, whose numpy leaves may be views. Returns the msgpack path.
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

    leaves = _flatten_state(_map_state(serialization.to_state_dict(tree), encode))
    compression = "zlib" if compress else "none"
    json.dumps(dict(metadata))  # non-JSON metadata fails here, before anything is written
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = checkpoint_path(directory, step)

    def write_body(f) -> str:
        out = _Digest(f)
        out.write(_MAGIC)
        specs: dict[str, Any] = {}
        offset = len(_MAGIC)
        for k, v in leaves.items():
            if v is None:
                specs[k] = None
                continue
            length = _write_leaf(out, v, compress)
            specs[k] = [v.dtype.name, list(v.shape), offset, length]
            offset += length
        header = serialization.msgpack_serialize(
            {"format": FORMAT_VERSION, "step": step, "compression": compression,
             "typed_keys": typed_keys, "leaves": specs}
        )  # fmt: skip
        out.write(header)
        out.write(len(header).to_bytes(8, "little"))
        digest = out.sha.digest()
        f.write(digest)
        return digest.hex()

    def write_sidecar(digest: str) -> None:  # first: the checkpoint's rename is the commit
        sidecar = {"format": FORMAT_VERSION, "step": step, "sha256": digest,
                   "compression": compression, "metadata": dict(metadata)}  # fmt: skip
        atomic_write(_sidecar_path(path), json.dumps(sidecar, indent=2, sort_keys=True).encode())

    _replace_atomically(path, write_body, before_commit=write_sidecar)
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


class _LeafStream:
    """One stored leaf's bytes, decompressed piece by piece as they are asked for."""

    def __init__(self, f, offset: int, length: int, compression: str):
        f.seek(offset)
        self.f, self.left = f, length
        self.inflate = zlib.decompressobj() if compression == "zlib" else None
        self.tail = b""  # compressed input not yet consumed
        self.ready = memoryview(b"")  # decompressed, not yet handed out

    def _more(self, want: int) -> memoryview:
        cap = min(max(want, 1), _PIECE_BYTES)
        if self.inflate is None:
            k = min(cap, self.left)
            self.left -= k
            return memoryview(self.f.read(k))
        while True:
            if not self.tail and self.left:
                k = min(_PIECE_BYTES, self.left)
                self.tail = self.f.read(k)
                self.left -= k
            out = self.inflate.decompress(self.tail, cap)
            self.tail = self.inflate.unconsumed_tail
            if out or self.inflate.eof or not (self.tail or self.left):
                return memoryview(out)

    def read_into(self, view: memoryview) -> None:
        pos, n = 0, len(view)
        while pos < n:
            if not len(self.ready):
                self.ready = self._more(n - pos)
                if not len(self.ready):
                    raise ValueError("a leaf is shorter than its header says")
            take = min(len(self.ready), n - pos)
            view[pos : pos + take] = self.ready[:take]
            self.ready = self.ready[take:]
            pos += take


class _Stored:
    """A verified checkpoint: its typed keys, its leaves' specs (flat paths) and their reads.

    Format 3 reads a leaf from the file when asked (whole, or in pieces along its first two
    axes); formats 1-2 were decoded whole when opened."""

    def __init__(self, path: Path, payload: dict[str, Any]):
        self.path, self.typed_keys = path, payload["typed_keys"]
        self.compression = payload.get("compression", "none")
        if payload["format"] == 3:
            self.arrays = None
            self.specs = {
                k: None if v is None else (jax.numpy.dtype(v[0]), tuple(v[1]), v[2], v[3])
                for k, v in payload["leaves"].items()
            }
        else:
            self.arrays = _flatten_state(payload["state"])
            self.specs = {
                k: None if v is None else (v.dtype, v.shape, None, None)
                for k, v in self.arrays.items()
            }

    def _stream(self, f, leaf: str) -> _LeafStream:
        _, _, offset, length = self.specs[leaf]
        return _LeafStream(f, offset, length, self.compression)

    def read(self, leaf: str) -> np.ndarray | None:
        if self.arrays is not None:
            return self.arrays[leaf]
        if self.specs[leaf] is None:
            return None
        dtype, shape, _, _ = self.specs[leaf]
        out = np.empty(shape, dtype)
        with open(self.path, "rb") as f:
            self._guarded(lambda: self._stream(f, leaf).read_into(_bytes_of(out)))
        return out

    def pieces(self, leaf: str):
        """``((i, j), block)`` with ``block = leaf[i, j : j + m]`` of at most
        ``_PIECE_BYTES``, in order (a leaf of fewer than 2 axes: one piece, ``((), leaf)``)."""
        dtype, shape, _, _ = self.specs[leaf]
        if len(shape) < 2:
            yield (), self.read(leaf)
            return
        row = int(np.prod(shape[2:], dtype=np.int64)) * np.dtype(dtype).itemsize
        m = max(1, _PIECE_BYTES // max(row, 1))
        blocks = [(i, j) for i in range(shape[0]) for j in range(0, shape[1], m)]
        if self.arrays is not None:
            for i, j in blocks:
                yield (i, j), self.arrays[leaf][i, j : j + m]
            return
        with open(self.path, "rb") as f:
            stream = self._stream(f, leaf)
            for i, j in blocks:
                block = np.empty((min(m, shape[1] - j), *shape[2:]), dtype)
                self._guarded(lambda b=block: stream.read_into(_bytes_of(b)))
                yield (i, j), block

    def _guarded(self, read) -> None:
        try:
            read()
        except (ValueError, zlib.error) as err:
            raise CheckpointError(f"checkpoint {self.path.name} is damaged ({err})") from err


def _verified_v3(path: Path, f, size: int) -> dict[str, Any]:
    """The header of a format-3 file after checking its sha256 trailer (the file streamed
    through the digest, not read into memory)."""
    name = path.name
    if size < len(_MAGIC) + 8 + 32:
        raise CheckpointError(f"checkpoint {name} is damaged (truncated)")
    sha, left = hashlib.sha256(), size - 32
    f.seek(0)
    while left:
        piece = f.read(min(_PIECE_BYTES, left))
        if not piece:
            raise CheckpointError(f"checkpoint {name} is damaged (truncated)")
        sha.update(piece)
        left -= len(piece)
    if sha.digest() != f.read(32):
        raise CheckpointError(f"checkpoint {name} is damaged (its sha256 does not match)")
    f.seek(size - 40)
    n = int.from_bytes(f.read(8), "little")
    f.seek(size - 40 - n)
    header = serialization.msgpack_restore(f.read(n))
    return header | {"sha256": sha.hexdigest()}


def _open_verified(path: str | os.PathLike[str]) -> _Stored:
    """The checkpoint at ``path``, after checking its digest, its step against its name and
    its sidecar; a :class:`CheckpointError` names the file and what is wrong."""
    path = Path(path)
    name = path.name
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if f.read(len(_MAGIC)) == _MAGIC:
                payload = _verified_v3(path, f, size)
            else:
                f.seek(0)
                payload = _decode_v1_v2(name, f.read())
    except OSError as err:
        raise CheckpointError(f"checkpoint {name} is unreadable ({err.strerror or err})") from err
    except CheckpointError:
        raise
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
    if payload["format"] > 1:
        sidecar = _read_sidecar(path)
        if (sidecar.get("step"), sidecar.get("sha256")) != (step, payload["sha256"]):
            raise CheckpointError(
                f"checkpoint {name} does not belong to its sidecar {_sidecar_path(path).name} "
                "(different step or sha256)"
            )
    if payload["format"] == 2:
        try:
            body = payload["body"]
            if payload.get("compression", "none") == "zlib":
                body = zlib.decompress(body)
            payload |= serialization.msgpack_restore(body)
        except Exception as err:
            raise CheckpointError(f"checkpoint {name} is damaged ({err})") from err
    return _Stored(path, payload)


def _decode_v1_v2(name: str, raw: bytes) -> Any:
    """A format 1-2 file: one msgpack map (format 2's body checked against its sha256)."""
    payload = serialization.msgpack_restore(raw)
    if isinstance(payload, dict) and payload.get("format") == 2:
        body = payload.get("body")
        if not isinstance(body, bytes) or hashlib.sha256(body).hexdigest() != payload.get("sha256"):
            raise CheckpointError(f"checkpoint {name} is damaged (its sha256 does not match)")
    return payload


def _describe(x: Any) -> str:
    return "None" if x is None else f"{x.dtype}{list(x.shape)}"


def impl_shape(key: jax.Array) -> tuple[int, ...]:
    """The trailing shape of a typed key array's raw data (``(2,)`` for threefry)."""
    return jax.eval_shape(jax.random.key_data, key).shape[key.ndim :]


def restore_checkpoint(
    path: str | os.PathLike[str],
    target_tree: PyTree,
    fill: Callable[[str, Iterator[tuple[tuple[int, ...], np.ndarray]]], Any] | None = None,
) -> PyTree:
    """Load the checkpoint at ``path`` into the structure of ``target_tree``.

    The file is verified first (a :class:`CheckpointError` if it fails). The saved tree must
    have the same leaf paths, dtypes and shapes as ``target_tree`` and the same leaves must be
    typed PRNG keys (of the same implementation); otherwise a ValueError names the first
    offending leaf path. Leaves come back as the target's kind: jax arrays (placed like the
    target leaf), numpy arrays or Python scalars; a ``ShapeDtypeStruct`` target leaf (shape
    and dtype only) comes back as a host numpy array, or, with ``fill``, as
    ``fill(leaf_path, pieces)``, ``pieces`` yielding ``((i, j), leaf[i, j : j + m])`` blocks
    of at most 64 MB in order: a caller can place a large leaf without holding it whole.
    """
    path = Path(path)
    stored = _open_verified(path)
    saved_typed: dict[str, str] = stored.typed_keys

    target_state = serialization.to_state_dict(target_tree)
    target = _flatten_state(target_state)
    missing = sorted(set(target) - set(stored.specs))
    extra = sorted(set(stored.specs) - set(target))
    if missing or extra:
        raise CheckpointError(
            f"checkpoint {path.name} does not match the target tree: "
            f"leaves missing from checkpoint {missing}, unexpected leaves in checkpoint {extra}"
        )

    def decode(leaf_path: str, t: Any) -> Any:
        spec = stored.specs[leaf_path]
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
        if (t_arr is None) != (spec is None) or (
            t_arr is not None
            and (np.dtype(t_arr.dtype) != spec[0] or tuple(t_arr.shape) != tuple(spec[1]))
        ):
            got = "None" if spec is None else f"{spec[0]}{list(spec[1])}"
            raise CheckpointError(f"{where}: checkpoint has {got}, target {_describe(t_arr)}")
        if isinstance(t, jax.ShapeDtypeStruct) and fill is not None:
            return fill(leaf_path, stored.pieces(leaf_path))
        s = stored.read(leaf_path)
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
