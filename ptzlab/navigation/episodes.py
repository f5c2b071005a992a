"""The navigation test: seeded episodes in the test rooms, batched rollouts, success and SPL.

Protocol (fixed; the same seeded episodes for every policy)
-----------------------------------------------------------
* 5 test rooms (``test-0`` .. ``test-4``) × 30 episodes.
* Goal pose: a uniformly random free position in the room with a uniformly random heading, kept only
  where the goal view looks into open space: its centre ray meets a wall or obstacle at
  ``GOAL_CLEARANCE_M`` = 1.5 m or more (the task rule). From the start, 1.5 m behind, the goal view is
  then a crop of the start view facing the goal heading with zoom d / (d + 1.5) >= 0.5, inside the
  crop protocol's range (``ptzlab.world.ptz_geometry.start_facing_zoom``).
* Start: 5 forward steps (5 × 0.3 m = 1.5 m) *behind* the goal along the goal heading, such that
  walking 5 forward steps from it really reaches the goal without a collision (otherwise resample);
  then the start heading is drawn uniformly in [-π, π), so the goal may lie behind the agent.
* The rule is part of the task: applied when the episodes are made, before any policy runs, the same
  for every policy; ``make_episodes(..., return_stats=True)`` counts the draws it rejects.
* At most 50 actions. Before each action the *true* pose is checked: success when the agent is within
  0.5 m of the goal position and its heading within 30° of the goal heading. The episode ends at the
  first success, at a ``stop`` action, or after 50 actions; a ``stop`` far from the goal is a failure
  (the policy's own stop is never taken as success).
* Reported: success rate with a 95% Wilson interval, SPL (Anderson et al. 2018) and mean steps. The
  shortest path length in SPL is the 1.5 m straight walk from start to goal (verified collision-free
  when the episode is made; it is the geodesic distance between the two positions, turns not counted);
  the agent's path length is the distance its position actually moved.

The rules of an episode (success, the step limit, reward and termination) are the environment's,
:mod:`ptzlab.world.task`; this module draws the test's episodes and evaluates policies on top of them:
rollouts (:func:`evaluate`) step through one :class:`ptzlab.world.env.BatchGoalRoomEnv`. The task's names
(``MAX_STEPS``, ``SUCCESS_RADIUS``, ``SUCCESS_ANGLE``, ``reached_goal``) are importable from here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ptzlab.base.progress import progress_bar, wanted
from ptzlab.world.actions import ACTIONS, FORWARD_METRES, TURN_RADIANS
from ptzlab.world.env import BatchGoalRoomEnv
from ptzlab.world.physics import physics_of, wrap_angle
from ptzlab.world.render import cast_rays, render_views
from ptzlab.world.rooms import get_layout
from ptzlab.world.task import MAX_STEPS, SUCCESS_ANGLE, SUCCESS_RADIUS, reached_goal

__all__ = [
    "TEST_ROOMS",
    "EPISODES_PER_ROOM",
    "FORWARD_STEPS",
    "STEP_LENGTH",
    "GOAL_CLEARANCE_M",
    "MAX_STEPS",
    "SUCCESS_RADIUS",
    "SUCCESS_ANGLE",
    "REJECT_REASONS",
    "reached_goal",
    "wilson_interval",
    "Episode",
    "check_goal_pose",
    "goal_clearance",
    "EpisodeStats",
    "make_episodes",
    "NavigationResult",
    "OraclePolicy",
    "render_poses",
    "evaluate",
    "rollout_views",
    "plot_rollout",
]

TEST_ROOMS = tuple(f"test-{i}" for i in range(5))
EPISODES_PER_ROOM = 30
FORWARD_STEPS = 5
"""Forward actions from the start to the goal (5 × 0.3 m = 1.5 m, the shortest path in SPL)."""
STEP_LENGTH = FORWARD_METRES
"""Metres per forward action: ``ptzlab.world.physics.FORWARD_METRES`` under the protocol's name."""
GOAL_CLEARANCE_M = 1.5
"""Metres: the goal view's centre ray meets no wall or obstacle nearer (the task rule)."""


def wilson_interval(
    successes: int, trials: int, z: float = 1.959963984540054
) -> tuple[float, float]:
    """95% Wilson score interval (lo, hi) for a binomial proportion; (0, 1) for zero trials.

    Lesson 5 §5.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, min(p, centre - half)), min(
        1.0, max(p, centre + half)
    )  # contains p despite rounding


# ---------------------------------------------------------------------------------------- episodes
@dataclass(frozen=True)
class Episode:
    """One navigation task: ``room`` id, ``start`` and ``goal`` poses float64 (3,) = (x, y, heading).

    Lesson 5 §5.
    """

    room: str
    start: tuple
    goal: tuple


def check_goal_pose(room: str, pose) -> np.ndarray:
    """The pose as float64 (3,), or ValueError when it lies inside a wall/obstacle of ``room``.

    Lesson 5.
    """
    phys = physics_of(get_layout(room))
    try:
        return phys.check_pose(pose)
    except ValueError as exc:
        raise ValueError(f"goal pose {pose!r} in room {room} is not valid: {exc}") from exc


def _walk_forward(phys, start, steps: int):
    """Take ``steps`` forward actions from ``start``: (final pose float64 (3,), any collision)."""
    pose, collided = np.asarray(start, dtype=np.float64), False
    for _ in range(steps):
        pose, hit = phys.move(pose, 1)
        collided |= bool(hit)
    return pose, collided


def goal_clearance(room: str, goals) -> np.ndarray:
    """How far each goal view's centre ray travels before it meets a wall or obstacle.

    Parameters
    ----------
    room : room id.
    goals : float (N, 3) goal poses (x, y, heading).

    Returns
    -------
    numpy.ndarray
        float64 (N,) metres (the renderer's ray casting, ``ptzlab.world.render.cast_rays``).

    Lesson 5 §5.
    """
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    return cast_rays(get_layout(room), goals, 1)[0][:, 0].astype(np.float64)


@dataclass
class EpisodeStats:
    """What the task rule did while drawing episodes (``make_episodes(..., return_stats=True)``).

    Attributes
    ----------
    draws : dict room -> number of (goal, start) draws made.
    rejected : dict room -> {reason: count}; reasons ``'not_free'`` (goal or start inside a wall or
        obstacle), ``'clearance'`` (the goal's centre ray meets a wall nearer than ``GOAL_CLEARANCE_M``),
        ``'blocked'`` (the 5-step walk from the start to the goal collides).
    clearance : float (N,) the accepted goals' centre-ray distance in metres, in episode order.

    Lesson 5 §5.
    """

    draws: dict
    rejected: dict
    clearance: np.ndarray

    def summary(self) -> dict:
        """{'draws', 'accepted', 'rejected': {reason: count}, 'acceptance'} over all rooms."""
        draws = int(sum(self.draws.values()))
        rejected = {
            k: int(sum(r.get(k, 0) for r in self.rejected.values())) for k in REJECT_REASONS
        }
        accepted = draws - sum(rejected.values())
        return {
            "draws": draws,
            "accepted": accepted,
            "rejected": rejected,
            "acceptance": accepted / draws if draws else 0.0,
        }


REJECT_REASONS = ("not_free", "clearance", "blocked")


def make_episodes(
    rooms=TEST_ROOMS,
    per_room: int = EPISODES_PER_ROOM,
    seed: int = 0,
    forward_steps: int = FORWARD_STEPS,
    max_tries: int = 100_000,
    clearance: float = GOAL_CLEARANCE_M,
    return_stats: bool = False,
):
    """The seeded navigation episodes of the protocol (module docstring), drawn under the task rule.

    Each draw takes a uniformly random goal position and heading in the room's bounds and the point
    ``forward_steps`` × 0.3 m behind it; the draw is kept when both are free, the goal's centre ray meets a
    wall or obstacle at ``clearance`` metres or more, and ``forward_steps`` forward actions from the start
    reach the goal without a collision. The start heading is then uniform in [-π, π).

    Parameters
    ----------
    rooms : room ids (default the 5 test rooms). per_room : episodes per room (30).
    seed : the same seed gives the same episodes for every policy.
    forward_steps : start distance in forward steps (5 → 1.5 m).
    max_tries : draws per room before giving up.
    clearance : least distance in metres from the goal along its centre ray to a wall or obstacle
        (``GOAL_CLEARANCE_M``; 0 disables the rule).
    return_stats : also return an ``EpisodeStats`` (draws and rejections per room).

    Returns
    -------
    list of ``Episode``, room by room; with ``return_stats``, ``(episodes, EpisodeStats)``.

    Raises
    ------
    ValueError
        for ``per_room`` or ``forward_steps`` < 1 or a negative ``clearance``.
    RuntimeError
        when a room yields no valid episode within ``max_tries`` draws.

    Lesson 5 §5.
    """
    if per_room < 1 or forward_steps < 1:
        raise ValueError(
            f"per_room and forward_steps must be >= 1, got {per_room}, {forward_steps}"
        )
    if not clearance >= 0:
        raise ValueError(f"clearance must be >= 0 metres, got {clearance!r}")
    episodes, draws, rejected, kept_clearance = [], {}, {}, []
    back = forward_steps * FORWARD_METRES
    for r_index, room in enumerate(rooms):
        layout = get_layout(room)
        phys = physics_of(layout)
        x0, y0, x1, y1 = layout.bounds
        rng = np.random.default_rng([seed, r_index, 7919])
        made, tries = 0, 0
        counts = dict.fromkeys(REJECT_REASONS, 0)
        while made < per_room:
            tries += 1
            if tries > max_tries:
                raise RuntimeError(f"room {room}: no valid episode after {max_tries} tries")
            h = rng.uniform(-np.pi, np.pi)
            goal = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), h])
            start_heading = rng.uniform(-np.pi, np.pi)
            start = np.array([goal[0] - back * math.cos(h), goal[1] - back * math.sin(h), h])
            if not (phys.is_free(goal[:2]) and phys.is_free(start[:2])):
                counts["not_free"] += 1
                continue
            ray = float(goal_clearance(room, goal[None])[0])
            if ray < clearance:
                counts["clearance"] += 1
                continue
            end, collided = _walk_forward(phys, start, forward_steps)
            if collided or np.hypot(*(end[:2] - goal[:2])) > 0.05:
                counts["blocked"] += 1
                continue  # the straight walk is blocked: resample
            episodes.append(
                Episode(
                    room,
                    (float(start[0]), float(start[1]), float(wrap_angle(start_heading))),
                    tuple(float(v) for v in end[:2]) + (float(wrap_angle(h)),),
                )
            )
            kept_clearance.append(ray)
            made += 1
        draws[room], rejected[room] = tries, counts
    if return_stats:
        return episodes, EpisodeStats(draws, rejected, np.asarray(kept_clearance, np.float64))
    return episodes


# ---------------------------------------------------------------------------------------- rollouts
@dataclass
class NavigationResult:
    """Per-episode outcomes of ``evaluate``; ``summary()`` gives the reported numbers.

    Attributes
    ----------
    episodes : the ``Episode`` list. success : bool (N,). steps : int (N,) actions taken.
    path_length : float (N,) metres moved. poses : float (N, max_steps+1, 3) true poses (rows after the
    episode ended repeat the last pose). actions : int (N, max_steps), -1 after the end.
    stopped : bool (N,) the policy chose ``stop``.

    Lesson 5 §5.
    """

    episodes: list
    success: np.ndarray
    steps: np.ndarray
    path_length: np.ndarray
    poses: np.ndarray
    actions: np.ndarray
    stopped: np.ndarray
    shortest_path: float = FORWARD_STEPS * FORWARD_METRES
    extra: dict = field(default_factory=dict)

    @property
    def spl(self) -> np.ndarray:
        """Per-episode SPL = success · ℓ / max(p, ℓ), ℓ the 1.5 m shortest path, p the path moved."""
        shortest = self.shortest_path
        return self.success * shortest / np.maximum(self.path_length, shortest)

    def summary(self) -> dict:
        """{'success', 'ci95': [lo, hi], 'spl', 'mean_steps', 'episodes', 'per_room': {room: success}}."""
        n = len(self.success)
        k = int(self.success.sum())
        rooms = np.array([e.room for e in self.episodes])
        return {
            "success": k / n if n else 0.0,
            "ci95": list(wilson_interval(k, n)),
            "spl": float(self.spl.mean()) if n else 0.0,
            "mean_steps": float(self.steps.mean()) if n else 0.0,
            "episodes": n,
            "per_room": {
                str(r): float(self.success[rooms == r].mean())
                for r in dict.fromkeys(rooms.tolist())
            },
        }


class OraclePolicy:
    """A scripted policy that reads the true pose: turn toward the goal, walk, turn to the goal heading.

    ``uses_true_pose = True`` tells ``evaluate`` to call ``act_from_pose(poses, goals)`` instead of
    ``act(obs, goal, prev)``. poses, goals : float (B, 3); returns int64 (B,) actions in {1, 2, 3}.

    Lesson 5 §5.
    """

    uses_true_pose = True

    def __init__(self, radius: float = 0.4):
        self.radius = radius

    def reset(self, batch: int) -> None:
        pass

    def act_from_pose(self, poses, goals) -> np.ndarray:
        poses = np.asarray(poses, dtype=np.float64)
        goals = np.asarray(goals, dtype=np.float64)
        d = goals[:, :2] - poses[:, :2]
        near = np.hypot(d[:, 0], d[:, 1]) <= self.radius
        bearing = np.arctan2(d[:, 1], d[:, 0])
        target = np.where(near, goals[:, 2], bearing)
        diff = wrap_angle(target - poses[:, 2])
        aligned = np.abs(diff) <= TURN_RADIANS / 2
        turn = np.where(diff > 0, 2, 3)
        return np.where(aligned & ~near, 1, np.where(aligned & near, 2, turn)).astype(np.int64)


def render_poses(rooms, poses, image_size: int) -> np.ndarray:
    """First-person views uint8 (N, S, S, 3) of ``poses`` float (N, 3) in ``rooms`` (N,), one render call per room.

    Lesson 3 §4.
    """
    rooms = np.asarray(rooms)
    poses = np.asarray(poses, dtype=np.float64)
    out = np.zeros((len(poses), image_size, image_size, 3), np.uint8)
    for room in dict.fromkeys(rooms.tolist()):
        idx = np.flatnonzero(rooms == room)
        out[idx] = render_views(get_layout(room), poses[idx], image_size)
    return out


def evaluate(
    policy,
    episodes,
    image_size: int | None = None,
    max_steps: int = MAX_STEPS,
    progress: bool | None = None,
) -> NavigationResult:
    """Roll ``policy`` out on ``episodes`` in lock-step through one ``BatchGoalRoomEnv``.

    Each step is one policy call for all running episodes and one env step (one physics call and one render
    per room). The env applies the protocol's rule: the true pose is checked before each action, an episode
    ends at its first success, at a ``stop`` (a failure) or after ``max_steps`` actions.

    Parameters
    ----------
    policy : anything with ``reset(batch)`` and ``act(obs, goal, prev_action) -> (B,)`` (learnt and random
        policies; ``obs`` and ``goal`` uint8 (B, S, S, 3), ``prev_action`` int64 (B,), -1 before the first
        action), or ``uses_true_pose`` + ``act_from_pose(poses, goals)`` (``OraclePolicy``; nothing is
        rendered). Actions int in 0..3; entries of episodes that have ended are ignored.
    episodes : list of ``Episode`` (``make_episodes``).
    image_size : side S of the rendered views (default: the policy's ``crop_size``, else 64).
    max_steps : action limit (50).
    progress : show a text progress bar over steps (None: in a notebook kernel only,
        ``ptzlab.base.progress.wanted``).

    Returns
    -------
    NavigationResult.

    Raises
    ------
    ValueError
        for no episodes, ``max_steps < 1``, an episode whose goal or start pose is inside a wall, or a policy
        action outside 0..3.

    Lesson 5 §5.
    """
    if not episodes:
        raise ValueError("evaluate needs at least one episode")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    size = int(image_size or getattr(policy, "crop_size", None) or 64)
    n = len(episodes)
    goals = np.array([e.goal for e in episodes], dtype=np.float64)
    starts = np.array([e.start for e in episodes], dtype=np.float64)
    uses_pose = bool(getattr(policy, "uses_true_pose", False))
    env = BatchGoalRoomEnv(
        [e.room for e in episodes],
        image_size=size,
        max_steps=int(max_steps),
        obs_type="pose" if uses_pose else "rgb",
    )
    obs, info = env.reset(
        options={"starts": starts, "goals": goals}
    )  # ValueError names a bad goal / start
    poses = np.repeat(info["pose"][:, None], max_steps + 1, axis=1)
    actions = np.full((n, max_steps), -1, np.int64)
    success = info[
        "success"
    ].copy()  # a start that already passes the check: success after 0 actions
    stopped = np.zeros(n, bool)
    active = ~success
    path = np.zeros(n)
    prev = np.full(n, -1, np.int64)
    policy.reset(n)
    bar = progress_bar(
        range(max_steps),
        desc=f"navigate {n} episodes",
        unit="step",
        disable=not wanted(progress),
        leave=False,
    )
    for t in bar:
        if not active.any():
            break
        act = (
            policy.act_from_pose(obs["pose"], obs["goal"])
            if uses_pose
            else policy.act(obs["view"], obs["goal"], prev)
        )
        act = np.asarray(act, dtype=np.int64).reshape(n)
        if act.min() < 0 or act.max() > 3:
            raise ValueError(f"policy returned actions outside 0..3: {np.unique(act)}")
        before = info["pose"]
        obs, _, terminated, truncated, info = env.step(act)
        moved = active & (act != 0)
        path[moved] += np.hypot(
            info["pose"][moved, 0] - before[moved, 0], info["pose"][moved, 1] - before[moved, 1]
        )
        actions[active, t] = act[active]
        stopped |= active & (act == 0)
        success |= info["success"]
        prev = np.where(active, act, prev)
        active &= ~(terminated | truncated)
        poses[:, t + 1] = info["pose"]
    env.close()
    return NavigationResult(
        episodes=list(episodes),
        success=success,
        steps=info["step"].copy(),
        path_length=path,
        poses=poses,
        actions=actions,
        stopped=stopped,
    )


# ------------------------------------------------------------------------------------ replaying rollouts
def rollout_views(result: NavigationResult, index: int, image_size: int = 64):
    """Re-render one episode of ``result``: (frames uint8 (k+1, S, S, 3), goal view uint8 (S, S, 3)).

    ``k`` is the number of actions the episode took; frame ``t`` is the view before action ``t``.

    Lesson 5 §8.
    """
    if not 0 <= index < len(result.episodes):
        raise ValueError(f"index must lie in [0, {len(result.episodes)}), got {index}")
    ep = result.episodes[index]
    k = int(result.steps[index])
    poses = result.poses[index, : k + 1]
    frames = render_poses([ep.room] * len(poses), poses, image_size)
    goal = render_poses([ep.room], np.asarray([ep.goal]), image_size)[0]
    return frames, goal


def plot_rollout(
    result: NavigationResult, index: int, encoder=None, image_size: int = 64, max_frames: int = 8
):
    """A film strip of one episode: the goal view, then evenly spaced first-person frames with the action
    taken and, when ``encoder`` (a PTZ encoder) is given, its predicted goal box in blue (a prediction near
    (0, 0) means "goal not in view" and draws no box). Returns the matplotlib figure.

    Lesson 5 §8.
    """
    import matplotlib.pyplot as plt
    import torch
    from matplotlib.patches import Rectangle

    # lazy: torch (through ptzlab.ptz); ptzlab.navigation.episodes stays torch-free to import
    from ptzlab.ptz.crops import pairs_to_input
    from ptzlab.ptz.metrics import tolerance_px

    frames, goal = rollout_views(result, index, image_size)
    pick = np.unique(
        np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round().astype(int)
    )
    ptz = None
    if encoder is not None:
        c = int(encoder.crop_size)
        with torch.no_grad():
            dev = next(encoder.parameters()).device
            x = pairs_to_input(frames[pick], np.repeat(goal[None], len(pick), 0), c, dev)
            ptz = encoder(x).cpu().numpy()
    fig, axes = plt.subplots(1, len(pick) + 1, figsize=(1.7 * (len(pick) + 1), 2.2))
    axes[0].imshow(goal)
    axes[0].set_title("goal", fontsize=9)
    for j, (ax, t) in enumerate(zip(axes[1:], pick)):
        ax.imshow(frames[t])
        act = result.actions[index, t] if t < result.actions.shape[1] else -1
        label = ACTIONS[act] if act >= 0 else ("reached" if result.success[index] else "end")
        ax.set_title(f"t={t}: {label}", fontsize=8)
        if ptz is not None:
            p, tl, z = ptz[j]
            if np.hypot(p, tl) * image_size > tolerance_px(
                image_size
            ):  # not the "no overlap" code (0, 0)
                s = z * image_size
                ax.add_patch(
                    Rectangle(
                        (p * image_size - s / 2, tl * image_size - s / 2),
                        s,
                        s,
                        fill=False,
                        edgecolor="#1f77ff",
                        linewidth=2,
                    )
                )
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    ok = "success" if result.success[index] else "failure"
    fig.suptitle(
        f"{result.episodes[index].room}, episode {index}: {ok} after {result.steps[index]} actions",
        fontsize=10,
    )
    fig.tight_layout()
    return fig
