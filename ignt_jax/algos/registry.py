"""Algorithm names -> builders: ``X`` (value-based or FOP), ``X_ignt`` and ``X_mac``.

``X_ignt`` is IGNT-MAC with X's critic structure and the IGNT transform; ``X_mac`` is the same
actor-critic with the identity transform (the ablation that isolates the transform).
"""

from __future__ import annotations

from envs.core import Env
from ignt_jax.algos.base import Algorithm
from ignt_jax.config import Config


def make_algorithm(config: Config, env: Env) -> Algorithm:
    if config.family == "mac":
        from ignt_jax.algos.mac import make_mac

        return make_mac(config, env)
    if config.family == "fop":
        from ignt_jax.algos.fop import make_fop

        return make_fop(config, env)
    from ignt_jax.algos.value import make_value

    return make_value(config, env)
