"""How far apart a run's critic puts each agent's actions, on the run's own replayed episodes.

For every real step and every agent with at least two available actions, the spread of the
agent's action values over its available actions (``max - min``) is the signal its policy can
follow: a value-based agent acts greedily on ``Q_i(τ_i, ·)``; an IGNT-MAC actor's exact
objective (Eq. 15) is minimised by ``softmax(Q_jt(τ, F(u^{i←a})) / α)`` over its actions
``a``, the other agents' fixed; FOP's actor by ``softmax(Q_i(o_i, ·) / α)``. The script
loads a run directory's latest checkpoint with the last ``--episodes`` replayed episodes of
each seed (not the whole replay) and prints one JSON object per run, one value per seed, each
seed's networks on its own episodes:

* ``gap``: the mean over those agent-steps of the spread (value-based agents: ``Q_i``;
  IGNT-MAC: critic 0's ``Q_jt`` over the agent's alternatives, the others at the taken
  actions; FOP: the minimum over its critics of ``Q_i``);
* for the actor-critics also ``alpha`` at the checkpoint, ``gap_over_alpha``, the
  policies' entropy ``entropy`` and the entropy of ``softmax(own values / α)`` (``critic_softmax_entropy``,
  the policy the exact actor objective is minimised by), and ``argmax_agreement``, how often
  the policy's mode is the critic's best action;
* ``best_share``: for each action index, the share of those agent-steps at which it is the
  critic's best action (value-based agents: their greedy action), and for the actor-critics
  ``mode_share``, the same for the policy's mode (greedy execution). On SMAC index 1 is stop,
  2-5 the moves and 6 onward the targets, so these say which kind of action a greedy team takes.

``python experiments/analysis/action_gap.py RUN_DIR [RUN_DIR ...] [--episodes 32]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from ignt_jax.algos import fop, mac
from ignt_jax.algos.common import episode_inputs
from ignt_jax.algos.episode import Episode, time_major
from ignt_jax.algos.soft import Temperature, temperature
from ignt_jax.config import Config
from ignt_jax.io.checkpoint import latest_checkpoint, load_metadata, restore_checkpoint
from ignt_jax.nn.networks import (
    RecurrentAgent,
    categorical_entropy,
    categorical_log_probs,
    masked_logits,
    unroll,
)
from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds
from ignt_jax.training.train_state import restore_template

Array = jax.Array
REPLAY = "buffer/data/"  # the replay's leaves in a checkpoint


def load_recent(run_dir: Path, episodes: int):
    """``(config, env, carry)``: the run's config and its latest checkpoint's carry, the
    replay cut to each seed's ``episodes`` newest slots in the order they were written (never
    the whole replay; a wrapped replay takes a first pass for its insert positions)."""
    config = Config.from_dict(json.loads((run_dir / "config.json").read_text()))
    env = envs.make(config.env, **config.env_params)
    found = latest_checkpoint(run_dir / "checkpoints")
    if found is None:
        raise SystemExit(f"{run_dir}: no checkpoint")
    _, path = found
    filled = load_metadata(path)["buffer_filled"]
    init, _, _ = make_train(config, env)
    shapes = jax.eval_shape(jax.jit(vmap_seeds(init)), seed_keys(config))
    template = restore_template(shapes, filled)

    def restore(rest: bool, slots: np.ndarray | None):
        """One pass over the file: the carry but the replay (``rest``), and the replay's
        ``slots`` (None: not read in this pass)."""

        def fill(leaf: str, pieces) -> np.ndarray:
            if leaf.startswith(REPLAY):
                return np.empty(0) if slots is None else read_slots(pieces, slots)
            return read_slots(pieces, None) if rest else np.empty(0)

        return restore_checkpoint(path, template, fill=fill)

    k = min(episodes, filled)
    if filled < config.buffer_size:  # not wrapped: the newest slots are the last filled
        slots = np.broadcast_to(np.arange(filled - k, filled), (config.seeds, k))
        return config, env, restore(True, slots)
    # Wrapped: the newest slot of seed s is just before its insert position, read first.
    carry = restore(True, None)
    ends = np.asarray(carry.buffer.insert_pos)
    replay = restore(False, (ends[:, None] - k + np.arange(k)) % filled).buffer.data
    return config, env, carry.replace(buffer=carry.buffer.replace(data=replay))


def read_slots(pieces, slots: np.ndarray | None) -> np.ndarray:
    """A leaf from its ``((i, j), leaf[i, j : j + m])`` pieces: whole (``slots`` None), or
    row ``i``'s slots ``slots[i]`` in that order (``[S, K, ...]``)."""
    rows: dict[int, list] = {}
    for index, block in pieces:
        if not index:
            return block
        i, j = index
        if slots is not None:
            inside = (slots[i] >= j) & (slots[i] < j + len(block))
            block = (np.flatnonzero(inside), block[slots[i][inside] - j])
        rows.setdefault(i, []).append(block)
    if slots is None:
        return np.stack([np.concatenate(rows[i]) for i in sorted(rows)])
    first = rows[0][0][1]
    out = np.empty((len(rows), slots.shape[1], *first.shape[1:]), first.dtype)
    for i, parts in rows.items():
        for where, values in parts:
            out[i, where] = values
    return out


def seed_batch(data: Episode, seed: int) -> Episode:
    """Seed ``seed``'s slots of ``[S, K, ...]`` replay data as time-major ``[T(+1), K, ...]``
    episodes."""
    return time_major(jax.tree.map(lambda x: jnp.asarray(x[seed]), data))


def spread(values: Array, avail: Array) -> Array:
    """``max - min`` of ``values [..., A]`` over the available actions."""
    top = jnp.max(jnp.where(avail, values, -jnp.inf), axis=-1)
    bottom = jnp.min(jnp.where(avail, values, jnp.inf), axis=-1)
    return top - bottom


def value_based(config: Config, env, params: dict, ep: Episode, alpha: Array) -> tuple:
    """A value-based run's ``Q_i(τ_i, ·)`` ``[T, B, N, A]`` (no policy of its own)."""
    del alpha
    agent = RecurrentAgent(config.hidden_dim, env.n_actions)
    h0 = jnp.zeros((ep.reward.shape[1], env.num_agents, config.hidden_dim))
    qs, _ = unroll(agent, params["agent"], episode_inputs(ep), h0)
    return qs[:-1], None


def actor_critic(config: Config, env, params: dict, ep: Episode, alpha: Array) -> tuple:
    """IGNT-MAC: critic 0's ``Q_jt`` at each agent's alternatives ``[T, B, N, A]`` (the
    others at the taken actions; what Eq. 15 weighs the actions by) and the actors'
    log-probabilities."""
    nets = mac.make_nets(config, env)
    critic = jax.tree.map(lambda x: x[0], params["critic"])
    inputs = episode_inputs(ep)
    h0 = jnp.zeros((ep.reward.shape[1], env.num_agents, nets.encoder.hidden_dim))
    feats, _ = unroll(nets.encoder, critic["encoder"], inputs, h0)
    actor_out, _ = unroll(nets.actor, params["actor"], inputs, h0)
    u_taken = jax.nn.one_hot(ep.actions, nets.action_width)
    q_alt, _, _ = mac.over_time(
        mac.own_action_values,
        nets,
        critic,
        feats[:-1],
        u_taken,
        ep.state[:-1],
        ep.avail[:-1],
        alpha,
    )
    return q_alt, categorical_log_probs(actor_out[:-1], ep.avail[:-1])


def fop_critics(config: Config, env, params: dict, ep: Episode, alpha: Array) -> tuple:
    """FOP: the minimum over its critics of ``Q_i(o_i, ·)`` (what its actor loss weighs the
    actions by) and its actors' log-probabilities before the ε-mixing."""
    del alpha
    nets = fop.make_fop_nets(config, env)
    q = jnp.min(fop.critic_values(nets, params["critic"]["q"], ep.obs[:-1]), axis=0)
    h0 = jnp.zeros((ep.reward.shape[1], env.num_agents, config.hidden_dim))
    logits, _ = unroll(nets.actor, params["actor"], episode_inputs(ep)[:-1], h0)
    return q, categorical_log_probs(logits, ep.avail[:-1])


def shares(index: Array, n_actions: int, mean) -> list[float]:
    """For each action ``a < n_actions``, ``mean`` (over the agent-steps with a choice) of
    ``index == a``."""
    return [mean((index == a).astype(jnp.float32)) for a in range(n_actions)]


PER_SEED = (
    "gap",
    "alpha",
    "gap_over_alpha",
    "entropy",
    "critic_softmax_entropy",
    "argmax_agreement",
    "best_share",
    "mode_share",
)
VALUES = {"value": value_based, "mac": actor_critic, "fop": fop_critics}


def report(run_dir: Path, episodes: int) -> dict:
    """The run's figures, one value per seed, each seed's networks on its own episodes."""
    config, env, carry = load_recent(run_dir, episodes)
    out = run_fields(run_dir, config, carry)
    for s in range(config.seeds):
        ep = seed_batch(carry.buffer.data, s)
        params = jax.tree.map(lambda x, s=s: x[s], carry.learner.params)
        soft = config.family != "value"
        alpha = (
            temperature(Temperature.of(config), params["log_alpha"], carry.t_env[s])
            if soft
            else None
        )
        q, log_p = VALUES[config.family](config, env, params, ep, alpha)
        avail = ep.avail[:-1]
        choice = (jnp.sum(avail, axis=-1) >= 2) & ep.mask[..., None]  # [T, K, N]
        mean = lambda x, c=choice: float(jnp.sum(jnp.where(c, x, 0.0)) / jnp.sum(c))  # noqa: E731
        best_q = jnp.argmax(masked_logits(q, avail), axis=-1)
        figures = {
            "gap": mean(spread(q, avail)),
            "best_share": shares(best_q, avail.shape[-1], mean),
        }
        if soft:
            alpha = float(alpha)
            critic_log_p = categorical_log_probs(q / alpha, avail)
            mode = jnp.argmax(log_p, axis=-1)  # already masked
            figures |= {
                "alpha": alpha,
                "gap_over_alpha": figures["gap"] / alpha,
                "entropy": mean(categorical_entropy(log_p, avail)),
                "critic_softmax_entropy": mean(categorical_entropy(critic_log_p, avail)),
                "argmax_agreement": mean((best_q == mode).astype(jnp.float32)),
                "mode_share": shares(mode, avail.shape[-1], mean),
            }
        for key, value in figures.items():
            out.setdefault(key, []).append(value)
    return out


def rounded_values(values: list) -> list:
    """Per-seed figures (numbers, or lists of them) to 4 decimals; ``None`` stays."""
    return [
        rounded_values(v) if isinstance(v, list) else v if v is None else round(v, 4)
        for v in values
    ]


def run_fields(run_dir: Path, config: Config, carry) -> dict:
    """What names a run in a report: its directory, algorithm, env and each seed's env steps."""
    return {
        "run": run_dir.name,
        "algo": config.algo,
        "env": config.env,
        "env_steps": [int(t) for t in np.asarray(carry.t_env)],
    }


def print_reports(doc: str, report, per_seed: tuple[str, ...], episodes: int, argv) -> int:
    """The command line of a replay analysis: ``RUN_DIR... [--episodes N]``, one JSON object
    per run from ``report(run_dir, episodes)``, its ``per_seed`` figures to 4 decimals."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--episodes", type=int, default=episodes, help="replayed episodes per seed")
    args = p.parse_args(argv)
    for run in args.runs:
        out = report(run, args.episodes)
        rounded = {k: rounded_values(v) if k in per_seed else v for k, v in out.items()}
        print(json.dumps(rounded), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    return print_reports(__doc__, report, PER_SEED, 32, argv)


if __name__ == "__main__":
    sys.exit(main())
