"""The Meshcat export really draws the room: render its static HTML in headless Chromium and look.

Meshcat's empty scene is not a flat colour (background gradient, grid, axes), so "not one colour" would
prove nothing. Instead this test renders a room scene and an empty scene with the same browser settings
and asserts (1) a large fraction of the pixels changed and (2) the walls' own, deliberately distinctive
colours (magenta, cyan) cover a real part of the room shot and are absent from the empty one. It also
renders the page the way notebooks embed it (inside an ``<iframe srcdoc=...>``), where a quoting mistake would
leave a blank frame.

Needs Debian's ``chromium`` (``.ci/run`` installs it); when it is missing the test FAILS on purpose.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import types

import numpy as np
import pytest

from ptzlab.viz.meshcat_view import RoomScene, empty_scene_html

MAGENTA = (255, 0, 255)
CYAN = (0, 255, 255)


def _chromium() -> str:
    path = (
        os.environ.get("PTZLAB_CHROMIUM")
        or shutil.which("chromium")
        or shutil.which("chromium-browser")
    )
    if not path:
        pytest.fail(
            "headless Chromium is required for the Meshcat browser test but was not found: install it "
            "with `apt-get install -y chromium` (.ci/run does this) or set PTZLAB_CHROMIUM"
        )
    return path


def _screenshot(html: str, tmp_path, name: str) -> np.ndarray:
    """uint8 (600, 800, 3): headless Chromium's screenshot of ``html`` written to a file."""
    from PIL import Image

    page = tmp_path / f"{name}.html"
    page.write_text(html, encoding="utf-8")
    png = tmp_path / f"{name}.png"
    # --disable-gpu leaves WebGL to SwiftShader (software); newer Chromium only allows that fallback with
    # --enable-unsafe-swiftshader (older ones ignore the flag).
    cmd = [
        _chromium(),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--no-first-run",
        "--enable-unsafe-swiftshader",
        f"--user-data-dir={tmp_path / ('profile_' + name)}",
        "--virtual-time-budget=5000",
        "--window-size=800,600",
        f"--screenshot={png}",
        page.as_uri(),
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert png.exists(), (
        f"chromium wrote no screenshot (exit {result.returncode}): {result.stderr[-2000:]}"
    )
    return np.asarray(Image.open(png).convert("RGB"))


def _colour_fraction(image: np.ndarray, color) -> float:
    """Fraction of pixels whose chromaticity matches ``color`` (any brightness the lighting gives it)."""
    pixels = image.reshape(-1, 3).astype(np.float64)
    norm = np.linalg.norm(pixels, axis=1)
    target = np.asarray(color, np.float64) / np.linalg.norm(color)
    cosine = (pixels @ target) / np.maximum(norm, 1e-9)
    return float(np.mean((cosine > 0.985) & (norm > 80)))


def _two_room_layout():
    """A 6 m x 4 m room: magenta outer walls, a cyan partition with a doorway and a cyan box."""
    walls = np.array(
        [
            [0, 0, 6, 0],
            [6, 0, 6, 4],
            [6, 4, 0, 4],
            [0, 4, 0, 0],
            [3, 0, 3, 1.5],
            [3, 2.5, 3, 4],
            [4.4, 1.4, 5.2, 1.4],
            [5.2, 1.4, 5.2, 2.2],
            [5.2, 2.2, 4.4, 2.2],
            [4.4, 2.2, 4.4, 1.4],
        ],
        dtype=float,
    )
    colors = np.array([MAGENTA] * 4 + [CYAN] * 6, dtype=np.uint8)
    kind = np.array(["wall"] * 6 + ["obstacle"] * 4)
    return types.SimpleNamespace(
        walls=walls,
        wall_colors=colors,
        segment_kind=kind,
        bounds=(0, 0, 6, 4),
        wall_height=2.5,
        camera_height=1.25,
    )


@pytest.mark.browser
def test_room_scene_draws_in_headless_chromium(tmp_path):
    _chromium()
    with RoomScene(_two_room_layout(), pose=(1.5, 2.0, 0.3)) as scene:
        room_html = scene.static_html()
        embedded_html = (
            f"<!DOCTYPE html><html><body style='margin:0'>{scene.iframe_html(580)}</body></html>"
        )
        proc = scene.visualizer.window.server_proc
    assert proc.poll() is not None, (
        "the Meshcat server subprocess is still running after the scene closed"
    )
    empty_html = empty_scene_html()

    room = _screenshot(room_html, tmp_path, "room")
    empty = _screenshot(empty_html, tmp_path, "empty")
    assert room.shape == empty.shape == (600, 800, 3)

    changed = np.abs(room.astype(int) - empty.astype(int)).max(axis=2) > 30
    assert changed.mean() > 0.25, (
        f"only {changed.mean():.1%} of the pixels differ from the empty scene"
    )
    for name, color in (("magenta", MAGENTA), ("cyan", CYAN)):
        in_room, in_empty = _colour_fraction(room, color), _colour_fraction(empty, color)
        assert in_room > 0.005, f"the {name} walls cover only {in_room:.2%} of the room screenshot"
        assert in_empty < 0.0005, (
            f"{name} appears in the empty scene ({in_empty:.2%}): the test cannot tell"
        )

    # what a notebook shows: the same page inside an <iframe srcdoc=...> (escaping must survive the browser)
    embedded = _screenshot(embedded_html, tmp_path, "embedded")
    assert _colour_fraction(embedded, MAGENTA) > 0.005, (
        "the room does not draw inside the notebook iframe"
    )


ORANGE = (232, 116, 30)  # the agent's body (RoomScene.set_pose)


def _centroid(image: np.ndarray, color) -> np.ndarray:
    """(row, column) mean of the pixels of ``color``'s chromaticity (see :func:`_colour_fraction`)."""
    pixels = image.reshape(-1, 3).astype(np.float64)
    norm = np.linalg.norm(pixels, axis=1)
    target = np.asarray(color, np.float64) / np.linalg.norm(color)
    match = ((pixels @ target) / np.maximum(norm, 1e-9) > 0.995) & (norm > 80)
    assert match.sum() > 30, f"only {match.sum()} pixels of the agent's colour"
    rows, cols = np.divmod(np.flatnonzero(match), image.shape[1])
    return np.array([rows.mean(), cols.mean()])


@pytest.mark.browser
def test_an_update_moves_the_agent_in_the_viewer_embedded_once(tmp_path):
    """The drive widget embeds its viewer once and then sends only the pose (update_html): in a browser the
    agent must move to the new pose, whether the update loads after the viewer or before it."""
    from ptzlab.viz.meshcat_embed import new_scene_id, update_html

    _chromium()
    start, moved = (1.0, 1.0, 0.0), (4.6, 3.3, 3.0)

    def page(body: str) -> str:
        return f"<!DOCTYPE html><html><body style='margin:0'>{body}</body></html>"

    with RoomScene(_two_room_layout(), pose=start) as scene:
        scene_id = new_scene_id()
        viewer = scene.iframe_html(580, scene_id=scene_id)
        scene.set_pose(moved)
        update = update_html(scene_id, scene.commands(["ptzlab/agent"]))
    with RoomScene(_two_room_layout(), pose=moved) as reference_scene:
        reference = reference_scene.iframe_html(580)
    assert len(update) < 3000 < len(viewer)
    at_start = _centroid(_screenshot(page(viewer), tmp_path, "start"), ORANGE)
    expected = _centroid(_screenshot(page(reference), tmp_path, "reference"), ORANGE)
    assert np.linalg.norm(at_start - expected) > 100, (
        at_start,
        expected,
    )  # the two poses look apart
    for name, body in (("after", viewer + update), ("before", update + viewer)):
        shown = _centroid(_screenshot(page(body), tmp_path, name), ORANGE)
        assert np.linalg.norm(shown - expected) < 12, (name, shown, expected)
