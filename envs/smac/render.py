"""Episode renders of SMAC maps: each state drawn as an RGB frame with matplotlib (Agg).

Top-down, in map units: the map's unpathable cells shaded grey; allies blue, enemies red, each
unit type its own marker (legend) at the unit's true radius; a health bar (green) and, for
units with shields, a shield bar (cyan) above every live unit; a line from each unit with a
target (an attack order, or an attack-move that has acquired one) to it, in its team's colour
(a medivac's heal target in green); dead units as small grey crosses. The camera is fixed for
the episode: a square framing every unit's position in it, at least :data:`MIN_SPAN` map
units wide. The title gives the step, the return so far and the units left on each side.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs.smac.env import SMAC, SMACState
from envs.smac.world import ORDER_ATTACK, ORDER_ATTACK_MOVE

ALLY_COLOR = (0.2, 0.4, 0.85)
ENEMY_COLOR = (0.85, 0.25, 0.2)
HEALTH_COLOR = (0.2, 0.75, 0.25)
SHIELD_COLOR = (0.1, 0.8, 0.9)
HEAL_COLOR = (0.3, 0.85, 0.3)
DEAD_COLOR = (0.55, 0.55, 0.55)
TERRAIN_COLOR = 0.82  # grey level of unpathable cells
MARKERS = {
    "marine": "o",
    "marauder": "s",
    "medivac": "P",
    "stalker": "^",
    "zealot": "D",
    "colossus": "h",
    "zergling": "v",
}
MIN_SPAN = 12.0  # map units: the camera never zooms in further
BAR_HEIGHT = 0.16  # map units


def check_smac(env) -> SMAC:
    if not isinstance(env, SMAC):
        raise TypeError(f"render: expected a SMAC env, got {type(env).__name__}")
    return env


def camera(positions: np.ndarray, radius: np.ndarray) -> tuple[float, float, float]:
    """``(centre x, centre y, half width)`` of a square framing ``positions [T, U, 2]``
    (every unit at every step, with its radius and room for its bars)."""
    lo = np.min(positions - radius[None, :, None], axis=(0, 1))
    hi = np.max(positions + radius[None, :, None], axis=(0, 1))
    centre = (lo + hi) / 2
    half = max(MIN_SPAN / 2, float(np.max(hi - lo)) / 2 + 1.5)
    return float(centre[0]), float(centre[1]), half


def marker_size(radius: float, half_width: float, axes_inches: float) -> float:
    """A scatter marker's size (points²) whose width is the unit's diameter on the axes."""
    points_per_unit = axes_inches * 72.0 / (2 * half_width)
    return (2 * radius * points_per_unit) ** 2


def draw_bars(ax, x: float, y: float, width: float, fractions: Sequence[tuple[float, tuple]]):
    """Stacked bars above ``(x, y)``: each ``(fraction full, colour)``, the first lowest."""
    from matplotlib.patches import Rectangle

    for k, (fraction, color) in enumerate(fractions):
        bottom = y + k * (BAR_HEIGHT + 0.04)
        ax.add_patch(Rectangle((x - width / 2, bottom), width, BAR_HEIGHT, color="0.25", lw=0))
        ax.add_patch(
            Rectangle((x - width / 2, bottom), width * fraction, BAR_HEIGHT, color=color, lw=0)
        )


def render_frames(
    env,
    states: list[SMACState],
    size_px: int = 480,
    returns: Sequence[float] | None = None,
) -> list[np.ndarray]:
    """Draw each state as an RGB frame ``[size_px, size_px, 3] uint8``; ``returns[t]`` (the
    return before step ``t``) goes in the title when given."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    smac = check_smac(env)
    if not states:
        raise ValueError("render_frames: no states to draw")
    roster = smac.sim.roster
    max_health, max_shield = roster.health, roster.shield
    positions = np.stack([np.asarray(s.world.pos, np.float64) for s in states])
    cx, cy, half = camera(positions, roster.radius)
    dpi = 80
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 0.93))
    axes_inches = size_px / dpi
    blocked = ~np.asarray(smac.sim.path_grid, bool)  # [x, y]
    types = sorted(set(roster.type_names), key=list(MARKERS).index)
    legend = [
        Line2D([], [], ls="", marker=MARKERS[t], color="0.3", label=t, markersize=7) for t in types
    ]
    frames = []
    for t, state in enumerate(states):
        world = state.world
        health, shield = np.asarray(world.health), np.asarray(world.shield)
        alive = health > 0
        order, target = np.asarray(world.order), np.asarray(world.target)
        pos = positions[t]
        ax.clear()
        ax.imshow(
            np.where(blocked.T, TERRAIN_COLOR, 1.0),
            cmap="gray",
            vmin=0,
            vmax=1,
            origin="lower",
            extent=(0, blocked.shape[0], 0, blocked.shape[1]),
        )
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        attacking = (order == ORDER_ATTACK) | (order == ORDER_ATTACK_MOVE)
        for u in np.flatnonzero(alive & attacking & (target >= 0)):
            v = int(target[u])
            if not alive[v]:
                continue
            heal = roster.is_ally[u] == roster.is_ally[v]
            team = ALLY_COLOR if roster.is_ally[u] else ENEMY_COLOR
            ax.plot(
                [pos[u, 0], pos[v, 0]],
                [pos[u, 1], pos[v, 1]],
                color=HEAL_COLOR if heal else team,
                lw=1.2,
                alpha=0.8,
                zorder=2,
            )
        for u in range(roster.n_units):
            x, y = pos[u]
            if not alive[u]:
                ax.plot(x, y, marker="x", color=DEAD_COLOR, markersize=5, zorder=3)
                continue
            team = ALLY_COLOR if roster.is_ally[u] else ENEMY_COLOR
            ax.scatter(
                [x],
                [y],
                s=marker_size(float(roster.radius[u]), half, axes_inches),
                marker=MARKERS[roster.type_names[u]],
                color=team,
                edgecolors="black",
                linewidths=0.5,
                zorder=4,
            )
            bars = [(float(health[u] / max_health[u]), HEALTH_COLOR)]
            if max_shield[u] > 0:
                bars.append((float(shield[u] / max_shield[u]), SHIELD_COLOR))
            width = max(0.9, 2 * float(roster.radius[u]))
            draw_bars(ax, x, y + float(roster.radius[u]) + 0.12, width, bars)
        ax.legend(handles=legend, loc="lower right", fontsize=7, framealpha=0.8)
        allies_left = int(np.sum(alive & roster.is_ally))
        enemies_left = int(np.sum(alive & ~roster.is_ally))
        title = f"{smac.spec.name}  step {t}"
        if returns is not None:
            title += f"  return {float(returns[t]):.2f}"
        title += (
            f"\nallies {allies_left}/{smac.num_agents}  enemies {enemies_left}/{smac.n_enemies}"
        )
        fig.suptitle(title, fontsize=9, y=0.995)
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return frames
