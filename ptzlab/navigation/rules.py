"""Rules and policies that act on a PTZ answer: the three-rule controller and the oracle-PTZ policies.

``PTZRule`` turns any ``(p, t, z)`` into an action: no overlap -> turn left (search); goal left / right of
the centre band -> turn towards it; else forward. ``OraclePTZPolicy`` drives it (or a trained policy's
LSTM head) with the geometric answer of :mod:`ptzlab.world.ptz_geometry` (what a perfect encoder would
say), ``EncoderRulePolicy`` with a real encoder's.
"""

from __future__ import annotations

import numpy as np
import torch

from ptzlab.navigation.policy import ACTION_SELECTIONS, sample_actions
from ptzlab.ptz.crops import pairs_to_input
from ptzlab.ptz.metrics import tolerance_px
from ptzlab.world.actions import FORWARD, NO_ACTION, TURN_LEFT, TURN_RIGHT
from ptzlab.world.ptz_geometry import goal_wall_points, true_ptz
from ptzlab.world.rooms import get_layout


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

    Lesson 5 §7.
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

    Lesson 5 §7.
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
    head replaced by the three rules. Same interface as the learnt policies (``reset``, ``act``).

    Lesson 5 §7.
    """

    def __init__(self, encoder, rule: PTZRule | None = None):
        self.encoder, self.crop_size = encoder.eval(), int(encoder.crop_size)
        self.rule = rule or PTZRule(crop_size=self.crop_size)

    def reset(self, batch: int) -> None:
        pass

    @torch.no_grad()
    def act(self, obs, goal, prev_action) -> np.ndarray:
        x = pairs_to_input(obs, goal, self.crop_size)
        return self.rule.actions(self.encoder(x).double().numpy())
