"""Motion pairs: (current view, goal view) rendered at two poses that differ as the agent's moves do.

The current pose is a random free pose of a room. The goal pose lies ``k`` forward steps ahead along the
current heading (``k`` in 0..:data:`MAX_STEPS`, 0.3 m each, the straight path free) and is turned by ``j``
steps of 20 degrees (``j`` in -:data:`MAX_TURNS`..:data:`MAX_TURNS`). Out-of-view pairs put the goal near
the current position facing away (turned 120-240 degrees). Labels are the geometry's answer,
``ptzlab.world.ptz_geometry.true_ptz`` with the protocol's ``min_zoom`` 0.5:

* **overlap**: the goal view's centre is in view at zoom >= 0.5: its ``(p, t, z)``;
* **no overlap**: *certainly* out of view - none of the goal view's column rays (:data:`PROBE_COLUMNS` of
  them, edges included) meets a wall point the current view sees: ``(0, 0, 0)``;
* everything else (the centre out of view but some content shared, or in view at zoom below 0.5) is
  neither and is drawn again, as the crop protocol never shows such pairs.

No action and no exploration data is used: poses are drawn, views rendered, labels computed.
:func:`render_motion_pairs` renders pairs over a list of layouts; :class:`MotionPairs` holds them and
:class:`MotionPairSampler` feeds them to ``ptzlab.training.train`` like crop pairs (6 channels in [-1, 1]).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from ptzlab.ptz.crops import pairs_to_input
from ptzlab.world.physics import FORWARD_METRES, TURN_RADIANS, wrap_angle
from ptzlab.world.ptz_geometry import true_ptz
from ptzlab.world.render import render_views

MAX_STEPS = 6
"""Most forward steps from the current pose to the goal pose."""
MAX_TURNS = 3
"""Most 20-degree turns either way between the current and the goal heading."""
PROTOCOL_MIN_ZOOM = 0.5
PROBE_COLUMNS = 9
"""Column rays of the goal view probed for "certainly out of view" (evenly across its 90 degrees)."""


@dataclasses.dataclass
class MotionPairs:
    """Rendered pairs with their labels. Lesson 3 §4.

    Attributes
    ----------
    current, goal : uint8 (N, C, C, 3)
        The views.
    ptz : float32 (N, 3)
        Labels in [0, 1]; (0, 0, 0) for no overlap.
    steps, turns : int8 (N,)
        Forward steps and signed turns of each pair (-1 and 0 for out-of-view pairs).
    """

    current: np.ndarray
    goal: np.ndarray
    ptz: np.ndarray
    steps: np.ndarray
    turns: np.ndarray

    def __post_init__(self):
        n = len(self.current)
        c = self.current.shape[1] if self.current.ndim == 4 else -1
        for name, arr, shape, dtype in (
            ("current", self.current, (n, c, c, 3), np.uint8),
            ("goal", self.goal, (n, c, c, 3), np.uint8),
            ("ptz", self.ptz, (n, 3), np.float32),
            ("steps", self.steps, (n,), np.int8),
            ("turns", self.turns, (n,), np.int8),
        ):
            if tuple(arr.shape) != shape or arr.dtype != dtype:
                raise ValueError(
                    f"motion pairs: {name} must be {np.dtype(dtype).name} {shape}, got "
                    f"{arr.dtype} {tuple(arr.shape)}"
                )
        if n < 1 or c < 8:
            raise ValueError(f"motion pairs need N >= 1 pairs of side >= 8, got {n} of side {c}")
        if not (np.isfinite(self.ptz).all() and self.ptz.min() >= 0 and self.ptz.max() <= 1):
            raise ValueError("motion pair labels must lie in [0, 1]")

    def __len__(self) -> int:
        return len(self.current)

    @property
    def crop_size(self) -> int:
        return int(self.current.shape[1])

    @property
    def overlap(self) -> np.ndarray:
        """bool (N,): the pairs labelled in view."""
        return self.ptz[:, 2] > 0

    def subset(self, index) -> MotionPairs:
        return MotionPairs(*(getattr(self, f.name)[index] for f in dataclasses.fields(self)))

    @staticmethod
    def concat(parts) -> MotionPairs:
        return MotionPairs(
            *(
                np.concatenate([getattr(p, f.name) for p in parts])
                for f in dataclasses.fields(MotionPairs)
            )
        )


def path_free(layout, start: np.ndarray, end: np.ndarray, samples: int = 8) -> np.ndarray:
    """bool (N,): every point of the straight segments start -> end (float (N, 2)) is free for the agent.
    Lesson 3 §4."""
    s = np.linspace(0.0, 1.0, samples)[None, :, None]
    points = start[:, None, :2] + s * (end[:, None, :2] - start[:, None, :2])
    return layout.is_free(points).all(1)


def certainly_out_of_view(layout, poses: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """bool (N,): no wall point that any of the goal view's :data:`PROBE_COLUMNS` column rays meets is seen
    from ``poses`` (``true_ptz`` at any zoom is (0, 0, 0) for each of those rays). Lesson 3 §4."""
    out = np.ones(len(poses), bool)
    for x in np.linspace(-1.0, 1.0, PROBE_COLUMNS):
        probe = goals.copy()
        probe[:, 2] = wrap_angle(goals[:, 2] - math.atan(x))  # column x looks atan(x) to the right
        out &= true_ptz(layout, poses, probe, min_zoom=0.0)[:, 2] <= 0
    return out


def _motion_candidates(layout, n: int, rng: np.random.Generator):
    """``n`` current poses and goal poses ahead by 0..MAX_STEPS steps, turned by -MAX_TURNS..MAX_TURNS."""
    poses = layout.sample_free_poses(n, rng)
    steps = rng.integers(0, MAX_STEPS + 1, n)
    turns = rng.integers(-MAX_TURNS, MAX_TURNS + 1, n)
    ahead = steps * FORWARD_METRES
    goals = np.c_[
        poses[:, 0] + ahead * np.cos(poses[:, 2]),
        poses[:, 1] + ahead * np.sin(poses[:, 2]),
        wrap_angle(poses[:, 2] + turns * TURN_RADIANS),
    ]
    keep = path_free(layout, poses, goals)
    return poses[keep], goals[keep], steps[keep], turns[keep]


def _away_candidates(layout, n: int, rng: np.random.Generator):
    """``n`` current poses and goal poses within MAX_STEPS steps of them, facing 120-240 degrees away."""
    poses = layout.sample_free_poses(n, rng)
    offset = rng.uniform(0.0, MAX_STEPS * FORWARD_METRES, n)
    direction = rng.uniform(-np.pi, np.pi, n)
    goals = np.c_[
        poses[:, 0] + offset * np.cos(direction),
        poses[:, 1] + offset * np.sin(direction),
        wrap_angle(poses[:, 2] + np.pi + rng.uniform(-np.pi / 3, np.pi / 3, n)),
    ]
    keep = layout.is_free(goals[:, :2])
    return poses[keep], goals[keep], np.full(keep.sum(), -1), np.zeros(keep.sum(), int)


def motion_poses(
    layout, n_motion: int, n_away: int, rng: np.random.Generator, max_rounds: int = 200
):
    """Pose pairs and labels of ``n_motion`` motion pairs (overlap or certainly out of view) and ``n_away``
    facing-away pairs (certainly out of view) in ``layout``. Lesson 3 §4.

    Returns
    -------
    poses, goals : float64 (n_motion + n_away, 3); ptz : float32 (n, 3); steps, turns : int8 (n,)
    """
    found = {"motion": [], "away": []}
    for kind, wanted, draw in (
        ("motion", n_motion, _motion_candidates),
        ("away", n_away, _away_candidates),
    ):
        have = 0
        for _ in range(max_rounds):
            if have >= wanted:
                break
            p, g, s, t = draw(layout, max(2 * (wanted - have), 16), rng)
            ptz = true_ptz(layout, p, g, PROTOCOL_MIN_ZOOM)
            ok = ptz[:, 2] > 0
            none = ~ok & certainly_out_of_view(layout, p, g)
            if kind == "away":
                ok = np.zeros_like(ok)
            keep = ok | none
            found[kind].append((p[keep], g[keep], ptz[keep], s[keep], t[keep]))
            have += int(keep.sum())
        if have < wanted:
            raise ValueError(
                f"layout {layout.room_id!r}: found only {have} of {wanted} {kind} pairs"
            )
    parts = [
        tuple(np.concatenate(col)[:w] for col in zip(*found[k]))
        for k, w in (("motion", n_motion), ("away", n_away))
        if w > 0
    ]
    poses, goals, ptz, steps, turns = (np.concatenate(col) for col in zip(*parts))
    return poses, goals, ptz.astype(np.float32), steps.astype(np.int8), turns.astype(np.int8)


def start_pairs(layout, n: int, rng: np.random.Generator, steps: int = 5, max_rounds: int = 200):
    """The navigation test's two start situations in ``layout``, ``n`` of each: the goal ``steps`` forward
    steps ahead on a free straight path, seen from the start facing the goal's heading ("start-facing",
    kept where it is in view at zoom >= 0.5) and from the same start facing the other way ("behind", kept
    where certainly out of view). Lesson 3 §4.

    Returns
    -------
    (facing, behind): each (poses, goals float64 (n, 3), ptz float32 (n, 3))
    """
    found = {"facing": [], "behind": []}
    for _ in range(max_rounds):
        if min(sum(len(f[0]) for f in found[k]) for k in found) >= n:
            break
        starts = layout.sample_free_poses(4 * n, rng)
        ahead = steps * FORWARD_METRES
        goals = np.c_[
            starts[:, 0] + ahead * np.cos(starts[:, 2]),
            starts[:, 1] + ahead * np.sin(starts[:, 2]),
            starts[:, 2],
        ]
        free = path_free(layout, starts, goals)
        starts, goals = starts[free], goals[free]
        ptz = true_ptz(layout, starts, goals, PROTOCOL_MIN_ZOOM).astype(np.float32)
        keep = ptz[:, 2] > 0
        found["facing"].append((starts[keep], goals[keep], ptz[keep]))
        away = np.c_[starts[:, :2], wrap_angle(starts[:, 2] + np.pi)]
        keep = certainly_out_of_view(layout, away, goals)
        found["behind"].append((away[keep], goals[keep], np.zeros((keep.sum(), 3), np.float32)))
    out = []
    for kind in ("facing", "behind"):
        cols = [np.concatenate(c)[:n] for c in zip(*found[kind])]
        if len(cols[0]) < n:
            raise ValueError(
                f"layout {layout.room_id!r}: found only {len(cols[0])} of {n} {kind} start pairs"
            )
        out.append(tuple(cols))
    return tuple(out)


def render_start_pairs(
    layouts, per_room: int, crop_size: int, seed: int = 0
) -> tuple[MotionPairs, MotionPairs]:
    """(start-facing, behind) pairs of :func:`start_pairs`, ``per_room`` of each in every layout, rendered.
    Lesson 3 §4."""
    facing, behind = [], []
    for index, layout in enumerate(layouts):
        rng = np.random.default_rng([int(seed), index, 5])
        for (poses, goals, ptz), dest, turn in zip(
            start_pairs(layout, per_room, rng), (facing, behind), (0, 6)
        ):
            views = render_views(layout, np.concatenate([poses, goals]), crop_size)
            n = len(poses)
            dest.append(
                MotionPairs(
                    views[:n], views[n:], ptz, np.full(n, 5, np.int8), np.full(n, turn, np.int8)
                )
            )
    return MotionPairs.concat(facing), MotionPairs.concat(behind)


def render_motion_pairs(
    layouts, count: int, crop_size: int, seed: int = 0, away_share: float = 0.25, check=None
) -> MotionPairs:
    """``count`` motion pairs spread evenly over ``layouts``, rendered at ``crop_size``, in a seeded order.
    Lesson 3 §4.

    Parameters
    ----------
    layouts : sequence of ``ptzlab.world.rooms.Layout``
    count : int >= 1
    crop_size : int, the encoder's C (the views are rendered at C x C)
    seed : int
    away_share : float in [0, 1), the share of facing-away (certainly out-of-view) pairs
    check : callable(layout) or None, run on every layout before it is rendered (e.g. the noise guard)

    Returns
    -------
    MotionPairs
    """
    if not 0.0 <= away_share < 1.0:
        raise ValueError(f"away_share must lie in [0, 1), got {away_share!r}")
    if isinstance(count, bool) or int(count) != count or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    layouts = list(layouts)
    per_room = np.bincount(np.arange(int(count)) % len(layouts), minlength=len(layouts))
    parts = []
    for index, (layout, n) in enumerate(zip(layouts, per_room)):
        if n == 0:
            continue
        if check is not None:
            check(layout)
        rng = np.random.default_rng([int(seed), index])
        n_away = int(round(n * away_share))
        poses, goals, ptz, steps, turns = motion_poses(layout, n - n_away, n_away, rng)
        views = render_views(layout, np.concatenate([poses, goals]), crop_size)
        parts.append(MotionPairs(views[:n], views[n:], ptz, steps, turns))
    pairs = MotionPairs.concat(parts)
    return pairs.subset(np.random.default_rng([int(seed), 7]).permutation(len(pairs)))


class MotionPairSampler:
    """Batches of rendered pairs in the crop protocol's format, for ``ptzlab.training.train.train_ptz``.
    Lesson 3 §4.

    ``sample(batch, overlap_prob, generator)`` draws each pair from the overlap pairs with probability
    ``overlap_prob`` and from the no-overlap pairs otherwise (the curriculum's stage 1 asks for 1), with
    replacement, by ``generator``; with ``crops`` (a ``ptzlab.ptz.crops.PairSampler``) and ``crop_share`` > 0
    that share of every batch is crop pairs from it instead. ``nonoverlap_share`` (optional) replaces the
    no-overlap share ``1 - overlap_prob`` whenever no-overlap pairs are asked for (stage 2).

    Returns ``x`` float32 (B, 6, C, C) in [-1, 1] (current view channels 0-2, goal 3-5) and ``y`` float32
    (B, 3) on ``device``.
    """

    def __init__(
        self,
        pairs: MotionPairs,
        device=None,
        crops=None,
        crop_share: float = 0.0,
        nonoverlap_share: float | None = None,
    ):
        if nonoverlap_share is not None and not 0.0 < nonoverlap_share < 1.0:
            raise ValueError(f"nonoverlap_share must lie in (0, 1), got {nonoverlap_share!r}")
        self.nonoverlap_share = nonoverlap_share
        if not isinstance(pairs, MotionPairs):
            raise ValueError(f"expected MotionPairs, got {type(pairs).__name__}")
        if not 0.0 <= crop_share < 1.0 or (crop_share > 0 and crops is None):
            raise ValueError(
                f"crop_share must lie in [0, 1) and needs a crop sampler, got {crop_share!r}"
            )
        self.pairs, self.device = pairs, torch.device(device or "cpu")
        self.crops, self.crop_share = crops, float(crop_share)
        self.overlap_index = torch.from_numpy(np.flatnonzero(pairs.overlap))
        self.none_index = torch.from_numpy(np.flatnonzero(~pairs.overlap))
        if len(self.overlap_index) == 0:
            raise ValueError("motion pairs hold no overlap pair")
        self.current, self.goal = torch.from_numpy(pairs.current), torch.from_numpy(pairs.goal)
        self.ptz = torch.from_numpy(pairs.ptz)

    def __len__(self) -> int:
        return len(self.pairs)

    def sample(self, batch_size: int, overlap_prob: float = 1.0, generator=None, min_zoom=None):
        n_crop = int(round(batch_size * self.crop_share))
        n = batch_size - n_crop
        if len(self.none_index) == 0:
            overlap_prob = 1.0
        elif overlap_prob < 1.0 and self.nonoverlap_share is not None:
            overlap_prob = 1.0 - self.nonoverlap_share
        is_overlap = torch.rand(n, generator=generator) < overlap_prob
        pick_o = self.overlap_index[
            torch.randint(len(self.overlap_index), (n,), generator=generator)
        ]
        pick_n = (
            self.none_index[torch.randint(len(self.none_index), (n,), generator=generator)]
            if len(self.none_index)
            else pick_o
        )
        index = torch.where(is_overlap, pick_o, pick_n)
        c = self.pairs.crop_size
        x = pairs_to_input(self.current[index], self.goal[index], c, self.device)
        y = self.ptz[index].to(self.device)
        if n_crop:
            kw = {} if min_zoom is None else {"min_zoom": min_zoom}
            xc, yc = self.crops.sample(n_crop, overlap_prob, generator, **kw)
            x, y = torch.cat([x, xc.to(self.device)]), torch.cat([y, yc.to(self.device).float()])
        return x, y
