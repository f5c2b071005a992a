"""Top-down maps, the drive widget's logic, the Meshcat scene description and the PTZ-motion geometry."""

from __future__ import annotations

import base64
import re
import types

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import umsgpack  # noqa: E402  (meshcat's msgpack, to read the exported scene)
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from ptzlab.viz import drive_widget, meshcat_view, ptz_motion, topdown  # noqa: E402


def square_room(side=4.0, with_box=True):
    """A side x side room (4 walls) with an optional 0.6 m box obstacle (4 segments) near a corner."""
    walls = [[0, 0, side, 0], [side, 0, side, side], [side, side, 0, side], [0, side, 0, 0]]
    kind = ["wall"] * 4
    if with_box:
        walls += [
            [0.5, 0.5, 1.1, 0.5],
            [1.1, 0.5, 1.1, 1.1],
            [1.1, 1.1, 0.5, 1.1],
            [0.5, 1.1, 0.5, 0.5],
        ]
        kind += ["obstacle"] * 4
    colors = np.tile(np.array([[200, 30, 30]], np.uint8), (len(walls), 1))
    return types.SimpleNamespace(
        walls=np.array(walls, float),
        wall_colors=colors,
        segment_kind=np.array(kind),
        bounds=(0.0, 0.0, side, side),
        room_id="square",
    )


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def env():
    from ptzlab.world import make_env

    return make_env("train-0", image_size=32, seed=0)


# ---- top-down map -----------------------------------------------------------------------------------


def _collection(ax, gid):
    found = [c for c in ax.collections if c.get_gid() == gid]
    assert len(found) == 1, f"expected one {gid!r} collection, found {len(found)}"
    return found[0]


def test_topdown_draws_one_line_per_wall_and_obstacle_segment():
    room = square_room()
    ax = topdown.plot_topdown(
        room, pose=(2, 2, 0.5), trajectory=[(1.5, 2, 0), (2, 2, 0.5)], goal=(3, 3, 1.0)
    )
    assert len(_collection(ax, "walls").get_segments()) == 4
    assert len(_collection(ax, "obstacles").get_segments()) == 4
    np.testing.assert_allclose(_collection(ax, "walls").get_segments()[1], [[4, 0], [4, 4]])
    gids = {a.get_gid() for a in ax.patches} | {ln.get_gid() for ln in ax.lines}
    assert {"agent", "view_cone", "trajectory", "goal", "heading"} <= gids
    path = next(ln for ln in ax.lines if ln.get_gid() == "trajectory")
    np.testing.assert_allclose(path.get_xydata(), [[1.5, 2], [2, 2]])
    assert ax.get_title() == "square"


def test_topdown_real_layout_counts_match_segment_kinds():
    from ptzlab.world.rooms import get_layout

    layout = get_layout("test-1")
    ax = topdown.plot_topdown(layout)
    kinds = np.asarray(layout.segment_kind)
    assert len(_collection(ax, "walls").get_segments()) == int((kinds == "wall").sum())
    assert len(_collection(ax, "obstacles").get_segments()) == int((kinds == "obstacle").sum())
    assert not [p for p in ax.patches if p.get_gid() == "agent"]


def test_view_cone_is_clipped_by_the_wall_ahead():
    room = square_room(with_box=False)
    cone = topdown.view_cone(room, (2, 2, 0.0), fov_deg=90, rays=11)
    assert cone.shape == (12, 2)
    np.testing.assert_allclose(cone[0], [2, 2])
    np.testing.assert_allclose(cone[1:, 0], 4.0, atol=1e-9)  # every ray ends on the wall x = 4
    angles = np.radians(np.linspace(45, -45, 11))  # left edge first, evenly in angle
    np.testing.assert_allclose(cone[1:, 1], 2 + 2 * np.tan(angles), atol=1e-9)
    limited = topdown.view_cone(room, (2, 2, 0.0), fov_deg=90, view_range=1.0)
    assert np.hypot(*(limited[1:] - [2, 2]).T).max() <= 1.0 + 1e-9


def test_ray_distances_hits_nearest_segment_and_misses_return_far():
    walls = np.array([[1, -1, 1, 1], [3, -1, 3, 1]], float)
    d = topdown.ray_distances(walls, (0, 0), [0.0, np.pi, np.pi / 4], far=50.0)
    np.testing.assert_allclose(d, [1.0, 50.0, np.sqrt(2)], atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 3.999), st.floats(0, 3.999)), min_size=1, max_size=40))
def test_coverage_grid_counts_every_pose_in_its_cell(points):
    room = square_room(with_box=False)
    counts, extent = topdown.coverage_grid(room, np.array(points), cell=0.5)
    assert counts.shape == (8, 8) and extent == (0.0, 4.0, 0.0, 4.0)
    assert counts.sum() == len(points)
    x, y = points[0]
    assert counts[int(y / 0.5), int(x / 0.5)] >= 1


def test_coverage_fraction_and_plot():
    from ptzlab.world.rooms import get_layout

    layout = get_layout("train-0")
    poses = layout.sample_free_poses(400, np.random.default_rng(0)).reshape(8, 50, 3)
    frac = topdown.coverage_fraction(layout, poses)
    assert 0.0 < frac < 1.0
    assert topdown.coverage_fraction(layout, poses[:1, :1]) < frac
    ax = topdown.plot_coverage(layout, poses)
    assert [im for im in ax.images if im.get_gid() == "coverage"]
    assert "free cells visited" in ax.get_title()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(trajectory=np.zeros((3, 4))), "trajectory"),
        (dict(goal=(1.0,)), "goal"),
        (dict(pose=(1.0, np.nan, 0.0)), "pose"),
    ],
)
def test_topdown_rejects_bad_inputs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        topdown.plot_topdown(square_room(), **kwargs)


def test_layout_validation_names_the_problem():
    bad = square_room()
    bad.walls = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"\(M, 4\)"):
        topdown.plot_topdown(bad)
    bad = square_room()
    bad.bounds = (0, 0, -1, 4)
    with pytest.raises(ValueError, match="bounds"):
        topdown.plot_topdown(bad)
    with pytest.raises(ValueError, match="cell"):
        topdown.coverage_grid(square_room(), np.zeros((2, 3)), cell=0)


# ---- drive widget logic --------------------------------------------------------------------------------


def test_drive_step_forward_turns_and_reset(env):
    state = drive_widget.start_drive(env, seed=0, pose=(6.0, 1.2, 0.0))  # 4 m of open floor ahead
    assert state.steps == 0 and state.trajectory.shape == (1, 3) and state.last_action == "reset"
    left = drive_widget.drive_step(state, "left")
    np.testing.assert_allclose(left.pose, [6.0, 1.2, np.radians(20)], atol=1e-9)
    right = drive_widget.drive_step(left, 3)
    np.testing.assert_allclose(right.pose, [6.0, 1.2, 0.0], atol=1e-9)
    fwd = drive_widget.drive_step(right, "forward")
    np.testing.assert_allclose(fwd.pose, [6.3, 1.2, 0.0], atol=1e-9)
    assert fwd.steps == 3 and fwd.trajectory.shape == (4, 3) and not fwd.collided
    assert fwd.obs.shape == (32, 32, 3) and fwd.obs.dtype == np.uint8
    assert not np.array_equal(fwd.obs, state.obs)
    fresh = drive_widget.drive_step(fwd, "reset")
    assert fresh.steps == 0 and fresh.trajectory.shape == (1, 3) and fresh.collisions == 0


def test_drive_step_counts_collisions_and_refuses_stale_or_finished_states(env):
    from ptzlab.world import make_env

    state = drive_widget.start_drive(
        env, pose=(2.0, 1.2, -np.pi / 2)
    )  # facing the wall y = 0, 1.2 m away
    for _ in range(6):
        state = drive_widget.drive_step(state, "forward")
    assert state.collisions >= 1 and state.pose[1] > 0.2 - 1e-9
    state = drive_widget.drive_step(state, "forward")
    assert state.collided and "blocked" in state.message
    older = state
    drive_widget.drive_step(older, "left")  # the env moves on
    with pytest.raises(ValueError, match="stale"):
        drive_widget.drive_step(older, "left")
    with pytest.raises(ValueError, match="unknown action"):
        drive_widget.drive_step(drive_widget.start_drive(env, seed=1), "jump")
    with pytest.raises(ValueError, match="0..3"):
        drive_widget.parse_action(7)
    short = make_env("train-0", image_size=16, seed=0, max_steps=1)
    done = drive_widget.drive_step(drive_widget.start_drive(short, seed=0), "left")
    assert done.done and "episode over" in done.message
    with pytest.raises(RuntimeError, match="reset"):
        drive_widget.drive_step(done, "forward")
    assert not drive_widget.drive_step(done, "reset").done


def test_render_panels_are_png_images(env):
    state = drive_widget.start_drive(env, seed=0)
    panels = drive_widget.render_panels(state, view_scale=2)
    assert panels["view"][:8] == b"\x89PNG\r\n\x1a\n" and panels["map"][:8] == b"\x89PNG\r\n\x1a\n"
    assert panels["status"].startswith("reset: x=")
    with pytest.raises(ValueError, match="uint8"):
        drive_widget.image_png(np.zeros((4, 4), np.uint8))


def test_drive_widget_buttons_step_the_env_and_update_meshcat(env):
    widget = drive_widget.DriveWidget(env, seed=3, meshcat="static")
    try:
        before = widget.state.pose.copy()
        first_map = widget.map.value
        widget.buttons["turn_left"].click()  # the real on_click callback
        assert widget.state.steps == 1
        np.testing.assert_allclose(widget.state.pose[2], before[2] + np.radians(20), atol=1e-9)
        assert widget.map.value != first_map and "srcdoc" in widget.meshcat_view.value
        np.testing.assert_allclose(
            widget.scene.node("ptzlab/agent").transform, meshcat_view.pose_matrix(widget.state.pose)
        )
        proc = widget.scene.visualizer.window.server_proc
    finally:
        widget.close()
    assert proc.poll() is not None


def test_drive_widget_keeps_working_after_later_cells_move_the_notebooks_env():
    from ptzlab.world import make_env

    env = make_env("train-0", image_size=16, seed=0)
    widget = drive_widget.DriveWidget(env, seed=0, meshcat=None)
    assert (
        widget.env is not env
        and widget.env.room == env.room
        and widget.env.image_size == env.image_size
    )
    start = widget.state.pose.copy()
    # what notebook 04's later cells do to `env` after Run All
    state = drive_widget.start_drive(env, pose=(6.0, 1.2, 0.0))
    for action in ["forward", "forward", "left", "forward"]:
        state = drive_widget.drive_step(state, action)
    env.set_pose((2.5, 2.0, -np.pi / 2))
    env.step(1)
    np.testing.assert_allclose(widget.env.pose, start)  # the widget's env did not move
    widget.buttons["turn_left"].click()  # the button's own handler
    assert widget.error is None and widget.state.steps == 1
    np.testing.assert_allclose(widget.state.pose[2], start[2] + np.radians(20), atol=1e-9)
    assert widget.status.value.startswith("turn_left: x=") and "step 1" in widget.status.value


def test_drive_widget_shows_an_error_in_its_status_line_and_keeps_its_state():
    from ptzlab.world import make_env

    widget = drive_widget.DriveWidget("train-0", seed=0, meshcat=None)
    before = widget.state
    widget.env.set_pose((6.0, 1.2, 0.0))  # someone moves the widget's own env
    widget.press("forward")  # must not raise
    assert isinstance(widget.error, ValueError) and widget.state is before
    assert widget.status.value.startswith("error: ValueError: stale state")
    widget.press("jump")
    assert widget.status.value.startswith("error: ValueError: unknown action 'jump'")
    widget.buttons["reset"].click()  # reset always recovers
    assert widget.error is None and widget.status.value.startswith("reset: x=")
    finished = drive_widget.DriveWidget(
        make_env("train-0", image_size=16, max_steps=1), seed=0, meshcat=None
    )
    finished.press("left")
    assert finished.state.done and finished.buttons["forward"].disabled
    finished.press("forward")  # a move after the episode ended
    assert finished.status.value.startswith("error: RuntimeError: the episode has ended")
    with pytest.raises(ValueError, match="room environment"):
        drive_widget.own_env(object())


def test_drive_widget_live_and_without_meshcat(env):
    live = drive_widget.DriveWidget(env, seed=0, meshcat="live")
    try:
        assert 'src="http://127.0.0.1:' in live.meshcat_view.value and live.scene.server_running
        live.press("forward")
        np.testing.assert_allclose(
            live.scene.node("ptzlab/agent").transform, meshcat_view.pose_matrix(live.state.pose)
        )
    finally:
        live.close()
    assert not live.scene.server_running
    plain = drive_widget.DriveWidget(env, seed=0, meshcat=None)
    assert plain.scene is None and len(plain.widget.children[2].children) == 2
    with pytest.raises(ValueError, match="meshcat"):
        drive_widget.DriveWidget(env, meshcat="3d")


def test_drive_widget_fits_a_column_and_its_display_carries_a_snapshot(env):
    from ptzlab.viz.static_widget import SNAPSHOT_CLASS, WIDGET_VIEW_MIME

    widget = drive_widget.DriveWidget(env, seed=0, meshcat="static", view_scale=4)
    try:
        side = 4 * env.observation_space.shape[0]
        assert (widget.view.width, widget.view.height) == (
            str(side),
            str(side),
        )  # true size, not stretched
        assert widget.view.layout.height == "auto" and widget.view.layout.align_self == "flex-start"
        assert widget.map.width == widget.map.height  # the square map
        panes = widget.widget.children[2]
        assert panes.layout.flex_flow == "row wrap" and widget.meshcat_view.layout.width == "100%"
        assert (
            'style="width: 100%' in widget.meshcat_view.value
            and "420px" not in widget.meshcat_view.value
        )
        bundle = widget._repr_mimebundle_()
        assert WIDGET_VIEW_MIME in bundle
        page = bundle["text/html"]
        assert SNAPSHOT_CLASS in page and page.count("<img ") == 2 and "MeshCat.Viewer" in page
        assert "step 0" in page
        widget.press("forward")
        assert "step 1" in widget._repr_mimebundle_()["text/html"]
    finally:
        widget.close()


def _server_pid_of_script(tmp_path, body: str, returncode: int) -> int:
    """Run ``body`` (which prints the Meshcat server's pid last) in a fresh Python; check its exit code."""
    import os
    import subprocess
    import sys

    script = tmp_path / "script.py"
    script.write_text(body)
    done = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, MPLBACKEND="Agg"),
    )
    assert done.returncode == returncode, done.stderr
    return int(done.stdout.split()[-1])


def test_meshcat_server_stops_when_the_kernel_exits_without_close(tmp_path):
    """A notebook never closes its widgets: the server must stop at interpreter exit by itself."""
    pid = _server_pid_of_script(
        tmp_path,
        (
            "from ptzlab.world import make_env\n"
            "from ptzlab.viz.drive_widget import DriveWidget\n"
            "widget = DriveWidget(make_env('train-0', image_size=16, seed=0), seed=0, meshcat='static')\n"
            "print(widget.scene.visualizer.window.server_proc.pid, flush=True)\n"
        ),
        returncode=0,
    )
    assert not _process_running(pid)


def test_meshcat_server_stops_when_the_kernel_is_killed(tmp_path):
    """A kernel shut down by Jupyter or nbval may be killed (no exit handlers): its server must stop too."""
    import os
    import time

    pid = _server_pid_of_script(
        tmp_path,
        (
            "import os, signal\n"
            "from ptzlab.viz.meshcat_view import RoomScene\nfrom ptzlab.world import get_layout\n"
            "scene = RoomScene(get_layout('train-0'))\n"
            "print(scene.visualizer.window.server_proc.pid, flush=True)\n"
            "os.kill(os.getpid(), signal.SIGKILL)\n"
        ),
        returncode=-9,
    )
    deadline = time.monotonic() + 20
    while _process_running(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    stopped = not _process_running(pid)
    if not stopped:
        os.kill(pid, 9)
    assert stopped, "the Meshcat server outlived the killed process that started it"


def _process_running(pid: int) -> bool:
    """True if ``pid`` is a live process (a zombie, dead but not yet reaped, counts as stopped)."""
    import os
    from pathlib import Path

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] == "Z")


# ---- Meshcat scene (no server) ---------------------------------------------------------------------------


def test_wall_boxes_span_their_segments():
    walls = np.array([[0, 0, 2, 0], [1, 1, 1, 3], [0, 0, 3, 4]], float)
    lengths, transforms = meshcat_view.wall_boxes(walls, height=2.5)
    np.testing.assert_allclose(lengths[:, 0], [2, 2, 5])
    np.testing.assert_allclose(lengths[:, 2], 2.5)
    for (x0, y0, x1, y1), length, matrix in zip(walls, lengths[:, 0], transforms):
        ends = matrix @ np.array([[-length / 2, 0, -1.25, 1], [length / 2, 0, 1.25, 1]]).T
        np.testing.assert_allclose(ends[:3].T, [[x0, y0, 0], [x1, y1, 2.5]], atol=1e-9)


def test_frustum_and_pose_matrix_geometry():
    corners = meshcat_view.frustum_vertices(fov_deg=90, depth=0.5, eye_height=1.25)
    np.testing.assert_allclose(corners[0], [0, 0, 1.25])
    np.testing.assert_allclose(np.abs(corners[1:, 1]), 0.5)  # tan(45 deg) * depth
    np.testing.assert_allclose(corners[1:, 0], 0.5)
    m = meshcat_view.pose_matrix((1.0, 2.0, np.pi / 2))
    np.testing.assert_allclose(
        m @ [1, 0, 0, 1], [1, 3, 0, 1], atol=1e-12
    )  # forward = +y at heading 90 deg
    with pytest.raises(ValueError, match="fov_deg"):
        meshcat_view.frustum_vertices(fov_deg=180)


def test_room_scene_describes_the_room_without_a_server():
    room = square_room()
    scene = meshcat_view.RoomScene(room, pose=(2, 2, 0.3))
    assert not scene.server_running
    walls = [p for p in scene.paths if p.startswith("ptzlab/walls/")]
    obstacles = [p for p in scene.paths if p.startswith("ptzlab/obstacles/")]
    assert len(walls) == 4 and len(obstacles) == 4
    assert scene.node(walls[0]).object.material.color == 0xC81E1E
    np.testing.assert_allclose(
        scene.node("ptzlab").transform[:2, 3], [-2, -2]
    )  # room centred at origin
    np.testing.assert_allclose(
        scene.node("ptzlab/agent").transform, meshcat_view.pose_matrix((2, 2, 0.3))
    )
    scene.set_rollout([(2, 2, 0.3), (2.3, 2.1, 0.3), (2.3, 2.1, 0.65)], fps=2)
    assert scene.has_animation and "ptzlab/path" in scene.paths
    clip = next(iter(scene._animation[0].clips.values()))
    assert len(clip.tracks["position"].frames) == 3
    assert not scene.server_running
    scene.close()  # nothing started: closing is a no-op


def test_textured_scene_paints_walls_with_their_texture_tiles():
    from ptzlab.world.rooms import get_layout

    layout = get_layout("train-3")
    scene = meshcat_view.RoomScene(layout, textured=True)
    walls = [p for p in scene.paths if p.startswith("ptzlab/walls/")]
    material = scene.node(walls[0]).object.material
    assert material.map is not None and material.map.image.data[:8] == b"\x89PNG\r\n\x1a\n"
    length = layout.segment_lengths[np.flatnonzero(layout.segment_kind == "wall")[0]]
    np.testing.assert_allclose(material.map.repeat, [length / 1.25, layout.wall_height / 1.25])
    with pytest.raises(ValueError, match="textures"):
        meshcat_view.RoomScene(square_room(), textured=True)


def test_room_scene_rejects_bad_layouts_and_poses():
    bad = square_room()
    bad.wall_colors = bad.wall_colors[:3]
    with pytest.raises(ValueError, match="wall_colors"):
        meshcat_view.RoomScene(bad)
    bad = square_room()
    bad.walls = np.array([[0, 0, 0, 0.0]])
    bad.wall_colors = bad.wall_colors[:1]
    bad.segment_kind = bad.segment_kind[:1]
    with pytest.raises(ValueError, match="positive length"):
        meshcat_view.RoomScene(bad)
    scene = meshcat_view.RoomScene(square_room())
    with pytest.raises(ValueError, match="pose"):
        scene.set_pose((1, 2))
    with pytest.raises(ValueError, match=r"\(T, 3\)"):
        scene.set_rollout(np.zeros((0, 3)))


def test_static_html_starts_and_stops_the_server():
    with meshcat_view.RoomScene(square_room(), pose=(2, 2, 0)) as scene:
        html = scene.static_html()
        proc = scene.visualizer.window.server_proc
        assert scene.server_running
        scene.set_pose((2.5, 2, 0))  # forwarded to the live server
        moved = scene.static_html()
        assert moved != html and moved.count("fetch(") == html.count("fetch(")
        scene.set_rollout([(2, 2, 0), (2.3, 2, 0), (2.3, 2, 0.35)])
        animated = scene.static_html()
        assert (
            animated.count("fetch(") == moved.count("fetch(") + 2
        )  # the path line and the animation
        commands = [
            umsgpack.unpackb(base64.b64decode(blob))
            for blob in re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)", animated)
        ]
        (animation,) = [c for c in commands if c["type"] == "set_animation"]
        tracks = animation["animations"][0]["clip"]["tracks"]
        assert animation["animations"][0]["path"] == "/meshcat/ptzlab/agent"
        assert [len(track["keys"]) for track in tracks] == [
            3,
            3,
        ]  # position and quaternion per step
        np.testing.assert_allclose(tracks[0]["keys"][1]["value"], [2.3, 2, 0], atol=1e-6)
        frame = scene.iframe_html(300)
    assert not scene.server_running and proc.poll() is not None
    assert "MeshCat.Viewer" in html and html.count("fetch(") >= 4 + 4 + 3
    assert frame.startswith('<div style="height: 300px')
    inner = frame.split('srcdoc="', 1)[1].rsplit('" style="width: 100%', 1)[0]
    assert '"' not in inner and "&quot;" in inner and "MeshCat.Viewer" in inner
    scene.close()  # idempotent


# ---- PTZ motion --------------------------------------------------------------------------------------------


def test_turn_and_forward_ptz_formulas():
    np.testing.assert_allclose(
        ptz_motion.turn_ptz(np.radians(20)), [(1 - np.tan(np.radians(20))) / 2, 0.5, 1]
    )
    np.testing.assert_allclose(
        ptz_motion.turn_ptz(-np.radians(20))[0], 1 - ptz_motion.turn_ptz(np.radians(20))[0]
    )
    np.testing.assert_allclose(ptz_motion.forward_ptz(2.0, 0.3), [0.5, 0.5, 0.85])
    with pytest.raises(ValueError, match="step"):
        ptz_motion.forward_ptz(0.2, 0.3)
    with pytest.raises(ValueError, match="leaves"):
        ptz_motion.turn_ptz(np.radians(50))


def test_expected_ptz_uses_the_depth_ahead():
    room = square_room(with_box=False)
    np.testing.assert_allclose(
        ptz_motion.expected_ptz(room, (1, 2, 0), (1.3, 2, 0)), [0.5, 0.5, 2.7 / 3]
    )
    np.testing.assert_allclose(ptz_motion.expected_ptz(room, (1, 2, 0), (1, 2, 0)), [0.5, 0.5, 1])
    with pytest.raises(ValueError, match="both"):
        ptz_motion.expected_ptz(room, (1, 2, 0), (1.3, 2, 0.3))
    with pytest.raises(ValueError, match="straight ahead"):
        ptz_motion.expected_ptz(room, (1, 2, 0), (1, 2.3, 0))


def test_crop_ptz_identity_zoom_and_out_of_view():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    same, valid = ptz_motion.crop_ptz(image, (0.5, 0.5, 1.0))
    np.testing.assert_array_equal(same, image)
    assert valid.all()
    ramp = np.zeros((16, 16, 3), np.uint8)
    ramp[..., 0] = 10 * np.arange(16)[None, :]  # linear in x: bilinear is exact
    ramp[..., 1] = 12 * np.arange(16)[:, None]  # linear in y
    zoomed, valid = ptz_motion.crop_ptz(ramp, (0.5, 0.5, 0.5))  # the central 8 x 8 pixels
    source = 4 + (np.arange(16) + 0.5) * 0.5 - 0.5
    np.testing.assert_allclose(zoomed[0, :, 0], 10 * source, atol=0.51)
    np.testing.assert_allclose(zoomed[:, 0, 1], 12 * source, atol=0.51)
    assert valid.all()
    shifted, valid = ptz_motion.crop_ptz(image, (0.25, 0.5, 1.0))
    assert not valid[:, :4].any() and valid[:, 4:].all()
    np.testing.assert_array_equal(shifted[:, 4:], image[:, :12])
    assert (shifted[:, :4] == 0).all()


def test_forward_is_a_zoom_and_turning_a_pan_in_the_rendered_world(env):
    pose = np.array([2.5, 2.0, -np.pi / 2])  # facing the wall y = 0 of train-0, 2 m away
    for action in (1, 2, 3):
        before = env.set_pose(pose)
        after, *_, info = env.step(action)
        ptz = ptz_motion.expected_ptz(env.layout, pose, info["pose"])
        match = ptz_motion.ptz_match(before, after, ptz)
        assert match["crop_error"] < 0.75 * match["raw_error"], (action, match)
    axes = ptz_motion.plot_ptz_motion(before, after, ptz, "turn_right")
    assert len(axes) == 3 and [p for p in axes[0].patches if p.get_gid() == "ptz_box"]


def test_ray_distances_agree_with_the_renderers_centre_column():
    from ptzlab.world.render import cast_rays
    from ptzlab.world.rooms import get_layout

    layout = get_layout("train-5")
    poses = layout.sample_free_poses(20, np.random.default_rng(2))
    depth, _, _ = cast_rays(layout, poses, 1)  # one column: the optical axis itself
    ours = [topdown.ray_distances(layout.walls, p[:2], [p[2]])[0] for p in poses]
    np.testing.assert_allclose(ours, depth[:, 0], rtol=1e-4)


# ---- view galleries --------------------------------------------------------------------------------------


def test_room_gallery_one_row_per_room_and_deterministic():
    from ptzlab.viz import view_gallery

    fig = view_gallery.room_gallery(["train-0", "test-2"], per_room=2, size=16, seed=4)
    axes = fig.axes
    assert len(axes) == 4 and axes[2].get_ylabel() == "test-2\n(test)"
    again = view_gallery.room_gallery(["train-0", "test-2"], per_room=2, size=16, seed=4)
    np.testing.assert_array_equal(
        axes[1].images[0].get_array(), again.axes[1].images[0].get_array()
    )
    with pytest.raises(ValueError, match="per_room"):
        view_gallery.room_gallery(["train-0"], per_room=0)


def test_filmstrip_titles_frames_with_the_next_action():
    from ptzlab.viz import view_gallery

    frames = np.zeros((7, 8, 8, 3), np.uint8)
    fig = view_gallery.filmstrip(frames, actions=[1, 2, 3, 1, 1, 2], every=2, max_frames=3)
    assert [ax.get_title() for ax in fig.axes] == ["t=0\nforward", "t=2\nright", "t=4\nforward"]
    with pytest.raises(ValueError, match="actions"):
        view_gallery.filmstrip(frames, actions=[1, 2])
    with pytest.raises(ValueError, match="uint8"):
        view_gallery.filmstrip(frames.astype(float))


def test_encoder_ptz_feeds_resized_view_pairs_to_the_encoder():
    import torch

    from ptzlab.ptz.models import PTZEncoder

    torch.manual_seed(0)
    encoder = PTZEncoder(width=4, crop_size=16).eval()
    rng = np.random.default_rng(0)
    before, after = rng.integers(0, 256, (2, 3, 32, 32, 3), dtype=np.uint8)
    batch = ptz_motion.encoder_ptz(encoder, before, after)
    assert batch.shape == (3, 3) and ((batch >= 0) & (batch <= 1)).all()
    one = ptz_motion.encoder_ptz(encoder, before[1], after[1])
    np.testing.assert_allclose(one, batch[1], atol=1e-5)
    with pytest.raises(ValueError, match="same shape"):
        ptz_motion.encoder_ptz(encoder, before, after[:2])


def test_drive_widget_presses_send_only_the_pose_to_one_embedded_viewer(env, monkeypatch):
    """Notebook 04 saved after many presses: the Meshcat page (~0.9 MB) is embedded once and each press sends
    a small update, so neither what a press sends to the browser nor the widgets' saved state grows with it."""
    import base64
    import html as html_lib
    import json
    import re

    import ipywidgets
    import umsgpack

    sent = []

    def record(self, msg, buffers=None):  # every comm message of a widget
        sent.append(len(json.dumps(msg, default=str)) + sum(len(b) for b in buffers or ()))

    monkeypatch.setattr(ipywidgets.Widget, "_send", record)
    exports = []
    real_export = meshcat_view.RoomScene.static_html
    monkeypatch.setattr(
        meshcat_view.RoomScene, "static_html", lambda self: exports.append(1) or real_export(self)
    )

    def saved_state(widget) -> int:
        state = widget.get_state()
        children = getattr(widget, "children", ())
        return len(
            json.dumps(state, default=lambda v: "x" * len(v) if isinstance(v, bytes) else str(v))
        ) + sum(saved_state(child) for child in children)

    widget = drive_widget.DriveWidget(env, seed=3, meshcat="static")
    try:
        viewer = widget.meshcat_view.value
        assert len(viewer) > 500_000 and exports == [1]
        state_before, snapshot_before = (
            saved_state(widget.widget),
            len(widget._repr_mimebundle_()["text/html"]),
        )
        sent.clear()
        presses = 12
        for action in ["forward", "turn_left", "forward", "forward", "turn_right", "forward"] * 2:
            widget.press(action)
        assert widget.error is None and widget.state.steps == presses
        assert exports == [1] and widget.meshcat_view.value == viewer  # embedded once, never again
        assert sum(sent) < presses * 40_000, f"{sum(sent) / presses:.0f} bytes sent per press"
        assert saved_state(widget.widget) - state_before < 5_000
        assert len(widget._repr_mimebundle_()["text/html"]) - snapshot_before < 5_000
        update = widget.meshcat_update.value
        assert widget.scene_id in update and f'data-ptzlab-scene="{widget.scene_id}"' in viewer
        # the update carries the scene's current agent pose and path, as the viewer's handle_command decodes them
        payload = re.search(r"c=(\[.*?\]);", html_lib.unescape(update)).group(1)
        commands = [umsgpack.unpackb(base64.b64decode(b)) for b in json.loads(payload)]
        by_path = {(c["type"], c["path"]): c for c in commands}
        matrix = by_path[("set_transform", "/meshcat/ptzlab/agent")]["matrix"]
        np.testing.assert_allclose(
            np.reshape(matrix, (4, 4)).T, meshcat_view.pose_matrix(widget.state.pose)
        )
        line = by_path[("set_object", "/meshcat/ptzlab/path")]["object"]
        assert line["object"]["type"] == "Line"
    finally:
        widget.close()
