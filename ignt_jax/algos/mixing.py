"""X's critic structure behind one call: VDN, QMIX, QTRAN's joint networks or FOP's mixer.

``JointMixer(kind)(qs, state, hidden, actions, vs) -> (q_jt, v)``:
  * ``qs [..., N]`` individual utilities, ``state [..., S]``, ``hidden [..., N, H]`` agent
    features, ``actions [..., N, A]`` one-hot or transformed actions, ``vs [..., N]`` soft
    individual values (FOP only);
  * ``v [...]`` is QTRAN's state value ``V(s)`` and zeros for the other mixers.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from ignt_jax.config import Config
from ignt_jax.nn.mixers import FOPMixer, QMixer, QTranJoint, VDNMixer

Array = jax.Array

MIXERS = ("vdn", "qmix", "qtran", "fop")


class JointMixer(nn.Module):
    kind: str
    n_agents: int
    mixing_embed_dim: int = 32
    hypernet_embed: int = 64
    qtran_hidden: int = 64
    fop_heads: int = 4

    @nn.compact
    def __call__(
        self, qs: Array, state: Array, hidden: Array, actions: Array, vs: Array | None = None
    ) -> tuple[Array, Array]:
        zeros = jnp.zeros(qs.shape[:-1], qs.dtype)
        if self.kind == "vdn":
            return VDNMixer()(qs, state), zeros
        if self.kind == "qmix":
            mixer = QMixer(self.n_agents, self.mixing_embed_dim, hypernet_embed=self.hypernet_embed)
            return mixer(qs, state), zeros
        if self.kind == "qtran":
            return QTranJoint(self.n_agents, self.qtran_hidden)(state, hidden, actions)
        if self.kind == "fop":
            if vs is None:
                raise ValueError("the FOP mixer needs the soft individual values vs")
            return FOPMixer(self.n_agents, self.fop_heads)(qs, vs, state, actions), zeros
        raise ValueError(f"unknown mixer {self.kind!r}; valid: {', '.join(MIXERS)}")


def make_joint_mixer(config: Config, n_agents: int) -> JointMixer:
    return JointMixer(
        kind=config.mixer,
        n_agents=n_agents,
        mixing_embed_dim=config.mixing_embed_dim,
        hypernet_embed=config.hypernet_embed,
        qtran_hidden=config.qtran_hidden,
        fop_heads=config.fop_heads,
    )
