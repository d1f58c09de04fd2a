"""An algorithm from its config: the builder of the family that the registry's spec names
(``Config.family``, :mod:`ignt_jax.registry`): ``value``, ``fop`` or ``mac``.

The families' modules are imported on demand, so building one compiles none of the others.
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
