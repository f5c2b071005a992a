"""Physics and the gymnasium envs: the agent never leaves free space or crosses a wall; gymnasium's API
(check_env, the vector API), the goal env's success rule, one stepping path, bad input."""

import math
import warnings
import zlib

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, VectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.navigation import episodes as nav
from ptzlab.world import (
    ROOM_IDS,
    BatchGoalRoomEnv,
    BatchRoomEnv,
    GoalRoomEnv,
    RoomEnv,
    get_layout,
    make_env,
)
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


def checked_without_warnings(env):
    """Run gymnasium's env checker; return its warnings (the checker reports most problems as warnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize(
    "entry, kwargs",
    [
        ("ptzlab/Room-v0", {"room": "train-1", "image_size": 16}),
        ("ptzlab/Room-v0", {"room": "test-2", "obs_type": "pose"}),
        ("ptzlab/GoalRoom-v0", {"room": "test-0", "image_size": 16}),
        ("ptzlab/GoalRoom-v0", {"room": "train-3", "obs_type": "pose"}),
    ],
)
def test_gymnasium_env_checker_passes(entry, kwargs):
    env = gym.make(
        entry, **kwargs
    ).unwrapped  # made through the registry, so the checker also tests remaking
    assert isinstance(env, RoomEnv) and isinstance(env, gym.Env)
    assert checked_without_warnings(env) == []


def test_env_reset_step_and_info():
    env = make_env("train-1", image_size=32, seed=0)
    assert (
        isinstance(env, RoomEnv)
        and env.metadata["render_modes"] == ["rgb_array"]
        and env.render_mode == "rgb_array"
    )
    assert env.action_space == spaces.Discrete(4)
    assert env.observation_space == spaces.Box(0, 255, (32, 32, 3), np.uint8)
    obs, info = env.reset(seed=11)
    assert env.observation_space.contains(obs)
    assert (
        set(info) == {"pose", "room", "collided", "step"}
        and info["room"] == "train-1"
        and info["step"] == 0
    )
    obs2, info2 = make_env("train-1", image_size=32).reset(seed=11)
    np.testing.assert_array_equal(obs, obs2)
    np.testing.assert_array_equal(info["pose"], info2["pose"])
    np.testing.assert_array_equal(obs, render_views(env.layout, info["pose"][None], 32)[0])
    obs, reward, terminated, truncated, info = env.step(2)
    assert info["pose"][2] == pytest.approx(float(wrap_angle(info2["pose"][2] + TURN_RADIANS)))
    assert reward == 0.0 and not terminated and not truncated and info["step"] == 1
    np.testing.assert_array_equal(env.render(), obs)


def test_seeding_goes_through_np_random():
    env = make_env("train-2", image_size=16)
    first = [env.reset(seed=5)[1]["pose"] for _ in range(2)]
    np.testing.assert_array_equal(first[0], first[1])
    follow = env.reset()[1]["pose"]  # no seed: the generator goes on
    assert not np.array_equal(follow, first[0])
    again = make_env(
        "train-2", image_size=16, seed=5
    )  # a constructor seed is the first reset's seed
    np.testing.assert_array_equal(again.reset()[1]["pose"], first[0])
    np.testing.assert_array_equal(again.reset()[1]["pose"], follow)


def test_pose_observations_render_nothing_until_asked():
    env = RoomEnv("test-1", image_size=16, obs_type="pose", seed=0)
    obs, info = env.reset()
    assert obs.dtype == np.float64 and obs.shape == (3,) and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, info["pose"])
    obs, *_ = env.step(1)
    np.testing.assert_array_equal(env.render(), render_views(env.layout, obs[None], 16)[0])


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
        assert env.step(action)[4]["step"] >= 1


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        make_env("train-0", image_size=16).step(1)


def test_set_pose_and_reset_options():
    env = make_env("train-3", image_size=16, seed=0)
    pose = env.layout.sample_free_poses(1, np.random.default_rng(3))[0]
    obs = env.set_pose(pose)  # before any reset it starts an episode there
    np.testing.assert_allclose(env.pose, pose)
    np.testing.assert_array_equal(obs, render_views(env.layout, pose[None], 16)[0])
    env.step(2)
    obs = env.set_pose(pose)
    np.testing.assert_array_equal(obs, render_views(env.layout, pose[None], 16)[0])
    assert env.step(2)[4]["step"] == 2  # set_pose moves the agent without a new episode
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


def test_headings_are_kept_as_given_or_wrapped():
    env = RoomEnv("train-0", image_size=16, obs_type="pose")
    pose = env.layout.sample_free_poses(1, np.random.default_rng(0))[0]
    for heading in (0.1, -math.pi, math.pi):
        assert env.reset(options={"pose": [pose[0], pose[1], heading]})[0][2] == heading
    assert env.reset(options={"pose": [pose[0], pose[1], 0.1 + 4 * math.pi]})[0][
        2
    ] == pytest.approx(0.1)


def test_bad_env_arguments_raise():
    with pytest.raises(ValueError, match="unknown room"):
        make_env("train-11")
    with pytest.raises(ValueError, match="image_size"):
        make_env("train-0", image_size=3)
    with pytest.raises(ValueError, match="max_steps"):
        make_env("train-0", max_steps=0)
    with pytest.raises(ValueError, match="obs_type"):
        RoomEnv("train-0", obs_type="depth")
    with pytest.raises(ValueError, match="render_mode"):
        GoalRoomEnv("train-0", render_mode="human")
    with pytest.raises(ValueError, match="unknown room"):
        BatchRoomEnv(["train-0", "kitchen"])


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_sampled_observations_and_actions_are_in_their_spaces(seed):
    env = GoalRoomEnv("test-3", image_size=8, seed=seed)
    obs, _ = env.reset()
    assert env.observation_space.contains(obs)
    action = env.action_space.sample()
    assert env.action_space.contains(action)
    assert env.observation_space.contains(env.step(action)[0])


# ---------------------------------------------------------------------------------------- the goal env
def test_goal_env_observes_view_and_goal_view_and_rewards_success():
    env = GoalRoomEnv("test-0", image_size=16)
    assert isinstance(env.observation_space, spaces.Dict) and set(env.observation_space) == {
        "view",
        "goal",
    }
    assert env.max_steps == nav.MAX_STEPS
    goal = env.layout.sample_free_poses(1, np.random.default_rng(1))[0]
    # start two turns to the right of the goal heading, at the goal position: turning left reaches it
    start = np.array([goal[0], goal[1], float(wrap_angle(goal[2] - 2 * TURN_RADIANS))])
    obs, info = env.reset(options={"start": start, "goal": goal})
    np.testing.assert_array_equal(obs["goal"], render_views(env.layout, goal[None], 16)[0])
    np.testing.assert_array_equal(obs["view"], render_views(env.layout, start[None], 16)[0])
    assert not info["success"] and not nav.reached_goal(start, goal)  # 40 degrees off
    obs, reward, terminated, truncated, info = env.step(2)  # 20 degrees off: within 30 degrees
    assert nav.reached_goal(info["pose"], goal)
    assert (reward, terminated, truncated, info["success"]) == (1.0, True, False, True)
    with pytest.raises(RuntimeError, match="ended"):
        env.step(2)


def test_goal_env_stop_is_a_failure_and_the_step_limit_truncates():
    env = GoalRoomEnv("test-1", image_size=8, seed=0, max_steps=3)
    env.reset()
    assert env.step(0)[1:4] == (0.0, True, False)
    env.reset()
    assert [env.step(2)[1:4] for _ in range(3)] == [(0.0, False, False)] * 2 + [(0.0, False, True)]


def test_goal_env_does_not_check_the_pose_after_the_last_allowed_action():
    """The success check comes before each action, so reaching the goal with the last action is not a success."""
    env = GoalRoomEnv("test-0", image_size=8, max_steps=2)
    goal = env.layout.sample_free_poses(1, np.random.default_rng(1))[0]
    start = np.array(
        [goal[0], goal[1], float(wrap_angle(goal[2] + 4 * TURN_RADIANS))]
    )  # 80 degrees left of it
    env.reset(options={"start": start, "goal": goal})
    env.step(3)
    _, reward, terminated, truncated, info = env.step(3)  # now 40 degrees off: still not there
    assert not nav.reached_goal(info["pose"], goal) and truncated
    env.reset(
        options={
            "start": [goal[0], goal[1], float(wrap_angle(goal[2] + 3 * TURN_RADIANS))],
            "goal": goal,
        }
    )
    env.step(3)
    _, reward, terminated, truncated, info = env.step(
        3
    )  # now 20 degrees off, but after the last action
    assert nav.reached_goal(info["pose"], goal)
    assert (reward, terminated, truncated, info["success"]) == (0.0, False, True, False)


def test_goal_env_start_at_the_goal_is_over_at_reset():
    env = GoalRoomEnv("test-2", image_size=8)
    goal = env.layout.sample_free_poses(1, np.random.default_rng(2))[0]
    _, info = env.reset(options={"start": goal, "goal": goal})
    assert info["success"]
    with pytest.raises(RuntimeError, match="ended"):
        env.step(1)
    _, info = env.reset(seed=0)  # drawn start and goal: the start never already passes the check
    assert not info["success"] and not nav.reached_goal(info["pose"], info["goal"])


def test_goal_env_bad_poses_are_named():
    env = GoalRoomEnv("test-0", image_size=8)
    x0, y0, _, _ = env.layout.bounds
    free = env.layout.sample_free_poses(1, np.random.default_rng(0))[0]
    with pytest.raises(ValueError, match="goal pose .* inside or against a wall"):
        env.reset(options={"start": free, "goal": (x0, y0, 0.0)})
    with pytest.raises(ValueError, match="start pose .* inside or against a wall"):
        env.reset(options={"start": (x0, y0, 0.0), "goal": free})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"pose": free})


# ---------------------------------------------------------------------------------------- batched envs
def test_batch_env_follows_the_vector_api():
    batch = BatchRoomEnv(["train-0", "test-1"], image_size=16, n=5, seed=0)
    assert isinstance(batch, VectorEnv) and batch.num_envs == 5
    assert batch.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    assert batch.single_action_space == spaces.Discrete(4)
    assert batch.action_space == spaces.MultiDiscrete([4] * 5)
    assert batch.single_observation_space == spaces.Box(0, 255, (16, 16, 3), np.uint8)
    assert batch.observation_space == spaces.Box(0, 255, (5, 16, 16, 3), np.uint8)
    obs, info = batch.reset(seed=3)
    assert batch.observation_space.contains(obs) and info["room"] == ["train-0", "test-1"] * 2 + [
        "train-0"
    ]
    again, _ = BatchRoomEnv(["train-0", "test-1"], image_size=16, n=5).reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    obs, reward, terminated, truncated, info = batch.step(batch.action_space.sample())
    assert batch.observation_space.contains(obs)
    assert (
        reward.dtype == np.float64
        and reward.shape == (5,)
        and terminated.dtype == truncated.dtype == bool
    )
    assert info["pose"].shape == (5, 3) and info["stepped"].all()
    np.testing.assert_array_equal(batch.render(), obs)
    goal = BatchGoalRoomEnv("test-0", image_size=8, n=3, obs_type="pose")
    assert goal.observation_space == spaces.Dict(
        {"pose": batch_pose_space(goal, 3), "goal": batch_pose_space(goal, 3)}
    )


def batch_pose_space(env, n):
    box = env.single_observation_space["pose"]
    return spaces.Box(np.tile(box.low, (n, 1)), np.tile(box.high, (n, 1)), (n, 3), np.float64)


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


def test_batch_env_steps_exactly_as_the_physics():
    """Poses, collisions and views of a batch walk equal ``move_batch`` and ``render_views`` applied directly."""
    layout = get_layout("train-5")
    physics = Physics(layout)
    rng = np.random.default_rng(4)
    poses = layout.sample_free_poses(6, rng)
    batch = BatchRoomEnv("train-5", image_size=16, n=6, max_steps=100)
    obs, _ = batch.reset(options={"poses": poses})
    for _ in range(30):
        actions = rng.choice([1, 1, 2, 3], size=6)
        poses, collided = physics.move_batch(poses, actions)
        obs, _, _, _, info = batch.step(actions)
        np.testing.assert_array_equal(info["pose"], poses)
        np.testing.assert_array_equal(info["collided"], collided)
    np.testing.assert_array_equal(obs, render_views(layout, poses, 16))


def test_batch_env_ended_agents_stay_put_until_reset():
    batch = BatchRoomEnv("train-4", image_size=16, n=4, seed=0)
    obs0, info0 = batch.reset()
    _, _, terminated, _, info = batch.step(np.array([0, 1, 2, 3]))
    assert terminated.tolist() == [True, False, False, False] and info["stepped"].all()
    obs, reward, terminated, truncated, info = batch.step(np.array([1, 1, 1, 1]))
    assert (
        info["stepped"].tolist() == [False, True, True, True]
        and not terminated[0]
        and not truncated[0]
    )
    assert info["step"].tolist() == [1, 2, 2, 2]
    np.testing.assert_array_equal(info["pose"][0], info0["pose"][0])  # not moved, not re-rendered
    np.testing.assert_array_equal(obs[0], obs0[0])
    _, info = batch.reset(options={"reset_mask": np.array([True, False, False, False])})
    assert info["step"].tolist() == [0, 2, 2, 2]
    assert batch.step(np.array([1, 1, 1, 1]))[4]["stepped"].all()
    with pytest.raises(ValueError, match="Discrete"):
        batch.step(np.array([1, 7, 1, 1]))
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.array([1, 1]))
    with pytest.raises(ValueError, match="reset_mask"):
        batch.reset(options={"reset_mask": [0]})
    with pytest.raises(ValueError, match="reset_mask"):
        batch.reset(options={"reset_mask": np.zeros(4, bool)})
    with pytest.raises(ValueError, match="poses must have shape"):
        batch.reset(options={"poses": np.zeros((2, 3))})
    with pytest.raises(RuntimeError, match="first reset"):
        BatchRoomEnv("train-4", n=2).reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(RuntimeError, match="reset"):
        BatchRoomEnv("train-4", n=2).step(np.array([1, 1]))


def test_batch_goal_env_agrees_with_single_goal_envs():
    episodes = nav.make_episodes(rooms=("test-0", "test-3"), per_room=3, seed=0)
    rooms = [e.room for e in episodes]
    starts = np.array([e.start for e in episodes])
    goals = np.array([e.goal for e in episodes])
    batch = BatchGoalRoomEnv(rooms, image_size=8)
    obs, info = batch.reset(options={"starts": starts, "goals": goals})
    singles = [GoalRoomEnv(r, image_size=8) for r in rooms]
    for k, env in enumerate(singles):
        o, i = env.reset(options={"start": starts[k], "goal": goals[k]})
        np.testing.assert_array_equal(o["goal"], obs["goal"][k])
    policy = nav.OraclePolicy()
    done = np.zeros(len(rooms), bool)
    for _ in range(batch.max_steps):
        actions = policy.act_from_pose(info["pose"], goals)
        obs, reward, terminated, truncated, info = batch.step(actions)
        for k, env in enumerate(singles):
            if not done[k]:
                o, r, te, tr, i = env.step(int(actions[k]))
                np.testing.assert_array_equal(o["view"], obs["view"][k])
                assert (r, te, tr, i["success"]) == (
                    reward[k],
                    terminated[k],
                    truncated[k],
                    info["success"][k],
                )
        done |= terminated | truncated
    assert done.all() and info["success"].any()


@pytest.mark.parametrize("room", ["train-0", "train-6", "test-4"])
def test_numpy_free_space_agrees_with_pymunk_shapes(room):
    """The renderer's/NumPy's notion of free space and pymunk's static shapes describe the same walls."""
    layout = get_layout(room)
    physics = Physics(layout)
    rng = np.random.default_rng(1)
    xmin, ymin, xmax, ymax = layout.bounds
    points = np.stack([rng.uniform(xmin, xmax, 3000), rng.uniform(ymin, ymax, 3000)], 1)
    numpy_free = layout.is_free(points)
    pymunk_free = np.array(
        [
            physics.space.point_query_nearest(tuple(p), AGENT_RADIUS, physics.agent.filter) is None
            for p in points
        ]
    )
    inside = (
        (points[:, 0] > xmin + AGENT_RADIUS)
        & (points[:, 0] < xmax - AGENT_RADIUS)
        & (points[:, 1] > ymin + AGENT_RADIUS)
        & (points[:, 1] < ymax - AGENT_RADIUS)
    )
    assert numpy_free.sum() > 1000
    np.testing.assert_array_equal(numpy_free[inside], pymunk_free[inside])


def test_the_world_owns_the_task_rules_and_imports_nothing_built_on_it():
    """The success rule, step limit, reward and termination live in ``ptzlab.world.task``; no module of
    ``ptzlab.world`` imports ``ptzlab.navigation.episodes`` (or anything else built on the world), so there is no
    import circle; navigation's names for the rules are the task's own objects."""
    import ast
    from pathlib import Path

    from ptzlab.world import env as world_env
    from ptzlab.world import physics, task

    # the layers below the world: base, noise (lesson 1), ptz (lesson 2)
    below = ("ptzlab.world", "ptzlab.base", "ptzlab.noise", "ptzlab.ptz")
    for path in sorted(Path(task.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            )
            for name in names:
                if name.startswith("ptzlab"):
                    assert name.split(".")[:2] in [b.split(".") for b in below], (
                        f"{path.name} imports {name}"
                    )
    assert nav.reached_goal is task.reached_goal and nav.wrap_angle is physics.wrap_angle
    assert (nav.MAX_STEPS, nav.SUCCESS_RADIUS, nav.SUCCESS_ANGLE) == (
        task.MAX_STEPS,
        task.SUCCESS_RADIUS,
        task.SUCCESS_ANGLE,
    )
    assert (
        nav.STEP_LENGTH == FORWARD_METRES and BatchGoalRoomEnv("test-0").max_steps == task.MAX_STEPS
    )
    assert world_env.physics_of(get_layout("test-0")) is physics.physics_of(
        get_layout("test-0")
    )  # one cache


def test_goal_step_outcome_rewards_the_reaching_action_and_ends_at_stop_or_success():
    from ptzlab.world.task import SUCCESS_REWARD, goal_step_outcome

    goal = np.zeros(3)
    at_goal, away = np.array([0.1, 0.0, 0.2]), np.array([2.0, 0.0, 0.0])
    poses = np.stack([at_goal, at_goal, at_goal, away, at_goal])
    goals = np.repeat(goal[None], 5, 0)
    stepped = np.array([True, True, True, True, False])
    actions = np.array([1, 0, 2, 1, 1])
    steps = np.array(
        [3, 3, 50, 3, 3]
    )  # agent 2 took its 50th and last action: its pose is not checked
    success, reward, terminated = goal_step_outcome(stepped, actions, steps, 50, poses, goals)
    assert success.tolist() == [True, False, False, False, False]  # stop at the goal is not success
    assert reward.tolist() == [SUCCESS_REWARD, 0.0, 0.0, 0.0, 0.0] and reward.dtype == np.float64
    assert terminated.tolist() == [True, True, False, False, False]
