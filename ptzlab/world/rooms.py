"""Floor plans of the room world: procedurally generated multi-room layouts with doorways and obstacles.

A :class:`Layout` is a set of 2D wall segments (metres) seen from above; the renderer extrudes them to
:data:`WALL_HEIGHT`. Ten training layouts ``'train-0'..'train-9'`` and five test layouts
``'test-0'..'test-4'`` are fixed by seed (:func:`get_layout`); training and test layouts use disjoint
texture sets (:mod:`ptzlab.world.textures`).

Generation (:func:`generate_layout`), at the scale of a home's living areas: an outer footprint of
9-14 m (long side) by 7-11 m (short side, at most the long one). One full-length interior wall across the
long side leaves an open room of at least 5.5 m along the long side by the whole short side (7-11 m), and a
strip of side rooms at least 3 m deep, split across by 0-2 more walls into 1-3 side rooms: 1-3 interior
walls in all. Each side room has a 1 m doorway into the open room (every room is reachable); a wall
between two side rooms has one with probability 1/2. The plan is then mirrored and / or transposed at
random. Furniture-like obstacles, 4-7 boxes (0.6-1.4 m along their nearest wall, 0.4-0.7 m deep, turned
at most 0.15 rad from it) and 1-3 octagonal pillars (radius 0.12-0.25 m), stand by the walls: each centre
lies within :data:`NEAR_WALL` = 1.2 m of a wall, so the middle of every room stays open, and each keeps at
least :data:`MIN_GAP` metres of clearance to walls, wall ends, doorways and the other obstacles, so an
agent of radius :data:`AGENT_RADIUS` can always pass around them. Obstacles are full height, like the
walls.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import zlib

import numpy as np

from ptzlab.world import textures as tex

WALL_HEIGHT = 2.5
"""Height of every wall and obstacle in metres."""
CAMERA_HEIGHT = 1.25
"""Height of the agent's camera above the floor in metres."""
AGENT_RADIUS = 0.2
"""Radius of the agent's circular body in metres."""
TEXTURE_METRES = 1.25
"""World size of one texture tile on walls (square tiles: two tiles per wall height)."""
FLOOR_TILE_METRES = 1.0
"""World size of one floor/ceiling texture tile."""
DOOR_WIDTH = 1.0
MIN_GAP = 0.6
"""Minimum clearance between obstacles, walls and doorways (> 2 * AGENT_RADIUS)."""
FOOTPRINT_LONG = (9.0, 14.0)
"""Range (metres) of the outer footprint's long side."""
FOOTPRINT_SHORT = (7.0, 11.0)
"""Range (metres) of the outer footprint's short side (at most the long side)."""
OPEN_ROOM_MIN = 5.5
"""Least extent (metres) of the open room along the long side (across, it spans the short side)."""
SIDE_ROOM_MIN = 3.0
"""Least depth (metres) of the strip of side rooms, and the least side of a side room."""
NEAR_WALL = 1.2
"""Every obstacle's centre lies within this many metres of a wall: furniture stands by the walls."""
BOX_COUNT = (4, 8)
"""Range [lo, hi) of the number of box obstacles drawn per layout."""
PILLAR_COUNT = (1, 4)
"""Range [lo, hi) of the number of pillars drawn per layout."""

ROOM_IDS = tuple(f"train-{i}" for i in range(10)) + tuple(f"test-{i}" for i in range(5))
"""The 15 fixed layouts: 10 for training, 5 for testing."""


def split_of(room_id: str) -> str:
    """'train' or 'test' for a room id such as 'train-3'; ValueError for an unknown id.

    Lesson 4 §1.
    """
    if room_id not in ROOM_IDS:
        raise ValueError(f"unknown room {room_id!r}; expected one of {', '.join(ROOM_IDS)}")
    return room_id.split("-")[0]


def rooms_of_split(split: str) -> tuple[str, ...]:
    """The room ids of split 'train' (10 rooms) or 'test' (5 rooms). Lesson 4 §2."""
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    return tuple(r for r in ROOM_IDS if r.startswith(split + "-"))


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Euclidean distance from every point to every segment.

    Parameters
    ----------
    points : array (P, 2) float
    segments : array (M, 4) float, rows (x0, y0, x1, y1)

    Returns
    -------
    numpy.ndarray
        float64 (P, M), distances in the points' unit.

    Lesson 4 §1.
    """
    p = np.asarray(points, np.float64)[:, None, :]
    a = segments[None, :, 0:2]
    e = segments[None, :, 2:4] - a
    ee = np.maximum((e * e).sum(-1), 1e-12)
    s = np.clip(((p - a) * e).sum(-1) / ee, 0.0, 1.0)
    closest = a + s[..., None] * e
    return np.sqrt(((p - closest) ** 2).sum(-1))


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """True where a point lies strictly inside a convex polygon.

    Parameters
    ----------
    points : array (P, 2) float
    polygon : array (K, 2) float, vertices in counter-clockwise order

    Returns
    -------
    numpy.ndarray
        bool (P,)

    Lesson 4 §1.
    """
    a = polygon
    e = np.roll(polygon, -1, axis=0) - a
    rel = points[:, None, :] - a[None]
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    return np.all(cross > 0, axis=1)


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """A room world's floor plan.

    Attributes
    ----------
    room_id : str
        Identifier such as 'train-0' (or any name for a hand-made layout).
    walls : numpy.ndarray
        float64 (M, 4) segments (x0, y0, x1, y1) in metres: outer walls, interior walls (split around
        doorways) and the edges of obstacles.
    wall_texture : numpy.ndarray
        int64 (M,) index into ``textures`` for each segment.
    textures : list of numpy.ndarray
        uint8 (H, W, 3) wall texture tiles.
    texture_names : tuple of str
        Names of ``textures`` (see :mod:`ptzlab.world.textures`).
    segment_kind : numpy.ndarray
        str (M,), 'wall' or 'obstacle'.
    bounds : tuple of float
        (xmin, ymin, xmax, ymax) of the outer walls.
    obstacles : list of numpy.ndarray
        float64 (K, 2) convex polygons (counter-clockwise) of the obstacles.
    doorways : numpy.ndarray
        float64 (D, 2) doorway centres.
    floor_texture, ceiling_texture : str
        Texture names of floor and ceiling.
    wall_height, camera_height : float
        Metres.

    Raises
    ------
    ValueError
        Malformed arrays, or a layout with no free space for an agent of radius :data:`AGENT_RADIUS`.

    Lesson 4 §1.
    """

    room_id: str
    walls: np.ndarray
    wall_texture: np.ndarray
    textures: list
    texture_names: tuple
    segment_kind: np.ndarray
    bounds: tuple
    obstacles: list = dataclasses.field(default_factory=list)
    doorways: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    floor_texture: str = "floor_parquet"
    ceiling_texture: str = tex.CEILING
    wall_height: float = WALL_HEIGHT
    camera_height: float = CAMERA_HEIGHT

    def __post_init__(self):
        walls = np.asarray(self.walls, np.float64)
        if (
            walls.ndim != 2
            or walls.shape[1] != 4
            or len(walls) == 0
            or not np.isfinite(walls).all()
        ):
            raise ValueError(
                f"layout {self.room_id!r}: walls must be a finite float array (M>0, 4), "
                f"got shape {walls.shape}"
            )
        lengths = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
        if (lengths <= 1e-9).any():
            raise ValueError(
                f"layout {self.room_id!r}: zero-length wall segment(s) {np.flatnonzero(lengths <= 1e-9)}"
            )
        wt = np.asarray(self.wall_texture, np.int64)
        if wt.shape != (len(walls),) or wt.min() < 0 or wt.max() >= len(self.textures):
            raise ValueError(
                f"layout {self.room_id!r}: wall_texture must be (M,)={len(walls)} indices into "
                f"{len(self.textures)} textures"
            )
        kind = np.asarray(self.segment_kind)
        if kind.shape != (len(walls),) or not np.isin(kind, ["wall", "obstacle"]).all():
            raise ValueError(
                f"layout {self.room_id!r}: segment_kind must be (M,) of 'wall'/'obstacle'"
            )
        xmin, ymin, xmax, ymax = (float(b) for b in self.bounds)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(
                f"layout {self.room_id!r}: bounds {self.bounds} must satisfy xmax>xmin, ymax>ymin"
            )
        if not 0 < self.camera_height < self.wall_height:
            raise ValueError(
                f"layout {self.room_id!r}: camera height {self.camera_height} must lie in "
                f"(0, wall height {self.wall_height})"
            )
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "wall_texture", wt)
        object.__setattr__(self, "segment_kind", kind)
        object.__setattr__(self, "bounds", (xmin, ymin, xmax, ymax))
        object.__setattr__(self, "obstacles", [np.asarray(p, np.float64) for p in self.obstacles])
        for arr in (walls, wt, kind):
            arr.setflags(write=False)
        grid = self.free_grid(0.1)
        if len(grid) == 0:
            raise ValueError(
                f"layout {self.room_id!r} has no free space for an agent of radius {AGENT_RADIUS} m"
            )

    @property
    def WALL_HEIGHT(self) -> float:  # noqa: N802 (the name the team's contract uses)
        """Alias of ``wall_height`` in metres."""
        return self.wall_height

    @property
    def CAMERA_HEIGHT(self) -> float:  # noqa: N802
        """Alias of ``camera_height`` in metres."""
        return self.camera_height

    @property
    def wall_colors(self) -> np.ndarray:
        """uint8 (M, 3): mean colour of each segment's texture (for Meshcat and maps)."""
        means = np.stack([tex.mean_color(t) for t in self.textures])
        return means[self.wall_texture]

    @property
    def segment_lengths(self) -> np.ndarray:
        """float64 (M,) length of each segment in metres."""
        w = self.walls
        return np.hypot(w[:, 2] - w[:, 0], w[:, 3] - w[:, 1])

    def is_free(self, xy, radius: float = AGENT_RADIUS) -> np.ndarray:
        """True where a disc of ``radius`` centred at ``xy`` touches no wall and lies in no obstacle.

        Parameters
        ----------
        xy : array (..., 2) float, metres
        radius : float, metres (>= 0)

        Returns
        -------
        numpy.ndarray
            bool (...)
        """
        if radius < 0:
            raise ValueError(f"radius must be >= 0, got {radius}")
        xy = np.asarray(xy, np.float64)
        if xy.shape[-1] != 2:
            raise ValueError(f"xy must have a last axis of 2, got shape {xy.shape}")
        flat = xy.reshape(-1, 2)
        xmin, ymin, xmax, ymax = self.bounds
        ok = (
            (flat[:, 0] > xmin + radius)
            & (flat[:, 0] < xmax - radius)
            & (flat[:, 1] > ymin + radius)
            & (flat[:, 1] < ymax - radius)
            & np.isfinite(flat).all(1)
        )
        if ok.any():
            idx = np.flatnonzero(ok)
            d = point_segment_distance(flat[idx], self.walls).min(1)
            good = d > radius
            for poly in self.obstacles:
                good &= ~points_in_polygon(flat[idx], poly)
            ok[idx] = good
        return ok.reshape(xy.shape[:-1])

    def free_grid(self, spacing: float = 0.1, radius: float = AGENT_RADIUS) -> np.ndarray:
        """float64 (P, 2): the free points of a regular grid with ``spacing`` metres."""
        xmin, ymin, xmax, ymax = self.bounds
        xs = np.arange(xmin + spacing / 2, xmax, spacing)
        ys = np.arange(ymin + spacing / 2, ymax, spacing)
        pts = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
        return pts[self.is_free(pts, radius)]

    def sample_free_poses(
        self, n: int, rng: np.random.Generator, radius: float = AGENT_RADIUS
    ) -> np.ndarray:
        """``n`` uniformly random free poses.

        Parameters
        ----------
        n : int (>= 0)
        rng : numpy.random.Generator
        radius : float, clearance in metres

        Returns
        -------
        numpy.ndarray
            float64 (n, 3) rows (x, y, heading), heading uniform in [-pi, pi).
        """
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        xmin, ymin, xmax, ymax = self.bounds
        out = np.zeros((0, 2))
        for _ in range(200):
            if len(out) >= n:
                break
            k = max(2 * (n - len(out)), 16)
            cand = np.stack([rng.uniform(xmin, xmax, k), rng.uniform(ymin, ymax, k)], 1)
            out = np.concatenate([out, cand[self.is_free(cand, radius)]])
        if len(out) < n:
            raise ValueError(
                f"layout {self.room_id!r}: could not find {n} free poses of radius {radius}"
            )
        heading = rng.uniform(-np.pi, np.pi, n)
        return np.concatenate([out[:n], heading[:, None]], 1)


def _seed(room_id: str) -> int:
    return zlib.crc32(room_id.encode())


def _box(center, size, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.asarray(center)


def _octagon(center, radius) -> np.ndarray:
    a = np.arange(8) * (2 * np.pi / 8) + np.pi / 8
    return np.stack([np.cos(a), np.sin(a)], 1) * radius + np.asarray(center)


def _polygon_edges(poly: np.ndarray) -> np.ndarray:
    return np.concatenate([poly, np.roll(poly, -1, axis=0)], 1)


def _wall_segments(fixed: float, lo: float, hi: float, doors, cuts, vertical: bool) -> list:
    """Segments of a straight wall along one axis from ``lo`` to ``hi``: 1 m doorways centred at ``doors``
    are left open, and the wall is cut at ``cuts`` (where other walls meet it, so each room's side of it
    gets its own texture)."""
    points = sorted({lo, hi, *[c for c in cuts if lo < c < hi]})
    gaps = sorted((d - DOOR_WIDTH / 2, d + DOOR_WIDTH / 2) for d in doors)
    segs = []
    for a, b in zip(points[:-1], points[1:]):
        pieces = [(a, b)]
        for g0, g1 in gaps:
            pieces = [q for p0, p1 in pieces for q in ((p0, min(p1, g0)), (max(p0, g1), p1))]
        for p0, p1 in pieces:
            if p1 - p0 > 1e-6:
                segs.append((fixed, p0, fixed, p1) if vertical else (p0, fixed, p1, fixed))
    return segs


def _place_obstacles(
    rng: np.random.Generator,
    width: float,
    height: float,
    wall_arr: np.ndarray,
    door_arr: np.ndarray,
    n_boxes: int,
    n_pillars: int,
) -> list:
    """Furniture-like obstacles against the walls: boxes aligned with their nearest wall and octagonal
    pillars, each centre within :data:`NEAR_WALL` of a wall, with :data:`MIN_GAP` of clearance."""
    ends = np.concatenate([wall_arr[:, :2], wall_arr[:, 2:]])
    obstacles: list = []
    for kind in ["box"] * n_boxes + ["pillar"] * n_pillars:
        for _ in range(300):
            centre = rng.uniform((0, 0), (width, height))
            dist = point_segment_distance(centre[None], wall_arr)[0]
            nearest = int(np.argmin(dist))
            if dist[nearest] > NEAR_WALL:
                continue
            if kind == "box":
                seg = wall_arr[nearest]
                along = math.atan2(seg[3] - seg[1], seg[2] - seg[0])
                size = (rng.uniform(0.6, 1.4), rng.uniform(0.4, 0.7))  # long side along the wall
                poly = _box(centre, size, along + rng.uniform(-0.15, 0.15))
            else:
                poly = _octagon(centre, rng.uniform(0.12, 0.25))
            edges = _polygon_edges(poly)
            if not (
                poly[:, 0].min() > MIN_GAP
                and poly[:, 0].max() < width - MIN_GAP
                and poly[:, 1].min() > MIN_GAP
                and poly[:, 1].max() < height - MIN_GAP
            ):
                continue
            if (
                point_segment_distance(poly, wall_arr).min() < MIN_GAP
                or point_segment_distance(ends, edges).min() < MIN_GAP
            ):
                continue
            if (
                len(door_arr)
                and point_segment_distance(door_arr, edges).min() < MIN_GAP + DOOR_WIDTH / 2
            ):
                continue
            if any(
                min(
                    point_segment_distance(poly, _polygon_edges(o)).min(),
                    point_segment_distance(o, edges).min(),
                )
                < MIN_GAP
                for o in obstacles
            ):
                continue
            obstacles.append(poly)
            break
    return obstacles


def generate_layout(room_id: str, seed: int, texture_names, floor_texture: str) -> Layout:
    """Generate one home-scale layout (module docstring: the ranges).

    Parameters
    ----------
    room_id : str
    seed : int
        Fixes every random choice.
    texture_names : sequence of str
        Wall textures to draw from (see :mod:`ptzlab.world.textures`).
    floor_texture : str

    Returns
    -------
    Layout

    Lesson 4 §1.
    """
    rng = np.random.default_rng(seed)
    length = rng.uniform(*FOOTPRINT_LONG)
    depth = rng.uniform(FOOTPRINT_SHORT[0], min(FOOTPRINT_SHORT[1], length))
    living = rng.uniform(
        OPEN_ROOM_MIN, length - SIDE_ROOM_MIN
    )  # the open room's extent along the long axis
    n_side = int(rng.integers(1, 4)) if depth >= 3 * SIDE_ROOM_MIN else int(rng.integers(1, 3))
    # side rooms: split the strip [living, length] x [0, depth] across the short axis
    shares = rng.uniform(0.8, 1.2, n_side)
    cuts = np.cumsum(shares / shares.sum() * depth)[:-1].tolist()
    bounds_y = [0.0] + cuts + [depth]
    # canonical frame: the main wall at x = living, side rooms on its right; walls as (fixed, lo, hi, vertical)
    main_doors = [rng.uniform(lo + 0.8, hi - 0.8) for lo, hi in zip(bounds_y[:-1], bounds_y[1:])]
    walls = _wall_segments(living, 0.0, depth, main_doors, cuts, vertical=True)
    doors = [(living, d) for d in main_doors]
    for c in cuts:
        extra = [rng.uniform(living + 0.8, length - 0.8)] if rng.random() < 0.5 else []
        walls += _wall_segments(c, living, length, extra, [], vertical=False)
        doors += [(d, c) for d in extra]
    walls += _wall_segments(0.0, 0.0, length, [], [living], vertical=False)
    walls += _wall_segments(depth, 0.0, length, [], [living], vertical=False)
    walls += _wall_segments(0.0, 0.0, depth, [], [], vertical=True)
    walls += _wall_segments(length, 0.0, depth, [], cuts, vertical=True)
    wall_arr = np.asarray(walls, np.float64)
    door_arr = np.asarray(doors, np.float64)
    # orientation: mirror the long axis and / or swap the axes, so the open room is not always on the left
    if rng.random() < 0.5:
        wall_arr[:, [0, 2]] = length - wall_arr[:, [0, 2]]
        door_arr[:, 0] = length - door_arr[:, 0]
    width, height = length, depth
    if rng.random() < 0.5:
        wall_arr, door_arr, width, height = (
            wall_arr[:, [1, 0, 3, 2]],
            door_arr[:, [1, 0]],
            depth,
            length,
        )
    n_walls = len(wall_arr)
    obstacles = _place_obstacles(
        rng,
        width,
        height,
        wall_arr,
        door_arr,
        int(rng.integers(*BOX_COUNT)),
        int(rng.integers(*PILLAR_COUNT)),
    )
    obstacle_edges = [_polygon_edges(p) for p in obstacles]
    all_walls = np.concatenate([wall_arr] + obstacle_edges) if obstacle_edges else wall_arr
    n_tex = min(len(texture_names), 6)
    chosen = tuple(rng.choice(list(texture_names), size=n_tex, replace=False))
    wall_texture = rng.integers(0, n_tex, n_walls)
    obstacle_texture = [np.full(len(e), rng.integers(0, n_tex)) for e in obstacle_edges]
    wall_texture = np.concatenate([wall_texture] + obstacle_texture)
    kinds = np.array(["wall"] * n_walls + ["obstacle"] * (len(all_walls) - n_walls))
    return Layout(
        room_id=room_id,
        walls=all_walls,
        wall_texture=wall_texture,
        textures=[tex.load_texture(n) for n in chosen],
        texture_names=chosen,
        segment_kind=kinds,
        bounds=(0.0, 0.0, width, height),
        obstacles=obstacles,
        doorways=door_arr,
        floor_texture=floor_texture,
    )


@functools.cache
def get_layout(room_id: str) -> Layout:
    """The fixed layout ``room_id`` ('train-0'..'train-9', 'test-0'..'test-4'), cached.

    Training rooms draw wall and floor textures from :data:`ptzlab.world.textures.TRAIN_WALL` /
    ``TRAIN_FLOOR``, test rooms from the disjoint ``TEST_WALL`` / ``TEST_FLOOR``.

    Lesson 4 §1.
    """
    split = split_of(room_id)
    walls = tex.TRAIN_WALL if split == "train" else tex.TEST_WALL
    floors = tex.TRAIN_FLOOR if split == "train" else tex.TEST_FLOOR
    index = int(room_id.split("-")[1])
    return generate_layout(room_id, _seed(room_id), walls, floors[index % len(floors)])


@functools.cache
def world_fingerprint() -> str:
    """A short hash of all 15 fixed layouts (geometry, textures, heights): results computed in the world
    (room views, exploration data, Table 1's rooms column, Figure 4) record it, and a result whose
    fingerprint differs from today's was computed in another world.

    Returns
    -------
    str
        16 hexadecimal characters.

    Lesson 4.
    """
    digest = hashlib.sha256()
    for room_id in ROOM_IDS:
        layout = get_layout(room_id)
        digest.update(room_id.encode())
        digest.update(np.ascontiguousarray(layout.walls).tobytes())
        digest.update(np.ascontiguousarray(layout.wall_texture).tobytes())
        digest.update(
            repr(
                (
                    layout.texture_names,
                    layout.floor_texture,
                    layout.ceiling_texture,
                    layout.wall_height,
                    layout.camera_height,
                    layout.bounds,
                )
            ).encode()
        )
    return digest.hexdigest()[:16]
