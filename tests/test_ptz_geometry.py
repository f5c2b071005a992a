"""The geometric (p, t, z) of two poses, the three-rule controller, and the oracle-PTZ navigation ceiling."""

import math

import numpy as np
import pytest

from ptzlab.navigation.episodes import GOAL_CLEARANCE_M, evaluate, make_episodes
from ptzlab.navigation.rules import EncoderRulePolicy, OraclePTZPolicy, PTZRule
from ptzlab.ptz.models import PTZEncoder
from ptzlab.world.ptz_geometry import (
    exploration_ptz,
    goal_wall_points,
    start_facing_zoom,
    true_ptz,
)
from ptzlab.world.rooms import get_layout


@pytest.fixture(scope="module")
def scene():
    """A test room, one navigation goal in it and its wall point."""
    episode = make_episodes(rooms=("test-0",), per_room=1, seed=3)[0]
    layout = get_layout("test-0")
    goal = np.array([episode.goal])
    return layout, goal, goal_wall_points(layout, goal)


def turned(pose, degrees):
    return pose + np.array([[0.0, 0.0, math.radians(degrees)]])


def test_the_goal_pose_sees_itself_centred_at_zoom_one(scene):
    layout, goal, _ = scene
    np.testing.assert_allclose(true_ptz(layout, goal, goal), [[0.5, 0.5, 1.0]], atol=1e-9)


def test_a_turn_shifts_the_goal_by_tan_of_the_angle(scene):
    layout, goal, _ = scene
    shift = math.tan(math.radians(20)) / 2
    left, right = (
        true_ptz(layout, turned(goal, 20), goal),
        true_ptz(layout, turned(goal, -20), goal),
    )
    np.testing.assert_allclose(
        left, [[0.5 + shift, 0.5, 1.0]], atol=1e-6
    )  # turned left: goal to the right
    np.testing.assert_allclose(right, [[0.5 - shift, 0.5, 1.0]], atol=1e-6)
    np.testing.assert_array_equal(
        true_ptz(layout, turned(goal, 180), goal), [[0, 0, 0]]
    )  # behind: no overlap


def test_stepping_back_zooms_out_and_min_zoom_cuts_far_goals(scene):
    layout, goal, wall = scene
    depth = float(np.hypot(*(wall[0] - goal[0, :2])))
    back = goal.copy()
    back[0, :2] -= 1.5 * np.array([math.cos(goal[0, 2]), math.sin(goal[0, 2])])
    z = depth / (depth + 1.5)
    np.testing.assert_allclose(true_ptz(layout, back, goal), [[0.5, 0.5, z]], atol=1e-6)
    np.testing.assert_array_equal(true_ptz(layout, back, goal, min_zoom=z + 0.01), [[0, 0, 0]])


def test_a_wall_in_between_hides_the_goal(scene):
    layout, goal, wall = scene
    x0, y0, x1, y1 = layout.bounds
    outside = np.array(
        [[x0 - 3.0, wall[0, 1], 0.0]]
    )  # west of the room, looking east at the wall point
    assert true_ptz(layout, outside, goal)[0, 2] == 0


def test_exploration_ptz_matches_the_policy_feature_layout(scene):
    _, goal, _ = scene
    left = turned(goal, 20)
    split = {"poses": np.stack([goal[0], left[0], left[0]])[None], "rooms": ["test-0"]}
    feats = exploration_ptz(split, max_offset=2)
    assert feats.shape == (1, 3, 2, 3) and feats.dtype.is_floating_point
    shift = (
        math.tan(math.radians(20)) / 2
    )  # frame t+1 turned left: its centre lies left of frame t's
    np.testing.assert_allclose(feats[0, 0, 0], [0.5 - shift, 0.5, 1.0], atol=1e-5)
    np.testing.assert_allclose(feats[0, 0, 1], [0.5 - shift, 0.5, 1.0], atol=1e-5)
    np.testing.assert_allclose(feats[0, 1, 0], [0.5, 0.5, 1.0], atol=1e-5)
    assert not feats[0, 2].any() and not feats[0, 1, 1].any()  # goals past the last frame
    with pytest.raises(ValueError, match="rooms"):
        exploration_ptz({"poses": split["poses"], "rooms": []})


def test_bad_input(scene):
    layout, goal, _ = scene
    with pytest.raises(ValueError, match="min_zoom"):
        true_ptz(layout, goal, goal, min_zoom=1.5)
    with pytest.raises(ValueError, match="same shape"):
        true_ptz(layout, np.repeat(goal, 2, 0), goal)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        PTZRule().actions(np.zeros(3))
    with pytest.raises(ValueError, match="band"):
        PTZRule(band=0.6)


def test_rule_searches_steers_and_walks():
    ptz = [[0, 0, 0], [0.3, 0.5, 1.0], [0.7, 0.5, 1.0], [0.5, 0.5, 0.6], [0.45, 0.4, 0.3]]
    np.testing.assert_array_equal(PTZRule().actions(ptz), [2, 2, 3, 1, 1])


def test_rule_search_forward_walks_on_unseen_goals_at_the_given_rate():
    actions = PTZRule(search_forward=0.3, seed=1).actions(np.zeros((4000, 3)))
    assert set(actions.tolist()) == {1, 2} and abs((actions == 1).mean() - 0.3) < 0.03
    seen = PTZRule(search_forward=1.0).actions([[0.3, 0.5, 1.0], [0.5, 0.5, 0.7]])
    np.testing.assert_array_equal(seen, [2, 1])  # only unseen goals are affected
    with pytest.raises(ValueError, match="search_forward"):
        PTZRule(search_forward=1.5)


def test_oracle_ptz_navigates_and_the_task_rule_keeps_goals_inside_the_protocols_zoom_range():
    episodes = make_episodes(per_room=6, seed=1)
    wide = evaluate(OraclePTZPolicy(episodes, min_zoom=0.0), episodes).summary()["success"]
    protocol = evaluate(OraclePTZPolicy(episodes, min_zoom=0.5), episodes).summary()["success"]
    assert wide >= 0.85 and protocol >= 0.85  # 0.99 both on the 150 Figure 4 episodes
    assert protocol >= wide - 0.05
    # without the task rule, goals facing a near wall look like "no overlap" from the start
    loose = make_episodes(per_room=6, seed=1, clearance=0.0)
    wide = evaluate(OraclePTZPolicy(loose, min_zoom=0.0), loose).summary()["success"]
    protocol = evaluate(OraclePTZPolicy(loose, min_zoom=0.5), loose).summary()["success"]
    assert wide >= 0.85 and protocol <= wide - 0.3
    with pytest.raises(ValueError, match="built for 30 episodes"):
        OraclePTZPolicy(episodes).reset(4)


def test_start_facing_zoom_is_the_goal_depth_over_the_start_depth():
    episodes = make_episodes(per_room=4, seed=2)
    z = start_facing_zoom(episodes)
    assert z.shape == (len(episodes),) and (z >= 0.5).all() and (z < 1).all()
    for e, zi in zip(episodes, z):
        wall = goal_wall_points(get_layout(e.room), np.array([e.goal]))[0]
        depth = float(np.hypot(*(wall - np.array(e.goal[:2]))))
        assert depth >= GOAL_CLEARANCE_M - 1e-4
        assert zi == pytest.approx(depth / (depth + 1.5), abs=1e-3)
    loose = start_facing_zoom(make_episodes(per_room=10, seed=2, clearance=0.0))
    assert (loose < 0.5).any()  # goals facing a near wall: what the task rule removes


def test_encoder_rule_policy_acts_on_views():
    policy = EncoderRulePolicy(PTZEncoder(width=4, crop_size=32))
    views = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    policy.reset(3)
    actions = policy.act(views, views[::-1], np.full(3, -1))
    assert actions.shape == (3,) and set(actions.tolist()) <= {1, 2, 3}


def test_episode_helpers_match_true_ptz_room_by_room():
    from ptzlab.navigation.episodes import make_episodes
    from ptzlab.world.ptz_geometry import episodes_ptz, goal_in_view_at_start, start_facing_zoom

    episodes = make_episodes(per_room=2)
    starts = np.array([e.start for e in episodes])
    by_hand = np.array(
        [
            true_ptz(get_layout(e.room), np.array([e.start]), np.array([e.goal]), 0.5)[0]
            for e in episodes
        ]
    )
    np.testing.assert_allclose(episodes_ptz(episodes, starts, 0.5), by_hand)
    assert (goal_in_view_at_start(episodes) == (by_hand[:, 2] > 0)).all()
    assert (start_facing_zoom(episodes) >= 0.5).all()  # the task rule
