"""Memory estimates before allocation (ignt_jax.training.memory) and allocation failures as errors."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from ignt_jax.cli import allocating
from ignt_jax.config import Config
from ignt_jax.training import memory
from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds
from ignt_jax.training.memory import MemoryEstimate, MemoryLimitError
from tests.test_train import TINY


def test_the_estimate_is_the_bytes_init_allocates():
    config = Config(algo="vdn", seeds=2, **TINY)
    init, _, _ = make_train(config)
    init_fn = jax.jit(vmap_seeds(init))
    shapes = jax.eval_shape(init_fn, seed_keys(config))
    est = memory.estimate(shapes, config.batch_size)
    carry = init_fn(seed_keys(config))
    buffer = sum(np.asarray(x).nbytes for x in jax.tree.leaves(carry.buffer))
    everything = sum(np.asarray(x).nbytes for x in jax.tree.leaves(carry))
    assert est.buffer == buffer
    assert est.learner == everything - buffer
    # The sampled batch: batch_size (4) of the buffer's 16 episodes, times the working factor.
    assert est.working == memory._BATCH_WORKING_FACTOR * (buffer * 4 // 16)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("8GB", 8e9), ("500M", 5e8), ("1.5g", 1.5e9), ("2GiB", 2 * 1024**3), ("1e9", 1e9), ("7", 7)],
)
def test_parse_size(text, expected):
    assert memory.parse_size(text) == int(expected)


@pytest.mark.parametrize("text", ["lots", "-1GB", "0", "inf", "nanG", "5 XB"])
def test_parse_size_refuses(text):
    with pytest.raises(ValueError):
        memory.parse_size(text)


def test_check_names_the_dominant_field():
    est = MemoryEstimate(buffer=10, learner=5_000_000_000, working=3)
    with pytest.raises(
        MemoryLimitError, match=r"about 5\.0 GB but --max-memory is 1\.0 GB: lower hidden_dim"
    ):
        memory.check(est, 1_000_000_000, "--max-memory")
    memory.check(est, None, "the free memory")  # unknown: accepted
    memory.check(est, est.total, "--max-memory")  # exactly fits


@pytest.mark.parametrize(
    "failure",
    [
        MemoryError(),
        jax.errors.JaxRuntimeError(
            "RESOURCE_EXHAUSTED: Out of memory allocating 4492800000 bytes."
        ),
    ],
)
def test_an_allocation_failure_is_a_one_line_error_naming_the_field(failure):
    def fail():
        raise failure

    est = MemoryEstimate(buffer=4_500_000_000, learner=10, working=10)
    with pytest.raises(MemoryLimitError, match=r"out of memory .*lower buffer_size") as info:
        allocating(fail, est)
    assert "\n" not in str(info.value)


def test_other_runtime_errors_pass_through():
    def fail():
        raise jax.errors.JaxRuntimeError("INTERNAL: something else")

    with pytest.raises(jax.errors.JaxRuntimeError, match="INTERNAL"):
        allocating(fail, MemoryEstimate(1, 1, 1))
