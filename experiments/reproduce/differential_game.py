"""The continuous two-agent differential game: where each seed's final joint action ends.

    python experiments/reproduce/differential_game.py [--algos vdn_ignt,vdn_mac] [--seeds 4]
        [--execute transformed]
    python experiments/reproduce/differential_game.py --r2-only --algos vdn_ignt [--fit-seeds 2]
        [--fit-steps 20000 --fit-lr 1e-3] [--transform-passes 3 --transform-order alternate
        --transform-hidden 128]

Prints JSON: per algorithm and seed, the final deterministic joint action (env units), its
reward, and whether it lies in the global optimum's basin (the region where the narrow global
bump is the larger of the two, so that gradient ascent on r climbs to (5, 5)) or the local one.
Also the R² of each critic regressed onto the reward surface; ``--r2-only`` fits the critics
alone (one R² per fit seed), with the fit's length and the transform's shape as options.
What runs (algorithms, preset, seeds) is ``experiments/configs/differential_game.json``.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import json

import jax
import jax.numpy as jnp

import envs
from experiments.reproduce.driver import game_parser, load_experiment, plan_runs
from ignt_jax.algos.build import make_algorithm
from ignt_jax.config import Config
from ignt_jax.training.critic_fit import fit_joint_critic, sample_joint_actions
from ignt_jax.training.loop import train_seeds
from ignt_jax.training.rollout import to_env_actions


def final_joint_actions(algo: str, seeds: int, **overrides) -> list[dict]:
    """Train with vmapped seeds; each seed's deterministic joint action, reward and basin."""
    exp = load_experiment("differential_game")
    (spec,) = plan_runs(exp, algos=[algo], seeds=seeds, **overrides)
    config = spec.config
    env = envs.make(config.env)
    carry, _ = train_seeds(config, env)
    algo_fns = make_algorithm(config, env)
    obs, state = env.reset(jax.random.PRNGKey(0))

    def deterministic(params):
        """The greedy joint action each agent executes, and under ``execute: transformed``
        the transformed one the training rollouts executed (env units, ``[N, 1]`` each)."""
        actions, _ = algo_fns.act(
            params,
            algo_fns.init_hidden(1),
            obs[None],
            jnp.zeros((1, env.num_agents, env.action_dim)),
            env.avail_actions(state)[None],
            jax.random.PRNGKey(0),
            jnp.int32(0),
            False,
        )
        executed = {"own": to_env_actions(env, actions[0])[0]}
        if config.execute == "transformed":
            u_tilde = algo_fns.transformed_execution(params, env.global_state(state)[None], actions)
            executed["transformed"] = to_env_actions(env, u_tilde[0])[0]
        return executed

    joints = jax.device_get(jax.vmap(deterministic)(carry.learner.params))  # [S, N, 1] each

    def outcome(u):
        return {
            "joint_action": [round(float(x), 3) for x in u],
            "reward": float(env.reward_fn(jnp.asarray(u))),
            "basin": env.basin(u),
        }

    out = []
    for k in range(seeds):
        row = {"seed": config.seed + k} | outcome(joints["own"][k, :, 0])
        if "transformed" in joints:
            row["transformed"] = outcome(joints["transformed"][k, :, 0])
        out.append(row)
    return out


def critic_r2(
    algo: str, seed: int = 0, fit_steps: int = 6000, fit_lr: float = 3e-3, **overrides
) -> float:
    """R² of the critic regressed on uniformly random joint actions (``fit_steps`` Adam steps
    at ``fit_lr``), on fresh samples; ``overrides`` are config fields (e.g. the transform's)."""
    env = envs.make("games:differential")
    config = Config(algo=algo, env="games:differential", **overrides)
    predict, _ = fit_joint_critic(config, env, jax.random.PRNGKey(seed), steps=fit_steps, lr=fit_lr)
    u, actions = sample_joint_actions(env, jax.random.PRNGKey(1000 + seed), 4000)
    r = jax.vmap(env.reward_fn)(actions[..., 0])
    q = predict(u)
    return float(1.0 - jnp.mean((q - r) ** 2) / jnp.var(r))


def main() -> None:
    exp = load_experiment("differential_game")
    parser = game_parser(exp, __doc__.split("\n\n")[0])
    parser.add_argument(
        "--execute",
        default="decentralised",
        choices=["decentralised", "transformed"],
        help="transformed: training rollouts execute F(u); each seed also reports F(mode)",
    )
    parser.add_argument("--r2-only", action="store_true", help="only fit the critics (R²)")
    parser.add_argument("--fit-seeds", type=int, default=2, help="with --r2-only: seeds 0..K-1")
    # With --r2-only; unset ones keep critic_r2's and Config's defaults.
    parser.add_argument("--fit-steps", type=int)
    parser.add_argument("--fit-lr", type=float)
    parser.add_argument("--transform-passes", type=int)
    parser.add_argument("--transform-order")
    parser.add_argument("--transform-hidden", type=int)
    args = parser.parse_args()
    if args.r2_only:
        options = ("fit_steps", "fit_lr", "transform_passes", "transform_order", "transform_hidden")
        fit = {k: getattr(args, k) for k in options if getattr(args, k) is not None}
        for algo in args.algos.split(","):
            r2 = [critic_r2(algo, seed, **fit) for seed in range(args.fit_seeds)]
            print(json.dumps({algo: {"critic_r2": r2} | fit}), flush=True)
        return
    out = {}
    for algo in args.algos.split(","):
        seeds = final_joint_actions(
            algo,
            args.seeds,
            execute=args.execute,
            total_steps=args.total_steps,
            actor_estimator=args.actor_estimator,
        )
        out[algo] = {"critic_r2": critic_r2(algo), "seeds": seeds}
        print(json.dumps({algo: out[algo]}), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
