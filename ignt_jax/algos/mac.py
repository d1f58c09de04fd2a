"""IGNT-MAC: the soft multi-agent actor-critic with X's critic structure (docs/design.md §6.4).

* Actors: individual stochastic policies ``π_i(u_i|τ_i)`` (shared recurrent network):
  categorical with available-action masks, or tanh-squashed Gaussian. With ``actor_torso:
  critic`` they are a head (:class:`PolicyHead`) on the first critic's recurrent features
  ``z_i``, held fixed for the actor loss, so that the update runs one recurrent network
  fewer (forward and backward) and acting runs the critic's torso.
* Critic: ``Q_jt(τ, ũ)`` with ``ũ = F(u)`` (:class:`ignt_jax.nn.transforms.IGNT`, or the
  identity for ``*_mac``): a recurrent encoder gives per-agent features ``z_i``, the utility
  ``Q_i(z_i, ũ_i)`` is evaluated at the *transformed* action, and X's mixer combines them.
  Discrete actions enter the transform as one-hot vectors, continuous ones as pre-squash
  samples. ``F``'s parameters are trained by the critic loss.
* Critic target (Eq. 12): ``y = r + γ(1 − terminated)[min_c Q_jt,c⁻(τ', F_c⁻(u')) − α Σ_i log π_i(u'_i)]``
  with ``u' ~ π(·|τ')``, optionally as a TD(λ) return; ``log_det`` of ``F`` is 0 (asserted in
  the metrics as ``log_det_abs``).
* Actor (Eqs. 15–16): minimise ``E[α Σ_i log π_i(u_i) − Q_jt(τ, F(u))]``. Discrete, by
  ``config.actor_estimator`` (:func:`discrete_actor_loss`): ``exact``, for each agent ``i``
  the exact expectation over its own actions, the other agents' actions fixed at a fresh
  sample from their policies (Eq. 15); ``sample``, Eq. 16's score function at that one joint
  sample; ``sample_baseline``, the same with a state-value baseline. Continuous: the
  reparameterised gradient through ``F`` for every estimator (Eq. 16's pathwise form).
* FOP's mixer needs soft individual values: here ``V_i = α logsumexp_a Q_i(z_i, F(u^{i←a})_i)/α``
  over all of agent ``i``'s actions (as the FOP release; ``fop_soft_values``) with the others'
  actions fixed (discrete only).
* QTRAN keeps its opt/nopt losses, the policies' modes standing in for the greedy actions.
* Temperature: FOP's linear annealing or automatic entropy tuning (``alpha_mode``).
* Critics: ``config.n_critics`` of them (each with its own transform), two for FOP's
  structure as in FOP, one otherwise; targets and actors use their minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from envs.core import Env
from ignt_jax.algos.base import Algorithm, LearnerState
from ignt_jax.algos.common import (
    episode_inputs,
    gradient_step,
    initialise_as,
    make_optimizer,
    zero_hidden,
)
from ignt_jax.algos.episode import Episode, action_input_dim, time_major
from ignt_jax.algos.mixing import JointMixer, make_joint_mixer
from ignt_jax.algos.soft import Temperature, soft_hyperparameters, temperature
from ignt_jax.config import Config, ConfigError
from ignt_jax.nn.losses import critics_td_loss, masked_mean, qtran_losses
from ignt_jax.nn.mixers import soft_value
from ignt_jax.nn.networks import (
    PolicyHead,
    RecurrentAgent,
    Utility,
    agent_inputs,
    agent_step,
    categorical_entropy,
    categorical_log_probs,
    masked_logits,
    split_gaussian_head,
    tanh_gaussian_log_prob,
    unroll,
)
from ignt_jax.nn.targets import td_lambda_targets
from ignt_jax.nn.transforms import IGNT, default_hidden

Array = jax.Array


@dataclass(frozen=True)
class MACNets:
    """The modules of IGNT-MAC (parameters live in separate subtrees, see :func:`init_params`)."""

    actor: RecurrentAgent | PolicyHead  # PolicyHead: the actors share the critic's torso
    encoder: RecurrentAgent
    utility: Utility
    transform: IGNT
    mixer: JointMixer
    discrete: bool
    n_agents: int
    action_width: int  # one-hot width (discrete) or action_dim (continuous)
    condition_on_state: bool
    soft_values_over_available: bool = False  # FOP's V_i over available actions, not all

    @property
    def actor_on_critic(self) -> bool:
        """The actors are a head on the first critic's recurrent features (``actor_torso``)."""
        return isinstance(self.actor, PolicyHead)


@struct.dataclass
class JointValue:
    """``Q_jt`` and what went into it, for losses and metrics."""

    q_jt: Array  # [...]
    v: Array  # [...] QTRAN's V(s) (zeros for the other mixers)
    qs: Array  # [..., N] utilities at the transformed actions
    log_det: Array  # [...] of F


def transform_width(config: Config, env: Env) -> int:
    """The width of the transform's ``g_i``/``h_i``: ``transform_hidden``, or for 0 the
    narrowest power of two wider than their input (:func:`default_hidden`)."""
    cond = env.state_dim if config.transform_condition_on_state else 0
    return config.transform_hidden or default_hidden(env.num_agents, action_input_dim(env), cond)


def make_nets(config: Config, env: Env) -> MACNets:
    n, width = env.num_agents, action_input_dim(env)
    actor_out = env.n_actions if env.discrete else 2 * env.action_dim
    if config.mixer == "fop" and not env.discrete:
        raise ConfigError(
            f"config field 'algo' = {config.algo!r} is invalid for {config.env!r}: FOP's soft "
            "values need discrete actions"
        )
    if config.execute == "transformed" and env.discrete:
        raise ConfigError(
            f"config field 'execute' = 'transformed' is invalid for {config.env!r}: F maps the "
            "one-hot joint action to real vectors, which a discrete env cannot execute "
            "(continuous actions only)"
        )
    own = config.actor_torso == "own"
    return MACNets(
        actor=(RecurrentAgent if own else PolicyHead)(config.hidden_dim, actor_out),
        encoder=RecurrentAgent(config.hidden_dim, config.hidden_dim),
        utility=Utility(config.hidden_dim),
        transform=IGNT(
            n_agents=n,
            action_dim=width,
            passes=config.transform_passes,
            hidden=transform_width(config, env),
            order=config.transform_order,
            identity=config.transform_kind == "identity",
            shared_trunk=config.transform_trunk == "shared",
        ),
        mixer=make_joint_mixer(config, n),
        discrete=env.discrete,
        n_agents=n,
        action_width=width,
        condition_on_state=config.transform_condition_on_state,
        soft_values_over_available=config.fop_soft_values == "available",
    )


def init_critic(nets: MACNets, key: Array, obs_dim: int, state_dim: int) -> dict:
    """One critic: ``{"encoder", "utility", "transform", "mixer"}``."""
    n, w, hdim = nets.n_agents, nets.action_width, nets.encoder.hidden_dim
    keys = jax.random.split(key, 4)
    x = jnp.zeros((1, n, obs_dim + w + n))
    h = jnp.zeros((1, n, hdim))
    u = jnp.zeros((1, n, w))
    state = jnp.zeros((1, state_dim))
    cond = state if nets.condition_on_state else None
    return {
        "encoder": nets.encoder.init(keys[0], h, x),
        "utility": nets.utility.init(keys[1], h, u),
        "transform": nets.transform.init(keys[2], u, cond),
        "mixer": nets.mixer.init(keys[3], jnp.zeros((1, n)), state, h, u, jnp.zeros((1, n))),
    }


def init_params(nets: MACNets, key: Array, obs_dim: int, state_dim: int, n_critics: int) -> dict:
    """``{"actor", "critic", "log_alpha"}``; ``critic`` holds ``n_critics`` critics stacked on
    a leading axis (each its own initialisation)."""
    n, w, hdim = nets.n_agents, nets.action_width, nets.actor.hidden_dim
    key_actor, key_critics = jax.random.split(key)
    critics = jax.vmap(lambda k: init_critic(nets, k, obs_dim, state_dim))(
        jax.random.split(key_critics, n_critics)
    )
    if nets.actor_on_critic:
        actor = nets.actor.init(key_actor, jnp.zeros((1, n, nets.encoder.out_dim)))
    else:
        actor = nets.actor.init(
            key_actor, jnp.zeros((1, n, hdim)), jnp.zeros((1, n, obs_dim + w + n))
        )
    return {
        "actor": actor,
        "critic": critics,
        "log_alpha": jnp.zeros(()),
    }


# ----- the critic -------------------------------------------------------------------------
def onehot_index(nets: MACNets, u: Array) -> Array | None:
    """The action indices of one-hot ``u [..., N, A]`` (discrete) for the transform's row
    gathers (``IGNT``'s ``index``), None for continuous actions. Every discrete ``u`` of
    IGNT-MAC is a one-hot joint action, so this is exact."""
    return jnp.argmax(u, axis=-1) if nets.discrete else None


def joint_value(
    nets: MACNets, critic: dict, features: Array, u: Array, state: Array, vs: Array | None = None
) -> JointValue:
    """``Q_jt(τ, F(u))``: ``features [..., N, H]``, ``u [..., N, w]`` (one-hot when discrete),
    ``state [..., S]``."""
    cond = state if nets.condition_on_state else None
    u_tilde, log_det = nets.transform.apply(critic["transform"], u, cond, onehot_index(nets, u))
    qs = nets.utility.apply(critic["utility"], features, u_tilde)
    q_jt, v = nets.mixer.apply(critic["mixer"], qs, state, features, u_tilde, vs)
    return JointValue(q_jt=q_jt, v=v, qs=qs, log_det=log_det)


def replace_own_action(u_onehot: Array) -> Array:
    """``u [..., N, A]`` -> ``[..., N(i), A(a), N, A]``: slot ``i`` set to action ``a``."""
    n, a = u_onehot.shape[-2:]
    own = jnp.eye(n, dtype=jnp.bool_)[:, None, :, None]  # [N, 1, N, 1]
    choice = jnp.eye(a, dtype=u_onehot.dtype)[None, :, None, :]  # [1, A, 1, A]
    return jnp.where(own, choice, u_onehot[..., None, None, :, :])


def own_action_values(
    nets: MACNets,
    critic: dict,
    features: Array,
    u_onehot: Array,
    state: Array,
    avail: Array,
    alpha: Array,
) -> tuple[Array, Array, Array]:
    """Every agent's alternatives, the others fixed (discrete actions).

    Returns ``(q_jt_alt [..., N, A], own_q [..., N, A], vs [..., N])``: the joint value when
    agent ``i`` switches to ``a``, agent ``i``'s own utility there, and its soft value
    ``α logsumexp(own_q / α)`` (FOP's ``V_i``, held fixed over the alternatives) over every
    action, as the FOP release (``src/learners/fop_learner.py`` lines 153-154), or over the
    available ones under ``fop_soft_values: available``.
    """
    n = u_onehot.shape[-2]
    alt = replace_own_action(u_onehot)
    # FOP's soft values over every action, as the FOP release (``fop_soft_values: all``), or
    # over the available ones.
    over = avail if nets.soft_values_over_available else None
    # The features and the state are shared by the N x A alternatives of a step: they enter
    # with singleton alternative axes and broadcast, so that every layer's feature or state
    # part (the utility's feature matmul, QMIX's hypernetworks, V(s), the state rows of
    # QTRAN's, FOP's and a state-conditioned transform's first layers) runs once per step.
    feats_shared = features[..., None, None, :, :]  # [..., 1, 1, N, H]
    state_shared = state[..., None, None, :]  # [..., 1, 1, S]
    cond = state_shared if nets.condition_on_state else None
    u_tilde, _ = nets.transform.apply(critic["transform"], alt, cond, onehot_index(nets, alt))
    qs_alt = nets.utility.apply(critic["utility"], feats_shared, u_tilde)  # [..., N, A, N]
    own_q = jnp.einsum("...iaj,ij->...ia", qs_alt, jnp.eye(n, dtype=qs_alt.dtype))
    vs = soft_value(own_q, alpha, over)
    vs_alt = jnp.broadcast_to(vs[..., None, None, :], qs_alt.shape)
    q_jt_alt, _ = nets.mixer.apply(
        critic["mixer"], qs_alt, state_shared, feats_shared, u_tilde, vs_alt
    )
    return q_jt_alt, own_q, vs


def own_soft_values(
    nets: MACNets,
    critic: dict,
    features: Array,
    u_onehot: Array,
    state: Array,
    avail: Array,
    alpha: Array,
) -> Array:
    """FOP's soft values alone, ``vs [..., N]``: :func:`own_action_values`' third output with
    less work (discrete actions).

    ``V_i`` reads agent ``i``'s own utility at each of its alternatives, ``Q_i(z_i, F(u^{i←a})_i)``,
    and nothing else of them: so only slot ``i`` of the transformed alternatives is computed
    (``IGNT.slot``: the bijections after agent ``i``'s last one are skipped, about half of
    them in one pass), the utility runs on that slot alone (not on all ``N``), and the mixer
    not at all."""
    n = u_onehot.shape[-2]
    alt = replace_own_action(u_onehot)  # [..., N(i), A, N, A]
    over = avail if nets.soft_values_over_available else None
    cond = state[..., None, :] if nets.condition_on_state else None  # shared by the A choices
    own_q = []
    for i in range(n):
        u_i = alt[..., i, :, :, :]  # [..., A, N, A]: agent i at each of its actions
        slot = nets.transform.apply(
            critic["transform"], u_i, i, cond, onehot_index(nets, u_i), method=IGNT.slot
        )  # [..., A, w]
        own_q.append(nets.utility.apply(critic["utility"], features[..., None, i, :], slot))
    return soft_value(jnp.stack(own_q, axis=-2), alpha, over)


# Every agent's every alternative holds ``[B, N, A, N, width]`` per layer and time step (1c3s5z:
# 32 x 9 x 15 x 9 x 128 floats, 20 MB); all of an episode's steps at once exceed the memory
# of 4 seeds on a CPU. :func:`over_time` evaluates them a slice of steps at a time, each
# slice's layer at most this many bytes per seed: on 3s_vs_5z (4 seeds, 250 steps) the
# compiled chunk of fop_ignt needed 10.2 GB of temporaries with 256 MB slices (the whole
# episode at once) and 2.2 GB with 16 MB slices (XLA keeps several layers of a slice alive).
# Short slices are also faster, as their layers stay in the CPU's caches: fop_ignt's update on
# 3s_vs_5z took 2.5 s with 1 MB slices (one step) against 3.9 s with 16 MB (30 steps), and
# 2.7-2.9 s with 2-4 MB (experiments/bench/alternative_slices.py).
ALTERNATIVES_SLICE_BYTES = 2**20


def slice_steps(steps: int, lead: tuple, n: int, a: int, width: int, slots: int) -> int:
    """Time steps per slice of :func:`over_time`: as many as keep one layer of a slice's
    alternatives within :data:`ALTERNATIVES_SLICE_BYTES`, at least one and at most ``steps``.

    One step holds ``lead x N x A`` alternatives of ``slots`` slots' layers each, ``width``
    floats per slot: ``slots = N`` for the whole joint actions (:func:`own_action_values`, a
    utility on every slot), 1 for the soft values' own slot (:func:`own_soft_values`)."""
    per_step_bytes = 4 * math.prod(lead) * n * a * slots * width
    return int(min(steps, max(1, ALTERNATIVES_SLICE_BYTES // per_step_bytes)))


def over_time(
    per_step,
    nets: MACNets,
    critic: dict,
    features: Array,
    u_onehot: Array,
    state: Array,
    avail: Array,
    alpha: Array,
    *,
    slots: int | None = None,
):
    """``per_step`` (:func:`own_action_values` or :func:`own_soft_values`) on ``[T, B, ...]``
    inputs, a slice of time steps at a time (``jax.lax.map``), with no gradient: the same
    numbers in bounded memory. ``slots``: how many slots of each alternative ``per_step``
    holds (:func:`slice_steps`; ``N``, the whole joint action, when None).

    Their uses take none: FOP's soft values ``V_i`` enter its mixer only through the
    detached advantage (:class:`ignt_jax.nn.mixers.FOPMixer`), and the exact actor loss
    reads the alternatives of critics held fixed."""
    critic, features, u_onehot, state, avail, alpha = jax.lax.stop_gradient(
        (critic, features, u_onehot, state, avail, alpha)
    )
    steps, lead = features.shape[0], features.shape[1:-2]
    n, a = u_onehot.shape[-2:]
    transform_width = 0 if nets.transform.identity else nets.transform.hidden  # X_mac: no layers
    width = max(transform_width, nets.utility.hidden_dim, nets.action_width)
    return jax.lax.map(
        lambda x: per_step(nets, critic, *x, alpha),
        (features, u_onehot, state, avail),
        batch_size=slice_steps(steps, lead, n, a, width, n if slots is None else slots),
    )


# ----- the actors -------------------------------------------------------------------------
def policy_sample(
    nets: MACNets, key: Array, out: Array, avail: Array
) -> tuple[Array, Array, Array]:
    """Sample from the policy head ``out``: ``-> (actions, critic input u, Σ_i log π_i)``.

    Discrete: actions ``[..., N]`` int, ``u`` one-hot; continuous: pre-squash ``u`` (= actions).
    """
    if nets.discrete:
        logits = masked_logits(out, avail)
        actions = jax.random.categorical(key, logits, axis=-1)
        log_p = jnp.take_along_axis(categorical_log_probs(out, avail), actions[..., None], axis=-1)[
            ..., 0
        ]
        return actions, jax.nn.one_hot(actions, nets.action_width), jnp.sum(log_p, axis=-1)
    mean, log_std = split_gaussian_head(out)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return u, u, jnp.sum(tanh_gaussian_log_prob(u, mean, log_std), axis=-1)


def policy_mode(nets: MACNets, out: Array, avail: Array) -> tuple[Array, Array]:
    """The policies' modes (greedy execution, QTRAN's "optimal" action): ``(actions, u)``."""
    if nets.discrete:
        actions = jnp.argmax(masked_logits(out, avail), axis=-1)
        return actions, jax.nn.one_hot(actions, nets.action_width)
    mean, _ = split_gaussian_head(out)
    return mean, mean


def first_critic(params: dict) -> dict:
    """Critic 0 of the ``C`` critics stacked in ``params["critic"]`` (what acting reads of
    them: its encoder for ``actor_torso: critic``, its transform for ``execute:
    transformed``)."""
    return jax.tree.map(lambda x: x[0], params["critic"])


def make_actor_act(nets: MACNets):
    """The ``act`` of an actor-critic (see ``ignt_jax.algos.base.ActFn``): decentralised
    execution, each agent's own action from its own policy."""

    def act(params, hidden, obs, last_action, avail, key, t_env, explore: bool):
        del t_env
        inputs = agent_inputs(obs, last_action)
        if nets.actor_on_critic:  # the first critic's torso, the actors' head on its features
            encoder = first_critic(params)["encoder"]
            hidden, features = agent_step(nets.encoder, encoder, hidden, inputs)
            out = nets.actor.apply(params["actor"], features)
        else:
            hidden, out = agent_step(nets.actor, params["actor"], hidden, inputs)
        if explore:
            actions, _, _ = policy_sample(nets, key, out, avail)
        else:
            actions, _ = policy_mode(nets, out, avail)
        return actions, hidden

    return act


def make_transformed_execution(nets: MACNets):
    """``execute: transformed`` (see ``ignt_jax.algos.base.ExecuteFn``): the joint action
    ``F(u)`` of the first critic's transform, executed in place of ``u`` (pre-squash; the
    rollout squashes it as it squashes ``u``). Continuous actions only."""

    def execute(params, state, actions):
        first = first_critic(params)["transform"]
        cond = state if nets.condition_on_state else None
        u_tilde, _ = nets.transform.apply(first, actions, cond)
        return u_tilde

    return execute


def score_function_term(log_pi: Array, weight: Array, value: Array) -> Array:
    """A surrogate whose gradient is ``∇ log_pi · weight`` and whose value is ``value``.

    ``weight`` and ``value`` are held fixed (stop-gradient); ``log_pi - sg(log_pi)`` is 0 in
    value and ``∇ log_pi`` in gradient, so the reported loss stays the estimate of the
    objective (comparable across estimators) while the gradient is the score function's.
    """
    weight, value = jax.lax.stop_gradient(weight), jax.lax.stop_gradient(value)
    return value + (log_pi - jax.lax.stop_gradient(log_pi)) * weight


def discrete_actor_loss(
    estimator: str,
    nets: MACNets,
    actor_out: Array,
    actor_out_sg: Array,
    avail: Array,
    mask: Array,
    alpha: Array,
    keys: tuple[Array, Array],
    alternatives_q,
    current_q,
) -> tuple[Array, Array]:
    """The actor loss of discrete policies (Eqs. 15-16) ``-> (loss [], entropy [T, B, N])``.

    ``actor_out [T, B, N, A]`` (with gradient) and its stop-gradient copy, ``avail``, ``mask
    [T, B]``; ``keys = (key_sample, key_baseline)``; ``alternatives_q(u) -> [T, B, N, A]``
    (every agent's alternatives, the others at ``u``) and ``current_q(u) -> [T, B]`` (the
    joint value at ``u``), both from the current critics held fixed. The objective, minimised,
    is ``E_{u~π}[α Σ_i log π_i(u_i) − Q_jt(τ, F(u))]`` per step, and all three estimators are
    unbiased for its gradient (``tests/test_actor_estimators.py`` checks it by enumeration):

    * ``exact`` (Eq. 15): one fresh joint sample ``u ~ π``; for each agent ``i`` the exact
      expectation over its own action, the others fixed at ``u_{-i}``:
      ``Σ_a π_i(a)(α log π_i(a) − Q_jt(τ, F(u^{i←a})))``. ``N·A`` joint actions per step.
      (With FOP's mixer the soft values ``V_j`` are held at ``u``'s over the alternatives,
      as :func:`own_action_values` does, which makes it an approximation of that expectation.)
    * ``sample`` (Eq. 16 as written): the score function at the same fresh on-policy sample,
      ``∇ log π_i(u_i)[α log π_i(u_i) − Q_jt(τ, F(u))]`` (the paper's ascent direction,
      negated). Fresh, not the replayed actions: the replayed ones come from older policies,
      and the score function is unbiased only under the current ``π``. One joint action per
      step; the other agents' ``α log π_j`` terms are dropped (independent of ``u_i``, so
      baselines of zero mean).
    * ``sample_baseline``: Eq. 16 with ``Q_jt(τ, F(u'))`` subtracted from the weight, ``u'``
      a second independent on-policy sample: a single-sample estimate of the state value
      ``E_u Q_jt(τ, F(u))``, which depends on ``τ`` only (so the gradient stays unbiased) and
      takes away the offset of ``Q_jt`` (tens on SMAC) that dominates the score function's
      variance. No per-agent alternatives: one joint action more than ``sample``.

    The reported loss is ``Σ_i`` of the per-agent objective's estimate for every estimator
    (same expectation), the gradient the estimator's.
    """
    key_sample, key_baseline = keys
    log_p = categorical_log_probs(actor_out, avail)  # [T, B, N, A]
    probs = jnp.exp(log_p)
    entropy = categorical_entropy(log_p, avail)  # [T, B, N]
    actions, u, _ = policy_sample(nets, key_sample, actor_out_sg, avail)
    if estimator == "exact":
        q_alt = alternatives_q(u)
        per_agent = jnp.sum(jnp.where(avail, probs * (alpha * log_p - q_alt), 0.0), axis=-1)
    else:
        log_pi = jnp.take_along_axis(log_p, actions[..., None], axis=-1)[..., 0]  # [T, B, N]
        q = current_q(u)[..., None]  # [T, B, 1]
        value = alpha * log_pi - q
        weight = value
        if estimator == "sample_baseline":
            _, u_base, _ = policy_sample(nets, key_baseline, actor_out_sg, avail)
            weight = value + current_q(u_base)[..., None]
        elif estimator != "sample":
            raise ValueError(f"unknown actor_estimator {estimator!r}")
        per_agent = score_function_term(log_pi, weight, value)
    return masked_mean(jnp.sum(per_agent, axis=-1), mask), entropy


# ----- the losses -------------------------------------------------------------------------
def mac_losses(
    nets: MACNets,
    params: dict,
    target_critic: dict,
    ep: Episode,
    key: Array,
    t_env: Array,
    *,
    gamma: float,
    td_lambda: float,
    alpha_schedule: Temperature,
    ent_target: float,
    actor_estimator: str,
    qtran_opt_coef: float,
    qtran_nopt_coef: float,
) -> tuple[Array, dict[str, Array]]:
    """Critic (Eq. 12), actor (Eqs. 15–16) and temperature losses on time-major episodes.

    The hyperparameters are arguments (:func:`loss_hyperparameters` reads them from a
    config): ``gamma`` and ``td_lambda`` for the targets, α's schedule and the target entropy
    (``alpha_schedule.tuned``), the discrete actors' ``actor_estimator``, QTRAN's coefficients.

    ``params["critic"]`` and ``target_critic`` hold ``C`` critics on a leading axis: each is
    fitted to one target built from the minimum over the target critics, and the actors
    follow the minimum over the critics (FOP's twin critics; ``C = 1`` is a single critic).
    """
    T, B = ep.reward.shape
    n, hdim = nets.n_agents, nets.encoder.hidden_dim
    key_next, key_others, key_cont = jax.random.split(key, 3)
    alpha = jax.lax.stop_gradient(temperature(alpha_schedule, params["log_alpha"], t_env))
    inputs = episode_inputs(ep)  # [T+1, B, N, in]
    h0 = jnp.zeros((B, n, hdim))
    encode = jax.vmap(lambda encoder: unroll(nets.encoder, encoder, inputs, h0)[0])
    feats = encode(params["critic"]["encoder"])  # [C, T+1, B, N, H]
    target_feats = encode(target_critic["encoder"])
    if nets.actor_on_critic:  # the critic loss alone trains the shared torso
        actor_out = nets.actor.apply(params["actor"], jax.lax.stop_gradient(feats[0]))
    else:
        actor_out, _ = unroll(nets.actor, params["actor"], inputs, h0)  # [T+1, B, N, out]
    actor_out_sg = jax.lax.stop_gradient(actor_out)
    mask = ep.mask.astype(jnp.float32)
    avail = ep.avail

    u_taken = jax.nn.one_hot(ep.actions, nets.action_width) if nets.discrete else ep.actions

    def values(critic, f, u, state, av):
        """One critic's joint value at ``u``, with FOP's soft values where its mixer needs them."""
        vs = None
        if nets.mixer.kind == "fop":
            vs = over_time(own_soft_values, nets, critic, f, u, state, av, alpha, slots=1)
        return joint_value(nets, critic, f, u, state, vs)

    each_critic = jax.vmap(values, in_axes=(0, 0, None, None, None))  # JointValue, leaves [C, ...]

    # Critic: Eq. 12 (next actions from the current policies, values from the target critics).
    _, u_next, logp_next = policy_sample(nets, key_next, actor_out_sg[1:], avail[1:])
    target_next = each_critic(target_critic, target_feats[:, 1:], u_next, ep.state[1:], avail[1:])
    next_v = jnp.min(target_next.q_jt, axis=0) - alpha * logp_next
    targets = jax.lax.stop_gradient(
        td_lambda_targets(ep.reward, ep.terminated, ep.mask, next_v, gamma, td_lambda)
    )
    taken = each_critic(params["critic"], feats[:, :-1], u_taken, ep.state[:-1], avail[:-1])
    metrics = {
        "td_error_abs": masked_mean(jnp.abs(taken.q_jt[0] - targets), mask),
        "q_taken": masked_mean(taken.q_jt[0], mask),
        "log_det_abs": masked_mean(jnp.abs(taken.log_det), mask),
    }
    if nets.mixer.kind == "qtran":
        # The policies' modes stand in for QTRAN's greedy actions.
        _, u_opt = policy_mode(nets, actor_out_sg[:-1], avail[:-1])
        opt = each_critic(params["critic"], feats[:, :-1], u_opt, ep.state[:-1], avail[:-1])

        def qtran_parts(taken: JointValue, opt: JointValue) -> dict[str, Array]:
            return qtran_losses(
                q_jt=taken.q_jt,
                v=taken.v,
                q_jt_opt=opt.q_jt,
                sum_q_chosen=jnp.sum(taken.qs, axis=-1),
                sum_q_opt=jnp.sum(opt.qs, axis=-1),
                td_target=targets,
                mask=mask,
                opt_coef=qtran_opt_coef,
                nopt_coef=qtran_nopt_coef,
            )

        q = jax.vmap(qtran_parts)(taken, opt)  # every part [C]
        critic_loss = jnp.sum(q["loss"])
        metrics |= {
            "qtran_td": jnp.mean(q["td"]),
            "qtran_opt": jnp.mean(q["opt"]),
            "qtran_nopt": jnp.mean(q["nopt"]),
            "qtran_gap": masked_mean(jnp.abs(taken.q_jt - jnp.sum(taken.qs, axis=-1)), mask),
        }
    else:
        critic_loss = critics_td_loss(taken.q_jt, targets, mask)

    # Actor: Eqs. 15-16 against the current critics (their parameters held fixed).
    critic_sg = jax.lax.stop_gradient(params["critic"])
    feats_sg = jax.lax.stop_gradient(feats[:, :-1])

    def current_q(u: Array) -> Array:
        """``min_c Q_jt,c(τ, F_c(u))`` of the current critics at joint actions ``u``: ``[T, B]``."""
        return jnp.min(each_critic(critic_sg, feats_sg, u, ep.state[:-1], avail[:-1]).q_jt, axis=0)

    if nets.discrete:

        def alternatives_q(u_others: Array) -> Array:
            """``min_c`` of every agent's alternatives, the others at ``u_others``: ``[T, B, N, A]``."""
            q_alt = jax.vmap(
                lambda critic, f: over_time(
                    own_action_values, nets, critic, f, u_others, ep.state[:-1], avail[:-1], alpha
                )[0]
            )(critic_sg, feats_sg)
            return jnp.min(q_alt, axis=0)

        actor_loss, entropy = discrete_actor_loss(
            actor_estimator,
            nets,
            actor_out[:-1],
            actor_out_sg[:-1],
            avail[:-1],
            mask,
            alpha,
            (key_others, key_cont),
            alternatives_q,
            current_q,
        )
    else:
        # Every estimator: the reparameterised single-sample gradient through F. Eq. 16's
        # score function ∇ log π(u)[Q_jt(τ, F(u)) − α log π(u)] and the pathwise gradient of
        # α log π(u_φ(ε)) − Q_jt(τ, F(u_φ(ε))), u = mean + std·ε, are two unbiased estimators
        # of the same ∇ E_π[α log π − Q_jt]; the pathwise one (∂Q_jt/∂ũ · ∂F/∂u · ∂u/∂φ) is
        # kept for its lower variance, so "exact", "sample" and "sample_baseline" coincide
        # here (a baseline does not move a pathwise gradient). One joint action per step.
        _, u, logp = policy_sample(nets, key_cont, actor_out[:-1], avail[:-1])
        actor_loss = masked_mean(alpha * logp - current_q(u), mask)
        entropy = jnp.broadcast_to((-logp / n)[..., None], (T, B, n))
    # Temperature (auto mode): raise α while the entropy is below its target.
    alpha_loss = 0.0
    if alpha_schedule.tuned:
        alpha_loss = -params["log_alpha"] * jax.lax.stop_gradient(
            masked_mean(ent_target - entropy, mask[..., None])
        )
    metrics |= {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "entropy": masked_mean(entropy, mask[..., None]),
        "alpha": alpha,
    }
    loss = critic_loss + actor_loss + alpha_loss
    return loss, metrics | {"loss": loss}


def loss_hyperparameters(config: Config, env: Env) -> dict:
    """:func:`mac_losses`' keyword arguments from ``config``: the soft actor-critics', the
    discrete actors' estimator and QTRAN's coefficients."""
    return soft_hyperparameters(config, env) | {
        "actor_estimator": config.actor_estimator,
        "qtran_opt_coef": config.qtran_opt_coef,
        "qtran_nopt_coef": config.qtran_nopt_coef,
    }


def make_optimizer_tree(config: Config, params: dict) -> optax.GradientTransformation:
    """Separate clipped optimisers for the actor, the critic and the temperature."""
    labels = {k: jax.tree.map(lambda _, k=k: k, v) for k, v in params.items()}
    return optax.multi_transform(
        {
            "actor": make_optimizer(config, config.actor_lr),
            "critic": make_optimizer(config, config.lr),
            "log_alpha": optax.adam(3e-4),
        },
        labels,
    )


def make_mac(config: Config, env: Env) -> Algorithm:
    """IGNT-MAC (``*_ignt``) or its ablation without the transform (``*_mac``)."""
    nets = make_nets(config, env)
    hyper = loss_hyperparameters(config, env)
    optimizer_for = lambda params: make_optimizer_tree(config, params)  # noqa: E731

    def init(key: Array) -> LearnerState:
        key, key_torch = jax.random.split(key)
        params = init_params(nets, key, env.obs_dim, env.state_dim, config.n_critics)
        params = initialise_as(config, params, key_torch)
        if config.alpha_mode == "auto":
            params["log_alpha"] = jnp.log(jnp.float32(config.alpha_start))
        return LearnerState(
            params=params, target_params=params, opt_state=optimizer_for(params).init(params)
        )

    def update(learner: LearnerState, episodes: Episode, key: Array, t_env: Array):
        ep = time_major(episodes)
        loss_fn = lambda p: mac_losses(  # noqa: E731
            nets, p, learner.target_params["critic"], ep, key, t_env, **hyper
        )
        return gradient_step(learner, loss_fn, optimizer_for(learner.params))

    return Algorithm(
        init=init,
        init_hidden=zero_hidden(env.num_agents, config.hidden_dim),
        act=make_actor_act(nets),
        update=update,
        target_update_interval=config.target_update_interval,
        transformed_execution=None if nets.discrete else make_transformed_execution(nets),
    )
