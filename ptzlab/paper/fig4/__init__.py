"""Figure 4: the driver that trains and evaluates the navigation policies (driver), its command line
(command), provenance, the search-pair choice (search), the loss anatomy (losses), reports and the
end-to-end rows trained until validation success stops rising (long).

Every public name of the submodules is importable from here (``from ptzlab.paper.fig4 import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "shipped_policies_dir": "command",
    "output_paths": "command",
    "check_shipped_targets": "command",
    "parser": "command",
    "results_file": "command",
    "plot_only": "command",
    "ACTION_SELECTION": "driver",
    "REFERENCES": "driver",
    "Fig4Budget": "driver",
    "select_specs": "driver",
    "evaluate_references": "driver",
    "train_config": "driver",
    "choose_action_selection": "driver",
    "train_search_row": "driver",
    "build_rule_row": "driver",
    "encoder_path": "driver",
    "Fig4Run": "driver",
    "PolicyRow": "driver",
    "start_run": "driver",
    "drop_other_episodes": "driver",
    "refresh_references": "driver",
    "row_to_update": "driver",
    "attach_encoder": "driver",
    "shipped_weights": "driver",
    "ptz_features": "driver",
    "train_row": "driver",
    "trained_policy": "driver",
    "select_actions": "driver",
    "evaluate_row": "driver",
    "update_row": "driver",
    "best_end_to_end": "driver",
    "score_the_other_mode": "driver",
    "LOSS_POLICY": "driver",
    "refresh_losses": "driver",
    "run_fig4": "driver",
    "LONG_SUFFIX": "long",
    "LONG_FAMILIES": "long",
    "LR_ROW": "long",
    "LR_GRID": "long",
    "LR_CHOICE_FILE": "long",
    "LongBudget": "long",
    "long_budget": "long",
    "is_long_spec": "long",
    "long_specs": "long",
    "long_search_settings": "long",
    "long_config": "long",
    "row_config": "long",
    "state_file": "long",
    "candidate_name": "long",
    "validation_success": "long",
    "curve": "long",
    "success_record": "long",
    "learning_curves": "long",
    "reference_successes": "long",
    "train_kwargs": "long",
    "lr_choice_path": "long",
    "read_lr_choice": "long",
    "chosen_lr": "long",
    "ensure_lr_choice": "long",
    "scratch_row": "long",
    "family": "long",
    "LR_PANEL": "long",
    "candidate_record": "long",
    "long_table": "long",
    "long_text": "long",
    "lr_choice_table": "long",
    "curve_table": "long",
    "PerfectAnswerPolicy": "losses",
    "encoder_answers": "losses",
    "behind_poses": "losses",
    "behind_answers": "losses",
    "encoder_row_paths": "losses",
    "encoder_row_files": "losses",
    "stale_encoder_rows": "losses",
    "encoder_rows": "losses",
    "split_by_start_view": "losses",
    "head_on_perfect_answers": "losses",
    "train_head_on_perfect_answers": "losses",
    "LOSS_KEYS": "losses",
    "loss_anatomy": "losses",
    "validation_rooms": "provenance",
    "episodes_fingerprint": "provenance",
    "policy_provenance": "provenance",
    "policy_recipe": "provenance",
    "stale_reason": "provenance",
    "check_findings": "report",
    "findings_text": "report",
    "losses_table": "report",
    "results_table": "report",
    "PTZ_SEARCH": "report",
    "RULE_FLOOR": "report",
    "NOISE_ROOMS_SEARCH": "report",
    "TARGET_SUCCESS": "report",
    "search_table": "report",
    "check_search_findings": "report",
    "search_findings_text": "report",
    "print_panel_c": "report",
    "RULE_ROW": "search",
    "RULE_HEAD": "search",
    "RULE_PX_GRID": "search",
    "SEARCH_POOL": "search",
    "PTZ_SEARCH_GRID": "search",
    "END_TO_END_SEARCH_GRID": "search",
    "search_specs": "search",
    "search_grid": "search",
    "is_search_spec": "search",
    "panel_c_records": "search",
    "paper_recipe_row": "search",
    "warm_start": "search",
    "search_provenance": "search",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.paper.fig4.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.paper.fig4' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
