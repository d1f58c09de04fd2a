"""Benchmark: SMAC-style env steps/s (ours vs JaxMARL's SMAX when importable).

Random available actions, auto-reset, the whole rollout under one jit (``lax.scan`` of a
vmapped step). Prints one JSON object. JaxMARL must not change this project's jax, so run it
from a separate venv that sees the main site-packages, e.g.::

    python -m venv --system-site-packages PEER_VENV
    PEER_VENV/bin/pip install --no-deps jaxmarl jaxtyping
    PEER_VENV/bin/python experiments/bench_envs_smac.py
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp

import envs
import envs.smac
from envs.core import AutoReset

MAPS = ("3s_vs_5z", "8m")
BATCHES = (1, 64, 1024)


def _time(fn, *args, repeats: int = 3) -> tuple[float, float]:
    """``(compile_and_first_run_s, best_run_s)`` of a jitted function."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t1 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t1)
    return compile_s, min(runs)


def steps_for(n_envs: int, min_env_steps: int) -> int:
    """Rollout length: at least 128 steps and ``min_env_steps`` env steps in all."""
    return max(128, -(-min_env_steps // n_envs))


def ours(map_name: str, n_envs: int, n_steps: int) -> dict:
    env = AutoReset(envs.make(f"smac:{map_name}"))

    def one_step(carry, _):
        state, key = carry
        key, k_act, k_step = jax.random.split(key, 3)
        keys_act = jax.random.split(k_act, n_envs)
        actions = jax.vmap(env.sample_actions)(keys_act, state)
        _, state, reward, _, _ = jax.vmap(env.step)(
            jax.random.split(k_step, n_envs), state, actions
        )
        return (state, key), reward.mean()

    @jax.jit
    def rollout(key):
        _, state = jax.vmap(env.reset)(jax.random.split(key, n_envs))
        _, rewards = jax.lax.scan(one_step, (state, key), None, n_steps)
        return rewards.sum()

    compile_s, run_s = _time(rollout, jax.random.PRNGKey(0))
    return {"steps_per_s": n_envs * n_steps / run_s, "compile_s": compile_s, "run_s": run_s}


def smax(map_name: str, n_envs: int, n_steps: int) -> dict | None:
    try:
        from jaxmarl.environments.smax import HeuristicEnemySMAX, map_name_to_scenario
    except ImportError:
        return None
    env = HeuristicEnemySMAX(scenario=map_name_to_scenario(map_name))
    agents = env.agents

    def sample(key, state):
        avail = env.get_avail_actions(state)
        keys = jax.random.split(key, len(agents))
        return {
            a: jax.random.categorical(k, jnp.where(avail[a], 0.0, -jnp.inf))
            for a, k in zip(agents, keys)
        }

    def step(key, state, actions):  # MultiAgentEnv.step auto-resets
        obs, state, rew, _, _ = env.step(key, state, actions)
        used = sum(obs[a].mean() for a in agents) + obs["world_state"].mean()
        return state, rew[agents[0]] + 1e-9 * used  # keep the observations alive

    def one_step(carry, _):
        state, key = carry
        key, k_act, k_step = jax.random.split(key, 3)
        actions = jax.vmap(sample)(jax.random.split(k_act, n_envs), state)
        state, reward = jax.vmap(step)(jax.random.split(k_step, n_envs), state, actions)
        return (state, key), reward.mean()

    @jax.jit
    def rollout(key):
        _, state = jax.vmap(env.reset)(jax.random.split(key, n_envs))
        _, rewards = jax.lax.scan(one_step, (state, key), None, n_steps)
        return rewards.sum()

    compile_s, run_s = _time(rollout, jax.random.PRNGKey(0))
    return {"steps_per_s": n_envs * n_steps / run_s, "compile_s": compile_s, "run_s": run_s}


def focus_fire_win_rates(maps=tuple(envs.smac.MAPS), n_episodes: int = 64, seed: int = 0) -> dict:
    """Win rate, mean return and length of ``envs.smac.focus_fire_policy`` per map."""
    from envs.smac import evaluate, focus_fire_policy

    out = {}
    for map_name in maps:
        env = envs.make(f"smac:{map_name}")
        t0 = time.perf_counter()
        res = jax.jit(lambda k, env=env: evaluate(env, focus_fire_policy, k, n_episodes))(
            jax.random.PRNGKey(seed)
        )
        out[map_name] = {
            "win_rate": float(res["won"].mean()),
            "mean_return": float(res["return"].mean()),
            "mean_length": float(res["length"].mean()),
            "episodes": n_episodes,
            "wall_s": time.perf_counter() - t0,
        }
        print(json.dumps({map_name: out[map_name]}), flush=True)
    return out


def main(maps=MAPS, batches=BATCHES, min_env_steps: int = 65536) -> dict:
    """Run the benchmark and return (and print) the results as a JSON-able dict."""
    results = {
        "platform": platform.platform(),
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "note": "env steps/s = n_envs * steps / best wall time of 3 jitted rollouts "
        "(after compile); random available actions, auto-reset",
        "results": [],
    }
    for map_name in maps:
        for n_envs in batches:
            n_steps = steps_for(n_envs, min_env_steps)
            row = {"map": map_name, "n_envs": n_envs, "steps": n_steps}
            row["ours"] = ours(map_name, n_envs, n_steps)
            row["smax"] = smax(map_name, n_envs, n_steps)
            if row["smax"]:
                row["speedup_vs_smax"] = row["ours"]["steps_per_s"] / row["smax"]["steps_per_s"]
            results["results"].append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--maps", nargs="+", default=list(MAPS))
    parser.add_argument("--batches", nargs="+", type=int, default=list(BATCHES))
    parser.add_argument("--min-env-steps", type=int, default=65536)
    parser.add_argument(
        "--focus-fire", type=int, default=0, metavar="EPISODES",
        help="instead, report focus-fire win rates on all six maps over EPISODES episodes",
    )  # fmt: skip
    args = parser.parse_args()
    if args.focus_fire:
        print(json.dumps(focus_fire_win_rates(n_episodes=args.focus_fire), indent=1))
    else:
        main(tuple(args.maps), tuple(args.batches), args.min_env_steps)
