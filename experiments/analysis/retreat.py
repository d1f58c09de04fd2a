"""How long a SMAC team lives, and what it scores, under simple scripted team policies.

The X+IGNT actors on smac:MMM2 learn to move west, away from the enemy, and a soft critic's
target pays its entropy bonus per live agent-step (``survival.py``). This script asks what each
simple policy does to the team's life on a map, from the map's own start:

* ``uniform``: every live agent picks uniformly among its available actions (the policy a
  soft actor-critic starts from);
* ``stop``: every live agent stops;
* ``north``, ``south``, ``east``, ``west``: every live agent makes that move while it is
  available, else stops;
* ``focus``, ``kite``: :func:`envs.smac.policies.focus_fire_policy` and ``kite_policy``.

For each policy it runs ``--episodes`` episodes and prints one JSON object with the mean and
the standard deviation over episodes of: the episode's ``length``, its ``return`` and
``discounted_return`` (``Σ_t γ^t r_t``), ``won``, and ``live_agent_steps``, the discounted
count of live agents over the episode, ``Σ_t γ^t n_t``: what an entropy bonus of one nat per
live agent-step adds to the soft value of the start state.

``python experiments/analysis/retreat.py --env smac:MMM2 [--episodes 32] [--gamma 0.99]``
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.smac import SMAC, SMACState
from envs.smac.policies import focus_fire_policy, kite_policy, play

Array = jax.Array
Policy = Callable[[SMAC, SMACState, Array], Array]
MOVES = {"north": 2, "south": 3, "east": 4, "west": 5}  # SMAC's action indices
STOP = 1


def uniform_policy(env: SMAC, state: SMACState, key: Array) -> Array:
    """``[N]``: each agent's action drawn uniformly from its available ones."""
    avail = env.avail_actions(state)
    return jax.random.categorical(key, jnp.where(avail, 0.0, -jnp.inf)).astype(jnp.int32)


def move_policy(action: int) -> Policy:
    """Every agent makes move ``action`` while it is available, else stops (a dead agent no-ops)."""

    def policy(env: SMAC, state: SMACState, key: Array) -> Array:
        avail = env.avail_actions(state)
        return jnp.where(avail[:, action], action, jnp.where(avail[:, STOP], STOP, 0))

    return policy


POLICIES: dict[str, Policy] = {
    "uniform": uniform_policy,
    "stop": move_policy(STOP),
    **{name: move_policy(a) for name, a in MOVES.items()},
    "focus": lambda env, state, key: focus_fire_policy(env, state),
    "kite": lambda env, state, key: kite_policy(env, state),
}


def summarise(steps: dict[str, np.ndarray], gamma: float) -> dict[str, list[float]]:
    """``[mean, std]`` over episodes of each episode figure, from
    :func:`envs.smac.policies.play`'s output."""
    discount = gamma ** np.arange(steps["reward"].shape[-1])
    figures = {
        "length": steps["real"].sum(-1),
        "return": steps["reward"].sum(-1),
        "discounted_return": steps["reward"] @ discount,
        "won": steps["won"].astype(np.float64),
        "live_agent_steps": steps["live"] @ discount,
    }
    return {k: [round(float(v.mean()), 4), round(float(v.std()), 4)] for k, v in figures.items()}


def main(argv: list[str] | None = None) -> int:
    doc = (__doc__ or "").split("\n\n")[0]
    parser = argparse.ArgumentParser(description=doc)
    parser.add_argument("--env", default="smac:MMM2", help="a smac:* map (default smac:MMM2)")
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policies", nargs="+", choices=list(POLICIES), default=list(POLICIES))
    args = parser.parse_args(argv)
    if not args.env.startswith("smac:"):
        parser.error(f"--env must be a smac:* map, got {args.env!r}")
    env = envs.make(args.env)
    for name in args.policies:
        run = jax.jit(lambda k, p=POLICIES[name]: play(env, p, k, args.episodes))
        steps = jax.tree.map(np.asarray, run(jax.random.PRNGKey(args.seed)))
        row = {"env": args.env, "policy": name, "episodes": args.episodes}
        print(json.dumps({**row, **summarise(steps, args.gamma)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
