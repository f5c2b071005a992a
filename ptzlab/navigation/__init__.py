"""Lesson 5 (notebook 05): navigation policies (policy), the rules that act on a PTZ answer (rules),
their behaviour-cloning training (training), search pairs (search_pairs), the seeded episodes and their
evaluation (episodes).

Every public name of the submodules is importable from here (``from ptzlab.navigation import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "TEST_ROOMS": "episodes",
    "EPISODES_PER_ROOM": "episodes",
    "FORWARD_STEPS": "episodes",
    "STEP_LENGTH": "episodes",
    "GOAL_CLEARANCE_M": "episodes",
    "MAX_STEPS": "episodes",
    "SUCCESS_RADIUS": "episodes",
    "SUCCESS_ANGLE": "episodes",
    "REJECT_REASONS": "episodes",
    "reached_goal": "episodes",
    "wilson_interval": "episodes",
    "Episode": "episodes",
    "check_goal_pose": "episodes",
    "goal_clearance": "episodes",
    "EpisodeStats": "episodes",
    "make_episodes": "episodes",
    "NavigationResult": "episodes",
    "OraclePolicy": "episodes",
    "render_poses": "episodes",
    "evaluate": "episodes",
    "rollout_views": "episodes",
    "plot_rollout": "episodes",
    "POLICY_KIND": "policy",
    "POLICY_TYPES": "policy",
    "ACTION_SELECTIONS": "policy",
    "HIDDEN_SIZE_RANGE": "policy",
    "action_one_hot": "policy",
    "frames_tensor": "policy",
    "sample_actions": "policy",
    "NavigationPolicy": "policy",
    "PTZPolicy": "policy",
    "EndToEndPolicy": "policy",
    "RandomPolicy": "policy",
    "save_policy": "policy",
    "validate_policy_config": "policy",
    "load_policy": "policy",
    "PTZRule": "rules",
    "OraclePTZPolicy": "rules",
    "EncoderRulePolicy": "rules",
    "SEARCH_LABELS": "search_pairs",
    "IGNORED": "search_pairs",
    "SearchPairsUnavailable": "search_pairs",
    "SearchSettings": "search_pairs",
    "certified_out_of_view": "search_pairs",
    "search_labels": "search_pairs",
    "draw_search_pool": "search_pairs",
    "SearchPool": "search_pairs",
    "TRAIN_STATE_KIND": "training",
    "PolicyTrainConfig": "training",
    "OPTIONAL_FIELDS": "training",
    "balanced_class_weights": "training",
    "sample_subtrajectories": "training",
    "batch_indices": "training",
    "SequenceData": "training",
    "precompute_ptz_features": "training",
    "search_pool_features": "training",
    "search_logits": "training",
    "flat_steps": "training",
    "policy_logits": "training",
    "evaluate_policy_loss": "training",
    "PolicyRun": "training",
    "search_pools": "training",
    "train_policy": "training",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.navigation.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.navigation' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
