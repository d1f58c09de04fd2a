"""Seed sweeps across devices and hosts.

Within a process the seed axis of the carry is vmapped and, when there are several devices,
sharded over them with ``jax.sharding`` (one mesh axis, ``seed``): XLA then runs each device's
seeds on that device with no communication, since nothing is averaged across seeds (except,
with ``length_buckets > 1``, one integer per update: the longest episode over the seeds).

Across hosts, each process runs its own contiguous block of seeds (``process_seeds``) after
``jax.distributed.initialize``; the blocks are independent, so hosts write their own rows.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def seed_sharding(n_seeds: int, devices: list | None = None) -> NamedSharding | None:
    """A sharding of a leading seed axis over as many local devices as divide ``n_seeds``."""
    devices = list(devices if devices is not None else jax.local_devices())
    usable = max(d for d in range(1, len(devices) + 1) if n_seeds % d == 0)
    if usable == 1:
        return None
    mesh = Mesh(np.array(devices[:usable]), ("seed",))
    return NamedSharding(mesh, PartitionSpec("seed"))


def shard_seeds(tree, sharding: NamedSharding | None):
    """Place every leaf (leading axis = seeds) according to ``sharding`` (no-op for None)."""
    if sharding is None:
        return tree
    return jax.device_put(tree, sharding)


def process_seeds(first_seed: int, seeds_per_process: int, process_id: int) -> list[int]:
    """The seeds host ``process_id`` runs: a contiguous block, disjoint across hosts."""
    start = first_seed + process_id * seeds_per_process
    return list(range(start, start + seeds_per_process))
