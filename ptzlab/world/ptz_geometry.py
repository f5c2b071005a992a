"""What a perfect PTZ encoder would answer in the world, and the three-rule controller that uses it.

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

``PTZRule`` turns any ``(p, t, z)`` into an action: no overlap -> turn left (search); goal left / right of
the centre band -> turn towards it; else forward. ``OraclePTZPolicy`` drives it (or a trained policy's
LSTM head) with the geometric answer, ``EncoderRulePolicy`` with a real encoder's.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ptzlab.navigation.policy import ACTION_SELECTIONS, NO_ACTION, sample_actions, views_to_input
from ptzlab.ptz.metrics import tolerance_px
from ptzlab.world.physics import FORWARD, TURN_LEFT, TURN_RIGHT, wrap_angle
from ptzlab.world.render import FOV_DEGREES, cast_rays, validate_poses
from ptzlab.world.rooms import get_layout

HALF_FOV = math.radians(FOV_DEGREES / 2)


def goal_wall_points(layout, goals) -> np.ndarray:
    """Where each goal view's centre ray meets a wall: float64 (N, 2) metres, for goal poses (N, 3)."""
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
    """float64 (N, 3): each episode's start position, facing the goal's heading."""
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
    """
    return episodes_ptz(episodes, start_facing_poses(episodes))[:, 2]


def goal_in_view_at_start(episodes, min_zoom: float = 0.5) -> np.ndarray:
    """bool (N,): whether each episode's goal is in view from its start pose (zoom > 0 at ``min_zoom``). The
    start heading is uniform, so most goals are not: a policy must search, then approach."""
    starts = np.array([e.start for e in episodes], dtype=np.float64).reshape(-1, 3)
    return episodes_ptz(episodes, starts, min_zoom)[:, 2] > 0


def exploration_ptz(split: dict, max_offset: int = 1, min_zoom: float = 0.0) -> torch.Tensor:
    """A perfect encoder's answers for exploration data, shaped like ``ptzlab.navigation.policy.precompute_ptz_features``.

    Parameters
    ----------
    split : one split of ``ptzlab.world.explore.load_exploration`` (needs ``poses`` float (E, T, 3) and
        ``rooms``, E room ids).
    max_offset : goals ``t + 1 .. t + max_offset``.
    min_zoom : see ``true_ptz``.

    Returns
    -------
    float32 tensor (E, T, max_offset, 3): ``true_ptz`` of (pose t, pose t + d); zeros where t + d >= T.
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


class PTZRule:
    """Three rules on ``(p, t, z)``: no overlap -> turn left (or, with probability ``search_forward``,
    walk forward); ``p`` outside ``0.5 +/- band`` -> turn towards the goal; else forward.

    Parameters
    ----------
    band : half-width of the "ahead" band in ``p`` (0.09: half the shift of one 20 degree turn,
        ``tan(20 deg) / 2 = 0.18``).
    no_overlap_px : a predicted centre within this many pixels of (0, 0) (Euclidean, the circle included)
        is "no overlap"; default the
        metric's tolerance, ``ptzlab.ptz.metrics.tolerance_px(crop_size)`` (5 px at crop size 64).
    search_forward : probability in [0, 1] of a forward step instead of a left turn when the goal is not
        in view (a feed-forward policy cannot tell a goal too far to see from one behind it; 0 = always
        turn). Drawn from a NumPy generator seeded with ``seed``.
    """

    def __init__(
        self,
        band: float = 0.09,
        no_overlap_px: float | None = None,
        crop_size: int = 64,
        search_forward: float = 0.0,
        seed: int = 0,
    ):
        if not 0.0 <= search_forward <= 1.0:
            raise ValueError(f"search_forward must lie in [0, 1], got {search_forward!r}")
        self.search_forward, self._rng = float(search_forward), np.random.default_rng(seed)
        if no_overlap_px is None:
            no_overlap_px = tolerance_px(crop_size)
        if crop_size < 1 or no_overlap_px < 0:
            raise ValueError(
                f"crop_size must be >= 1 and no_overlap_px >= 0, got {crop_size}, {no_overlap_px}"
            )
        if not 0.0 < band < 0.5:
            raise ValueError(f"band must lie in (0, 0.5), got {band!r}")
        self.band, self.tol = float(band), float(no_overlap_px) / float(crop_size)

    def actions(self, ptz) -> np.ndarray:
        """float (N, 3) (p, t, z) -> int64 (N,) actions in {1 forward, 2 turn_left, 3 turn_right}."""
        ptz = np.asarray(ptz, dtype=np.float64)
        if ptz.ndim != 2 or ptz.shape[1] != 3:
            raise ValueError(f"ptz must be (N, 3), got {ptz.shape}")
        p, t, _ = ptz.T
        none = (
            np.hypot(p, t) <= self.tol
        )  # within the tolerance, the circle included, as ptzlab.ptz.metrics
        steer = np.where(
            p < 0.5 - self.band, TURN_LEFT, np.where(p > 0.5 + self.band, TURN_RIGHT, FORWARD)
        )
        search = TURN_LEFT
        if self.search_forward > 0:
            search = np.where(self._rng.random(len(p)) < self.search_forward, FORWARD, TURN_LEFT)
        return np.where(none, search, steer).astype(np.int64)


class OraclePTZPolicy:
    """The geometric ``(p, t, z)`` (``true_ptz``) fed to ``PTZRule``, or to a trained PTZ policy's LSTM head.

    Parameters
    ----------
    episodes : the ``ptzlab.navigation.episodes.Episode`` list it will be evaluated on (their rooms and goals).
    min_zoom : see ``true_ptz``.
    head : a ``ptzlab.navigation.policy.PTZPolicy`` (its encoder unused), or None for ``PTZRule``; it is fed no
        previous action.
    rule : the ``PTZRule`` used without a head (default ``PTZRule()``).
    seed : int >= 0
        The torch generator's seed for 'sample', set again at every ``reset``.
    action_selection : {'sample', 'argmax'}
        How a head's action is picked from its logits: a seeded draw from the softmax (the default) or the
        greedy action; ``ptzlab.paper.fig4.losses.PerfectAnswerPolicy`` passes the head's own.
    """

    uses_true_pose = True

    def __init__(
        self,
        episodes,
        min_zoom: float = 0.0,
        head=None,
        rule: PTZRule | None = None,
        seed: int = 0,
        action_selection: str = "sample",
    ):
        if action_selection not in ACTION_SELECTIONS:
            raise ValueError(
                f"action selection must be one of {ACTION_SELECTIONS}, got {action_selection!r}"
            )
        self.action_selection = action_selection
        self.rooms = np.array([e.room for e in episodes])
        self.goals = np.array([e.goal for e in episodes], dtype=np.float64)
        self.layouts = {room: get_layout(room) for room in dict.fromkeys(self.rooms.tolist())}
        self.wall = np.zeros((len(episodes), 2))
        for room, layout in self.layouts.items():
            idx = self.rooms == room
            self.wall[idx] = goal_wall_points(layout, self.goals[idx])
        self.min_zoom, self.head, self.rule, self.seed = (
            float(min_zoom),
            head,
            rule or PTZRule(),
            seed,
        )

    def reset(self, batch: int) -> None:
        if batch != len(self.rooms):
            raise ValueError(f"built for {len(self.rooms)} episodes, evaluated on {batch}")
        self._generator = torch.Generator().manual_seed(self.seed)

    def ptz(self, poses) -> np.ndarray:
        """float64 (N, 3) geometric answers for the episodes' current ``poses`` (N, 3)."""
        out = np.zeros((len(poses), 3))
        for room, layout in self.layouts.items():
            idx = self.rooms == room
            out[idx] = true_ptz(layout, poses[idx], self.goals[idx], self.min_zoom, self.wall[idx])
        return out

    def act_from_pose(self, poses, goals) -> np.ndarray:
        y = self.ptz(np.asarray(poses, dtype=np.float64))
        if self.head is None:
            return self.rule.actions(y)
        device = next(self.head.parameters()).device
        with torch.no_grad():
            x = torch.as_tensor(y, dtype=torch.float32, device=device)[:, None]
            logits, _ = self.head.core(
                x, torch.full((len(y), 1), NO_ACTION, dtype=torch.int64, device=device)
            )
        if self.action_selection == "sample":
            return sample_actions(logits[:, 0], self._generator)
        return logits[:, 0].argmax(-1).cpu().numpy().astype(np.int64)


class EncoderRulePolicy:
    """``PTZRule`` on a real PTZ encoder's answers for (current view, goal view): the learnt policy's
    head replaced by the three rules. Same interface as the learnt policies (``reset``, ``act``)."""

    def __init__(self, encoder, rule: PTZRule | None = None):
        self.encoder, self.crop_size = encoder.eval(), int(encoder.crop_size)
        self.rule = rule or PTZRule(crop_size=self.crop_size)

    def reset(self, batch: int) -> None:
        pass

    @torch.no_grad()
    def act(self, obs, goal, prev_action) -> np.ndarray:
        x = torch.cat(
            [views_to_input(obs, self.crop_size), views_to_input(goal, self.crop_size)], 1
        )
        return self.rule.actions(self.encoder(x).double().numpy())
