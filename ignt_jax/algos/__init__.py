"""Algorithms: each builds an :class:`ignt_jax.algos.base.Algorithm` from a config and an env.

:func:`make_algorithm` (``ignt_jax.algos.build``) picks the builder from the registry's spec:
``value.py`` (VDN, QMIX, QTRAN), ``fop.py`` (FOP) or ``mac.py`` (IGNT-MAC, ``X_ignt``/``X_mac``).
"""

from ignt_jax.algos.build import make_algorithm

__all__ = ["make_algorithm"]
