"""Run-directory ownership: one live process per run directory, fresh runs only in empty ones.

A run holds :class:`RunLock` on ``<run dir>/.lock`` for its whole lifetime: an exclusive
``flock`` that the kernel releases when the process dies, however it dies, so a lock left by a
killed run (a dead pid in the file) is simply taken over, while a second live process is
refused with the holder's pid. The file's inode is re-checked after locking, so a lock
released and unlinked by its holder at the same moment cannot be shared by two processes.

:func:`claim_fresh` refuses a directory that already holds anything (a fresh run must not mix
its rows or checkpoints with another's) unless ``overwrite``, which removes only the files a
run writes. :func:`clean_temp_files` removes the temp files of interrupted atomic writes.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

LOCK_NAME = ".lock"
# What a run writes into its directory: what ``--overwrite`` may remove.
RUN_FILES = (
    "config.json",
    "metrics.csv",
    "metrics.jsonl",
    "checkpoints",
    "policies",
    "learning_curve.png",
    "win_rate.png",
    "episode.gif",
    "tensorboard",
    "wandb",
)


class RunDirError(RuntimeError):
    """A run directory that this process may not use; the message says why and what to do."""


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return f"process {text}" if text.isdigit() else "another process"


class RunLock:
    """``with RunLock(run_dir):`` holds the run directory's lock (the directory must exist).

    Raises :class:`RunDirError` naming the holder's pid when another live process holds it.
    """

    def __init__(self, run_dir: str | os.PathLike[str]) -> None:
        self.path = Path(run_dir) / LOCK_NAME
        self.fd: int | None = None

    def __enter__(self) -> RunLock:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise RunDirError(
                    f"run directory {self.path.parent} is in use by {_holder(self.path)} "
                    f"(its lock file {LOCK_NAME}); wait for it to finish or choose another --out"
                ) from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder unlinked it as we opened it: lock the new file
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        os.fsync(fd)
        self.fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            self.path.unlink(missing_ok=True)  # still locked: no one can take the old inode
            os.close(self.fd)
            self.fd = None


def foreign_entries(run_dir: Path) -> list[str]:
    """Entries of ``run_dir`` other than its lock file, sorted."""
    return sorted(p.name for p in run_dir.iterdir() if p.name != LOCK_NAME)


def claim_fresh(run_dir: Path, overwrite: bool) -> list[str]:
    """Make ``run_dir`` (locked by the caller) ready for a fresh run ``-> what was removed``.

    A non-empty directory is refused unless ``overwrite``; then the files a run writes
    (:data:`RUN_FILES`) are removed, and anything else is still refused (it is not ours).
    """
    present = foreign_entries(run_dir)
    if not present:
        return []
    if not overwrite:
        raise RunDirError(
            f"{run_dir} is not empty ({', '.join(present[:4])}{', ...' if len(present) > 4 else ''}); "
            f"continue that run with --resume {run_dir}, or add --overwrite to replace it"
        )
    others = [name for name in present if name not in RUN_FILES and not _is_temp(name)]
    if others:
        raise RunDirError(
            f"--overwrite: {run_dir} holds files that are not a run's ({', '.join(others[:4])}); "
            "choose another --out"
        )
    for name in present:
        target = run_dir / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        else:
            target.unlink(missing_ok=True)
    return present


def _is_temp(name: str) -> bool:
    """The temp-file names of :func:`ignt_jax.io.checkpoint.atomic_write`: ``.NAME.XXXX.tmp``."""
    return name.startswith(".") and name.endswith(".tmp")


def clean_temp_files(run_dir: Path) -> list[Path]:
    """Remove leftover temp files of interrupted atomic writes in ``run_dir`` and its
    ``checkpoints/`` and ``policies/`` (the caller holds the lock, so none is being written)
    ``-> removed``."""
    removed = []
    for directory in (run_dir, run_dir / "checkpoints", run_dir / "policies"):
        if not directory.is_dir():
            continue
        for p in directory.iterdir():
            if _is_temp(p.name) and p.is_file():
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed
