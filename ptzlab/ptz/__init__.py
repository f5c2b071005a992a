"""Lesson 2 (notebook 02): the PTZ task — crop pairs and their (pan, tilt, zoom) labels (crops,
crops_cpu), the encoder (models), metrics, augmentation, test-time symmetry pooling (tta), a
classical matcher and the training presets.

Every public name of the submodules is importable from here (``from ptzlab.ptz import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "uniform_on": "augment",
    "box_blur": "augment",
    "augment_pairs": "augment",
    "PairSampler": "crops",
    "sample_pairs": "crops",
    "normalize_views": "crops",
    "pair_input": "crops",
    "views_to_input": "crops",
    "pairs_to_input": "crops",
    "views_to_uint8": "crops",
    "DEFAULT_OVERLAP_PROB": "crops",
    "MIN_GOAL_PIXELS": "crops",
    "check_min_zoom": "crops",
    "fill_pairs": "crops_cpu",
    "CALIBRATE_CHUNK": "matcher",
    "best_in_view_placement": "matcher",
    "best_partial_placement": "matcher",
    "views_as_float": "matcher",
    "TemplateMatcher": "matcher",
    "tolerance_px": "metrics",
    "ptz_to_box": "metrics",
    "box_iou": "metrics",
    "overlap_iou": "metrics",
    "nonoverlap_success": "metrics",
    "mean_std": "metrics",
    "evaluate_encoder": "metrics",
    "ENCODER_KIND": "models",
    "ARCH_KEYS": "models",
    "RETIRED_ARCH_OPTIONS": "models",
    "WIDTH_RANGE": "models",
    "CROP_SIZE_RANGE": "models",
    "CoordConv2d": "models",
    "BasicBlock": "models",
    "ResNetTrunk": "models",
    "PTZEncoder": "models",
    "encoder_from_config": "models",
    "unwrap": "models",
    "save_encoder": "models",
    "validate_encoder_config": "models",
    "load_encoder": "models",
    "Preset": "presets",
    "CLASSROOM": "presets",
    "PAPER": "presets",
    "PRESETS": "presets",
    "get_preset": "presets",
    "SymmetryTTA": "tta",
    "pool_answers": "tta",
    "transform_views": "tta",
    "unmap_ptz": "tta",
    "VIEW_SETS": "tta",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.ptz.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.ptz' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
