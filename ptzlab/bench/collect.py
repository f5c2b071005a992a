"""``python -m ptzlab bench collect``: time to collect D_60k (60k transitions with 64x64 frames).

The data set is written to a temporary folder (the real cache is untouched). The baseline in the same
process is the obvious loop: one :class:`ptzlab.world.RoomEnv` stepped one action at a time by the same
exploration policy, rendering each frame on its own; its rate over a short run is extrapolated to 60k.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from ptzlab.runtime import budget, machine_description
from ptzlab.world.env import RoomEnv
from ptzlab.world.explore import DATASETS, STEPS, collect_exploration
from ptzlab.world.physics import FORWARD, TURN_LEFT, TURN_RIGHT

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
            action, remaining = int(rng.choice([FORWARD, TURN_LEFT, TURN_RIGHT])), int(rng.integers(1, 6))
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
    return [
        {"name": f"collect/{name}", "value": seconds, "unit": "s", "baseline": transitions / baseline,
         "ratio": None, "target": TARGET_SECONDS, "transitions": transitions,  # speed-up: see the -rate record
         "baseline_method": "single RoomEnv stepped one action at a time (extrapolated)",
         "machine": machine_description(), "load_average_1min": os.getloadavg()[0]},
        {"name": f"collect/{name}-rate", "value": rate, "unit": "transitions/s", "baseline": baseline,
         "ratio": rate / baseline},
    ]
