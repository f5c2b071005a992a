"""Validation shared by the world's plots and 3D views: layouts, bounds and poses (clear ValueErrors).

Every function takes plain array-likes (a :class:`ptzlab.world.rooms.Layout` or any object with the same
attributes) and returns clean float64 NumPy data, or raises ``ValueError`` naming the bad value and the rule.
"""

from __future__ import annotations

import numpy as np

from ptzlab.world.render import validate_poses


def obstacle_mask(layout, count: int) -> np.ndarray:
    """bool (count,): which segments are obstacles, from ``layout.segment_kind`` (all False without it).

    ``segment_kind`` may hold strings (anything but ``'wall'`` is an obstacle) or integers (non-zero is an
    obstacle).

    Lesson 4 §4.
    """
    kind = getattr(layout, "segment_kind", None)
    if kind is None:
        return np.zeros(count, dtype=bool)
    kind = np.asarray(kind)
    if kind.shape != (count,):
        raise ValueError(
            f"layout.segment_kind must have shape ({count},) to match walls, got {kind.shape}"
        )
    if kind.dtype.kind in "USO":
        return np.array([str(k) != "wall" for k in kind], dtype=bool)
    return kind.astype(np.int64) != 0


def check_walls(walls) -> np.ndarray:
    """float64 (M, 4) finite segments of positive length, M >= 1. Lesson 4 §4."""
    if walls is None:
        raise ValueError("layout.walls is missing: expected an (M, 4) array of segments in metres")
    walls = np.asarray(walls, dtype=float)
    if walls.ndim != 2 or walls.shape[1] != 4 or len(walls) == 0:
        raise ValueError(
            f"walls must have shape (M, 4) with M >= 1 (x0, y0, x1, y1), got {walls.shape}"
        )
    if not np.all(np.isfinite(walls)):
        raise ValueError("walls must be finite numbers of metres")
    length = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
    if np.any(length <= 0):
        raise ValueError(
            f"wall segments must have positive length; segment {int(np.argmin(length))} has none"
        )
    return walls


def check_bounds(bounds):
    """``(xmin, ymin, xmax, ymax)`` floats with xmax > xmin and ymax > ymin. Lesson 4 §1."""
    if bounds is None:
        raise ValueError("layout.bounds is missing: expected (xmin, ymin, xmax, ymax) in metres")
    b = np.asarray(bounds, dtype=float).reshape(-1)
    if b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
        raise ValueError(
            f"bounds must be finite (xmin, ymin, xmax, ymax) with xmax > xmin and ymax > ymin, "
            f"got {bounds!r}"
        )
    return tuple(float(v) for v in b)


def check_pose(pose):
    """``(x, y, heading)`` as three finite floats. Lesson 4 §1."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"a pose must be 3 finite numbers (x, y, heading), got {pose!r}")
    return float(p[0]), float(p[1]), float(p[2])


def check_poses(poses) -> np.ndarray:
    """float64 (T, 3) finite poses, T >= 1: the world's :func:`ptzlab.world.render.validate_poses`,
    plus at least one pose. Lesson 4 §4."""
    p = validate_poses(poses)
    if len(p) == 0:
        raise ValueError(
            f"poses must be a finite (T, 3) array of (x, y, heading) with T >= 1, "
            f"got shape {p.shape}"
        )
    return p
