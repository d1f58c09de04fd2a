"""Cooperative views: the learning team controls one side, scripted opponents the other.

A :class:`TeamView` wraps an MPE scenario. Its agents are the learning team only (in MPE2's
order): observations, actions, avail_actions and ``info["agent_rewards"]`` cover the team, and
``reward`` is the team's shared reward, the mean of the team's MPE2 rewards (all team members
get the same MPE2 reward in Predator-Prey and Physical Deception, so it is that reward; in
Cooperative Navigation it is ``(1 - local_ratio) * global + local_ratio * mean collision
penalty``). ``info["opponent_rewards"]`` holds the scripted side's rewards. The scripted
opponents act on the world as it is before the step (MPE2's ``action_callback`` order), with
their own key for random policies. ``global_state`` is the scenario's: every agent's
observation, the opponents' included, concatenated in MPE2's agent order.

* ``mpe:cooperative_navigation``: ``simple_spread`` (N = 3 by default); no opponents.
* ``mpe:predator_prey``: ``simple_tag``; the predators (adversaries) learn, the prey follow
  ``prey_policy``: ``"flee"`` or ``"random"`` (:mod:`envs.mpe.scripted`).
* ``mpe:physical_deception``: ``simple_adversary`` with ``N`` good agents (2 or 4 in the
  paper); they learn, the adversary follows ``adversary_policy``: ``"nearest_landmark"`` or
  ``"random"``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import Box, Discrete, Env
from envs.mpe import scripted
from envs.mpe.env import MPEEnv, MPEState, check_choice
from envs.mpe.scenarios.adversary import SimpleAdversary
from envs.mpe.scenarios.spread import SimpleSpread
from envs.mpe.scenarios.tag import SimpleTag

# policy(key, state, opponent index) -> desired direction [2] (or None for a random action)
Policy = Callable[[jax.Array, MPEState, int], jax.Array]


class TeamView(Env):
    """The learning team's view of ``base``; ``opponent_action`` scripts everyone else."""

    def __init__(self, base: MPEEnv, team: tuple[int, ...]):
        self.base = base
        self.team = np.asarray(team, np.int32)
        self.opponents = np.array(
            [i for i in range(base.num_agents) if i not in set(team)], np.int32
        )
        self.num_agents = len(team)
        self.max_steps = base.max_steps
        self.agent_names = tuple(base.agent_names[i] for i in team)
        self.continuous_actions = base.continuous_actions
        self.mpe2_name = base.mpe2_name

    # ----- spaces -------------------------------------------------------------------------
    @property
    def agent_observation_spaces(self) -> tuple[Box, ...]:
        return tuple(self.base.agent_observation_spaces[i] for i in self.team)

    @property
    def agent_action_spaces(self) -> tuple[Discrete | Box, ...]:
        return tuple(self.base.agent_action_spaces[i] for i in self.team)

    @property
    def state_dim(self) -> int:
        return self.base.state_dim

    # ----- scripted side ------------------------------------------------------------------
    def opponent_action(self, key: jax.Array, state: MPEState, agent: int) -> jax.Array:
        """The scripted action of base agent ``agent``: ``[]`` int or ``[5]`` float."""
        raise NotImplementedError

    def full_actions(self, key: jax.Array, team_actions: jax.Array, state: MPEState) -> jax.Array:
        """The team's actions plus the scripted ones, in the base env's layout."""
        base = self.base
        if self.continuous_actions:
            full = jnp.zeros((base.num_agents, base.action_dim), team_actions.dtype)
            full = full.at[self.team, : team_actions.shape[1]].set(team_actions)
        else:
            full = jnp.zeros((base.num_agents,), jnp.int32).at[self.team].set(team_actions)
        keys = jax.random.split(key, max(len(self.opponents), 1))
        for k, i in enumerate(self.opponents):
            a = self.opponent_action(keys[k], state, int(i))
            full = (
                full.at[i, :5].set(a.astype(full.dtype))
                if self.continuous_actions
                else (full.at[i].set(a))
            )
        return full

    # ----- the pure functions -------------------------------------------------------------
    def team_obs(self, obs: jax.Array) -> jax.Array:
        return obs[self.team, : self.obs_dim]

    def reset_env(self, key: jax.Array) -> tuple[jax.Array, MPEState]:
        obs, state = self.base.reset_env(key)
        return self.team_obs(obs), state

    def step_env(self, key, state: MPEState, actions: jax.Array):
        k_policy, k_env = jax.random.split(key)
        full = self.full_actions(k_policy, actions, state)
        obs, state, _, terminated, info = self.base.step_env(k_env, state, full)
        rewards = info["agent_rewards"]
        team_rewards = rewards[self.team]
        info = {"agent_rewards": team_rewards, "opponent_rewards": rewards[self.opponents]}
        return self.team_obs(obs), state, jnp.mean(team_rewards), terminated, info

    def global_state(self, state: MPEState) -> jax.Array:
        return self.base.global_state(state)


class CooperativeNavigation(TeamView):
    """Cooperative Navigation: ``simple_spread``, every agent learns (no opponents)."""

    def __init__(
        self,
        *,
        N: int = 3,
        local_ratio: float = 0.5,
        max_cycles: int = 25,
        continuous_actions: bool = False,
    ):
        base = SimpleSpread(
            N=N,
            local_ratio=local_ratio,
            max_cycles=max_cycles,
            continuous_actions=continuous_actions,
        )
        super().__init__(base, tuple(range(base.num_agents)))


class PredatorPrey(TeamView):
    """Modified Predator-Prey: the predators learn; the prey flee (or move at random)."""

    def __init__(
        self,
        *,
        num_good: int = 1,
        num_adversaries: int = 3,
        num_obstacles: int = 2,
        prey_policy: str = "flee",
        max_cycles: int = 25,
        continuous_actions: bool = False,
    ):
        self.prey_policy = check_choice("prey_policy", prey_policy, ("flee", "random"))
        base = SimpleTag(
            num_good=num_good,
            num_adversaries=num_adversaries,
            num_obstacles=num_obstacles,
            max_cycles=max_cycles,
            continuous_actions=continuous_actions,
        )
        super().__init__(base, tuple(range(base.num_adversaries)))

    def opponent_action(self, key, state, agent):
        if self.prey_policy == "random":
            return scripted.random_action(key, self.continuous_actions)
        a = self.base.num_adversaries
        direction = scripted.flee_direction(state.p_pos[agent], state.p_vel[agent], state.p_pos[:a])
        return scripted.direction_to_action(direction, self.continuous_actions)


class PhysicalDeception(TeamView):
    """Physical Deception: the ``N`` good agents learn; the adversary is scripted."""

    def __init__(
        self,
        *,
        N: int = 2,
        adversary_policy: str = "nearest_landmark",
        max_cycles: int = 25,
        continuous_actions: bool = False,
    ):
        self.adversary_policy = check_choice(
            "adversary_policy", adversary_policy, ("nearest_landmark", "random")
        )
        base = SimpleAdversary(N=N, max_cycles=max_cycles, continuous_actions=continuous_actions)
        super().__init__(base, tuple(range(1, base.num_agents)))

    def opponent_action(self, key, state, agent):
        if self.adversary_policy == "random":
            return scripted.random_action(key, self.continuous_actions)
        n = self.base.num_agents
        direction = scripted.nearest_landmark_direction(
            state.p_pos[agent], state.p_vel[agent], state.p_pos[1:n], state.p_pos[n:]
        )
        return scripted.direction_to_action(direction, self.continuous_actions)


VIEWS = {
    "cooperative_navigation": CooperativeNavigation,
    "predator_prey": PredatorPrey,
    "physical_deception": PhysicalDeception,
}
