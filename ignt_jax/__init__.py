"""ignt-jax: IGNT / IGTO multi-agent actor-critic and value-decomposition baselines in JAX.

The public API, importable from here (each name is imported on first use, so importing the
package starts no JAX backend and compiles nothing)::

    from ignt_jax import Config, preset, train_seeds, make_train, load_policy

Layers (docs/design.md, "Layout"; ``tests/test_layering.py`` enforces the direction):
``registry`` and ``config`` at the bottom, ``nn`` (maths), ``algos`` (learners), ``io``
(host files), ``training`` (rollouts, replay, the compiled loop), and the programs on top:
``cli`` (``python -m ignt_jax.train``), ``evaluate``, ``plot``, ``policy``, ``episode_gif``.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> the module that defines it
_API = {
    "Config": "ignt_jax.config",
    "ConfigError": "ignt_jax.config",
    "preset": "ignt_jax.config",
    "ALGOS": "ignt_jax.registry",
    "spec": "ignt_jax.registry",
    "make_algorithm": "ignt_jax.algos",
    "make_train": "ignt_jax.training.loop",
    "train_seeds": "ignt_jax.training.loop",
    "load_policy": "ignt_jax.policy",
    "Policy": "ignt_jax.policy",
    "run": "ignt_jax.cli",
}

__all__ = [*_API, "__version__"]


def __getattr__(name: str) -> Any:
    if name not in _API:
        raise AttributeError(f"module 'ignt_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(_API[name]), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
