"""Atomic checkpoint writing and safe loading (``weights_only=True``) with errors that name the file.

Every ptzlab checkpoint is a plain dict with ``format == 'ptzlab'``, a ``kind`` (``'ptz_encoder'``,
``'policy'``, ``'train_state'``, ...), a ``config`` dict and tensors; nothing that needs pickle.

Loading checks, in order, before any module is built: the file exists; its zip container is intact
(every member's CRC-32, :meth:`zipfile.ZipFile.testzip`, about 1 ms for a shipped 1.5 MB encoder), so
flipped bytes are an error rather than silently wrong weights; ``torch.load(..., weights_only=True)``
reads it; it is a ptzlab checkpoint of the expected kind. The loaders of each kind
(:func:`ptzlab.ptz.models.load_encoder`, :func:`ptzlab.navigation.policy.load_policy`) then check the config's fields
against known ranges (:func:`config_int`, :func:`config_choice`) and the tensors' shapes against those of
the module the config describes, and that every floating-point tensor is finite (:func:`check_state_shapes`).

Temporary files are named ``<file>.<pid>.<random>.tmp``; one whose writing process is gone (a killed
run) is removed the next time a file is saved beside it.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import torch

from ptzlab.base import output_files
from ptzlab.base.inputs import InputError
from ptzlab.base.output_files import claim_outputs

FORMAT = "ptzlab"


class CheckpointError(InputError):
    """A file that is missing, truncated, corrupt, not a checkpoint, or a checkpoint of another
    kind/config, or whose config or tensors fall outside what ptzlab can build (a ValueError)."""


def remove_stale_tmp(path) -> list[Path]:
    """Delete temporary files that killed writers of ``path`` left beside it (``<name>.<pid>.*.tmp``
    whose process is gone); a file that a living process is writing stays. Returns what was deleted."""
    return output_files.remove_stale_tmp(path)


def tensor_bytes(obj) -> int:
    """Bytes of every tensor inside ``obj`` (dicts, lists and tuples searched): about a checkpoint's size."""
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if isinstance(obj, dict):
        return sum(tensor_bytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(tensor_bytes(v) for v in obj)
    return 0


def save_atomic(obj: dict, path) -> Path:
    """Write ``obj`` with ``torch.save`` to a temporary file beside ``path``, then rename it into place.

    A run killed mid-write leaves the previous file intact (``os.replace`` is atomic on POSIX) and a
    temporary file ``<name>.<pid>.<random>.tmp``, which the next save to ``path`` removes. A full disk
    removes the temporary file, leaves the previous ``path`` as it was and raises
    :class:`ptzlab.base.output_files.OutOfSpace` naming the folder and the space needed; an existing ``path``
    that is not a regular file (``/dev/full``, a fifo) is refused (the output layer,
    :func:`ptzlab.base.output_files.atomic_output`).
    """
    path = Path(path)
    with output_files.atomic_output(path, needed=tensor_bytes(obj)) as tmp, open(tmp, "wb") as f:
        torch.save(obj, f)  # closing flushes: a full disk may fail there too
    return path


def claim_training_outputs(out, state) -> None:
    """Lock a training command's encoder ``out`` and training state ``state`` until the command ends
    (:func:`ptzlab.base.output_files.claim_outputs`): a second run with the same ``--out`` or ``--checkpoint``
    refuses at once. On a full disk the error adds what survives: the last training state written
    (atomic saves never replace it with a partial file), from which the same command resumes."""
    state = Path(state)

    def kept() -> str:
        return (
            f"the last training state {str(state)!r} is kept: the same command resumes from it"
            if state.is_file()
            else "no training state had been saved yet"
        )

    claim_outputs([(out, "--out"), (state, "--checkpoint")], on_full_disk=kept)


def check_container(path) -> None:
    """Raise CheckpointError naming ``path`` when its zip container is damaged (a CRC mismatch, a bad
    header or a truncated member). Files that are not zip archives (older torch formats) pass."""
    path = Path(path)
    if not zipfile.is_zipfile(path):
        return
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (
        zipfile.BadZipFile,
        zlib.error,
        OSError,
        EOFError,
        ValueError,
        NotImplementedError,
    ) as exc:
        raise CheckpointError(
            f"{path} is a corrupt checkpoint (its zip container is damaged: {exc})"
        ) from exc
    if bad is not None:
        raise CheckpointError(
            f"{path} is a corrupt checkpoint: member {bad!r} fails its CRC check "
            "(the file was damaged after it was written)"
        )


def _starts_like_zip(path: Path) -> bool:
    """Whether the file begins with a zip local-file header (a truncated archive still does)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def load_checkpoint(path, kind: str | None = None) -> dict:
    """Load a ptzlab checkpoint with ``torch.load(..., weights_only=True)`` on the CPU.

    Raises
    ------
    CheckpointError
        naming the file when it is missing, unreadable/truncated, corrupt (fails the zip's CRC check),
        not a ptzlab checkpoint, or of another ``kind`` than asked for.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    check_container(path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except (
        Exception
    ) as exc:  # truncated zip, foreign pickle, random bytes ... (torch's text stays in the chain)
        what = (
            "its zip archive is truncated or damaged"
            if zipfile.is_zipfile(path) or _starts_like_zip(path)
            else "it is not a torch zip archive"
        )
        raise CheckpointError(
            f"{path} is not a readable ptzlab checkpoint: {what} "
            "(a truncated, corrupt or foreign file)"
        ) from exc
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise CheckpointError(
            f"{path} is a torch file but not a ptzlab checkpoint (no format='{FORMAT}')"
        )
    if kind is not None and obj.get("kind") != kind:
        raise CheckpointError(f"{path} holds a '{obj.get('kind')}' checkpoint, expected '{kind}'")
    return obj


# ----------------------------------------------------------------------------------------- validation
_MISSING = object()


def config_int(
    path, config: dict, key: str, low: int, high: int, default=_MISSING, where: str = "config"
) -> int:
    """``config[key]`` as an int, or CheckpointError naming the file, the field, its value and the range.

    Parameters
    ----------
    path : the checkpoint file (named in errors).
    config : the checkpoint's config dict.
    key : the field; ``low`` <= value <= ``high`` (ints only, not bools).
    default : used when the field is absent; without it an absent field is an error.
    where : how errors name the dict (``'config'``, ``"config['encoder']"`` ...).
    """
    value = config.get(key, default)
    if value is _MISSING:
        raise CheckpointError(
            f"{path}: {where} lacks the field {key!r} (an int in [{low}, {high}])"
        )
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise CheckpointError(
            f"{path}: {where} field {key}={value!r} is outside the range ptzlab builds "
            f"(an int in [{low}, {high}])"
        )
    return value


def config_choice(path, config: dict, key: str, choices, default=_MISSING, where: str = "config"):
    """``config[key]`` when it is one of ``choices``, else CheckpointError naming file, field and choices."""
    value = config.get(key, default)
    if value is _MISSING:
        raise CheckpointError(f"{path}: {where} lacks the field {key!r} (one of {tuple(choices)})")
    if isinstance(value, bool) and not any(isinstance(c, bool) for c in choices):
        raise CheckpointError(
            f"{path}: {where} field {key}={value!r} is not one of {tuple(choices)}"
        )
    if not any(value is c or (type(value) is type(c) and value == c) for c in choices):
        raise CheckpointError(
            f"{path}: {where} field {key}={value!r} is not one of {tuple(choices)}"
        )
    return value


def check_state_shapes(path, state, expected: dict, what: str) -> None:
    """Compare a checkpoint's tensors with the state dict of the module its config describes.

    Parameters
    ----------
    path : the checkpoint file (named in errors).
    state : the file's ``state_dict`` (name -> tensor).
    expected : name -> tensor of the module built from the validated config, normally on the ``meta``
        device (shapes only, no memory).
    what : how errors name the architecture, e.g. ``'PTZEncoder(width=16, crop_size=64)'``.

    Raises
    ------
    CheckpointError
        ``state`` is not a dict of tensors, lacks or adds names, a tensor's shape differs, or a
        floating-point tensor holds NaN or infinity (a diverged or damaged training).
    """
    if not isinstance(state, dict):
        raise CheckpointError(
            f"{path}: 'state_dict' is a {type(state).__name__}, not a dict of tensors"
        )
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise CheckpointError(
            f"{path}: weights are for another architecture than the recorded {what} "
            f"(missing {missing[:3]}{' ...' if len(missing) > 3 else ''}, "
            f"unexpected {extra[:3]}{' ...' if len(extra) > 3 else ''})"
        )
    for key, ref in expected.items():
        tensor = state[key]
        if not isinstance(tensor, torch.Tensor):
            raise CheckpointError(
                f"{path}: weight {key} is a {type(tensor).__name__}, not a tensor"
            )
        if tuple(tensor.shape) != tuple(ref.shape):
            raise CheckpointError(
                f"{path}: weight {key} has shape {tuple(tensor.shape)}, the recorded {what} "
                f"needs {tuple(ref.shape)}"
            )
        if tensor.is_floating_point() != ref.is_floating_point():
            raise CheckpointError(
                f"{path}: weight {key} has dtype {tensor.dtype}, the recorded {what} "
                f"needs a {'floating-point' if ref.is_floating_point() else 'integer'} tensor"
            )
        check_finite(path, key, tensor)


def check_finite(path, key: str, tensor: torch.Tensor) -> None:
    """CheckpointError naming the file and tensor ``key`` when a floating-point ``tensor`` holds NaN or inf."""
    if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
        bad = int((~torch.isfinite(tensor)).sum())
        kind = "NaN" if bool(torch.isnan(tensor).any()) else "infinite"
        raise CheckpointError(
            f"{path}: weight {key} holds {bad} of {tensor.numel()} non-finite values ({kind}); "
            "the file comes from a diverged or damaged training and cannot be used"
        )
