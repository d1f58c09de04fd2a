"""Episode renders of MPE worlds: frames drawn with matplotlib, written as an animated GIF.

MPE2's colour scheme: good agents blue, adversaries red, landmarks grey. A landmark that is
some agent's goal (``MPEState.goal``) is drawn green; every landmark also gets a ring and a
cross, so that small ones stay visible. In a :class:`~envs.mpe.views.TeamView` the learning
team is outlined in black; the scripted opponents are not. The scale is fixed (the square
``[-ARENA, ARENA]²`` for every episode, MPE2's spawn square dotted); an entity beyond it is a
hollow triangle at the edge. The title shows the step and, when given, the return so far.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

from envs.mpe.env import MPEEnv, MPEState

AGENT_COLOR = (0.35, 0.35, 0.85)
ADVERSARY_COLOR = (0.85, 0.35, 0.35)
LANDMARK_COLOR = (0.25, 0.25, 0.25)
GOAL_COLOR = (0.15, 0.65, 0.15)
SPAWN_EDGE = (0.6, 0.6, 0.6)
ARENA = 1.6  # half width of every frame, in world units: one scale for every episode
MIN_MARK = 0.06  # the smallest ring drawn round a landmark, in world units


def world_of(env) -> tuple[MPEEnv, np.ndarray]:
    """``(the MPE world, indices of the learning agents in it)`` for an MPE env or a view."""
    base = getattr(env, "base", env)
    if not isinstance(base, MPEEnv):
        raise TypeError(f"render: expected an MPE env, got {type(env).__name__}")
    team = np.asarray(getattr(env, "team", np.arange(base.num_agents)))
    return base, team


def episode_states(states: MPEState, mask: np.ndarray | None = None) -> list[MPEState]:
    """One env's stacked states ``[T + 1, ...]`` -> the states of the episode as a list: the
    state before every live step (``mask [T]``, default all) and the one after the last."""
    p_pos = np.asarray(states.p_pos)
    steps = p_pos.shape[0] - 1
    live = steps if mask is None else int(np.sum(np.asarray(mask)))
    if p_pos.ndim != 3 or not 0 <= live <= steps:
        raise ValueError(
            f"episode_states: expected one env's states [T + 1, E, 2] and a mask of at most T "
            f"live steps, got p_pos {p_pos.shape} and {live} live steps"
        )
    return [jax.tree.map(lambda x, t=t: np.asarray(x)[t], states) for t in range(live + 1)]


def render_frames(
    env,
    states: list[MPEState],
    size_px: int = 320,
    returns: Sequence[float] | None = None,
) -> list[np.ndarray]:
    """Draw each state as an RGB frame ``[size_px, size_px, 3] uint8``; ``returns[t]`` (the
    return before step ``t``) goes in the title with the step when given."""
    # A figure of its own on the Agg canvas: no pyplot, so a notebook's backend is untouched.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    world, team = world_of(env)
    if not states:
        raise ValueError("render_frames: no states to draw")
    spec = world.spec
    n_agents = world.num_agents
    radius = np.asarray(spec.size, np.float64)
    positions = np.stack([np.asarray(s.p_pos, np.float64) for s in states])
    colors = [
        ADVERSARY_COLOR if name.startswith("adversary") else AGENT_COLOR
        for name in world.agent_names
    ]
    dpi = 80
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.88))
    frames = []
    for t, state in enumerate(states):
        ax.clear()
        ax.set_xlim(-ARENA, ARENA)
        ax.set_ylim(-ARENA, ARENA)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        # The square entities start in (MPE2's [-1, 1]): a fixed reference on every frame.
        ax.add_patch(Rectangle((-1, -1), 2, 2, fill=False, ls=":", lw=0.8, edgecolor=SPAWN_EDGE))
        goals = {int(g) for g in np.asarray(state.goal) if g >= 0}
        for k in range(world.num_landmarks):
            color = GOAL_COLOR if k in goals else LANDMARK_COLOR
            centre = positions[t, n_agents + k]
            # A landmark's true disc, and a ring and cross that stay visible when it is tiny.
            ax.add_patch(Circle(centre, radius[n_agents + k], color=color, alpha=0.9))
            ax.add_patch(
                Circle(centre, max(radius[n_agents + k], MIN_MARK), fill=False, color=color, lw=1.2)
            )
            ax.plot(*centre, marker="+", color=color, markersize=7, mew=1.5)
            outside_marker(ax, centre, color)
        for i in range(n_agents):
            outline = "black" if i in team else "none"
            ax.add_patch(
                Circle(positions[t, i], radius[i], facecolor=colors[i], edgecolor=outline, lw=1.5)
            )
            outside_marker(ax, positions[t, i], colors[i])
        title = f"step {t}/{len(states) - 1}"
        if returns is not None:
            title += f"   return {float(returns[t]):.2f}"
        fig.suptitle(title, fontsize=10, y=0.985)
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return frames


def outside_marker(ax, position: np.ndarray, color) -> None:
    """An entity beyond the fixed arena: a hollow triangle at the edge, where it left."""
    if np.all(np.abs(position) <= ARENA):
        return
    edge = np.clip(position, -ARENA * 0.96, ARENA * 0.96)
    ax.plot(*edge, marker="^", markersize=8, mfc="none", mec=color, mew=1.5)


def save_gif(frames: list[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames as a looping animated GIF."""
    from PIL import Image

    if not frames:
        raise ValueError("save_gif: no frames")
    if fps <= 0:
        raise ValueError(f"save_gif: fps must be > 0, got {fps}")
    path = Path(path)
    images = [Image.fromarray(f) for f in frames]
    # Written to a temp file and renamed into place: a kill mid-write leaves the old GIF.
    tmp = path.with_name(f".{path.name}.tmp")
    images[0].save(
        tmp,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000 / fps),
        loop=0,
    )
    os.replace(tmp, path)
    return path
