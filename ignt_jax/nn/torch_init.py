"""PyTorch's default initialisation, applied to a flax parameter tree.

The reference implementations (PyMARL, the FOP release) train from PyTorch's defaults, which
differ from flax's (LeCun normal kernels, zero biases):

* ``nn.Linear``: kernel and bias ``U(±1/sqrt(fan_in))`` (PyTorch ``torch/nn/modules/linear.py``,
  ``Linear.reset_parameters``: ``kaiming_uniform_(a=sqrt(5))`` gives that bound).
* ``nn.GRUCell``: every weight and bias ``U(±1/sqrt(hidden))`` (``torch/nn/modules/rnn.py``,
  ``RNNCellBase.reset_parameters``). PyTorch's reset and update gates carry two biases,
  ``b_i* + b_h*``; flax's ``GRUCell`` has one (``ir``/``iz``), so it gets the sum of two draws,
  the same distribution. The candidate gate's ``b_in`` and ``b_hn`` are both there in flax.

:func:`torch_reinit` redraws every ``Dense`` (any dict holding a ``kernel`` of rank >= 2, with
``fan_in = kernel.shape[-2]``, so stacked critics ``[C, in, out]`` work) and every ``GRUCell``
of a tree; subtrees named in ``skip`` (IGNT's transform, whose near-identity start is its own)
keep their initialisation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

Array = jax.Array

_GRU_GATES = frozenset({"ir", "iz", "in", "hr", "hz", "hn"})


def _uniform(key: Array, like: Array, bound: float) -> Array:
    return jax.random.uniform(key, like.shape, like.dtype, -bound, bound)


def _dense(key: Array, layer: Mapping[str, Array]) -> dict[str, Array]:
    bound = 1.0 / float(layer["kernel"].shape[-2]) ** 0.5
    keys = jax.random.split(key, len(layer))
    return {
        name: _uniform(k, value, bound) for k, (name, value) in zip(keys, sorted(layer.items()))
    }


def _gru(key: Array, cell: Mapping[str, Mapping[str, Array]]) -> dict[str, dict[str, Array]]:
    bound = 1.0 / float(cell["hr"]["kernel"].shape[-1]) ** 0.5
    out: dict[str, dict[str, Array]] = {}
    for k, gate in zip(jax.random.split(key, len(_GRU_GATES)), sorted(_GRU_GATES)):
        k_kernel, k_bias, k_bias_h = jax.random.split(k, 3)
        out[gate] = {"kernel": _uniform(k_kernel, cell[gate]["kernel"], bound)}
        if "bias" in cell[gate]:
            bias = _uniform(k_bias, cell[gate]["bias"], bound)
            if gate in ("ir", "iz"):  # b_i* + b_h*: two PyTorch biases in one flax bias
                bias = bias + _uniform(k_bias_h, cell[gate]["bias"], bound)
            out[gate]["bias"] = bias
    return out


def torch_reinit(params: Any, key: Array, skip: tuple[str, ...] = ("transform",)) -> Any:
    """``params`` with every Dense and GRUCell redrawn as PyTorch initialises them (see the
    module docstring); leaves outside such layers, and subtrees whose name is in ``skip``, are
    returned unchanged. Deterministic in ``key``; each layer gets a key folded from its path."""

    def walk(node: Any, path: str) -> Any:
        if not isinstance(node, Mapping):
            return node
        layer_key = jax.random.fold_in(key, _path_hash(path))
        if set(node) >= _GRU_GATES:
            return _gru(layer_key, node)
        kernel = node.get("kernel")
        if kernel is not None and jnp.ndim(kernel) >= 2:
            return _dense(layer_key, node)
        return {
            name: child if name in skip else walk(child, f"{path}/{name}")
            for name, child in node.items()
        }

    return walk(params, "")


def _path_hash(path: str) -> int:
    """A stable 31-bit hash of a parameter path (Python's ``hash`` is salted per process)."""
    h = 0
    for ch in path.encode():
        h = (h * 131 + ch) % (2**31 - 1)
    return h
