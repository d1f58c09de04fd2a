"""``make_train``: the whole training loop as two pure functions (docs/design.md §5).

``init(key) -> TrainCarry`` and ``step(carry) -> (carry, metrics)``, where one ``step`` is a
chunk of ``iterations`` iterations under ``lax.scan`` — roll out ``n_envs`` episodes, insert
them into the replay, take ``updates_per_iteration`` gradient steps once the replay holds a
batch, refresh the target parameters every ``target_update_interval`` episodes — followed by
a greedy evaluation when one is due (:func:`evaluation_due`; metric ``evaluated``). ``step``
is jitted once; a seed sweep is ``jax.vmap`` over the carry (:func:`vmap_seeds`, which names
the seed axis). Nothing here knows about files or the command line.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs
from envs.core import Env
from ignt_jax.algos import make_algorithm
from ignt_jax.algos.base import Algorithm, ExecuteFn, LearnerState, UpdateFn
from ignt_jax.config import Config, ConfigError
from ignt_jax.training.buffer import (
    EpisodeBuffer,
    buffer_add,
    buffer_init,
    buffer_sample,
    cut_episodes,
    time_outs_terminal,
)
from ignt_jax.training.rollout import run_episodes

Array = jax.Array

# The name of the vmapped seed axis (:func:`vmap_seeds`): seeds share a length bucket over it.
SEED_AXIS = "seed"


def vmap_seeds(fn: Callable) -> Callable:
    """``jax.vmap`` over the leading seed axis, named :data:`SEED_AXIS`. Use it for ``init`` and
    ``step``: a plain ``jax.vmap`` gives the same results, but with ``length_buckets > 1`` each
    seed then picks its own batch length, which vmap turns into computing every length."""
    return jax.vmap(fn, axis_name=SEED_AXIS)


@struct.dataclass
class TrainCarry:
    """Everything one seed's training needs between chunks (a checkpoint saves exactly this)."""

    learner: LearnerState
    buffer: EpisodeBuffer
    key: Array
    t_env: Array  # [] int32: real env steps taken
    episodes: Array  # [] int32: training episodes collected
    updates: Array  # [] int32: gradient steps taken
    chunk: Array  # [] int32: chunks completed
    nan_update: Array  # [] int32: first update whose loss was not finite, -1 if none


@dataclass(frozen=True)
class TrainPlan:
    """How a run's step budget is cut into compiled chunks.

    ``total_steps`` counts real env steps, as PyMARL's ``t_max`` does: a run goes on chunk by
    chunk until every seed has taken that many (:func:`budget_reached`). Where episodes can end
    before their limit (SMAC) the number of chunks is known only at the end: ``n_chunks`` is
    the number when every episode runs to its limit (the fewest), ``max_chunks`` when every
    episode lasts one step (the most, a bound that always ends the run).
    """

    iterations: int  # iterations per chunk
    n_chunks: int  # chunks when every episode runs to the limit
    steps_per_chunk: int  # upper bound: n_envs * episode limit * iterations
    max_chunks: int  # chunks when every episode lasts one step


def make_plan(config: Config, env: Env) -> TrainPlan:
    steps_per_iteration = config.n_envs * env.max_steps
    iterations = max(1, math.ceil(config.eval_interval / steps_per_iteration))
    steps_per_chunk = iterations * steps_per_iteration
    return TrainPlan(
        iterations=iterations,
        n_chunks=max(1, math.ceil(config.total_steps / steps_per_chunk)),
        steps_per_chunk=steps_per_chunk,
        max_chunks=max(1, math.ceil(config.total_steps / (iterations * config.n_envs))),
    )


def budget_reached(config: Config, env_steps) -> bool:
    """Whether every seed has taken ``config.total_steps`` real env steps (``env_steps [S]``)."""
    return bool(np.min(np.asarray(env_steps)) >= config.total_steps)


def seed_keys(config: Config) -> Array:
    """One key per seed, ``PRNGKey(seed + k)``: seed ``k`` of a sweep is a run with that seed."""
    return jnp.stack([jax.random.PRNGKey(config.seed + k) for k in range(config.seeds)])


def make_train(
    config: Config, env: Env | None = None
) -> tuple[
    Callable[[Array], TrainCarry], Callable[[TrainCarry], tuple[TrainCarry, dict]], TrainPlan
]:
    """``-> (init, step, plan)``; ``env`` defaults to ``envs.make(config.env, **env_params)``."""
    env = env if env is not None else envs.make(config.env, **config.env_params)
    algo = make_algorithm(config, env)
    if config.length_buckets > env.max_steps:
        raise ConfigError(
            f"config field 'length_buckets' = {config.length_buckets} is invalid: must be <= "
            f"the episode limit of {config.env!r} ({env.max_steps})"
        )
    algo = dataclasses.replace(
        algo,
        update=length_bucketed(algo.update, bucket_lengths(env.max_steps, config.length_buckets)),
    )
    plan = make_plan(config, env)

    def init(key: Array) -> TrainCarry:
        key_learner, key_carry = jax.random.split(key)
        learner = algo.init(key_learner)
        # The replay's shapes come from an abstract rollout: nothing is compiled or run for it.
        example = jax.eval_shape(
            lambda params, key: run_episodes(
                env, algo.act, algo.init_hidden, params, key, 1, jnp.int32(0), True
            ),
            learner.params,
            key_carry,
        )
        buffer = buffer_init(
            jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), example),
            config.buffer_size,
        )
        return TrainCarry(
            learner=learner,
            buffer=buffer,
            key=key_carry,
            t_env=jnp.int32(0),
            episodes=jnp.int32(0),
            updates=jnp.int32(0),
            chunk=jnp.int32(0),
            nan_update=jnp.int32(-1),
        )

    def step(carry: TrainCarry) -> tuple[TrainCarry, dict[str, Array]]:
        t_start = carry.t_env
        carry, per_iteration = jax.lax.scan(
            lambda c, _: iteration(algo, config, env, c), carry, None, length=plan.iterations
        )
        key, key_eval = jax.random.split(carry.key)
        due = evaluation_due(config, t_start, carry.t_env)
        evaluation = scheduled(
            due, lambda: evaluate(algo, config, env, carry.learner.params, key_eval, carry.t_env)
        )
        metrics = chunk_metrics(per_iteration) | evaluation | {"evaluated": due}
        metrics |= {
            "env_steps": carry.t_env,
            "episodes": carry.episodes,
            "updates": carry.updates,
            "nan_update": carry.nan_update,
        }
        return carry.replace(key=key, chunk=carry.chunk + 1), metrics

    return init, step, plan


def evaluation_due(config: Config, t_start: Array, t_end: Array) -> Array:
    """Whether a chunk that took a seed from ``t_start`` to ``t_end`` real env steps ends in a
    greedy test: when it crossed a multiple of ``eval_interval``, or when it first took the
    seed to ``total_steps`` (so that each seed's curve ends with its test at its budget).

    A seed past its budget goes on testing at the multiples: vmapped seeds whose episodes are
    shorter run on until the slowest has its budget (FOP on 3s_vs_5z: one seed to 3e5 of 2e5
    steps), and a run resumed with a larger budget then has that seed's tests past the old one
    (the curves' statistics stop each seed at its budget,
    ``experiments.reproduce.driver.curve_statistics``). The test runs where any seed is due
    (:func:`scheduled`), so such a seed's tests cost the others a chunk's test episodes now and
    then, not every chunk.

    PyMARL's schedule (``src/run.py`` lines 154 and 183: a test whenever ``t_env`` has moved
    ``test_interval`` past the last test) with tests at the multiples instead of drifting by
    each overshoot; a chunk covers about ``eval_interval`` steps or fewer (:func:`make_plan`
    sizes it for full-length episodes), so where episodes run to their limit every chunk
    tests, and where they end early (SMAC) only some do.
    """
    interval, budget = config.eval_interval, config.total_steps
    crossed = t_end // interval > t_start // interval
    return crossed | ((t_end >= budget) & (t_start < budget))


def scheduled(due: Array, evaluate_fn: Callable[[], dict[str, Array]]) -> dict[str, Array]:
    """``evaluate_fn()`` where ``due``, NaN where not. The episodes run only in chunks where
    some seed is due: ``due``'s maximum over the seeds is shared by all of them, so the
    ``lax.cond`` on it stays a branch under :func:`vmap_seeds` (seeds not due discard theirs)."""
    shapes = jax.eval_shape(evaluate_fn)

    def skip():
        return jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    metrics = jax.lax.cond(max_over_seeds(due.astype(jnp.int32)) > 0, evaluate_fn, skip)
    return jax.tree.map(lambda m: jnp.where(due, m, jnp.nan), metrics)


def make_untrained_evaluation(
    config: Config, env: Env | None = None
) -> Callable[[TrainCarry], dict[str, Array]]:
    """``carry -> metrics``: the greedy evaluation of the carry's policy as it stands, for the
    untrained level a learning curve starts from (env steps 0). Its key is folded from the
    carry's, which it leaves unchanged, so training goes the same with or without it."""
    env = env if env is not None else envs.make(config.env, **config.env_params)
    algo = make_algorithm(config, env)

    def untrained(carry: TrainCarry) -> dict[str, Array]:
        key = jax.random.fold_in(carry.key, 0)
        metrics = evaluate(algo, config, env, carry.learner.params, key, carry.t_env)
        return metrics | {
            "env_steps": carry.t_env,
            "episodes": carry.episodes,
            "updates": carry.updates,
        }

    return untrained


class ChunkDone(NamedTuple):
    """What :func:`run_chunks` yields after each chunk."""

    chunk: int  # chunks completed (counting those before a resume)
    carry: TrainCarry
    metrics: dict  # on the host, ``[seeds]`` leaves
    last: bool  # no chunk follows


def run_chunks(
    step: Callable[[TrainCarry], tuple[TrainCarry, dict]],
    carry: TrainCarry,
    config: Config,
    plan: TrainPlan,
    n_chunks: int | None = None,
) -> Iterator[ChunkDone]:
    """Run chunks of a (vmapped) ``step`` from ``carry``, yielding a :class:`ChunkDone` after
    each one.

    The stop rule of every driver: with ``n_chunks`` that many chunks; otherwise until every
    seed has taken ``config.total_steps`` real env steps (:func:`budget_reached`, checked on
    the carry first, so a finished run yields nothing) or ``plan.max_chunks`` chunks are done.
    """
    chunk = int(np.max(np.asarray(jax.device_get(carry.chunk))))
    start = chunk
    if n_chunks is None and budget_reached(config, jax.device_get(carry.t_env)):
        return
    last = False
    while not last:
        carry, metrics = step(carry)
        chunk += 1
        metrics = jax.device_get(metrics)
        if n_chunks is not None:
            last = chunk - start >= n_chunks
        else:
            last = budget_reached(config, metrics["env_steps"]) or chunk >= plan.max_chunks
        yield ChunkDone(chunk, carry, metrics, last)


def train_seeds(
    config: Config, env: Env | None = None, n_chunks: int | None = None
) -> tuple[TrainCarry, list[dict]]:
    """Run ``config.seeds`` vmapped seeds in memory for ``n_chunks`` chunks (default: until
    every seed has taken ``total_steps`` real env steps) ``-> (final carry, per-chunk metrics
    with [seeds] leaves, on the host)``.

    The notebook / experiment counterpart of the CLI driver: no files, no checkpoints.
    """
    init, step, plan = make_train(config, env)
    start = jax.jit(vmap_seeds(init))(seed_keys(config))
    final, history = start, []
    for done in run_chunks(jax.jit(vmap_seeds(step)), start, config, plan, n_chunks):
        final = done.carry
        history.append(done.metrics)
    return final, history


def bucket_lengths(limit: int, buckets: int) -> tuple[int, ...]:
    """The batch lengths updates may run on: ``buckets`` evenly spaced lengths, the last one
    the episode limit (``limit``)."""
    return tuple(sorted({math.ceil(limit * k / buckets) for k in range(1, buckets + 1)}))


def max_over_seeds(x: Array) -> Array:
    """``x``'s maximum over the seeds of a :func:`vmap_seeds` sweep, ``x`` itself where no seed
    axis is bound (one seed, or a plain ``jax.vmap``). A value shared by every seed is not
    batched, so a ``lax.switch`` on it stays a branch instead of becoming a select of all."""
    try:
        return jax.lax.pmax(x, SEED_AXIS)
    except NameError:  # no axis of that name: JAX's error for an unbound axis
        return x


def length_bucketed(update: UpdateFn, lengths: tuple[int, ...]) -> UpdateFn:
    """``update`` run on the batch cut to the shortest of ``lengths`` that holds its longest
    episode (the longest over the seeds of a sweep), as PyMARL cuts a batch to ``max_t_filled``.
    One branch per length under ``lax.switch``; only the chosen one runs."""
    if len(lengths) == 1:
        return update

    def cut_update(length: int) -> UpdateFn:
        return lambda learner, batch, key, t_env: update(
            learner, cut_episodes(batch, length), key, t_env
        )

    def bucketed(learner: LearnerState, batch, key: Array, t_env: Array):
        longest = max_over_seeds(jnp.max(batch.length))
        # The first length >= longest, from scalar comparisons only: an array of the lengths
        # would be batched by the surrounding vmap and turn the switch into a select.
        index = sum((longest > length).astype(jnp.int32) for length in lengths[:-1])
        branches = [cut_update(length) for length in lengths]
        return jax.lax.switch(index, branches, learner, batch, key, t_env)

    return bucketed


def iteration(
    algo: Algorithm, config: Config, env: Env, carry: TrainCarry
) -> tuple[TrainCarry, dict[str, Array]]:
    """Collect ``n_envs`` episodes, learn from the replay, refresh targets."""
    key, key_roll, key_updates = jax.random.split(carry.key, 3)
    learner = carry.learner
    episodes = run_episodes(
        env,
        algo.act,
        algo.init_hidden,
        learner.params,
        key_roll,
        config.n_envs,
        carry.t_env,
        True,
        training_execution(algo, config),
    )
    if config.timeout_terminal:
        episodes = time_outs_terminal(episodes)
    buffer = buffer_add(carry.buffer, episodes)
    t_env = carry.t_env + jnp.sum(episodes.mask).astype(jnp.int32)
    n_episodes = carry.episodes + config.n_envs
    # Updates start once the replay can sample a batch (PyMARL src/run.py line 169) and holds
    # burn_in_episodes episodes (the FOP release's burn_in_period, episode_buffer.py 232-233).
    ready = (buffer.size >= max(config.batch_size, config.burn_in_episodes)) & (
        t_env > config.learning_starts
    )

    def one_update(state, key):
        learner, updates, nan_update = state
        key_sample, key_loss = jax.random.split(key)
        batch = buffer_sample(buffer, key_sample, config.batch_size)

        def learn(learner):
            return algo.update(learner, batch, key_loss, t_env)

        def skip(learner):
            _, shapes = jax.eval_shape(learn, learner)
            return learner, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        new_learner, metrics = jax.lax.cond(ready, learn, skip, learner)
        bad = ready & ~jnp.isfinite(metrics["loss"]) & (nan_update < 0)
        nan_update = jnp.where(bad, updates, nan_update)
        updates = updates + ready.astype(jnp.int32)
        return (new_learner, updates, nan_update), metrics

    (learner, updates, nan_update), update_metrics = jax.lax.scan(
        one_update,
        (learner, carry.updates, carry.nan_update),
        jax.random.split(key_updates, config.updates_per_iteration),
    )
    interval = algo.target_update_interval
    refresh = (n_episodes // interval) > (carry.episodes // interval)
    learner = learner.replace(
        target_params=jax.tree.map(
            lambda p, t: jnp.where(refresh, p, t), learner.params, learner.target_params
        )
    )
    metrics = jax.tree.map(lambda x: jnp.mean(x, axis=0), update_metrics)
    metrics |= {
        "train_return": jnp.mean(episodes.episode_return),
        "train_win_rate": jnp.mean(episodes.won.astype(jnp.float32)),
        "learned": ready.astype(jnp.float32),
    }
    carry = carry.replace(
        learner=learner,
        buffer=buffer,
        key=key,
        t_env=t_env,
        episodes=n_episodes,
        updates=updates,
        nan_update=nan_update,
    )
    return carry, metrics


def chunk_metrics(per_iteration: dict[str, Array]) -> dict[str, Array]:
    """Reduce per-iteration metrics to one value per chunk: learning metrics are averaged over
    the iterations that learned, episode statistics over all of them."""
    learned = per_iteration["learned"]
    weight = learned / jnp.maximum(jnp.sum(learned), 1.0)
    out = {}
    for name, value in per_iteration.items():
        if name in ("train_return", "train_win_rate", "learned"):
            out[name] = jnp.mean(value)
        else:
            out[name] = jnp.sum(value * weight)
    return out


def training_execution(algo: Algorithm, config: Config) -> ExecuteFn | None:
    """What training rollouts execute: each agent's own action (``None``) or, under
    ``execute: transformed``, the algorithm's transformed joint action."""
    if config.execute == "decentralised":
        return None
    if algo.transformed_execution is None:
        raise ConfigError(
            f"config field 'execute' = {config.execute!r} is invalid: {config.algo!r} has no "
            "transformed execution"
        )
    return algo.transformed_execution


def evaluate(
    algo: Algorithm, config: Config, env: Env, params, key: Array, t_env: Array
) -> dict[str, Array]:
    """Greedy (deterministic) episodes, each agent executing its own action: mean return and
    win rate. Under ``execute: transformed`` the same episodes (same keys) are also run with
    the transformed joint action executed, as ``eval_return_transformed`` and
    ``eval_win_rate_transformed``."""

    def greedy(execute, suffix):
        episodes = run_episodes(
            env,
            algo.act,
            algo.init_hidden,
            params,
            key,
            config.eval_episodes,
            t_env,
            False,
            execute,
        )
        return {
            f"eval_return{suffix}": jnp.mean(episodes.episode_return),
            f"eval_win_rate{suffix}": jnp.mean(episodes.won.astype(jnp.float32)),
        }

    metrics = greedy(None, "")
    execute = training_execution(algo, config)
    if execute is not None:
        metrics |= greedy(execute, "_transformed")
    return metrics


def env_has_win(env: Env) -> bool:
    """Whether the env reports ``info["won"]`` (so that win rates mean something)."""
    obs, state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    del obs
    actions = jax.eval_shape(env.sample_actions, jax.random.PRNGKey(0), state)
    info = jax.eval_shape(env.step, jax.random.PRNGKey(0), state, actions)[4]
    return "won" in info
