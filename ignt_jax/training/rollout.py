"""Roll out a batch of envs for one whole episode each, recording fixed-length episodes.

Each env runs until its episode ends or reaches the limit ``T``; once an episode is done the env
is frozen (its state and observation stay as they were) and the remaining steps are padding
(``mask`` False, actions, last-action inputs and rewards zero, as in PyMARL's batches). The
batch stops stepping once every episode in it is done (SMAC episodes often end far before the
limit), and its records are padded out to ``T``. This is PyMARL's episode runner, vectorised,
with ``terminated`` and ``truncated`` kept apart.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from envs.core import Env
from ignt_jax.algos.base import ActFn, ExecuteFn
from ignt_jax.algos.episode import Episode, action_input_dim

Array = jax.Array


def to_env_actions(env: Env, actions: Array) -> tuple[Array, Array]:
    """Policy outputs -> ``(env actions, last-action inputs)`` for one env.

    Discrete actions pass through (inputs are one-hot). Continuous policies output pre-squash
    samples; ``tanh`` maps them to ``(-1, 1)`` (the input) and then affinely onto each agent's
    action box (what the env executes).
    """
    if env.discrete:
        return actions, jax.nn.one_hot(actions, env.n_actions)
    squashed = jnp.tanh(actions)
    lows = jnp.array([s.low for s in env.agent_action_spaces], jnp.float32)[:, None]
    highs = jnp.array([s.high for s in env.agent_action_spaces], jnp.float32)[:, None]
    return lows + (squashed + 1.0) * 0.5 * (highs - lows), squashed


def run_episodes(*args, **kwargs) -> Episode:
    """:func:`run_episodes_with_states` without the env states: ``n_envs`` episodes ->
    :class:`Episode` with leaves ``[B, ...]`` (under jit the states' stacking is dead code,
    removed)."""
    return run_episodes_with_states(*args, **kwargs)[0]


def run_episodes_with_states(
    env: Env,
    act: ActFn,
    init_hidden,
    params,
    key: Array,
    n_envs: int,
    t_env: Array,
    explore: bool,
    execute: ExecuteFn | None = None,
) -> tuple[Episode, Any]:
    """``n_envs`` episodes under policy ``act`` -> ``(Episode with leaves [B, ...], env states
    [B, T + 1, ...])``: the state before each step, then the final one (frozen after an
    episode ends), e.g. for renders.

    ``explore`` is passed to ``act`` (sampling vs greedy). ``execute`` (``None``: each agent's
    own action) maps the agents' joint action to the one the env executes. The episode records
    the agents' own actions and last-action inputs either way: they are what the policies
    chose and what each agent knows.
    """
    key_reset, key_steps = jax.random.split(key)
    obs, env_state = jax.vmap(env.reset)(jax.random.split(key_reset, n_envs))
    n_in = action_input_dim(env)
    carry = (
        env_state,
        obs,
        init_hidden(n_envs),
        jnp.zeros((n_envs, env.num_agents, n_in), jnp.float32),
        jnp.ones((n_envs,), jnp.bool_),
    )
    step_env = jax.vmap(env.step)
    to_env = jax.vmap(lambda a: to_env_actions(env, a))
    global_state = jax.vmap(env.global_state)
    avail_fn = jax.vmap(env.avail_actions)

    def one_step(carry, key):
        env_state, obs, hidden, last_action, active = carry
        key_act, key_env = jax.random.split(key)
        avail = avail_fn(env_state)
        state = global_state(env_state)
        actions, hidden = act(params, hidden, obs, last_action, avail, key_act, t_env, explore)
        env_actions, action_inputs = to_env(actions)
        if execute is not None:
            env_actions, _ = to_env(execute(params, state, actions))
        next_obs, next_state, reward, done, info = step_env(
            jax.random.split(key_env, n_envs), env_state, env_actions
        )
        frozen = lambda new, old: jnp.where(  # noqa: E731
            active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old
        )
        frozen_pad = lambda x: frozen(x, jnp.zeros_like(x))  # noqa: E731  0 after the end
        next_state = jax.tree.map(frozen, next_state, env_state)
        next_obs = frozen(next_obs, obs)
        record = {
            "obs": obs,
            "state": state,
            "avail": avail,
            "actions": frozen_pad(actions),
            "action_inputs": frozen_pad(action_inputs.astype(jnp.float32)),
            "reward": jnp.where(active, reward, 0.0),
            "terminated": info["terminated"] & active,
            "mask": active,
            "won": info.get("won", jnp.zeros_like(done)) & active,
            "env_state": env_state,
        }
        carry = (next_state, next_obs, hidden, action_inputs.astype(jnp.float32), active & ~done)
        return carry, record

    def padding(carry):
        """What the steps after every episode's end record: the frozen env, nothing else."""
        env_state, obs = carry[0], carry[1]
        return {
            "obs": obs,
            "state": global_state(env_state),
            "avail": avail_fn(env_state),
            "env_state": env_state,
        }

    keys = jax.random.split(key_steps, env.max_steps)
    steps, carry = steps_until_done(one_step, padding, carry, keys)
    final_state, final_obs = carry[0], carry[1]
    swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731  [T, B, ...] -> [B, T, ...]
    append = lambda seq, last: jnp.concatenate([swap(seq), last[:, None]], axis=1)  # noqa: E731
    episode = Episode(
        obs=append(steps["obs"], final_obs),
        state=append(steps["state"], global_state(final_state)),
        avail=append(steps["avail"], avail_fn(final_state)),
        actions=swap(steps["actions"]),
        action_inputs=swap(steps["action_inputs"]),
        reward=swap(steps["reward"]),
        terminated=swap(steps["terminated"]),
        mask=swap(steps["mask"]),
        won=jnp.any(steps["won"], axis=0),
    )
    states = jax.tree.map(append, steps["env_state"], final_state)
    return episode, states


def steps_until_done(one_step, padding, carry, keys: Array) -> tuple[dict, tuple]:
    """``lax.scan(one_step, carry, keys)`` that stops once no env is active (``carry[-1]``,
    ``[B]`` bool): ``-> (records [T, ...], final carry)``. The records of the steps it did not
    take are ``padding(final carry)`` for the keys that function returns (the frozen env) and
    zeros for the others, which is what a padded step holds. Under a vmap over seeds it runs
    until every seed's episodes are done."""
    n_steps = keys.shape[0]
    shapes = jax.eval_shape(lambda c: one_step(c, keys[0])[1], carry)
    empty = jax.tree.map(lambda s: jnp.zeros((n_steps, *s.shape), s.dtype), shapes)

    def active(loop):
        t, carry, _ = loop
        return (t < n_steps) & jnp.any(carry[-1])

    def step(loop):
        t, carry, records = loop
        carry, record = one_step(carry, keys[t])
        records = jax.tree.map(lambda seq, x: seq.at[t].set(x), records, record)
        return t + 1, carry, records

    taken, carry, records = jax.lax.while_loop(active, step, (jnp.int32(0), carry, empty))
    after = jnp.arange(n_steps) >= taken  # the steps not taken
    fill = padding(carry)

    def pad(seq, last):
        return jnp.where(after.reshape((n_steps,) + (1,) * last.ndim), last[None], seq)

    for name, last in fill.items():
        records[name] = jax.tree.map(pad, records[name], last)
    return records, carry
