"""Episode renders of MPE worlds: frames drawn with matplotlib, written as an animated GIF.

MPE2's colour scheme: good agents blue, adversaries red, landmarks grey. A landmark that is
some agent's goal (``MPEState.goal``) is drawn green. In a :class:`~envs.mpe.views.TeamView`
the learning team is outlined in black; the scripted opponents are not. The camera is fixed
for the whole episode and frames every entity that appears in it.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from envs.mpe.env import MPEEnv, MPEState

AGENT_COLOR = (0.35, 0.35, 0.85)
ADVERSARY_COLOR = (0.85, 0.35, 0.35)
LANDMARK_COLOR = (0.25, 0.25, 0.25)
GOAL_COLOR = (0.15, 0.65, 0.15)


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


def render_frames(env, states: list[MPEState], size_px: int = 320) -> list[np.ndarray]:
    """Draw each state as an RGB frame ``[size_px, size_px, 3] uint8``."""
    # A figure of its own on the Agg canvas: no pyplot, so a notebook's backend is untouched.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    world, team = world_of(env)
    if not states:
        raise ValueError("render_frames: no states to draw")
    spec = world.spec
    n_agents = world.num_agents
    radius = np.asarray(spec.size, np.float64)
    positions = np.stack([np.asarray(s.p_pos, np.float64) for s in states])
    extent = max(1.0, float(np.max(np.abs(positions) + radius[:, None])) * 1.05)
    colors = [
        ADVERSARY_COLOR if name.startswith("adversary") else AGENT_COLOR
        for name in world.agent_names
    ]
    dpi = 80
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    frames = []
    for t, state in enumerate(states):
        ax.clear()
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        goals = {int(g) for g in np.asarray(state.goal) if g >= 0}
        for k in range(world.num_landmarks):
            color = GOAL_COLOR if k in goals else LANDMARK_COLOR
            ax.add_patch(Circle(positions[t, n_agents + k], radius[n_agents + k], color=color))
        for i in range(n_agents):
            outline = "black" if i in team else "none"
            ax.add_patch(
                Circle(positions[t, i], radius[i], facecolor=colors[i], edgecolor=outline, lw=1.5)
            )
        ax.set_title(f"step {t}", fontsize=9)
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return frames


def save_gif(frames: list[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames as a looping animated GIF."""
    from PIL import Image

    if not frames:
        raise ValueError("save_gif: no frames")
    if fps <= 0:
        raise ValueError(f"save_gif: fps must be > 0, got {fps}")
    path = Path(path)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
    )
    return path
