"""Physics.check_pose returns a checked copy and never changes the caller's array."""

import numpy as np

from ptzlab.world import get_layout
from ptzlab.world.physics import Physics


def test_check_pose_wraps_a_copy():
    layout = get_layout("train-0")
    pose = layout.sample_free_poses(1, np.random.default_rng(0))[0].copy()
    pose[2] = 3 * np.pi  # outside [-pi, pi]
    before = pose.copy()
    checked = Physics(layout).check_pose(pose)
    assert np.array_equal(pose, before)
    assert -np.pi <= checked[2] <= np.pi and np.isclose(np.cos(checked[2]), np.cos(before[2]))
