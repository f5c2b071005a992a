"""Cached sets of rendered motion pairs (``ptzlab.data.motion_pairs``): ``load_pairs(name, count, crop_size, seed)``.

==================  ==============================================================================
``noise_rooms``     motion pairs in :data:`TRAIN_NOISE_ROOMS` noise rooms ('noise-train-<i>'), every
                    texture generated noise (checked by ``ptzlab.world.noise_rooms.check_noise_only``)
``noise_rooms_val`` the same in :data:`VAL_NOISE_ROOMS` held-out noise rooms ('noise-val-<i>'): for
                    choosing settings, never trained on
``rooms_motion``    the same pairs in the ten training rooms with their own textures (the reference)
==================  ==============================================================================

A set is rendered once into ``cache_dir()/pairs-<name>-c<C>-n<count>-seed<seed>-a<away>/`` as
``pairs.npz`` plus ``manifest.json`` (name, rooms, texture provenance, the world fingerprint, SHA-256 of
the file, ``complete`` written last): a later call with the same arguments reads it back after checking
the hash; an incomplete or damaged set is rendered again.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ptzlab.base.output_files import atomic_output, file_sha256, locked, write_json_atomic
from ptzlab.base.runtime import cache_dir
from ptzlab.data.motion_pairs import MotionPairs, render_motion_pairs
from ptzlab.data.sets import PAIR_SET_NAMES as PAIR_SETS
from ptzlab.world import noise_rooms
from ptzlab.world.noise_rooms import texture_provenance
from ptzlab.world.rooms import get_layout, rooms_of_split, world_fingerprint

TRAIN_NOISE_ROOMS = 40
VAL_NOISE_ROOMS = 8
PAIR_SET_VERSION = 1
DEFAULT_AWAY_SHARE = 0.25


def pair_set_layouts(name: str) -> tuple[list, object]:
    """(layouts, guard) of pair set ``name``: the guard is run on each layout before it is rendered.
    Lesson 3 §4."""
    if name == "noise_rooms":
        ids = noise_rooms.noise_room_ids("train", TRAIN_NOISE_ROOMS)
    elif name == "noise_rooms_val":
        ids = noise_rooms.noise_room_ids("val", VAL_NOISE_ROOMS)
    elif name == "rooms_motion":
        return [get_layout(r) for r in rooms_of_split("train")], None
    else:
        raise ValueError(f"pair set name must be one of {PAIR_SETS}, got {name!r}")
    return [noise_rooms.noise_layout(r) for r in ids], noise_rooms.check_noise_only


def pair_cache_path(name: str, count: int, crop_size: int, seed: int, away_share: float) -> Path:
    """The folder of one cached pair set: ``cache_dir()/pairs-<name>-c<C>-n<count>-seed<seed>-a<away %>``.
    Lesson 3 §4."""
    return cache_dir() / f"pairs-{name}-c{crop_size}-n{count}-seed{seed}-a{round(100 * away_share)}"


def _manifest(name, count, crop_size, seed, away_share, layouts) -> dict:
    return {
        "name": name,
        "count": count,
        "crop_size": crop_size,
        "seed": seed,
        "away_share": away_share,
        "version": PAIR_SET_VERSION,
        "rooms": [lay.room_id for lay in layouts],
        "textures": {
            lay.room_id: {str(k): v for k, v in texture_provenance(lay).items()} for lay in layouts
        },
        "world": world_fingerprint(),
        "complete": False,
    }


def _read(folder: Path, expected: dict) -> MotionPairs | None:
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
    except (OSError, ValueError):
        return None
    same = isinstance(manifest, dict) and all(
        manifest.get(k) == v for k, v in expected.items() if k != "complete"
    )
    if not (same and manifest.get("complete") is True):
        return None
    try:
        if file_sha256(folder / "pairs.npz") != manifest.get("sha256"):
            return None
    except OSError:
        return None
    with np.load(folder / "pairs.npz") as z:
        return MotionPairs(z["current"], z["goal"], z["ptz"], z["steps"], z["turns"])


def load_pairs(
    name: str,
    count: int,
    crop_size: int = 64,
    seed: int = 0,
    away_share: float = DEFAULT_AWAY_SHARE,
    rebuild: bool = False,
) -> MotionPairs:
    """``count`` motion pairs of set ``name`` (module docstring) at side ``crop_size``, cached.
    Lesson 3 §4.

    Returns
    -------
    MotionPairs (current / goal uint8 (N, C, C, 3), ptz float32 (N, 3), steps, turns int8 (N,))
    """
    layouts, guard = pair_set_layouts(name)
    folder = pair_cache_path(name, int(count), int(crop_size), int(seed), float(away_share))
    expected = _manifest(name, int(count), int(crop_size), int(seed), float(away_share), layouts)
    if not rebuild:
        cached = _read(folder, expected)
        if cached is not None:
            return cached
    folder.mkdir(parents=True, exist_ok=True)
    with locked(folder / "pairs.npz"):  # one builder per set: a second process waits, then reads it
        if not rebuild:
            cached = _read(folder, expected)
            if cached is not None:
                return cached
        return _build(folder, expected, layouts, guard, count, crop_size, seed, away_share)


def _build(
    folder: Path, expected: dict, layouts, guard, count, crop_size, seed, away_share
) -> MotionPairs:
    """Render the set into ``folder`` through the output layer: ``pairs.npz`` renamed whole, then the
    manifest (``complete``, the file's SHA-256) last; a manifest that cannot be written (a full disk)
    takes the unvouched ``pairs.npz`` with it, so that the rerun finds its space."""
    if (
        _read(folder, expected) is None
    ):  # an unverified old set is no set: its space counts for the new one
        (folder / "manifest.json").unlink(missing_ok=True)
        (folder / "pairs.npz").unlink(missing_ok=True)
    started = time.time()
    pairs = render_motion_pairs(
        layouts, int(count), int(crop_size), int(seed), float(away_share), check=guard
    )
    arrays = {
        "current": pairs.current,
        "goal": pairs.goal,
        "ptz": pairs.ptz,
        "steps": pairs.steps,
        "turns": pairs.turns,
    }
    with (
        atomic_output(folder / "pairs.npz", needed=sum(a.nbytes for a in arrays.values())) as tmp,
        open(tmp, "wb") as fh,
    ):
        np.savez(fh, **arrays)
    expected = {
        **expected,
        "sha256": file_sha256(folder / "pairs.npz"),
        "build_seconds": round(time.time() - started, 2),
        "overlap_share": round(float(pairs.overlap.mean()), 4),
        "complete": True,
    }
    try:
        write_json_atomic(folder / "manifest.json", expected, indent=2)
    except BaseException:
        (folder / "pairs.npz").unlink(missing_ok=True)
        raise
    return pairs
