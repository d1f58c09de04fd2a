"""FOP's soft values computed alone (``mac.own_soft_values``) against reading them off every
agent's whole transformed alternatives (``mac.own_action_values``, every slot and the mixer),
in the update of FOP's IGNT-MAC forms; FOP's own update as the reference. The values alone are
timed twice: in ``mac.over_time`` slices sized by their own slot (as trained) and by the whole
alternatives' ``N`` slots (``alone_n_slot_slices``, as before the slices followed the slot).

Each variant's update (loss, gradient and optimiser step) is compiled once and timed on one
synthetic batch of ``--batch`` full-length episodes, the variants in turn for ``--rounds``
rounds. Prints JSON: the median milliseconds per update and the ratio to FOP's.

    python experiments/bench/soft_values.py --env smac:3s_vs_5z
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import argparse
import json
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import envs
from ignt_jax.algos import mac, make_algorithm
from ignt_jax.algos.episode import Episode
from ignt_jax.config import preset


def synthetic_batch(env, batch: int, seed: int = 0) -> Episode:
    """``batch`` episodes of the env's full length with random inputs and actions (what an
    update costs does not depend on the values)."""
    rng = np.random.default_rng(seed)
    steps, n, a = env.max_steps, env.num_agents, env.n_actions
    actions = rng.integers(0, a, (batch, steps, n)).astype(np.int32)
    normal = lambda *shape: jnp.asarray(rng.normal(size=shape), jnp.float32)  # noqa: E731
    return Episode(
        obs=normal(batch, steps + 1, n, env.obs_dim),
        state=normal(batch, steps + 1, env.state_dim),
        avail=jnp.ones((batch, steps + 1, n, a), bool),
        actions=jnp.asarray(actions),
        action_inputs=jax.nn.one_hot(actions, a),
        reward=normal(batch, steps),
        terminated=jnp.zeros((batch, steps), bool),
        mask=jnp.ones((batch, steps), bool),
        won=jnp.zeros((batch,), bool),
    )


def from_whole_alternatives(*args):
    """The soft values as :func:`mac.own_action_values` gives them (every slot, the mixer)."""
    return mac.own_action_values(*args)[2]


ORIGINAL_SLICE_STEPS = mac.slice_steps  # kept before any variant patches it


def slices_of_n_slots(steps, lead, n, a, width, slots):
    """:func:`mac.slice_steps` for the whole alternatives' ``N`` slots, whatever ``slots``."""
    return ORIGINAL_SLICE_STEPS(steps, lead, n, a, width, n)


def update_call(
    preset_name: str, env_name: str, algo: str, overrides: dict, batch: Episode
) -> tuple[Any, tuple]:
    """``(algorithm, args)``: ``algo`` on ``env_name`` under ``preset_name`` with the config
    ``overrides``, and the arguments of one update of its fresh learner on ``batch``
    (``algorithm.update(*args)``)."""
    config = preset(preset_name, algo=algo, env=env_name, **overrides)
    algorithm = make_algorithm(config, envs.make(env_name))
    learner = algorithm.init(jax.random.PRNGKey(0))
    return algorithm, (learner, batch, jax.random.PRNGKey(1), jnp.int32(1000))


def compiled_update(env_name: str, algo: str, estimator: str, batch: Episode, patches: dict):
    """``(update, args)``: ``algo``'s update under ``pymarl`` compiled for ``batch``, traced
    with ``mac``'s functions named in ``patches`` replaced by their values, and its arguments
    (``update(*args)``)."""
    algorithm, args = update_call("pymarl", env_name, algo, {"actor_estimator": estimator}, batch)
    originals = {name: getattr(mac, name) for name in patches}
    for name, fn in patches.items():
        setattr(mac, name, fn)
    try:
        update = jax.jit(algorithm.update).lower(*args).compile()
    finally:
        for name, fn in originals.items():
            setattr(mac, name, fn)
    return update, args


def time_in_turn(updates: dict, rounds: int) -> dict[str, list[float]]:
    """Seconds per update of each ``name: (update, args)``, ``update(*args)`` run in turn for
    ``rounds`` rounds (so the drift of a shared machine hits them alike), after one untimed
    call each (an executable's first call also allocates its buffers)."""
    times: dict[str, list[float]] = {name: [] for name in updates}
    for r in range(-1, rounds):  # round -1: the untimed first calls
        for name, (update, args) in updates.items():
            start = time.perf_counter()
            jax.block_until_ready(update(*args))
            if r >= 0:
                times[name].append(time.perf_counter() - start)
    return times


VARIANTS = {
    "alone": {},
    "alone_n_slot_slices": {"slice_steps": slices_of_n_slots},
    "whole": {"own_soft_values": from_whole_alternatives, "slice_steps": slices_of_n_slots},
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="smac:3s_vs_5z")
    p.add_argument("--algos", nargs="+", default=["fop_mac", "fop_ignt"])
    p.add_argument("--estimator", default="sample", help="the IGNT-MAC forms' actor_estimator")
    p.add_argument("--batch", type=int, default=32, help="episodes per update (PyMARL's 32)")
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args(argv)
    batch = synthetic_batch(envs.make(args.env), args.batch)
    compile_for = lambda algo, fn: compiled_update(args.env, algo, args.estimator, batch, fn)  # noqa: E731
    updates = {"fop": compile_for("fop", {})}
    for algo in args.algos:
        for name, patches in VARIANTS.items():
            updates[f"{algo}:{name}"] = compile_for(algo, patches)
    times = time_in_turn(updates, args.rounds)
    fop = float(np.median(times["fop"]))
    report = {
        name: {
            "ms": round(1e3 * float(np.median(t)), 1),
            "fop_over_this": round(fop / float(np.median(t)), 3),
        }
        for name, t in times.items()
    }
    print(
        json.dumps(
            {"env": args.env, "batch": args.batch, "rounds": args.rounds, "updates": report},
            indent=1,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
