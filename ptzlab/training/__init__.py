"""Lesson 3 (notebook 03): training the PTZ encoder — its config and recipe (config), the trainer
with the curriculum (train), the shared resumable loop (loop), data-parallel runs (data_parallel),
encoders trained on motion pairs (motion), and the loss floor of an encoder that learned nothing
(baselines).

Every public name of the submodules is importable from here (``from ptzlab.training import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "constant_guess_loss": "baselines",
    "TrainConfig": "config",
    "MAX_BATCH": "config",
    "MAX_LR": "config",
    "MAX_IMAGES": "config",
    "RESUME_KEYS": "config",
    "DEFAULTS_OF_MISSING_KEYS": "config",
    "RETIRED_SETTINGS": "config",
    "retired_setting": "config",
    "RECIPE_KEYS": "config",
    "RECIPE": "config",
    "PER_ROW_SETTINGS": "config",
    "recipe_with": "config",
    "DistributedRun": "data_parallel",
    "STATE_KEYS": "loop",
    "Plateau": "loop",
    "read_training_state": "loop",
    "TrainingLoop": "loop",
    "cpu_copy": "loop",
    "TRAIN_PAIRS": "motion",
    "VAL_PAIRS": "motion",
    "MOTION_ROWS": "motion",
    "MOTION_SETTINGS": "motion",
    "MOTION_RECIPE": "motion",
    "MOTION_MINUTES": "motion",
    "predict_pairs": "motion",
    "pair_scores": "motion",
    "validation_scores": "motion",
    "motion_source": "motion",
    "train_motion_encoder": "motion",
    "TRAIN_STATE_KIND": "train",
    "OVERLAP_PROB": "train",
    "TrainingDiverged": "train",
    "TrainResult": "train",
    "ptz_loss": "train",
    "train_step": "train",
    "overlap_prob": "train",
    "budget_share": "train",
    "stage1_over": "train",
    "fit": "train",
    "check_images": "train",
    "MIN_BF16_CPU_CROP": "train",
    "training_precision": "train",
    "validation_loss": "train",
    "load_train_state": "train",
    "TrainingRun": "train",
    "check_intervals": "train",
    "starting_weights": "train",
    "pair_source": "train",
    "held_out": "train",
    "train_ptz": "train",
    "encoder_meta": "train",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.training.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.training' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
