"""``python -m ptzlab bench motion_pairs``: motion pairs (two views and their label) per second, batched
against one pair at a time.

The batched path is :func:`ptzlab.data.motion_pairs.render_motion_pairs` (poses drawn and labelled per room in
arrays, every view of a room in one raycast call). The baseline makes the same pairs' views and labels one
pair per call (two one-view renders and one ``true_ptz``), as a loop over pairs would. Both run in this
process, in one noise room, at the classroom crop size 64.
"""

from __future__ import annotations

import os

import numpy as np

from ptzlab.base.runtime import machine_description
from ptzlab.bench import rate
from ptzlab.data.motion_pairs import motion_poses, render_motion_pairs
from ptzlab.world.noise_rooms import noise_layout
from ptzlab.world.ptz_geometry import true_ptz
from ptzlab.world.render import render_views

CROP = 64


def pairs_one_at_a_time(layout, poses: np.ndarray, goals: np.ndarray) -> list:
    """The baseline: each pair's two views and its label, one pair per call."""
    return [
        (
            render_views(layout, p[None], CROP),
            render_views(layout, g[None], CROP),
            true_ptz(layout, p[None], g[None], 0.5),
        )
        for p, g in zip(poses, goals)
    ]


def run(args) -> list[dict]:
    """Record ``motion_pairs`` (pairs/s at crop 64, batched vs one pair at a time)."""
    seconds = args.seconds if getattr(args, "seconds", None) else 3.0
    layout = noise_layout("noise-val-0")
    poses, goals, *_ = motion_poses(layout, 48, 16, np.random.default_rng(0))
    batch = 512
    fast = rate(lambda: render_motion_pairs([layout], batch, CROP, seed=1), batch, seconds)
    slow = rate(lambda: pairs_one_at_a_time(layout, poses, goals), len(poses), seconds / 2)
    return [
        {
            "name": "motion_pairs",
            "value": fast,
            "unit": "pairs/s",
            "baseline": slow,
            "ratio": fast / slow,
            "crop": CROP,
            "batch": batch,
            "machine": machine_description(),
            "load_average_1min": os.getloadavg()[0],
            "baseline_method": "two one-view renders and one true_ptz per pair (labels of the baseline's "
            "pairs only; the batched path also draws and filters its poses)",
        }
    ]
