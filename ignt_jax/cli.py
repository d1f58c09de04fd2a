"""Command-line driver: ``python -m ignt_jax.train --algo ALGO --env ENV --seeds S ...``.

Loops over compiled chunks (``ignt_jax.training.loop``) with the seeds vmapped, and between chunks logs
metrics, draws progress, checks for NaN/inf, and checkpoints. With no arguments it runs a short
IGNT-MAC (``vdn_ignt``) training on cooperative navigation and prints where its results are.

Run directory: ``config.json``, ``metrics.csv`` / ``metrics.jsonl`` (one row per seed per
evaluation), ``policies/`` (a small policy file per evaluation), ``checkpoints/`` (the latest
resumable training state only, its replay cut to the filled part), ``learning_curve.png``
and, with ``--render`` (MPE envs), ``episode.gif``. ``--resume DIR`` continues an interrupted
run from its newest valid checkpoint, to the same final metrics as an uninterrupted run;
``--resume DIR --total-steps N`` extends a run.

What guards a run (issue 17): the directory is locked for the run's lifetime and a fresh run
refuses a non-empty one (``--overwrite``); the memory is estimated before anything is
allocated (``--max-memory``); checkpoints are verified on resume and the metrics files
rebuilt from each other; a loss beyond ``--max-loss`` stops the run. Mistakes in what was
asked for are one line ``error: ...`` with exit status 2; Ctrl-C exits 130, saying how to
resume.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import inspect
import json
import math
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Any, NoReturn

import jax
import numpy as np

import envs
from ignt_jax.algos.mac import transform_width
from ignt_jax.config import (
    ALGOS,
    CHOICES,
    PRESETS,
    Config,
    ConfigError,
    default_preset,
    preset,
)
from ignt_jax.episode_gif import check_renderable, write_episode_gif
from ignt_jax.io.checkpoint import (
    CheckpointError,
    atomic_write,
    latest_checkpoint,
    list_checkpoints,
    load_metadata,
)
from ignt_jax.io.metrics import MetricsWriter
from ignt_jax.io.rundir import RunDirError, RunLock, claim_fresh, clean_temp_files
from ignt_jax.training import memory
from ignt_jax.training.loop import (
    env_has_win,
    make_train,
    make_untrained_evaluation,
    run_chunks,
    seed_keys,
    vmap_seeds,
)
from ignt_jax.training.memory import MemoryLimitError, available_bytes, human
from ignt_jax.training.sweep import process_seeds, seed_sharding, shard_seeds
from ignt_jax.training.train_state import restore_latest, save_train_state

try:  # the saved policies (ignt_jax/policy.py)
    from ignt_jax.policy import save_policy
except ImportError:
    save_policy = None
try:  # optional TensorBoard / Weights & Biases logging (ignt_jax/io/sinks.py)
    from ignt_jax.io.sinks import make_sinks
except ImportError:
    make_sinks = None

# The short default run (a few minutes on a 2-core CPU): the ``mpe`` preset (settings measured
# to learn on MPE's 25-step episodes) with 2 seeds and 30k env steps. A run without --config
# or --preset gets its env's default preset, and on MPE these two values too.
DEFAULT_RUN = {"seeds": 2, "total_steps": 30_000}
DEFAULTS = preset("mpe", algo="vdn_ignt", env="mpe:cooperative_navigation", **DEFAULT_RUN).to_dict()


# A loss above this (in absolute value) stops the run as diverged (``--max-loss``): generous
# enough for every algorithm's healthy losses here, which stay below about 1e3.
DEFAULT_MAX_LOSS = 1e8
# The fields a resumed run may change: its step budget (``--resume DIR --total-steps N``).
BUDGET_FIELDS = ("total_steps",)
# Counters in the compiled loop are int32; seeds are PRNGKey's 32-bit unsigned seeds.
INT_MAX = 2**31 - 1
SEED_MAX = 2**32 - 1


class TrainingDiverged(RuntimeError):
    """A loss became NaN or inf or exceeded the bound; the message names the seed and update."""


class UsageError(ValueError):
    """A mistake in how the run was asked for (a name, a file, a directory); one line."""


def run(
    config: Config,
    out_dir: str | Path,
    resume: bool = False,
    quiet: bool = False,
    stop_after: int | None = None,
    render: bool = False,
    *,
    overwrite: bool = False,
    max_memory: int | None = None,
    max_loss: float = DEFAULT_MAX_LOSS,
    preset: str | None = None,
    tensorboard: bool = False,
    wandb: bool = False,
) -> Path:
    """Train ``config.seeds`` seeds side by side; ``-> run directory``.

    ``stop_after`` ends the run after that many chunks (checkpointed), as an interruption
    would; ``resume=True`` then continues it (``config`` may differ from the saved one in
    :data:`BUDGET_FIELDS` only). A fresh run refuses a non-empty ``out_dir`` unless
    ``overwrite``. The run's memory is estimated before anything is allocated and refused
    above ``max_memory`` bytes (default: the free memory). ``render`` writes ``episode.gif``,
    a greedy episode of the first seed's final policy (MPE envs). A run that fails before its
    first checkpoint removes the directory it created.
    """
    out = Path(out_dir)
    check_int_ranges(config)
    try:
        env = envs.make(config.env, **config.env_params)
    except ValueError as err:
        where = "" if str(err).startswith("env ") else f"env_params of {config.env!r}: "
        raise UsageError(suggest_env(config.env) or f"{where}{err}") from None
    if render:
        try:
            check_renderable(env)  # before training, not after it
        except TypeError as err:
            raise UsageError(f"--render: {err}") from None
    if resume and not out.is_dir():
        raise UsageError(f"--resume {out}: no such run directory")
    if resume and preset is None:  # kept in the checkpoints the resumed run writes
        preset = saved_preset(out)
    init, step, plan = make_train(config, env)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        out.mkdir()
        created = True  # only one process can create it
    except FileExistsError:
        created = False
    with RunLock(out):
        try:
            session = _Session(
                config, out, quiet, preset, max_loss, resume, overwrite, max_memory, stop_after,
                render, tensorboard, wandb,
            )  # fmt: skip
            return session.train(env, init, step, plan)
        except Exception:
            if created and not list_checkpoints(out / "checkpoints"):
                shutil.rmtree(out, ignore_errors=True)  # a failed start leaves no directory
            raise


@dataclasses.dataclass
class _Session:
    """One process's training into a locked run directory (the body of :func:`run`)."""

    config: Config
    out: Path
    quiet: bool
    preset: str | None
    max_loss: float
    resume: bool
    overwrite: bool
    max_memory: int | None
    stop_after: int | None
    render: bool
    tensorboard: bool
    wandb: bool

    def say(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)

    def train(self, env, init, step, plan) -> Path:
        config, out = self.config, self.out
        for tmp in clean_temp_files(out):
            self.say(f"note: removed {tmp.relative_to(out)}, left by an interrupted write")
        if not self.resume:
            claim_fresh(out, self.overwrite)
        sinks = self.open_sinks()
        try:
            final = self.train_into(env, init, step, plan, sinks)
        finally:
            for sink in sinks:
                sink.close()
        if final is None:
            return out
        plot(out)
        if self.render:
            first_seed = jax.tree.map(lambda x: x[0], final.learner.params)
            write_episode_gif(config, env, first_seed, out / "episode.gif", seed=config.seed)
        return out

    def train_into(self, env, init, step, plan, sinks):
        """Estimate, compile, allocate, restore and run the chunks ``-> final carry`` (None
        when ``stop_after`` stopped the run)."""
        config, out = self.config, self.out
        seeds = [config.seed + k for k in range(config.seeds)]
        self.header(seeds)
        keys = seed_keys(config)
        init_fn = jax.jit(vmap_seeds(init))
        shapes = jax.eval_shape(init_fn, keys)
        if self.max_memory:
            limit, source = self.max_memory, "--max-memory"
        else:
            limit, source = available_bytes(), "the free memory"
        estimated = memory.estimate(shapes, config.batch_size)
        memory.check(estimated, limit, source)
        atomic_write(out / "config.json", config_json(config))  # a restartable directory
        self.say("compiling the training chunk (a minute or two on a CPU) ...")
        begun = time.time()
        sharding = seed_sharding(config.seeds)
        chunk_fn = compile_chunk(step, shapes, sharding)
        estimated = memory.with_compiled(estimated, chunk_fn)
        memory.check(estimated, limit, source)
        self.say(f"compiled in {time.time() - begun:.0f}s; memory about {human(estimated.total)}")
        carry = allocating(lambda: shard_seeds(init_fn(keys), sharding), estimated)
        writer = MetricsWriter(out, step_key="chunk")
        if self.resume:
            carry = self.resume_from(out / "checkpoints", carry, sharding, writer, env)
        has_win = env_has_win(env)
        if writer.columns is None:  # nothing logged yet: the untrained policy's level first
            self.evaluate_untrained(env, has_win, carry, seeds, writer, sinks, chunk_fn)
        return self.loop(chunk_fn, carry, plan, has_win, seeds, writer, sinks, estimated)

    def evaluate_untrained(self, env, has_win, carry, seeds, writer, sinks, chunk_fn) -> None:
        """Chunk 0: the greedy evaluation at env step 0, its rows holding the columns of every
        later row (the training metrics empty)."""
        evaluation = jax.jit(vmap_seeds(make_untrained_evaluation(self.config, env)))
        metrics = jax.device_get(evaluation(carry))
        columns = [*ROW_IDS, *(n for n in chunk_fn.out_info[1] if logged(n, has_win))]
        rows = [
            {c: row.get(c) for c in columns}  # None: written blank (CSV) and null (JSONL)
            for row in chunk_rows(metrics, seeds, 0, self.config.algo, has_win)
        ]
        writer.write_rows(rows)
        for sink in sinks:
            sink.write(rows)
        win = f", win rate {np.mean(metrics['eval_win_rate']):.2f}" if has_win else ""
        self.say(f"untrained policy: eval return {np.mean(metrics['eval_return']):.2f}{win}")

    def open_sinks(self) -> list:
        """The TensorBoard / W&B sinks asked for (``ignt_jax.io.sinks``); a missing optional
        package is a one-line :class:`UsageError`."""
        if not (self.tensorboard or self.wandb):
            return []
        if make_sinks is None:
            raise UsageError("--tensorboard/--wandb need ignt_jax.io.sinks, which this build lacks")
        try:
            return make_sinks(self.out, self.tensorboard, self.wandb, self.config.to_dict())
        except ImportError as err:
            raise UsageError(str(err)) from None

    def preset_name(self) -> str:
        if self.preset is not None:
            return self.preset
        return "not recorded" if self.resume else "none"  # saved before checkpoints kept it

    def header(self, seeds: list[int]) -> None:
        c = self.config
        span = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
        self.say(
            f"{'resuming' if self.resume else 'training'} {c.algo} on {c.env}"
            f"{f' {c.env_params}' if c.env_params else ''} (preset: {self.preset_name()}), "
            f"seeds {span}, {c.total_steps:,} env steps per seed"
        )
        self.say(f"run directory: {self.out.resolve()}")

    def same_width(self, saved: dict[str, Any], env) -> tuple[str, ...]:
        """``("transform_hidden",)`` when the saved run's transform width resolves to this
        config's (a run saved with 64 before the default became 0, "the width the input
        sets", resumes where that is 64); else ``()``."""
        if self.config.family != "mac" or not isinstance(saved.get("transform_hidden"), int):
            return ()
        then = self.config.replace(transform_hidden=saved["transform_hidden"])
        same = transform_width(then, env) == transform_width(self.config, env)
        return ("transform_hidden",) if same else ()

    def resume_from(self, ckpt_dir: Path, carry, sharding, writer: MetricsWriter, env):
        """``carry`` restored from the newest valid checkpoint (bad ones named and moved
        aside), the metrics files cut back (and rebuilt) to it; a directory without a
        checkpoint starts again from step 0."""

        def differences(saved: dict[str, Any]) -> list[str]:
            return config_differences(
                saved, self.config, ignore=BUDGET_FIELDS + self.same_width(saved, env)
            )

        try:
            restored = restore_latest(ckpt_dir, carry, differences)
        except CheckpointError as err:
            raise CheckpointError(f"--resume {self.out}: {err}") from None
        except ValueError as err:
            raise ConfigError(
                f"--resume {self.out}: the config differs from the checkpointed run's in {err}"
            ) from None
        if restored is None:
            self.say("note: no checkpoint yet: the run starts again from step 0")
            chunk = 0
        else:
            for why in restored.skipped:
                self.say(f"note: skipped checkpoint {why} (moved aside as .bad)")
            carry, chunk = shard_seeds(restored.carry, sharding), restored.chunk
            self.say(f"resuming from checkpoint {chunk}")
        for note in writer.restore_to(chunk):
            self.say(f"note: {note}")
        return carry

    def loop(self, chunk_fn, carry, plan, has_win, seeds, writer, sinks, estimated):
        """Run the chunks, logging, checking and checkpointing each ``-> final carry`` (None
        when ``stop_after`` stopped it early)."""
        config, out = self.config, self.out
        updates_before = np.asarray(jax.device_get(carry.updates))
        clock = _Clock(int(np.min(jax.device_get(carry.t_env))), config.total_steps)
        final = carry  # donated to the first chunk: only ``final`` is live after the loop
        chunks = run_chunks(chunk_fn, carry, config, plan)
        while True:
            done = allocating(lambda: next(chunks, None), estimated)
            if done is None:
                return final
            final = done.carry
            check_finite(done.metrics, seeds)
            check_loss_bound(done.metrics, seeds, self.max_loss, updates_before, done.chunk)
            updates_before = np.asarray(done.metrics["updates"])
            rows = chunk_rows(done.metrics, seeds, done.chunk, config.algo, has_win)
            writer.write_rows(rows)
            for sink in sinks:
                sink.write(rows)
            env_steps = int(np.min(done.metrics["env_steps"]))
            if save_policy is not None:
                save_policy(out, env_steps, config, final.learner.params)
            interrupted = self.stop_after is not None and done.chunk >= self.stop_after
            if done.chunk % config.checkpoint_every == 0 or done.last or interrupted:
                metadata = {"config": config.to_dict(), "preset": self.preset}
                save_train_state(out / "checkpoints", done.chunk, final, metadata)
            if not self.quiet:
                progress(done.chunk, config.total_steps, done.metrics, clock, has_win)
            if interrupted and not done.last:
                return None


class _Clock:
    """Elapsed time and the ETA from the env steps done since this process started."""

    def __init__(self, steps_at_start: int, total_steps: int) -> None:
        self.start, self.steps_at_start, self.total = time.time(), steps_at_start, total_steps

    def elapsed(self) -> float:
        return time.time() - self.start

    def eta(self, steps: int) -> str:
        done = steps - self.steps_at_start
        if done <= 0 or steps >= self.total:
            return "0s" if steps >= self.total else "?"
        return _duration(self.elapsed() / done * (self.total - steps))


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


def compile_chunk(step, shapes, sharding):
    """The vmapped chunk, compiled ahead of time for carries shaped like ``shapes`` (its
    memory analysis sizes the working set before anything is allocated). The carry is
    donated: a chunk updates the replay in place."""
    if sharding is not None:
        shapes = jax.tree.map(
            lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), shapes
        )
    return jax.jit(vmap_seeds(step), donate_argnums=0).lower(shapes).compile()


def allocating(fn, estimated: memory.MemoryEstimate):
    """``fn()``, synchronised, with an out-of-memory failure raised as a one-line
    :class:`MemoryLimitError` naming the field to lower, instead of a traceback (or a wait on
    a result never made)."""
    try:
        return jax.block_until_ready(fn())
    except Exception as err:
        if memory.is_allocation_failure(err):
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise MemoryLimitError(
                f"out of memory ({first[:200]}); the run needs about {human(estimated.total)}: "
                f"{memory.advice(estimated)}"
            ) from None
        raise


def config_json(config: Config) -> bytes:
    return (json.dumps(config.to_dict(), indent=2, sort_keys=True) + "\n").encode()


def check_int_ranges(config: Config) -> None:
    """Integer fields fit the compiled loop's int32 counters; seeds are 32-bit (``seed + seeds
    - 1 <= 2**32 - 1``), so no seed silently aliases another."""
    for f in dataclasses.fields(Config):
        value = getattr(config, f.name)
        if f.type != "int" or f.name == "seed" or value <= INT_MAX:
            continue
        raise ConfigError(f"config field {f.name!r} = {value} is invalid: must be <= {INT_MAX}")
    last = config.seed + config.seeds - 1
    if last > SEED_MAX:
        raise ConfigError(
            f"config field 'seed' = {config.seed} is invalid: the run's seeds go up to {last}, "
            f"and seeds are 32-bit (at most {SEED_MAX})"
        )


def suggest_env(name: str) -> str | None:
    """``"unknown env ...; did you mean ...?"`` for a name that is not registered."""
    known = envs.names()
    if name in known:
        return None
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.4)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"unknown env {name!r}; {hint}(--list envs lists them)"


def config_differences(
    saved: dict[str, Any], config: Config, ignore: tuple[str, ...] = ()
) -> list[str]:
    """``field: saved -> now`` for every field (but ``ignore``'s) where a checkpointed run's
    config (its JSON dict) and ``config`` differ. A field the saved config lacks was added to
    ``Config`` after that run was written, so the run used what its default does now."""
    defaults = json.loads(json.dumps(Config().to_dict()))
    saved = {k: v for k, v in defaults.items() if k not in saved} | saved
    now = json.loads(json.dumps(config.to_dict()))
    return [
        f"{k}: {saved.get(k, '(absent)')!r} -> {now.get(k, '(absent)')!r}"
        for k in sorted(set(saved) | set(now))
        if k not in ignore and saved.get(k, "(absent)") != now.get(k, "(absent)")
    ]


def check_finite(metrics: dict[str, np.ndarray], seeds: list[int]) -> None:
    """Stop the run at the first non-finite loss, naming the seed and the update."""
    for k, update in enumerate(np.asarray(metrics["nan_update"])):
        if update >= 0:
            raise TrainingDiverged(f"loss became NaN/inf at seed {seeds[k]}, update {int(update)}")


def check_loss_bound(
    metrics: dict[str, np.ndarray],
    seeds: list[int],
    bound: float,
    updates_before: np.ndarray,
    chunk: int,
) -> None:
    """Stop the run when a chunk's mean of any loss exceeds ``bound`` in absolute value,
    naming the seed and the chunk's updates (the metrics are chunk means, so the updates are
    a range); the checkpoint before this chunk is kept."""
    for name in sorted(k for k in metrics if k.endswith("loss")):
        for k, value in enumerate(np.abs(np.asarray(metrics[name], dtype=np.float64))):
            if value > bound:
                first, last = int(updates_before[k]) + 1, int(np.asarray(metrics["updates"])[k])
                raise TrainingDiverged(
                    f"{name} {value:.3g} exceeded --max-loss {bound:g} at seed {seeds[k]}, "
                    f"updates {first}-{last} (chunk {chunk}); the last good checkpoint is kept"
                )


ROW_IDS = ("algo", "seed", "chunk")  # the first columns of every metrics row


def logged(name: str, has_win: bool) -> bool:
    """Whether a chunk metric is written: win rates only for envs that report wins, and not
    ``evaluated`` (it says which rows hold ``eval_*`` values; the others leave them empty)."""
    return name != "evaluated" and (has_win or not name.endswith("win_rate"))


def evaluated_seeds(metrics: dict[str, np.ndarray], n_seeds: int) -> np.ndarray:
    """``[seeds]`` bool: which seeds ran a greedy test in this chunk (every seed where the
    metrics carry no ``evaluated``, as the untrained evaluation's)."""
    if "evaluated" not in metrics:
        return np.ones(n_seeds, dtype=bool)
    return np.asarray(metrics["evaluated"], dtype=bool)


def chunk_rows(
    metrics: dict[str, np.ndarray], seeds: list[int], chunk: int, algo: str, has_win: bool
) -> list[dict[str, Any]]:
    """One row per seed: identifiers first, then every scalar metric; a seed's ``eval_*``
    metrics only where it ran a test in this chunk (:func:`evaluated_seeds`)."""
    tested = evaluated_seeds(metrics, len(seeds))
    rows = []
    for k, seed in enumerate(seeds):
        row: dict[str, Any] = dict(zip(ROW_IDS, (algo, seed, chunk)))
        for name, value in metrics.items():
            if logged(name, has_win) and (tested[k] or not name.startswith("eval_")):
                row[name] = np.asarray(value)[k].item()
        rows.append(row)
    return rows


def progress(
    chunk: int, total_steps: int, metrics: dict[str, np.ndarray], clock: _Clock, has_win: bool
) -> None:
    steps = int(np.min(metrics["env_steps"]))  # the slowest seed's real env steps
    tested = evaluated_seeds(metrics, len(np.asarray(metrics["env_steps"])))
    test = ""
    if tested.any():  # the mean over the seeds that ran a greedy test in this chunk
        test = f"  eval return {float(np.mean(np.asarray(metrics['eval_return'])[tested])):.2f}"
        if has_win:
            win_rate = float(np.mean(np.asarray(metrics["eval_win_rate"])[tested]))
            test += f"  win rate {win_rate:.2f}"
    bar = "#" * min(30, int(30 * steps / total_steps))
    print(
        f"[{bar:<30}] chunk {chunk}  env steps {steps}/{total_steps}{test}"
        f"  ({_duration(clock.elapsed())}, ETA {clock.eta(steps)})",
        flush=True,
    )


def plot(out: Path) -> None:
    from ignt_jax.io.plotting import plot_learning_curve

    plot_learning_curve(out / "metrics.csv", out / "learning_curve.png", title=out.name)


# ----- command line -----------------------------------------------------------------------
# The values a string (or small integer) field takes, for --help; Config validates them.
LISTS = ("algos", "envs", "presets")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {message} (--help lists the flags)\n")


def field_help() -> dict[str, str]:
    """Each config field's help: the comment beside it (or the comment lines just above it)
    in ``ignt_jax/config.py``, else its section's heading."""
    import ignt_jax.config as config_module

    helps: dict[str, str] = {}
    above: list[str] = []
    section = ""
    for line in inspect.getsource(config_module.Config).splitlines():
        text = line.strip()
        if text.startswith("# -----"):
            section, above = text.strip("# -").strip(), []
        elif text.startswith("#"):
            above.append(text.lstrip("# ").strip())
        elif m := re.match(r"^(\w+): [^=]+=\s*(.*?)(?:\s+#\s*(.*))?$", text):
            helps[m.group(1)] = m.group(3) or " ".join(above) or section
            above = []
        else:
            above = []
    return helps


def _default_text(name: str, default: Any) -> str:
    shown = json.dumps(default) if isinstance(default, dict) else default
    base = DEFAULTS.get(name)
    run = f"; {base} in the no-argument run" if base is not None and base != default else ""
    return f"(default: {shown}{run})"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="python -m ignt_jax.train",
        description="Train IGNT-MAC or a baseline; every config field is a flag. Without "
        "--config or --resume, flags override the short default run's settings.",
        allow_abbrev=False,
    )
    parser.add_argument(
        "--config", metavar="FILE", help="a JSON object of config fields (flags override it)"
    )
    parser.add_argument(
        "--out", metavar="DIR", help="run directory (default: runs/<algo>_<env>_<time>)"
    )
    parser.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the run in DIR from its newest valid checkpoint; only "
        + ", ".join(f"--{f.replace('_', '-')}" for f in BUDGET_FIELDS)
        + " may change (to extend it)",
    )
    parser.add_argument(
        "--preset",
        metavar="NAME",
        help="start from a named preset of settings (default: the env's default preset; "
        "--list presets lists them)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="start afresh in a --out that holds a run"
    )
    parser.add_argument(
        "--list", choices=LISTS, help="print the algorithms, envs or presets and exit"
    )
    parser.add_argument("--quiet", action="store_true", help="no header or progress lines")
    parser.add_argument(
        "--render",
        action="store_true",
        help="write episode.gif, a greedy episode of the first seed's policy (MPE envs)",
    )
    parser.add_argument(
        "--max-memory",
        type=_parse_size,
        metavar="SIZE",
        help="refuse a run whose estimated memory exceeds SIZE, e.g. 8GB (default: the free "
        "memory of the device)",
    )
    parser.add_argument(
        "--max-loss",
        type=_parse_positive_float,
        default=DEFAULT_MAX_LOSS,
        metavar="X",
        help=f"stop as diverged when a chunk's loss exceeds X in absolute value (default: "
        f"{DEFAULT_MAX_LOSS:g})",
    )
    parser.add_argument(
        "--tensorboard", action="store_true", help="also log to TensorBoard event files"
    )
    parser.add_argument(
        "--wandb", action="store_true", help="also log to Weights & Biases (offline works)"
    )
    hosts = parser.add_argument_group("several hosts (each runs its own block of --seeds seeds)")
    hosts.add_argument("--coordinator", help="host:port of process 0, for jax.distributed")
    hosts.add_argument(
        "--num-processes", type=_parse_int, default=1, help="processes in all (default: 1)"
    )
    hosts.add_argument(
        "--process-id", type=_parse_int, default=0, help="this process's index (default: 0)"
    )
    fields = parser.add_argument_group("config fields")
    helps = field_help()
    defaults = Config()
    for f in dataclasses.fields(Config):
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        text = f"{helps.get(f.name, f.name)} {_default_text(f.name, default)}"
        if f.name == "env":
            text += "; --list envs lists them"
        choices = CHOICES.get(f.name)
        metavar = "{" + ",".join(map(str, choices)) + "}" if choices else None
        if f.name == "env_params":
            fields.add_argument(flag, type=_parse_json_object, metavar="JSON", help=text)
        elif f.type == "bool":
            fields.add_argument(flag, type=_parse_bool, metavar="{true,false}", help=text)
        elif f.type == "int":
            fields.add_argument(flag, type=_parse_int, metavar=metavar or "N", help=text)
        elif f.type == "float":
            fields.add_argument(flag, type=float, metavar="X", help=text)
        else:
            fields.add_argument(flag, type=str, metavar=metavar or "TEXT", help=text)
    return parser


def _parse_int(text: str) -> int:
    """An integer, also written as 2e6; inf, NaN and fractions are refused."""
    try:
        return int(text.strip())  # exact for any size
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite integer")
    if value != int(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
    return int(value)


def _parse_positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive finite number")
    return value


def _parse_size(text: str) -> int:
    try:
        return memory.parse_size(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean")


def _parse_json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not JSON ({err})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"{text!r} is not a JSON object")
    return value


def load_json_object(path: Path, what: str) -> dict[str, Any]:
    """The JSON object in ``path``; a one-line :class:`UsageError` naming ``what`` and the file
    when it is missing, unreadable, binary, not JSON, nested too deeply or not an object."""
    where = f"{what} {path}"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"{where}: no such file") from None
    except UnicodeDecodeError:
        raise UsageError(f"{where}: not a text file (not UTF-8: binary?)") from None
    except OSError as err:
        raise UsageError(f"{where}: cannot be read ({err.strerror or err})") from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise UsageError(f"{where}: not valid JSON ({err})") from None
    except RecursionError:
        raise UsageError(f"{where}: JSON nested too deeply") from None
    if not isinstance(value, dict):
        kind = {list: "an array", type(None): "null", str: "a string"}.get(type(value), "a number")
        raise UsageError(f"{where}: holds {kind}, not an object of config fields") from None
    return value


def newest_saved(run_dir: Path, key: str, kind: type) -> Any:
    """``key`` of the newest readable checkpoint's metadata in ``run_dir`` that holds it as a
    ``kind``; None where none does."""
    for _, path in reversed(list_checkpoints(run_dir / "checkpoints")):
        try:
            value = load_metadata(path).get(key)
        except CheckpointError:
            continue
        if isinstance(value, kind):
            return value
    return None


def saved_preset(run_dir: Path) -> str | None:
    """The preset (or ``--config FILE``) the run in ``run_dir`` started from, as its
    checkpoints record it; None where none does."""
    return newest_saved(run_dir, "preset", str)


def saved_config(run_dir: Path) -> dict[str, Any]:
    """The config of the run in ``run_dir``: its ``config.json``, or (missing or damaged) the
    newest checkpoint's sidecar."""
    if not run_dir.is_dir():
        raise UsageError(f"--resume {run_dir}: no such run directory")
    try:
        return load_json_object(run_dir / "config.json", "--resume")
    except UsageError as err:
        saved = newest_saved(run_dir, "config", dict)
        if saved is not None:
            return saved
        raise UsageError(f"{err} and no checkpoint holds the config") from None


def default_config(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The values a fresh run without --config starts from, and its preset's name: the preset
    named by --preset, else the env's default preset (``mpe`` with :data:`DEFAULT_RUN`'s seeds
    and budget, as the no-argument run)."""
    env = args.env or DEFAULTS["env"]
    name = args.preset or default_preset(env)
    if name not in PRESETS:
        raise UsageError(unknown_name("preset", name, PRESETS))
    extra = DEFAULT_RUN if args.preset is None and name == default_preset(DEFAULTS["env"]) else {}
    return preset(name, algo=args.algo or DEFAULTS["algo"], **extra).to_dict(), name


def unknown_name(kind: str, name: str, known) -> str:
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1, cutoff=0.4)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"unknown {kind} {name!r}; {hint}(--list {kind}s lists them)"


def config_from_args(args: argparse.Namespace) -> Config:
    """The run's config from the flags; :func:`config_and_preset` also names the preset."""
    return config_and_preset(args)[0]


def config_and_preset(args: argparse.Namespace) -> tuple[Config, str | None]:
    """Flags over (a --config file | a resumed run's config | the preset); a resumed run may
    change only :data:`BUDGET_FIELDS`, any other flag that changes a value is refused."""
    flags = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(Config)
        if getattr(args, f.name) is not None
    }
    if args.algo is not None and args.algo not in ALGOS:
        raise UsageError(unknown_name("algo", args.algo, ALGOS))
    preset = None
    if args.resume:
        extra = [f for f in ("config", "preset", "out", "overwrite") if getattr(args, f)]
        if extra:
            raise UsageError(
                f"--resume {args.resume} continues that run with its own config and directory; "
                f"drop {', '.join('--' + f for f in extra)}"
            )
        base = saved_config(Path(args.resume))
        saved = Config.from_dict(base).to_dict()
        changed = sorted(k for k, v in flags.items() if k not in BUDGET_FIELDS and v != saved[k])
        if changed:
            raise UsageError(
                f"--resume {args.resume}: only {', '.join(BUDGET_FIELDS)} may change when a run "
                f"is resumed, the flags change {', '.join(changed)}"
            )
    elif args.config:
        base = load_json_object(Path(args.config), "--config")
        preset = f"--config {args.config}"
    else:
        base, preset = default_config(args)
    config = Config.from_dict(base | flags)
    check_int_ranges(config)
    if config.env not in envs.names():
        raise UsageError(suggest_env(config.env))
    return config, preset


def print_list(what: str) -> None:
    names = {"algos": ALGOS, "envs": envs.names(), "presets": PRESETS}[what]
    print("\n".join(map(str, names)))


def one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def interrupted_message(out: Path | None) -> str:
    """What is left of a stopped run and how to continue it."""
    if out is None or not out.is_dir():
        return "nothing was kept: run the command again"
    found = latest_checkpoint(out / "checkpoints")
    resume = f"python -m ignt_jax.train --resume {out}"
    if found is None:
        return f"stopped before the first checkpoint; {resume} starts the run again"
    return f"stopped; checkpoint {found[0]} is intact; continue with: {resume}"


# Mistakes in what was asked for: one line, exit status 2.
USER_ERRORS = (ConfigError, UsageError, RunDirError, MemoryLimitError, CheckpointError)


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as stop:  # --help, or a one-line argparse error
        return int(stop.code or 0)
    if args.list:
        print_list(args.list)
        return 0
    out = None
    try:
        config, preset = config_and_preset(args)
        out = Path(
            args.resume
            or args.out
            or f"runs/{config.algo}_{config.env.replace(':', '-')}_{int(time.time())}"
        )
        if args.num_processes > 1:
            # Seeds are independent, so hosts need no collectives: process k trains seeds
            # seed + k*S ... seed + (k+1)*S - 1 into its own run directory.
            jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
            config = config.replace(
                seed=process_seeds(config.seed, config.seeds, jax.process_index())[0]
            )
            out = out / f"process_{jax.process_index()}"
        run_dir = run(
            config,
            out,
            resume=bool(args.resume),
            quiet=args.quiet,
            render=args.render,
            overwrite=args.overwrite,
            max_memory=args.max_memory,
            max_loss=args.max_loss,
            preset=preset,
            tensorboard=args.tensorboard,
            wandb=args.wandb,
        )
    except KeyboardInterrupt:
        print(interrupted_message(out), file=sys.stderr)
        return 130
    except USER_ERRORS as err:
        print(f"error: {one_line(err)}", file=sys.stderr)
        return 2
    except TrainingDiverged as err:
        print(f"error: training diverged: {one_line(err)}", file=sys.stderr)
        return 1
    except OSError as err:  # a full disk, a file size limit, a lost mount
        print(f"error: {one_line(err)}; {interrupted_message(out)}", file=sys.stderr)
        return 1
    gif = ", episode.gif" if args.render else ""
    print(
        f"results: {run_dir.resolve()} (config.json, metrics.csv, learning_curve.png{gif}, "
        "policies/, checkpoints/)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
