"""The algorithms by name: one table, ``algo name -> AlgoSpec`` (family, mixer, transform).

Every question about an algorithm's identity (which learner builds it, which critic structure
it has, whether it has a transform) is answered by its :class:`AlgoSpec`; no module parses the
name. The names:

* ``X`` (``vdn``, ``qmix``, ``qtran``): the value-based baseline with X's mixer; ``fop``: FOP;
* ``X_ignt``: IGNT-MAC with X's critic structure and the IGNT transform ``F`` (Eq. 9);
* ``X_mac``: the same actor-critic with the identity transform (the ablation that isolates
  the transform).

This module imports nothing from the package: ``config``, the algorithms and the CLI read it.
"""

from __future__ import annotations

from typing import NamedTuple

FAMILIES = ("value", "fop", "mac")
MIXERS = ("vdn", "qmix", "qtran", "fop")


class AlgoSpec(NamedTuple):
    """What an algorithm name stands for."""

    family: str  # "value" (VDN/QMIX/QTRAN), "fop" or "mac" (IGNT-MAC, any mixer)
    mixer: str  # X's critic structure: one of MIXERS
    # IGNT-MAC's transform: "config" (Config.transform decides, "ignt" by default: X_ignt),
    # "identity" (X_mac, the ablation); None for the algorithms without one
    transform: str | None


# The name is a key and nothing else: X_ignt and X_mac are spelled out from X here, once.
REGISTRY: dict[str, AlgoSpec] = {
    **{m: AlgoSpec("value", m, None) for m in ("vdn", "qmix", "qtran")},
    "fop": AlgoSpec("fop", "fop", None),
    **{f"{m}_ignt": AlgoSpec("mac", m, "config") for m in MIXERS},
    **{f"{m}_mac": AlgoSpec("mac", m, "identity") for m in MIXERS},
}
ALGOS: tuple[str, ...] = tuple(REGISTRY)


def spec(algo: str) -> AlgoSpec:
    """The spec of ``algo``; ``KeyError`` naming the valid ones for an unknown name (the
    config validates names first and raises its own ``ConfigError``)."""
    try:
        return REGISTRY[algo]
    except KeyError:
        raise KeyError(f"unknown algo {algo!r}; valid: {', '.join(ALGOS)}") from None
