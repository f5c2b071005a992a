"""``python -m ptzlab bench collect``: time to collect D_60k (60k transitions with 64x64 frames).

The data set is written to a temporary folder (the real cache is untouched). Two baselines in the same
process:

* for the whole collection, the obvious loop: one :class:`ptzlab.world.RoomEnv` stepped one action at a
  time by the same exploration policy, rendering each frame on its own; its rate over a short run is
  extrapolated to 60k (records ``collect/<name>`` and ``collect/<name>-rate``);
* for the exploration walk alone, :func:`explore_direct`, the same batched walk written straight on
  ``Physics.move_batch`` instead of through the batched env; both walk the data set's starts with the same
  seeds, interleaved, best of five, and the record ``collect/<name>-explore`` says whether they gave
  identical poses, actions and collisions (the ratio is what stepping through the env costs; ``cpu_ratio``
  compares this process's CPU time, steadier on a shared machine).
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from ptzlab.base.runtime import budget, machine_description
from ptzlab.bench import best_times
from ptzlab.world.env import RoomEnv
from ptzlab.world.explore import (
    DATASETS,
    SPLITS,
    STEPS,
    collect_exploration,
    exploration_seed,
    explore,
)
from ptzlab.world.physics import FORWARD, TURN_LEFT, TURN_RIGHT, Physics
from ptzlab.world.rooms import get_layout

TARGET_SECONDS = 120.0


def sequential_rate(transitions: int, image_size: int = 64, seed: int = 0) -> float:
    """Transitions/s of a single-env, one-step-at-a-time exploration loop (the baseline)."""
    rng = np.random.default_rng(seed)
    env = RoomEnv("train-0", image_size=image_size, seed=seed, max_steps=STEPS)
    frames = []
    start = time.perf_counter()
    done, action, remaining = 0, FORWARD, 0
    obs, info = env.reset()
    frames.append(obs)
    while done < transitions:
        if remaining == 0:
            action, remaining = (
                int(rng.choice([FORWARD, TURN_LEFT, TURN_RIGHT])),
                int(rng.integers(1, 6)),
            )
        obs, _, _, truncated, info = env.step(action)
        frames.append(obs)
        remaining -= 1
        if info["collided"]:
            action, remaining = int(rng.choice([TURN_LEFT, TURN_RIGHT])), int(rng.integers(5, 13))
        done += 1
        if truncated:
            obs, info = env.reset()
            frames.append(obs)
    return done / (time.perf_counter() - start)


def explore_direct(
    physics: Physics, starts, steps: int = STEPS, rng: np.random.Generator | None = None
):
    """The exploration walk on the physics directly (the baseline of :func:`ptzlab.world.explore.explore`).

    Same policy and random draws; returns poses float64 (E, steps + 1, 3), actions int64 (E, steps),
    collided bool (E, steps).
    """
    rng = np.random.default_rng() if rng is None else rng
    starts = np.asarray(starts, np.float64)
    n = len(starts)
    poses = np.zeros((n, steps + 1, 3))
    poses[:, 0] = [physics.check_pose(p) for p in starts]
    actions = np.zeros((n, steps), np.int64)
    collided = np.zeros((n, steps), bool)
    current = np.zeros(n, np.int64)
    remaining = np.zeros(n, np.int64)
    for t in range(steps):
        fresh = remaining == 0
        k = int(fresh.sum())
        current[fresh] = rng.choice(np.array([FORWARD, TURN_LEFT, TURN_RIGHT]), size=k)
        remaining[fresh] = rng.integers(1, 6, size=k)
        actions[:, t] = current
        poses[:, t + 1], collided[:, t] = physics.move_batch(poses[:, t], current)
        remaining -= 1
        hit = collided[:, t]
        m = int(hit.sum())
        current[hit] = rng.choice(np.array([TURN_LEFT, TURN_RIGHT]), size=m)
        remaining[hit] = rng.integers(5, 13, size=m)
    return poses, actions, collided


def walk_dataset(name: str, walk) -> list:
    """``walk(physics, starts, STEPS, rng)`` over every (split, room) group of data set ``name``, drawing
    starts and seeds as :func:`ptzlab.world.explore.collect_exploration` does; returns the outputs."""
    out = []
    for split in SPLITS:
        for room, count in DATASETS[name][split]:
            layout = get_layout(room)
            rng = np.random.default_rng(exploration_seed(name, split, room))
            out.append(walk(Physics(layout), layout.sample_free_poses(count, rng), STEPS, rng))
    return out


def run(args) -> list[dict]:
    """Records ``collect/60k`` (seconds, target <= 120) and ``collect/60k-rate`` (transitions/s vs baseline)."""
    name = budget("60k", "2k")
    transitions = sum(count for split in DATASETS[name].values() for _, count in split) * STEPS
    with tempfile.TemporaryDirectory(prefix="ptzlab-bench-collect-") as root:
        start = time.perf_counter()
        collect_exploration(name, 64, root=root, progress=False)
        seconds = time.perf_counter() - start
    baseline = sequential_rate(budget(2000, 200))
    rate = transitions / seconds
    walks = {}
    (env_s, direct_s), (env_cpu, direct_cpu) = best_times(
        [
            lambda: walks.__setitem__("env", walk_dataset(name, explore)),
            lambda: walks.__setitem__("direct", walk_dataset(name, explore_direct)),
        ],
        budget(5, 1),
    )
    identical = all(
        np.array_equal(a, b)
        for got, want in zip(walks["env"], walks["direct"])
        for a, b in zip(got, want)
    )
    return [
        {
            "name": f"collect/{name}",
            "value": seconds,
            "unit": "s",
            "baseline": transitions / baseline,
            "ratio": None,
            "target": TARGET_SECONDS,
            "transitions": transitions,  # speed-up: see the -rate record
            "baseline_method": "single RoomEnv stepped one action at a time (extrapolated)",
            "machine": machine_description(),
            "load_average_1min": os.getloadavg()[0],
        },
        {
            "name": f"collect/{name}-rate",
            "value": rate,
            "unit": "transitions/s",
            "baseline": baseline,
            "ratio": rate / baseline,
        },
        {
            "name": f"collect/{name}-explore",
            "value": transitions / env_s,
            "unit": "transitions/s",
            "baseline": transitions / direct_s,
            "ratio": direct_s / env_s,
            "cpu_ratio": direct_cpu / env_cpu,
            "identical": identical,
            "baseline_method": "the same batched exploration walk on Physics.move_batch (no env), best of "
            f"{budget(5, 1)}",
        },
    ]
