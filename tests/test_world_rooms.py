"""Room layouts and textures: fixed by seed, disjoint train/test textures, connected free space, bad input."""

import numpy as np
import pytest
from scipy import ndimage

from ptzlab.world import ROOM_IDS, get_layout
from ptzlab.world import textures as tex
from ptzlab.world.rooms import (
    AGENT_RADIUS,
    FOOTPRINT_LONG,
    FOOTPRINT_SHORT,
    MIN_GAP,
    NEAR_WALL,
    Layout,
    _seed,
    generate_layout,
    point_segment_distance,
    points_in_polygon,
    rooms_of_split,
    split_of,
)


def test_fifteen_layouts_with_walls_doorways_and_obstacles():
    assert len(ROOM_IDS) == 15
    assert rooms_of_split("train") == tuple(f"train-{i}" for i in range(10))
    assert rooms_of_split("test") == tuple(f"test-{i}" for i in range(5))
    for room in ROOM_IDS:
        layout = get_layout(room)
        assert layout.walls.dtype == np.float64 and layout.walls.shape[1] == 4
        assert len(layout.doorways) >= 1
        assert len(layout.obstacles) >= 2
        kinds = set(layout.segment_kind.tolist())
        assert kinds == {"wall", "obstacle"}
        assert (
            layout.wall_colors.shape == (len(layout.walls), 3)
            and layout.wall_colors.dtype == np.uint8
        )
        assert all(t.dtype == np.uint8 and t.ndim == 3 and t.shape[2] == 3 for t in layout.textures)


def test_layouts_are_fixed_by_seed():
    a = get_layout("train-3")
    b = generate_layout("train-3", _seed("train-3"), tex.TRAIN_WALL, a.floor_texture)
    np.testing.assert_array_equal(a.walls, b.walls)
    np.testing.assert_array_equal(a.wall_texture, b.wall_texture)
    assert a.texture_names == b.texture_names
    assert not np.array_equal(get_layout("train-3").walls, get_layout("train-4").walls)


def test_train_and_test_textures_are_disjoint():
    assert not set(tex.TRAIN_WALL) & set(tex.TEST_WALL)
    assert not set(tex.TRAIN_FLOOR) & set(tex.TEST_FLOOR)
    train = {
        n
        for r in rooms_of_split("train")
        for n in get_layout(r).texture_names + (get_layout(r).floor_texture,)
    }
    test = {
        n
        for r in rooms_of_split("test")
        for n in get_layout(r).texture_names + (get_layout(r).floor_texture,)
    }
    assert train and test and not train & test
    photo_train = {tex.PHOTO_SOURCES[n][0] for n in tex.TRAIN_WALL if n in tex.PHOTO_SOURCES}
    photo_test = {tex.PHOTO_SOURCES[n][0] for n in tex.TEST_WALL if n in tex.PHOTO_SOURCES}
    assert not photo_train & photo_test


@pytest.mark.parametrize("room", ROOM_IDS)
def test_free_space_is_one_connected_region(room):
    """Doorways connect every room: the free grid (agent radius) is one 4-connected component."""
    layout = get_layout(room)
    spacing = 0.05
    xmin, ymin, xmax, ymax = layout.bounds
    xs = np.arange(xmin + spacing / 2, xmax, spacing)
    ys = np.arange(ymin + spacing / 2, ymax, spacing)
    grid = np.stack(np.meshgrid(xs, ys), -1)
    free = layout.is_free(grid)
    labels, count = ndimage.label(free)
    sizes = np.bincount(labels.ravel())[1:]
    assert count == 1, f"{room}: free space split into {count} parts {sorted(sizes)[-3:]}"


def _largest_open_disc(layout, with_obstacles: bool, spacing: float = 0.05) -> float:
    """Diameter in metres of the largest disc (centred on a grid point) that touches no wall, and with
    ``with_obstacles`` no obstacle either."""
    xmin, ymin, xmax, ymax = layout.bounds
    xs = np.arange(xmin + spacing / 2, xmax, spacing)
    ys = np.arange(ymin + spacing / 2, ymax, spacing)
    pts = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    segs = layout.walls if with_obstacles else layout.walls[layout.segment_kind == "wall"]
    d = point_segment_distance(pts, segs).min(1)
    if with_obstacles:
        for poly in layout.obstacles:
            d[points_in_polygon(pts, poly)] = 0.0
    return 2 * float(d.max())


@pytest.mark.parametrize("room", ROOM_IDS)
def test_layouts_are_home_scale_with_an_open_room(room):
    """A footprint in the generator's ranges and an open room >= 5 m across (walls only), whose middle
    obstacles leave open: a disc >= 3 m across touches nothing (>= 4 m in the test layouts)."""
    layout = get_layout(room)
    xmin, ymin, xmax, ymax = layout.bounds
    long, short = max(xmax - xmin, ymax - ymin), min(xmax - xmin, ymax - ymin)
    assert (
        FOOTPRINT_LONG[0] <= long <= FOOTPRINT_LONG[1]
        and FOOTPRINT_SHORT[0] <= short <= FOOTPRINT_SHORT[1]
    )
    assert _largest_open_disc(layout, with_obstacles=False) >= 5.0
    assert _largest_open_disc(layout, with_obstacles=True) >= (
        4.0 if room.startswith("test") else 3.0
    )


@pytest.mark.parametrize("room", ROOM_IDS)
def test_obstacles_stand_by_the_walls_with_clearance(room):
    layout = get_layout(room)
    walls = layout.walls[layout.segment_kind == "wall"]
    assert 5 <= len(layout.obstacles) <= 10
    for i, poly in enumerate(layout.obstacles):
        assert (
            point_segment_distance(poly.mean(0)[None], walls).min() <= NEAR_WALL + 1e-9
        )  # not mid-room
        assert point_segment_distance(poly, walls).min() >= MIN_GAP - 1e-9
        for other in layout.obstacles[i + 1 :]:
            assert (
                point_segment_distance(
                    poly, np.concatenate([other, np.roll(other, -1, 0)], 1)
                ).min()
                >= MIN_GAP - 1e-9
            )
    doors = layout.doorways
    assert 1 <= len(doors) <= 5


def test_is_free_rejects_walls_obstacles_and_outside():
    layout = get_layout("train-0")
    seg = layout.walls[0]
    on_wall = (seg[:2] + seg[2:]) / 2
    poly = layout.obstacles[0]
    inside_obstacle = poly.mean(0)
    outside = np.array([layout.bounds[2] + 1.0, 1.0])
    free = layout.sample_free_poses(50, np.random.default_rng(0))[:, :2]
    result = layout.is_free(np.concatenate([[on_wall, inside_obstacle, outside], free]))
    assert not result[:3].any()
    assert result[3:].all()
    assert (point_segment_distance(free, layout.walls).min(1) > AGENT_RADIUS).all()


def test_sample_free_poses_are_free_and_seeded():
    layout = get_layout("test-1")
    a = layout.sample_free_poses(200, np.random.default_rng(5))
    b = layout.sample_free_poses(200, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (200, 3)
    assert layout.is_free(a[:, :2]).all()
    assert (a[:, 2] >= -np.pi).all() and (a[:, 2] < np.pi).all()


def _square(side):
    return np.array(
        [[0, 0, side, 0], [side, 0, side, side], [side, side, 0, side], [0, side, 0, 0]], float
    )


def test_layout_without_free_space_raises():
    texture = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="no free space"):
        Layout(
            "tiny",
            _square(0.3),
            np.zeros(4, int),
            [texture],
            ("x",),
            np.array(["wall"] * 4),
            (0, 0, 0.3, 0.3),
        )


def test_malformed_layouts_raise():
    texture = np.zeros((8, 8, 3), np.uint8)
    kinds = np.array(["wall"] * 4)
    with pytest.raises(ValueError, match="walls"):
        Layout("bad", np.zeros((4, 3)), np.zeros(4, int), [texture], ("x",), kinds, (0, 0, 3, 3))
    with pytest.raises(ValueError, match="wall_texture"):
        Layout("bad", _square(3), np.full(4, 2), [texture], ("x",), kinds, (0, 0, 3, 3))
    with pytest.raises(ValueError, match="segment_kind"):
        Layout(
            "bad",
            _square(3),
            np.zeros(4, int),
            [texture],
            ("x",),
            np.array(["door"] * 4),
            (0, 0, 3, 3),
        )


def test_unknown_room_and_split_raise():
    with pytest.raises(ValueError, match="unknown room"):
        get_layout("train-10")
    with pytest.raises(ValueError, match="unknown room"):
        split_of("kitchen")
    with pytest.raises(ValueError, match="split"):
        rooms_of_split("val")


def test_textures_load_and_match_their_derivation():
    for name in tex.TRAIN_WALL + tex.TEST_WALL + tex.TRAIN_FLOOR + tex.TEST_FLOOR + (tex.CEILING,):
        t = tex.load_texture(name)
        assert t.shape == (tex.TEXTURE_SIZE, tex.TEXTURE_SIZE, 3) and t.dtype == np.uint8
        assert t.std() > 5, f"texture {name} is flat"
    # the committed PNG is what photo_tile derives from skimage.data (up to PNG-exact bytes)
    diff = np.abs(tex.load_texture("brick").astype(int) - tex.photo_tile("brick").astype(int))
    assert diff.max() <= 1


def test_missing_or_unreadable_texture_file_raises(tmp_path):
    with pytest.raises(tex.TextureError, match="missing"):
        tex.read_texture_file(tmp_path / "nope.png")
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"this is not a png")
    with pytest.raises(tex.TextureError, match="unreadable"):
        tex.read_texture_file(garbage)
    with pytest.raises(tex.TextureError, match="unknown texture"):
        tex.load_texture("velvet")
    assert issubclass(tex.TextureError, FileNotFoundError) and issubclass(
        tex.TextureError, ValueError
    )


def test_missing_texture_asset_is_reported_when_loading(tmp_path, monkeypatch):
    from ptzlab.base import data_paths

    monkeypatch.setattr(data_paths, "search_roots", lambda: [("an empty data folder", tmp_path)])
    tex._cached.cache_clear()
    try:
        with pytest.raises(
            tex.TextureError,
            match="textures/brick.png is missing .*python -m ptzlab.world.textures",
        ):
            tex.load_texture("brick")
    finally:
        monkeypatch.undo()
        tex._cached.cache_clear()
    assert tex.load_texture("brick").shape == (tex.TEXTURE_SIZE, tex.TEXTURE_SIZE, 3)


# ------------------------------------------------------------------------------------- noise rooms
def test_a_noise_room_carries_only_generated_noise():
    from ptzlab.noise import fields as noise
    from ptzlab.world.noise_rooms import (
        check_noise_only,
        layout_seed,
        noise_layout,
        texture_provenance,
    )
    from ptzlab.world.render import render_views

    layout = noise_layout("noise-train-0")
    provenance = texture_provenance(layout)
    assert set(provenance) == {str(n) for n in layout.texture_names} | {
        layout.floor_texture,
        layout.ceiling_texture,
    }
    assert all(where.startswith("noise:") for where in provenance.values())
    for name, pixels in zip(layout.texture_names, layout.textures):
        kind, seed = tex.parse_noise_texture(name)
        np.testing.assert_array_equal(
            pixels, noise.generate(kind, 1, pixels.shape[0], seed=seed)[0]
        )
    assert layout_seed("noise-train-0") not in {_seed(r) for r in ROOM_IDS}
    assert not np.array_equal(layout.walls, noise_layout("noise-val-0").walls)
    check_noise_only(layout)
    views = render_views(layout, layout.sample_free_poses(2, np.random.default_rng(0)), 32)
    assert views.shape == (2, 32, 32, 3) and views.std() > 10


def test_the_noise_guard_refuses_photos_patterns_and_false_noise_names():
    import dataclasses

    from ptzlab.world.noise_rooms import NotNoiseError, check_noise_only, noise_layout

    layout = noise_layout("noise-train-1")
    with pytest.raises(NotNoiseError, match="not generated noise"):
        check_noise_only(get_layout("train-0"))  # photos and patterns
    with pytest.raises(NotNoiseError, match="ceiling"):
        check_noise_only(dataclasses.replace(layout, ceiling_texture=tex.CEILING))
    with pytest.raises(NotNoiseError, match="floor_parquet"):
        check_noise_only(dataclasses.replace(layout, floor_texture="floor_parquet"))
    photo = [tex.load_texture("stripes_v")] + list(layout.textures[1:])
    with pytest.raises(NotNoiseError, match="pixels of texture"):
        check_noise_only(dataclasses.replace(layout, textures=photo))
    assert (
        tex.parse_noise_texture("noise/gaussian/3") is None
        and tex.parse_noise_texture("noise/perlin/x") is None
    )
    with pytest.raises(tex.TextureError, match="kind must be one of"):
        tex.noise_texture_name("photo", 1)
    with pytest.raises(ValueError, match="noise room id"):
        noise_layout("train-0")
