"""Algorithms: each builds an :class:`ignt_jax.algos.base.Algorithm` from a config and an env."""
