"""QTRAN's non-monotonic matrix game: every algorithm's final greedy joint payoff per seed.

    python experiments/reproduce/matrix_game.py [--algos vdn,qmix,...] [--seeds 4]
        [--total-steps 8000] [--out matrix_game.json]

Prints JSON: for each algorithm, the greedy joint payoff each seed ends at (the optimum is 8;
the IGM-respecting factorisations VDN and QMIX are known to settle on 0 or -12), and how well
each IGNT-MAC critic, regressed on uniformly random joint actions, reproduces the matrix.
What runs (algorithms, preset, seeds) is ``experiments/configs/matrix_game.json``.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import json

import jax
import numpy as np

import envs
from experiments.reproduce.driver import game_parser, load_experiment, plan_runs, write_json
from ignt_jax.config import Config
from ignt_jax.training.critic_fit import fit_joint_critic
from ignt_jax.training.loop import train_seeds


def greedy_payoffs(algo: str, seeds: int, **overrides) -> list[float]:
    """Train ``algo`` with ``seeds`` vmapped seeds; ``->`` each seed's final greedy payoff."""
    (spec,) = plan_runs(load_experiment("matrix_game"), algos=[algo], seeds=seeds, **overrides)
    config = spec.config
    _, history = train_seeds(config)
    return [float(x) for x in np.asarray(history[-1]["eval_return"])]


def critic_fit_error(algo: str, seed: int = 0) -> float:
    """Max abs error over the 9 joint actions of the critic regressed on random joint actions."""
    env = envs.make("games:matrix")
    predict, _ = fit_joint_critic(
        Config(algo=algo, env="games:matrix"), env, jax.random.PRNGKey(seed)
    )
    joint = np.array([[a, b] for a in range(3) for b in range(3)])
    q = np.asarray(predict(jax.nn.one_hot(joint, 3)))
    return float(np.max(np.abs(q - np.asarray(env.payoff).reshape(-1))))


def main() -> None:
    exp = load_experiment("matrix_game")
    parser = game_parser(exp, __doc__.split("\n\n")[0])
    args = parser.parse_args()
    out = {}
    for algo in args.algos.split(","):
        payoffs = greedy_payoffs(
            algo, args.seeds, total_steps=args.total_steps, actor_estimator=args.actor_estimator
        )
        row = {"greedy_payoff_per_seed": payoffs}
        if Config(algo=algo).family == "mac":
            row["critic_fit_max_abs_error"] = critic_fit_error(algo)
        out[algo] = row
        print(json.dumps({algo: row}), flush=True)
    write_json(out, args.out)


if __name__ == "__main__":
    main()
