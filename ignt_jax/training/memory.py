"""Memory a run needs, estimated before anything is allocated, and the memory there is.

:func:`estimate` sizes the training carry from ``jax.eval_shape`` of the vmapped ``init`` (no
array is allocated): the replay buffer (``buffer_size`` episodes per seed) and the learner
(parameters, targets and optimiser state, which grow with ``hidden_dim``), plus a rough working
set of one update (the sampled batch and its activations). Once the chunk is compiled,
XLA's own figure for its temporaries replaces the rough one (:func:`with_compiled`).
:func:`check` refuses a run whose estimate exceeds the limit with a one-line message naming the
field that dominates. The limit is ``--max-memory`` or what the device has free:
``memory_stats`` on an accelerator, ``MemAvailable`` (and any cgroup limit) on the CPU.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

# Activations and gradients of an update: a few times its sampled batch (a rough bound; the
# compiled chunk's own figure replaces it before anything is allocated).
_BATCH_WORKING_FACTOR = 4
_UNITS = {"": 1, "b": 1, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12}


class MemoryLimitError(RuntimeError):
    """A run that would not fit in memory (or failed to allocate); the message names why."""


class MemoryEstimate(NamedTuple):
    """Bytes a run needs, by part."""

    buffer: int  # the replay buffers of every seed
    learner: int  # parameters, target parameters and optimiser state of every seed
    working: int  # one chunk's temporaries (rough before compiling, XLA's after)

    @property
    def total(self) -> int:
        return self.buffer + self.learner + self.working


def tree_bytes(tree: Any) -> int:
    """Bytes of every leaf of ``tree`` (arrays or ``ShapeDtypeStruct``s)."""
    total = 0
    for x in jax.tree.leaves(tree):
        dtype = x.dtype
        if jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
            itemsize = 8  # a threefry key's two uint32 words
        else:
            itemsize = np.dtype(dtype).itemsize
        total += math.prod(x.shape) * itemsize
    return total


def estimate(carry_shapes: Any, batch_size: int) -> MemoryEstimate:
    """The estimate for a carry shaped like ``carry_shapes`` (``jax.eval_shape`` of the
    vmapped ``init``: ``TrainCarry`` with ``[S, ...]`` leaves, buffer ``[S, capacity, ...]``)."""
    buffer = tree_bytes(carry_shapes.buffer)
    capacity = carry_shapes.buffer.data.reward.shape[1]
    batch = buffer * min(batch_size, capacity) // max(capacity, 1)
    return MemoryEstimate(
        buffer=buffer,
        learner=tree_bytes(carry_shapes) - buffer,
        working=_BATCH_WORKING_FACTOR * batch,
    )


def compiled_temp_bytes(compiled: Any) -> int | None:
    """A compiled executable's temporary buffers in bytes (its ``memory_analysis``), or None
    where the backend reports none."""
    try:
        return int(compiled.memory_analysis().temp_size_in_bytes)
    except (AttributeError, NotImplementedError, TypeError, jax.errors.JaxRuntimeError):
        return None


def with_compiled(est: MemoryEstimate, compiled: Any) -> MemoryEstimate:
    """``est`` with the working set from a compiled chunk's ``memory_analysis`` (its
    temporaries), where the backend reports one."""
    temp = compiled_temp_bytes(compiled)
    return est if temp is None else est._replace(working=temp)


def _cgroup_limit() -> int | None:
    """Bytes left under this process's cgroup (v2) memory limit, if it has one."""
    base = Path("/sys/fs/cgroup")
    try:
        limit = (base / "memory.max").read_text().strip()
        used = int((base / "memory.current").read_text().strip())
    except (OSError, ValueError):
        return None
    return None if limit == "max" else max(int(limit) - used, 0)


def _mem_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def available_bytes(device: Any | None = None) -> int | None:
    """Free memory of ``device`` (default: the first device), None where it cannot be told."""
    device = device if device is not None else jax.devices()[0]
    try:
        stats = device.memory_stats()
    except (AttributeError, NotImplementedError, jax.errors.JaxRuntimeError):
        stats = None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    found = [b for b in (_mem_available(), _cgroup_limit()) if b is not None]
    return min(found) if found else None


def parse_size(text: str) -> int:
    """``"2GB"``, ``"500M"``, ``"1.5g"`` or a plain number of bytes ``-> bytes`` (ValueError
    for anything else, and for sizes that are not positive and finite)."""
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*([kKmMgGtT]?)(i?[bB])?\s*", text)
    if not m:
        raise ValueError(f"{text!r} is not a size (e.g. 8GB, 500M, 1e9)")
    try:
        value = float(m.group(1))
    except ValueError:
        raise ValueError(f"{text!r} is not a size (e.g. 8GB, 500M, 1e9)") from None
    scale = _UNITS[m.group(2).lower()]
    if m.group(3) and m.group(3).lower() == "ib" and scale > 1:
        scale = 1024 ** ("kmgt".index(m.group(2).lower()) + 1)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{text!r} is not a positive size")
    return int(value * scale)


def human(n: float) -> str:
    """``1234567 -> "1.2 MB"`` (decimal units)."""
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} PB"


def advice(est: MemoryEstimate) -> str:
    """``"lower FIELD (each part's size)"``: the field that sizes the largest part."""
    parts = {
        "buffer_size (the replay buffer)": est.buffer,
        "hidden_dim (parameters and optimiser state)": est.learner,
        "batch_size (one update's working set)": est.working,
    }
    field = max(parts, key=parts.get).split(" ")[0]
    return f"lower {field} ({', '.join(f'{name} {human(b)}' for name, b in parts.items())})"


def check(est: MemoryEstimate, limit: int | None, source: str) -> None:
    """Raise :class:`MemoryLimitError` when ``est.total`` exceeds ``limit`` (None: unknown,
    accepted). The message names the dominant part's field and every part's size."""
    if limit is None or est.total <= limit:
        return
    raise MemoryLimitError(
        f"the run needs about {human(est.total)} but {source} is {human(limit)}: {advice(est)}"
    )


def is_allocation_failure(err: BaseException) -> bool:
    """Whether ``err`` is an out-of-memory failure of XLA or of the host."""
    if isinstance(err, MemoryError):
        return True
    text = str(err)
    return isinstance(err, jax.errors.JaxRuntimeError) and (
        "RESOURCE_EXHAUSTED" in text or "Out of memory" in text or "out of memory" in text
    )
