"""The training benchmarks' shared settings: JaxMARL's ``ql_rnn_mpe`` mapped onto our Config.

``train.py`` and ``seed_scaling.py`` run our algorithms at these settings and
``peer_jaxmarl.py`` runs JaxMARL's QMIX at the originals, so that the comparison is like for
like (``baselines/QLearning/config/alg/ql_rnn_mpe.yaml`` of JaxMARL).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

JAXMARL_EPISODE_STEPS = 26  # NUM_STEPS in ql_rnn_mpe: every step is a real env step (auto-reset)
JAXMARL_ENVS = 8
JAXMARL_LEARNING_STARTS = 10_000  # env steps before its first update
DEFAULT_BUDGET = 200_000  # JaxMARL's TOTAL_TIMESTEPS that the schedules follow


def jaxmarl_settings(total_steps: int, budget: int) -> tuple[dict[str, Any], dict[str, str]]:
    """JaxMARL's ``ql_rnn_mpe`` at TOTAL_TIMESTEPS=``budget`` on our Config (a run of
    ``total_steps``): ``(config fields, how each was mapped)``. Schedules and the evaluation
    interval follow ``budget``, so the evaluation cost per env step matches JaxMARL's."""
    fields = {
        "env": "mpe:cooperative_navigation",
        "total_steps": total_steps,
        "n_envs": 8,
        "buffer_size": 5000,
        "batch_size": 32,
        "updates_per_iteration": 1,
        "hidden_dim": 64,
        "mixing_embed_dim": 32,
        "hypernet_embed": 128,
        "lr": 0.005,
        "actor_lr": 0.005,
        "optimizer": "adam",
        "grad_clip": 25.0,
        "gamma": 0.9,
        "target_update_interval": 200 * 8,
        "epsilon_start": 1.0,
        "epsilon_finish": 0.05,
        "epsilon_anneal_steps": int(0.1 * budget),
        "learning_starts": JAXMARL_LEARNING_STARTS,
        "eval_interval": max(1, budget // 20),
        "eval_episodes": 512,
    }
    mapping = {
        "ENV_NAME=MPE_simple_spread_v3": "env=mpe:cooperative_navigation (simple_spread, N=3)",
        "NUM_STEPS=26": "episode limit 25 (our env's; JaxMARL runs 26 auto-reset steps per rollout, all counted)",
        "NUM_ENVS=8": "n_envs=8",
        "BUFFER_SIZE=5000": "buffer_size=5000 episodes (JaxMARL: 5000 // 8 = 625 per env x 8)",
        "BUFFER_BATCH_SIZE=32": "batch_size=32 episodes",
        "NUM_EPOCHS=1": "updates_per_iteration=1",
        "HIDDEN_SIZE=64": "hidden_dim=64 (GRU)",
        "MIXER_EMBEDDING_DIM=32": "mixing_embed_dim=32",
        "MIXER_HYPERNET_HIDDEN_DIM=128": "hypernet_embed=128",
        "MIXER_INIT_SCALE=0.001": "not mapped (initialisation only)",
        "LR=0.005": "lr=0.005, actor_lr=0.005",
        "LR_LINEAR_DECAY=True": "not mapped (constant lr)",
        "optax.radam": "optimizer=adam (closest; same cost)",
        "MAX_GRAD_NORM=25": "grad_clip=25",
        "GAMMA=0.9": "gamma=0.9",
        "TARGET_UPDATE_INTERVAL=200 (updates), TAU=1": "target_update_interval=1600 episodes (200 iterations x 8), hard copy",
        "EPS_START=1.0, EPS_FINISH=0.05, EPS_DECAY=0.1": f"epsilon 1.0 -> 0.05 over epsilon_anneal_steps={int(0.1 * budget)} (10% of the budget)",
        "LEARNING_STARTS=10000": f"learning_starts={JAXMARL_LEARNING_STARTS} (no update before; at budget 2e5 that is the first chunk, which the steady rate leaves out)",
        "TEST_INTERVAL=0.05, TEST_NUM_ENVS=512, TEST_NUM_STEPS=30": f"eval_interval={max(1, budget // 20)} env steps (one chunk = 5% of the budget), eval_episodes=512 (25 steps each)",
        "TOTAL_TIMESTEPS": f"{budget} (the larger peer budget); ours run total_steps={total_steps} per measurement (the rate is steady-state, after compile)",
    }
    return fields, mapping


def bench_settings(
    steps: int, budget: int, quick: bool, seed: int
) -> tuple[dict[str, Any], dict[str, str]]:
    """:func:`jaxmarl_settings` with ``seed``; ``quick``: small evaluations and updates from
    the start (a smoke check, not a measurement)."""
    fields, mapping = jaxmarl_settings(steps, budget)
    if quick:
        fields["eval_episodes"] = 32
        fields["learning_starts"] = 0  # so that the short runs update at all
        mapping["quick"] = (
            "eval_episodes=32, learning_starts=0, small budgets: a smoke check, not a measurement"
        )
    fields["seed"] = seed
    return fields, mapping


def add_common_args(p: argparse.ArgumentParser) -> None:
    """The flags every training benchmark has."""
    p.add_argument("--quick", action="store_true", help="tiny budgets: a smoke check")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=900.0, help="per child process, s")
    p.add_argument("--out", help="also write the JSON here")


def finish(report: dict[str, Any], started: float, out: str | None) -> None:
    """Close ``report`` (the load at the end, the bench's wall time), print it, write it."""
    report["machine"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    report["bench_wall_s"] = round(time.perf_counter() - started, 1)
    text = json.dumps(report, indent=2)
    print(text)
    if out:
        Path(out).write_text(text + "\n")


def machine() -> dict[str, Any]:
    """The machine a benchmark ran on (the load average: the CPU may be shared)."""
    import platform

    import jax

    return {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "loadavg_start": [round(x, 2) for x in os.getloadavg()],
    }
