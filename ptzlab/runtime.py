"""Run-time switches shared by every part of ptzlab: the test flag, the device, paths, machine facts.

The one switch for scale is the environment variable ``PTZLAB_TEST``: when it is set to ``1`` (nbval
and pytest set it), notebooks and commands shrink their budgets so that they run in seconds, through
exactly the same code path.
"""
from __future__ import annotations

import os
import platform
from pathlib import Path

TEST_FLAG = "PTZLAB_TEST"


def running_as_test() -> bool:
    """True when ``PTZLAB_TEST`` is set to 1/true/yes: budgets shrink, code paths stay the same."""
    return os.environ.get(TEST_FLAG, "").strip().lower() in {"1", "true", "yes", "on"}


def budget(full, test):
    """Return ``test`` under the test flag, else ``full`` (any type: step counts, sizes, seconds)."""
    return test if running_as_test() else full


def default_device():
    """``torch.device('cuda')`` when a GPU is present, else CPU."""
    import torch

    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def repo_root() -> Path:
    """The checkout that holds the ``ptzlab`` package (assets/, datasets/ live beside it)."""
    return Path(__file__).resolve().parent.parent


def assets_dir() -> Path:
    """``assets/``: shipped weights (``assets/weights``), results (``assets/results``), textures."""
    return repo_root() / "assets"


def cache_dir() -> Path:
    """Where generated data sets go: ``$PTZLAB_CACHE`` or the git-ignored ``datasets/cache``."""
    env = os.environ.get("PTZLAB_CACHE")
    return Path(env) if env else repo_root() / "datasets" / "cache"


def machine_description() -> str:
    """A one-line description of this machine for result files, e.g. '2-core x86_64 CPU, torch 2.13.0'."""
    import torch

    if torch.cuda.is_available():
        dev = torch.cuda.get_device_name(0)
    else:
        dev = f"{os.cpu_count()}-core {platform.machine()} CPU"
    return f"{dev}, Linux {platform.release().split('-')[0]}, torch {torch.__version__}"


PRECISIONS = ("fp32", "bf16", "auto")

# oneDNN's ISA names (ONEDNN_MAX_CPU_ISA) of the AVX-512 family and above; AVX2, AVX2_VNNI, SSE41 ... are not
_WIDE_ONEDNN_ISAS = ("AVX512", "AVX10", "AMX")


def cpu_vector_isa() -> str:
    """The vector ISA that both ATen and oneDNN use on this CPU: ``'avx512'`` (AVX-512 or AMX), ``'avx2'`` or
    ``'other'`` (older x86, ARM, ...).

    Honours the caps a user (or the test suite) sets: ``ATEN_CPU_CAPABILITY=avx2`` and
    ``ONEDNN_MAX_CPU_ISA=AVX2`` (or the older ``DNNL_MAX_CPU_ISA``) make an AVX-512 machine answer ``'avx2'``,
    as most laptops do.
    """
    import torch

    aten = torch.backends.cpu.get_cpu_capability().upper()  # 'AVX512', 'AVX2', 'DEFAULT', 'SVE256', ...
    cap = (os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or "ALL").strip().upper()
    onednn_wide = cap in ("ALL", "DEFAULT") or cap.startswith(_WIDE_ONEDNN_ISAS)
    if aten.startswith("AVX512") and onednn_wide:
        return "avx512"
    if aten.startswith(("AVX2", "AVX512")):
        return "avx2"
    return "other"


def use_channels_last(device) -> bool:
    """Whether convolutions on ``device`` run in the channels-last memory format (a speed setting only).

    On a GPU, yes. On a CPU only where oneDNN runs its AVX-512 kernels: there channels-last trains the
    classroom encoder 1.0-1.2x (bf16) and 1.3-1.6x (fp32) faster (``python -m ptzlab bench train
    --skip-accuracy``, record ``train/throughput/channels_last``). Elsewhere no: on AVX2 CPUs, oneDNN's
    strided 1x1 convolution backward (``brgconv_strided:avx2``, torch 2.13) aborts or corrupts memory in
    channels-last (``tests/test_avx2_path.py`` keeps the reproduction).
    """
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        return True
    return device.type == "cpu" and cpu_vector_isa() == "avx512"


def has_fast_bf16(device) -> bool:
    """True when ``device`` computes bfloat16 natively: a CUDA GPU with bf16 support, or a CPU with AVX512-BF16
    or AMX tiles (where oneDNN runs bf16 convolutions 1.4-1.8x faster than fp32; elsewhere bf16 is emulated)."""
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type != "cpu" or cpu_vector_isa() != "avx512":  # a capped oneDNN emulates bf16
        return False
    try:
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except AttributeError:  # a torch without these probes: assume no native bf16
        return False


def resolve_precision(precision: str, device) -> str:
    """``'fp32'`` or ``'bf16'``: ``'auto'`` becomes bf16 where :func:`has_fast_bf16`, else fp32.

    Raises ValueError for anything but the names in :data:`PRECISIONS`.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if has_fast_bf16(device) else "fp32"
    return precision


def autocast(precision: str, device):
    """A context manager for the forward pass: bf16 autocast (weights, optimizer and loss stay fp32) or a
    no-op for fp32. ``precision`` is 'fp32' / 'bf16', or 'auto' (resolved by :func:`resolve_precision`)."""
    import torch

    device = torch.device(device)
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=resolve_precision(precision, device) == "bf16")


# ------------------------------------------------------------------------------------------ input errors
class InputError(ValueError):
    """A bad argument, file or folder given by the user (not a bug in ptzlab).

    ``python -m ptzlab`` prints these (and their subclasses, such as
    :class:`ptzlab.checkpoints.CheckpointError`) as one line ``python -m ptzlab <command>: error: ...`` and exits
    with status 2, as ``argparse`` does for a bad option; every other exception keeps its traceback.
    """


def _number_type(kind, name: str, lower, inclusive: bool):
    """An ``argparse`` ``type=`` callable: parse with ``kind`` and check ``value >(=) lower``."""
    import argparse
    import math

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}")
        if value < lower or (not inclusive and value == lower):
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}")
        return value

    parse.__name__ = name.replace(" ", "_")  # argparse names the type in its messages
    return parse


positive_int = _number_type(int, "a positive integer (>= 1)", 1, True)
"""``argparse`` type: an int >= 1 (``--batch-size``, ``--steps``, ``--count`` ...)."""
non_negative_int = _number_type(int, "an integer >= 0", 0, True)
"""``argparse`` type: an int >= 0 (``--seed``)."""
positive_float = _number_type(float, "a finite number > 0", 0.0, False)
"""``argparse`` type: a finite float > 0 (``--minutes``, ``--lr``, ``--checkpoint-minutes`` ...)."""
non_negative_float = _number_type(float, "a finite number >= 0", 0.0, True)
"""``argparse`` type: a finite float >= 0."""


# ------------------------------------------------------------------------------------------ output paths
def _probe_writable(folder: Path, what: str, path: Path) -> None:
    """Create and remove a temporary file in ``folder``; InputError naming ``what`` when that fails."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=f".ptzlab-probe.{os.getpid()}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"{what} {str(path)!r}: cannot write into folder {str(folder)!r} "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def _existing_ancestor(path: Path, what: str, original: Path) -> Path:
    """The nearest ancestor of ``path`` that exists; InputError when it is not a folder."""
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{what} {str(original)!r}: {str(parent)!r} is a file, not a folder")
            return parent
    return Path(".")  # pragma: no cover - the root always exists


def _ready_folder(folder: Path, what: str, original: Path, make_dirs: bool, flag: str) -> None:
    """Make sure ``folder`` exists (creating it only when ``make_dirs``) and is writable."""
    if folder.is_dir():
        _probe_writable(folder, what, original)
        return
    ancestor = _existing_ancestor(folder, what, original)
    if not make_dirs:
        raise InputError(f"{what} {str(original)!r}: folder {str(folder)!r} does not exist "
                         f"(create it, or pass {flag} to create it)")
    _probe_writable(ancestor, what, original)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{what} {str(original)!r}: cannot create folder {str(folder)!r} "
                         f"({exc.strerror or exc})") from None


def check_output_file(path, what: str = "--out", make_dirs: bool = False, flag: str = "--make-dirs") -> Path:
    """Check, before any work, that a file can be written at ``path``; return it as a Path.

    The file itself need not exist (checkpoints are written beside it and renamed into place, so only
    its folder must be writable). Nothing is written except a probe file that is removed at once, and
    folders only when ``make_dirs`` is true.

    Parameters
    ----------
    path : str or Path
        The file to be written (e.g. a ``--out`` or ``--checkpoint`` path).
    what : str
        How errors name it (the command-line option).
    make_dirs : bool
        Create missing parent folders (``--make-dirs``); otherwise a missing folder is an error.
    flag : str
        The option that sets ``make_dirs``, named in the error.

    Raises
    ------
    InputError
        ``path`` is a folder, a parent is a file, the parent folder is missing (and ``make_dirs`` is
        false) or cannot be written.
    """
    original = Path(path)
    path = original.expanduser()
    if path.is_dir():
        raise InputError(f"{what} {str(original)!r} is a folder; give the path of a file (in it or elsewhere)")
    _ready_folder(path.parent if str(path.parent) else Path("."), what, original, make_dirs, flag)
    return path


def check_output_dir(path, what: str = "--out", make_dirs: bool = False, flag: str = "--make-dirs") -> Path:
    """Check, before any work, that files can be written into folder ``path``; return it as a Path.

    The folder itself is created when missing (commands that write a folder own it), but its parent
    must exist unless ``make_dirs``.

    Raises
    ------
    InputError
        ``path`` is a file, a parent is a file, the parent is missing (and ``make_dirs`` is false), or
        the folder cannot be written.
    """
    original = Path(path)
    path = original.expanduser()
    if path.exists() and not path.is_dir():
        raise InputError(f"{what} {str(original)!r} is a file, not a folder")
    if not path.is_dir():
        parent = path.parent if str(path.parent) else Path(".")
        _ready_folder(parent, what, original, make_dirs, flag)
        try:
            path.mkdir(exist_ok=True)
        except OSError as exc:
            raise InputError(f"{what} {str(original)!r}: cannot create the folder ({exc.strerror or exc})") from None
    _probe_writable(path, what, original)
    return path


# ------------------------------------------------------------------------------------------ stale partial files
def _process_start_time(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), from /proc; None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, after the command name
        btime = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                     if line.startswith("btime "))
        return btime + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def writer_alive(pid: int, file_mtime: float | None = None) -> bool:
    """Whether the process ``pid`` that names a partial file may still be writing it.

    False when no process has that id; also False when the process with that id started after the
    file was last written (the id was reused by a later process, so the writer is gone). Where that
    cannot be told (no /proc), a living id counts as the writer.
    """
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's living process
        pass
    except OSError:
        return False
    if file_mtime is not None:
        started = _process_start_time(pid)
        if started is not None and started > file_mtime + 1.0:
            return False
    return True


def remove_stale_partials(folder, pattern: str) -> list[Path]:
    """Delete the partial files that killed runs left in ``folder``; return what was deleted.

    Parameters
    ----------
    folder : str or Path
        Where to look (a missing folder deletes nothing).
    pattern : str
        A regular expression matched against whole file names, with a group named ``pid``: the id of
        the process that writes the file (ptzlab puts it into every temporary name).

    A file is deleted only when its writer is gone (:func:`writer_alive` is false): a file that a
    running process is still writing, this one included, is left alone.
    """
    import re

    folder = Path(folder)
    regex = re.compile(pattern)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = regex.fullmatch(entry.name)
        if match is None or not entry.is_file(follow_symlinks=False):
            continue
        try:
            mtime = entry.stat(follow_symlinks=False).st_mtime
        except OSError:
            continue
        if writer_alive(int(match.group("pid")), mtime):
            continue
        try:
            os.unlink(entry.path)
        except FileNotFoundError:  # another process cleaned it first
            continue
        except OSError:
            continue
        removed.append(Path(entry.path))
    return removed
