"""The cached data sets the lessons train on: noise, photo and room image sets (sets), motion pairs
rendered in the world (motion_pairs) and their cached pair sets (pair_sets).

Every public name of the submodules is importable from here (``from ptzlab.data import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "MAX_STEPS": "motion_pairs",
    "MAX_TURNS": "motion_pairs",
    "PROTOCOL_MIN_ZOOM": "motion_pairs",
    "PROBE_COLUMNS": "motion_pairs",
    "MotionPairs": "motion_pairs",
    "path_free": "motion_pairs",
    "certainly_out_of_view": "motion_pairs",
    "motion_poses": "motion_pairs",
    "start_pairs": "motion_pairs",
    "render_start_pairs": "motion_pairs",
    "render_motion_pairs": "motion_pairs",
    "MotionPairSampler": "motion_pairs",
    "pair_source": "motion_pairs",
    "TRAIN_NOISE_ROOMS": "pair_sets",
    "VAL_NOISE_ROOMS": "pair_sets",
    "PAIR_SET_VERSION": "pair_sets",
    "DEFAULT_AWAY_SHARE": "pair_sets",
    "pair_set_layouts": "pair_sets",
    "pair_cache_path": "pair_sets",
    "load_pairs": "pair_sets",
    "NAMES": "sets",
    "PAIR_SET_NAMES": "sets",
    "load": "sets",
    "load_image_folder": "sets",
    "build_chunk": "sets",
    "photo_windows": "sets",
    "source_photos": "sets",
    "PHOTO_SOURCES": "sets",
    "cache_path": "sets",
    "read_manifest": "sets",
    "fitting_octaves": "sets",
    "write_png_folder": "sets",
    "cli": "sets",
    "DatasetUnavailableError": "sets",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.data.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.data' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
