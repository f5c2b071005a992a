"""The agent's body in the room world: pymunk static walls and obstacles, a circular agent, blocked moves.

Walls are static ``pymunk.Segment`` shapes and obstacles static convex ``pymunk.Poly`` shapes; the agent is
a kinematic body with a ``pymunk.Circle`` of radius :data:`ptzlab.world.rooms.AGENT_RADIUS`. A forward move
is a swept-circle query (``Space.segment_query_first`` with the agent's radius) along the move: if it hits,
the agent stops just short of the contact point and the move is reported as a collision, so the agent can
never pass through a wall. Turns never collide (the body is a circle).

Actions (the paper's order, defined in :mod:`ptzlab.world.actions`): 0 stop, 1 forward
:data:`~ptzlab.world.actions.FORWARD_METRES`, 2 turn_left :data:`~ptzlab.world.actions.TURN_RADIANS`
(counter-clockwise), 3 turn_right.
"""

from __future__ import annotations

import atexit
import gc
import math
import weakref

import numpy as np
import pymunk

from ptzlab.world.actions import (
    FORWARD,
    FORWARD_METRES,
    STOP,
    TURN_LEFT,
    TURN_RADIANS,
    TURN_RIGHT,
    validate_action,
)
from ptzlab.world.rooms import AGENT_RADIUS, Layout

CONTACT_GAP = 1e-3
"""How far short of a contact a blocked move stops, in metres."""

_LIVE: weakref.WeakSet[Physics] = weakref.WeakSet()
_SHARED: dict[str, tuple[Layout, Physics]] = {}
"""The process's one cache of physics per room (:func:`physics_of`), emptied at exit."""


@atexit.register
def _release_spaces() -> None:
    """Free every pymunk space before interpreter teardown.

    pymunk frees a Space through an ffi.gc callback; if that runs during module teardown it prints
    "Exception ignored ... spacefree" (pymunk issue #270). Releasing them at exit avoids the noise.
    """
    _SHARED.clear()
    for physics in list(_LIVE):
        physics.close()
    gc.collect()


_WORLD = pymunk.ShapeFilter(categories=0b01, mask=0b10)
_AGENT_CATEGORY = pymunk.ShapeFilter(categories=0b10, mask=0b01)


def wrap_angle(angle):
    """Angle(s) wrapped to [-pi, pi). Lesson 4 §3."""
    return (np.asarray(angle, np.float64) + np.pi) % (2 * np.pi) - np.pi


def physics_of(layout: Layout) -> Physics:
    """The :class:`Physics` of ``layout``, built once per layout and shared by every user in the process.

    Sharing is safe: a move only queries the static walls and obstacles.

    Lesson 4 §3.
    """
    cached = _SHARED.get(layout.room_id)
    if cached is None or cached[0] is not layout:
        cached = _SHARED[layout.room_id] = (layout, Physics(layout))
    return cached[1]


class Physics:
    """pymunk space of one layout; moves poses and validates them.

    Parameters
    ----------
    layout : Layout
    radius : float, the agent's radius in metres

    Lesson 4 §6.
    """

    def __init__(self, layout: Layout, radius: float = AGENT_RADIUS):
        if not isinstance(layout, Layout):
            raise ValueError(f"layout must be a Layout, got {type(layout).__name__}")
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius}")
        self.layout = layout
        self.radius = float(radius)
        self.space = pymunk.Space()
        static = self.space.static_body
        shapes = []
        for x0, y0, x1, y1 in layout.walls[layout.segment_kind == "wall"]:
            shapes.append(pymunk.Segment(static, (x0, y0), (x1, y1), 0.0))
        for poly in layout.obstacles:
            shapes.append(pymunk.Poly(static, [tuple(v) for v in poly]))
        for shape in shapes:
            shape.filter = _WORLD
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.agent = pymunk.Circle(self.body, self.radius)
        self.agent.filter = _AGENT_CATEGORY
        self.space.add(*shapes, self.body, self.agent)
        _LIVE.add(self)

    def close(self) -> None:
        """Release the pymunk space (the object is unusable afterwards); called for every instance at exit."""
        self.__dict__.pop("space", None)
        self.__dict__.pop("body", None)
        self.__dict__.pop("agent", None)

    def is_free(self, xy) -> bool:
        """True when the agent's disc at ``xy`` (2,) touches no wall and lies in no obstacle."""
        xy = np.asarray(xy, np.float64)
        if not bool(self.layout.is_free(xy[None, :2], self.radius)[0]):
            return False
        return self.space.point_query_nearest(tuple(xy[:2]), self.radius, _AGENT_CATEGORY) is None

    def check_pose(self, pose) -> np.ndarray:
        """A new float64 (3,) copy of the pose with heading wrapped, or ValueError when it is malformed or not free."""
        arr = np.array(pose, np.float64)  # a copy: the caller's array is never changed
        if arr.shape != (3,) or not np.isfinite(arr).all():
            raise ValueError(f"pose must be 3 finite numbers (x, y, heading), got {pose!r}")
        if not self.is_free(arr[:2]):
            raise ValueError(
                f"pose {tuple(np.round(arr, 3))} puts the agent (radius {self.radius} m) inside or "
                f"against a wall or obstacle of room {self.layout.room_id!r}"
            )
        arr[2] = wrap_angle(arr[2])
        return arr

    def move(self, pose, action) -> tuple[np.ndarray, bool]:
        """Apply one action.

        Parameters
        ----------
        pose : array (3,) float, a free pose (x, y, heading); a pose inside a wall raises ValueError
        action : int in {0, 1, 2, 3}

        Returns
        -------
        new_pose : numpy.ndarray
            float64 (3,), heading wrapped to [-pi, pi).
        collided : bool
            True when a forward move was blocked (the agent stopped at the contact).
        """
        action = validate_action(action)
        arr = np.asarray(pose, np.float64)
        if arr.shape != (3,) or not np.isfinite(arr).all():
            raise ValueError(f"pose must be 3 finite numbers (x, y, heading), got {pose!r}")
        if not self.layout.is_free(arr[None, :2], self.radius)[0]:
            raise ValueError(
                f"pose {tuple(np.round(arr, 3))} puts the agent inside or against a wall or obstacle "
                f"of room {self.layout.room_id!r}"
            )
        return self._move(arr, action)

    def _move(self, pose: np.ndarray, action: int) -> tuple[np.ndarray, bool]:
        x, y, heading = (float(v) for v in pose)
        if action == TURN_LEFT:
            return np.array([x, y, float(wrap_angle(heading + TURN_RADIANS))]), False
        if action == TURN_RIGHT:
            return np.array([x, y, float(wrap_angle(heading - TURN_RADIANS))]), False
        if action == STOP:
            return np.array([x, y, heading]), False
        dx, dy = math.cos(heading), math.sin(heading)
        end = (x + FORWARD_METRES * dx, y + FORWARD_METRES * dy)
        hit = self.space.segment_query_first((x, y), end, self.radius, _AGENT_CATEGORY)
        travel = FORWARD_METRES
        collided = hit is not None
        if collided:
            travel = max(hit.alpha * FORWARD_METRES - CONTACT_GAP, 0.0)
        new = np.array([x + travel * dx, y + travel * dy, heading])
        if travel > 0 and not self.layout.is_free(new[None, :2], self.radius)[0]:
            # numerical safety net: shrink the move until the disc is free (never pass through a wall)
            collided = True
            lo, hi = 0.0, travel
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                ok = self.layout.is_free(np.array([[x + mid * dx, y + mid * dy]]), self.radius)[0]
                lo, hi = (mid, hi) if ok else (lo, mid)
            new = np.array([x + lo * dx, y + lo * dy, heading])
        self.body.position = (float(new[0]), float(new[1]))
        self.body.angle = float(new[2])
        return new, collided

    def move_batch(self, poses, actions) -> tuple[np.ndarray, np.ndarray]:
        """Apply one action per pose: float (N, 3) poses and int (N,) actions -> (new poses (N, 3), collided (N,))."""
        poses = np.asarray(poses, np.float64)
        actions = np.asarray(actions)
        if poses.ndim != 2 or poses.shape[1] != 3 or actions.shape != (len(poses),):
            raise ValueError(
                f"need poses (N, 3) and actions (N,), got {poses.shape} and {actions.shape}"
            )
        if actions.size and (
            not np.issubdtype(actions.dtype, np.integer) or actions.min() < 0 or actions.max() > 3
        ):
            raise ValueError(f"actions must be integers in Discrete(4), got {np.unique(actions)}")
        if len(poses) and not (
            np.isfinite(poses).all() and self.layout.is_free(poses[:, :2], self.radius).all()
        ):
            bad = np.flatnonzero(
                ~(
                    np.isfinite(poses).all(1)
                    & self.layout.is_free(np.nan_to_num(poses[:, :2]), self.radius)
                )
            )
            raise ValueError(
                f"poses {bad.tolist()} are not finite free poses (inside or against a wall or obstacle "
                f"of room {self.layout.room_id!r})"
            )
        new = poses.copy()
        collided = np.zeros(len(poses), bool)
        turn = np.where(
            actions == TURN_LEFT, TURN_RADIANS, np.where(actions == TURN_RIGHT, -TURN_RADIANS, 0.0)
        )
        new[:, 2] = wrap_angle(poses[:, 2] + turn)
        for i in np.flatnonzero(actions == FORWARD):
            new[i], collided[i] = self._move(poses[i], FORWARD)
        return new, collided
