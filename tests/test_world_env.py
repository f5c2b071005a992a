"""Physics and the gymnasium-style env: the agent never leaves free space or crosses a wall; API and bad input."""
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.world import ROOM_IDS, BatchRoomEnv, RoomEnv, get_layout, make_env
from ptzlab.world.env import Box, Discrete
from ptzlab.world.physics import FORWARD_METRES, TURN_RADIANS, Physics, wrap_angle
from ptzlab.world.render import render_views
from ptzlab.world.rooms import AGENT_RADIUS, point_segment_distance


def segments_cross(p0, p1, walls):
    """bool (N,): does the move segment p0[i] -> p1[i] (N, 2) properly cross any wall segment (M, 4)?"""
    a, b = p0[:, None, :], p1[:, None, :]
    c, d = walls[None, :, 0:2], walls[None, :, 2:4]
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    d1, d2 = cross(b - a, c - a), cross(b - a, d - a)
    d3, d4 = cross(d - c, a - c), cross(d - c, b - c)
    return ((d1 * d2 < 0) & (d3 * d4 < 0)).any(1)


def move_clearance(p0, p1, walls):
    """float (N,): smallest distance between each move segment and the walls (no crossing assumed)."""
    d = np.minimum(point_segment_distance(p0, walls), point_segment_distance(p1, walls))
    ends = np.concatenate([walls[:, 0:2], walls[:, 2:4]])
    seg = np.concatenate([p0, p1], 1)
    d_ends = point_segment_distance(ends, seg)  # (2M, N) distance of wall endpoints to each move
    return np.minimum(d.min(1), d_ends.min(0))


@pytest.mark.parametrize("room", ROOM_IDS)
def test_ten_thousand_random_actions_never_leave_free_space(room):
    layout = get_layout(room)
    physics = Physics(layout)
    rng = np.random.default_rng(zlib.crc32(room.encode()))
    agents, steps = 100, 100  # 10,000 actions per room
    poses = layout.sample_free_poses(agents, rng)
    collisions = 0
    for _ in range(steps):
        actions = rng.choice([0, 1, 2, 3], size=agents, p=[0.05, 0.65, 0.15, 0.15])
        new, collided = physics.move_batch(poses, actions)
        assert layout.is_free(new[:, :2]).all()
        assert not segments_cross(poses[:, :2], new[:, :2], layout.walls).any()
        moved = np.flatnonzero(actions == 1)
        clearance = move_clearance(poses[moved, :2], new[moved, :2], layout.walls)
        assert (clearance > AGENT_RADIUS - 1e-6).all()
        step = np.hypot(*(new[:, :2] - poses[:, :2]).T)
        assert (step <= FORWARD_METRES + 1e-9).all()
        assert np.allclose(step[~collided & (actions == 1)], FORWARD_METRES)
        assert not collided[actions != 1].any()
        collisions += int(collided.sum())
        poses = new
    assert collisions > 50  # the walk really pushed against walls


def test_blocked_move_stops_at_contact_and_reports_collision():
    layout = get_layout("train-0")
    physics = Physics(layout)
    # face the outer wall x = 0 from 0.3 m away: the move is blocked at distance radius
    pose = np.array([AGENT_RADIUS + 0.1, 1.4, np.pi])
    assert physics.is_free(pose[:2])
    new, collided = physics.move(pose, 1)
    assert collided
    assert new[0] == pytest.approx(AGENT_RADIUS, abs=2e-3) and new[0] > AGENT_RADIUS
    again, collided_again = physics.move(new, 1)
    assert collided_again and np.allclose(again, new, atol=1e-3)


def test_pose_inside_a_wall_raises():
    layout = get_layout("train-0")
    physics = Physics(layout)
    seg = layout.walls[0]
    with pytest.raises(ValueError, match="inside or against a wall"):
        physics.check_pose([(seg[0] + seg[2]) / 2, (seg[1] + seg[3]) / 2, 0.0])
    with pytest.raises(ValueError, match="inside or against a wall"):
        physics.check_pose([*layout.obstacles[0].mean(0), 0.0])
    with pytest.raises(ValueError, match="3 finite numbers"):
        physics.check_pose([1.0, 2.0])
    wall_pose = np.array([(seg[0] + seg[2]) / 2, (seg[1] + seg[3]) / 2, 0.0])
    with pytest.raises(ValueError, match="inside or against a wall"):
        physics.move(wall_pose, 1)
    free = layout.sample_free_poses(3, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"poses \[1\]"):
        physics.move_batch(np.stack([free[0], wall_pose, free[2]]), np.array([1, 2, 3]))


def test_env_reset_step_and_info():
    env = make_env("train-1", image_size=32, seed=0)
    assert isinstance(env, RoomEnv)
    assert isinstance(env.action_space, Discrete) and env.action_space.n == 4
    assert env.observation_space.shape == (32, 32, 3) and env.observation_space.dtype == np.uint8
    obs, info = env.reset(seed=11)
    assert env.observation_space.contains(obs)
    assert set(info) == {"pose", "room", "collided", "step"} and info["room"] == "train-1" and info["step"] == 0
    obs2, info2 = make_env("train-1", image_size=32).reset(seed=11)
    np.testing.assert_array_equal(obs, obs2)
    np.testing.assert_array_equal(info["pose"], info2["pose"])
    np.testing.assert_array_equal(obs, render_views(env.layout, info["pose"][None], 32)[0])
    obs, reward, terminated, truncated, info = env.step(2)
    assert info["pose"][2] == pytest.approx(float(wrap_angle(info2["pose"][2] + TURN_RADIANS)))
    assert reward == 0.0 and not terminated and not truncated and info["step"] == 1
    np.testing.assert_array_equal(env.render(), obs)


def test_stop_terminates_and_stepping_after_it_raises():
    env = make_env("test-0", image_size=16, seed=1)
    env.reset()
    _, _, terminated, truncated, _ = env.step(0)
    assert terminated and not truncated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(1)
    env.reset()
    env.step(1)


def test_truncation_at_max_steps():
    env = RoomEnv("train-2", image_size=16, seed=0, max_steps=3)
    env.reset()
    flags = [env.step(2)[3] for _ in range(3)]
    assert flags == [False, False, True]
    with pytest.raises(RuntimeError):
        env.step(2)


@pytest.mark.parametrize("action", [7, -1, 4, 1.5, 1.0, True, "forward", None, np.array([1])])
def test_actions_outside_discrete4_raise(action):
    env = make_env("train-0", image_size=16, seed=0)
    env.reset()
    with pytest.raises(ValueError, match="Discrete"):
        env.step(action)


def test_numpy_integer_actions_are_accepted():
    env = make_env("train-0", image_size=16, seed=0)
    env.reset()
    for action in (np.int64(2), np.int32(3), np.array(1)):
        env.step(action)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        make_env("train-0", image_size=16).step(1)


def test_set_pose_and_reset_options():
    env = make_env("train-3", image_size=16, seed=0)
    env.reset()
    pose = env.layout.sample_free_poses(1, np.random.default_rng(3))[0]
    obs = env.set_pose(pose)
    np.testing.assert_allclose(env.pose, pose)
    np.testing.assert_array_equal(obs, render_views(env.layout, pose[None], 16)[0])
    seg = env.layout.walls[0]
    wall_pose = [(seg[0] + seg[2]) / 2, (seg[1] + seg[3]) / 2, 0.0]
    with pytest.raises(ValueError, match="inside or against a wall"):
        env.set_pose(wall_pose)
    with pytest.raises(ValueError, match="inside or against a wall"):
        env.reset(options={"pose": wall_pose})
    _, info = env.reset(options={"pose": pose})
    np.testing.assert_allclose(info["pose"], pose)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"goal": pose})


def test_bad_env_arguments_raise():
    with pytest.raises(ValueError, match="unknown room"):
        make_env("train-11")
    with pytest.raises(ValueError, match="image_size"):
        make_env("train-0", image_size=3)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 3), st.integers(0, 2**31 - 1))
def test_spaces_sample_is_contained(n_extra, seed):
    d = Discrete(1 + n_extra, seed=seed)
    assert d.contains(d.sample()) and not d.contains(d.n) and not d.contains(-1) and not d.contains(0.5)
    b = Box(0, 255, (4, 4, 3), np.uint8, seed=seed)
    x = b.sample()
    assert b.contains(x) and not b.contains(x.astype(np.float32)) and not b.contains(x[:2])


def test_batch_env_matches_single_envs():
    rooms = ["train-0", "test-1", "train-0"]
    batch = BatchRoomEnv(rooms, image_size=24, seed=0)
    obs, info = batch.reset()
    assert obs.shape == (3, 24, 24, 3) and info["pose"].shape == (3, 3) and info["room"] == rooms
    singles = [make_env(r, image_size=24) for r in rooms]
    for env, pose in zip(singles, info["pose"]):
        env.reset(options={"pose": pose})
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = rng.integers(1, 4, size=3)
        obs, reward, terminated, truncated, info = batch.step(actions)
        for k, env in enumerate(singles):
            o, _, _, _, i = env.step(int(actions[k]))
            np.testing.assert_array_equal(o, obs[k])
            np.testing.assert_allclose(i["pose"], info["pose"][k])
            assert i["collided"] == info["collided"][k]
    assert reward.shape == (3,) and terminated.dtype == bool


def test_batch_env_stop_requires_reset_of_that_agent():
    batch = BatchRoomEnv("train-4", image_size=16, n=4, seed=0)
    batch.reset()
    _, _, terminated, _, _ = batch.step(np.array([0, 1, 2, 3]))
    assert terminated.tolist() == [True, False, False, False]
    with pytest.raises(RuntimeError, match="reset"):
        batch.step(np.array([1, 1, 1, 1]))
    batch.reset(options={"indices": [0]})
    batch.step(np.array([1, 1, 1, 1]))
    with pytest.raises(ValueError, match="Discrete"):
        batch.step(np.array([1, 7, 1, 1]))
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.array([1, 1]))


@pytest.mark.parametrize("room", ["train-0", "train-6", "test-4"])
def test_numpy_free_space_agrees_with_pymunk_shapes(room):
    """The renderer's/NumPy's notion of free space and pymunk's static shapes describe the same walls."""
    layout = get_layout(room)
    physics = Physics(layout)
    rng = np.random.default_rng(1)
    xmin, ymin, xmax, ymax = layout.bounds
    points = np.stack([rng.uniform(xmin, xmax, 3000), rng.uniform(ymin, ymax, 3000)], 1)
    numpy_free = layout.is_free(points)
    pymunk_free = np.array([physics.space.point_query_nearest(tuple(p), AGENT_RADIUS, physics.agent.filter) is None
                            for p in points])
    inside = ((points[:, 0] > xmin + AGENT_RADIUS) & (points[:, 0] < xmax - AGENT_RADIUS)
              & (points[:, 1] > ymin + AGENT_RADIUS) & (points[:, 1] < ymax - AGENT_RADIUS))
    assert numpy_free.sum() > 1000
    np.testing.assert_array_equal(numpy_free[inside], pymunk_free[inside])
