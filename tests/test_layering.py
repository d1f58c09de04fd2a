"""The package's layers import one way (docs/design.md, "Layout"), read from the source.

Every module's imports are parsed (``ast``; imports inside functions count too) and each must
land in a layer that its own layer may use:

    envs                     nothing from ignt_jax
    ignt_jax.registry        nothing
    ignt_jax.config          registry
    ignt_jax.nn              nn only: maths, no env and no config
    ignt_jax.io              io only: host files, knows nothing of what it stores
    ignt_jax.algos           nn, config, registry, and ``envs.core`` (the Env interface)
    ignt_jax.training        algos, nn, io, config, registry, envs
    the programs             anything (cli, train, evaluate, plot, policy, episode_gif)
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# layer -> the layers it may import (its own always allowed); "envs.core" is envs' interface
ALLOWED: dict[str, set[str]] = {
    "envs": set(),
    "registry": set(),
    "config": {"registry"},
    "nn": set(),
    "io": set(),
    "algos": {"nn", "config", "registry", "envs.core"},
    "training": {"algos", "nn", "io", "config", "registry", "envs", "envs.core"},
}
PROGRAMS = {"__init__", "cli", "train", "evaluate", "plot", "policy", "episode_gif"}


def layer_of_module(name: str) -> str | None:
    """The layer of dotted module ``name`` (``None``: outside the project, e.g. jax)."""
    parts = name.split(".")
    if parts[0] == "envs":
        return "envs.core" if parts[:2] == ["envs", "core"] else "envs"
    if parts[0] != "ignt_jax":
        return None
    if len(parts) == 1:
        return "package"
    return "program" if parts[1] in PROGRAMS else parts[1]


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts) if parts else rel.parts[0]


def imported_modules(source: str, name: str, is_package: bool) -> list[tuple[int, str]]:
    """``(line, module)`` for every import in ``source`` (relative ones resolved against
    ``name``); ``from a import b`` gives ``a.b`` (``b`` may be a submodule)."""
    package = name if is_package else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
    return found


def backward_imports(path: Path, source: str) -> list[str]:
    """The imports of the module at ``path`` that point against the layers' direction."""
    name = module_name(path)
    own = layer_of_module(name)
    if own in ("program", "package"):
        return []
    own = "envs" if own == "envs.core" else own
    bad = []
    for line, target in imported_modules(source, name, path.name == "__init__.py"):
        theirs = layer_of_module(target)
        if theirs is None or theirs == own or (own == "envs" and theirs == "envs.core"):
            continue  # outside the project, or within the layer
        if theirs == "package" or theirs not in ALLOWED[own]:
            bad.append(f"{path.relative_to(ROOT)}:{line}: {own} imports {target} ({theirs})")
    return bad


def project_modules() -> list[Path]:
    return sorted([*(ROOT / "ignt_jax").rglob("*.py"), *(ROOT / "envs").rglob("*.py")])


def test_every_module_belongs_to_a_layer():
    for path in project_modules():
        layer = layer_of_module(module_name(path))
        assert layer in (*ALLOWED, "program", "package", "envs.core"), path


@pytest.mark.parametrize(
    "path", project_modules(), ids=lambda p: str(p.relative_to(ROOT)).replace("/", ".")
)
def test_imports_point_down_the_layers(path):
    assert backward_imports(path, path.read_text()) == []


@pytest.mark.parametrize(
    ("where", "line"),
    [
        ("ignt_jax/nn/networks.py", "from ignt_jax.config import Config"),
        ("ignt_jax/nn/mixers.py", "import envs"),
        ("ignt_jax/nn/transforms.py", "from ignt_jax.algos.base import Algorithm"),
        ("ignt_jax/algos/value.py", "from ignt_jax.training.buffer import buffer_sample"),
        ("ignt_jax/algos/mac.py", "from envs.mpe.env import MPEEnv"),
        ("ignt_jax/io/metrics.py", "from ignt_jax.training.loop import TrainCarry"),
        ("ignt_jax/training/loop.py", "from ignt_jax.cli import run"),
        ("ignt_jax/training/rollout.py", "import ignt_jax"),
        ("ignt_jax/config.py", "from ignt_jax.nn.schedules import linear_schedule"),
        ("ignt_jax/registry.py", "from ignt_jax.config import Config"),
        ("envs/core.py", "from ignt_jax.config import Config"),
        ("ignt_jax/algos/fop.py", "from ..training import loop"),
        ("ignt_jax/nn/targets.py", "def f():\n    from ignt_jax.io import checkpoint\n"),
    ],
)
def test_a_backward_import_is_caught(where, line):
    """The check is not vacuous: each module with one backward import added fails it."""
    path = ROOT / where
    assert backward_imports(path, path.read_text()) == []
    assert len(backward_imports(path, path.read_text() + "\n" + line + "\n")) == 1
