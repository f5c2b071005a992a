"""Motion pairs: poses that move like the agent, labels from the geometry, the protocol's input format."""

import numpy as np
import pytest
import torch

from ptzlab.data.motion_pairs import (
    MAX_STEPS,
    MAX_TURNS,
    MotionPairs,
    MotionPairSampler,
    certainly_out_of_view,
    motion_poses,
    render_motion_pairs,
    render_start_pairs,
)
from ptzlab.world.noise_rooms import check_noise_only, noise_layout
from ptzlab.world.physics import FORWARD_METRES, TURN_RADIANS, wrap_angle
from ptzlab.world.ptz_geometry import true_ptz


@pytest.fixture(scope="module")
def room():
    return noise_layout("noise-val-0")


def test_goal_poses_are_forward_steps_and_turns_of_the_current_pose(room):
    rng = np.random.default_rng(0)
    poses, goals, ptz, steps, turns = motion_poses(room, 200, 0, rng)
    assert steps.min() >= 0 and steps.max() <= MAX_STEPS and np.abs(turns).max() <= MAX_TURNS
    assert (
        len(set(steps.tolist())) == MAX_STEPS + 1 and len(set(turns.tolist())) == 2 * MAX_TURNS + 1
    )
    ahead = np.hypot(*(goals[:, :2] - poses[:, :2]).T)
    np.testing.assert_allclose(ahead, steps * FORWARD_METRES, atol=1e-9)
    np.testing.assert_allclose(
        wrap_angle(goals[:, 2] - poses[:, 2] - turns * TURN_RADIANS), 0, atol=1e-9
    )
    assert room.is_free(goals[:, :2]).all()


def test_labels_are_the_geometry_at_the_protocol_zoom_or_certainly_out_of_view(room):
    rng = np.random.default_rng(1)
    poses, goals, ptz, steps, turns = motion_poses(room, 150, 50, rng)
    overlap = ptz[:, 2] > 0
    np.testing.assert_allclose(ptz[overlap], true_ptz(room, poses, goals, 0.5)[overlap], atol=1e-6)
    assert ptz[overlap, 2].min() >= 0.5
    assert (ptz[~overlap] == 0).all() and certainly_out_of_view(
        room, poses[~overlap], goals[~overlap]
    ).all()
    assert (steps[150:] == -1).all() and not overlap[150:].any()  # facing-away pairs: never in view
    assert overlap[:150].mean() > 0.8  # most moves keep the goal in view


def test_a_goal_straight_ahead_is_centred_and_zoomed_in(room):
    facing, behind = render_start_pairs([room], 10, 32, seed=2)
    np.testing.assert_allclose(facing.ptz[:, :2], 0.5, atol=1e-6)
    assert (facing.ptz[:, 2] >= 0.5).all() and (facing.ptz[:, 2] < 1).all()
    assert (behind.ptz == 0).all() and len(behind) == 10


def test_rendered_pairs_are_seeded_and_the_sampler_feeds_the_protocol_input():
    layouts = [noise_layout("noise-val-1"), noise_layout("noise-val-2")]
    a = render_motion_pairs(layouts, 60, 32, seed=4, check=check_noise_only)
    b = render_motion_pairs(layouts, 60, 32, seed=4)
    assert len(a) == 60 and a.current.shape == (60, 32, 32, 3) and a.current.dtype == np.uint8
    np.testing.assert_array_equal(a.current, b.current)
    np.testing.assert_array_equal(a.ptz, b.ptz)
    assert 0.1 < (~a.overlap).mean() < 0.5
    sampler = MotionPairSampler(a)
    gen = torch.Generator().manual_seed(0)
    x, y = sampler.sample(64, 1.0, gen)
    assert (
        x.shape == (64, 6, 32, 32) and x.dtype == torch.float32 and -1 <= x.min() and x.max() <= 1
    )
    assert (y[:, 2] > 0).all()  # stage 1: overlap pairs only
    _, y = sampler.sample(600, 2 / 3, gen)
    assert 0.25 < (y[:, 2] == 0).float().mean() < 0.42
    _, y = MotionPairSampler(a, nonoverlap_share=0.5).sample(600, 2 / 3, gen)
    assert 0.42 < (y[:, 2] == 0).float().mean() < 0.58


def test_bad_pairs_are_refused():
    views = np.zeros((4, 16, 16, 3), np.uint8)
    ok = dict(
        current=views,
        goal=views,
        ptz=np.zeros((4, 3), np.float32),
        steps=np.zeros(4, np.int8),
        turns=np.zeros(4, np.int8),
    )
    with pytest.raises(ValueError, match="ptz must be float32"):
        MotionPairs(**{**ok, "ptz": np.zeros((4, 3))})
    with pytest.raises(ValueError, match=r"labels must lie in \[0, 1\]"):
        MotionPairs(**{**ok, "ptz": np.full((4, 3), 2, np.float32)})
    with pytest.raises(ValueError, match="no overlap pair"):
        MotionPairSampler(MotionPairs(**ok))
    with pytest.raises(ValueError, match="away_share"):
        render_motion_pairs([noise_layout("noise-val-0")], 4, 16, away_share=1.0)


def test_the_motion_pairs_bench_line_is_well_formed():
    import types

    from ptzlab import bench
    from ptzlab.bench import motion_pairs as bench_motion

    (record,) = bench_motion.run(types.SimpleNamespace(seconds=0.05))
    assert (
        record["name"] == "motion_pairs"
        and record["unit"] == "pairs/s"
        and "motion_pairs" in bench.BENCHES
    )
    assert record["value"] > 0 and record["ratio"] == pytest.approx(
        record["value"] / record["baseline"]
    )
    assert "pairs/s" in bench.format_record(record)


def test_loss_table_row_b_scores_every_encoder_row_on_start_facing_goals_and_goals_behind(tmp_path):
    from ptzlab.navigation import episodes as navigation
    from ptzlab.paper.fig4.losses import behind_poses, encoder_rows
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    torch.manual_seed(0)
    for row in ("all_noise", "noise_rooms"):
        save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / f"ptz_{row}.pt")
    episodes = navigation.make_episodes(per_room=2, seed=0)
    away, out_of_view = behind_poses(episodes)
    facing = np.array([e.goal[2] for e in episodes])
    np.testing.assert_allclose(np.abs(wrap_angle(away[:, 2] - facing)), np.pi, atol=1e-9)
    assert out_of_view.mean() > 0.5
    rows = encoder_rows(episodes, tmp_path)
    assert list(rows) == ["all_noise", "noise_rooms"]  # Table 1's order, only the files present
    for r in rows.values():
        assert r["behind_pairs"] == out_of_view.sum() and 0 <= r["behind_nonoverlap_success"] <= 1
        assert 0 <= r["overlap_iou"] <= 1 and r["visible"] == len(episodes)


def test_loss_table_row_b_is_remeasured_when_an_encoder_row_is_added_or_replaced(tmp_path):
    """A new encoder file (say ``ptz_rooms_motion.pt``, trained after the table) makes fig4's row (b)
    stale; the same files leave it alone."""
    from ptzlab.navigation import episodes as navigation
    from ptzlab.paper.fig4.losses import encoder_row_files, stale_encoder_rows
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    torch.manual_seed(0)
    save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / "ptz_all_noise.pt")
    episodes = navigation.make_episodes(per_room=1, seed=0)
    losses = {"encoder_rows": {}, "encoder_row_files": {}}
    fresh = stale_encoder_rows(losses, episodes, tmp_path)
    assert list(fresh["encoder_rows"]) == ["all_noise"] and fresh[
        "encoder_row_files"
    ] == encoder_row_files(tmp_path)
    assert stale_encoder_rows({**losses, **fresh}, episodes, tmp_path) is None
    save_encoder(PTZEncoder(width=4, crop_size=16), tmp_path / "ptz_rooms_motion.pt")
    again = stale_encoder_rows({**losses, **fresh}, episodes, tmp_path)
    assert list(again["encoder_rows"]) == ["all_noise", "rooms_motion"]
    assert (
        stale_encoder_rows({}, episodes, tmp_path) is None
    )  # no table yet: the full recompute makes it
