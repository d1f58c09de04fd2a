"""PyMARL's learners recomputed in float64 numpy, for first-update tests on tiny batches.

Written from the reference's formulas, independently of ``ignt_jax``: the recurrent agent
(PyMARL ``src/modules/agents/rnn_agent.py``: fc1 -> ReLU -> GRUCell -> fc2, with flax's gate
layout), the mixers (``src/modules/mixers/qmix.py``, ``vdn.py``, ``qtran.py``), the losses of
``src/learners/q_learner.py`` and ``src/learners/qtran_learner.py``, central-difference gradients,
global-norm clipping (``clip_grad_norm_``) and one ``torch.optim.RMSprop`` step.

Arrays are batch-major as PyMARL's ``EpisodeBatch``: ``obs [B, T+1, N, O]``, ``actions [B, T,
N]``, ``reward / terminated / filled [B, T]``, ``avail [B, T+1, N, A]``, ``state [B, T+1, S]``.
"""

from __future__ import annotations

import numpy as np


def as_numpy(tree):
    """A flax parameter tree as nested dicts of float64 arrays."""
    if isinstance(tree, dict):
        return {k: as_numpy(v) for k, v in tree.items()}
    return np.asarray(tree, np.float64)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def _dense(p, x):
    out = x @ p["kernel"]
    return out + p["bias"] if "bias" in p else out


def relu(x):
    return np.maximum(x, 0.0)


def agent_q(p, obs, last_onehot):
    """The recurrent agent over an episode batch: ``-> (q [B, T+1, N, A], h [B, T+1, N, H])``,
    ``h[:, t]`` the hidden state after step ``t`` (PyMARL's ``mac.hidden_states``)."""
    p = p["params"]
    b, t1, n, _ = obs.shape
    ids = np.broadcast_to(np.eye(n), (b, t1, n, n))
    x = np.concatenate([obs, last_onehot, ids], axis=-1)
    g = p["gru"]
    h = np.zeros((b, n, g["hr"]["kernel"].shape[0]))
    qs, hs = [], []
    for t in range(t1):
        e = relu(_dense(p["embed"], x[:, t]))
        r = _sigmoid(_dense(g["ir"], e) + _dense(g["hr"], h))
        z = _sigmoid(_dense(g["iz"], e) + _dense(g["hz"], h))
        cand = np.tanh(_dense(g["in"], e) + r * _dense(g["hn"], h))
        h = (1.0 - z) * cand + z * h
        qs.append(_dense(p["head"], h))
        hs.append(h)
    return np.stack(qs, axis=1), np.stack(hs, axis=1)


def _layers(p):
    """The layer dict of a module's parameters (a wrapping module's single child unwrapped)."""
    p = p["params"]
    while len(p) == 1 and "kernel" not in next(iter(p.values())):
        p = next(iter(p.values()))
    return p


def qmix(p, qs, state):
    """PyMARL ``QMixer.forward`` (hypernet_layers 2): ``qs [..., N]``, ``state [..., S]``."""
    p = _layers(p)
    n = qs.shape[-1]

    def hyper(name, s):
        return _dense(p[f"{name}_1"], relu(_dense(p[f"{name}_0"], s)))

    w1 = np.abs(hyper("hyper_w_1", state)).reshape(*state.shape[:-1], n, -1)
    b1 = _dense(p["hyper_b_1"], state)
    pre = np.einsum("...n,...ne->...e", qs, w1) + b1
    hidden = np.where(pre > 0, pre, np.expm1(np.minimum(pre, 0.0)))  # ELU
    w_final = np.abs(hyper("hyper_w_final", state))
    v = _dense(p["V_1"], relu(_dense(p["V_0"], state)))[..., 0]
    return np.sum(hidden * w_final, axis=-1) + v


def qtran_joint(p, state, hidden, onehot):
    """PyMARL ``QTranBase.forward`` (arch ``qtran_paper``, network size ``small``)."""
    p = _layers(p)
    code = relu(_dense(p["action_encoding_0"], np.concatenate([hidden, onehot], axis=-1)))
    code = _dense(p["action_encoding_1"], code).sum(axis=-2)
    q = relu(_dense(p["Q_0"], np.concatenate([state, code], axis=-1)))
    q = _dense(p["Q_2"], relu(_dense(p["Q_1"], q)))[..., 0]
    v = _dense(p["V_2"], relu(_dense(p["V_1"], relu(_dense(p["V_0"], state)))))[..., 0]
    return q, v


def _gather(q, actions):
    return np.take_along_axis(q, actions[..., None], axis=-1)[..., 0]


def _masked_mean(x, mask):
    return np.sum(x * mask) / np.sum(mask)


def _learner_mask(batch):
    """``mask = filled[:, :-1]; mask[:, 1:] *= 1 - terminated[:, :-1]`` (q_learner.py 25-26)."""
    mask = batch["filled"].astype(np.float64).copy()
    mask[:, 1:] *= 1.0 - batch["terminated"][:, :-1]
    return mask


def q_learner_loss(params, target, batch, mixer: str, gamma: float) -> float:
    """PyMARL ``QLearner.train`` (q_learner.py lines 44-97), double Q, VDN or QMIX mixer."""
    last = np.concatenate([np.zeros_like(batch["onehot"][:, :1]), batch["onehot"]], axis=1)
    avail = batch["avail"]
    mac_out, _ = agent_q(params["agent"], batch["obs"], last)
    target_out, _ = agent_q(target["agent"], batch["obs"], last)
    chosen = _gather(mac_out[:, :-1], batch["actions"])
    target_out = np.where(avail[:, 1:], target_out[:, 1:], -9999999.0)
    cur_max = np.argmax(np.where(avail, mac_out, -9999999.0)[:, 1:], axis=-1)
    target_max = _gather(target_out, cur_max)
    if mixer == "vdn":
        q_tot, target_tot = chosen.sum(-1), target_max.sum(-1)
    else:
        q_tot = qmix(params["mixer"], chosen, batch["state"][:, :-1])
        target_tot = qmix(target["mixer"], target_max, batch["state"][:, 1:])
    targets = batch["reward"] + gamma * (1.0 - batch["terminated"]) * target_tot
    return _masked_mean((q_tot - targets) ** 2, _learner_mask(batch))


def qtran_learner_loss(
    params, target, batch, gamma: float, opt=1.0, nopt=0.1, detached=None
) -> float:
    """PyMARL ``QLearner.train`` of qtran_learner.py (lines 34-126), qtran_base, double Q.

    ``Q_jt`` enters the opt and nopt terms ``.detach()``ed (lines 111 and 118): there it is
    computed from ``detached`` (the parameters the gradient is taken at; default ``params``),
    so that differentiating this function in ``params`` treats it as a constant."""
    detached = params if detached is None else detached
    n_actions = batch["avail"].shape[-1]
    onehot = lambda a: np.eye(n_actions)[a]  # noqa: E731
    last = np.concatenate([np.zeros_like(batch["onehot"][:, :1]), batch["onehot"]], axis=1)
    avail = batch["avail"]
    mac_out, hidden = agent_q(params["agent"], batch["obs"], last)
    _, target_hidden = agent_q(target["agent"], batch["obs"], last)
    chosen = _gather(mac_out[:, :-1], batch["actions"])
    maxs = np.where(avail, mac_out, -9999999.0)
    max_q, max_current = maxs.max(-1), np.argmax(maxs, axis=-1)
    state = batch["state"]
    joint_qs, vs = qtran_joint(params["mixer"], state[:, :-1], hidden[:, :-1], batch["onehot"])
    target_joint, _ = qtran_joint(
        target["mixer"], state[:, 1:], target_hidden[:, 1:], onehot(max_current[:, 1:])
    )
    mask = _learner_mask(batch)
    td_targets = batch["reward"] + gamma * (1.0 - batch["terminated"]) * target_joint
    td = _masked_mean((joint_qs - td_targets) ** 2, mask)
    _, hidden_sg = agent_q(detached["agent"], batch["obs"], last)
    max_current_sg = np.argmax(
        np.where(avail, agent_q(detached["agent"], batch["obs"], last)[0], -9999999.0), axis=-1
    )
    max_joint, _ = qtran_joint(
        detached["mixer"], state[:, :-1], hidden_sg[:, :-1], onehot(max_current_sg[:, :-1])
    )
    joint_sg, _ = qtran_joint(detached["mixer"], state[:, :-1], hidden_sg[:, :-1], batch["onehot"])
    opt_err = max_q[:, :-1].sum(-1) - max_joint + vs
    nopt_err = np.minimum(chosen.sum(-1) - joint_sg + vs, 0.0)
    return td + opt * _masked_mean(opt_err**2, mask) + nopt * _masked_mean(nopt_err**2, mask)


def numerical_grad(loss, params, eps: float = 1e-6):
    """Central differences of ``loss(params)`` with respect to every leaf."""

    def walk(node, set_leaf):
        if isinstance(node, dict):
            return {
                k: walk(v, lambda x, k=k, node=node: set_leaf({**node, k: x}))
                for k, v in node.items()
            }
        grad = np.zeros_like(node)
        for idx in np.ndindex(node.shape):
            up, down = node.copy(), node.copy()
            up[idx] += eps
            down[idx] -= eps
            grad[idx] = (loss(set_leaf(up)) - loss(set_leaf(down))) / (2 * eps)
        return grad

    return walk(params, lambda tree: tree)


def leaves(tree):
    if isinstance(tree, dict):
        return [x for k in sorted(tree) for x in leaves(tree[k])]
    return [tree]


def tree_map(fn, *trees):
    if isinstance(trees[0], dict):
        return {k: tree_map(fn, *(t[k] for t in trees)) for k in trees[0]}
    return fn(*trees)


def clip_and_rmsprop(params, grads, lr: float, alpha: float, eps: float, max_norm: float):
    """``clip_grad_norm_(max_norm)`` then the first ``torch.optim.RMSprop`` step from a zero
    square average: ``v = (1 - alpha) g²``, ``p -= lr g / (sqrt(v) + eps)``."""
    norm = np.sqrt(sum(np.sum(g**2) for g in leaves(grads)))
    scale = min(1.0, max_norm / (norm + 1e-6))
    return tree_map(
        lambda p, g: p - lr * (g * scale) / (np.sqrt((1 - alpha) * (g * scale) ** 2) + eps),
        params,
        grads,
    )
