"""PyTorch's default initialisation (``ignt_jax.nn.torch_init``) as the references start.

Bounds from PyTorch: ``nn.Linear`` kernel and bias ``U(±1/sqrt(fan_in))``
(``torch/nn/modules/linear.py``, ``reset_parameters``), ``nn.GRUCell`` every parameter
``U(±1/sqrt(hidden))`` (``torch/nn/modules/rnn.py``, ``RNNCellBase.reset_parameters``), with the
reset and update gates' two biases summed into flax's one.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from ignt_jax.algos import make_algorithm
from ignt_jax.config import Config
from ignt_jax.nn.torch_init import torch_reinit


def _uniform_ok(x, bound):
    """Inside ±bound and with a uniform's variance bound²/3 (to 15% for large tensors)."""
    x = np.asarray(x, np.float64).ravel()
    assert np.abs(x).max() <= bound + 1e-7
    if x.size >= 256:
        assert abs(x.var() / (bound**2 / 3) - 1) < 0.15


def _layers(tree, path=""):
    if isinstance(tree, dict):
        if "kernel" in tree or {"ir", "hr"} <= set(tree):
            yield path, tree
            if "kernel" in tree:
                return
        for k, v in tree.items():
            if not ({"ir", "hr"} <= set(tree) and k in ("ir", "iz", "in", "hr", "hz", "hn")):
                yield from _layers(v, f"{path}/{k}")


@pytest.mark.parametrize("algo", ["qmix", "qtran", "vdn_ignt", "fop"])
def test_every_network_starts_as_pytorch(algo):
    config = Config(algo=algo, env="mpe:cooperative_navigation")
    env = envs.make(config.env)
    params = make_algorithm(config, env).init(jax.random.PRNGKey(0)).params
    seen = 0
    for path, layer in _layers(params):
        if "/transform" in path:
            continue
        if "kernel" in layer:
            bound = 1.0 / np.sqrt(layer["kernel"].shape[-2])
            _uniform_ok(layer["kernel"], bound)
            if "bias" in layer:
                _uniform_ok(layer["bias"], bound)
        else:  # a GRU cell
            bound = 1.0 / np.sqrt(layer["hr"]["kernel"].shape[-1])
            for gate in ("ir", "iz", "in", "hr", "hz", "hn"):
                _uniform_ok(layer[gate]["kernel"], bound)
            _uniform_ok(layer["in"]["bias"], bound)
            _uniform_ok(layer["hn"]["bias"], bound)
            for gate in ("ir", "iz"):  # b_i + b_h: a sum of two uniforms, variance 2b²/3
                b = np.asarray(layer[gate]["bias"], np.float64)
                assert np.abs(b).max() <= 2 * bound
                assert np.any(b != 0)
        seen += 1
    assert seen >= 4


def test_flax_option_keeps_flax_init_and_transform_keeps_its_own():
    config = Config(algo="vdn_ignt", env="mpe:cooperative_navigation", init="flax")
    env = envs.make(config.env)
    params = make_algorithm(config, env).init(jax.random.PRNGKey(0)).params
    assert float(jnp.abs(params["actor"]["params"]["embed"]["bias"]).max()) == 0.0  # flax: zeros
    redrawn = torch_reinit(params, jax.random.PRNGKey(1))
    chex_equal = jax.tree.map(
        lambda a, b: bool(jnp.all(a == b)),
        redrawn["critic"]["transform"],
        params["critic"]["transform"],
    )
    assert all(jax.tree.leaves(chex_equal))
    assert float(jnp.abs(redrawn["actor"]["params"]["embed"]["bias"]).max()) > 0.0
