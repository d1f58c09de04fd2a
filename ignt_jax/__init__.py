"""ignt-jax: IGNT / IGTO multi-agent actor-critic and value-decomposition baselines in JAX."""

__version__ = "0.1.0"
