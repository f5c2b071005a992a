"""Atomic checkpoint writing and safe loading (``weights_only=True``) with errors that name the file.

Every ptzlab checkpoint is a plain dict with ``format == 'ptzlab'``, a ``kind`` (``'ptz_encoder'``,
``'policy'``, ``'train_state'``, ...), a ``config`` dict and tensors; nothing that needs pickle.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

FORMAT = "ptzlab"


class CheckpointError(ValueError):
    """A file that is missing, truncated, not a checkpoint, or a checkpoint of another kind/config."""


def save_atomic(obj: dict, path) -> Path:
    """Write ``obj`` with ``torch.save`` to a temporary file beside ``path``, then rename it into place.

    A run killed mid-write leaves the previous file intact (``os.replace`` is atomic on POSIX).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; checkpoints are shared files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path, kind: str | None = None) -> dict:
    """Load a ptzlab checkpoint with ``torch.load(..., weights_only=True)`` on the CPU.

    Raises
    ------
    CheckpointError
        naming the file when it is missing, unreadable/truncated, not a ptzlab checkpoint, or of
        another ``kind`` than asked for.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, foreign pickle, random bytes ...
        raise CheckpointError(
            f"{path} is not a readable ptzlab checkpoint (truncated, corrupt or foreign file): {exc}"
        ) from exc
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise CheckpointError(f"{path} is a torch file but not a ptzlab checkpoint (no format='{FORMAT}')")
    if kind is not None and obj.get("kind") != kind:
        raise CheckpointError(f"{path} holds a '{obj.get('kind')}' checkpoint, expected '{kind}'")
    return obj
