"""The layer every lesson stands on: run-time settings and the test flag (runtime), checked inputs
(inputs), progress bars (progress), CPU threads (threads), atomic files and locks (output_files),
checkpoints (checkpoints), where shipped data lives (data_paths).

Every public name of the submodules is importable from here (``from ptzlab.base import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "FORMAT": "checkpoints",
    "CheckpointError": "checkpoints",
    "remove_stale_tmp": "checkpoints",
    "tensor_bytes": "checkpoints",
    "save_atomic": "checkpoints",
    "claim_training_outputs": "checkpoints",
    "check_container": "checkpoints",
    "load_checkpoint": "checkpoints",
    "config_int": "checkpoints",
    "config_choice": "checkpoints",
    "check_state_shapes": "checkpoints",
    "check_finite": "checkpoints",
    "DATA_ENV": "data_paths",
    "PACKAGE_DATA": "data_paths",
    "RECORD_PREFIX": "data_paths",
    "CLONE_HINT": "data_paths",
    "DataMissing": "data_paths",
    "package_dir": "data_paths",
    "checkout": "data_paths",
    "package_data_dir": "data_paths",
    "user_data_dir": "data_paths",
    "search_roots": "data_paths",
    "output_root": "data_paths",
    "locate": "data_paths",
    "how_to_get": "data_paths",
    "find": "data_paths",
    "require": "data_paths",
    "path_for": "data_paths",
    "output_path": "data_paths",
    "record_name": "data_paths",
    "resolve_record": "data_paths",
    "notebooks_dir": "data_paths",
    "InputError": "inputs",
    "one_line_parser_errors": "inputs",
    "int_in": "inputs",
    "float_in": "inputs",
    "MAX_THREADS": "inputs",
    "MAX_SECONDS": "inputs",
    "MAX_SEED": "inputs",
    "MAX_MINUTES": "inputs",
    "MAX_STEPS": "inputs",
    "npy_header": "inputs",
    "read_images_file": "inputs",
    "NO_SPACE_ERRNOS": "output_files",
    "check_not_empty": "output_files",
    "check_regular_output": "output_files",
    "check_output_file": "output_files",
    "check_output_dir": "output_files",
    "OutOfSpace": "output_files",
    "out_of_space": "output_files",
    "check_free_space": "output_files",
    "reserve_blocks": "output_files",
    "is_out_of_space": "output_files",
    "space_checked": "output_files",
    "OutputBusy": "output_files",
    "lock_path": "output_files",
    "acquire_lock": "output_files",
    "output_lock": "output_files",
    "claim_outputs": "output_files",
    "release_claimed_outputs": "output_files",
    "full_disk_notes": "output_files",
    "writer_alive": "output_files",
    "remove_stale_partials": "output_files",
    "Interrupted": "output_files",
    "note_on_interrupt": "output_files",
    "tmp_pattern": "output_files",
    "SPACE_MARGIN": "output_files",
    "atomic_output": "output_files",
    "write_atomic": "output_files",
    "write_json_atomic": "output_files",
    "file_sha256": "output_files",
    "locked": "output_files",
    "WIDTH": "progress",
    "LIVE_INTERVAL": "progress",
    "LOG_INTERVAL": "progress",
    "in_kernel": "progress",
    "wanted": "progress",
    "progress_bar": "progress",
    "final_text": "progress",
    "TEST_FLAG": "runtime",
    "running_as_test": "runtime",
    "budget": "runtime",
    "default_device": "runtime",
    "repo_root": "runtime",
    "checkout_root": "runtime",
    "assets_dir": "runtime",
    "cache_dir": "runtime",
    "machine_description": "runtime",
    "PRECISIONS": "runtime",
    "cpu_vector_isa": "runtime",
    "use_channels_last": "runtime",
    "has_fast_bf16": "runtime",
    "resolve_precision": "runtime",
    "autocast": "runtime",
    "namespace_trap": "runtime",
    "WAIT_POLICY": "threads",
    "cgroup_cpu_limit": "threads",
    "available_cpus": "threads",
    "configure": "threads",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.base.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.base' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
