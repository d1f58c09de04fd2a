"""The Individual-Global Normalized Transformation (IGNT), paper Definition 2 / Eq. 8.

A joint action ``u = [u_1; ...; u_N]`` (``u_i`` in ``R^d``) is mapped to ``ũ = F(u)`` by a
sequence of bijections ``f_1 ... f_N`` (repeated over ``passes`` passes). Bijection ``f_i``
changes slot ``i`` only::

    c_i = [ũ_1 .. ũ_{i-1}, u_{i+1} .. u_N]        # the other slots as they are now (‖ cond)
    s_i = g_i(c_i) - mean(g_i(c_i))                # Eq. 8: the mean is log F_i, the normaliser
    t_i = h_i(c_i)
    ũ_i = u_i ⊙ exp(s_i) + t_i                     # Eq. 8

Each bijection is triangular with diagonal ``exp(s_i)`` on slot ``i`` and ones elsewhere, so its
Jacobian determinant is ``exp(Σ s_i) = 1`` exactly (Theorem 1, Proposition 1) whatever ``g_i``,
``h_i`` and the optional global-state conditioning ``cond`` are: ``π_jt(ũ|τ) = Π_i π_i(u_i|τ_i)``
(Eq. 5). ``log_det`` is still computed honestly as ``Σ s_i`` (0 up to float rounding), so callers
can assert it. With ``d = 1`` the scale is ``exp(0) = 1`` and the layer is a pure shift.

``g_i`` and ``h_i`` are separate MLPs per (pass, agent): ``in -> hidden -> hidden -> d`` with
tanh. Their weights are stacked (``[passes, N, 2, ...]``, the axis of size 2 being ``g`` / ``h``).
With ``shared_trunk`` they share the two hidden layers and keep their own output layers (one
network with outputs ``s`` and ``t``, as RealNVP's coupling layers compute them): half the
multiplies per bijection, and the determinant stays 1 (``g`` is still centred). The sequence
of bijections runs under one ``lax.scan``, so compile time does not grow with ``N * passes``.
Initialisation: hidden layers LeCun-normal, the **output layers zero**, so ``F`` starts as the
exact identity (the X+IGNT critic starts equal to X's) and training moves it away; gradients
reach the output layers at once (as in Glow's / RealNVP's zero-initialised couplings).
For the paper's "wider than their input" choose ``hidden >= (N - 1) * d + cond_dim``.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array

ORDERS = ("forward", "reverse", "alternate")


def agent_sequence(n_agents: int, passes: int, order: str) -> tuple[np.ndarray, np.ndarray]:
    """The bijections in application order: ``(pass_index [P*N], agent_index [P*N])``.

    ``forward``: agents ``0..N-1`` in every pass; ``reverse``: ``N-1..0``; ``alternate``:
    forward on even passes, reverse on odd ones.
    """
    if order not in ORDERS:
        raise ValueError(f"IGNT order must be one of {ORDERS}, got {order!r}")
    if n_agents < 1 or passes < 1:
        raise ValueError(f"IGNT needs n_agents >= 1 and passes >= 1, got {n_agents}, {passes}")
    fwd = np.arange(n_agents)
    seqs = []
    for p in range(passes):
        rev = order == "reverse" or (order == "alternate" and p % 2 == 1)
        seqs.append(fwd[::-1] if rev else fwd)
    agents = np.concatenate(seqs).astype(np.int32)
    pass_idx = np.repeat(np.arange(passes), n_agents).astype(np.int32)
    return pass_idx, agents


def default_hidden(n_agents: int, action_dim: int, cond_dim: int = 0, minimum: int = 64) -> int:
    """The narrowest power of two wider than ``g_i``/``h_i``'s input, and at least ``minimum``.

    Their input is the other agents' actions and the condition: ``(N - 1) * d + cond_dim``
    (docs/design.md, "g and h wider than their input"): 64 on MPE's tasks, 128 on smac:8m
    (7 x 14 = 98) and 1c3s5z (8 x 15), 256 on MMM2 (9 x 18).
    """
    width = (n_agents - 1) * action_dim + cond_dim
    return max(minimum, 1 << width.bit_length())


def others_index(n_agents: int) -> np.ndarray:
    """``[N, N-1]``: row ``i`` lists the slots other than ``i`` (the inputs of ``f_i``)."""
    return np.array(
        [[j for j in range(n_agents) if j != i] for i in range(n_agents)], dtype=np.int32
    ).reshape(n_agents, n_agents - 1)


def _mlp_pair(w: dict[str, Array], x: Array, extra: Array | None = None) -> tuple[Array, Array]:
    """``g(x), h(x)`` for one bijection: ``x [..., in] -> ([..., d], [..., d])``.

    Separate trunks (``w1 [2, in, H]``): the two first layers share their input, so they run as
    one ``[in, 2·H]`` matmul; the later layers are two plain matmuls (batched einsums over the
    g/h axis are about 2x slower on CPU). A shared trunk (``w1 [1, in, H]``, ``w2 [1, H, H]``)
    runs once and its two output layers read the same features. ``extra [..., trunks·H]``
    (broadcasting against ``x``'s leading dims) is added to the first layer's pre-activation:
    the conditioning's part of it, computed apart.
    """
    trunks, hidden = w["w1"].shape[0], w["w1"].shape[-1]
    pre = x @ jnp.concatenate(list(w["w1"]), axis=-1) + jnp.concatenate(list(w["b1"]), axis=-1)
    z = jnp.tanh(pre if extra is None else pre + extra)
    feats = [jnp.tanh(z[..., k * hidden : (k + 1) * hidden] @ w["w2"][k] + w["b2"][k])
             for k in range(trunks)]  # fmt: skip
    g = feats[0] @ w["w3"][0] + w["b3"][0]
    t = feats[-1] @ w["w3"][1] + w["b3"][1]
    return g, t


def _context(u: Array, others: Array) -> Array:
    """``c_i`` without the conditioning: the other slots of ``u [..., N, d]`` flattened."""
    c = jnp.take(u, others, axis=-2)
    return c.reshape(*u.shape[:-2], c.shape[-2] * c.shape[-1])


def _scale_shift(
    w: dict[str, Array], c: Array, cond_part: Array | None = None
) -> tuple[Array, Array]:
    """Eq. 8: ``s = g(c) - mean(g(c))`` (so ``Σ s = 0``, det 1) and ``t = h(c)``."""
    g, t = _mlp_pair(w, c, cond_part)
    return g - jnp.mean(g, axis=-1, keepdims=True), t


def _conditioning_parts(weights: dict[str, Array], cond: Array) -> tuple[dict, Array]:
    """Split every bijection's first layer into its slot rows and its ``cond`` rows, and apply
    the latter to ``cond [..., C]`` as given: ``-> (weights with w1 [K, 2, (N-1)d, H], parts
    [K, ..., 2H])``. ``(c_i ‖ cond) W1 = c_i W1_slots + cond W1_cond``, so a ``cond`` shared by
    many joint actions (the actor's alternatives) is multiplied once, not once per action."""
    n_slot_rows = weights["w1"].shape[-2] - cond.shape[-1]
    w1_cond = weights["w1"][..., n_slot_rows:, :]  # [K, 2, C, H]
    parts = jnp.einsum("...c,kgch->k...gh", cond, w1_cond)
    parts = parts.reshape(*parts.shape[:-2], -1)  # g's hidden units, then h's (if separate)
    return weights | {"w1": weights["w1"][..., :n_slot_rows, :]}, parts


def _onehot_first_pass(
    weights: dict[str, Array],
    agents: np.ndarray,
    others: np.ndarray,
    u: Array,
    index: Array,
    cond_parts: Array | None,
) -> tuple[Array, Array]:
    """The first pass of the bijections on a one-hot ``u = one_hot(index)`` (``index [..., N]``
    int), unrolled: ``-> (u after the pass, its log_det)``, equal to the scan's.

    In the first pass the context of ``f_j`` holds the slots already changed (real vectors)
    and the slots not yet visited, still the one-hot inputs. ``one_hot(k) @ W = W[k]``, so the
    latter's part of the first layer is a row gather (``O(H)`` per slot instead of the
    ``O(d·H)`` of a matmul); only the changed slots are multiplied. The unrolled loop gives
    each bijection its own static split (compile time grows with ``N``, the work does not).
    """
    axis = u.ndim - 2
    log_det = jnp.zeros(u.shape[:-2], u.dtype)
    d = u.shape[-1]
    visited: list[int] = []
    for j, i in enumerate(agents):
        w = jax.tree.map(lambda a, j=j: a[j], weights)
        w1 = jnp.concatenate(list(w["w1"]), axis=-1)  # [(N-1)d, trunks·H]
        w1 = w1.reshape(len(others[i]), d, w1.shape[-1])  # per context slot
        dense_pos = [p for p, k in enumerate(others[i]) if k in visited]
        gathered = sum(
            jnp.take(w1[p], index[..., k], axis=0)
            for p, k in enumerate(others[i])
            if k not in visited
        )
        extra = gathered if cond_parts is None else gathered + cond_parts[j]
        if dense_pos:
            rows = np.concatenate([np.arange(p * d, (p + 1) * d) for p in dense_pos])
            w = w | {"w1": w["w1"][:, rows, :]}
            c = _context(u, np.array([others[i][p] for p in dense_pos]))
        else:  # nothing changed yet: the whole first layer is the gather
            w = w | {"w1": w["w1"][:, :0, :]}
            c = jnp.zeros((*u.shape[:-2], 0), u.dtype)
        s, t = _scale_shift(w, c, extra)
        ui = jax.lax.index_in_dim(u, int(i), axis, keepdims=False)
        u = jax.lax.dynamic_update_index_in_dim(
            u, (ui * jnp.exp(s) + t).astype(u.dtype), int(i), axis
        )
        log_det = log_det + jnp.sum(s, axis=-1)
        visited.append(int(i))
    return u, log_det


def _flow(
    weights: dict[str, Array],
    agents: Array,
    others: np.ndarray,
    u: Array,
    cond: Array | None,
    reverse: bool,
    index: Array | None = None,
) -> tuple[Array, Array]:
    """Run the bijections (``reverse=True``: their inverses, last first); ``-> (u', log_det)``.

    ``index [..., N]`` (forward only): ``u`` is ``one_hot(index)``, and the first pass runs as
    :func:`_onehot_first_pass`; the later passes (if any) run under the scan."""
    axis = u.ndim - 2
    others_np = np.asarray(others)
    others = jnp.asarray(others)
    cond_parts = None
    if cond is not None:
        weights, cond_parts = _conditioning_parts(weights, cond)
    ld_first = None
    if index is not None and not reverse:
        n = u.shape[-2]
        head = jax.tree.map(lambda a: a[:n], weights)
        u, ld_first = _onehot_first_pass(
            head,
            np.asarray(agents)[:n],
            others_np,
            u,
            index,
            None if cond_parts is None else cond_parts[:n],
        )
        if len(agents) <= n:
            return u, ld_first
        weights = jax.tree.map(lambda a: a[n:], weights)
        agents = np.asarray(agents)[n:]
        cond_parts = None if cond_parts is None else cond_parts[n:]

    def body(carry, xs):
        v, log_det = carry
        w, i, cond_part = xs
        s, t = _scale_shift(w, _context(v, others[i]), cond_part)
        vi = jax.lax.dynamic_index_in_dim(v, i, axis, keepdims=False)
        if reverse:
            new, ld = (vi - t) * jnp.exp(-s), -jnp.sum(s, axis=-1)
        else:
            new, ld = vi * jnp.exp(s) + t, jnp.sum(s, axis=-1)
        v = jax.lax.dynamic_update_index_in_dim(v, new.astype(v.dtype), i, axis)
        return (v, log_det + ld), None

    log_det0 = jnp.zeros(u.shape[:-2], u.dtype) if ld_first is None else ld_first
    (u, log_det), _ = jax.lax.scan(
        body, (u, log_det0), (weights, agents, cond_parts), reverse=reverse
    )
    return u, log_det


class IGNT(nn.Module):
    """IGNT transform ``F``: ``u [..., N, d] -> (ũ [..., N, d], log_det [...])`` (Eq. 8).

    ``cond [..., cond_dim]`` (optional, e.g. the global state) is appended to every ``c_i``;
    a module initialised with ``cond`` must be applied with a ``cond`` of the same width. Its
    leading dims need only broadcast to ``u``'s: one state per step against the many joint
    actions of that step (``[T, 1, C]`` with ``u [T, K, N, d]``) is multiplied once.
    ``identity=True`` is the ablation: ``(u, 0)`` and no parameters. Use ``inverse`` through
    ``module.apply(params, ũ, cond, method=IGNT.inverse)``.
    """

    n_agents: int
    action_dim: int
    passes: int = 1
    hidden: int = 64
    order: str = "forward"
    identity: bool = False
    shared_trunk: bool = False  # g_i and h_i: one trunk, two output layers (RealNVP's s, t)

    @nn.compact
    def _weights(self, cond_dim: int) -> dict[str, Array]:
        """The stacked weights ``[P, N, trunks, ...]`` (``w3``/``b3``: ``[P, N, 2(g/h), ...]``),
        gathered into application order; ``trunks`` is 2 (g, h) or 1 (shared)."""
        n, d, p, hdim = self.n_agents, self.action_dim, self.passes, self.hidden
        in_dim = (n - 1) * d + cond_dim
        lead = (p, n, 1 if self.shared_trunk else 2)
        dense = nn.initializers.variance_scaling(
            1.0, "fan_in", "truncated_normal", in_axis=-2, out_axis=-1, batch_axis=(0, 1, 2)
        )
        zeros = nn.initializers.zeros
        w = {
            "w1": self.param("w1", dense, (*lead, in_dim, hdim)),
            "b1": self.param("b1", zeros, (*lead, hdim)),
            "w2": self.param("w2", dense, (*lead, hdim, hdim)),
            "b2": self.param("b2", zeros, (*lead, hdim)),
            "w3": self.param("w3", zeros, (p, n, 2, hdim, d)),  # zero: F starts as identity
            "b3": self.param("b3", zeros, (p, n, 2, d)),
        }
        pass_idx, agents = agent_sequence(n, p, self.order)
        return jax.tree.map(lambda a: a[pass_idx, agents], w)

    def _check(self, u: Array, cond: Array | None) -> tuple[Array, Array | None]:
        agent_sequence(self.n_agents, self.passes, self.order)  # validates order / sizes
        u = jnp.asarray(u)
        if u.shape[-2:] != (self.n_agents, self.action_dim):
            raise ValueError(
                f"IGNT expects u [..., {self.n_agents}, {self.action_dim}], got {u.shape}"
            )
        if not jnp.issubdtype(u.dtype, jnp.floating):
            u = u.astype(jnp.float32)
        if cond is not None:
            # kept as given (shared by every joint action it broadcasts against), but its
            # leading dims must broadcast to u's
            cond = jnp.asarray(cond, u.dtype)
            if jnp.broadcast_shapes(cond.shape[:-1], u.shape[:-2]) != u.shape[:-2]:
                raise ValueError(
                    f"IGNT: cond {cond.shape} must broadcast to u's leading dims {u.shape[:-2]}"
                )
        return u, cond

    def __call__(
        self, u: Array, cond: Array | None = None, index: Array | None = None
    ) -> tuple[Array, Array]:
        """``F(u)``: ``-> (ũ [..., N, d], log_det [...])``; ``log_det`` is 0 up to rounding.

        ``index [..., N]`` (optional, int): the caller's promise that ``u`` is
        ``one_hot(index, d)`` (discrete actions); the first pass then gathers rows of the
        first layers instead of multiplying one-hot vectors (same value, less work).
        """
        u, cond = self._check(u, cond)
        if self.identity:
            return u, jnp.zeros(u.shape[:-2], u.dtype)
        return self._forward(u, cond, index)

    def _forward(
        self, u: Array, cond: Array | None, index: Array | None, bijections: int | None = None
    ) -> tuple[Array, Array]:
        """The first ``bijections`` bijections in application order (all of them for None) on
        checked inputs: ``-> (u', log_det)``."""
        weights = self._weights(0 if cond is None else cond.shape[-1])
        _, agents = agent_sequence(self.n_agents, self.passes, self.order)
        if bijections is not None:
            weights = jax.tree.map(lambda a: a[:bijections], weights)
            agents = agents[:bijections]
        if index is not None:
            index = jnp.broadcast_to(jnp.asarray(index, jnp.int32), u.shape[:-1])
        others = others_index(self.n_agents)
        return _flow(weights, agents, others, u, cond, reverse=False, index=index)

    def slot(
        self, u: Array, agent: int, cond: Array | None = None, index: Array | None = None
    ) -> Array:
        """``F(u)[..., agent, :]`` alone: ``[..., N, d] -> [..., d]``, with ``cond`` and
        ``index`` as in ``__call__``.

        Bijection ``f_j`` changes slot ``j`` only, so slot ``agent`` is final after its last
        bijection, and the ones after it are skipped (in one forward pass, agent ``i`` needs
        the first ``i + 1`` of the ``N``).
        """
        u, cond = self._check(u, cond)
        if self.identity:
            return u[..., agent, :]
        _, agents = agent_sequence(self.n_agents, self.passes, self.order)
        last = int(np.flatnonzero(agents == agent)[-1])
        return self._forward(u, cond, index, bijections=last + 1)[0][..., agent, :]

    def inverse(self, u_tilde: Array, cond: Array | None = None) -> Array:
        """``F^{-1}(ũ)``: ``[..., N, d] -> [..., N, d]``."""
        u_tilde, cond = self._check(u_tilde, cond)
        if self.identity:
            return u_tilde
        weights = self._weights(0 if cond is None else cond.shape[-1])
        _, agents = agent_sequence(self.n_agents, self.passes, self.order)
        u, _ = _flow(weights, agents, others_index(self.n_agents), u_tilde, cond, reverse=True)
        return u


def forward(params: Any, module: IGNT, u: Array, cond: Array | None = None) -> tuple[Array, Array]:
    """``module.apply(params, u, cond)``: ``-> (ũ, log_det)`` (docs/design.md §6.3)."""
    return module.apply(params, u, cond)


def inverse(params: Any, module: IGNT, u_tilde: Array, cond: Array | None = None) -> Array:
    """``module.apply(params, ũ, cond, method=IGNT.inverse)``: ``-> u``."""
    return module.apply(params, u_tilde, cond, method=IGNT.inverse)
