"""Data sets of 2C×2C RGB images: the paper's noise sets, the photos test domain, room views.

``load(name, count, size, seed)`` returns ``uint8 (N, S, S, 3)``. Generated sets are built once, in
chunks with a progress bar, into the cache (``ptzlab.data.cache``:
``cache_dir()/<name>-s<size>-n<count>-seed<seed>/`` as ``images.npy`` plus ``manifest.json``); a later
call with the same arguments reuses them. The manifest's ``complete`` flag is written last and
atomically, and the images' size and SHA-256 are checked on every load, so a build that was interrupted
(or a damaged file) is detected and rebuilt, never used. The room sets' manifests record the world they
were rendered in (``world``: ``ptzlab.world.rooms.world_fingerprint()``); a set of another world is
rebuilt. Folders of PNG files (``python -m ptzlab noise``) are ``ptzlab.data.image_folders``.

Names (``NAMES``):

===================  ==================================================================================
``all_noise``        the paper's mix: 1/4 Perlin, 1/4 fractal, 1/2 random shapes (half overlapping, half
                     not), interleaved so that every prefix has the same mix
``all_noise_plus``   beyond the paper: 1/6 each of Perlin, fractal, shapes overlapping, shapes not, dead
                     leaves and spectral, interleaved the same way
``all_noise_tiled``  beyond the paper: ``all_noise_plus`` with tiled (wallpaper) noise added, 1/7 of the
                     images each of the seven slots, interleaved the same way
``perlin``           Perlin noise, periods 2/4/8              (``ptzlab.noise.fields.perlin``)
``fractal``          fractal noise, periods 2/4/8, 1-5 octaves (``ptzlab.noise.fields.fractal``)
``shapes``           random shapes, alternately overlapping and not
``gaussian``         per-pixel Gaussian noise, the negative control
``dead_leaves``      occluding discs with power-law radii (beyond the paper)
``spectral``         1/f^alpha Gaussian fields (beyond the paper)
``tiled``            rectangles that repeat one small tile, on spectral noise (beyond the paper)
``photos``           real photographs shipped with scikit-image, cut into S×S windows (a test domain)
``rooms_train``      first-person views at random poses in the training rooms (``ptzlab.world.views``)
``rooms_test``       the same in the held-out test rooms (a test domain)
``noise_rooms``      the same in the noise rooms (``ptzlab.world.noise_rooms``): every texture generated noise
===================  ==================================================================================

The rendered motion-pair sets (``PAIR_SET_NAMES``: ``noise_rooms``, ``noise_rooms_val``, ``rooms_motion``)
are pairs of views with labels: ``ptzlab.data.pair_sets.load_pairs``.

Single-kind noise sets equal the generator's output: ``load('fractal', n, s, seed)`` is
``ptzlab.noise.fields.fractal(n, s, seed=seed)`` byte for byte.
"""

from __future__ import annotations

import importlib
import os
import time
from pathlib import Path

import numpy as np

from ptzlab.base.inputs import InputError
from ptzlab.base.output_files import (
    file_sha256,
    locked,
    reserve_blocks,
    space_checked,
    write_json_atomic,
)
from ptzlab.base.progress import progress_bar
from ptzlab.data.cache import (
    GENERATOR_VERSION,
    RENDERED_SETS,
    _remove_stale,
    _valid_set,
    _world_record,
    cache_path,
    read_manifest,
)
from ptzlab.noise import fields as noise

__all__ = [
    "NAMES",
    "PAIR_SET_NAMES",
    "load",
    "build_chunk",
    "grey_images",
    "photo_windows",
    "source_photos",
    "PHOTO_SOURCES",
    "fitting_octaves",
    "DatasetUnavailableError",
]

NAMES = (
    "all_noise",
    "all_noise_plus",
    "all_noise_tiled",
    "perlin",
    "fractal",
    "shapes",
    "gaussian",
    "dead_leaves",
    "spectral",
    "tiled",
    "photos",
    "rooms_train",
    "rooms_test",
    "noise_rooms",
)

# the rendered motion-pair sets (ptzlab.data.pair_sets.load_pairs), not image sets: load refuses them
PAIR_SET_NAMES = ("noise_rooms", "noise_rooms_val", "rooms_motion")
CHUNK = 256  # images per generation chunk (any value gives the same bytes)

# The interleaving patterns: position i of a set is made by pattern[i % len(pattern)], as image
# i // len(pattern) of that slot's stream (each slot has its own seed).
_ALL_NOISE = (
    ("perlin", {}),
    ("fractal", {}),
    ("shapes", {"overlapping": True}),
    ("shapes", {"overlapping": False}),
)
_ALL_NOISE_PLUS = _ALL_NOISE + (("dead_leaves", {}), ("spectral", {}))
_PATTERNS = {
    "all_noise": _ALL_NOISE,
    "all_noise_plus": _ALL_NOISE_PLUS,
    "all_noise_tiled": _ALL_NOISE_PLUS + (("tiled", {}),),
    "shapes": (("shapes", {"overlapping": True}), ("shapes", {"overlapping": False})),
    "perlin": (("perlin", {}),),
    "fractal": (("fractal", {}),),
    "gaussian": (("gaussian", {}),),
    "dead_leaves": (("dead_leaves", {}),),
    "spectral": (("spectral", {}),),
    "tiled": (("tiled", {}),),
    "photos": (("photos", {}),),
}

_DESCRIPTIONS = {
    "all_noise": "1/4 perlin + 1/4 fractal + 1/4 shapes (overlapping) + 1/4 shapes (non-overlapping), "
    "interleaved by index modulo 4",
    "all_noise_plus": "1/6 each: perlin, fractal, shapes (overlapping), shapes (non-overlapping), dead leaves, "
    "spectral, interleaved by index modulo 6",
    "all_noise_tiled": "1/7 each: perlin, fractal, shapes (overlapping), shapes (non-overlapping), dead leaves, "
    "spectral, tiled, interleaved by index modulo 7",
    "shapes": "random shapes, even indices overlapping, odd indices non-overlapping",
    "perlin": "Perlin noise, periods {2,4,8}, clip or min-max 50/50",
    "fractal": "fractal noise, periods {2,4,8}, octaves 1-5 (fewer if the side is not a multiple of 128), "
    "persistence 0.5, lacunarity 2, clip or min-max",
    "gaussian": "i.i.d. per-pixel Gaussian noise, mean 127.5, std 64",
    "dead_leaves": "dead leaves: opaque discs, radii ~ r^-3 in [S/64, S/4]",
    "spectral": "Gaussian fields with power spectrum 1/f^alpha, alpha ~ U(1, 3)",
    "tiled": "1-3 rectangles (sides S/4-S) each repeating one tile (sides S/16-S/4) cut from dead leaves or "
    "spectral noise, on a spectral background",
    "photos": "windows of real photographs from skimage.data (see datasets/README.md)",
    "rooms_train": "first-person views at random poses in the training rooms",
    "rooms_test": "first-person views at random poses in the held-out test rooms",
    "noise_rooms": "first-person views at random poses in the noise rooms (every texture generated noise)",
}


class DatasetUnavailableError(InputError):
    """A data set that needs a part of ptzlab (or data) that is not available here. Lesson 1 §9."""


# ----------------------------------------------------------------------------------------------
# photos: real photographs shipped with scikit-image
# ----------------------------------------------------------------------------------------------
#: skimage.data function -> (what it shows, source, licence) as its docstring states them
PHOTO_SOURCES = {
    "astronaut": ("astronaut Eileen Collins", "NASA Great Images database", "public domain"),
    "chelsea": ("Chelsea the cat", "photograph by Stefan van der Walt", "CC0"),
    "coffee": (
        "a coffee cup on a wooden table",
        "photograph by Rachel Michetti, Pikolo Espresso Bar",
        "CC0",
    ),
    "rocket": ("DSCOVR launch on Falcon 9", "SpaceX Photos (Flickr)", "public domain"),
    "immunohistochemistry": (
        "IHC-stained colonic glands (colour micrograph)",
        "Center for Microscopy And Molecular Imaging (CMMI)",
        "no known copyright restrictions",
    ),
}


def source_photos() -> list[np.ndarray]:
    """The source photographs, uint8 (H, W, 3) each, in the order of ``PHOTO_SOURCES``.
    Lesson 1 §6."""
    import skimage.data

    return [np.ascontiguousarray(getattr(skimage.data, name)()[..., :3]) for name in PHOTO_SOURCES]


def grey_images(images: np.ndarray) -> np.ndarray:
    """The same images in greyscale: uint8 (N, H, W, 3) -> uint8 (N, H, W, 3) with three equal channels.
    Lesson 2 §4.

    The grey level is the plain channel mean (as :func:`ptzlab.ptz.augment.augment_pairs` uses); Table 1's
    ``in_domain_grey`` score evaluates an encoder on these to show how much it matches colour alone.
    """
    images = np.asarray(images)
    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(
            f"grey_images expects uint8 (N, H, W, 3) images, got {images.dtype} {images.shape}"
        )
    grey = np.rint(images.astype(np.float32).mean(axis=-1, keepdims=True)).astype(np.uint8)
    return np.repeat(grey, 3, axis=-1)


def photo_windows(count: int, size: int, seed: int = 0, *, first_index: int = 0) -> np.ndarray:
    """Square windows cut from the source photos, resized to S×S; window i depends on (seed, i) only.
    Lesson 1 §6.

    Each window picks a photo uniformly, a side uniform in [max(0.3 h, min(h, S/2)), h] (h = the photo's
    shorter side), a uniform position, and a horizontal flip with probability 1/2; it is resized with
    area averaging when shrinking (bilinear when enlarging).

    Parameters
    ----------
    count, size : int > 0
    seed, first_index : int >= 0

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    import cv2

    count, size, seed, first_index = noise.check_common(count, size, seed, first_index)
    photos = source_photos()
    out = np.empty((count, size, size, 3), dtype=np.uint8)
    for i in range(count):
        rng = np.random.default_rng([seed, first_index + i, 101])
        photo = photos[int(rng.integers(len(photos)))]
        h, w = photo.shape[:2]
        short = min(h, w)
        low = max(0.3 * short, min(short, size / 2))
        side = int(round(low + (short - low) * rng.random()))
        y0 = int(rng.integers(h - side + 1))
        x0 = int(rng.integers(w - side + 1))
        window = photo[y0 : y0 + side, x0 : x0 + side]
        if rng.random() < 0.5:
            window = window[:, ::-1]
        interp = cv2.INTER_AREA if side >= size else cv2.INTER_LINEAR
        out[i] = cv2.resize(np.ascontiguousarray(window), (size, size), interpolation=interp)
    return out


# ----------------------------------------------------------------------------------------------
# building one chunk of a set
# ----------------------------------------------------------------------------------------------
def _slot_seed(seed: int, slot: int, slots: int) -> int:
    """Seed of one pattern slot; a single-slot set uses the seed itself (so it equals the generator)."""
    if slots == 1:
        return seed
    return int(np.random.SeedSequence([seed, 7919, slot]).generate_state(1, np.uint32)[0])


def _room_views(name: str, count: int, size: int, seed: int) -> np.ndarray:
    try:
        # deferred: only the room sets need the world's renderer (pymunk); without it they raise
        # DatasetUnavailableError (the tests stand in for it through sys.modules)
        if name == "noise_rooms":
            module = importlib.import_module("ptzlab.world.noise_rooms")  # deferred (pymunk)
            draw = module.noise_room_views
        else:
            draw = importlib.import_module("ptzlab.world.views").room_views  # deferred (pymunk)
    except (ImportError, AttributeError) as err:
        raise DatasetUnavailableError(
            f"data set {name!r} needs ptzlab.world.views.room_views (the room world), which is not "
            f"available here: {err}"
        ) from err
    if name == "noise_rooms":
        images = np.asarray(draw(count, size, seed))
    else:
        images = np.asarray(draw(name.split("_", 1)[1], count, size, seed))
    if images.shape != (count, size, size, 3) or images.dtype != np.uint8:
        raise DatasetUnavailableError(
            f"ptzlab.world.views.room_views returned {images.dtype} {images.shape}, expected uint8 "
            f"{(count, size, size, 3)}"
        )
    return images


def fitting_octaves(size: int, periods=noise.PAPER_PERIODS, lacunarity: int = 2) -> tuple[int, ...]:
    """The paper's octave choices (1-5) that fit side ``size`` for every period. Lesson 1 §9.

    The paper's settings need S to be a multiple of 128 (period 8 at 5 octaves); at S = 64 the data sets
    draw octaves from 1-4 instead (a fifth octave would be finer than a pixel there). Empty when not even
    one octave fits (then the generator raises its ValueError).
    """
    return tuple(
        k
        for k in noise.PAPER_OCTAVES
        if all(size % (p * lacunarity ** (k - 1)) == 0 for p in periods)
    )


def _slot_kwargs(kind: str, kwargs: dict, size: int) -> dict:
    if kind == "fractal" and "octaves" not in kwargs:
        fit = fitting_octaves(size)
        if fit and fit != noise.PAPER_OCTAVES:
            return {**kwargs, "octaves": fit}
    return kwargs


def build_chunk(name: str, start: int, stop: int, size: int, seed: int = 0) -> np.ndarray:
    """Images ``start:stop`` of data set ``name`` (not cached), uint8 (stop - start, S, S, 3).
    Lesson 1 §9.

    Any split into chunks gives the same bytes as one call over the whole range. Fractal slots draw
    their octaves from :func:`fitting_octaves` (1-5 when 128 divides S, as in the paper).
    """
    if name not in _PATTERNS:
        raise ValueError(f"build_chunk makes the generated sets {tuple(_PATTERNS)}, got {name!r}")
    if not 0 <= start < stop:
        raise ValueError(f"need 0 <= start < stop, got start={start}, stop={stop}")
    pattern = _PATTERNS[name]
    slots = len(pattern)
    out = np.empty((stop - start, size, size, 3), dtype=np.uint8)
    for slot, (kind, kwargs) in enumerate(pattern):
        first = start + (slot - start) % slots  # first position >= start in this slot
        if first >= stop:
            continue
        positions = np.arange(first, stop, slots)
        slot_seed = _slot_seed(seed, slot, slots)
        if kind == "photos":
            images = photo_windows(len(positions), size, slot_seed, first_index=first // slots)
        else:
            images = noise.generate(
                kind,
                len(positions),
                size,
                seed=slot_seed,
                first_index=first // slots,
                **_slot_kwargs(kind, kwargs, size),
            )
        out[positions - start] = images
    return out


# ----------------------------------------------------------------------------------------------
# a whole set, built once into the cache (ptzlab.data.cache)
# ----------------------------------------------------------------------------------------------
def _validate(name, count, size, seed):
    if name in PAIR_SET_NAMES and name not in NAMES:
        raise InputError(
            f"{name!r} is a set of rendered pairs, not images: use ptzlab.data.pair_sets.load_pairs"
        )
    if name not in NAMES:
        raise InputError(f"data set name must be one of {NAMES}, got {name!r}")
    return noise.check_common(count, size, seed)[:3]


def load(
    name: str,
    count: int,
    size: int,
    seed: int = 0,
    progress: bool = True,
    *,
    mmap: bool = False,
    rebuild: bool = False,
) -> np.ndarray:
    """A data set of ``count`` RGB images of side ``size``, built once and then read from the cache.
    Lesson 1 §9.

    Parameters
    ----------
    name : str, one of ``NAMES``
    count, size : int > 0
        Number of images N and side S (S = 2C for crop pairs of side C).
    seed : int >= 0
    progress : bool
        Show a text progress bar while building (:func:`ptzlab.base.progress.progress_bar`).
    mmap : bool
        Return a read-only memory map instead of reading the file into memory (large sets).
    rebuild : bool
        Ignore a complete cache and build again.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)

    Raises
    ------
    ValueError
        Unknown name, non-positive count or size, a negative seed; ``DatasetUnavailableError`` (a
        ValueError) for the room sets when the room world is not available.
    """
    count, size, seed = _validate(name, count, size, seed)
    folder = cache_path(name, count, size, seed)
    _remove_stale(folder)  # what killed builds left (hundreds of MB each at 8192 images of 128 px)
    if rebuild or not _valid_set(folder, count, size):
        with locked(
            folder / "images.npy"
        ):  # one builder per set: a second process waits, then reads it
            if rebuild or not _valid_set(folder, count, size):
                _build(name, count, size, seed, folder, progress)
    return np.load(folder / "images.npy", mmap_mode="r" if mmap else None, allow_pickle=False)


def _build(name: str, count: int, size: int, seed: int, folder: Path, progress: bool) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    manifest = {
        "name": name,
        "kind": _DESCRIPTIONS[name],
        "seed": seed,
        "count": count,
        "side": size,
        "shape": [count, size, size, 3],
        "dtype": "uint8",
        "generator_version": GENERATOR_VERSION,
        "complete": False,
    }
    manifest.update(_world_record(name))
    if name == "photos":
        manifest["sources"] = {
            k: {"shows": v[0], "source": v[1], "licence": v[2]} for k, v in PHOTO_SOURCES.items()
        }
    for stale in ("manifest.json", "images.npy") if read_manifest(folder) is None else ():
        (folder / stale).unlink(
            missing_ok=True
        )  # an unverified old set is no set: its space counts for the new one
    partial = folder / f".images.{os.getpid()}.partial.npy"
    started = time.time()
    # free space checked before the memory map (writing its pages on a full disk is a SIGBUS: no message),
    # a full disk during the build a one-line OutOfSpace, counted after the partial file is gone
    with space_checked(
        folder,
        count * size * size * 3 + (1 << 20),
        f"building {name} ({count} images of {size} px)",
    ):
        try:
            images = np.lib.format.open_memmap(
                partial, mode="w+", dtype=np.uint8, shape=(count, size, size, 3)
            )
            reserve_blocks(partial)
            with progress_bar(
                total=count, desc=f"building {name} ({size}px)", unit="img", disable=not progress
            ) as bar:
                if name in RENDERED_SETS:
                    images[:] = _room_views(name, count, size, seed)
                    bar.update(count)
                else:
                    for start in range(0, count, CHUNK):
                        stop = min(count, start + CHUNK)
                        images[start:stop] = build_chunk(name, start, stop, size, seed)
                        bar.update(stop - start)
            images.flush()
            images = None
            os.replace(partial, folder / "images.npy")
        finally:
            images = None  # unmap before deleting: the space comes back only then
            if partial.exists():
                partial.unlink()
    images_file = folder / "images.npy"
    manifest.update(
        bytes=images_file.stat().st_size,
        sha256=file_sha256(images_file),
        build_seconds=round(time.time() - started, 2),
    )
    manifest["complete"] = True
    try:  # last, atomically: a set is complete exactly when its manifest vouches for its images
        write_json_atomic(folder / "manifest.json", manifest, indent=2)
    except (
        BaseException
    ):  # (a full disk): no images file without its manifest, its space back for the rerun
        images_file.unlink(missing_ok=True)
        raise
