"""What each action led to in a run's own replayed episodes: the reward to come and the team's
live agent-steps to come.

A soft critic's target (Eq. 12) pays ``-α Σ_i log π_i`` at every step, and an agent that is
dead has one action left (the no-op, ``log π = 0``), so the entropy bonus is paid per live
agent-step: an action that keeps the team alive longer earns more of it even where it earns
less reward. For every agent-step at which the agent was alive (its *stop* available, as on
SMAC, or any second action), this script takes the discounted reward to go,
``Σ_k γ^k r_{t+k}``, and the discounted count of live agents to go, ``Σ_k γ^k n_{t+k}``, and
averages each over the agent-steps at which action ``a`` was taken. It reads the run
directory's latest checkpoint with the last ``--episodes`` replayed episodes of each seed (as
``action_gap.py``) and prints one JSON object per run, one value (or one list over the
actions) per seed:

* ``reward_per_step``: the episodes' reward over their real steps;
* ``live_agents_per_step``: the live agents per real step;
* ``share``, ``reward_to_go``, ``live_steps_to_go``: per action index, the share of the live
  agent-steps at which it was taken and the means above (``null`` where it never was).

Multiply ``live_steps_to_go`` by α times the policies' mean entropy (``action_gap.py``) for
what the entropy bonus adds to an action's soft value, against its ``reward_to_go``.

``python experiments/analysis/survival.py RUN_DIR [RUN_DIR ...] [--episodes 200]``
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    sys.path[0] = str(Path(__file__).resolve().parents[2])  # see experiments/__init__.py

import numpy as np

from experiments.analysis.action_gap import load_recent, print_reports, run_fields


def discounted_to_go(x: np.ndarray, gamma: float) -> np.ndarray:
    """``Σ_k γ^k x[..., t + k]`` for every ``t`` of ``x [..., T]``."""
    out = np.zeros_like(x, dtype=np.float64)
    acc = np.zeros(x.shape[:-1])
    for t in reversed(range(x.shape[-1])):
        acc = x[..., t] + gamma * acc
        out[..., t] = acc
    return out


def by_action(
    reward: np.ndarray,
    mask: np.ndarray,
    actions: np.ndarray,
    avail: np.ndarray,
    gamma: float,
) -> dict:
    """One seed's figures from ``reward, mask [K, T]``, ``actions [K, T, N]`` and ``avail
    [K, T, N, A]`` (the availability before each step)."""
    n_actions = avail.shape[-1]
    alive = (avail.sum(-1) >= 2) & mask[..., None]  # [K, T, N]
    if not alive.any():
        raise ValueError("no agent-step with two or more available actions (discrete actions only)")
    live = alive.sum(-1).astype(np.float64)
    reward = reward * mask
    # per agent-step [K, T, N]: what came after the step, the same for every agent of it
    reward_to_go = np.broadcast_to(discounted_to_go(reward, gamma)[..., None], alive.shape)
    live_to_go = np.broadcast_to(discounted_to_go(live, gamma)[..., None], alive.shape)
    share, r_go, l_go = [], [], []
    for a in range(n_actions):
        taken = alive & (actions == a)
        count = int(taken.sum())
        share.append(count / int(alive.sum()))
        r_go.append(float(reward_to_go[taken].mean()) if count else None)
        l_go.append(float(live_to_go[taken].mean()) if count else None)
    steps = mask.sum()
    return {
        "reward_per_step": float(reward.sum() / steps),
        "live_agents_per_step": float(live.sum() / steps),
        "share": share,
        "reward_to_go": r_go,
        "live_steps_to_go": l_go,
    }


PER_SEED = ("reward_per_step", "live_agents_per_step", "share", "reward_to_go", "live_steps_to_go")


def report(run_dir: Path, episodes: int) -> dict:
    """The run's figures (:func:`by_action`), one value per seed, each on its own episodes."""
    config, _, carry = load_recent(run_dir, episodes)
    data = carry.buffer.data
    out = run_fields(run_dir, config, carry)
    for s in range(config.seeds):
        figures = by_action(
            np.asarray(data.reward[s]),
            np.asarray(data.mask[s]),
            np.asarray(data.actions[s]),
            np.asarray(data.avail[s])[:, :-1],
            config.gamma,
        )
        for key, value in figures.items():
            out.setdefault(key, []).append(value)
    return out


def main(argv: list[str] | None = None) -> int:
    return print_reports(__doc__, report, PER_SEED, 200, argv)


if __name__ == "__main__":
    sys.exit(main())
