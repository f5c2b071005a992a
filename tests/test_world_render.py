"""The raycaster: deterministic, agrees with per-ray pymunk queries, and obeys the pinhole geometry."""

import numpy as np
import pytest

from ptzlab.bench.render import render_views_per_ray
from ptzlab.world import ROOM_IDS, get_layout
from ptzlab.world.render import FAR, cast_rays, render_views
from ptzlab.world.rooms import Layout
from ptzlab.world.views import room_views

S = 64
RED, BLUE = (220, 30, 30), (30, 30, 220)


def panel_room() -> Layout:
    """A 10 m square room (blue walls) with one free-standing red panel from (6, 5) to (6, 6)."""
    walls = np.array(
        [[0, 0, 10, 0], [10, 0, 10, 10], [10, 10, 0, 10], [0, 10, 0, 0], [6, 5, 6, 6]], float
    )
    textures = [np.full((64, 64, 3), BLUE, np.uint8), np.full((64, 64, 3), RED, np.uint8)]
    return Layout(
        "panel",
        walls,
        np.array([0, 0, 0, 0, 1]),
        textures,
        ("blue", "red"),
        np.array(["wall"] * 5),
        (0, 0, 10, 10),
    )


def red_columns(image: np.ndarray) -> np.ndarray:
    """Columns whose middle-row pixel is red-dominated."""
    mid = image[S // 2].astype(int)
    return np.flatnonzero((mid[:, 0] > 2 * mid[:, 1:].max(1)) & (mid[:, 0] > 20))


def column_of_bearing(bearing: float) -> float:
    """Continuous column where a point at ``bearing`` (radians CCW from the heading) projects (FOV 90°)."""
    return (1 - np.tan(bearing)) * S / 2 - 0.5


def test_render_shapes_and_determinism():
    layout = get_layout("train-2")
    poses = layout.sample_free_poses(17, np.random.default_rng(0))
    a = render_views(layout, poses, S)
    b = render_views(layout, poses, S)
    assert a.shape == (17, S, S, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    # batching does not change a frame
    np.testing.assert_array_equal(render_views(layout, poses[5:6], S)[0], a[5])
    assert a.std() > 10


@pytest.mark.parametrize("room", ["train-0", "train-7", "test-3"])
def test_vectorised_renderer_matches_per_ray_pymunk(room):
    layout = get_layout(room)
    poses = layout.sample_free_poses(6, np.random.default_rng(1))
    fast = render_views(layout, poses, 32)
    slow = render_views_per_ray(layout, poses, 32)
    assert (fast == slow).all(-1).mean() > 0.995


@pytest.mark.parametrize("room", ROOM_IDS)
def test_every_ray_hits_a_wall_at_a_finite_depth(room):
    layout = get_layout(room)
    poses = layout.sample_free_poses(40, np.random.default_rng(2))
    depth, seg, u = cast_rays(layout, poses, S)
    assert np.isfinite(depth).all() and (depth < FAR).all() and (depth > 0).all()
    assert ((u >= 0) & (u <= 1)).all()
    assert ((seg >= 0) & (seg < len(layout.walls))).all()


def test_panel_columns_follow_the_pinhole_projection():
    layout = panel_room()
    pose = np.array([[2.0, 5.0, 0.0]])
    cols = red_columns(render_views(layout, pose, S)[0])
    # panel ends at bearings atan(1/4) (left end) and 0 (right end)
    assert abs(cols.min() - column_of_bearing(np.arctan2(1, 4))) <= 1
    assert abs(cols.max() - column_of_bearing(0.0)) <= 1


def test_pure_turn_shifts_the_image_horizontally_by_the_tan_projection():
    layout = panel_room()
    turn = np.radians(20)
    before = red_columns(render_views(layout, np.array([[2.0, 5.0, 0.0]]), S)[0])
    after = red_columns(render_views(layout, np.array([[2.0, 5.0, turn]]), S)[0])
    # turning left moves the content right, by the tan-projection (not a constant number of columns)
    expected_left = column_of_bearing(np.arctan2(1, 4) - turn)
    expected_right = column_of_bearing(-turn)
    assert abs(after.min() - expected_left) <= 1
    assert abs(after.max() - expected_right) <= 1
    shift_left_edge = after.min() - before.min()
    shift_right_edge = after.max() - before.max()
    assert shift_left_edge > 8 and shift_right_edge > shift_left_edge  # periphery stretches more
    # the shape of the panel's middle row is unchanged apart from the shift, and no red elsewhere
    assert len(after) == len(np.arange(after.min(), after.max() + 1))


def test_moving_forward_towards_a_wall_enlarges_it():
    """0.3 m forward from 4.0 m to 3.7 m: the panel grows about 4.0/3.7 in width and height (a zoom)."""
    layout = panel_room()
    size = 128
    near = render_views(layout, np.array([[2.3, 5.5, 0.0]]), size)[0]
    far = render_views(layout, np.array([[2.0, 5.5, 0.0]]), size)[0]
    red = lambda img: (
        (img[..., 0].astype(int) > 2 * img[..., 1:].astype(int).max(-1)) & (img[..., 0] > 20)
    )
    w_far, w_near = red(far)[size // 2].sum(), red(near)[size // 2].sum()
    h_far, h_near = red(far)[:, size // 2].sum(), red(near)[:, size // 2].sum()
    assert w_near > w_far and h_near > h_far
    assert h_far == pytest.approx(2.5 / 4.0 * size / 2, abs=1)  # wall height / depth * focal length
    assert h_near / h_far == pytest.approx(4.0 / 3.7, abs=0.04)
    assert w_near / w_far == pytest.approx(4.0 / 3.7, abs=0.08)


def test_bad_render_inputs_raise():
    layout = get_layout("train-0")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        render_views(layout, np.zeros(3), S)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        render_views(layout, np.zeros((2, 2)), S)
    with pytest.raises(ValueError, match="finite"):
        render_views(layout, np.array([[1.0, np.nan, 0.0]]), S)
    with pytest.raises(ValueError, match="size"):
        render_views(layout, np.array([[1.0, 1.0, 0.0]]), 4)
    with pytest.raises(ValueError, match="Layout"):
        render_views("train-0", np.array([[1.0, 1.0, 0.0]]), S)


def test_room_views_are_seeded_and_split_by_rooms():
    a = room_views("train", 12, 32, seed=3)
    b = room_views("train", 12, 32, seed=3)
    c = room_views("train", 12, 32, seed=4)
    t = room_views("test", 5, 32, seed=3)
    assert a.shape == (12, 32, 32, 3) and a.dtype == np.uint8 and t.shape == (5, 32, 32, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert room_views("test", 0, 32).shape == (0, 32, 32, 3)
    with pytest.raises(ValueError, match="split"):
        room_views("val", 3, 32)
    with pytest.raises(ValueError, match="count"):
        room_views("train", -1, 32)


def test_chunking_does_not_change_frames(monkeypatch):
    """Scratch buffers are reused across chunks, including a short last chunk: same frames as one chunk."""
    import ptzlab.world.render as render

    layout = get_layout("test-4")
    poses = layout.sample_free_poses(23, np.random.default_rng(9))
    whole = render_views(layout, poses, 24)
    monkeypatch.setattr(
        render, "_CHUNK_RAY_SEGMENTS", 24 * len(layout.walls) * 5
    )  # chunks of 5 frames
    np.testing.assert_array_equal(render_views(layout, poses, 24), whole)


@pytest.mark.parametrize("size", [8192, 4, 64.5, "64"])
def test_image_size_outside_the_renderers_range_is_named_up_front(size):
    from ptzlab.world.env import make_env
    from ptzlab.world.render import MAX_IMAGE_SIZE

    with pytest.raises(
        ValueError, match=rf"image_size must be an integer in \[8, {MAX_IMAGE_SIZE}\]"
    ):
        make_env("train-0", image_size=size)
