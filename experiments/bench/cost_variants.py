"""The variants that price IGNT-MAC's parts against X, shared by ``mac_cost.py`` (their
training chunks, timed) and ``update_cost.py`` (their updates, counted and timed).

X itself; the actor-critic without the transform (X_mac), its actors on their own recurrent
network or on the critic's (``actor_torso``); X_ignt at the default transform width and at a
narrower one, with separate g/h trunks or a shared one (``transform_trunk``), and with the
critic's torso.
"""

from __future__ import annotations

from typing import Any


def cost_variants(x: str, estimator: str, narrow: int) -> dict[str, tuple[str, dict[str, Any]]]:
    """``name -> (algo, config overrides)`` for X = ``x`` (vdn, qmix, qtran or fop); the
    IGNT-MAC forms train their actors with ``estimator``, the narrow ones at width ``narrow``."""
    est = {"actor_estimator": estimator}
    width = {"transform_hidden": narrow}
    shared = width | {"transform_trunk": "shared"}
    torso = {"actor_torso": "critic"}
    return {
        x: (x, {}),
        f"{x}_mac": (f"{x}_mac", est),
        f"{x}_mac:critic-torso": (f"{x}_mac", est | torso),
        f"{x}_ignt": (f"{x}_ignt", est),
        f"{x}_ignt:width{narrow}": (f"{x}_ignt", est | width),
        f"{x}_ignt:shared,width{narrow}": (f"{x}_ignt", est | shared),
        f"{x}_ignt:critic-torso": (f"{x}_ignt", est | torso),
        f"{x}_ignt:critic-torso,shared,width{narrow}": (f"{x}_ignt", est | shared | torso),
    }
