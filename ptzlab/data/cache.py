"""The cache of the image sets (``ptzlab.data.sets``): where a set lives, its manifest, whether it is valid.

A set of ``count`` images of side ``size`` lives in ``cache_dir()/<name>-s<size>-n<count>-seed<seed>/``
(:func:`cache_path`) as ``images.npy`` plus ``manifest.json``. :func:`read_manifest` vouches for a set
only when its manifest is complete (the ``complete`` flag is written last and atomically), of today's
:data:`GENERATOR_VERSION`, and the images file has the recorded shape, dtype, size and SHA-256; the room
sets' manifests also record the world they were rendered in (``world``:
``ptzlab.world.rooms.world_fingerprint()``), and a set of another world is not valid. The partial and
temporary files of killed builds are removed before a build (:func:`_remove_stale`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ptzlab.base.inputs import npy_header
from ptzlab.base.output_files import file_sha256, remove_stale_partials, remove_stale_tmp
from ptzlab.base.runtime import cache_dir
from ptzlab.world.rooms import world_fingerprint

# bump when a generator's output changes, so that old caches are rebuilt rather than reused
GENERATOR_VERSION = 1
# the image sets the world's raycaster renders (their manifests record the world they were rendered in)
RENDERED_SETS = ("rooms_train", "rooms_test", "noise_rooms")


def cache_path(name: str, count: int, size: int, seed: int = 0) -> Path:
    """The folder of one cached set: ``cache_dir()/<name>-s<size>-n<count>-seed<seed>``.
    Lesson 1 §9."""
    return cache_dir() / f"{name}-s{size}-n{count}-seed{seed}"


def _room_world() -> str:
    """``ptzlab.world.rooms.world_fingerprint()``, recorded by the room sets' manifests."""
    return world_fingerprint()


def _world_record(name: str) -> dict:
    """``{'world': ...}`` for a set the world renders (:data:`RENDERED_SETS`), else ``{}``: its manifest entry."""
    return {"world": _room_world()} if name in RENDERED_SETS else {}


def _remove_stale(folder: Path) -> None:
    """Delete the partial and temporary files of killed runs (their process is gone); living writers' stay."""
    remove_stale_partials(folder, r"\.images\.(?P<pid>\d+)\.partial\.npy")
    remove_stale_partials(
        folder, r"\.manifest\.json\.(?P<pid>\d+)\.tmp"
    )  # the names older versions used
    remove_stale_tmp(folder / "manifest.json")


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a cached set if it is complete and its images file checks out, else None.
    Lesson 1 §9."""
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
    if file_sha256(images_file) != manifest.get("sha256"):
        return None
    return manifest


def _valid_set(folder: Path, count: int, size: int) -> bool:
    """Whether ``folder`` holds a complete set (:func:`read_manifest`) of ``count`` images of side ``size``."""
    manifest = read_manifest(folder)
    return manifest is not None and manifest.get("shape") == [count, size, size, 3]
