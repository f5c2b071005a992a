"""Floor plans of the room world: procedurally generated multi-room layouts with doorways and obstacles.

A :class:`Layout` is a set of 2D wall segments (metres) seen from above; the renderer extrudes them to
:data:`WALL_HEIGHT`. Ten training layouts ``'train-0'..'train-9'`` and five test layouts
``'test-0'..'test-4'`` are fixed by seed (:func:`get_layout`); training and test layouts use disjoint
texture sets (:mod:`ptzlab.world.textures`).

Generation (:func:`generate_layout`): an outer rectangle of 6-9 m by 5-8 m is split by one full-length
interior wall, and each half possibly again by a perpendicular wall, into 2-4 rooms; every interior wall has
a 1 m doorway, so every room is reachable. Rotated boxes (cabinets, tables) and octagonal pillars are
placed with at least :data:`MIN_GAP` metres of clearance to walls, doorways and each other, so an agent of
radius :data:`AGENT_RADIUS` can always pass around them. Obstacles are full height, like the walls.
"""
from __future__ import annotations

import dataclasses
import hashlib
import functools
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

ROOM_IDS = tuple(f"train-{i}" for i in range(10)) + tuple(f"test-{i}" for i in range(5))
"""The 15 fixed layouts: 10 for training, 5 for testing."""


def split_of(room_id: str) -> str:
    """'train' or 'test' for a room id such as 'train-3'; ValueError for an unknown id."""
    if room_id not in ROOM_IDS:
        raise ValueError(f"unknown room {room_id!r}; expected one of {', '.join(ROOM_IDS)}")
    return room_id.split("-")[0]


def rooms_of_split(split: str) -> tuple[str, ...]:
    """The room ids of split 'train' (10 rooms) or 'test' (5 rooms)."""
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
        if walls.ndim != 2 or walls.shape[1] != 4 or len(walls) == 0 or not np.isfinite(walls).all():
            raise ValueError(f"layout {self.room_id!r}: walls must be a finite float array (M>0, 4), "
                             f"got shape {walls.shape}")
        lengths = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
        if (lengths <= 1e-9).any():
            raise ValueError(f"layout {self.room_id!r}: zero-length wall segment(s) {np.flatnonzero(lengths <= 1e-9)}")
        wt = np.asarray(self.wall_texture, np.int64)
        if wt.shape != (len(walls),) or wt.min() < 0 or wt.max() >= len(self.textures):
            raise ValueError(f"layout {self.room_id!r}: wall_texture must be (M,)={len(walls)} indices into "
                             f"{len(self.textures)} textures")
        kind = np.asarray(self.segment_kind)
        if kind.shape != (len(walls),) or not np.isin(kind, ["wall", "obstacle"]).all():
            raise ValueError(f"layout {self.room_id!r}: segment_kind must be (M,) of 'wall'/'obstacle'")
        xmin, ymin, xmax, ymax = (float(b) for b in self.bounds)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"layout {self.room_id!r}: bounds {self.bounds} must satisfy xmax>xmin, ymax>ymin")
        if not 0 < self.camera_height < self.wall_height:
            raise ValueError(f"layout {self.room_id!r}: camera height {self.camera_height} must lie in "
                             f"(0, wall height {self.wall_height})")
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "wall_texture", wt)
        object.__setattr__(self, "segment_kind", kind)
        object.__setattr__(self, "bounds", (xmin, ymin, xmax, ymax))
        object.__setattr__(self, "obstacles", [np.asarray(p, np.float64) for p in self.obstacles])
        for arr in (walls, wt, kind):
            arr.setflags(write=False)
        grid = self.free_grid(0.1)
        if len(grid) == 0:
            raise ValueError(f"layout {self.room_id!r} has no free space for an agent of radius {AGENT_RADIUS} m")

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
        ok = ((flat[:, 0] > xmin + radius) & (flat[:, 0] < xmax - radius)
              & (flat[:, 1] > ymin + radius) & (flat[:, 1] < ymax - radius) & np.isfinite(flat).all(1))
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

    def sample_free_poses(self, n: int, rng: np.random.Generator, radius: float = AGENT_RADIUS) -> np.ndarray:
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
            raise ValueError(f"layout {self.room_id!r}: could not find {n} free poses of radius {radius}")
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


def _wall_with_door(fixed: float, lo: float, hi: float, door: float, vertical: bool) -> list:
    """Segments of a wall along one axis from lo to hi with a doorway centred at ``door``."""
    pieces = [(lo, door - DOOR_WIDTH / 2), (door + DOOR_WIDTH / 2, hi)]
    segs = []
    for a, b in pieces:
        if b - a > 1e-6:
            segs.append((fixed, a, fixed, b) if vertical else (a, fixed, b, fixed))
    return segs


def generate_layout(room_id: str, seed: int, texture_names, floor_texture: str) -> Layout:
    """Generate one multi-room layout.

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
    """
    rng = np.random.default_rng(seed)
    width, height = rng.uniform(6.0, 9.0), rng.uniform(5.0, 8.0)
    vertical_first = width >= height
    walls: list = []
    doors: list = []
    junctions = {"bottom": [], "top": [], "left": [], "right": []}
    if vertical_first:
        sx = rng.uniform(0.4, 0.6) * width
        d = rng.uniform(1.0, height - 1.0)
        walls += _wall_with_door(sx, 0, height, d, vertical=True)
        doors.append((sx, d))
        junctions["bottom"].append(sx)
        junctions["top"].append(sx)
        for lo, hi, side in ((0.0, sx, "left"), (sx, width, "right")):
            if rng.random() < 0.75 and hi - lo > 2.5:
                sy = rng.uniform(0.4, 0.6) * height
                dd = rng.uniform(lo + 0.8, hi - 0.8)
                walls += _wall_with_door(sy, lo, hi, dd, vertical=False)
                doors.append((dd, sy))
                junctions[side].append(sy)
    else:
        sy = rng.uniform(0.4, 0.6) * height
        d = rng.uniform(1.0, width - 1.0)
        walls += _wall_with_door(sy, 0, width, d, vertical=False)
        doors.append((d, sy))
        junctions["left"].append(sy)
        junctions["right"].append(sy)
        for lo, hi, side in ((0.0, sy, "bottom"), (sy, height, "top")):
            if rng.random() < 0.75 and hi - lo > 2.5:
                sx = rng.uniform(0.4, 0.6) * width
                dd = rng.uniform(lo + 0.8, hi - 0.8)
                walls += _wall_with_door(sx, lo, hi, dd, vertical=True)
                doors.append((sx, dd))
                junctions[side].append(sx)
    # outer walls, split where interior walls meet them so each room's wall has its own texture
    for side, fixed, length, vertical in (("bottom", 0.0, width, False), ("top", height, width, False),
                                          ("left", 0.0, height, True), ("right", width, height, True)):
        cuts = [0.0] + sorted(junctions[side]) + [length]
        for a, b in zip(cuts[:-1], cuts[1:]):
            walls.append((fixed, a, fixed, b) if vertical else (a, fixed, b, fixed))
    n_walls = len(walls)
    wall_arr = np.asarray(walls, np.float64)
    door_arr = np.asarray(doors, np.float64)

    obstacles: list = []
    n_boxes, n_pillars = int(rng.integers(3, 7)), int(rng.integers(1, 4))
    wanted = ["box"] * n_boxes + ["pillar"] * n_pillars
    for kind in wanted:
        for _ in range(100):
            if kind == "box":
                size = rng.uniform(0.4, 1.1, 2)
                poly = _box(rng.uniform((0, 0), (width, height)), size, rng.uniform(0, np.pi))
            else:
                poly = _octagon(rng.uniform((0, 0), (width, height)), rng.uniform(0.12, 0.25))
            inside = (poly[:, 0].min() > MIN_GAP and poly[:, 0].max() < width - MIN_GAP
                      and poly[:, 1].min() > MIN_GAP and poly[:, 1].max() < height - MIN_GAP)
            if not inside:
                continue
            if point_segment_distance(poly, wall_arr).min() < MIN_GAP:
                continue
            edges = _polygon_edges(poly)
            if len(door_arr) and point_segment_distance(door_arr, edges).min() < MIN_GAP + DOOR_WIDTH / 2:
                continue
            if any(min(point_segment_distance(poly, _polygon_edges(o)).min(),
                       point_segment_distance(o, edges).min()) < MIN_GAP for o in obstacles):
                continue
            obstacles.append(poly)
            break
    obstacle_edges = [_polygon_edges(p) for p in obstacles]
    all_walls = np.concatenate([wall_arr] + obstacle_edges) if obstacle_edges else wall_arr
    n_tex = min(len(texture_names), 6)
    chosen = tuple(rng.choice(list(texture_names), size=n_tex, replace=False))
    wall_texture = rng.integers(0, n_tex, n_walls)
    obstacle_texture = [np.full(len(e), rng.integers(0, n_tex)) for e in obstacle_edges]
    wall_texture = np.concatenate([wall_texture] + obstacle_texture)
    kinds = np.array(["wall"] * n_walls + ["obstacle"] * (len(all_walls) - n_walls))
    return Layout(room_id=room_id, walls=all_walls, wall_texture=wall_texture,
                  textures=[tex.load_texture(n) for n in chosen], texture_names=chosen,
                  segment_kind=kinds, bounds=(0.0, 0.0, width, height), obstacles=obstacles,
                  doorways=door_arr, floor_texture=floor_texture)


@functools.lru_cache(maxsize=None)
def get_layout(room_id: str) -> Layout:
    """The fixed layout ``room_id`` ('train-0'..'train-9', 'test-0'..'test-4'), cached.

    Training rooms draw wall and floor textures from :data:`ptzlab.world.textures.TRAIN_WALL` /
    ``TRAIN_FLOOR``, test rooms from the disjoint ``TEST_WALL`` / ``TEST_FLOOR``.
    """
    split = split_of(room_id)
    walls = tex.TRAIN_WALL if split == "train" else tex.TEST_WALL
    floors = tex.TRAIN_FLOOR if split == "train" else tex.TEST_FLOOR
    index = int(room_id.split("-")[1])
    return generate_layout(room_id, _seed(room_id), walls, floors[index % len(floors)])


@functools.lru_cache(maxsize=None)
def world_fingerprint() -> str:
    """A short hash of all 15 fixed layouts (geometry, textures, heights): results computed in the world
    (room views, exploration data, Table 1's rooms column, Figure 4) record it, and a result whose
    fingerprint differs from today's was computed in another world.

    Returns
    -------
    str
        16 hexadecimal characters.
    """
    digest = hashlib.sha256()
    for room_id in ROOM_IDS:
        layout = get_layout(room_id)
        digest.update(room_id.encode())
        digest.update(np.ascontiguousarray(layout.walls).tobytes())
        digest.update(np.ascontiguousarray(layout.wall_texture).tobytes())
        digest.update(repr((layout.texture_names, layout.floor_texture, layout.ceiling_texture,
                            layout.wall_height, layout.camera_height, layout.bounds)).encode())
    return digest.hexdigest()[:16]
