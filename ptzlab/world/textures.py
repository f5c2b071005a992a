"""Wall and floor textures of the room world: real-photo tiles (PNG files in ``assets/textures``) and
procedural patterns (stripes, tiles, wallpaper, wood, computed deterministically in code).

Training rooms and test rooms draw from DISJOINT texture sets (:data:`TRAIN_WALL`, :data:`TEST_WALL`,
:data:`TRAIN_FLOOR`, :data:`TEST_FLOOR`), so that the test rooms are visually new to anything trained on
the training rooms. None of the procedural patterns is one of the noise kinds of ``ptzlab.noise.fields``.

Noise textures (the noise rooms, ``ptzlab.world.noise_rooms``) are named ``'noise/<kind>/<seed>'``: the tile is
``ptzlab.noise.fields.generate(kind, 1, size, seed=seed)[0]``, made on demand and never read from a file
(:func:`noise_texture_name`, :func:`parse_noise_texture`, :func:`noise_texture`).

Photo textures are derived from images that ship with scikit-image (``skimage.data``), all CC0 / public
domain (see ``assets/textures/README.md``). They are written once by :func:`build_photo_textures`
(``python -m ptzlab.world.textures``) and read back with :func:`load_texture`; a missing or unreadable
file raises :class:`TextureError` naming the file and the command that rebuilds it.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

import ptzlab.base.data_paths as data_paths
from ptzlab.noise import fields as noise_fields

TEXTURE_SIZE = 128
"""Side in pixels of every texture tile (uint8 (128, 128, 3))."""

# name -> (skimage.data function, crop (row0, col0, side) in source pixels, tint RGB for gray sources)
PHOTO_SOURCES = {
    "brick": ("brick", (0, 0, 512), (190, 95, 70)),
    "grass": ("grass", (0, 0, 256), (110, 170, 80)),
    "coffee": ("coffee", (40, 60, 300), None),
    "astronaut": ("astronaut", (300, 260, 200), None),
    "camera": ("camera", (0, 0, 512), (200, 190, 170)),
    "coins": ("coins", (0, 0, 303), (215, 185, 120)),
    "text": ("text", (0, 0, 172), (235, 230, 215)),
    "gravel": ("gravel", (0, 0, 256), (170, 160, 150)),
    "chelsea": ("chelsea", (20, 120, 260), None),
    "rocket": ("rocket", (100, 200, 300), None),
    "hubble": ("hubble_deep_field", (200, 200, 400), None),
    "ihc": ("immunohistochemistry", (0, 0, 256), None),
    "cell": ("cell", (100, 100, 400), (150, 190, 210)),
    "retina": ("retina", (400, 400, 500), None),
}

TRAIN_WALL = (
    "brick",
    "grass",
    "coffee",
    "astronaut",
    "camera",
    "coins",
    "text",
    "stripes_v",
    "tiles",
    "dots",
    "plaid",
    "wood",
)
"""Wall textures of the training rooms."""
TEST_WALL = (
    "gravel",
    "chelsea",
    "rocket",
    "hubble",
    "ihc",
    "cell",
    "retina",
    "stripes_h",
    "diamonds",
    "chevron",
    "bricks_proc",
)
"""Wall textures of the test rooms (disjoint from :data:`TRAIN_WALL`)."""
TRAIN_FLOOR = ("floor_parquet", "floor_checker")
TEST_FLOOR = ("floor_planks", "floor_hex")
CEILING = "ceiling"


class TextureError(FileNotFoundError, ValueError):
    """A texture file is missing or unreadable, or a texture name is unknown. Lesson 4 §2."""


NOISE_PREFIX = "noise/"
NOISE_TEXTURE_KINDS = ("perlin", "fractal", "shapes")
"""The ``ptzlab.noise.fields`` kinds a noise texture may be (the paper's all-noise mix)."""


def noise_texture_name(kind: str, seed: int) -> str:
    """The texture name of the ``ptzlab.noise.fields`` image ``generate(kind, 1, S, seed=seed)[0]``: ``'noise/<kind>/<seed>'``.

    Lesson 3 §4.
    """
    if kind not in NOISE_TEXTURE_KINDS:
        raise TextureError(f"noise texture kind must be one of {NOISE_TEXTURE_KINDS}, got {kind!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise TextureError(f"noise texture seed must be an integer >= 0, got {seed!r}")
    return f"{NOISE_PREFIX}{kind}/{int(seed)}"


def parse_noise_texture(name: str) -> tuple[str, int] | None:
    """``(kind, seed)`` of a noise texture name, or None for any other name (a photo, a pattern, a file).

    Lesson 3 §4.
    """
    if not isinstance(name, str) or not name.startswith(NOISE_PREFIX):
        return None
    parts = name[len(NOISE_PREFIX) :].split("/")
    if len(parts) != 2 or parts[0] not in NOISE_TEXTURE_KINDS or not parts[1].isdigit():
        return None
    return parts[0], int(parts[1])


def noise_texture(name: str, size: int = TEXTURE_SIZE) -> np.ndarray:
    """The tile of noise texture ``name`` at side ``size``: uint8 (size, size, 3), made by ``ptzlab.noise.fields``.

    Lesson 3 §4.
    """
    parsed = parse_noise_texture(name)
    if parsed is None:
        raise TextureError(
            f"{name!r} is not a noise texture name ('noise/<kind>/<seed>', kind in {NOISE_TEXTURE_KINDS})"
        )
    kind, seed = parsed
    return np.ascontiguousarray(noise_fields.generate(kind, 1, size, seed=seed)[0])


def texture_path(name: str) -> Path:
    """The PNG file of photo texture ``name``: ``textures/<name>.png`` where :mod:`ptzlab.base.data_paths` finds it.

    Raises :class:`TextureError` (one line: the folders searched, the command that rebuilds it) when no
    searched folder holds it. Lesson 4 §2."""
    try:
        return data_paths.find(f"textures/{name}.png")
    except data_paths.DataMissing as err:
        raise TextureError(str(err)) from None


def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    return y, x


def _rgb(mask_or_mix: np.ndarray, color_a, color_b) -> np.ndarray:
    """Blend two colours with weights ``mask_or_mix`` in [0, 1] (H, W) -> uint8 (H, W, 3)."""
    a = np.asarray(color_a, np.float32)
    b = np.asarray(color_b, np.float32)
    m = np.clip(mask_or_mix, 0, 1)[..., None]
    return np.clip(a * (1 - m) + b * m, 0, 255).astype(np.uint8)


def _grain(size: int, seed: int, amount: float) -> np.ndarray:
    """Fine multiplicative grain (H, W) around 1 so flat patterns are not perfectly uniform."""
    rng = np.random.default_rng(seed)
    g = rng.normal(0, 1, (size // 4, size // 4)).astype(np.float32)
    g = np.kron(g, np.ones((4, 4), np.float32))
    return 1 + amount * g


def procedural_texture(name: str, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A procedural pattern tile.

    Parameters
    ----------
    name : str
        One of ``stripes_v, stripes_h, tiles, dots, plaid, wood, diamonds, chevron, bricks_proc,
        floor_parquet, floor_checker, floor_planks, floor_hex, ceiling``.
    size : int
        Side of the square tile in pixels (>= 8).

    Returns
    -------
    numpy.ndarray
        uint8 (size, size, 3), periodic so that it tiles seamlessly.

    Lesson 4 §2.
    """
    if size < 8:
        raise ValueError(f"texture size must be >= 8, got {size}")
    y, x = _grid(size)
    two_pi = 2 * np.pi
    if name == "stripes_v":
        m = (np.sin(two_pi * 6 * x) > 0.3).astype(np.float32)
        img = _rgb(m, (225, 215, 180), (70, 110, 150))
    elif name == "stripes_h":
        m = 0.5 + 0.5 * np.sin(two_pi * 5 * y)
        img = _rgb(m, (240, 200, 160), (120, 60, 90))
    elif name == "tiles":
        gx = (np.mod(x * 4, 1) < 0.08) | (np.mod(y * 4, 1) < 0.08)
        cell = (np.floor(x * 4) + np.floor(y * 4)) % 2
        img = _rgb(0.25 * cell + 0.75 * gx, (235, 235, 225), (60, 70, 80))
    elif name == "dots":
        d = np.hypot(np.mod(x * 5, 1) - 0.5, np.mod(y * 5, 1) - 0.5)
        img = _rgb((d < 0.22).astype(np.float32), (210, 225, 235), (200, 80, 60))
    elif name == "plaid":
        m = 0.5 * (np.sin(two_pi * 4 * x) > 0.5) + 0.5 * (np.sin(two_pi * 4 * y) > 0.5)
        img = _rgb(m, (40, 90, 60), (220, 200, 90))
    elif name == "wood":
        ring = np.sin(two_pi * (6 * x + 0.6 * np.sin(two_pi * 2 * y)))
        img = _rgb(0.5 + 0.5 * ring, (150, 95, 50), (95, 55, 25))
    elif name == "diamonds":
        d = np.abs(np.mod(x * 4, 1) - 0.5) + np.abs(np.mod(y * 4, 1) - 0.5)
        img = _rgb((d < 0.35).astype(np.float32), (90, 60, 130), (230, 220, 150))
    elif name == "chevron":
        m = np.mod(6 * y + 3 * np.abs(np.mod(x * 4, 1) - 0.5), 1) < 0.5
        img = _rgb(m.astype(np.float32), (40, 40, 45), (240, 150, 60))
    elif name == "bricks_proc":
        row = np.floor(y * 8)
        shift = 0.5 * (row % 2)
        mortar = (np.mod(y * 8, 1) < 0.12) | (np.mod(x * 4 + shift, 1) < 0.06)
        img = _rgb(mortar.astype(np.float32), (120, 130, 150), (225, 225, 220))
    elif name == "floor_parquet":
        bx, by = np.floor(x * 4), np.floor(y * 4)
        horiz = (bx + by) % 2
        lines = np.where(horiz > 0, np.mod(y * 16, 1), np.mod(x * 16, 1)) < 0.12
        img = _rgb(0.35 * horiz + 0.65 * lines, (170, 120, 70), (90, 55, 30))
    elif name == "floor_checker":
        cell = (np.floor(x * 2) + np.floor(y * 2)) % 2
        img = _rgb(cell, (200, 195, 185), (60, 60, 70))
    elif name == "floor_planks":
        row = np.floor(y * 6)
        seam = (np.mod(y * 6, 1) < 0.08) | (np.mod(x + 0.37 * row, 1) < 0.03)
        tone = 0.3 * np.mod(row * 0.618, 1)
        img = _rgb(np.maximum(tone, seam.astype(np.float32)), (205, 170, 120), (80, 60, 40))
    elif name == "floor_hex":
        u = x * 4 + 0.5 * np.floor(y * 4)
        d = np.maximum(np.abs(np.mod(u, 1) - 0.5), np.abs(np.mod(y * 4, 1) - 0.5))
        img = _rgb(
            (d > 0.42).astype(np.float32) + 0.3 * (np.floor(u) % 2), (120, 150, 170), (30, 40, 60)
        )
    elif name == "ceiling":
        m = ((np.mod(x * 2, 1) < 0.03) | (np.mod(y * 2, 1) < 0.03)).astype(np.float32)
        img = _rgb(m, (235, 235, 230), (170, 170, 165))
    else:
        raise TextureError(f"unknown procedural texture {name!r}")
    seed = sum(ord(c) for c in name)
    return np.clip(img.astype(np.float32) * _grain(size, seed, 0.06)[..., None], 0, 255).astype(
        np.uint8
    )


PROCEDURAL = (
    "stripes_v",
    "stripes_h",
    "tiles",
    "dots",
    "plaid",
    "wood",
    "diamonds",
    "chevron",
    "bricks_proc",
    "floor_parquet",
    "floor_checker",
    "floor_planks",
    "floor_hex",
    "ceiling",
)


def photo_tile(name: str, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Cut and resize the photo texture ``name`` from ``skimage.data`` (used by :func:`build_photo_textures`).

    Returns
    -------
    numpy.ndarray
        uint8 (size, size, 3); gray sources are tinted with the colour in :data:`PHOTO_SOURCES`.

    Lesson 4 §2.
    """
    import cv2
    import skimage.data

    if name not in PHOTO_SOURCES:
        raise TextureError(f"unknown photo texture {name!r}; known: {sorted(PHOTO_SOURCES)}")
    func, (r0, c0, side), tint = PHOTO_SOURCES[name]
    img = np.asarray(getattr(skimage.data, func)())
    img = img[r0 : r0 + side, c0 : c0 + side]
    if img.ndim == 3:
        img = img[..., :3]
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    if img.ndim == 2:
        g = img.astype(np.float32)
        g = (g - g.min()) / max(float(g.max() - g.min()), 1.0)
        img = (0.35 + 0.65 * g)[..., None] * np.asarray(tint, np.float32)[None, None]
    else:
        f = img.astype(np.float32)
        lo, hi = np.percentile(f, 2), np.percentile(f, 98)
        img = (f - lo) / max(hi - lo, 1.0) * 235 + 10
    return np.clip(img, 0, 255).astype(np.uint8)


def build_photo_textures(directory: Path | None = None) -> list[Path]:
    """Write every photo texture as ``<name>.png`` into ``directory`` (default ``textures/`` of
    :func:`ptzlab.base.data_paths.output_root`: the checkout's ``assets/``, never the installed package).

    Lesson 4 §2.
    """
    import cv2

    directory = Path(directory) if directory is not None else data_paths.output_path("textures")
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name in PHOTO_SOURCES:
        path = directory / f"{name}.png"
        if not cv2.imwrite(str(path), cv2.cvtColor(photo_tile(name), cv2.COLOR_RGB2BGR)):
            raise TextureError(f"could not write texture {path}")
        written.append(path)
    return written


def read_texture_file(path: Path | str) -> np.ndarray:
    """Read one texture PNG as uint8 (H, W, 3) RGB; missing or unreadable -> :class:`TextureError`.

    Lesson 4 §2.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise TextureError(
            f"texture file {path} is missing; rebuild it with `python -m ptzlab.world.textures`"
        )
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3 or img.shape[0] < 8 or img.shape[1] < 8:
        raise TextureError(
            f"texture file {path} is unreadable (not a colour image of at least 8x8 pixels); "
            "rebuild it with `python -m ptzlab.world.textures`"
        )
    return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))


@functools.cache
def _cached(name: str, size: int) -> np.ndarray:
    import cv2

    if parse_noise_texture(name) is not None:
        img = noise_texture(name, size)
    elif name in PROCEDURAL:
        img = procedural_texture(name, size)
    elif name in PHOTO_SOURCES:
        img = read_texture_file(texture_path(name))
        if img.shape[:2] != (size, size):
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    else:
        raise TextureError(
            f"unknown texture {name!r}; known: {sorted(PROCEDURAL + tuple(PHOTO_SOURCES))}"
        )
    img.setflags(write=False)
    return img


def load_texture(name: str, size: int = TEXTURE_SIZE) -> np.ndarray:
    """One texture tile by name: uint8 (size, size, 3), read-only, cached.

    Raises
    ------
    TextureError
        Unknown name, or the PNG of a photo texture is missing/unreadable.

    Lesson 4 §2.
    """
    if not isinstance(name, str):
        raise TextureError(f"texture name must be a str, got {name!r}")
    return _cached(name, int(size))


def mean_color(texture: np.ndarray) -> np.ndarray:
    """Mean RGB of a texture, uint8 (3,). Lesson 4 §2."""
    return np.asarray(texture, np.float32).reshape(-1, 3).mean(0).round().astype(np.uint8)


def main() -> int:
    """Write the photo texture tiles (:func:`build_photo_textures`) and print their paths; returns 0. Lesson 4 §2."""
    for path in build_photo_textures():
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
