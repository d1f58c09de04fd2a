"""Pure-JAX, vmappable multi-agent environments and their registry.

``envs.make("mpe:simple_spread", N=3)`` builds an environment by name. Each family module
registers its factories with :func:`register`; ``make`` imports the families lazily, so that
importing ``envs`` stays cheap.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable

from envs.core import AutoReset, Box, Discrete, Env

__all__ = ["AutoReset", "Box", "Discrete", "Env", "make", "names", "register"]

# The modules that register env families, imported on the first call to make/names.
_FAMILY_MODULES = ("envs.mpe", "envs.games", "envs.smac")
_REGISTRY: dict[str, Callable[..., Env]] = {}


def register(name: str, factory: Callable[..., Env]) -> None:
    """Register ``factory(**params) -> Env`` under ``family:name``."""
    if ":" not in name:
        raise ValueError(f"env names are 'family:name', got {name!r}")
    _REGISTRY[name] = factory


def _load_families() -> None:
    for module in _FAMILY_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as err:
            if err.name != module:  # a real import error inside the family
                raise


def names() -> list[str]:
    """All registered env names, sorted."""
    _load_families()
    return sorted(_REGISTRY)


def make(name: str, **params) -> Env:
    """Build a registered environment; unknown names or parameters raise ``ValueError``."""
    _load_families()
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; registered envs: {', '.join(sorted(_REGISTRY))}")
    factory = _REGISTRY[name]
    signature = inspect.signature(factory)
    accepts_any = any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    valid = [n for n, p in signature.parameters.items() if p.kind is not p.VAR_KEYWORD]
    unknown = sorted(set(params) - set(valid))
    if unknown and not accepts_any:
        raise ValueError(
            f"env {name!r} has no parameter(s) {', '.join(unknown)}; "
            f"valid parameters: {', '.join(valid) or '(none)'}"
        )
    return factory(**params)
