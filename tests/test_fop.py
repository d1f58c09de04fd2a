"""FOP's first update on a fixed tiny batch against a numpy port of the FOP release's formulas.

References are the release's files (github.com/liyheng/FOP, last commit, ``src/...``). The
numpy side below is written from them, batch-major as the release holds its batches, in
float64: the networks (PyTorch's GRU cell, the critic MLP of ``modules/critics/fop.py``, the
mixer of ``modules/mixers/fop.py``), the ε-mixed policies and the losses of
``learners/fop_learner.py``, the λ-return of ``utils/rl_utils.py`` and the first step of
``torch.optim.RMSprop`` after ``clip_grad_norm_``, with gradients by central differences.
The only thing taken from JAX is the draw of the next actions (the update's key on the
probabilities computed here).
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.algos.episode import Episode
from ignt_jax.algos.fop import acting_log_probs, make_fop
from ignt_jax.config import Config, ConfigError
from tests.release_formulas import release_td_lambda

N, A, OBS, S, T, B = 2, 3, 2, 3, 3, 2
T_ENV = 20_000
EPS = 1.0 - 0.95 * T_ENV / 50_000  # fop.yaml lines 3-5: 1 -> 0.05 over 5e4 steps
ALPHA = max(0.05, 0.5 - T_ENV / 200_000)  # fop_learner.py line 54
# grad_clip this small makes every clipping active and visible: RMSprop's first step
# g / (sqrt(0.01 g²) + 1e-5) only depends on the scale of g where |g| is near 1e-4.
CONFIG = Config(
    algo="fop",
    env="inline",
    hidden_dim=4,
    mixing_embed_dim=4,
    td_lambda=0.8,
    alpha_anneal_steps=90_000,
    grad_clip=1e-3,
    batch_size=2,
    buffer_size=8,
)
ENV = SimpleNamespace(discrete=True, num_agents=N, n_actions=A, obs_dim=OBS, state_dim=S)


def tiny_batch() -> Episode:
    """Episode 0 runs all 3 steps and is truncated (bootstraps at the end); episode 1
    terminates at step 1, step 2 is padding. Agent 1 cannot take action 2 at steps 1 and 2."""
    rng = np.random.default_rng(0)
    avail = np.ones((B, T + 1, N, A), bool)
    avail[:, 1:3, 1, 2] = False
    actions = np.array([[[0, 1], [2, 0], [1, 1]], [[1, 2], [0, 1], [0, 0]]], np.int32)
    assert np.take_along_axis(avail[:, :T], actions[..., None], -1).all()
    return Episode(
        obs=jnp.asarray(rng.normal(size=(B, T + 1, N, OBS)), jnp.float32),
        state=jnp.asarray(rng.normal(size=(B, T + 1, S)), jnp.float32),
        avail=jnp.asarray(avail),
        actions=jnp.asarray(actions),
        action_inputs=jax.nn.one_hot(actions, A),
        reward=jnp.asarray([[1.0, -0.5, 2.0], [0.5, 3.0, 0.0]], jnp.float32),
        terminated=jnp.asarray([[0, 0, 0], [0, 1, 0]], bool),
        mask=jnp.asarray([[1, 1, 1], [1, 1, 0]], bool),
        won=jnp.zeros((B,), bool),
    )


# ----- numpy: the release's networks --------------------------------------------------------
def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def linear(layer, x):
    return x @ layer["kernel"] + layer["bias"]


def actor_logits(p, ep):
    """RNNAgent (fc1, ReLU, GRUCell, fc2) over ``obs ‖ last action ‖ id``: ``[B, T+1, N, A]``."""
    p = p["params"]
    g = p["gru"]
    last = np.concatenate([np.zeros_like(ep["onehot"][:, :1]), ep["onehot"]], axis=1)
    ids = np.broadcast_to(np.eye(N), (B, T + 1, N, N))
    x = np.concatenate([ep["obs"], last, ids], -1)
    h = np.zeros((B, N, CONFIG.hidden_dim))
    out = []
    for t in range(T + 1):
        z = np.maximum(linear(p["embed"], x[:, t]), 0.0)
        r = sigmoid(linear(g["ir"], z) + h @ g["hr"]["kernel"])
        u = sigmoid(linear(g["iz"], z) + h @ g["hz"]["kernel"])
        n = np.tanh(linear(g["in"], z) + r * linear(g["hn"], h))
        h = (1.0 - u) * n + u * h
        out.append(linear(p["head"], h))
    return np.stack(out, axis=1)


def critic_q(p, obs):
    """FOPCritic (critics/fop.py lines 18-26) on ``obs ‖ id`` (lines 28-43)."""
    p = p["params"]
    x = np.concatenate([obs, np.broadcast_to(np.eye(N), (*obs.shape[:-1], N))], -1)
    x = np.maximum(linear(p["fc1"], x), 0.0)
    x = np.maximum(linear(p["fc2"], x), 0.0)
    return linear(p["fc3"], x)


def fop_mixer(p, agent_qs, states, actions_onehot, vs, adv=None):
    """FOPMixer.forward (mixers/fop.py lines 32-69); ``adv`` replaces the detached
    ``agent_qs - vs`` (line 40) when given (the gradient's fixed point)."""
    p = p["params"]
    v = linear(p["v_1"], np.maximum(linear(p["v_0"], states), 0.0))  # [..., 1]
    flat = actions_onehot.reshape(*actions_onehot.shape[:-2], N * A)
    state_actions = np.concatenate([states, flat], -1)
    lam = 0.0
    for k in range(CONFIG.fop_heads):  # the heads (lines 23-26, 53-67)
        cols = slice(k * N, (k + 1) * N)
        key = np.abs(states @ p["keys"]["kernel"][:, k : k + 1] + p["keys"]["bias"][k]) + 1e-10
        agents = sigmoid(states @ p["agents"]["kernel"][:, cols] + p["agents"]["bias"][cols])
        act = p["action_sel"]
        action = sigmoid(state_actions @ act["kernel"][:, cols] + act["bias"][cols])
        lam = lam + key * agents * action
    adv = agent_qs - vs if adv is None else adv
    return np.sum(adv * (lam - 1.0), -1) + np.sum(agent_qs + v / N, -1)


def soft_values(q):
    return ALPHA * np.log(np.sum(np.exp(q / ALPHA), -1))  # over every action (lines 153, 173)


# ----- numpy: the release's learner ---------------------------------------------------------
def mac_out(actor, ep):
    """BasicMAC.forward, training mode, mask_before_softmax False (basic_controller.py lines
    39-48): (1 - ε) softmax + ε/|A| over every action."""
    return (1.0 - EPS) * softmax(actor_logits(actor, ep)) + EPS / A


def masks(ep):
    """``mask`` of fop_learner.py lines 47-49 / 111-112: ``[B, T, 1]``."""
    term = ep["terminated"].astype(float)[..., None]
    mask = ep["mask"].astype(float)[..., None].copy()
    mask[:, 1:] *= 1.0 - term[:, :-1]
    return term, mask


def actor_loss(actor, critics, ep):
    """train_actor, fop_learner.py lines 44-83."""
    pi = mac_out(actor, ep)
    pi = np.where(ep["avail"], pi, 1e-10)
    pi = pi / pi.sum(-1, keepdims=True)
    pi = np.where(ep["avail"], pi, 1e-10)[:, :-1]
    log_pi = np.log(pi)
    q = np.minimum(*(critic_q(c["q"], ep["obs"]) for c in critics))[:, :-1]
    pol_target = np.sum(pi * (ALPHA * log_pi - q), -1)  # [B, T, N]
    _, mask = masks(ep)
    mask = np.repeat(mask, N, axis=-1)  # line 50: the mask per agent
    return np.sum(pol_target * mask) / np.sum(mask), -np.sum(pi * log_pi, -1), mask


def critic_targets(actor, targets, ep, key):
    """Lines 129-166: next actions from the (already stepped) actor, the λ-return of the
    lower target mixer, minus α · mean over agents of log π of the next actions."""
    term, mask = masks(ep)
    pi = mac_out(actor, ep)
    pi = np.where(ep["avail"], pi, 0.0)
    pi = pi / pi.sum(-1, keepdims=True)
    pi = np.where(ep["avail"], pi, 1e-10)
    # The draw (line 138): the update's key, time-major, for steps 1..T.
    log_next = jnp.asarray(np.log(pi[:, 1:]).swapaxes(0, 1), jnp.float32)
    next_actions = np.asarray(jax.random.categorical(key, log_next, axis=-1)).swapaxes(0, 1)
    next_actions = np.concatenate([np.zeros_like(next_actions[:, :1]), next_actions], 1)
    pi_taken = np.take_along_axis(pi, next_actions[..., None], -1)[..., 0][:, 1:]
    pi_taken = np.where(np.broadcast_to(mask, pi_taken.shape) == 0, 1.0, pi_taken)
    onehot = np.eye(A)[next_actions]
    mixed = []
    for c in targets:
        q = critic_q(c["q"], ep["obs"])
        chosen = np.take_along_axis(q, next_actions[..., None], -1)[..., 0]
        mixed.append(fop_mixer(c["mixer"], chosen, ep["state"], onehot, soft_values(q)))
    target_qvals = np.minimum(*mixed)[..., None]  # [B, T+1, 1]
    rewards = ep["reward"][..., None]
    target_v = release_td_lambda(rewards, term, mask, target_qvals, CONFIG.gamma, CONFIG.td_lambda)
    return target_v - ALPHA * np.log(pi_taken).mean(-1, keepdims=True)


def critic_loss(critic, ep, targets, fixed=None):
    """Lines 168-191 for one critic with its mixer; ``fixed``: the critic whose detached
    advantage enters the mixer (line 40), for the gradient."""
    _, mask = masks(ep)

    def parts(c):
        q = critic_q(c["q"], ep["obs"])
        vs = soft_values(q)[:, :-1]
        taken = np.take_along_axis(q[:, :-1], ep["actions"][..., None], -1)[..., 0]
        return taken, vs

    taken, vs = parts(critic)
    adv = None if fixed is None else np.subtract(*parts(fixed))
    q_tot = fop_mixer(critic["mixer"], taken, ep["state"][:, :-1], ep["onehot"], vs, adv)
    td = (q_tot[..., None] - targets) * mask
    return np.sum(td**2) / np.sum(mask), q_tot[..., None], mask


# ----- numpy: gradients and the optimiser ---------------------------------------------------
def numerical_grad(f, tree, h=1e-6):
    leaves, treedef = jax.tree.flatten(tree)
    grads = []
    for i, leaf in enumerate(leaves):
        g = np.zeros_like(leaf)
        for j in np.ndindex(leaf.shape):
            shifted = []
            for sign in (1.0, -1.0):
                moved = [x.copy() for x in leaves]
                moved[i][j] += sign * h
                shifted.append(f(jax.tree.unflatten(treedef, moved)))
            g[j] = (shifted[0] - shifted[1]) / (2 * h)
        grads.append(g)
    return jax.tree.unflatten(treedef, grads)


def torch_step(params, grads):
    """clip_grad_norm_(max_norm) then the first torch.optim.RMSprop step (alpha 0.99, eps
    1e-5, square_avg from 0): ``p - lr g / (sqrt(0.01 g²) + eps)`` (fop_learner.py lines
    40-42, 85-89, 193-202)."""
    norm = np.sqrt(sum(np.sum(g**2) for g in jax.tree.leaves(grads)))
    coef = min(1.0, CONFIG.grad_clip / (norm + 1e-6))
    lr = CONFIG.lr
    return jax.tree.map(
        lambda p, g: p - lr * (coef * g) / (np.sqrt(0.01 * (coef * g) ** 2) + 1e-5), params, grads
    )


def as_numpy(tree):
    return jax.tree.map(lambda x: np.asarray(x, np.float64), tree)


def critic_at(tree, c):
    return jax.tree.map(lambda x: x[c], tree)


@pytest.fixture(scope="module")
def first_update():
    algo = make_fop(CONFIG, ENV)
    learner = jax.jit(algo.init)(jax.random.PRNGKey(0))
    batch = tiny_batch()
    key = jax.random.PRNGKey(7)
    new, metrics = jax.jit(algo.update)(learner, batch, key, jnp.int32(T_ENV))
    ep = as_numpy({k: getattr(batch, k) for k in batch.__dataclass_fields__})
    ep["onehot"] = ep.pop("action_inputs")
    ep["actions"] = ep["actions"].astype(int)
    for name in ("avail", "terminated", "mask"):
        ep[name] = ep[name].astype(bool)
    return as_numpy(learner.params), as_numpy(new.params), metrics, ep, key


def test_actor_loss_is_averaged_over_agents_and_stepped_first(first_update):
    """train_actor (fop_learner.py lines 44-89): the ε-mixed policy over every action, the
    lower critic, the loss averaged over agents and steps; its clipped RMSprop step."""
    params, new, metrics, ep, _ = first_update
    critics = [critic_at(params["critic"], c) for c in range(2)]
    loss, entropy, mask = actor_loss(params["actor"], critics, ep)
    np.testing.assert_allclose(metrics["actor_loss"], loss, rtol=1e-5)
    np.testing.assert_allclose(metrics["entropy"], np.sum(entropy * mask) / mask.sum(), rtol=1e-5)
    np.testing.assert_allclose(metrics["epsilon"], EPS, rtol=1e-6)
    np.testing.assert_allclose(metrics["alpha"], ALPHA, rtol=1e-6)
    grads = numerical_grad(lambda a: actor_loss(a, critics, ep)[0], params["actor"])
    expected = torch_step(params["actor"], grads)
    for got, want in zip(jax.tree.leaves(new["actor"]), jax.tree.leaves(expected), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-8)


def test_critics_fit_the_release_target_from_the_stepped_actor(first_update):
    """train_critic (lines 105-202): one target (λ-return of the lower target mixer minus the
    agents' mean α log π, next actions from the actor after its step), each critic's squared
    error, each critic with its mixer stepped and clipped on its own."""
    params, new, metrics, ep, key = first_update
    critics = [critic_at(params["critic"], c) for c in range(2)]
    # The target critics are the initial ones; the next actions come from the stepped actor.
    targets = critic_targets(new["actor"], critics, ep, key)
    losses = [critic_loss(c, ep, targets) for c in critics]
    mask = losses[0][2]
    np.testing.assert_allclose(metrics["critic_loss"], losses[0][0] + losses[1][0], rtol=1e-5)
    np.testing.assert_allclose(metrics["target_mean"], np.sum(targets * mask) / mask.sum(), 1e-5)
    q_taken = losses[0][1]
    np.testing.assert_allclose(metrics["q_taken"], np.sum(q_taken * mask) / mask.sum(), 1e-5)
    td_abs = np.sum(np.abs(q_taken - targets) * mask) / mask.sum()
    np.testing.assert_allclose(metrics["td_error_abs"], td_abs, rtol=1e-5)
    for c, critic in enumerate(critics):
        grads = numerical_grad(
            lambda x, fixed=critic: critic_loss(x, ep, targets, fixed)[0], critic
        )
        expected = torch_step(critic, grads)
        got = critic_at(new["critic"], c)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(expected), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=2e-8)


def test_a_target_from_the_actor_before_its_step_differs(first_update):
    """The order matters on this batch: next actions from the unstepped actor give another
    target (so the test above tells the two orders apart)."""
    params, new, _, ep, key = first_update
    critics = [critic_at(params["critic"], c) for c in range(2)]
    before = critic_targets(params["actor"], critics, ep, key)
    after = critic_targets(new["actor"], critics, ep, key)
    assert np.max(np.abs(before - after)) > 1e-4


def test_acting_probabilities_are_the_release_selector():
    """action_selectors.py lines 45-59 on the controller's ε-mixed policy: sample the mixed
    policy with unavailable actions zeroed, then with probability ε a uniform available
    action."""
    logits = np.array([[2.0, -1.0, 0.5, 0.0], [0.3, 1.5, -2.0, 4.0]])
    avail = np.array([[1, 1, 0, 1], [0, 1, 1, 0]], bool)
    eps = 0.3
    mixed = (1 - eps) * softmax(logits) + eps / 4
    masked = np.where(avail, mixed, 0.0)
    want = eps * avail / avail.sum(-1, keepdims=True) + (1 - eps) * masked / masked.sum(-1)[:, None]
    got = np.exp(acting_log_probs(jnp.asarray(logits), jnp.asarray(avail), eps))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    # ε = 0: the softmax over the available actions.
    plain = np.where(avail, np.exp(logits), 0.0)
    got = np.exp(acting_log_probs(jnp.asarray(logits), jnp.asarray(avail), 0.0))
    np.testing.assert_allclose(got, plain / plain.sum(-1, keepdims=True), rtol=1e-5, atol=1e-7)


def test_act_explores_with_the_selector_probabilities():
    """FOP's ``act`` draws from those probabilities at ε(t_env) (frequencies over many envs)."""
    algo = make_fop(CONFIG, ENV)
    params = jax.jit(algo.init)(jax.random.PRNGKey(0)).params
    envs = 20_000
    obs = jnp.broadcast_to(jnp.asarray([[0.5, -1.0], [1.0, 0.2]]), (envs, N, OBS))
    avail = jnp.broadcast_to(jnp.asarray([[True, True, True], [True, False, True]]), (envs, N, A))
    args = (algo.init_hidden(envs), obs, jnp.zeros((envs, N, A)), avail)
    act = jax.jit(algo.act, static_argnums=7)
    actions, _ = act(params, *args, jax.random.PRNGKey(3), jnp.int32(T_ENV), True)
    freq = np.stack([np.mean(np.asarray(actions) == a, axis=0) for a in range(A)], -1)
    logits = actor_logits_one_step(as_numpy(params["actor"]), np.asarray(obs[0]))
    mixed = np.where(np.asarray(avail[0]), (1 - EPS) * softmax(logits) + EPS / A, 0.0)
    n_avail = np.asarray(avail[0]).sum(-1, keepdims=True)
    want = EPS * np.asarray(avail[0]) / n_avail + (1 - EPS) * mixed / mixed.sum(-1)[:, None]
    np.testing.assert_allclose(freq, want, atol=0.015)
    greedy, _ = act(params, *args, jax.random.PRNGKey(3), jnp.int32(T_ENV), False)
    masked = np.where(np.asarray(avail[0]), logits, -np.inf)
    assert np.all(np.asarray(greedy) == np.argmax(masked, -1))


def actor_logits_one_step(actor, obs):
    """The agent's first-step logits for ``obs [N, OBS]`` (zero last action and hidden state)."""
    one = {"obs": np.repeat(obs[None, None], T + 1, 1).repeat(B, 0)}
    one["onehot"] = np.zeros((B, T, N, A))
    return actor_logits(actor, one)[0, 0]


@pytest.mark.parametrize(("field", "value"), [("burn_in_episodes", -1), ("fop_soft_values", "x")])
def test_bad_fop_fields_name_the_field(field, value):
    with pytest.raises(ConfigError, match=repr(field)):
        Config(algo="fop", **{field: value})
