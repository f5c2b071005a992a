"""Data sets of 2C×2C RGB images: the paper's noise sets, the photos test domain, room views; a cache.

``load(name, count, size, seed)`` returns ``uint8 (N, S, S, 3)``. Generated sets are built once, in
chunks with a progress bar, into ``cache_dir()/<name>-s<size>-n<count>-seed<seed>/`` as ``images.npy``
plus ``manifest.json``; a later call with the same arguments reuses them. The manifest's ``complete``
flag is written last and atomically, and the images' size and SHA-256 are checked on every load, so a
build that was interrupted (or a damaged file) is detected and rebuilt, never used. The room sets'
manifests record the world they were rendered in (``world``: ``ptzlab.world.rooms.world_fingerprint()``);
a set of another world is rebuilt.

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
are pairs of views with labels: :func:`load_pairs` (``ptzlab.data.pair_sets``).

Single-kind noise sets equal the generator's output: ``load('fractal', n, s, seed)`` is
``ptzlab.noise.fields.fractal(n, s, seed=seed)`` byte for byte.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import os
import time
from pathlib import Path

import numpy as np

from ptzlab.base.inputs import InputError, int_in, npy_header, seed_value
from ptzlab.base.output_files import (
    OutOfSpace,
    atomic_output,
    check_free_space,
    check_not_empty,
    check_output_dir,
    locked,
    note_on_interrupt,
    remove_stale_partials,
    remove_stale_tmp,
    reserve_blocks,
    space_checked,
    write_atomic,
)
from ptzlab.base.progress import progress_bar
from ptzlab.base.runtime import cache_dir
from ptzlab.noise import fields as noise

__all__ = [
    "NAMES",
    "PAIR_SET_NAMES",
    "load",
    "load_pairs",
    "load_image_folder",
    "build_chunk",
    "photo_windows",
    "source_photos",
    "PHOTO_SOURCES",
    "cache_path",
    "read_manifest",
    "fitting_octaves",
    "write_png_folder",
    "cli",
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

# bump when a generator's output changes, so that old caches are rebuilt rather than reused
GENERATOR_VERSION = 1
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
    """A data set that needs a part of ptzlab (or data) that is not available here."""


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
    """The source photographs, uint8 (H, W, 3) each, in the order of ``PHOTO_SOURCES``."""
    import skimage.data

    return [np.ascontiguousarray(getattr(skimage.data, name)()[..., :3]) for name in PHOTO_SOURCES]


def grey_images(images: np.ndarray) -> np.ndarray:
    """The same images in greyscale: uint8 (N, H, W, 3) -> uint8 (N, H, W, 3) with three equal channels.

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


def _room_world() -> str | None:
    """``ptzlab.world.rooms.world_fingerprint()``, recorded by the room sets' manifests (None without the world)."""
    try:  # lazy: optional import (the room world); without it the manifests record None
        from ptzlab.world.rooms import world_fingerprint
    except ImportError:
        return None
    return world_fingerprint()


def _room_views(name: str, count: int, size: int, seed: int) -> np.ndarray:
    try:  # lazy: optional import (the room world); without it the rooms sets raise DatasetUnavailableError
        if name == "noise_rooms":
            draw = importlib.import_module("ptzlab.world.noise_rooms").noise_room_views
        else:
            draw = importlib.import_module("ptzlab.world.views").room_views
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
    """The paper's octave choices (1-5) that fit side ``size`` for every period.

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
# the cache
# ----------------------------------------------------------------------------------------------
def cache_path(name: str, count: int, size: int, seed: int = 0) -> Path:
    """The folder of one cached set: ``cache_dir()/<name>-s<size>-n<count>-seed<seed>``."""
    return cache_dir() / f"{name}-s{size}-n{count}-seed{seed}"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 24), b""):
            digest.update(block)
    return digest.hexdigest()


def _remove_stale(folder: Path) -> None:
    """Delete the partial and temporary files of killed runs (their process is gone); living writers' stay."""
    remove_stale_partials(folder, r"\.images\.(?P<pid>\d+)\.partial\.npy")
    remove_stale_partials(
        folder, r"\.manifest\.json\.(?P<pid>\d+)\.tmp"
    )  # the names older versions used
    remove_stale_tmp(folder / "manifest.json")


def _write_json_atomic(obj: dict, path: Path) -> None:
    """Write ``obj`` as JSON through the output layer (:func:`ptzlab.base.output_files.write_atomic`: whole or not at all)."""
    write_atomic(path, json.dumps(obj, indent=2) + "\n")


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a cached set if it is complete and its images file checks out, else None."""
    manifest_file, images_file = folder / "manifest.json", folder / "images.npy"
    try:
        manifest = json.loads(manifest_file.read_text())
    except (OSError, ValueError):
        return None
    if not (isinstance(manifest, dict) and manifest.get("complete") is True):
        return None
    if (npy_header(images_file) or (None, None))[:2] != (
        tuple(manifest.get("shape") or ()),
        np.dtype(np.uint8),
    ):
        return None  # an array of another shape or dtype under this manifest: built again, never returned
    if manifest.get("generator_version") != GENERATOR_VERSION:
        return None
    if manifest.get("name") in RENDERED_SETS and manifest.get("world") != _room_world():
        return None  # room views rendered in another world
    try:
        if images_file.stat().st_size != manifest.get("bytes"):
            return None
    except OSError:
        return None
    if _sha256(images_file) != manifest.get("sha256"):
        return None
    return manifest


PAIR_SET_NAMES = ("noise_rooms", "noise_rooms_val", "rooms_motion")
# the image sets the world's raycaster renders (their manifests record the world they were rendered in)
RENDERED_SETS = ("rooms_train", "rooms_test", "noise_rooms")


def load_pairs(name: str, count: int, crop_size: int = 64, seed: int = 0, **kwargs):
    """The rendered motion-pair sets ``noise_rooms`` (noise rooms), ``noise_rooms_val`` (held-out noise rooms)
    and ``rooms_motion`` (the training rooms): ``ptzlab.data.pair_sets.load_pairs`` (cached, seeded, manifest);
    returns ``ptzlab.data.motion_pairs.MotionPairs``."""
    from ptzlab.data.pair_sets import load_pairs as load_pair_set

    return load_pair_set(name, count, crop_size, seed, **kwargs)


def _validate(name, count, size, seed):
    if name in PAIR_SET_NAMES and name not in NAMES:
        raise InputError(
            f"{name!r} is a set of rendered pairs, not images: use ptzlab.data.sets.load_pairs"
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


def _valid_set(folder: Path, count: int, size: int) -> bool:
    """Whether ``folder`` holds a complete set (:func:`read_manifest`) of ``count`` images of side ``size``."""
    manifest = read_manifest(folder)
    return manifest is not None and manifest.get("shape") == [count, size, size, 3]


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
    if name in RENDERED_SETS:
        manifest["world"] = _room_world()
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
        sha256=_sha256(images_file),
        build_seconds=round(time.time() - started, 2),
    )
    manifest["complete"] = True
    try:  # last, atomically: a set is complete exactly when its manifest vouches for its images
        _write_json_atomic(manifest, folder / "manifest.json")
    except (
        BaseException
    ):  # (a full disk): no images file without its manifest, its space back for the rerun
        images_file.unlink(missing_ok=True)
        raise


# ----------------------------------------------------------------------------------------------
# folders of image files
# ----------------------------------------------------------------------------------------------
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def _png_names(count: int) -> list[str]:
    """The file names ``python -m ptzlab noise`` gives ``count`` images: ``00000.png`` ... (at least 5 digits)."""
    digits = max(5, len(str(count - 1)))
    return [f"{i:0{digits}d}.png" for i in range(count)]


def _manifest_listing(folder: Path, strict: bool) -> tuple[dict, list[str]] | None:
    """The manifest of an image folder and the file names it lists, or None when there is no ptzlab
    manifest (no ``manifest.json``, or one without a ``complete`` flag: not written by ptzlab).

    ``manifest['file_names']`` lists the files; manifests written before that field existed name them
    as ``'00000.png … 00099.png'`` under ``files`` with a ``count``. With ``strict``, a manifest that
    cannot be read or does not list its files is an InputError; otherwise it counts as no manifest.
    """
    file = folder / "manifest.json"
    if not file.is_file():
        return None
    try:
        manifest = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        if strict:
            raise InputError(
                f"image folder {str(folder)!r}: cannot read its manifest.json ({exc})"
            ) from None
        return None
    if not isinstance(manifest, dict) or "complete" not in manifest:
        return None
    names = manifest.get("file_names")
    if (
        names is None
        and isinstance(manifest.get("files"), str)
        and isinstance(manifest.get("count"), int)
    ):
        first = manifest["files"].split()[0]
        stem, _, suffix = first.partition(".")
        if stem and set(stem) == {"0"} and manifest["count"] > 0:
            names = [f"{i:0{len(stem)}d}.{suffix}" for i in range(manifest["count"])]
    valid = isinstance(names, list) and all(
        isinstance(n, str) and n and Path(n).name == n and n not in (".", "..") for n in names
    )
    if not valid:
        if strict:
            raise InputError(
                f"image folder {str(folder)!r}: its manifest.json does not list its image files "
                "(no valid 'file_names')"
            )
        return None
    return manifest, names


def load_image_folder(path, size: int | None = None) -> np.ndarray:
    """The images of a folder as one array: those its ``manifest.json`` lists, else all (sorted by name).

    A folder written by ``python -m ptzlab noise`` has a manifest, and the manifest is the truth: exactly
    the files it lists are read, in its order, and a manifest that says ``complete: false`` (the writing
    run was interrupted) is refused. A folder without one (your own images) is read whole.

    Parameters
    ----------
    path : str or Path
        A folder of image files (suffixes ``IMAGE_SUFFIXES``); grey images are converted to RGB.
    size : int > 0 or None
        None: every image must already be square and of one common side. An int: each image is
        centre-cropped to a square and resized to ``size``.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3), RGB

    Raises
    ------
    ValueError
        (an :class:`~ptzlab.base.inputs.InputError`) The folder is missing, holds no image files, its manifest
        is incomplete, unreadable or lists a missing file, a file cannot be read, or (size None) the
        images are not all square of one side.
    """
    import cv2

    folder = Path(path)
    if not folder.is_dir():
        raise InputError(f"image folder {str(folder)!r} does not exist or is not a folder")
    listing = _manifest_listing(folder, strict=True)
    if listing is not None:
        manifest, names = listing
        if manifest.get("complete") is not True:
            raise InputError(
                f"image folder {str(folder)!r} is incomplete: its manifest.json says "
                f"complete={manifest.get('complete')!r} (the run that wrote it was interrupted); "
                "write it again"
            )
        files = [folder / n for n in names]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise InputError(
                f"image folder {str(folder)!r}: {len(missing)} file(s) its manifest.json lists are "
                f"missing, e.g. {missing[0]!r}"
            )
    else:
        files = sorted(
            p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
        )
    if not files:
        raise InputError(
            f"image folder {str(folder)!r} holds no image files ({', '.join(IMAGE_SUFFIXES)})"
        )
    if size is not None:
        size = noise.check_int(size, "size", 1)
    images = []
    for file in files:
        img = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"cannot read image file {str(file)!r} in folder {str(folder)!r}")
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        h, w = img.shape[:2]
        if size is None:
            if h != w:
                raise InputError(
                    f"image {str(file)!r} is {w}x{h}, not square; pass size= to crop and resize"
                )
            if images and img.shape != images[0].shape:
                raise InputError(
                    f"image {str(file)!r} is {w}x{h} but {str(files[0])!r} is "
                    f"{images[0].shape[1]}x{images[0].shape[0]}; pass size= to resize them all"
                )
        else:
            side = min(h, w)
            y0, x0 = (h - side) // 2, (w - side) // 2
            img = img[y0 : y0 + side, x0 : x0 + side]
            interp = cv2.INTER_AREA if side >= size else cv2.INTER_LINEAR
            img = cv2.resize(img, (size, size), interpolation=interp)
        images.append(img)
    return np.stack(images)


# ----------------------------------------------------------------------------------------------
# python -m ptzlab noise
# ----------------------------------------------------------------------------------------------
def _replaced_files(folder: Path, new_names: list[str]) -> list[Path]:
    """The files of an earlier set in ``folder`` that a new set of ``new_names`` does not overwrite.

    ``folder`` may be missing or empty, or hold an earlier ``python -m ptzlab noise`` set (its manifest
    lists its files): that set is replaced, and its files beyond the new ones must go. Image files that no
    ptzlab manifest lists are somebody's data: InputError, nothing is touched.
    """
    if not folder.is_dir():
        return []
    images = {
        p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
    }
    if not images:
        return []
    listing = _manifest_listing(folder, strict=False)
    if listing is None:
        example = sorted(images)[0]
        raise InputError(
            f"--out {str(folder)!r} holds {len(images)} image file(s) (e.g. {example!r}) and no "
            "manifest of an earlier 'ptzlab noise' set; they are left alone: choose an empty or "
            "new folder"
        )
    old = set(listing[1])
    foreign = sorted(images - old)
    if foreign:
        raise InputError(
            f"--out {str(folder)!r} holds {len(foreign)} image file(s) that its manifest does not list "
            f"(e.g. {foreign[0]!r}); they are left alone: move them or choose an empty folder"
        )
    return [folder / n for n in sorted((images & old) - set(new_names))]


def _write_png(file: Path, image: np.ndarray, images_left: int) -> None:
    """Write one uint8 (S, S, 3) RGB image as a PNG through the output layer; a full disk is a one-line
    :class:`~ptzlab.base.output_files.OutOfSpace` (needing about the raw size of the ``images_left`` images)."""
    import cv2

    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {file.name} as PNG")
    what = f"writing {file.name} and the {images_left - 1} PNG files after it"
    with atomic_output(file, what, needed=images_left * image.nbytes, check_first=False) as tmp:
        Path(tmp).write_bytes(data.tobytes())


MAX_PNG_COUNT = (
    10_000_000  # more images than this in one folder is a typo in --count, refused before any work
)


def write_png_folder(
    name: str,
    count: int,
    size: int,
    out,
    seed: int = 0,
    progress: bool = True,
    make_dirs: bool = False,
) -> Path:
    """Write a generated set as ``out/00000.png …`` plus ``out/manifest.json`` (complete flag last).

    The manifest lists every file (``file_names``); :func:`load_image_folder` reads exactly those. ``out``
    may be new, empty, or hold an earlier set written here: that set is replaced, and its files beyond
    the new set's are deleted (after the new manifest, still marked incomplete, is in place). A folder
    with image files that no ptzlab manifest lists is refused, and nothing in it is touched.

    Parameters
    ----------
    name : a noise kind or a generated set name (``all_noise``, ``shapes``, ``photos`` …)
    count, size : int > 0
    out : str or Path, the folder (created; its parent must exist unless ``make_dirs``)
    seed : int >= 0
    make_dirs : create missing parent folders of ``out``

    Returns
    -------
    Path of the folder.

    Raises
    ------
    ValueError
        bad settings; :class:`~ptzlab.base.inputs.InputError` for an ``out`` that is a file, cannot be
        written, or holds image files of somebody else's; :class:`~ptzlab.base.output_files.OutOfSpace` for a
        disk that fills up (the folder stays marked incomplete).
    """
    if name not in _PATTERNS:
        raise InputError(f"--kind must be one of {tuple(_PATTERNS)}, got {name!r}")
    count, size, seed = noise.check_common(count, size, seed)[:3]
    if count > MAX_PNG_COUNT:
        raise InputError(
            f"--count {count} is more than {MAX_PNG_COUNT:,} images for one folder; write fewer "
            "(or several folders)"
        )
    check_not_empty(out, "--out")
    names = _png_names(count)
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out {str(folder)!r} is a file, not a folder")
    _replaced_files(folder, names)  # refuses a folder of somebody's images before any work
    first_chunk = build_chunk(
        name, 0, min(count, CHUNK), size, seed
    )  # bad settings fail before any writing
    folder = check_output_dir(folder, "--out", make_dirs)
    # before any work: the least the set takes (a PNG of noise is at least 1/20 of its raw bytes; shapes compress best)
    check_free_space(
        folder, count * size * size * 3 // 20, f"writing {count} PNG files of {size} px"
    )
    _remove_stale(folder)
    stale = _replaced_files(folder, names)
    manifest = {
        "name": name,
        "kind": _DESCRIPTIONS[name],
        "seed": seed,
        "count": count,
        "side": size,
        "format": "png",
        "files": f"{names[0]} … {names[-1]}",
        "file_names": names,
        "generator_version": GENERATOR_VERSION,
        "complete": False,
    }
    _write_json_atomic(manifest, folder / "manifest.json")  # the folder is incomplete from here on
    for file in stale:
        file.unlink(missing_ok=True)
    with (
        note_on_interrupt(
            f"the folder {str(folder)!r} is marked incomplete (its manifest says complete=false, "
            "readers refuse it): the same command writes it again"
        ),
        progress_bar(
            total=count, desc=f"writing {name} PNGs", unit="img", disable=not progress
        ) as bar,
    ):
        for start in range(0, count, CHUNK):
            stop = min(count, start + CHUNK)
            chunk = first_chunk if start == 0 else build_chunk(name, start, stop, size, seed)
            for offset, img in enumerate(chunk):
                _write_png(folder / names[start + offset], img, count - start - offset)
            bar.update(stop - start)
    manifest["complete"] = True
    _write_json_atomic(manifest, folder / "manifest.json")
    return folder


def cli(argv: list[str]) -> int:
    """``python -m ptzlab noise --kind fractal --count 10000 --size 256 --out DIR [--seed 0]``."""
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab noise",
        description="write a noise data set as PNG files + manifest.json",
    )
    parser.add_argument(
        "--kind", required=True, choices=tuple(_PATTERNS), help="noise kind or data set to write"
    )
    parser.add_argument(
        "--count", type=int_in(1, MAX_PNG_COUNT), required=True, help="number of images"
    )
    parser.add_argument(
        "--size",
        type=int_in(1, noise.MAX_SIZE),
        default=256,
        help="image side in pixels (default 256)",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output folder: new, empty, or an earlier set written here (replaced); its parent "
        "must exist (see --make-dirs)",
    )
    parser.add_argument(
        "--make-dirs", action="store_true", help="create the parent folders of --out"
    )
    parser.add_argument("--seed", type=seed_value, default=0)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)
    try:
        folder = write_png_folder(
            args.kind,
            args.count,
            args.size,
            args.out,
            args.seed,
            progress=not args.no_progress,
            make_dirs=args.make_dirs,
        )
    except OutOfSpace:  # not a bad option: python -m ptzlab prints it without the pointer to --help
        raise
    except ValueError as err:  # bad settings (e.g. a size the periods do not divide) or a bad --out
        parser.error(str(err))
    print(
        f"wrote {args.count} {args.kind} images ({args.size}x{args.size}) and manifest.json to {folder}"
    )
    return 0
