"""``python -m ptzlab bench navigate``: the navigation test stepped through the env against direct physics.

:func:`ptzlab.navigation.episodes.evaluate` steps every episode through one
:class:`ptzlab.world.env.BatchGoalRoomEnv`. The baseline, :func:`evaluate_direct`, is the same lock-step
rollout written straight on the physics and the renderer (``Physics.move_batch`` and ``render_views`` per
room, the success check inline), so the ratio is what the env's bookkeeping costs. Both run in this
process on the same episodes, interleaved, best of ``--repeats``; ``ratio`` compares wall-clock rates and
``cpu_ratio`` this process's CPU time (steadier on a shared machine), and ``identical`` says whether the
two gave identical per-episode results.

Policies: the pose oracle (physics only, nothing rendered) and a random policy over forward / left / right
(every episode runs its 50 steps with a render per step, the heaviest stepping load).

Extra options after the name: ``--per-room K`` (episodes per test room, default 30), ``--size S`` (view
side, default 64), ``--repeats R`` (default 5).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from ptzlab.base.inputs import int_in
from ptzlab.base.runtime import budget, machine_description
from ptzlab.bench import best_times
from ptzlab.navigation import episodes as navigation
from ptzlab.navigation.policy import RandomPolicy
from ptzlab.world.physics import Physics
from ptzlab.world.render import render_views
from ptzlab.world.rooms import get_layout

_WORLD: dict = {}
"""room -> (layout, Physics), built once per process as ``navigation`` caches them."""


def evaluate_direct(
    policy, episodes, image_size: int = 64, max_steps: int = navigation.MAX_STEPS
) -> dict:
    """The navigation rollout on the physics directly (the baseline, no env), with the same input checks.

    Same rule as :func:`ptzlab.navigation.episodes.evaluate`: the true pose checked before each action, an episode
    ends at its first success, at ``stop`` or after ``max_steps`` actions.

    Returns
    -------
    dict of ``success`` bool (N,), ``steps`` int64 (N,), ``path_length`` float64 (N,), ``poses`` float64
    (N, max_steps + 1, 3), ``actions`` int64 (N, max_steps), ``stopped`` bool (N,).
    """
    rooms = np.array([e.room for e in episodes])
    for room in dict.fromkeys(rooms.tolist()):
        if room not in _WORLD:
            _WORLD[room] = (get_layout(room), Physics(get_layout(room)))
    world = _WORLD

    def render(idx, poses):
        out = np.zeros((len(idx), image_size, image_size, 3), np.uint8)
        for room in dict.fromkeys(rooms[idx].tolist()):
            sub = rooms[idx] == room
            out[sub] = render_views(world[room][0], poses[sub], image_size)
        return out

    for e in episodes:  # every goal and start must be a free pose
        world[e.room][1].check_pose(e.goal)
        world[e.room][1].check_pose(e.start)
    n = len(episodes)
    goals = np.array([e.goal for e in episodes], dtype=np.float64)
    pose = np.array([e.start for e in episodes], dtype=np.float64)
    uses_pose = bool(getattr(policy, "uses_true_pose", False))
    everyone = np.arange(n)
    goal_views = None if uses_pose else render(everyone, goals)
    obs = None if uses_pose else render(everyone, pose)
    poses = np.repeat(pose[:, None], max_steps + 1, axis=1)
    actions = np.full((n, max_steps), -1, np.int64)
    success = np.zeros(n, bool)
    stopped = np.zeros(n, bool)
    active = np.ones(n, bool)
    steps = np.zeros(n, np.int64)
    path = np.zeros(n)
    prev = np.full(n, -1, np.int64)
    policy.reset(n)
    for t in range(max_steps):
        hit = active & navigation.reached_goal(pose, goals)
        success |= hit
        active &= ~hit
        if not active.any():
            break
        act = policy.act_from_pose(pose, goals) if uses_pose else policy.act(obs, goal_views, prev)
        act = np.asarray(act, dtype=np.int64).reshape(n)
        actions[active, t] = act[active]
        steps[active] += 1
        stop_now = active & (act == 0)
        stopped |= stop_now
        active &= ~stop_now
        for room in dict.fromkeys(rooms[active].tolist()):
            idx = np.flatnonzero(active & (rooms == room))
            new, _ = world[room][1].move_batch(pose[idx], act[idx])
            path[idx] += np.hypot(new[:, 0] - pose[idx, 0], new[:, 1] - pose[idx, 1])
            pose[idx] = new
        if obs is not None and active.any():
            idx = np.flatnonzero(active)
            obs[idx] = render(idx, pose[idx])
        prev = np.where(active | stop_now, act, prev)
        poses[:, t + 1] = pose
    return {
        "success": success,
        "steps": steps,
        "path_length": path,
        "poses": poses,
        "actions": actions,
        "stopped": stopped,
    }


def _same(result: navigation.NavigationResult, direct: dict) -> bool:
    return all(np.array_equal(getattr(result, key), value) for key, value in direct.items())


def run(args) -> list[dict]:
    """Records ``navigate/oracle`` and ``navigate/random`` (episodes/s through the env vs direct physics)."""
    parser = argparse.ArgumentParser(prog="python -m ptzlab bench navigate")
    parser.add_argument(
        "--per-room", type=int_in(1, 10_000), default=budget(navigation.EPISODES_PER_ROOM, 2)
    )
    parser.add_argument("--size", type=int_in(8, 2048), default=budget(64, 16))
    parser.add_argument("--repeats", type=int_in(1, 1000), default=budget(5, 1))
    opts = parser.parse_args(getattr(args, "extra", []) or [])
    episodes = navigation.make_episodes(per_room=opts.per_room, seed=0)
    policies = {
        "oracle": navigation.OraclePolicy,
        "random": lambda: RandomPolicy(seed=0, actions=(1, 2, 3)),
    }
    records = []
    for name, make in policies.items():
        out = {}

        def through_env(out=out, make=make):
            out["env"] = navigation.evaluate(make(), episodes, image_size=opts.size)

        def direct(out=out, make=make):
            out["direct"] = evaluate_direct(make(), episodes, image_size=opts.size)

        (env_s, direct_s), (env_cpu, direct_cpu) = best_times([through_env, direct], opts.repeats)
        value, baseline = len(episodes) / env_s, len(episodes) / direct_s
        records.append(
            {
                "name": f"navigate/{name}",
                "value": value,
                "unit": "episodes/s",
                "baseline": baseline,
                "ratio": value / baseline,
                "cpu_ratio": direct_cpu / env_cpu,
                "identical": _same(out["env"], out["direct"]),
                "episodes": len(episodes),
                "size": opts.size,
                "repeats": opts.repeats,
                "mean_steps": float(out["env"].steps.mean()),
                "baseline_method": "the same lock-step rollout on Physics.move_batch and render_views",
                "machine": machine_description(),
                "load_average_1min": os.getloadavg()[0],
            }
        )
    return records
