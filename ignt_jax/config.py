"""The experiment configuration: one typed, frozen, validated dataclass.

Defaults are PyMARL's SMAC hyperparameters (docs/design.md §6.5) except where a field says
otherwise. Static, shape-deciding values live here; nothing is written back into a config
during training (derived values are properties).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ignt_jax.registry import ALGOS, spec

ACTOR_ESTIMATORS = ("exact", "sample", "sample_baseline")


class ConfigError(ValueError):
    """A bad configuration value; the message names the field and what is allowed."""


# The allowed values of every field that takes one of a few (validated below; the CLI's
# --help lists them).
CHOICES: dict[str, tuple] = {
    "algo": ALGOS,
    "optimizer": ("rmsprop", "adam"),
    "alpha_mode": ("anneal", "auto"),
    "init": ("torch", "flax"),
    "actor_estimator": ACTOR_ESTIMATORS,
    "transform": ("ignt", "identity"),
    "transform_order": ("forward", "reverse", "alternate"),
    "transform_trunk": ("separate", "shared"),
    "actor_torso": ("own", "critic"),
    "execute": ("decentralised", "transformed"),
    "critics": (0, 1, 2),
    "fop_soft_values": ("all", "available"),
}


@dataclass(frozen=True)
class Config:
    # ----- what to run
    algo: str = "vdn_ignt"
    env: str = "mpe:cooperative_navigation"
    env_params: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    seeds: int = 1  # number of seeds run side by side (vmapped): seed, seed+1, ...
    total_steps: int = 50_000  # env steps per seed
    # ----- rollouts and replay
    n_envs: int = 8  # episodes collected per iteration
    buffer_size: int = 5000  # episodes
    batch_size: int = 32  # episodes per update
    updates_per_iteration: int = 1
    # Env steps (of one seed) before the first update, JaxMARL's LEARNING_STARTS: updates start
    # once more than this many steps are collected and the buffer holds a batch. 0 (the
    # default): as PyMARL, as soon as the buffer holds a batch.
    learning_starts: int = 0
    # Time-outs as terminal (no bootstrap), as SMAC under its default continuing_episode=False
    # and PyMARL's episode runner store them; False (the default): a time-out is a truncation
    # and the target bootstraps from the next state.
    timeout_terminal: bool = False
    # Updates run on the sampled batch cut to the shortest of this many evenly spaced lengths
    # (up to the episode limit) that holds its longest episode, as PyMARL cuts each batch to
    # its longest episode (max_t_filled); the losses are unchanged (padding is masked). 1: every
    # update runs over the whole episode limit. Each length compiles its own update.
    length_buckets: int = 1
    # ----- optimisation
    gamma: float = 0.99
    lr: float = 5e-4  # critic / Q-network learning rate
    actor_lr: float = 5e-4
    optimizer: str = "rmsprop"
    rms_alpha: float = 0.99
    rms_eps: float = 1e-5
    grad_clip: float = 10.0
    target_update_interval: int = 200  # episodes between hard target refreshes
    td_lambda: float = 0.0  # 0: one-step targets
    # ----- networks
    hidden_dim: int = 64
    # "torch": every network of a PyTorch reference starts from PyTorch's defaults (nn.Linear,
    # nn.GRUCell; ignt_jax.nn.torch_init); "flax": flax's defaults (LeCun normal, zero biases).
    init: str = "torch"
    mixing_embed_dim: int = 32
    hypernet_embed: int = 64
    qtran_hidden: int = 64
    qtran_opt_coef: float = 1.0
    qtran_nopt_coef: float = 0.1
    fop_heads: int = 4
    # ----- FOP (the release)
    # Updates start once the replay holds this many episodes (and a batch): the FOP release's
    # burn_in_period (src/config/algs/fop.yaml line 25; ReplayBuffer.can_sample,
    # src/components/episode_buffer.py lines 232-233, counts episodes in the buffer). 0 (the
    # default): as soon as it holds a batch, as PyMARL.
    burn_in_episodes: int = 0
    # FOP's soft values V_i = α logsumexp(Q_i/α): "all" actions, as the release
    # (src/learners/fop_learner.py lines 153-154, 173-174), or the "available" ones only.
    fop_soft_values: str = "all"
    # ----- exploration (value-based)
    epsilon_start: float = 1.0
    epsilon_finish: float = 0.05
    epsilon_anneal_steps: int = 50_000
    # ----- temperature (actor-critics)
    alpha_mode: str = "anneal"  # "anneal" (FOP) or "auto" (entropy tuning)
    alpha_start: float = 0.5
    alpha_finish: float = 0.05
    alpha_anneal_steps: int = 50_000
    target_entropy_scale: float = 0.5  # auto: target = scale * max entropy (discrete)
    # ----- critics (actor-critics): 0 = as X's reference, 2 for FOP's structure, 1 otherwise
    critics: int = 0  # or 1, or 2 (targets and actors use the minimum, as in FOP / SAC)
    # ----- the IGNT transform
    # The actor's gradient estimator (IGNT-MAC): "exact" (Eq. 15, every agent's expectation
    # over its own actions), "sample" (Eq. 16, one joint sample, the score function) or
    # "sample_baseline" (Eq. 16 with a baseline that needs no per-agent alternatives).
    actor_estimator: str = "exact"
    # The actors' recurrent torso (IGNT-MAC): "own" (a recurrent network of their own) or
    # "critic" (a policy head on the first critic's recurrent features, held fixed for the
    # actor loss: one recurrent pass fewer forward and backward per update)
    actor_torso: str = "own"
    transform: str = "ignt"  # "ignt" or "identity"; set by the algo name unless given
    transform_passes: int = 1
    # width of g_i and h_i; 0: the narrowest power of two wider than their input, at least 64
    # (transforms.default_hidden: 64 on MPE, 128 on smac:8m, 256 on MMM2)
    transform_hidden: int = 0
    transform_order: str = "forward"
    # "separate": g_i and h_i are two MLPs; "shared": one trunk, two output layers (half
    # the transform's multiplies; experiments/bench/mac_cost.py measures it)
    transform_trunk: str = "separate"
    transform_condition_on_state: bool = False
    # "decentralised": the env executes each agent's own u_i (CTDE, the default); "transformed":
    # training rollouts execute the transformed joint action F(u) (the paper's Eq. 9 read
    # literally; IGNT-MAC with continuous actions), evaluation reports both
    execute: str = "decentralised"
    # ----- evaluation, logging, checkpoints
    eval_interval: int = 5_000  # env steps between evaluations (one compiled chunk)
    eval_episodes: int = 32
    checkpoint_every: int = 1  # chunks between checkpoints

    def __post_init__(self) -> None:
        _validate(self)

    # ----- derived values (computed, never stored)
    @property
    def family(self) -> str:
        """``value`` (VDN/QMIX/QTRAN), ``fop`` or ``mac`` (IGNT-MAC, any mixer): the
        registry's (:mod:`ignt_jax.registry`)."""
        return spec(self.algo).family

    @property
    def mixer(self) -> str:
        """X's critic structure (``vdn``, ``qmix``, ``qtran`` or ``fop``): the registry's."""
        return spec(self.algo).mixer

    @property
    def transform_kind(self) -> str:
        """``*_mac`` runs IGNT-MAC without the transform (the ablation); ``*_ignt`` uses the
        ``transform`` field (``ignt`` by default); the registry's spec says which."""
        return "identity" if spec(self.algo).transform == "identity" else self.transform

    @property
    def n_critics(self) -> int:
        """How many critics an actor-critic trains (``critics``, or X's reference: FOP and
        FOP+IGNT have two, IGNT-MAC with the other mixers one)."""
        if self.critics:
            return self.critics
        return 2 if self.mixer == "fop" else 1

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Config:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(
                f"unknown config field(s) {', '.join(unknown)}; valid fields: {', '.join(sorted(known))}"
            )
        return cls(**values)

    @classmethod
    def from_file(cls, path: str | Path) -> Config:
        return cls.from_dict(json.loads(Path(path).read_text()))

    def replace(self, **changes: Any) -> Config:
        return dataclasses.replace(self, **changes)


def _check(ok: bool, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"config field {name!r} = {value!r} is invalid: must be {allowed}")


def _validate(c: Config) -> None:
    for f in fields(c):
        value = getattr(c, f.name)
        expected = {"int": int, "float": (int, float), "str": str, "bool": bool}.get(str(f.type))
        if expected is not None:
            bad_bool = isinstance(value, bool) and str(f.type) in ("int", "float")
            _check(
                isinstance(value, expected) and not bad_bool,
                f.name,
                value,
                f"of type {f.type}",
            )
            if isinstance(value, float):
                _check(math.isfinite(value), f.name, value, "finite")
    _check(c.algo in ALGOS, "algo", c.algo, f"one of {', '.join(ALGOS)}")
    _check(isinstance(c.env_params, dict), "env_params", c.env_params, "a dict")
    for name in (
        "seeds",
        "total_steps",
        "n_envs",
        "buffer_size",
        "batch_size",
        "updates_per_iteration",
        "length_buckets",
        "target_update_interval",
        "hidden_dim",
        "mixing_embed_dim",
        "hypernet_embed",
        "qtran_hidden",
        "fop_heads",
        "transform_passes",
        "eval_interval",
        "eval_episodes",
        "checkpoint_every",
    ):
        _check(getattr(c, name) >= 1, name, getattr(c, name), "an integer >= 1")
    _check(c.seed >= 0, "seed", c.seed, "an integer >= 0")
    _check(
        c.transform_hidden >= 0,
        "transform_hidden",
        c.transform_hidden,
        "an integer >= 1, or 0 for the width that the input sets",
    )
    _check(0.0 <= c.gamma <= 1.0, "gamma", c.gamma, "in [0, 1]")
    _check(0.0 <= c.td_lambda <= 1.0, "td_lambda", c.td_lambda, "in [0, 1]")
    for name in ("lr", "actor_lr", "grad_clip", "rms_eps", "alpha_start", "alpha_finish"):
        _check(getattr(c, name) > 0, name, getattr(c, name), "> 0")
    _check(0.0 < c.rms_alpha < 1.0, "rms_alpha", c.rms_alpha, "in (0, 1)")
    for name in ("epsilon_start", "epsilon_finish"):
        _check(0.0 <= getattr(c, name) <= 1.0, name, getattr(c, name), "in [0, 1]")
    _check(c.learning_starts >= 0, "learning_starts", c.learning_starts, "an integer >= 0")
    _check(c.epsilon_anneal_steps >= 0, "epsilon_anneal_steps", c.epsilon_anneal_steps, ">= 0")
    _check(c.alpha_anneal_steps >= 0, "alpha_anneal_steps", c.alpha_anneal_steps, ">= 0")
    _check(
        0.0 < c.target_entropy_scale <= 1.0,
        "target_entropy_scale",
        c.target_entropy_scale,
        "in (0, 1]",
    )
    _check(
        c.critics in CHOICES["critics"],
        "critics",
        c.critics,
        "0 (the algorithm's reference), 1 or 2",
    )
    _check(
        c.family != "value" or c.critics in (0, 1),
        "critics",
        c.critics,
        f"0 or 1 for {c.algo!r} (a value-based method trains one Q-network)",
    )
    _check(c.optimizer in CHOICES["optimizer"], "optimizer", c.optimizer, "'rmsprop' or 'adam'")
    _check(c.alpha_mode in CHOICES["alpha_mode"], "alpha_mode", c.alpha_mode, "'anneal' or 'auto'")
    _check(c.init in CHOICES["init"], "init", c.init, "'torch' or 'flax'")
    _check(
        c.actor_estimator in ACTOR_ESTIMATORS,
        "actor_estimator",
        c.actor_estimator,
        f"one of {', '.join(ACTOR_ESTIMATORS)}",
    )
    _check(c.transform in CHOICES["transform"], "transform", c.transform, "'ignt' or 'identity'")
    _check(
        c.transform_order in CHOICES["transform_order"],
        "transform_order",
        c.transform_order,
        "'forward', 'reverse' or 'alternate'",
    )
    _check(
        c.actor_torso in CHOICES["actor_torso"], "actor_torso", c.actor_torso, "'own' or 'critic'"
    )
    _check(
        c.actor_torso == "own" or c.family == "mac",
        "actor_torso",
        c.actor_torso,
        "'own' for a value-based method or FOP ('critic' is IGNT-MAC's, X_ignt and X_mac)",
    )
    _check(
        c.transform_trunk in CHOICES["transform_trunk"],
        "transform_trunk",
        c.transform_trunk,
        "'separate' or 'shared'",
    )
    _check(
        c.execute in CHOICES["execute"],
        "execute",
        c.execute,
        "'decentralised' (each agent's own action) or 'transformed' (the joint action F(u))",
    )
    _check(
        c.execute == "decentralised" or c.family == "mac",
        "execute",
        c.execute,
        f"'decentralised' for {c.algo!r} (only IGNT-MAC, *_ignt and *_mac, has a transform to "
        "execute)",
    )
    _check(
        c.batch_size <= c.buffer_size,
        "batch_size",
        c.batch_size,
        f"<= buffer_size ({c.buffer_size})",
    )
    _check(
        0 <= c.burn_in_episodes <= c.buffer_size,
        "burn_in_episodes",
        c.burn_in_episodes,
        f"in [0, buffer_size ({c.buffer_size})]",
    )
    _check(
        c.fop_soft_values in CHOICES["fop_soft_values"],
        "fop_soft_values",
        c.fop_soft_values,
        "'all' (the FOP release) or 'available'",
    )


# ----- presets: named, documented compositions of config values -----------------------------
# Each PyMARL file is one dict of our field names, and a preset composes them as PyMARL's
# ``main.py`` composes ``default.yaml``, the env's yaml and the algorithm's yaml (later ones
# win). Fields a file does not set keep ``Config``'s defaults. The line numbers cite
# oxwhirl/pymarl at its last commit and the FOP release (liyheng/FOP) at its last commit.

# PyMARL ``src/config/default.yaml`` (lines 8, 30-41). ``rnn_hidden_dim`` -> hidden_dim; the
# agents see obs ‖ last action ‖ agent id (obs_last_action, obs_agent_id: True), as ours do.
PYMARL_DEFAULT = {
    "gamma": 0.99,
    "batch_size": 32,
    "buffer_size": 32,
    "lr": 0.0005,
    "actor_lr": 0.0005,  # default.yaml's lr (agents) where a learner has separate actors
    "optimizer": "rmsprop",
    "rms_alpha": 0.99,  # optim_alpha
    "rms_eps": 0.00001,  # optim_eps
    "grad_clip": 10.0,  # grad_norm_clip
    "hidden_dim": 64,  # rnn_hidden_dim
    # batch_size_run: 1 (line 8) with the episode runner, one gradient step per collected
    # episode once the buffer can sample a batch (src/run.py lines 169-179): eight envs collected side by
    # side with eight updates per iteration keep both that ratio and the target refreshes' ratio
    # to gradient steps (every 200 episodes = every 200 updates).
    "n_envs": 8,
    "updates_per_iteration": 8,
}

# PyMARL ``src/config/envs/sc2.yaml``: continuing_episode False (line 4: a time-out is
# terminal), test_nepisode 32, test_interval 10000, t_max 2050000 (lines 35-40). The reward
# settings (reward_death_value 10, reward_win 200, reward_scale_rate 20, reward_only_positive)
# are the SMAC env's constants (envs/smac/env.py).
PYMARL_SC2 = {
    "timeout_terminal": True,
    "eval_episodes": 32,
    "eval_interval": 10_000,
    "total_steps": 2_050_000,
}

# The algorithms' yaml files (``src/config/algs/``): ε-greedy 1 -> 0.05 over 50k steps, buffer
# 5000 episodes, target refresh every 200 episodes, double Q (ours always is).
_EPSILON = {"epsilon_start": 1.0, "epsilon_finish": 0.05, "epsilon_anneal_steps": 50_000}
PYMARL_ALGS = {
    # qmix.yaml lines 4-23 (hypernet_layers 2, as QMixer's default)
    "qmix": _EPSILON
    | {
        "buffer_size": 5000,
        "target_update_interval": 200,
        "mixing_embed_dim": 32,
        "hypernet_embed": 64,
    },
    # vdn.yaml lines 4-14
    "vdn": _EPSILON | {"buffer_size": 5000, "target_update_interval": 200},
    # qtran.yaml lines 4-25: mixing_embed_dim 64 is QTRAN's joint-network width; opt_loss 1,
    # nopt_min_loss 0.1
    "qtran": _EPSILON
    | {
        "buffer_size": 5000,
        "target_update_interval": 200,
        "qtran_hidden": 64,
        "qtran_opt_coef": 1.0,
        "qtran_nopt_coef": 0.1,
    },
    # FOP release ``src/config/algs/fop.yaml`` lines 3-25: ε 1 -> .05 over 50k steps for the
    # ε-mixed policy, target every 200, lr and c_lr 0.0005, td_lambda 0.8, buffer 5000,
    # mixing_embed_dim 32, n_head 4; the temperature max(0.05, 0.5 - t/2e5) of
    # ``src/learners/fop_learner.py`` line 54 is a linear 0.5 -> 0.05 over 9e4 steps.
    "fop": _EPSILON
    | {
        "buffer_size": 5000,
        "target_update_interval": 200,
        "lr": 0.0005,
        "actor_lr": 0.0005,
        "td_lambda": 0.8,
        "mixing_embed_dim": 32,
        "fop_heads": 4,
        "alpha_start": 0.5,
        "alpha_finish": 0.05,
        "alpha_anneal_steps": 90_000,
        "burn_in_episodes": 100,  # burn_in_period (fop.yaml line 25)
    },
}
# IGNT-MAC (X_ignt, X_mac) has X's critic and FOP's soft actors: X's file, then FOP's
# temperature schedule (the paper trains its actors as FOP's).
_FOP_TEMPERATURE = {
    k: PYMARL_ALGS["fop"][k] for k in ("alpha_start", "alpha_finish", "alpha_anneal_steps")
}
# ... and the paper's own actor gradient, Eq. 16's single-sample score function: the exact
# expectation (Eq. 15) evaluates every agent's every alternative, which makes X+IGNT several
# times slower than X on SMAC maps (experiments/bench/README.md), and learned no better on the
# matrix game (experiments/RESULTS.md).
_PAPER_ACTORS = _FOP_TEMPERATURE | {"actor_estimator": "sample"}

# Settings measured to learn on MPE's 25-step episodes at short budgets (the default CLI run):
# Adam at 1e-3, 4 updates per iteration, a small temperature (MPE's per-step rewards are about
# -1, and α = 0.5 would let entropy dominate), and flax's initialisation, with which they were
# tuned: the default run (vdn_ignt, 30k steps, 2 seeds) ended at -21.3 and -21.4 with it and at
# -20.6 and -28.4 with PyTorch's (random policy -26.2; experiments/RESULTS.md).
MPE = {
    "init": "flax",
    "eval_interval": 5_000,
    "buffer_size": 1000,
    "optimizer": "adam",
    "lr": 1e-3,
    "actor_lr": 1e-3,
    "updates_per_iteration": 4,
    "alpha_start": 0.05,
    "alpha_finish": 0.01,
    "alpha_anneal_steps": 20_000,
}
# One-step games: 8 episodes per iteration, one update each; the temperature schedule shortened
# to the budget. Value-based learners see uniformly random joint actions (ε stays 1), as in the
# QTRAN paper; the actor-critics learn from their own policies.
_GAME = {
    "total_steps": 8_000,
    "eval_interval": 2_000,
    "n_envs": 8,
    "buffer_size": 500,
    "batch_size": 32,
    "eval_episodes": 1,
    "target_update_interval": 40,
    "alpha_anneal_steps": 4_000,
}
MATRIX = _GAME | {"env": "games:matrix", "epsilon_finish": 1.0}
# FOP's ε-mixed policy ((1 - ε)π + ε/|A|) would stay uniform under the value-based learners'
# ε = 1: on the games FOP gets the release's schedule shortened to the budget, as α's is.
_FOP_GAME_EPSILON = {"epsilon_start": 1.0, "epsilon_finish": 0.05, "epsilon_anneal_steps": 4_000}
DIFFERENTIAL = _GAME | {"env": "games:differential", "alpha_start": 0.2, "alpha_finish": 0.01}

PRESETS = ("pymarl", "pymarl-parallel", "mpe", "matrix", "differential")


def pymarl_values(algo: str, parallel: bool = False) -> dict[str, Any]:
    """PyMARL's composition for ``algo`` on SMAC: default.yaml, sc2.yaml, then the algorithm's
    yaml (X_ignt / X_mac: X's, then FOP's temperature and the paper's Eq. 16 actors). ``parallel``: PyMARL's parallel runner
    (``batch_size_run: 8``, ``src/runners/parallel_runner.py``), one gradient step per 8
    collected episodes."""
    algo_spec = spec(algo)
    values = PYMARL_DEFAULT | PYMARL_SC2 | PYMARL_ALGS[algo_spec.mixer]
    if algo_spec.family == "mac":
        values |= _PAPER_ACTORS
    if parallel:
        values |= {"n_envs": 8, "updates_per_iteration": 1}
    return values


def preset(name: str, **overrides: Any) -> Config:
    """A validated ``Config`` from the named preset, ``overrides`` applied last.

    * ``pymarl``: PyMARL's ``default.yaml`` + ``sc2.yaml`` + the algorithm's yaml (FOP: the
      FOP release's ``fop.yaml``), as those files set them (:func:`pymarl_values`);
    * ``pymarl-parallel``: the same with PyMARL's parallel runner (one gradient step per 8
      episodes), for runs that cannot afford one per episode;
    * ``mpe``: settings measured to learn on MPE (the CLI's default run is
      ``preset("mpe", seeds=2, total_steps=30_000)``);
    * ``matrix`` / ``differential``: the one-step games' experiments (their env included).

    ``algo`` is taken from ``overrides`` (default: ``Config``'s).
    """
    algo = overrides.get("algo", Config.algo)
    if algo not in ALGOS:
        raise ConfigError(
            f"config field 'algo' = {algo!r} is invalid: must be one of {', '.join(ALGOS)}"
        )
    if name in ("pymarl", "pymarl-parallel"):
        values = pymarl_values(algo, parallel=name == "pymarl-parallel")
    elif name == "mpe":
        values = dict(MPE)
    elif name in ("matrix", "differential"):
        values = dict(MATRIX if name == "matrix" else DIFFERENTIAL)
        if spec(algo).family == "fop":
            values |= _FOP_GAME_EPSILON
    else:
        raise ConfigError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return Config.from_dict(values | overrides)


def default_preset(env: str) -> str:
    """The preset a run of ``env`` gets when none is named: ``pymarl`` for SMAC maps, ``mpe``
    for MPE, the game's own for the one-step games."""
    family = env.split(":", 1)[0]
    if family == "smac":
        return "pymarl"
    if env == "games:matrix":
        return "matrix"
    if env == "games:differential":
        return "differential"
    return "mpe"
