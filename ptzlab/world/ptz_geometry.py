"""What a perfect PTZ encoder would answer in the world: the geometric (p, t, z) of two poses.

The navigation test asks a policy to reach a goal pose 1.5 m ahead of the start (``ptzlab.navigation.episodes``).
A PTZ policy sees that goal only through its encoder's ``(p, t, z)``. This module gives the *geometric*
answer for two poses in a room, so that one can ask how well a PTZ policy could do with a flawless
encoder, and how much the protocol's zoom range (in-view goals ``z >= 0.5``) leaves out.

Geometry (first-person views, horizontal FOV 90 degrees, camera at a fixed height, no pitch)
--------------------------------------------------------------------------------------------
The goal view's centre ray hits a wall at the point ``P`` (depth ``d_g``). Seen from the current pose,
``P`` has bearing ``b`` (radians, CCW = to the left) and perpendicular depth ``D``; then

* ``p = 0.5 - tan(b) / 2``  (the image column of ``P``: a point to the left has a small ``p``),
* ``t = 0.5``               (``P`` is at camera height),
* ``z = min(d_g / D, 1)``   (the goal view's footprint on that wall over the current view's; exact for a
  wall facing both cameras),

and the pair *overlaps* when ``|b| < 45`` degrees (``P``'s column is inside the current view), ``P`` is in
front (``D > 0``), nothing nearer hides it, and ``z >= min_zoom``. Otherwise the answer is the protocol's
"no overlap", ``(0, 0, 0)``.

The rules and policies that act on these answers (``PTZRule``, ``OraclePTZPolicy``,
``EncoderRulePolicy``) live in :mod:`ptzlab.navigation.rules`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ptzlab.world.physics import wrap_angle
from ptzlab.world.render import FOV_DEGREES, cast_rays, validate_poses
from ptzlab.world.rooms import get_layout

HALF_FOV = math.radians(FOV_DEGREES / 2)


def goal_wall_points(layout, goals) -> np.ndarray:
    """Where each goal view's centre ray meets a wall: float64 (N, 2) metres, for goal poses (N, 3).

    Lesson 3 §4.
    """
    goals = validate_poses(goals)
    depth = cast_rays(layout, goals, 1)[0][:, 0]
    return goals[:, :2] + depth[:, None] * np.c_[np.cos(goals[:, 2]), np.sin(goals[:, 2])]


def true_ptz(layout, poses, goals, min_zoom: float = 0.0, wall_points=None) -> np.ndarray:
    """The geometric ``(p, t, z)`` of goal views in current views (module docstring).

    Parameters
    ----------
    layout : ``ptzlab.world.rooms.Layout`` of the room.
    poses : float (N, 3) current poses (x, y, heading) in metres / radians.
    goals : float (N, 3) goal poses.
    min_zoom : float in [0, 1]; a goal seen smaller than this counts as "no overlap" (0.5 = what an encoder
        trained by the protocol can report; 0 = any size).
    wall_points : float (N, 2), optional: ``goal_wall_points(layout, goals)``, precomputed.

    Returns
    -------
    float64 (N, 3) in [0, 1]: ``(p, t, z)``, or ``(0, 0, 0)`` for no overlap.

    Lesson 3 §4.
    """
    if not 0.0 <= float(min_zoom) <= 1.0:
        raise ValueError(f"min_zoom must lie in [0, 1], got {min_zoom!r}")
    poses, goals = validate_poses(poses), validate_poses(goals)
    if goals.shape != poses.shape:
        raise ValueError(f"poses {poses.shape} and goals {goals.shape} must have the same shape")
    wall_points = (
        goal_wall_points(layout, goals)
        if wall_points is None
        else np.asarray(wall_points, np.float64)
    )
    if wall_points.shape != (len(poses), 2):
        raise ValueError(f"wall_points must be ({len(poses)}, 2), got {wall_points.shape}")
    goal_depth = np.hypot(*(wall_points - goals[:, :2]).T)
    v = wall_points - poses[:, :2]
    dist = np.hypot(v[:, 0], v[:, 1])
    direction = np.arctan2(v[:, 1], v[:, 0])
    bearing = wrap_angle(direction - poses[:, 2])
    depth = dist * np.cos(bearing)  # perpendicular depth in the current camera
    hit = cast_rays(layout, np.c_[poses[:, :2], direction], 1)[0][
        :, 0
    ]  # float32 ray casting inside
    seen = hit >= dist - (0.02 + 1e-3 * dist)  # nothing nearer than the wall point
    z = np.clip(goal_depth / np.maximum(depth, 1e-9), 0.0, 1.0)
    p = 0.5 - np.tan(np.clip(bearing, -HALF_FOV, HALF_FOV)) / 2
    overlap = (np.abs(bearing) < HALF_FOV) & (depth > 0) & seen & (z >= min_zoom)
    out = np.stack([p, np.full_like(p, 0.5), z], axis=1)
    out[~overlap] = 0.0
    return out


def episodes_ptz(episodes, poses, min_zoom: float = 0.0) -> np.ndarray:
    """A perfect encoder's answers for each episode's goal view seen from ``poses``.

    Parameters
    ----------
    episodes : list of ``ptzlab.navigation.episodes.Episode`` (their rooms and goals).
    poses : float (N, 3), one current pose per episode.
    min_zoom : see :func:`true_ptz`.

    Returns
    -------
    float64 (N, 3): :func:`true_ptz` of each episode in its own room.

    Lesson 3 §4.
    """
    rooms = np.array([e.room for e in episodes])
    goals = np.array([e.goal for e in episodes], dtype=np.float64).reshape(-1, 3)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(episodes), 3))
    for room in dict.fromkeys(rooms.tolist()):
        idx = rooms == room
        out[idx] = true_ptz(get_layout(room), poses[idx], goals[idx], min_zoom)
    return out


def start_facing_poses(episodes) -> np.ndarray:
    """float64 (N, 3): each episode's start position, facing the goal's heading. Lesson 3 §4."""
    return np.array(
        [[e.start[0], e.start[1], e.goal[2]] for e in episodes], dtype=np.float64
    ).reshape(-1, 3)


def start_facing_zoom(episodes) -> np.ndarray:
    """The zoom a perfect encoder reports for each episode's goal view from its start position facing the
    goal heading (the view the navigation test's start would have after turning to it).

    Returns
    -------
    numpy.ndarray
        float64 (N,) in [0, 1] (``true_ptz``'s ``z`` with ``min_zoom`` 0; 0 where the goal's wall point is
        not in view). The navigation test's task rule makes it at least 0.5 for every episode.

    Lesson 5 §7.
    """
    return episodes_ptz(episodes, start_facing_poses(episodes))[:, 2]


def goal_in_view_at_start(episodes, min_zoom: float = 0.5) -> np.ndarray:
    """bool (N,): whether each episode's goal is in view from its start pose (zoom > 0 at ``min_zoom``). The
    start heading is uniform, so most goals are not: a policy must search, then approach.

    Lesson 5 §7.
    """
    starts = np.array([e.start for e in episodes], dtype=np.float64).reshape(-1, 3)
    return episodes_ptz(episodes, starts, min_zoom)[:, 2] > 0


def exploration_ptz(split: dict, max_offset: int = 1, min_zoom: float = 0.0) -> torch.Tensor:
    """A perfect encoder's answers for exploration data, shaped like ``ptzlab.navigation.training.precompute_ptz_features``.

    Parameters
    ----------
    split : one split of ``ptzlab.world.explore.load_exploration`` (needs ``poses`` float (E, T, 3) and
        ``rooms``, E room ids).
    max_offset : goals ``t + 1 .. t + max_offset``.
    min_zoom : see ``true_ptz``.

    Returns
    -------
    float32 tensor (E, T, max_offset, 3): ``true_ptz`` of (pose t, pose t + d); zeros where t + d >= T.

    Lesson 5 §7.
    """
    if max_offset < 1:
        raise ValueError(f"max_offset must be >= 1, got {max_offset}")
    poses = np.asarray(split["poses"], dtype=np.float64)
    if poses.ndim != 3 or poses.shape[2] != 3 or len(split["rooms"]) != poses.shape[0]:
        raise ValueError(
            f"split needs poses (E, T, 3) and E rooms, got {poses.shape} and {len(split['rooms'])}"
        )
    e, t = poses.shape[:2]
    out = np.zeros((e, t, max_offset, 3), np.float32)
    for i, room in enumerate(split["rooms"]):
        layout = get_layout(room)
        for d in range(1, min(max_offset, t - 1) + 1):
            out[i, :-d, d - 1] = true_ptz(layout, poses[i, :-d], poses[i, d:], min_zoom)
    return torch.from_numpy(out)
