"""A small saved policy: what decentralised acting needs, and nothing of the training state.

Layout inside a run directory::

    policies/policy_000012000.msgpack   # one file per evaluation, named by env steps

Each file is flax msgpack (never pickle) of ``{"format", "env_steps", "env", "config",
"params"}``: ``config`` is the run's config as JSON text, ``params`` the acting subtree of the
learner's parameters for every seed of the run (leading seed axis ``[S, ...]``): the agent
Q-network (``"agent"``) of VDN / QMIX / QTRAN, the actor (``"actor"``) of FOP and IGNT-MAC
(with ``actor_torso: critic``, the actors' head and the critics' recurrent encoders, the
torso it reads). The critics' other parts, mixers, transforms, target copies, optimiser
states and the replay are left out: a policy acts from per-agent observations only (CTDE's
decentralised execution).

``load_policy(run_dir)`` gives a :class:`Policy` that acts with the algorithm's own ``act``
(``ignt_jax.algos.base.ActFn``), greedy by default: argmax Q for value-based methods, the
policy's mode for actor-critics (``policy_mode``: the argmax of the logits or the Gaussian's
mean, squashed onto the action box).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

import envs
from envs.core import Env
from ignt_jax.algos import make_algorithm
from ignt_jax.algos.base import Algorithm
from ignt_jax.algos.episode import action_input_dim
from ignt_jax.config import Config
from ignt_jax.io.checkpoint import atomic_write
from ignt_jax.training.rollout import to_env_actions

Array = jax.Array

FORMAT_VERSION = 1
POLICY_DIR = "policies"
_POLICY_RE = re.compile(r"^policy_(\d{9,})\.msgpack$")


def acting_params(config: Config, params: dict) -> dict:
    """The subtrees of the learner's ``params`` that ``act`` reads: ``{"agent"}``
    (value-based), ``{"actor"}`` (FOP, IGNT-MAC), and the critics' recurrent encoders as well,
    ``{"actor", "critic": {"encoder"}}``, where the actors are a head on the critic's torso
    (``actor_torso: critic``)."""
    if config.family == "value":
        return {"agent": params["agent"]}
    if config.actor_torso == "critic":
        return {"actor": params["actor"], "critic": {"encoder": params["critic"]["encoder"]}}
    return {"actor": params["actor"]}


def policy_path(run_dir: str | os.PathLike[str], env_steps: int) -> Path:
    """``run_dir/policies/policy_{env_steps:09d}.msgpack``."""
    return Path(run_dir) / POLICY_DIR / f"policy_{env_steps:09d}.msgpack"


def list_policies(run_dir: str | os.PathLike[str]) -> list[tuple[int, Path]]:
    """``[(env_steps, path)]`` of the policies saved in ``run_dir``, oldest first."""
    directory = Path(run_dir) / POLICY_DIR
    if not directory.is_dir():
        return []
    found = [(_POLICY_RE.match(p.name), p) for p in directory.iterdir()]
    return sorted((int(m.group(1)), p) for m, p in found if m)


def save_policy(run_dir: str | os.PathLike[str], env_steps: int, config: Config, params) -> Path:
    """Write every seed's acting parameters (``params``: the learner's, leading seed axis
    ``[S, ...]``) with the config to :func:`policy_path` atomically (temp file, fsync,
    ``os.replace``, via :func:`ignt_jax.io.checkpoint.atomic_write`); ``-> the path``."""
    if isinstance(config, dict):
        config = Config.from_dict(config)
    acting = jax.tree.map(lambda x: np.asarray(x), jax.device_get(acting_params(config, params)))
    payload = {
        "format": FORMAT_VERSION,
        "env_steps": int(env_steps),
        "env": config.env,
        "config": json.dumps(config.to_dict(), sort_keys=True),
        "params": serialization.to_state_dict(acting),
    }
    path = policy_path(run_dir, int(env_steps))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, serialization.msgpack_serialize(payload))
    return path


def find_policy(path_or_run_dir: str | os.PathLike[str], step: int | None = None) -> Path:
    """The policy file at ``path_or_run_dir`` (a file), or in that run directory: the one saved
    at env step ``step``, the latest by default. ``FileNotFoundError`` names what there is."""
    path = Path(path_or_run_dir)
    if path.is_file():
        return path
    saved = list_policies(path)
    if not saved:
        raise FileNotFoundError(f"no saved policy under {path / POLICY_DIR}")
    if step is None:
        return saved[-1][1]
    for steps, found in saved:
        if steps == step:
            return found
    raise FileNotFoundError(
        f"no policy at env step {step} in {path / POLICY_DIR}; saved steps: "
        + ", ".join(str(s) for s, _ in saved)
    )


def load_policy(
    path_or_run_dir: str | os.PathLike[str], step: int | None = None, seed_index: int = 0
) -> Policy:
    """Load a saved policy (see :func:`find_policy`) for seed ``seed_index`` of its run."""
    path = find_policy(path_or_run_dir, step)
    payload = serialization.msgpack_restore(path.read_bytes())
    if payload.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: policy format {payload.get('format')!r}, expected 1")
    config = Config.from_dict(json.loads(payload["config"]))
    stacked = payload["params"]
    n_seeds = int(jax.tree.leaves(stacked)[0].shape[0])
    if not 0 <= seed_index < n_seeds:
        raise IndexError(f"{path}: seed_index {seed_index} out of range for {n_seeds} seed(s)")
    params = jax.tree.map(lambda x: jnp.asarray(x[seed_index]), stacked)
    env = envs.make(config.env, **config.env_params)
    return Policy(
        config=config,
        env=env,
        params=params,
        env_steps=int(payload["env_steps"]),
        seed=config.seed + seed_index,
        n_seeds=n_seeds,
        path=path,
    )


@dataclass(frozen=True, eq=False)
class Policy:
    """One seed's trained agents, acting from per-agent observations.

    ``params`` holds the acting subtrees (``{"agent": ...}``, ``{"actor": ...}``, or the
    actors' head with the critic's torso, ``{"actor": ..., "critic": {"encoder": ...}}``), which the
    algorithm's ``act`` reads; ``seed`` is the seed that trained it.
    """

    config: Config
    env: Env
    params: Any
    env_steps: int
    seed: int
    n_seeds: int
    path: Path | None = None

    @cached_property
    def algo(self) -> Algorithm:
        return make_algorithm(self.config, self.env)

    @cached_property
    def _jitted_act(self):
        # explore is a Python bool in ActFn: one compiled function per value
        return {
            explore: jax.jit(
                lambda params, hidden, obs, last, avail, key, t_env, explore=explore: self.algo.act(
                    params, hidden, obs, last, avail, key, t_env, explore
                )
            )
            for explore in (False, True)
        }

    def reset(self, batch: int | None = None) -> Array:
        """A fresh recurrent state: ``[N, H]``, or ``[batch, N, H]``."""
        hidden = self.algo.init_hidden(1 if batch is None else batch)
        return hidden[0] if batch is None else hidden

    def act(
        self,
        obs,
        avail=None,
        hidden=None,
        last_action=None,
        *,
        explore: bool = False,
        key: Array | None = None,
    ) -> tuple[Array, Array]:
        """``obs [N, O]`` (or ``[B, N, O]``), ``avail [N, n_actions]`` bool (``None``: each
        agent's true actions), ``hidden`` from :meth:`reset` or the last call (``None``:
        fresh), ``last_action`` the actions this policy returned at the previous step
        (``None`` at an episode's start) ``-> (actions, hidden)``.

        Actions are what the env executes: ints ``[N]`` (discrete) or floats ``[N, d]`` on the
        action boxes (continuous). Greedy unless ``explore`` (ε-greedy / sampling, as in
        training at ``env_steps``, with ``key``).
        """
        env = self.env
        obs = jnp.asarray(obs, jnp.float32)
        single = obs.ndim == 2
        if single:
            obs = obs[None]
        batch = obs.shape[0]
        if obs.shape[1:] != (env.num_agents, env.obs_dim):
            raise ValueError(
                f"Policy.act: obs must be [N={env.num_agents}, O={env.obs_dim}] (zero-padded "
                f"rows) or [B, N, O], got {tuple(obs.shape[-2:]) if single else obs.shape}"
            )
        if hidden is None:
            hidden = self.reset(batch)
        else:
            hidden = jnp.asarray(hidden)[None] if single else jnp.asarray(hidden)
        avail = default_avail(env) if avail is None else jnp.asarray(avail, jnp.bool_)
        avail = jnp.broadcast_to(avail, (batch, *avail.shape[-2:]))
        last = last_action_inputs(env, last_action, batch, single)
        key = jax.random.PRNGKey(0) if key is None else key
        act = self._jitted_act[bool(explore)]
        actions, hidden = act(self.params, hidden, obs, last, avail, key, jnp.int32(self.env_steps))
        env_actions = jax.vmap(lambda a: to_env_actions(env, a)[0])(actions)
        return (env_actions[0], hidden[0]) if single else (env_actions, hidden)


def default_avail(env: Env) -> Array:
    """Each agent's true actions ``[N, n_actions]`` (padding masked); ``[N, 1]`` all True for
    continuous actions (nothing to mask, as ``Env.avail_actions``)."""
    if not env.discrete:
        return jnp.ones((env.num_agents, 1), jnp.bool_)
    return jnp.arange(env.n_actions)[None, :] < jnp.asarray(env.action_sizes)[:, None]


def last_action_inputs(env: Env, last_action, batch: int, single: bool) -> Array:
    """The last-action part of the agents' inputs ``[B, N, A]`` from the env actions the
    policy returned last: one-hot (discrete), or mapped from the action box back onto
    ``(-1, 1)``, the inverse of :func:`ignt_jax.training.rollout.to_env_actions` (continuous). Zeros
    at an episode's start, as in training rollouts."""
    n_in = action_input_dim(env)
    if last_action is None:
        return jnp.zeros((batch, env.num_agents, n_in), jnp.float32)
    last = jnp.asarray(last_action)
    last = last[None] if single else last
    if env.discrete:
        return jax.nn.one_hot(last.astype(jnp.int32), n_in)
    lows = jnp.array([s.low for s in env.agent_action_spaces], jnp.float32)[:, None]
    highs = jnp.array([s.high for s in env.agent_action_spaces], jnp.float32)[:, None]
    return 2.0 * (last.astype(jnp.float32) - lows) / (highs - lows) - 1.0
