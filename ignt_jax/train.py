"""Command-line driver: ``python -m ignt_jax.train --algo ALGO --env ENV --seeds S ...``.

Loops over compiled chunks (``ignt_jax.loop``) with the seeds vmapped, and between chunks logs
metrics, draws progress, checks for NaN/inf, and checkpoints. With no arguments it runs a short
IGNT-MAC (``vdn_ignt``) training on cooperative navigation and prints where its results are.

Run directory: ``config.json``, ``metrics.csv`` / ``metrics.jsonl`` (one row per seed per
evaluation), ``checkpoints/``, ``learning_curve.png`` and, with ``--render`` (MPE envs),
``episode.gif``. ``--resume DIR`` continues an
interrupted run from its last checkpoint, to the same final metrics as an uninterrupted run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

import envs
from ignt_jax.checkpoint import (
    latest_checkpoint,
    load_metadata,
    restore_checkpoint,
    save_checkpoint,
)
from ignt_jax.config import Config, ConfigError
from ignt_jax.episode_gif import check_renderable, write_episode_gif
from ignt_jax.loop import env_has_win, make_train, run_chunks, seed_keys, vmap_seeds
from ignt_jax.metrics import MetricsWriter
from ignt_jax.sweep import process_seeds, seed_sharding, shard_seeds

# The short default run (a few minutes on a 2-core CPU). PyMARL's SMAC settings learn slowly on
# MPE's 25-step episodes, so this run uses Adam at 1e-3, 4 updates per iteration and a small
# temperature (MPE's per-step rewards are about -1, and α = 0.5 would let entropy dominate).
DEFAULTS = {
    "algo": "vdn_ignt",
    "env": "mpe:cooperative_navigation",
    "seeds": 2,
    "total_steps": 30_000,
    "eval_interval": 5_000,
    "buffer_size": 1000,
    "optimizer": "adam",
    "lr": 1e-3,
    "actor_lr": 1e-3,
    "updates_per_iteration": 4,
    "alpha_start": 0.05,
    "alpha_finish": 0.01,
    "alpha_anneal_steps": 20_000,
}


class TrainingDiverged(RuntimeError):
    """A loss became NaN or inf; the message names the seed and the update."""


def run(
    config: Config,
    out_dir: str | Path,
    resume: bool = False,
    quiet: bool = False,
    stop_after: int | None = None,
    render: bool = False,
) -> Path:
    """Train ``config.seeds`` seeds side by side; ``-> run directory``.

    ``stop_after`` ends the run after that many chunks (checkpointed), as an interruption
    would; ``resume=True`` then continues it. ``render`` writes ``episode.gif``, a greedy
    episode of the first seed's final policy (MPE envs).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out / "checkpoints"
    env = envs.make(config.env, **config.env_params)
    if render:
        check_renderable(env)  # before training, not after it
    init, step, plan = make_train(config, env)
    has_win = env_has_win(env)
    seeds = [config.seed + k for k in range(config.seeds)]

    sharding = seed_sharding(config.seeds)
    carry = shard_seeds(jax.jit(vmap_seeds(init))(seed_keys(config)), sharding)
    start_chunk = 0
    writer = MetricsWriter(out, step_key="chunk")
    if resume:
        found = latest_checkpoint(ckpt_dir)
        if found is None:
            raise FileNotFoundError(f"--resume {out}: no checkpoint under {ckpt_dir}")
        differ = config_differences(load_metadata(found[1])["config"], config)
        if differ:
            raise ConfigError(
                f"--resume {out}: the config differs from the checkpointed run's in "
                + "; ".join(differ)
            )
        carry = shard_seeds(restore_checkpoint(found[1], carry), sharding)
        start_chunk = found[0]
        writer.truncate_after(start_chunk)
    config.to_json(out / "config.json")

    step_fn = jax.jit(vmap_seeds(step), donate_argnums=0)
    started = time.time()
    final = carry  # donated to the first chunk: only ``final`` is live after the loop
    for done in run_chunks(step_fn, carry, config, plan):
        final = done.carry
        check_finite(done.metrics, seeds)
        writer.write_rows(chunk_rows(done.metrics, seeds, done.chunk, config.algo, has_win))
        interrupted = stop_after is not None and done.chunk >= stop_after
        if done.chunk % config.checkpoint_every == 0 or done.last or interrupted:
            save_checkpoint(ckpt_dir, done.chunk, final, {"config": config.to_dict()})
        if not quiet:
            progress(done.chunk, config.total_steps, done.metrics, time.time() - started)
        if interrupted and not done.last:
            return out
    plot(out)
    if render:
        first_seed = jax.tree.map(lambda x: x[0], final.learner.params)
        write_episode_gif(config, env, first_seed, out / "episode.gif", seed=config.seed)
    return out


def config_differences(saved: dict[str, Any], config: Config) -> list[str]:
    """``field: saved -> now`` for every field where a checkpointed run's config (its JSON
    dict) and ``config`` differ. A field the saved config lacks was added to ``Config`` after
    that run was written, so the run used what its default does now."""
    defaults = json.loads(json.dumps(Config().to_dict()))
    saved = {k: v for k, v in defaults.items() if k not in saved} | saved
    now = json.loads(json.dumps(config.to_dict()))
    return [
        f"{k}: {saved.get(k, '(absent)')!r} -> {now.get(k, '(absent)')!r}"
        for k in sorted(set(saved) | set(now))
        if saved.get(k, "(absent)") != now.get(k, "(absent)")
    ]


def check_finite(metrics: dict[str, np.ndarray], seeds: list[int]) -> None:
    """Stop the run at the first non-finite loss, naming the seed and the update."""
    for k, update in enumerate(np.asarray(metrics["nan_update"])):
        if update >= 0:
            raise TrainingDiverged(f"loss became NaN/inf at seed {seeds[k]}, update {int(update)}")


def chunk_rows(
    metrics: dict[str, np.ndarray], seeds: list[int], chunk: int, algo: str, has_win: bool
) -> list[dict[str, Any]]:
    """One row per seed: identifiers first, then every scalar metric."""
    rows = []
    for k, seed in enumerate(seeds):
        row: dict[str, Any] = {"algo": algo, "seed": seed, "chunk": chunk}
        for name, value in metrics.items():
            if not has_win and name.endswith("win_rate"):
                continue
            row[name] = np.asarray(value)[k].item()
        rows.append(row)
    return rows


def progress(chunk: int, total_steps: int, metrics: dict[str, np.ndarray], elapsed: float) -> None:
    steps = int(np.min(metrics["env_steps"]))  # the slowest seed's real env steps
    ret = float(np.mean(metrics["eval_return"]))
    bar = "#" * min(30, int(30 * steps / total_steps))
    print(
        f"[{bar:<30}] chunk {chunk}  env steps {steps}/{total_steps}  "
        f"eval return {ret:.2f}  ({elapsed:.0f}s)",
        flush=True,
    )


def plot(out: Path) -> None:
    from ignt_jax.plotting import plot_learning_curve

    plot_learning_curve(out / "metrics.csv", out / "learning_curve.png", title=out.name)


# ----- command line -----------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ignt_jax.train",
        description="Train IGNT-MAC or a baseline; every config field is a flag.",
    )
    parser.add_argument("--config", help="a JSON file of config fields (flags override it)")
    parser.add_argument("--out", help="run directory (default: runs/<algo>_<env>_<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument(
        "--render",
        action="store_true",
        help="write episode.gif, a greedy episode of the first seed's policy (MPE envs)",
    )
    hosts = parser.add_argument_group("several hosts (each runs its own block of --seeds seeds)")
    hosts.add_argument("--coordinator", help="host:port of process 0, for jax.distributed")
    hosts.add_argument("--num-processes", type=int, default=1)
    hosts.add_argument("--process-id", type=int, default=0)
    for f in dataclasses.fields(Config):
        flag = "--" + f.name.replace("_", "-")
        if f.name == "env_params":
            parser.add_argument(flag, type=json.loads, help="env parameters as JSON")
        elif f.type == "bool":
            parser.add_argument(flag, type=_parse_bool, metavar="{true,false}")
        elif f.type == "int":
            parser.add_argument(flag, type=_parse_int)
        else:
            parser.add_argument(flag, type={"float": float}.get(str(f.type), str))
    return parser


def _parse_int(text: str) -> int:
    value = float(text)  # accepts 2e6
    if value != int(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
    return int(value)


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean")


def config_from_args(args: argparse.Namespace) -> Config:
    if args.resume:
        base = json.loads((Path(args.resume) / "config.json").read_text())
    elif args.config:
        base = json.loads(Path(args.config).read_text())
    else:
        base = dict(DEFAULTS)
    for f in dataclasses.fields(Config):
        value = getattr(args, f.name)
        if value is not None:
            base[f.name] = value
    return Config.from_dict(base)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = config_from_args(args)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = (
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
        out = str(Path(out) / f"process_{jax.process_index()}")
    if args.render:
        try:
            check_renderable(envs.make(config.env, **config.env_params))
        except TypeError as err:
            print(f"error: --render: {err}", file=sys.stderr)
            return 2
    run_dir = run(config, out, resume=bool(args.resume), quiet=args.quiet, render=args.render)
    gif = ", episode.gif" if args.render else ""
    print(
        f"results: {run_dir.resolve()} (config.json, metrics.csv, learning_curve.png{gif}, "
        "checkpoints/)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
