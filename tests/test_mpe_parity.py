"""Our MPE against MPE2 1.1 on whole episodes: same initial world, same actions, every step.

Each configuration jits one vmapped step and runs all seeds as one batch; MPE2 runs one env
per seed. The float32 run must match to 1e-4; the float64 one (a subprocess with
``JAX_ENABLE_X64=1``) must match MPE2's float64 world, observations and rewards to 1e-8.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pettingzoo.utils.env_logger import EnvLogger

from envs.mpe import SCENARIOS, from_mpe2

# (our registered name, constructor params); MPE2 takes the same params
CONFIGS = [
    ("simple_spread", {"N": 3}),
    ("simple_spread", {"N": 4, "local_ratio": 0.3}),
    ("simple_tag", {}),
    ("simple_tag", {"num_good": 2, "num_adversaries": 3, "num_obstacles": 2}),
    ("simple_adversary", {"N": 2}),
    ("simple_adversary", {"N": 4}),
    ("simple_reference", {}),
    ("simple_speaker_listener", {}),
    ("simple_push", {}),
]
NUM_SEEDS = 30
EnvLogger.suppress_output()  # MPE2 warns about float64 actions in a float32 Box
PAD_JUNK = 7.0  # written into padded continuous entries: our env must ignore them


def _ids(configs):
    return [
        f"{name}-{'-'.join(f'{k}{v}' for k, v in params.items()) or 'default'}"
        for name, params in configs
    ]


def random_actions(env, rng: np.random.Generator, float_dtype) -> np.ndarray:
    """One joint action in our padded layout, drawn with numpy (the same for both sides)."""
    sizes = env.action_sizes
    if env.discrete:
        return np.array([rng.integers(0, n) for n in sizes], dtype=np.int32)
    out = np.full((env.num_agents, env.action_dim), PAD_JUNK, dtype=float_dtype)
    for i, d in enumerate(sizes):
        out[i, :d] = rng.uniform(0.0, 1.0, d)
    return out


def to_mpe2_actions(env, names, actions: np.ndarray) -> dict:
    if env.discrete:
        return {a: int(actions[i]) for i, a in enumerate(names)}
    return {a: actions[i, : env.action_sizes[i]] for i, a in enumerate(names)}


def run_parity(name: str, params: dict, continuous: bool, seeds, atol: float) -> dict:
    """Run every seed's episode on both sides; assert agreement; return error statistics.

    float32: MPE2's world (float64) rounded to float32 and then stepped is *chaotic* where
    agents press into each other (a contact of stiffness 100 grows an error ~10x per step), so
    a 1e-7 rounding can reach 1e-4 in rare episodes. Each episode therefore also runs a twin
    whose initial positions are nudged by one float32 ulp: the tolerance is
    ``atol + 10 * |ours - twin|`` (the twin's deviation is what float32 itself makes of that
    trajectory), and at most 1 episode in 10 may need more than ``atol``.
    float64 (x64): no twin; the world, the float64 observations and the rewards must match to
    ``atol``; the public float32 observations to 1e-6 (one float32 ulp: MPE2 rounds too).
    """
    x64 = jax.config.jax_enable_x64
    float_dtype = np.float64 if x64 else np.float32
    env = SCENARIOS[name](continuous_actions=continuous, **params)
    module = importlib.import_module(f"mpe2.{env.mpe2_name}")
    pz_envs, states = [], []
    for seed in seeds:
        pz = module.parallel_env(continuous_actions=continuous, **params)
        pz.reset(seed=int(seed))
        pz_envs.append(pz)
        states.append(from_mpe2(pz))
    names = list(pz_envs[0].possible_agents)
    assert names == list(env.agent_names)
    n_ep = len(seeds)
    twins = [
        s.replace(p_pos=jnp.asarray(np.nextafter(np.asarray(s.p_pos), np.inf))) for s in states
    ]
    state = jax.tree.map(lambda *xs: jnp.stack(xs), *states, *([] if x64 else twins))
    step = jax.jit(jax.vmap(env.step))
    observe = jax.jit(jax.vmap(env.observe))
    keys = jax.random.split(jax.random.PRNGKey(0), state.time.shape[0])
    rngs = [np.random.default_rng(1000 + int(s)) for s in seeds]
    sizes = [s.shape[0] for s in env.agent_observation_spaces]
    chaos = np.zeros(n_ep)  # running max of |ours - twin| per episode
    stats = {"worst": 0.0, "loosened": 0}
    loosened = np.zeros(n_ep, bool)

    def check(a, b, what, base, ep):
        """``|a - b| <= base + 10 * chaos``; note the episodes that needed the chaos term."""
        err = float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))
        if base == atol:  # the float32-rounded observations under x64 are reported apart
            stats["worst"] = max(stats["worst"], err)
        tol = base + 10 * chaos[ep]
        if err > base:
            loosened[ep] = True
        assert err <= tol, f"{name} {params} {what}: error {err} > {tol}"

    for t in range(env.max_steps):
        actions = np.stack([random_actions(env, rng, float_dtype) for rng in rngs])
        batch_actions = actions if x64 else np.concatenate([actions, actions])
        obs, state, reward, done, info = step(keys, state, jnp.asarray(batch_actions))
        obs, rew = np.asarray(obs), np.asarray(info["agent_rewards"])
        if not x64:
            twin_dev = np.maximum(
                np.abs(obs[:n_ep] - obs[n_ep:]).max(axis=(1, 2)),
                np.abs(rew[:n_ep] - rew[n_ep:]).max(axis=1),
            )
            chaos = np.maximum(chaos, twin_dev)
        groups = observe(state) if x64 else None
        for b, pz in enumerate(pz_envs):
            tol = atol
            obs_tol = max(atol, 1e-6) if x64 else atol
            raw = pz.unwrapped
            o2, r2, term2, trunc2, _ = pz.step(to_mpe2_actions(env, names, actions[b]))
            for i, agent in enumerate(names):
                check(obs[b, i, : sizes[i]], o2[agent], f"t={t} obs[{agent}]", obs_tol, b)
                assert not np.any(obs[b, i, sizes[i] :]), "padding must be zero"
                check(rew[b, i], r2[agent], f"t={t} reward[{agent}]", tol, b)
                assert bool(info["terminated"][b]) == term2[agent]
                assert bool(info["truncated"][b]) == trunc2[agent]
            assert bool(done[b]) == (t + 1 == env.max_steps)
            np.testing.assert_allclose(reward[b], np.sum(rew[b]), rtol=1e-5, atol=1e-5)
            if x64:
                world = raw.world
                ents = world.agents + world.landmarks
                check(
                    state.p_pos[b], np.stack([e.state.p_pos for e in ents]), f"t={t} p_pos", tol, b
                )
                check(
                    state.p_vel[b, : len(world.agents)],
                    np.stack([a.state.p_vel for a in world.agents]),
                    f"t={t} p_vel",
                    tol,
                    b,
                )
                ours = np.concatenate([np.asarray(g[b]).reshape(-1) for g in groups])
                theirs = np.concatenate([raw.scenario.observation(a, world) for a in world.agents])
                check(ours, theirs, f"t={t} float64 observations", tol, b)
    for pz in pz_envs:
        assert pz.agents == []  # MPE2's episode is over too
    stats["loosened"] = int(loosened.sum())
    assert stats["loosened"] <= n_ep // 10, (
        f"{name}: {stats['loosened']} of {n_ep} episodes > {atol}"
    )
    return stats


@pytest.mark.parametrize("continuous", [False, True], ids=["discrete", "continuous"])
@pytest.mark.parametrize(("name", "params"), CONFIGS, ids=_ids(CONFIGS))
def test_parity_float32(name, params, continuous):
    assert not jax.config.jax_enable_x64
    run_parity(name, params, continuous, range(NUM_SEEDS), atol=1e-4)


def test_initial_state_matches_mpe2_reset():
    """from_mpe2 right after reset gives MPE2's first observations and global state."""
    for name, params in CONFIGS:
        env = SCENARIOS[name](**params)
        pz = importlib.import_module(f"mpe2.{env.mpe2_name}").parallel_env(**params)
        obs2, _ = pz.reset(seed=3)
        state = from_mpe2(pz)
        obs = np.asarray(jax.jit(env.observations)(state))
        for i, agent in enumerate(pz.agents):
            d = env.agent_observation_spaces[i].shape[0]
            assert pz.observation_space(agent).shape == (d,)
            np.testing.assert_allclose(obs[i, :d], obs2[agent], atol=1e-6)
        np.testing.assert_allclose(env.global_state(state), pz.state(), atol=1e-6)
        assert env.state_dim == pz.state().shape[0]


_X64_SCRIPT = """
import importlib.util, jax
assert jax.config.jax_enable_x64
spec = importlib.util.spec_from_file_location("parity", {path!r})
parity = importlib.util.module_from_spec(spec)
spec.loader.exec_module(parity)
worst = 0.0
for name, params in parity.CONFIGS:
    for continuous in (False, True):
        # seed 10 of simple_tag is the chaotic contact episode of the float32 test
        stats = parity.run_parity(name, params, continuous, [0, 10], atol=1e-8)
        assert stats["loosened"] == 0
        worst = max(worst, stats["worst"])
print("WORST", worst)
"""


def test_parity_float64_subprocess():
    """With JAX_ENABLE_X64=1 the whole world follows MPE2's float64 to 1e-8."""
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    code = _X64_SCRIPT.format(path=str(Path(__file__).resolve()))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    worst = float(out.stdout.split("WORST")[-1])
    assert worst <= 1e-8
