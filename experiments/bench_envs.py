"""Environment throughput: our pure-JAX envs against their reference implementations.

Prints one JSON object: env steps per second (one step of one env = 1) for each batch size.
Our envs run with AutoReset, random actions, and the whole rollout under one ``jit``
(``lax.scan`` over steps of a ``vmap``-ed step), as JaxMARL's envs do; JaxMARL (when
importable) is timed the same way; MPE2 runs one numpy env with random actions.

    python experiments/bench_envs.py                     # --family mpe
    PEER_VENV/bin/python experiments/bench_envs.py --batch-sizes 1 64 1024 8192  # JaxMARL's venv

Add a family by adding a function to ``FAMILIES`` that returns its results dict.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import jax
import numpy as np

import envs
from envs.core import AutoReset, Env

DEFAULT_BATCH_SIZES = (1, 64, 1024, 8192)
STEP_BUDGET = 1_000_000  # env steps per timed run (fewer scan steps for larger batches)
REPEATS = 3


def _num_steps(batch: int) -> int:
    return int(np.clip(STEP_BUDGET // batch, 100, 2000))


def _time(fn: Callable[[], object]) -> float:
    """Best wall time of ``REPEATS`` calls, after one call that compiles."""
    jax.block_until_ready(fn())
    best = np.inf
    for _ in range(REPEATS):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def make_rollout(env: Env, batch: int, num_steps: int):
    """A jitted ``rollout(key) -> summed reward`` of ``batch`` auto-reset envs, random actions."""
    wrapped = AutoReset(env)
    step = jax.vmap(wrapped.step)
    n, n_actions = env.num_agents, env.n_actions

    def body(carry, _):
        key, state = carry
        key, k_act, k_step = jax.random.split(key, 3)
        actions = jax.random.randint(k_act, (batch, n), 0, n_actions)
        _, state, reward, _, _ = step(jax.random.split(k_step, batch), state, actions)
        return (key, state), reward.sum()

    @jax.jit
    def rollout(key):
        key, k_reset = jax.random.split(key)
        _, state = jax.vmap(wrapped.reset)(jax.random.split(k_reset, batch))
        _, rewards = jax.lax.scan(body, (key, state), None, length=num_steps)
        return rewards.sum()

    return rollout


def bench_ours(make_env: Callable[[], Env], batch_sizes) -> dict[int, float]:
    """Env steps/s of one of our envs at each batch size."""
    env = make_env()
    out = {}
    for batch in batch_sizes:
        steps = _num_steps(batch)
        rollout = make_rollout(env, batch, steps)
        out[batch] = batch * steps / _time(lambda r=rollout: r(jax.random.PRNGKey(0)))
    return out


def bench_jaxmarl(name: str, batch_sizes) -> dict[int, float] | str:
    """The same measurement for a JaxMARL env (its ``step`` auto-resets); or why not."""
    try:
        import jaxmarl
    except Exception as err:  # not installed, or broken with this jax
        return f"jaxmarl not importable: {type(err).__name__}: {err}"
    env = jaxmarl.make(name)
    agents = env.agents
    out = {}
    for batch in batch_sizes:
        steps = _num_steps(batch)

        def body(carry, _, batch=batch):
            key, state = carry
            key, k_act, k_step = jax.random.split(key, 3)
            acts = jax.random.randint(k_act, (len(agents), batch), 0, 5)
            actions = {a: acts[i] for i, a in enumerate(agents)}
            _, state, reward, _, _ = jax.vmap(env.step)(
                jax.random.split(k_step, batch), state, actions
            )
            return (key, state), reward[agents[0]].sum()

        @jax.jit
        def rollout(key, batch=batch, steps=steps, body=body):
            key, k_reset = jax.random.split(key)
            _, state = jax.vmap(env.reset)(jax.random.split(k_reset, batch))
            _, rewards = jax.lax.scan(body, (key, state), None, length=steps)
            return rewards.sum()

        out[batch] = batch * steps / _time(lambda r=rollout: r(jax.random.PRNGKey(0)))
    return out


def bench_mpe2(module_name: str, num_steps: int = 5000, **params) -> float:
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


def _ratios(ours: dict, other: dict | str) -> dict | None:
    if not isinstance(other, dict):
        return None
    return {b: ours[b] / other[b] for b in ours if b in other}


def family_mpe(batch_sizes) -> dict:
    """simple_spread, 3 agents, discrete actions: ours vs JaxMARL vs MPE2."""
    ours = bench_ours(lambda: envs.make("mpe:simple_spread", N=3), batch_sizes)
    jaxmarl = bench_jaxmarl("MPE_simple_spread_v3", batch_sizes)
    mpe2 = bench_mpe2("simple_spread_v3", N=3)
    return {
        "env": "mpe:simple_spread (N=3, discrete, AutoReset)",
        "ours": ours,
        "jaxmarl_MPE_simple_spread_v3": jaxmarl,
        "mpe2_single_env": mpe2,
        "ratio_vs_jaxmarl": _ratios(ours, jaxmarl),
        "ratio_vs_mpe2": {b: v / mpe2 for b, v in ours.items()},
    }


def family_smac(batch_sizes) -> dict:
    """SMAC-style maps 3s_vs_5z and 8m against JaxMARL's SMAX (``bench_envs_smac.py``)."""
    import bench_envs_smac  # beside this file (the script's directory is on sys.path)

    return bench_envs_smac.main(batches=[b for b in batch_sizes if b <= 1024])


FAMILIES: dict[str, Callable[..., dict]] = {"mpe": family_mpe, "smac": family_smac}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--family", default="mpe", choices=[*sorted(FAMILIES), "all"])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=list(DEFAULT_BATCH_SIZES))
    args = parser.parse_args(argv)
    families = sorted(FAMILIES) if args.family == "all" else [args.family]
    result = {name: FAMILIES[name](args.batch_sizes) for name in families}
    result["device"] = str(jax.devices()[0])
    result["jax"] = jax.__version__
    print(json.dumps(result, indent=2, default=float))


if __name__ == "__main__":
    main()
