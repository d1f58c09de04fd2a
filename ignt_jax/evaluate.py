"""Evaluate a saved policy: N greedy episodes, mean return and win rate with 95% intervals.

    python -m ignt_jax.evaluate RUN_DIR [--step N] [--episodes N] [--seed S] [--gif PATH]

or from Python::

    policy = load_policy(run_dir)                       # the latest saved policy, seed 0
    result = evaluate_policy(policy, policy.env, 100, jax.random.PRNGKey(0))

Episodes run vectorised on the pure-JAX env (``ignt_jax.training.rollout.run_episodes``), each agent
executing its own greedy action (decentralised, as the training loop's evaluation).
:func:`run_parallel_env_episode` drives a PettingZoo ``ParallelEnv`` (``envs.pettingzoo``)
with the same policy, one host step at a time, from the per-agent observations and masks.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import Env
from ignt_jax.policy import Policy, load_policy
from ignt_jax.training.loop import env_has_win
from ignt_jax.training.rollout import run_episodes

Array = jax.Array

# The normal quantile of a two-sided 95% interval (Wilson's interval for win rates).
Z95 = 1.959963984540054


def mean_interval(values) -> tuple[float, float]:
    """Student's t 95% interval of the mean of ``values [n]``: ``mean ± t_{0.975, n-1}·s/√n``
    with the sample std ``s`` (ddof 1); ``(nan, nan)`` for fewer than 2 values."""
    x = np.asarray(values, np.float64)
    if x.size < 2:
        return math.nan, math.nan
    from scipy.stats import t  # scipy comes with jax

    half = float(t.ppf(0.975, x.size - 1)) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return float(x.mean()) - half, float(x.mean()) + half


def wilson_interval(wins: int, n: int) -> tuple[float, float]:
    """Wilson's 95% score interval for a win rate of ``wins`` out of ``n`` (within [0, 1] and
    not degenerate at 0 or n wins, unlike the normal approximation)."""
    if n < 1:
        return math.nan, math.nan
    p, z2 = wins / n, Z95**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def evaluate_policy(policy: Policy, env: Env, episodes: int, key: Array) -> dict[str, Any]:
    """``episodes`` greedy episodes of ``policy`` on ``env`` (one batch) ``-> {"episodes",
    "returns" [episodes], "mean_return", "return_ci95", "mean_length"}``, plus ``"wins"``,
    ``"win_rate"`` and ``"win_rate_ci95"`` where the env reports wins."""
    algo = policy.algo
    t_env = jnp.int32(policy.env_steps)
    return run_and_summarise(env, algo.act, algo.init_hidden, policy.params, episodes, key, t_env)


def uniform_act(env: Env):
    """An ``ActFn`` of the uniformly random policy: each agent picks among its available
    actions (discrete) or uniformly on its action box (continuous: ``u = artanh(v)`` with
    ``v ~ U(-1, 1)``, which the rollout's squash maps back onto the box)."""

    def act(params, hidden, obs, last_action, avail, key, t_env, explore):
        del params, obs, last_action, t_env, explore
        if env.discrete:
            return jax.random.categorical(key, jnp.where(avail, 0.0, -jnp.inf), axis=-1), hidden
        v = jax.random.uniform(key, (*avail.shape[:-1], env.action_dim), minval=-1, maxval=1)
        return jnp.arctanh(jnp.clip(v, -1 + 1e-6, 1 - 1e-6)), hidden

    return act


def evaluate_random(env: Env, episodes: int, key: Array) -> dict[str, Any]:
    """The uniformly random policy's level on ``env``, as :func:`evaluate_policy` reports it
    (the reference line of a learning curve)."""
    no_hidden = lambda batch: jnp.zeros((batch, env.num_agents, 1))  # noqa: E731
    return run_and_summarise(env, uniform_act(env), no_hidden, None, episodes, key, jnp.int32(0))


def run_and_summarise(env, act, init_hidden, params, episodes, key, t_env) -> dict[str, Any]:
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    batch = jax.jit(
        lambda params, key: run_episodes(env, act, init_hidden, params, key, episodes, t_env, False)
    )(params, key)
    returns = np.asarray(jax.device_get(batch.episode_return), np.float64)
    result: dict[str, Any] = {
        "episodes": episodes,
        "returns": returns.tolist(),
        "mean_return": float(returns.mean()),
        "return_ci95": mean_interval(returns),
        "mean_length": float(np.mean(np.sum(np.asarray(batch.mask), axis=-1))),
    }
    if env_has_win(env):
        wins = int(np.sum(np.asarray(batch.won)))
        result |= {
            "wins": wins,
            "win_rate": wins / episodes,
            "win_rate_ci95": wilson_interval(wins, episodes),
        }
    return result


def run_parallel_env_episode(policy: Policy, parallel_env, seed: int | None = None) -> dict:
    """One greedy episode of ``policy`` on a PettingZoo ``ParallelEnv`` (our adapter, or any
    with the same agents and spaces): each agent's observation is zero-padded into the
    policy's ``[N, O]`` rows and its ``infos[agent]["action_mask"]`` (when given) is its
    available actions. ``-> {"agent_returns": {agent: return}, "steps": steps}``."""
    env = policy.env
    names = list(parallel_env.possible_agents)
    observations, infos = parallel_env.reset(seed=seed)
    hidden, last = policy.reset(), None
    returns = dict.fromkeys(names, 0.0)
    steps = 0
    while parallel_env.agents:
        obs = np.zeros((env.num_agents, env.obs_dim), np.float32)
        for i, name in enumerate(names):
            row = np.asarray(observations[name], np.float32).reshape(-1)
            obs[i, : row.size] = row
        avail = None
        if env.discrete and all("action_mask" in infos.get(n, {}) for n in names):
            avail = np.zeros((env.num_agents, env.n_actions), bool)
            for i, name in enumerate(names):
                mask = np.asarray(infos[name]["action_mask"], bool)
                avail[i, : mask.size] = mask
        actions, hidden = policy.act(obs, avail, hidden, last)
        last = actions
        chosen = np.asarray(actions)
        sizes = env.action_sizes
        action_dict = {
            name: int(chosen[i]) if env.discrete else chosen[i, : sizes[i]]
            for i, name in enumerate(names)
        }
        observations, rewards, _, _, infos = parallel_env.step(action_dict)
        for name in names:
            returns[name] += float(rewards[name])
        steps += 1
    return {"agent_returns": returns, "steps": steps}


def format_result(result: dict[str, Any]) -> str:
    """The lines ``python -m ignt_jax.evaluate`` prints."""
    lo, hi = result["return_ci95"]
    lines = [
        f"{result['episodes']} greedy episodes: mean return {result['mean_return']:.3f} "
        f"(95% CI {lo:.3f} to {hi:.3f}), mean length {result['mean_length']:.1f} steps"
    ]
    if "win_rate" in result:
        lo, hi = result["win_rate_ci95"]
        lines.append(
            f"win rate {result['win_rate']:.3f} ({result['wins']}/{result['episodes']}; "
            f"95% CI {lo:.3f} to {hi:.3f})"
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ignt_jax.evaluate",
        description="Greedy episodes of a run's saved policy: mean return and win rate, each "
        "with a 95%% interval.",
    )
    parser.add_argument("run_dir", help="a run directory (or one policy_*.msgpack file)")
    parser.add_argument(
        "--step", type=int, help="the policy saved at this env step (default: the latest)"
    )
    parser.add_argument(
        "--episodes", type=int, default=32, help="greedy episodes to run (default: 32)"
    )
    parser.add_argument("--seed", type=int, default=0, help="evaluation RNG seed (default: 0)")
    parser.add_argument(
        "--seed-index",
        type=int,
        default=0,
        help="which of the run's training seeds to load (default: 0, the first)",
    )
    parser.add_argument("--gif", help="also write one greedy episode as an animated GIF here")
    parser.add_argument(
        "--random-policy",
        action="store_true",
        help="also report a uniformly random policy on the same env, for reference",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        policy = load_policy(args.run_dir, args.step, args.seed_index)
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        if args.gif:
            from ignt_jax.episode_gif import check_renderable

            check_renderable(policy.env)
    except (FileNotFoundError, IndexError, ValueError, TypeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    result = evaluate_policy(policy, policy.env, args.episodes, jax.random.PRNGKey(args.seed))
    summary = {"policy": {k: v for k, v in result.items() if k != "returns"}}
    if args.random_policy:
        random = evaluate_random(policy.env, args.episodes, jax.random.PRNGKey(args.seed))
        summary["random_policy"] = {k: v for k, v in random.items() if k != "returns"}
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"policy: {policy.path} ({policy.config.algo} on {policy.config.env}, seed "
            f"{policy.seed}, {policy.env_steps} env steps)"
        )
        print(format_result(result))
        if args.random_policy:
            print("random policy, for reference:\n" + format_result(random))
    if args.gif:
        from ignt_jax.episode_gif import write_episode_gif

        gif = write_episode_gif(
            policy.config, policy.env, policy.params, Path(args.gif), seed=args.seed
        )
        print(f"gif: {gif}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
