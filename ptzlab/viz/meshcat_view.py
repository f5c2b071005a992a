"""The room world in 3D with Meshcat: walls as boxes, the agent as a camera frustum, rollouts as animations.

A :class:`RoomScene` is first a plain description of a scene (objects, transforms, properties and an
optional animation, all held in Python), so it can be built and inspected without any server. Meshcat's
viewer only exists behind its local ZeroMQ/web server, and that server is also what turns a scene into
a self-contained HTML page; :class:`RoomScene` starts it lazily, the first time something needs it
(:meth:`RoomScene.static_html`, :attr:`RoomScene.visualizer`), and shuts it down in :meth:`close`,
on ``with`` exit, when the scene is garbage-collected, and at the latest when the interpreter (the
notebook's kernel) exits: a notebook needs no cleanup cell. It never calls Meshcat's blocking ``wait()``
or ``get_image()``.

Coordinates: the world's floor plan is in metres with x to the right and y up on the map, headings
counter-clockwise from +x (the convention of :mod:`ptzlab.world`); Meshcat's z axis points up. The
whole scene hangs under one node translated so that the room's centre sits at Meshcat's origin, where
the viewer's orbit controls turn around.

Typical use in a notebook::

    scene = RoomScene(get_layout("train-0"), pose=(1.0, 1.0, 0.0))
    scene.set_rollout(poses)                 # (T, 3) poses -> an animation of the agent
    display(scene.show(height=420))          # static HTML in an iframe; works without a live server

A script that builds many scenes calls ``scene.close()`` (or uses ``with``) to stop each server at once.

An embedded scene can be updated without being embedded again: :meth:`RoomScene.iframe_html` with a
``scene_id`` marks the viewer's iframe, and :func:`ptzlab.viz.meshcat_embed.update_html` of
:meth:`RoomScene.commands` (a few hundred bytes for a pose) sends those Meshcat commands to it
(:mod:`ptzlab.viz.meshcat_embed`). A widget shows the viewer once and replaces only the small update
(:class:`ptzlab.viz.drive_widget.DriveWidget`).
"""

from __future__ import annotations

import contextlib
import io
import weakref
from dataclasses import dataclass

import numpy as np

from ptzlab.base.output_files import write_atomic
from ptzlab.viz.layout_checks import (
    check_bounds,
    check_pose,
    check_poses,
    check_walls,
    obstacle_mask,
)
from ptzlab.viz.meshcat_embed import embed_html
from ptzlab.world import textures as world_textures
from ptzlab.world.rooms import (  # body radius / eye height / wall height in metres
    AGENT_RADIUS,
    CAMERA_HEIGHT,
    TEXTURE_METRES,
    WALL_HEIGHT,
)

#: Milliseconds Python waits for the Meshcat server to answer before raising instead of hanging.
SERVER_TIMEOUT_MS = 20_000

ROOT = "ptzlab"


# --------------------------------------------------------------------------------------------------
# Pure geometry (NumPy only, no Meshcat): tested directly.
# --------------------------------------------------------------------------------------------------


def pose_matrix(pose) -> np.ndarray:
    """Homogeneous transform of an agent pose on the floor.

    Parameters
    ----------
    pose : array-like of 3 floats
        ``(x, y, heading)`` in metres and radians, heading counter-clockwise from +x.

    Returns
    -------
    numpy.ndarray
        float64 (4, 4): rotation by ``heading`` about z, then translation to ``(x, y, 0)``.

    Lesson 4 §4.
    """
    x, y, heading = check_pose(pose)
    c, s = np.cos(heading), np.sin(heading)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def wall_boxes(walls, height: float, thickness: float = 0.05):
    """Size and placement of one thin box per wall segment.

    Parameters
    ----------
    walls : array-like, shape (M, 4)
        Segments ``(x0, y0, x1, y1)`` in metres; every segment must have a positive length.
    height : float
        Box height in metres (> 0); boxes stand on the floor (z from 0 to ``height``).
    thickness : float
        Box thickness across the segment in metres (> 0).

    Returns
    -------
    lengths : numpy.ndarray
        float64 (M, 3): box sizes (segment length, thickness, height) along the box's own axes.
    transforms : numpy.ndarray
        float64 (M, 4, 4): each box's pose (centre at the segment's midpoint, x axis along it).

    Lesson 4 §4.
    """
    walls = check_walls(walls)
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"wall height must be a positive number of metres, got {height!r}")
    if not (np.isfinite(thickness) and thickness > 0):
        raise ValueError(f"wall thickness must be a positive number of metres, got {thickness!r}")
    delta = walls[:, 2:] - walls[:, :2]
    length = np.hypot(delta[:, 0], delta[:, 1])
    angle = np.arctan2(delta[:, 1], delta[:, 0])
    centre = 0.5 * (walls[:, :2] + walls[:, 2:])
    m = len(walls)
    transforms = np.zeros((m, 4, 4))
    transforms[:, 0, 0] = np.cos(angle)
    transforms[:, 0, 1] = -np.sin(angle)
    transforms[:, 1, 0] = np.sin(angle)
    transforms[:, 1, 1] = np.cos(angle)
    transforms[:, 2, 2] = 1.0
    transforms[:, 3, 3] = 1.0
    transforms[:, 0, 3] = centre[:, 0]
    transforms[:, 1, 3] = centre[:, 1]
    transforms[:, 2, 3] = 0.5 * height
    lengths = np.stack([length, np.full(m, float(thickness)), np.full(m, float(height))], axis=1)
    return lengths, transforms


def frustum_vertices(
    fov_deg: float = 90.0,
    depth: float = 0.6,
    eye_height: float = CAMERA_HEIGHT,
    aspect: float = 1.0,
) -> np.ndarray:
    """Corners of the agent's camera frustum in the agent's frame (x forward, y left, z up).

    Parameters
    ----------
    fov_deg : float
        Horizontal field of view in degrees, in (0, 180).
    depth : float
        Distance in metres from the eye to the far rectangle (> 0).
    eye_height : float
        Height of the eye above the floor in metres (>= 0).
    aspect : float
        Width / height of the image (1 for the square views of ``ptzlab.world``).

    Returns
    -------
    numpy.ndarray
        float64 (5, 3): the eye, then the far rectangle's corners (top-left, top-right, bottom-right,
        bottom-left as seen by the camera).

    Lesson 4 §4.
    """
    if not (0 < fov_deg < 180):
        raise ValueError(f"fov_deg must lie in (0, 180) degrees, got {fov_deg!r}")
    if not depth > 0:
        raise ValueError(f"frustum depth must be positive, got {depth!r}")
    if not eye_height >= 0:
        raise ValueError(f"eye_height must be >= 0, got {eye_height!r}")
    if not aspect > 0:
        raise ValueError(f"aspect must be positive, got {aspect!r}")
    half_w = depth * np.tan(np.radians(fov_deg) / 2)
    half_h = half_w / aspect
    z = eye_height
    return np.array(
        [
            [0.0, 0.0, z],
            [depth, half_w, z + half_h],
            [depth, -half_w, z + half_h],
            [depth, -half_w, z - half_h],
            [depth, half_w, z - half_h],
        ]
    )


def camera_position(bounds, elevation_deg: float = 68.0, distance_factor: float = 1.0) -> list:
    """Where Meshcat's default camera goes to see a whole room centred at the origin.

    Parameters
    ----------
    bounds : array-like of 4 floats
        ``(xmin, ymin, xmax, ymax)`` of the room in metres.
    elevation_deg : float
        Angle of the line of sight above the floor, in (0, 90].
    distance_factor : float
        Camera distance from the centre as a multiple of the room's larger side.

    Returns
    -------
    list of 3 floats
        The position in the frame of Meshcat's ``/Cameras/default/rotated`` node (three.js
        convention: y up, z towards the viewer), looking at the room from the south (-y).

    Lesson 4 §4.
    """
    xmin, ymin, xmax, ymax = check_bounds(bounds)
    if not (0 < elevation_deg <= 90):
        raise ValueError(f"elevation_deg must lie in (0, 90], got {elevation_deg!r}")
    side = max(xmax - xmin, ymax - ymin)
    r = distance_factor * side
    e = np.radians(elevation_deg)
    # rotated frame: x = world x, y = world z (up), z = -world y
    return [0.0, float(r * np.sin(e)), float(r * np.cos(e))]


def rgb_to_hex(color) -> int:
    """``(r, g, b)`` uint8-like in [0, 255] -> the ``0xRRGGBB`` integer three.js wants.

    Lesson 4 §4.
    """
    c = np.asarray(color)
    if c.shape != (3,) or not np.all((c >= 0) & (c <= 255)):
        raise ValueError(f"a colour must be 3 values in [0, 255], got {color!r}")
    r, g, b = (int(v) for v in np.round(c))
    return (r << 16) | (g << 8) | b


# --------------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------------


@dataclass
class _Node:
    """What the scene holds at one Meshcat path (mirrors the server's scene tree)."""

    object: object = None  # a meshcat.geometry.Object (geometry + material)
    transform: np.ndarray = None  # (4, 4)
    properties: dict = None  # key -> value


class RoomScene:
    """A room of :mod:`ptzlab.world` in 3D: walls, floor, the agent's frustum and an optional rollout.

    Parameters
    ----------
    layout : Layout-like
        Needs ``walls`` float (M, 4) segments in metres, ``wall_colors`` uint8 (M, 3) and ``bounds``
        ``(xmin, ymin, xmax, ymax)``. Optional: ``segment_kind`` (M,) (non-zero / not ``'wall'`` marks an
        obstacle, drawn with height ``obstacle_height``), ``wall_height``, ``camera_height`` (metres) and
        ``floor_texture`` (a :mod:`ptzlab.world.textures` name whose mean colour tints the floor).
    pose : array-like of 3 floats or None
        The agent's ``(x, y, heading)``; None draws no agent until :meth:`set_pose`.
    wall_height : float or None
        Metres (> 0); None takes ``layout.wall_height`` (or ``WALL_HEIGHT``), else 2.5.
    obstacle_height : float or None
        Metres for obstacle segments; None uses ``wall_height``.
    fov_deg : float
        Horizontal field of view drawn for the agent's frustum.
    floor_color : tuple of 3 ints or None
        RGB of the floor plane; None takes the layout's floor texture's mean colour (grey without one).
    show_grid : bool
        Keep Meshcat's ground grid and axes visible (hidden by default; the floor covers the room).
    textured : bool
        Paint walls with the layout's own texture tiles instead of their mean colours (needs ``textures``,
        a list of uint8 (H, W, 3) tiles, and ``wall_texture`` (M,) indices; a tile spans
        ``ptzlab.world.rooms.TEXTURE_METRES`` as in the renderer). Each wall carries its PNG, so the HTML
        grows by roughly 20-40 kB per segment.

    Notes
    -----
    Building a scene needs no server; :meth:`static_html` and :attr:`visualizer` start Meshcat's local
    server (a subprocess) the first time, and :meth:`close` stops it (``with RoomScene(...) as s:`` in
    scripts); left open, it stops when the scene is garbage-collected or the interpreter exits.

    Lesson 4 §4.
    """

    def __init__(
        self,
        layout,
        pose=None,
        wall_height=None,
        obstacle_height=None,
        fov_deg: float = 90.0,
        floor_color=None,
        show_grid: bool = False,
        textured: bool = False,
    ):
        self.layout = layout
        walls = check_walls(getattr(layout, "walls", None))
        colors = np.asarray(getattr(layout, "wall_colors", None))
        if colors.shape != (len(walls), 3):
            raise ValueError(
                f"layout.wall_colors must have shape ({len(walls)}, 3) to match walls, "
                f"got {colors.shape}"
            )
        self.bounds = check_bounds(getattr(layout, "bounds", None))
        self.wall_height = float(
            _default_wall_height(layout) if wall_height is None else wall_height
        )
        self.obstacle_height = float(
            self.wall_height if obstacle_height is None else obstacle_height
        )
        self.fov_deg = float(fov_deg)
        frustum_vertices(self.fov_deg)  # validates the field of view now, not later
        self.camera_height = float(getattr(layout, "camera_height", CAMERA_HEIGHT))
        if floor_color is None:
            floor_color = _floor_color(layout)
        self.obstacle_mask = obstacle_mask(layout, len(walls))
        self.textured = bool(textured)
        self._texture_png = _texture_pngs(layout, len(walls)) if self.textured else None
        self._nodes: dict[str, _Node] = {}
        self._animation = None
        self._vis = None
        self._finalizer = None
        self._build_room(walls, colors, floor_color, show_grid)
        if pose is not None:
            self.set_pose(pose)

    # ---- building (no server needed) ------------------------------------------------------------

    def _build_room(self, walls, colors, floor_color, show_grid):
        import meshcat.geometry as g

        xmin, ymin, xmax, ymax = self.bounds
        centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
        root = np.eye(4)
        root[:2, 3] = -centre
        self._set(ROOT, transform=root)
        floor = np.eye(4)
        floor[:3, 3] = [centre[0], centre[1], -0.01]
        self._set(
            f"{ROOT}/floor",
            g.Box([xmax - xmin, ymax - ymin, 0.02]),
            g.MeshLambertMaterial(color=rgb_to_hex(floor_color)),
            transform=floor,
        )
        for kind, mask, height in (
            ("walls", ~self.obstacle_mask, self.wall_height),
            ("obstacles", self.obstacle_mask, self.obstacle_height),
        ):
            if not mask.any():
                continue
            lengths, transforms = wall_boxes(walls[mask], height)
            for i, (index, size, pose) in enumerate(zip(np.flatnonzero(mask), lengths, transforms)):
                if self.textured:  # wrap 1000 = three.js RepeatWrapping
                    repeat = [float(size[0] / TEXTURE_METRES), float(size[2] / TEXTURE_METRES)]
                    texture = g.ImageTexture(
                        g.PngImage(self._texture_png[index]), wrap=[1000, 1000], repeat=repeat
                    )
                    material = g.MeshLambertMaterial(map=texture)
                else:
                    material = g.MeshLambertMaterial(color=rgb_to_hex(colors[index]))
                self._set(f"{ROOT}/{kind}/{i:04d}", g.Box(size.tolist()), material, transform=pose)
        self._set("/Grid", properties={"visible": bool(show_grid)})
        self._set("/Axes", properties={"visible": bool(show_grid)})
        self._set(
            "/Cameras/default/rotated/<object>",
            properties={"position": camera_position(self.bounds)},
        )

    def set_pose(self, pose) -> None:
        """Put the agent (body cylinder + camera frustum) at ``(x, y, heading)``; updates a live viewer."""
        import meshcat.geometry as g

        matrix = pose_matrix(pose)
        if f"{ROOT}/agent/body" not in self._nodes:
            h = self.camera_height
            body = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, h / 2], [0, 0, 0, 1]])
            self._set(
                f"{ROOT}/agent/body",
                g.Cylinder(h, AGENT_RADIUS),
                g.MeshLambertMaterial(color=0xE8741E),
                transform=body,
            )  # cylinder axis y -> z
            corners = frustum_vertices(self.fov_deg, eye_height=self.camera_height)
            edges = [0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1]
            self._set(
                f"{ROOT}/agent/frustum_edges",
                g.LineSegments(
                    g.PointsGeometry(corners[edges].T.astype(np.float32)),
                    g.LineBasicMaterial(color=0x111111),
                ),
            )
            faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
            self._set(
                f"{ROOT}/agent/frustum_faces",
                g.TriangularMeshGeometry(corners, faces),
                g.MeshBasicMaterial(color=0xFFD400, opacity=0.35),
            )
        self._set(f"{ROOT}/agent", transform=matrix)

    def set_path(self, poses) -> None:
        """Draw the agent's path as a red line just above the floor.

        Parameters
        ----------
        poses : array-like, shape (T, 3)
            ``(x, y, heading)`` per step (headings unused), T >= 1.
        """
        import meshcat.geometry as g

        poses = check_poses(poses)
        path = np.column_stack([poses[:, :2], np.full(len(poses), 0.02)])
        if len(path) == 1:
            path = np.vstack([path, path])
        self._set(
            f"{ROOT}/path",
            g.Line(
                g.PointsGeometry(path.T.astype(np.float32)), g.LineBasicMaterial(color=0xD62728)
            ),
        )

    def set_rollout(self, poses, fps: float = 4.0, repetitions: int = 1, play: bool = True) -> None:
        """Animate the agent along ``poses`` and draw the path as a line (:meth:`set_path`).

        Parameters
        ----------
        poses : array-like, shape (T, 3)
            ``(x, y, heading)`` per step, T >= 1.
        fps : float
            Animation steps per second (> 0).
        repetitions : int
            How many times the viewer plays the clip (>= 1).
        play : bool
            Start playing as soon as the viewer loads.
        """
        from meshcat.animation import Animation, AnimationFrameVisualizer
        from meshcat.path import Path

        poses = check_poses(poses)
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        if int(repetitions) < 1:
            raise ValueError(f"repetitions must be >= 1, got {repetitions!r}")
        self.set_pose(poses[0])
        self.set_path(poses)
        animation = Animation(default_framerate=fps)
        root = Path(("meshcat",))
        for t, pose in enumerate(poses):
            AnimationFrameVisualizer(animation, root, t)[ROOT]["agent"].set_transform(
                pose_matrix(pose)
            )
        self._animation = (animation, bool(play), int(repetitions))
        if self._vis is not None:
            self._vis.set_animation(animation, play=bool(play), repetitions=int(repetitions))

    # ---- inspection --------------------------------------------------------------------------------

    @property
    def paths(self) -> list[str]:
        """Meshcat paths of everything the scene holds, in insertion order."""
        return list(self._nodes)

    def node(self, path: str) -> _Node:
        """The object, transform and properties stored at ``path`` (KeyError if absent)."""
        return self._nodes[path]

    @property
    def has_animation(self) -> bool:
        """True once :meth:`set_rollout` has been called."""
        return self._animation is not None

    # ---- server and export --------------------------------------------------------------------------

    @property
    def server_running(self) -> bool:
        """Whether this scene's Meshcat server subprocess is alive."""
        return self._vis is not None and self._vis.window.server_proc.poll() is None

    @property
    def visualizer(self):
        """The live ``meshcat.Visualizer`` (starts the local server and sends the scene the first time)."""
        if self._vis is None:
            self._vis = _start_visualizer()
            self._finalizer = weakref.finalize(self, _shutdown, self._vis)
            for path, node in self._nodes.items():
                self._send(path, node)
            if self._animation is not None:
                animation, play, repetitions = self._animation
                self._vis.set_animation(animation, play=play, repetitions=repetitions)
        return self._vis

    def url(self) -> str:
        """The live viewer's web address (starts the server; only reachable from this machine)."""
        return self.visualizer.url()

    def static_html(self) -> str:
        """A self-contained HTML page of the scene (viewer JavaScript + scene data, ~1 MB)."""
        return self.visualizer.static_html()

    def save_html(self, path) -> str:
        """Write :meth:`static_html` to ``path`` (UTF-8) and return the path as a string."""
        from pathlib import Path as _P

        target = _P(path)
        write_atomic(target, self.static_html())  # the output layer: a whole page or the old one
        return str(target)

    def iframe_html(self, height: int = 420, scene_id: str | None = None) -> str:
        """The static page inside an ``<iframe srcdoc=...>``, ready for ``IPython.display.HTML``.

        With ``scene_id`` (:func:`ptzlab.viz.meshcat_embed.new_scene_id`) the iframe is marked so that
        :func:`ptzlab.viz.meshcat_embed.update_html` can move what it shows later.
        """
        if int(height) <= 0:
            raise ValueError(f"height must be a positive number of pixels, got {height!r}")
        return embed_html(self.static_html(), height, scene_id=scene_id)

    def commands(self, paths) -> list[bytes]:
        """Meshcat's commands that set the nodes at ``paths`` as the scene holds them now.

        Parameters
        ----------
        paths : sequence of str
            Scene paths (:attr:`paths`), e.g. ``['ptzlab/agent', 'ptzlab/path']``; paths not (yet) in the
            scene are skipped.

        Returns
        -------
        list of bytes
            One msgpack message per object, property and transform (what the viewer's
            ``handle_command_bytearray`` takes): about 200 bytes for a transform, 12 bytes per point more
            for a line.
        """
        import umsgpack
        from meshcat.commands import SetObject, SetProperty, SetTransform
        from meshcat.path import Path

        out = []
        for path in paths:
            node = self._nodes.get(path)
            if node is None:
                continue
            where = Path(("meshcat",)).append(path)
            lowered = []
            if node.object is not None:
                lowered.append(SetObject(node.object, path=where))
            lowered += [
                SetProperty(key, value, where) for key, value in (node.properties or {}).items()
            ]
            if node.transform is not None:
                lowered.append(SetTransform(node.transform, where))
            out += [umsgpack.packb(command.lower()) for command in lowered]
        return out

    def show(self, height: int = 420):
        """``IPython.display.HTML`` of :meth:`iframe_html`: the last line of a notebook cell shows it."""
        from IPython.display import HTML

        return HTML(self.iframe_html(height))

    def close(self) -> None:
        """Stop the Meshcat server (if it was started) and close the connection; safe to call twice."""
        if self._finalizer is not None:
            self._finalizer()
        self._vis = None
        self._finalizer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- internals ----------------------------------------------------------------------------------

    def _set(self, path, geometry=None, material=None, transform=None, properties=None):
        import meshcat.geometry as g

        node = self._nodes.setdefault(path, _Node(properties={}))
        update = _Node(properties={})
        if geometry is not None:
            obj = geometry if isinstance(geometry, g.Object) else g.Mesh(geometry, material)
            node.object = update.object = obj
        if transform is not None:
            node.transform = update.transform = np.asarray(transform, dtype=float)
        if properties:
            node.properties.update(properties)
            update.properties = dict(properties)
        if self._vis is not None:
            self._send(path, update)

    def _send(self, path, node):
        target = self._vis[path]
        if node.object is not None:
            target.set_object(node.object)
        for key, value in (node.properties or {}).items():
            target.set_property(key, value)
        if node.transform is not None:
            target.set_transform(node.transform)


def empty_scene_html() -> str:
    """The static HTML of Meshcat's default, empty scene (background, grid, axes): a reference picture.

    Lesson 4.
    """
    vis = _start_visualizer()
    try:
        return vis.static_html()
    finally:
        _shutdown(vis)


# --------------------------------------------------------------------------------------------------
# Server lifecycle and validation helpers
# --------------------------------------------------------------------------------------------------


def _start_visualizer():
    """Start Meshcat's server subprocess quietly and return a Visualizer whose socket cannot hang.

    The server stops with the process that started it, even one killed without running its exit
    handlers (a Jupyter kernel shut down or restarted): on Linux it is started with a parent-death signal.
    """
    import meshcat
    import zmq

    with (
        contextlib.redirect_stdout(io.StringIO()),
        _servers_die_with_parent(),
    ):  # meshcat prints the URL
        vis = meshcat.Visualizer()
    vis.window.zmq_socket.setsockopt(zmq.RCVTIMEO, SERVER_TIMEOUT_MS)
    vis.window.zmq_socket.setsockopt(zmq.SNDTIMEO, SERVER_TIMEOUT_MS)
    return vis


@contextlib.contextmanager
def _servers_die_with_parent():
    """While active, Meshcat's server subprocesses get SIGTERM when this process dies (Linux ``prctl``).

    Meshcat stops its server in an ``atexit`` handler, which a killed kernel never runs; elsewhere than
    Linux this changes nothing.
    """
    import functools
    import os
    import signal
    import subprocess
    import sys
    import types

    import meshcat.servers.zmqserver as server_module

    if not sys.platform.startswith("linux"):
        yield
        return
    import ctypes

    prctl = ctypes.CDLL(
        None, use_errno=True
    ).prctl  # resolved before the fork: the child only calls it
    parent = os.getpid()

    def die_with_parent():  # runs in the child between fork and exec
        prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before the signal was armed
            os._exit(0)

    shim = types.SimpleNamespace(
        **{
            **vars(subprocess),
            "Popen": functools.partial(subprocess.Popen, preexec_fn=die_with_parent),
        }
    )
    real = server_module.subprocess
    server_module.subprocess = shim
    try:
        yield
    finally:
        server_module.subprocess = real


def _shutdown(vis) -> None:
    """Close the ZeroMQ socket and stop the server subprocess (terminate, then kill after 5 s)."""
    window = vis.window
    with contextlib.suppress(Exception):
        window.zmq_socket.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except Exception:
            proc.kill()
            proc.wait()
    for stream in (proc.stdout, proc.stderr):
        with contextlib.suppress(Exception):
            stream.close()


def _default_wall_height(layout) -> float:
    """``layout.wall_height`` (or ``WALL_HEIGHT``), else :data:`ptzlab.world.rooms.WALL_HEIGHT`."""
    height = getattr(layout, "wall_height", getattr(layout, "WALL_HEIGHT", None))
    return WALL_HEIGHT if height is None else float(height)


def _texture_pngs(layout, count: int) -> list:
    """PNG bytes of each segment's texture tile (one encoding per distinct texture), list of ``count``."""
    from PIL import Image

    textures = getattr(layout, "textures", None)
    index = getattr(layout, "wall_texture", None)
    if textures is None or index is None:
        raise ValueError(
            "textured=True needs layout.textures (uint8 tiles) and layout.wall_texture (M,) indices"
        )
    index = np.asarray(index)
    if index.shape != (count,) or index.min() < 0 or index.max() >= len(textures):
        raise ValueError(
            f"layout.wall_texture must be ({count},) indices into {len(textures)} textures"
        )
    encoded = []
    for tile in textures:
        tile = np.asarray(tile)
        if tile.dtype != np.uint8 or tile.ndim != 3 or tile.shape[2] != 3:
            raise ValueError(
                f"textures must be uint8 (H, W, 3) tiles, got {tile.dtype} {tile.shape}"
            )
        buffer = io.BytesIO()
        Image.fromarray(tile).save(buffer, format="PNG")
        encoded.append(buffer.getvalue())
    return [encoded[i] for i in index]


def _floor_color(layout):
    """Mean colour of the layout's floor texture (its loader's error if it cannot load); grey without one."""
    name = getattr(layout, "floor_texture", None)
    if not name:
        return (200, 200, 200)
    return tuple(int(v) for v in world_textures.mean_color(world_textures.load_texture(name)))
