"""Top-down maps of the room world (matplotlib): walls, obstacles, the agent and its view, paths, coverage.

Coordinates are the world's: metres, x to the right, y up, heading counter-clockwise from +x. Every
artist carries a ``gid`` (``'walls'``, ``'obstacles'``, ``'agent'``, ``'heading'``, ``'view_cone'``,
``'trajectory'``, ``'goal'``, ``'coverage'``) so code and tests can find what was drawn.
"""

from __future__ import annotations

import numpy as np

from ptzlab.viz.layout_checks import check_bounds, check_pose, check_walls, obstacle_mask
from ptzlab.world.render import ray_distances
from ptzlab.world.rooms import AGENT_RADIUS  # the agent's body radius in metres

WALL_COLOR = "#333333"
OBSTACLE_COLOR = "#a0522d"
AGENT_COLOR = "#e8741e"
CONE_COLOR = "#ffd400"
PATH_COLOR = "#d62728"
GOAL_COLOR = "#2ca02c"


def wall_segments(layout):
    """Split a layout's segments into walls and obstacles.

    Parameters
    ----------
    layout : Layout-like
        ``walls`` float (M, 4) rows (x0, y0, x1, y1) in metres; optional ``segment_kind`` (M,) of
        ``'wall'``/``'obstacle'`` (or integers, non-zero = obstacle).

    Returns
    -------
    walls, obstacles : numpy.ndarray
        float64 (Mw, 4) and (Mo, 4) with Mw + Mo = M.

    Lesson 4 §1.
    """
    segments = check_walls(getattr(layout, "walls", None))
    mask = obstacle_mask(layout, len(segments))
    return segments[~mask], segments[mask]


def view_cone(layout, pose, fov_deg: float = 90.0, view_range=None, rays: int = 91) -> np.ndarray:
    """The floor area the agent sees: its field of view clipped by the walls.

    Parameters
    ----------
    layout : Layout-like
        Needs ``walls`` (M, 4).
    pose : array-like of 3 floats
        ``(x, y, heading)``.
    fov_deg : float
        Horizontal field of view in degrees, in (0, 360).
    view_range : float or None
        Longest sight line drawn in metres; None = unlimited (up to the walls).
    rays : int
        Rays across the field of view (>= 2).

    Returns
    -------
    numpy.ndarray
        float64 (rays + 1, 2): polygon vertices, the agent's position first.

    Lesson 4 §1.
    """
    x, y, heading = check_pose(pose)
    if not (0 < fov_deg < 360):
        raise ValueError(f"fov_deg must lie in (0, 360) degrees, got {fov_deg!r}")
    if int(rays) < 2:
        raise ValueError(f"rays must be >= 2, got {rays!r}")
    if view_range is not None and not view_range > 0:
        raise ValueError(f"view_range must be positive or None, got {view_range!r}")
    half = np.radians(fov_deg) / 2
    angles = heading + np.linspace(half, -half, int(rays))  # left edge to right edge
    far = 100.0 if view_range is None else float(view_range)
    dist = ray_distances(check_walls(layout.walls), (x, y), angles, far=far)
    points = np.stack([x + dist * np.cos(angles), y + dist * np.sin(angles)], axis=1)
    return np.vstack([[x, y], points])


def plot_topdown(
    layout,
    pose=None,
    trajectory=None,
    goal=None,
    ax=None,
    fov_deg: float = 90.0,
    view_range=None,
    title=None,
):
    """Draw a room from above, optionally with the agent, its view, a path and a goal.

    Parameters
    ----------
    layout : Layout-like
        ``walls`` (M, 4), ``bounds`` (xmin, ymin, xmax, ymax), optional ``segment_kind`` and ``room_id``.
    pose : array-like of 3 floats or None
        The agent's ``(x, y, heading)``: a disc of radius 0.2 m, a heading tick and its view cone.
    trajectory : array-like, shape (T, 2) or (T, 3), or None
        Positions (headings ignored) drawn as a line with a dot at the start.
    goal : array-like of 2 or 3 floats or None
        Goal position (and heading, drawn as an arrow).
    ax : matplotlib.axes.Axes or None
        Where to draw; None makes a new 5 x 5 inch figure.
    fov_deg : float
        Horizontal field of view of the view cone (the renderer's is 90).
    view_range : float or None
        Clip the view cone at this many metres (None: up to the walls).
    title : str or None
        Axes title; None uses ``layout.room_id`` when there is one.

    Returns
    -------
    matplotlib.axes.Axes
        With one LineCollection per segment kind (gid 'walls', 'obstacles'), each holding one line per
        segment.

    Lesson 4 §1.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon

    walls, obstacles = wall_segments(layout)
    xmin, ymin, xmax, ymax = check_bounds(getattr(layout, "bounds", None))
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    if pose is not None:
        cone = Polygon(
            view_cone(layout, pose, fov_deg, view_range),
            closed=True,
            facecolor=CONE_COLOR,
            edgecolor="none",
            alpha=0.35,
            zorder=1,
            gid="view_cone",
        )
        ax.add_patch(cone)
    ax.add_collection(
        LineCollection(
            walls.reshape(-1, 2, 2), colors=WALL_COLOR, linewidths=2.5, zorder=3, gid="walls"
        )
    )
    if len(obstacles):
        ax.add_collection(
            LineCollection(
                obstacles.reshape(-1, 2, 2),
                colors=OBSTACLE_COLOR,
                linewidths=2.0,
                zorder=3,
                gid="obstacles",
            )
        )
    if trajectory is not None:
        path = np.asarray(trajectory, dtype=float)
        if (
            path.ndim != 2
            or path.shape[1] not in (2, 3)
            or len(path) == 0
            or not np.isfinite(path).all()
        ):
            raise ValueError(
                f"trajectory must be a finite (T, 2) or (T, 3) array with T >= 1, got shape "
                f"{path.shape}"
            )
        ax.plot(path[:, 0], path[:, 1], "-", color=PATH_COLOR, lw=1.5, zorder=4, gid="trajectory")
        ax.plot(
            path[:1, 0], path[:1, 1], "o", color=PATH_COLOR, ms=5, zorder=4, gid="trajectory_start"
        )
    if goal is not None:
        g = np.asarray(goal, dtype=float).reshape(-1)
        if g.shape not in ((2,), (3,)) or not np.isfinite(g).all():
            raise ValueError(f"goal must be 2 or 3 finite numbers (x, y[, heading]), got {goal!r}")
        ax.plot(g[0], g[1], "*", color=GOAL_COLOR, ms=16, mec="k", zorder=5, gid="goal")
        if len(g) == 3:
            ax.annotate(
                "",
                xy=(g[0] + 0.45 * np.cos(g[2]), g[1] + 0.45 * np.sin(g[2])),
                xytext=(g[0], g[1]),
                arrowprops=dict(arrowstyle="->", color=GOAL_COLOR, lw=2),
                zorder=5,
            )
    if pose is not None:
        x, y, heading = check_pose(pose)
        ax.add_patch(
            Circle(
                (x, y), AGENT_RADIUS, facecolor=AGENT_COLOR, edgecolor="k", zorder=6, gid="agent"
            )
        )
        ax.plot(
            [x, x + 0.35 * np.cos(heading)],
            [y, y + 0.35 * np.sin(heading)],
            "-",
            color="k",
            lw=2,
            zorder=7,
            gid="heading",
        )
    margin = 0.03 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - margin, xmax + margin)
    ax.set_ylim(ymin - margin, ymax + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is None:
        title = getattr(layout, "room_id", None)
    if title:
        ax.set_title(str(title))
    return ax


def coverage_grid(layout, poses, cell: float = 0.25):
    """Count visited positions on a regular grid over the room.

    Parameters
    ----------
    layout : Layout-like
        ``bounds`` (xmin, ymin, xmax, ymax) in metres.
    poses : array-like, shape (..., 2) or (..., 3)
        Positions (or poses) of any leading shape, e.g. exploration ``poses`` (E, 50, 3).
    cell : float
        Grid cell side in metres (> 0).

    Returns
    -------
    counts : numpy.ndarray
        int64 (H, W): visits per cell, row 0 at the bottom (y = ymin), column 0 at x = xmin.
    extent : tuple of 4 floats
        ``(xmin, xmax, ymin, ymax)`` of the grid, for ``imshow(..., origin='lower', extent=extent)``.

    Lesson 4 §6.
    """
    xmin, ymin, xmax, ymax = check_bounds(getattr(layout, "bounds", None))
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive number of metres, got {cell!r}")
    p = np.asarray(poses, dtype=float)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise ValueError(
            f"poses must have a last axis of 2 (x, y) or 3 (x, y, heading), got shape {p.shape}"
        )
    xy = p.reshape(-1, p.shape[-1])[:, :2]
    if not np.isfinite(xy).all():
        raise ValueError("poses must be finite")
    w = max(1, int(np.ceil((xmax - xmin) / cell)))
    h = max(1, int(np.ceil((ymax - ymin) / cell)))
    col = np.clip(((xy[:, 0] - xmin) / cell).astype(np.int64), 0, w - 1)
    row = np.clip(((xy[:, 1] - ymin) / cell).astype(np.int64), 0, h - 1)
    counts = np.bincount(row * w + col, minlength=h * w).reshape(h, w)
    return counts, (xmin, xmin + w * cell, ymin, ymin + h * cell)


def coverage_fraction(layout, poses, cell: float = 0.25) -> float:
    """Fraction of the free grid cells (centre free for the agent, via ``layout.is_free`` when present)
    that ``poses`` visit at least once; in [0, 1]. Lesson 4 §6."""
    counts, (x0, _, y0, _) = coverage_grid(layout, poses, cell)
    h, w = counts.shape
    centres = np.stack(
        np.meshgrid(x0 + (np.arange(w) + 0.5) * cell, y0 + (np.arange(h) + 0.5) * cell), -1
    )
    free = layout.is_free(centres) if hasattr(layout, "is_free") else np.ones((h, w), dtype=bool)
    visited = (counts > 0) & free
    return float(visited.sum() / max(1, free.sum()))


def plot_coverage(layout, poses, ax=None, cell: float = 0.25, title=None):
    """Heat map of where exploration went (log-scaled visit counts) with the room's walls on top.

    Parameters
    ----------
    layout : Layout-like
    poses : array-like, shape (..., 2) or (..., 3)
        e.g. ``load_exploration('2k')['train']['poses']`` (E, 50, 3).
    ax : matplotlib.axes.Axes or None
    cell : float
        Grid cell side in metres.
    title : str or None
        None: the room id and the fraction of free cells visited.

    Returns
    -------
    matplotlib.axes.Axes
        The image has gid 'coverage'.

    Lesson 4 §6.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    counts, extent = coverage_grid(layout, poses, cell)
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    shown = np.ma.masked_equal(counts, 0)
    image = ax.imshow(
        shown,
        origin="lower",
        extent=extent,
        cmap="viridis",
        zorder=0,
        gid="coverage",
        norm=LogNorm(vmin=1, vmax=max(2, counts.max())),
        interpolation="nearest",
    )
    ax.figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="visits per cell")
    if title is None:
        room = getattr(layout, "room_id", "room")
        title = f"{room}: {coverage_fraction(layout, poses, cell):.0%} of free cells visited"
    plot_topdown(layout, ax=ax, title=title)
    return ax
