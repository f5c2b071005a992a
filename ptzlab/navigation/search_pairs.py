"""Search pairs: training sub-trajectories whose goal cannot be in view, labelled with a search action.

The paper's recipe learns from (frame, later frame) pairs of one exploration episode, which nearly always
overlap, so nothing teaches a policy what to do when the goal is out of view. A *search pair* keeps an
exploration sub-trajectory's frames and previous actions, swaps its goal for a frame that is certified
out of view of every one of its frames, and labels every step with a search action. It costs no
interaction data: the goal comes from another exploration episode of the same data set.

Certification (:func:`certified_out_of_view`): a goal frame from *another room* is out of view by
construction; one from the same room is out of view when the protocol's geometry
(:func:`ptzlab.world.ptz_geometry.true_ptz` with ``min_zoom`` 0, i.e. at any zoom) says the goal view's centre
is not visible from the current pose. D_2k's training split is one room, so its goals are certified by
the recorded poses. A split with neither poses nor a second room is :class:`SearchPairsUnavailable`.
Only the data set's own splits are used, never the validation episodes' or the test's rooms.

Labels (:data:`SEARCH_LABELS`): ``'turn_left'`` (always turn left, the three-rule controller's search) or
``'continue_turn'`` (the latest turn among the sub-trajectory's previous actions, turn left when there is
none; for L = 1 the two coincide). Which label and what share of each batch are chosen per policy family
on validation episodes (``ptzlab.paper.fig4.driver``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from ptzlab.world.actions import NO_ACTION, TURN_LEFT, TURN_RIGHT
from ptzlab.world.ptz_geometry import true_ptz
from ptzlab.world.rooms import get_layout

SEARCH_LABELS = ("turn_left", "continue_turn")
IGNORED = (
    -100
)  # the target of padded steps (cross-entropy's ignore_index), as in ptzlab.navigation.training


class SearchPairsUnavailable(ValueError):
    """A data split offers no way to certify a goal out of view: no recorded poses and only one room.

    Lesson 5 §9.
    """


@dataclass(frozen=True)
class SearchSettings:
    """How search pairs enter training.

    ``share`` in (0, 1): the fraction of each batch's sub-trajectories that are search pairs (they replace
    ordinary ones, so a step costs the same); ``label`` in :data:`SEARCH_LABELS`; ``pool`` certified
    sub-trajectories drawn once per split (seeded) and sampled from.

    Lesson 5 §9.
    """

    share: float
    label: str = "turn_left"
    pool: int = 2048

    def validate(self) -> SearchSettings:
        if not 0.0 < float(self.share) < 1.0:
            raise ValueError(f"search share must lie in (0, 1), got {self.share!r}")
        if self.label not in SEARCH_LABELS:
            raise ValueError(f"search label must be one of {SEARCH_LABELS}, got {self.label!r}")
        if isinstance(self.pool, bool) or int(self.pool) != self.pool or self.pool < 1:
            raise ValueError(f"search pool must be an integer >= 1, got {self.pool!r}")
        return self

    def as_dict(self) -> dict:
        return asdict(self)

    def count(self, batch: int) -> int:
        """Search pairs in a batch of ``batch`` sub-trajectories (at least 1, at most ``batch`` - 1)."""
        return int(min(max(1, round(self.share * batch)), max(batch - 1, 1)))


def certified_out_of_view(rooms_cur, poses_cur, rooms_goal, poses_goal) -> np.ndarray:
    """bool (N,): the goal pose's view is certainly not in view of the current pose.

    Parameters
    ----------
    rooms_cur, rooms_goal : sequences of N room ids.
    poses_cur, poses_goal : float (N, 3) poses (x, y, heading), or None when the split records none.

    A goal in another room is out of view; one in the same room is when :func:`~ptzlab.world.ptz_geometry.true_ptz`
    at any zoom (``min_zoom`` 0) answers "no overlap". Same-room pairs without poses are never certified.

    Lesson 5 §9.
    """
    rooms_cur, rooms_goal = np.asarray(rooms_cur), np.asarray(rooms_goal)
    out = rooms_cur != rooms_goal
    if poses_cur is None or poses_goal is None:
        return out
    poses_cur = np.asarray(poses_cur, np.float64).reshape(-1, 3)
    poses_goal = np.asarray(poses_goal, np.float64).reshape(-1, 3)
    for room in dict.fromkeys(rooms_cur[~out].tolist()):
        idx = ~out & (rooms_cur == room)
        out[idx] = true_ptz(get_layout(room), poses_cur[idx], poses_goal[idx], 0.0)[:, 2] == 0
    return out


def _split_facts(split: dict):
    """(rooms (E,) array, poses (E, T, 3) float64 or None, actions (E, T-1) int64) of a split."""
    actions = np.asarray(split["actions"], dtype=np.int64)
    e = actions.shape[0]
    rooms = split.get("rooms")
    rooms = np.asarray(list(rooms) if rooms is not None else ["?"] * e)
    poses = split.get("poses")
    poses = None if poses is None else np.asarray(poses, np.float64)
    if len(rooms) != e or (poses is not None and poses.shape[:2] != (e, actions.shape[1] + 1)):
        raise ValueError(
            f"split rooms {len(rooms)} / poses {None if poses is None else poses.shape} do not "
            f"match actions {actions.shape}"
        )
    if poses is None and len(set(rooms.tolist()) - {"?"}) < 2:
        raise SearchPairsUnavailable(
            "search pairs need another room or recorded poses to certify a goal out of "
            "view; this split has neither (one room, no 'poses')"
        )
    return rooms, poses, actions


def search_labels(prev: np.ndarray, label: str) -> np.ndarray:
    """Search targets int64 (N, L) for previous actions ``prev`` int64 (N, L) (-1 = none).

    Lesson 5 §9.
    """
    if label == "turn_left":
        return np.full(prev.shape, TURN_LEFT, np.int64)
    out = np.full(prev.shape, TURN_LEFT, np.int64)
    last = np.full(prev.shape[0], TURN_LEFT, np.int64)
    for k in range(prev.shape[1]):
        turned = (prev[:, k] == TURN_LEFT) | (prev[:, k] == TURN_RIGHT)
        last = np.where(turned, prev[:, k], last)
        out[:, k] = last
    return out


def draw_search_pool(
    split: dict, settings: SearchSettings, max_len: int, seed: int, max_rounds: int = 50
):
    """Certified search sub-trajectories of one split.

    Returns
    -------
    int64 (settings.pool, 5): current episode, start s, length l (``l ~ U{1..max_len}``), goal episode,
    goal frame; every frame ``s .. s+l-1`` of the current episode is certified out of view of the goal
    (:func:`certified_out_of_view`). Raises :class:`SearchPairsUnavailable` when the split offers no way to
    certify, ValueError when ``max_rounds`` of drawing find too few.

    Lesson 5 §9.
    """
    settings.validate()
    rooms, poses, actions = _split_facts(split)
    e, t = actions.shape[0], actions.shape[1] + 1
    lmax = min(int(max_len), t - 1)
    rng = np.random.default_rng([seed, 7_771])
    kept = []
    for _ in range(max_rounds):
        n = 2 * settings.pool
        cur, goal = rng.integers(0, e, n), rng.integers(0, e, n)
        length = rng.integers(1, lmax + 1, n)
        start = (rng.random(n) * (t - length)).astype(np.int64)
        goal_t = rng.integers(0, t, n)
        ok = np.ones(n, bool)
        for k in range(lmax):
            step = k < length
            frame = start + np.minimum(k, length - 1)
            pc = None if poses is None else poses[cur, frame]
            pg = None if poses is None else poses[goal, goal_t]
            ok &= ~step | certified_out_of_view(rooms[cur], pc, rooms[goal], pg)
        kept.append(np.stack([cur, start, length, goal, goal_t], 1)[ok])
        if sum(len(k) for k in kept) >= settings.pool:
            return np.concatenate(kept)[: settings.pool].astype(np.int64)
    raise ValueError(
        f"found only {sum(len(k) for k in kept)} certified search sub-trajectories of "
        f"{settings.pool} in {max_rounds} rounds"
    )


class SearchPool:
    """A split's certified search sub-trajectories as torch index tensors on ``device``.

    ``items`` int64 (N, 5) from :func:`draw_search_pool`. :meth:`batch` gives, for pool rows ``idx``
    (int64 (B,)), padded (B, Lb) tensors: current episode / frame, goal episode / frame, previous actions
    (-1 at the first step), targets (the search label; ``IGNORED`` where padded) and the mask.

    Lesson 5 §9.
    """

    def __init__(self, items: np.ndarray, actions: np.ndarray, label: str, device):
        self.items, self.device = np.asarray(items, np.int64), device
        lb = int(self.items[:, 2].max())
        k = np.arange(lb)[None, :]
        self.mask = k < self.items[:, 2:3]
        self.frame = self.items[:, 1:2] + np.minimum(k, self.items[:, 2:3] - 1)
        acts = np.asarray(actions, np.int64)
        prev = np.where(k == 0, NO_ACTION, acts[self.items[:, :1], np.maximum(self.frame - 1, 0)])
        self.prev = np.where(self.mask, prev, NO_ACTION)
        self.target = np.where(self.mask, search_labels(self.prev, label), IGNORED)

    def __len__(self) -> int:
        return len(self.items)

    def batch(self, idx: np.ndarray):
        """(ep, frame, goal_ep, goal_frame, prev, target, mask) torch tensors, each (B, Lb) on the device."""
        idx = np.asarray(idx, np.int64)
        lb = int(self.items[idx, 2].max())
        to = lambda a: torch.from_numpy(np.array(a)).to(self.device)  # noqa: E731
        ep = np.broadcast_to(self.items[idx, 0:1], (len(idx), lb))
        gep = np.broadcast_to(self.items[idx, 3:4], (len(idx), lb))
        gfr = np.broadcast_to(self.items[idx, 4:5], (len(idx), lb))
        return (
            to(ep),
            to(self.frame[idx, :lb]),
            to(gep),
            to(gfr),
            to(self.prev[idx, :lb]),
            to(self.target[idx, :lb]),
            to(self.mask[idx, :lb]),
        )
