"""Value mixers (VDN, QMIX, QTRAN-base, FOP) and the soft value (docs/design.md §6.2).

Every module broadcasts over any leading batch dims ``...`` (time, batch, seeds), so that one
call mixes a whole ``[T, B, ...]`` batch. Individual utilities enter as ``qs [..., N]``; in the
X+IGNT variants they are the utilities at the *transformed* actions ``Q_i(τ_i, ũ_i)``, and the
action inputs of QTRAN / FOP are then the transformed action vectors ``ũ`` instead of one-hots.

References matched (layer sizes, activations, stop-gradients):
  * QMIX: PyMARL ``src/modules/mixers/qmix.py`` (``hypernet_layers`` 1 or 2).
  * QTRAN-base: PyMARL ``src/modules/mixers/qtran.py`` (arch ``qtran_paper``, network size
    ``small``) and ``src/learners/qtran_learner.py`` (the three losses).
  * FOP: the FOP release (github.com/liyheng/FOP, ``src/modules/mixers/fop.py`` at its last
    commit, and ``src/learners/fop_learner.py`` for the soft values).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from ignt_jax.nn.networks import ConcatDense

Array = jax.Array


class VDNMixer(nn.Module):
    """VDN: ``Q_tot = Σ_i Q_i``; ``qs [..., N]``, ``state`` ignored ``-> [...]``."""

    @nn.compact
    def __call__(self, qs: Array, state: Array | None = None) -> Array:
        del state
        return jnp.sum(qs, axis=-1)


class QMixer(nn.Module):
    """QMIX (PyMARL): a monotonic mixing network whose weights come from hypernetworks of ``s``.

    ``hidden = elu(qs · |W1(s)| + b1(s))``, ``Q_tot = hidden · |W_final(s)| + V(s)`` with
    ``W1, W_final``: ``Dense(hypernet_embed) → ReLU → Dense`` (``hypernet_layers=2``) or one
    ``Dense`` (``hypernet_layers=1``), ``b1``: one ``Dense``, ``V``: ``Dense(embed) → ReLU →
    Dense(1)`` (PyTorch's initialisation comes from ``ignt_jax.nn.torch_init``, as for every
    network of a PyTorch reference). ``|·|`` makes
    ``∂Q_tot/∂Q_i ≥ 0`` (monotonicity, the IGM sufficient condition).
    ``qs [..., N]``, ``state [..., S]`` (its leading dims broadcast against ``qs``'s) ``-> [...]``.
    """

    n_agents: int
    embed_dim: int = 32
    hypernet_layers: int = 2
    hypernet_embed: int = 64

    def _hypernet(self, state: Array, out: int, name: str) -> Array:
        if self.hypernet_layers == 1:
            return nn.Dense(out, name=name)(state)
        if self.hypernet_layers == 2:
            h = nn.relu(nn.Dense(self.hypernet_embed, name=f"{name}_0")(state))
            return nn.Dense(out, name=f"{name}_1")(h)
        raise ValueError(f"QMixer: hypernet_layers must be 1 or 2, got {self.hypernet_layers}")

    @nn.compact
    def __call__(self, qs: Array, state: Array) -> Array:
        n, e = self.n_agents, self.embed_dim
        if qs.shape[-1] != n:
            raise ValueError(f"QMixer expects qs [..., {n}], got {qs.shape}")
        # The hypernetworks run on ``state`` as given and their outputs broadcast against
        # ``qs``: a state shared by many joint actions (``[..., 1, 1, S]`` against the actor's
        # alternatives ``qs [..., N, A, N]``) is put through them once, not once per action.
        w1 = jnp.abs(self._hypernet(state, n * e, "hyper_w_1")).reshape(*state.shape[:-1], n, e)
        b1 = nn.Dense(e, name="hyper_b_1")(state)
        hidden = nn.elu(jnp.einsum("...n,...ne->...e", qs, w1) + b1)
        w_final = jnp.abs(self._hypernet(state, e, "hyper_w_final"))
        v = nn.Dense(1, name="V_1")(nn.relu(nn.Dense(e, name="V_0")(state)))[..., 0]
        return jnp.sum(hidden * w_final, axis=-1) + v


def _mlp(x: Array, widths: tuple[int, ...], name: str) -> Array:
    """``Dense → ReLU → ... → Dense`` (no activation after the last layer)."""
    for k, w in enumerate(widths):
        x = nn.Dense(w, name=f"{name}_{k}")(x)
        if k < len(widths) - 1:
            x = nn.relu(x)
    return x


class QTranJoint(nn.Module):
    """QTRAN-base's joint networks (PyMARL ``QTranBase``, arch ``qtran_paper``, size ``small``).

    Each agent's ``(h_i ‖ a_i)`` is encoded by ``Dense(H+A) → ReLU → Dense(H+A)`` and the codes
    are summed over agents; ``Q_jt = MLP(s ‖ Σ_i code_i)`` and ``V`` are ``Dense(hidden) → ReLU →
    Dense(hidden) → ReLU → Dense(1)``. ``v_input="state"`` (default) is PyMARL's ``V(s)``;
    ``"state_hidden"`` is the QTRAN paper's variant ``V(s ‖ Σ_i enc(h_i))`` (own encoder
    ``Dense(H) → ReLU → Dense(H)``). Actions may be one-hot or continuous (the transformed ũ).

    ``state [..., S]``, ``agent_hidden [..., N, H]``, ``actions [..., N, A] -> (q_jt [...],
    v [...])``.
    """

    n_agents: int
    hidden: int = 64
    v_input: str = "state"

    @nn.compact
    def __call__(self, state: Array, agent_hidden: Array, actions: Array) -> tuple[Array, Array]:
        if self.v_input not in ("state", "state_hidden"):
            raise ValueError(
                f"QTranJoint: v_input must be 'state' or 'state_hidden', got {self.v_input!r}"
            )
        if agent_hidden.shape[-2] != self.n_agents or actions.shape[-2] != self.n_agents:
            raise ValueError(
                f"QTranJoint expects agent_hidden [..., {self.n_agents}, H] and actions "
                f"[..., {self.n_agents}, A], got {agent_hidden.shape}, {actions.shape}"
            )
        lead = jnp.broadcast_shapes(state.shape[:-1], agent_hidden.shape[:-2], actions.shape[:-2])
        actions = jnp.asarray(actions, state.dtype)
        # The first layers of the encoding and of Q_jt take their concatenated inputs as split
        # matmuls (ConcatDense, the same parameters as one Dense): hidden states and states
        # shared by many joint actions (the actor's alternatives) are multiplied once, not once
        # per joint action.
        width = agent_hidden.shape[-1] + actions.shape[-1]
        code = nn.relu(ConcatDense(width, name="action_encoding_0")(agent_hidden, actions))
        code = nn.Dense(width, name="action_encoding_1")(code).sum(axis=-2)
        q_jt = nn.relu(ConcatDense(self.hidden, name="Q_0")(state, code))
        q_jt = nn.Dense(1, name="Q_2")(nn.relu(nn.Dense(self.hidden, name="Q_1")(q_jt)))
        v_in = state  # V(s) runs on the state as given: once per state, not once per joint action
        if self.v_input == "state_hidden":
            h = agent_hidden.shape[-1]
            step = jnp.broadcast_shapes(state.shape[:-1], agent_hidden.shape[:-2])
            hidden_code = _mlp(agent_hidden, (h, h), "hidden_encoding").sum(-2)
            v_in = jnp.concatenate(
                [
                    jnp.broadcast_to(state, (*step, state.shape[-1])),
                    jnp.broadcast_to(hidden_code, (*step, h)),
                ],
                -1,
            )
        v = _mlp(v_in, (self.hidden, self.hidden, 1), "V")
        return q_jt[..., 0], jnp.broadcast_to(v[..., 0], lead)


class FOPMixer(nn.Module):
    """FOP's mixer, as in the FOP release (liyheng/FOP ``FOPMixer``, last commit)::

        Q_tot = Σ_i (λ_i(s, u) - 1) · sg(Q_i - V_i) + Σ_i Q_i + V(s)
              = Σ_i λ_i (Q_i - V_i) + Σ_i V_i + V(s)          (in value; docs/design.md §6.2)
        λ_i(s, u) = Σ_h (|k_h(s)| + 1e-10) · σ(a_h(s))_i · σ(b_h(s ‖ u))_i   ≥ 0

    with ``k_h: Dense(1)``, ``a_h: Dense(N)``, ``b_h: Dense(N)`` per head (``u`` the flattened
    joint action, one-hot or the transformed ũ), ``V(s) = Dense(embed) → ReLU → Dense(1)``.
    Gradients follow the release: the advantage is detached (``sg``), so ``∂Q_tot/∂Q_i = 1``,
    ``λ`` learns from the detached advantage, and ``V_i`` gets no gradient through the mixer.

    ``qs [..., N]`` (chosen ``Q_i``), ``vs [..., N]`` (``V_i = α logsumexp(Q_i/α)``, see
    :func:`soft_value`), ``state [..., S]``, ``actions [..., N, A] -> q_tot [...]``.
    """

    n_agents: int
    n_heads: int = 4
    embed_dim: int = 32

    def setup(self):
        n, h = self.n_agents, self.n_heads
        self.keys = nn.Dense(h)
        self.agents = nn.Dense(h * n)
        self.action_sel = ConcatDense(h * n)  # Dense(s ‖ u), s multiplied once per state
        self.v_0 = nn.Dense(self.embed_dim)
        self.v_1 = nn.Dense(1)

    def lambda_weights(self, state: Array, actions: Array) -> Array:
        """``λ(s, u) [..., N]``, non-negative (Σ over heads of |key|·σ·σ)."""
        n, h = self.n_agents, self.n_heads
        lead = jnp.broadcast_shapes(state.shape[:-1], actions.shape[:-2])
        # Every head runs on ``state`` as given (once per state, however many joint actions
        # share it); the action selector adds its action part per joint action.
        key = jnp.abs(self.keys(state))[..., :, None] + 1e-10  # [..., h, 1]
        agents = nn.sigmoid(self.agents(state)).reshape(*state.shape[:-1], h, n)
        flat = actions.reshape(*actions.shape[:-2], -1).astype(state.dtype)
        action = nn.sigmoid(self.action_sel(state, flat)).reshape(*lead, h, n)
        return jnp.sum(key * agents * action, axis=-2)

    def state_value(self, state: Array) -> Array:
        """``V(s) [...]``."""
        return self.v_1(nn.relu(self.v_0(state)))[..., 0]

    def __call__(self, qs: Array, vs: Array, state: Array, actions: Array) -> Array:
        if qs.shape[-1] != self.n_agents or vs.shape[-1] != self.n_agents:
            raise ValueError(
                f"FOPMixer expects qs, vs [..., {self.n_agents}], got {qs.shape}, {vs.shape}"
            )
        lam = self.lambda_weights(state, actions)
        adv = jax.lax.stop_gradient(qs - vs)
        return jnp.sum((lam - 1.0) * adv, axis=-1) + jnp.sum(qs, axis=-1) + self.state_value(state)


def soft_value(q: Array, alpha: float | Array, avail: Array | None = None) -> Array:
    """``V = α logsumexp(Q/α)`` over the available actions: ``q [..., A] -> [...]``.

    The soft (maximum-entropy) value of FOP's individual critics, ``V_i = α log Σ_a exp(Q_i/α)``.
    The FOP release sums over every action; here unavailable actions are excluded (their ``Q``
    is meaningless). A row with no available action (padding) gives 0.
    """
    q = jnp.asarray(q)
    if avail is None:
        return alpha * jax.nn.logsumexp(q / alpha, axis=-1)
    avail = jnp.asarray(avail, bool)
    some = jnp.any(avail, axis=-1)
    safe = avail | ~some[..., None]  # keeps the gradient finite on empty rows
    value = alpha * jax.nn.logsumexp(jnp.where(safe, q / alpha, -jnp.inf), axis=-1)
    return jnp.where(some, value, 0.0)
