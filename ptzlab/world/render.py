"""First-person views of the room world: a vectorised raycaster (NumPy), one array op per batch of poses.

For a batch of N poses and S image columns, the N·S rays are intersected with all M wall segments at once
(chunked over poses to bound memory). The nearest hit gives each column its depth, its segment and the
position along that segment (texture u); each pixel row of the column then maps linearly to texture v via
the projection of the wall height. Pixels above/below the wall see the ceiling/floor: their depth depends
only on the row, and their world position (hence floor texture coordinates) is camera + depth · ray.

Camera model: pinhole, horizontal and vertical field of view 90° (square images), focal length S/2 pixels,
camera at :data:`ptzlab.world.rooms.CAMERA_HEIGHT` looking level. Column c (0 = left) looks along
``forward + x_c · right`` with ``x_c = (2(c + 0.5)/S − 1)``; because that ray's forward component is 1, the
ray parameter of a hit is directly the perpendicular depth (no fisheye correction needed).

Shading: each texture is pre-multiplied into :data:`SHADE_LEVELS` brightness levels (an "atlas"), so that a
pixel's colour is one integer gather: walls darken with distance and with their orientation to a fixed
light direction; floor and ceiling darken with distance.
"""

from __future__ import annotations

import functools

import numpy as np

from ptzlab.world import textures as tex
from ptzlab.world.rooms import FLOOR_TILE_METRES, TEXTURE_METRES, Layout

FOV_DEGREES = 90.0  # fixed: the projection below uses tan(FOV / 2) = 1 (focal length S / 2)
SHADE_LEVELS = 24
LIGHT_DIRECTION = np.array([0.6, 0.8])
FAR = 100.0
_CHUNK_RAY_SEGMENTS = 200_000  # rays x segments per chunk (bounds memory to a few MB per array)


def texture_size(size: int) -> int:
    """Texture resolution used for an S-pixel render: 64 up to S=64 (less aliasing), else 128.

    Lesson 4 §2.
    """
    return 64 if size <= 64 else 128


@functools.lru_cache(maxsize=64)
def shade_atlas(layout: Layout, tex_size: int) -> np.ndarray:
    """All textures of a layout at every shade level, flattened for a single gather.

    Returns
    -------
    numpy.ndarray
        uint8 (SHADE_LEVELS * (T + 2) * tex_size * tex_size, 3): index
        ``((level * (T + 2) + t) * tex_size + row) * tex_size + col`` where t < T are the wall textures,
        t = T the floor and t = T + 1 the ceiling.

    Lesson 4 §2.
    """
    import cv2

    tiles = list(layout.textures) + [
        tex.load_texture(layout.floor_texture),
        tex.load_texture(layout.ceiling_texture),
    ]
    tiles = [
        t
        if t.shape[0] == tex_size
        else cv2.resize(np.ascontiguousarray(t), (tex_size, tex_size), interpolation=cv2.INTER_AREA)
        for t in tiles
    ]
    stack = np.stack(tiles).astype(np.float32)  # (T+2, ts, ts, 3)
    factors = (np.arange(SHADE_LEVELS, dtype=np.float32) + 1) / SHADE_LEVELS
    atlas = np.clip(stack[None] * factors[:, None, None, None, None] + 0.5, 0, 255).astype(np.uint8)
    atlas = np.ascontiguousarray(atlas.reshape(-1, 3))
    atlas.setflags(write=False)
    return atlas


def shade_level(brightness: np.ndarray) -> np.ndarray:
    """The shade atlas level (int32 in [0, SHADE_LEVELS)) of each brightness (:func:`shade_atlas`).

    Lesson 4 §2.
    """
    return np.clip((brightness * SHADE_LEVELS).astype(np.int32) - 1, 0, SHADE_LEVELS - 1)


@functools.lru_cache(maxsize=64)
def segment_tables(layout: Layout):
    """Per wall segment of ``layout``: start point a (W, 2), direction e (W, 2), length (W,) and Lambert
    brightness (W,); cached per layout. Lesson 4 §2."""
    walls = layout.walls
    a = walls[:, 0:2].astype(np.float64)
    e = (walls[:, 2:4] - walls[:, 0:2]).astype(np.float64)
    length = layout.segment_lengths
    normal = np.stack([-e[:, 1], e[:, 0]], 1) / length[:, None]
    lambert = 0.72 + 0.28 * np.abs(normal @ LIGHT_DIRECTION)
    return a, e, length, lambert


def cast_rays(layout: Layout, poses: np.ndarray, size: int):
    """Nearest wall hit of every column ray.

    Parameters
    ----------
    layout : Layout
    poses : array (N, 3) float, (x, y, heading) metres / radians CCW
    size : int, image side S (columns)

    Returns
    -------
    depth : numpy.ndarray
        float64 (N, S) perpendicular depth in metres (FAR where nothing is hit).
    segment : numpy.ndarray
        int64 (N, S) index of the hit segment.
    u : numpy.ndarray
        float64 (N, S) position of the hit along the segment in [0, 1].

    Notes
    -----
    Works on all N poses at once (memory ~ 30 bytes x N x S x M); :func:`render_views` calls it in chunks.

    Lesson 4 §2.
    """
    poses = validate_poses(poses)
    a, e, _, _ = segment_tables(layout)
    e = e.astype(np.float32)
    x = (2 * (np.arange(size) + 0.5) / size - 1).astype(np.float32)
    c, s = np.cos(poses[:, 2]).astype(np.float32), np.sin(poses[:, 2]).astype(np.float32)
    q = (a[None] - poses[:, None, 0:2]).astype(
        np.float32
    )  # (N, M, 2), relative coordinates in float32
    fxe = c[:, None] * e[None, :, 1] - s[:, None] * e[None, :, 0]
    rxe = s[:, None] * e[None, :, 1] + c[:, None] * e[None, :, 0]
    qxe = q[..., 0] * e[None, :, 1] - q[..., 1] * e[None, :, 0]
    qxf = q[..., 0] * s[:, None] - q[..., 1] * c[:, None]
    qxr = -q[..., 0] * c[:, None] - q[..., 1] * s[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = fxe[:, None, :] + x[None, :, None] * rxe[:, None, :]  # (N, S, M)
        inv = 1.0 / denom
        t = qxe[:, None, :] * inv
        u = (qxf[:, None, :] + x[None, :, None] * qxr[:, None, :]) * inv
        valid = (t > 1e-6) & (u >= -1e-6) & (u <= 1 + 1e-6)
    t = np.where(valid, t, np.inf)
    seg = np.argmin(t, axis=2)
    depth = np.take_along_axis(t, seg[..., None], 2)[..., 0]
    uu = np.take_along_axis(u, seg[..., None], 2)[..., 0]
    miss = ~np.isfinite(depth)
    depth[miss] = FAR
    uu = np.clip(uu, 0.0, 1.0)
    uu[miss] = 0.0
    return depth.astype(np.float64), seg, uu.astype(np.float64)


def ray_distances(walls, origin, angles, far: float = 100.0) -> np.ndarray:
    """Distance along each ray from ``origin`` to the nearest wall segment (vectorised over rays x walls).

    The plots' ray caster (view cones, the depth ahead): any ray directions, in float64, Euclidean
    distance along the ray. :func:`cast_rays` is the renderer's (one ray per image column, float32,
    perpendicular depth); on the optical axis the two agree to float32 precision.

    Parameters
    ----------
    walls : array-like, shape (M, 4)
        Segments in metres.
    origin : array-like of 2 floats
        Ray start (x, y) in metres.
    angles : array-like, shape (R,)
        Ray directions in radians, counter-clockwise from +x.
    far : float
        Distance returned for rays that hit nothing (> 0).

    Returns
    -------
    numpy.ndarray
        float64 (R,) distances in metres, in (0, far].

    Lesson 4 §5.
    """
    w = np.asarray(walls, dtype=float).reshape(-1, 4)
    o = np.asarray(origin, dtype=float).reshape(2)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)[:, None, :]  # (R, 1, 2)
    a = w[None, :, :2]
    e = w[None, :, 2:] - a  # (1, M, 2)
    q = a - o  # (1, M, 2)
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = cross(d, e)
        t = cross(q, e) / denom  # distance along the ray
        s = cross(q, d) / denom  # position along the segment in [0, 1]
    hit = np.isfinite(t) & (t > 1e-9) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf).min(axis=1) if w.size else np.full(len(angles), np.inf)
    return np.minimum(t, far)


class _Buffers:
    """Scratch arrays for one chunk of n frames (reused across chunks: no large allocations per chunk)."""

    def __init__(self, n: int, size: int):
        shape = (n, size, size)
        self.raw = np.empty(shape, np.float32)
        self.tmp = np.empty(shape, np.float32)
        self.idx = np.empty(shape, np.int32)
        self.fx = np.empty(shape, np.int32)
        self.fy = np.empty(shape, np.int32)
        self.flat = np.empty(shape, bool)
        self.mask = np.empty(shape, bool)

    def view(self, n: int):
        return [getattr(self, k)[:n] for k in ("raw", "tmp", "idx", "fx", "fy", "flat", "mask")]


def _render_chunk(
    layout: Layout,
    poses: np.ndarray,
    size: int,
    atlas: np.ndarray,
    ts: int,
    buffers: _Buffers,
    out: np.ndarray,
) -> None:
    """Render ``poses`` (n, 3) into ``out`` uint8 (n, S, S, 3) using scratch ``buffers``."""
    n = len(poses)
    raw, tmp, idx, fx, fy, flat, mask = buffers.view(n)
    depth, seg, u = cast_rays(layout, poses, size)
    _, _, length, lambert = segment_tables(layout)
    n_tex = len(layout.textures)
    stride = n_tex + 2
    f = size / 2.0
    H, hc = layout.wall_height, layout.camera_height
    mod = ts - 1
    # walls: per column a base index (texture, shade level, texture column), per pixel the texture row
    texcol = (u * length[seg] * (ts / TEXTURE_METRES)).astype(np.int32) & mod
    brightness = lambert[seg] * np.clip(1.12 - 0.085 * depth, 0.22, 1.0)
    wall_base = (
        ((shade_level(brightness) * stride + layout.wall_texture[seg].astype(np.int32)) * ts) * ts
        + texcol
    ).astype(np.int32)
    rows = np.arange(size, dtype=np.float32)
    slope = (depth * (ts / (f * TEXTURE_METRES))).astype(np.float32)
    offset = ((H - hc + (0.5 - f) * depth / f) * (ts / TEXTURE_METRES)).astype(np.float32)
    np.multiply(slope[:, None, :], rows[None, :, None], out=raw)  # (n, S, S)
    raw += offset[:, None, :]
    np.less(raw, 0, out=flat)  # not a wall pixel: above or below the wall
    np.greater_equal(raw, np.float32(H / TEXTURE_METRES * ts), out=mask)
    flat |= mask
    np.copyto(idx, raw, casting="unsafe")
    idx &= mod
    idx *= ts
    idx += wall_base[:, None, :]
    # floor (below the horizon) and ceiling (above): depth per row, world position per pixel
    ry = rows + 0.5 - f
    ry[ry == 0] = 1e-3
    below = ry > 0
    flat_depth = np.where(below, hc, H - hc) * f / np.abs(ry)
    flat_bright = np.clip(1.12 - 0.085 * flat_depth, 0.22, 1.0) * np.where(below, 0.9, 1.0)
    flat_tex = np.where(below, n_tex, n_tex + 1)
    flat_base = ((shade_level(flat_bright) * stride + flat_tex) * ts * ts).astype(np.int32)
    scale = ts / FLOOR_TILE_METRES
    x = 2 * (np.arange(size) + 0.5) / size - 1
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    dx = (c[:, None] + x[None] * s[:, None]).astype(np.float32)  # (n, S) ray per column
    dy = (s[:, None] - x[None] * c[:, None]).astype(np.float32)
    fd = (flat_depth * scale).astype(np.float32)[None, :, None]
    np.multiply(fd, dx[:, None, :], out=tmp)
    tmp += (poses[:, 0] * scale).astype(np.float32)[:, None, None]
    np.copyto(fx, tmp, casting="unsafe")
    fx &= mod
    np.multiply(fd, dy[:, None, :], out=tmp)
    tmp += (poses[:, 1] * scale).astype(np.float32)[:, None, None]
    np.copyto(fy, tmp, casting="unsafe")
    fy &= mod
    fy *= ts
    fy += fx
    fy += flat_base[None, :, None]
    np.copyto(idx, fy, where=flat)
    # one gather of 3-byte texels (a void view is ~4x faster than fancy-indexing (K, 3) rows)
    np.take(atlas.view("V3").reshape(-1), idx, out=out.view("V3").reshape(n, size, size))


def validate_poses(poses) -> np.ndarray:
    """float64 (N, 3) finite poses, or ValueError naming the problem. Lesson 4 §2."""
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (3,):
        raise ValueError("poses must have shape (N, 3); for one pose pass poses[None]")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"poses must have shape (N, 3) rows (x, y, heading), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("poses must be finite (no NaN or inf)")
    return arr


#: Largest image side the renderer accepts (the paper's scale renders 256; one 2048² view is 12 MB).
MAX_IMAGE_SIZE = 2048


def check_image_size(size, name: str = "size") -> int:
    """The renderer's image side rule: an integer in [8, :data:`MAX_IMAGE_SIZE`] (pixels). Returns it as int, else ValueError.

    Lesson 4 §2.
    """
    if (
        isinstance(size, bool)
        or not isinstance(size, (int, float, np.integer, np.floating))
        or int(size) != size
    ):
        raise ValueError(f"{name} must be an integer in [8, {MAX_IMAGE_SIZE}], got {size!r}")
    if not 8 <= size <= MAX_IMAGE_SIZE:
        raise ValueError(f"{name} must be an integer in [8, {MAX_IMAGE_SIZE}] pixels, got {size!r}")
    return int(size)


def render_views(layout: Layout, poses, size: int = 64) -> np.ndarray:
    """Render first-person RGB views of a layout at a batch of poses.

    Parameters
    ----------
    layout : Layout
    poses : array (N, 3) float
        (x, y, heading) in metres and radians (counter-clockwise from +x).
    size : int
        Image side S in pixels (>= 8; 64 for the classroom preset's world, 128 for the PTZ 2C views).

    Returns
    -------
    numpy.ndarray
        uint8 (N, S, S, 3), row 0 at the top, column 0 at the left.

    Lesson 4 §2.
    """
    if not isinstance(layout, Layout):
        raise ValueError(f"layout must be a ptzlab.world.rooms.Layout, got {type(layout).__name__}")
    size = check_image_size(size)
    poses = validate_poses(poses)
    ts = texture_size(size)
    atlas = shade_atlas(layout, ts)
    out = np.empty((len(poses), size, size, 3), np.uint8)
    chunk = max(1, min(len(poses), _CHUNK_RAY_SEGMENTS // (size * max(len(layout.walls), size))))
    buffers = _Buffers(chunk, size)
    for start in range(0, len(poses), chunk):
        _render_chunk(
            layout,
            poses[start : start + chunk],
            size,
            atlas,
            ts,
            buffers,
            out[start : start + chunk],
        )
    return out
