"""The navigation protocol: episodes, the success check, Wilson intervals, oracle / random / stopping policies."""

import math

import numpy as np
import pytest
import torch

from ptzlab.bench.navigate import evaluate_direct
from ptzlab.navigation import episodes as nav
from ptzlab.navigation.policy import RandomPolicy
from ptzlab.world.physics import Physics, physics_of
from ptzlab.world.rooms import get_layout


@pytest.fixture(scope="module")
def episodes():
    return nav.make_episodes(per_room=6, seed=0)


def test_wilson_interval_known_values():
    lo, hi = nav.wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)
    assert nav.wilson_interval(0, 10)[0] == pytest.approx(0.0) and nav.wilson_interval(10, 10)[
        1
    ] == pytest.approx(1.0)
    lo, hi = nav.wilson_interval(129, 150)
    assert lo < 129 / 150 < hi
    with pytest.raises(ValueError, match="successes"):
        nav.wilson_interval(11, 10)


def test_reached_goal_needs_position_and_heading():
    goal = np.array([1.0, 2.0, math.radians(179)])
    assert nav.reached_goal([1.3, 2.3, math.radians(-170)], goal)  # 0.42 m, 11 deg across the wrap
    assert not nav.reached_goal([1.0, 2.0, math.radians(140)], goal)  # right place, 39 deg off
    assert not nav.reached_goal([1.0, 2.6, goal[2]], goal)  # right heading, 0.6 m away
    poses = np.array([[1.0, 2.0, goal[2]], [5.0, 5.0, goal[2]]])
    assert nav.reached_goal(poses, goal).tolist() == [True, False]
    with pytest.raises(ValueError, match="heading"):
        nav.reached_goal([1.0, 2.0], goal)


def test_episodes_follow_the_protocol(episodes):
    assert len(episodes) == 5 * 6
    assert [e.room for e in episodes[:6]] == ["test-0"] * 6
    again = nav.make_episodes(per_room=6, seed=0)
    assert [(e.start, e.goal) for e in again] == [(e.start, e.goal) for e in episodes]
    other = nav.make_episodes(per_room=6, seed=1)
    assert [e.goal for e in other] != [e.goal for e in episodes]
    for e in episodes:
        d = math.hypot(e.goal[0] - e.start[0], e.goal[1] - e.start[1])
        assert d == pytest.approx(1.5, abs=0.01)  # 5 forward steps
        # the start lies behind the goal along the goal heading
        bearing = math.atan2(e.goal[1] - e.start[1], e.goal[0] - e.start[0])
        assert abs(nav.wrap_angle(bearing - e.goal[2])) < 0.01
        nav.check_goal_pose(e.room, e.goal)
    headings = np.array([nav.wrap_angle(e.start[2] - e.goal[2]) for e in episodes])
    assert headings.std() > 1.0  # start headings are random, not the goal heading


def test_every_episode_obeys_the_task_rule_and_the_rejections_are_counted():
    from ptzlab.world.ptz_geometry import start_facing_zoom

    episodes, stats = nav.make_episodes(return_stats=True)
    assert len(episodes) == 150
    clear = np.concatenate(
        [nav.goal_clearance(r, [e.goal for e in episodes if e.room == r]) for r in nav.TEST_ROOMS]
    )
    assert (clear >= nav.GOAL_CLEARANCE_M).all()  # the goal view looks into open space
    np.testing.assert_allclose(stats.clearance, clear, atol=1e-6)
    assert (
        start_facing_zoom(episodes) >= 0.5
    ).all()  # a crop of the start view at the protocol's zoom
    for e in (
        episodes
    ):  # 5 collision-free forward steps from the start, facing the goal heading, reach it
        phys = physics_of(get_layout(e.room))
        end, collided = nav._walk_forward(
            phys, (e.start[0], e.start[1], e.goal[2]), nav.FORWARD_STEPS
        )
        assert not collided and math.hypot(*(end[:2] - np.array(e.goal[:2]))) < 1e-6
    summary = stats.summary()
    assert summary["accepted"] == 150 and set(stats.draws) == set(nav.TEST_ROOMS)
    assert summary["draws"] == 150 + sum(summary["rejected"].values())
    assert (
        set(summary["rejected"]) == set(nav.REJECT_REASONS) and summary["rejected"]["clearance"] > 0
    )
    again, stats_again = nav.make_episodes(return_stats=True)  # fixed by the seed
    assert (
        again == episodes
        and stats_again.draws == stats.draws
        and stats_again.rejected == stats.rejected
    )
    assert nav.make_episodes(per_room=30, seed=0) == episodes
    with pytest.raises(ValueError, match="clearance"):
        nav.make_episodes(per_room=1, clearance=-1.0)


def test_oracle_succeeds_and_random_policy_is_near_the_bottom(episodes):
    oracle = nav.evaluate(nav.OraclePolicy(), episodes).summary()
    assert oracle["success"] >= 0.9 and oracle["spl"] >= 0.85
    assert oracle["ci95"][0] <= oracle["success"] <= oracle["ci95"][1]
    random = nav.evaluate(RandomPolicy(seed=0), episodes, image_size=16).summary()
    assert random["success"] <= 0.2
    assert random["episodes"] == len(episodes) and set(random["per_room"]) == set(nav.TEST_ROOMS)


class StopAt:
    """Stops at step ``k`` (turns left before): far from the goal, so never a success."""

    crop_size = 16

    def __init__(self, k):
        self.k = k

    def reset(self, batch):
        self.t = 0

    def act(self, obs, goal, prev):
        assert obs.shape == goal.shape == (len(prev), 16, 16, 3) and obs.dtype == np.uint8
        self.t += 1
        return np.full(len(obs), 0 if self.t > self.k else 2)


def test_an_early_stop_far_from_the_goal_is_a_failure(episodes):
    res = nav.evaluate(StopAt(2), episodes)
    assert not res.success.any() and res.stopped.all()
    assert (res.steps == 3).all() and (res.spl == 0).all()
    assert (res.actions[:, :3] == [2, 2, 0]).all() and (res.actions[:, 3:] == -1).all()


def test_episode_ends_at_the_first_pose_that_passes_the_check(episodes):
    res = nav.evaluate(nav.OraclePolicy(), episodes[:6])
    assert res.success.any()
    for i in np.flatnonzero(res.success):
        k = int(res.steps[i])
        assert nav.reached_goal(res.poses[i, k], episodes[i].goal)
        assert not nav.reached_goal(res.poses[i, :k], episodes[i].goal).any()
        assert (res.actions[i, k:] == -1).all()


@pytest.mark.parametrize(
    "make",
    [
        nav.OraclePolicy,
        lambda: RandomPolicy(seed=3),
        lambda: RandomPolicy(seed=4, actions=(1, 2, 3)),
    ],
)
def test_evaluate_through_the_env_equals_the_rollout_on_the_physics(episodes, make):
    """Stepping through the env changes nothing: the same per-episode results as the direct physics loop."""
    res = nav.evaluate(make(), episodes, image_size=16)
    direct = evaluate_direct(make(), episodes, image_size=16)
    for key, value in direct.items():
        np.testing.assert_array_equal(getattr(res, key), value, err_msg=key)


def test_recorded_poses_and_path_lengths_replay_on_the_physics(episodes):
    res = nav.evaluate(RandomPolicy(seed=2, actions=(1, 2, 3)), episodes[:12], image_size=16)
    assert (
        res.success.dtype == bool
        and res.steps.dtype == np.int64
        and res.path_length.dtype == np.float64
    )
    for i, e in enumerate(episodes[:12]):
        phys = Physics(get_layout(e.room))
        pose, path = np.array(e.start), 0.0
        np.testing.assert_array_equal(res.poses[i, 0], pose)
        for t in range(res.steps[i]):
            new, _ = phys.move(pose, int(res.actions[i, t]))
            path += math.hypot(new[0] - pose[0], new[1] - pose[1])
            pose = new
            np.testing.assert_allclose(res.poses[i, t + 1], pose, atol=1e-12)
        assert res.path_length[i] == pytest.approx(path, abs=1e-9)
        assert (
            res.poses[i, res.steps[i] :] == res.poses[i, res.steps[i]]
        ).all()  # the end pose repeats


def test_a_start_that_already_passes_the_check_succeeds_with_no_action(episodes):
    e = episodes[0]
    at_goal = nav.Episode(e.room, e.goal, e.goal)
    res = nav.evaluate(nav.OraclePolicy(), [at_goal, e])
    assert (
        res.success[0] and res.steps[0] == 0 and (res.actions[0] == -1).all() and res.spl[0] == 1.0
    )
    assert res.steps[1] > 0


def test_goal_inside_a_wall_is_an_error():
    from ptzlab.world.rooms import get_layout

    x0, y0, _, _ = get_layout("test-0").bounds
    bad = nav.Episode("test-0", (x0 + 1.0, y0 + 1.0, 0.0), (x0, y0, 0.0))
    with pytest.raises(ValueError, match="goal pose"):
        nav.evaluate(nav.OraclePolicy(), [bad])
    with pytest.raises(ValueError, match="goal pose"):
        nav.check_goal_pose("test-0", (x0, y0, 0.0))
    free = nav.make_episodes(rooms=("test-0",), per_room=1)[0].goal
    with pytest.raises(ValueError, match="start pose"):
        nav.evaluate(nav.OraclePolicy(), [nav.Episode("test-0", (x0, y0, 0.0), free)])


class Jumper:
    """Returns an action outside Discrete(4)."""

    def reset(self, batch):
        pass

    def act(self, obs, goal, prev):
        return np.full(len(obs), 5)


def test_bad_arguments(episodes):
    with pytest.raises(ValueError, match="at least one"):
        nav.evaluate(nav.OraclePolicy(), [])
    with pytest.raises(ValueError, match="max_steps"):
        nav.evaluate(nav.OraclePolicy(), episodes, max_steps=0)
    with pytest.raises(ValueError, match="outside 0..3"):
        nav.evaluate(Jumper(), episodes[:2], image_size=8)
    with pytest.raises(ValueError, match="per_room"):
        nav.make_episodes(per_room=0)


def test_a_learnt_policy_runs_through_the_protocol(episodes):
    from ptzlab.navigation.policy import PTZPolicy
    from ptzlab.ptz.models import PTZEncoder

    torch.manual_seed(0)
    policy = PTZPolicy(PTZEncoder(width=4, crop_size=16), hidden_size=16)
    res = nav.evaluate(policy, episodes[:4], max_steps=5)
    assert res.poses.shape == (4, 6, 3) and res.actions.shape == (4, 5)
    assert ((res.steps >= 1) & (res.steps <= 5)).all()


def test_rollout_replay_renders_the_path_and_draws(episodes):
    from ptzlab.ptz.models import PTZEncoder

    res = nav.evaluate(nav.OraclePolicy(), episodes[:2])
    frames, goal = nav.rollout_views(res, 0, image_size=16)
    assert frames.shape == (res.steps[0] + 1, 16, 16, 3) and goal.shape == (16, 16, 3)
    if res.success[0]:  # the last frame is taken at the goal pose: it looks like the goal view
        assert (
            np.abs(frames[-1].astype(int) - goal).mean()
            < np.abs(frames[0].astype(int) - goal).mean()
        )
    fig = nav.plot_rollout(
        res, 0, encoder=PTZEncoder(width=4, crop_size=16).eval(), image_size=16, max_frames=4
    )
    assert len(fig.axes) == 5
    with pytest.raises(ValueError, match="index"):
        nav.rollout_views(res, 5)
