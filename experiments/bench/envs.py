"""Environment throughput: our pure-JAX envs against their reference implementations.

Prints one JSON object: env steps per second (one step of one env = 1) for each batch size.
Our envs run with AutoReset, random (available) actions, and the whole rollout under one
``jit`` (``lax.scan`` over steps of a ``vmap``-ed step), as JaxMARL's envs do; JaxMARL's (when
importable) are timed the same way; MPE2 runs one numpy env with random actions.

* ``--family mpe``: simple_spread (3 agents) against JaxMARL's ``MPE_simple_spread_v3`` and
  MPE2's ``simple_spread_v3``.
* ``--family smac``: the SMAC-style maps ``--maps`` (default 3s_vs_5z, 8m) against JaxMARL's
  SMAX (``HeuristicEnemySMAX``), batches up to 1024.
* ``--scripted EPISODES``: instead, the win rates of the scripted team policies (focus
  fire, and kiting: ``envs.smac.focus_fire_policy`` and ``kite_policy``) on every SMAC map
  (a measure of each map's difficulty, and of whether it can be won in this simulation).

JaxMARL must not change this project's jax, so run it from a separate venv that sees the main
site-packages (``python -m venv --system-site-packages PEER_VENV``, then
``PEER_VENV/bin/pip install --no-deps jaxmarl jaxtyping``)::

    python experiments/bench/envs.py                                    # --family mpe
    python experiments/bench/envs.py --family smac
    PEER_VENV/bin/python experiments/bench/envs.py --family all --batch-sizes 1 64 1024 8192
    python experiments/bench/envs.py --scripted 64
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json
import platform
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import envs
import envs.smac
from envs.core import AutoReset, Env

DEFAULT_BATCH_SIZES = (1, 64, 1024, 8192)
SMAC_MAPS = ("3s_vs_5z", "8m")
SMAC_MAX_BATCH = 1024
MPE_STEP_BUDGET = 1_000_000  # env steps per timed MPE run (fewer scan steps for larger batches)
REPEATS = 3


def mpe_num_steps(batch: int) -> int:
    return int(np.clip(MPE_STEP_BUDGET // batch, 100, 2000))


def smac_num_steps(batch: int, min_env_steps: int) -> int:
    """SMAC rollout length: at least 128 steps and ``min_env_steps`` env steps in all."""
    return max(128, -(-min_env_steps // batch))


def time_jitted(fn: Callable[[], object]) -> tuple[float, float]:
    """``(compile_and_first_call_s, best_call_s)``: the best of ``REPEATS`` calls after one
    that compiles."""
    start = time.perf_counter()
    jax.block_until_ready(fn())
    compile_s = time.perf_counter() - start
    best = np.inf
    for _ in range(REPEATS):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return compile_s, best


def scan_rollout(reset, step, sample, batch: int, num_steps: int):
    """A jitted ``rollout(key) -> summed reward`` of ``batch`` auto-resetting envs.

    ``reset(key) -> (obs, state)`` and ``step(key, state, actions) -> (obs, state, reward,
    ...)`` act on one env; ``sample(key, state) -> actions`` draws one env's random actions."""

    def body(carry, _):
        key, state = carry
        key, k_act, k_step = jax.random.split(key, 3)
        actions = jax.vmap(sample)(jax.random.split(k_act, batch), state)
        out = jax.vmap(step)(jax.random.split(k_step, batch), state, actions)
        return (key, out[1]), out[2]

    @jax.jit
    def rollout(key):
        key, k_reset = jax.random.split(key)
        _, state = jax.vmap(reset)(jax.random.split(k_reset, batch))
        _, rewards = jax.lax.scan(body, (key, state), None, length=num_steps)
        return rewards.sum()

    return rollout


def rate(rollout, batch: int, num_steps: int) -> dict[str, float]:
    compile_s, run_s = time_jitted(lambda: rollout(jax.random.PRNGKey(0)))
    return {"steps_per_s": batch * num_steps / run_s, "compile_s": compile_s, "run_s": run_s}


def ours(env: Env, batch: int, num_steps: int) -> dict[str, float]:
    """One of our envs: AutoReset, uniformly random available actions."""
    wrapped = AutoReset(env)
    rollout = scan_rollout(wrapped.reset, wrapped.step, wrapped.sample_actions, batch, num_steps)
    return rate(rollout, batch, num_steps)


def jaxmarl_rollout(env, batch: int, num_steps: int, sample):
    """A JaxMARL env's rollout (its ``step`` auto-resets): the first agent's reward summed,
    plus a vanishing share of every observation, so that none is optimised away."""
    agents = env.agents

    def step(key, state, actions):
        obs, state, reward, done, info = env.step(key, state, actions)
        used = sum(jnp.mean(o) for o in obs.values())
        return obs, state, reward[agents[0]] + 1e-9 * used, done, info

    return scan_rollout(env.reset, step, sample, batch, num_steps)


def uniform_actions(agents, n_actions: int):
    def sample(key, state):
        keys = jax.random.split(key, len(agents))
        return {a: jax.random.randint(k, (), 0, n_actions) for a, k in zip(agents, keys)}

    return sample


def jaxmarl_mpe(batch_sizes) -> dict[int, float] | str:
    """JaxMARL's simple_spread, timed as ours; or why not."""
    try:
        import jaxmarl
    except Exception as err:  # not installed, or broken with this jax
        return f"jaxmarl not importable: {type(err).__name__}: {err}"
    env = jaxmarl.make("MPE_simple_spread_v3")
    sample = uniform_actions(env.agents, 5)
    out = {}
    for batch in batch_sizes:
        steps = mpe_num_steps(batch)
        out[batch] = rate(jaxmarl_rollout(env, batch, steps, sample), batch, steps)["steps_per_s"]
    return out


def smax(map_name: str, batch: int, num_steps: int) -> dict | None:
    """JaxMARL's SMAX on ``map_name`` with random available actions; None without JaxMARL."""
    try:
        from jaxmarl.environments.smax import HeuristicEnemySMAX, map_name_to_scenario
    except ImportError:
        return None
    env = HeuristicEnemySMAX(scenario=map_name_to_scenario(map_name))

    def sample(key, state):
        avail = env.get_avail_actions(state)
        keys = jax.random.split(key, len(env.agents))
        return {
            a: jax.random.categorical(k, jnp.where(avail[a], 0.0, -jnp.inf))
            for a, k in zip(env.agents, keys)
        }

    return rate(jaxmarl_rollout(env, batch, num_steps, sample), batch, num_steps)


def mpe2(module_name: str, num_steps: int = 5000, **params) -> float:
    """Env steps/s of one MPE2 parallel env with random actions (numpy, one core)."""
    import importlib

    env = importlib.import_module(f"mpe2.{module_name}").parallel_env(**params)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(num_steps):
        if not env.agents:
            env.reset()
        env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents})
    return num_steps / (time.perf_counter() - start)


def family_mpe(args: argparse.Namespace) -> dict:
    """simple_spread, 3 agents, discrete actions: ours vs JaxMARL vs MPE2."""
    env = envs.make("mpe:simple_spread", N=3)
    sizes = args.batch_sizes
    mine = {b: ours(env, b, mpe_num_steps(b))["steps_per_s"] for b in sizes}
    jaxmarl = jaxmarl_mpe(sizes)
    numpy_env = mpe2("simple_spread_v3", N=3)
    return {
        "env": "mpe:simple_spread (N=3, discrete, AutoReset)",
        "ours": mine,
        "jaxmarl_MPE_simple_spread_v3": jaxmarl,
        "mpe2_single_env": numpy_env,
        "ratio_vs_jaxmarl": (
            {b: mine[b] / jaxmarl[b] for b in mine if b in jaxmarl}
            if isinstance(jaxmarl, dict)
            else None
        ),
        "ratio_vs_mpe2": {b: v / numpy_env for b, v in mine.items()},
    }


def family_smac(args: argparse.Namespace) -> dict:
    """SMAC-style maps against JaxMARL's SMAX, batches up to ``SMAC_MAX_BATCH``."""
    results = {
        "platform": platform.platform(),
        "note": "env steps/s = n_envs * steps / best wall time of 3 jitted rollouts "
        "(after compile); random available actions, auto-reset",
        "results": [],
    }
    for map_name in args.maps:
        for batch in (b for b in args.batch_sizes if b <= SMAC_MAX_BATCH):
            steps = smac_num_steps(batch, args.min_env_steps)
            row = {"map": map_name, "n_envs": batch, "steps": steps}
            row["ours"] = ours(envs.make(f"smac:{map_name}"), batch, steps)
            row["smax"] = smax(map_name, batch, steps)
            if row["smax"]:
                row["speedup_vs_smax"] = row["ours"]["steps_per_s"] / row["smax"]["steps_per_s"]
            results["results"].append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    return results


def scripted_win_rates(maps=tuple(envs.smac.MAPS), n_episodes: int = 64, seed: int = 0) -> dict:
    """Win rate, mean return and length of each scripted team policy per map:
    ``{map: {"focus_fire": ..., "kite": ...}}``."""
    from envs.smac import evaluate, focus_fire_policy, kite_policy

    out = {}
    for map_name in maps:
        env = envs.make(f"smac:{map_name}")
        out[map_name] = {}
        for name, policy in (("focus_fire", focus_fire_policy), ("kite", kite_policy)):
            t0 = time.perf_counter()
            res = jax.jit(lambda k, env=env, p=policy: evaluate(env, p, k, n_episodes))(
                jax.random.PRNGKey(seed)
            )
            out[map_name][name] = {
                "win_rate": float(res["won"].mean()),
                "mean_return": float(res["return"].mean()),
                "mean_length": float(res["length"].mean()),
                "episodes": n_episodes,
                "wall_s": time.perf_counter() - t0,
            }
            print(json.dumps({map_name: {name: out[map_name][name]}}), file=sys.stderr, flush=True)
    return out


FAMILIES: dict[str, Callable[[argparse.Namespace], dict]] = {
    "mpe": family_mpe,
    "smac": family_smac,
}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--family", default="mpe", choices=[*sorted(FAMILIES), "all"])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=list(DEFAULT_BATCH_SIZES))
    parser.add_argument("--maps", nargs="+", default=list(SMAC_MAPS), help="smac family")
    parser.add_argument(
        "--min-env-steps", type=int, default=65536, help="smac family: env steps per rollout"
    )
    parser.add_argument(
        "--scripted", type=int, default=0, metavar="EPISODES",
        help="instead, report the scripted policies' win rates (focus fire, kiting) on every "
        "SMAC map over EPISODES episodes",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.scripted:
        result = scripted_win_rates(n_episodes=args.scripted)
    else:
        families = sorted(FAMILIES) if args.family == "all" else [args.family]
        result = {name: FAMILIES[name](args) for name in families}
    result["device"] = str(jax.devices()[0])
    result["jax"] = jax.__version__
    print(json.dumps(result, indent=2, default=float))


if __name__ == "__main__":
    main()
