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
    """The folder above the imported ``ptzlab`` package: the clone in a checkout (see :func:`checkout_root`).

    Package code finds shipped data through :mod:`ptzlab.base.data_paths`, never beside this folder."""
    return Path(__file__).resolve().parents[2]  # ptzlab/base/runtime.py


def checkout_root() -> Path | None:
    """The clone that holds the imported package (``pyproject.toml`` of project ``ptzlab`` beside the
    package folder; an editable install counts), or None for an installed package (a wheel in site-packages)."""
    project = repo_root() / "pyproject.toml"
    try:
        return (
            repo_root()
            if project.is_file() and 'name = "ptzlab"' in project.read_text(encoding="utf-8")
            else None
        )
    except OSError:
        return None


def assets_dir() -> Path:
    """The checkout's ``assets/`` (tests and experiments, which run in a clone). Package code locates shipped
    files with :func:`ptzlab.base.data_paths.find` and writes under :func:`ptzlab.base.data_paths.output_root`."""
    return repo_root() / "assets"


def cache_dir() -> Path:
    """Where generated data sets go: ``$PTZLAB_CACHE``; in a checkout the git-ignored ``datasets/cache``;
    for an installed package ``$XDG_CACHE_HOME/ptzlab`` (default ``~/.cache/ptzlab``), never inside
    site-packages."""
    env = os.environ.get("PTZLAB_CACHE")
    if env:
        return Path(env)
    if checkout_root() is not None:
        return repo_root() / "datasets" / "cache"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ptzlab"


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

    aten = (
        torch.backends.cpu.get_cpu_capability().upper()
    )  # 'AVX512', 'AVX2', 'DEFAULT', 'SVE256', ...
    cap = (
        (os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or "ALL")
        .strip()
        .upper()
    )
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
    return torch.autocast(
        device.type, dtype=torch.bfloat16, enabled=resolve_precision(precision, device) == "bf16"
    )


def namespace_trap() -> str | None:
    """Why ``ptzlab`` is not this package, when Python runs in the folder above the clone, else None.

    There the clone's own folder (``ptzlab/``, without ``__init__.py``) is imported as an empty namespace
    package in the package's place; commands then fail far from the cause (``cannot import name
    'load_encoder' from 'ptzlab' (unknown location)``, ``Namespace ptzlab not found``). This module refuses to load in that case
    (ImportError with this text), and ``python -m ptzlab`` prints it as its one-line error.
    """
    import sys

    package = sys.modules.get("ptzlab")
    if package is None or getattr(package, "__file__", None) is not None:
        return None
    portions = [str(p) for p in getattr(package, "__path__", [])]
    clone = next(
        (p for p in portions if Path(p, "pyproject.toml").is_file()),
        portions[0] if portions else "?",
    )
    return (
        f"'ptzlab' was imported as an empty namespace package from {clone}, not as the package: Python is "
        f"running in the folder above the clone, whose folder of that name shadows the package; "
        f"cd {clone} and run it from there"
    )


if namespace_trap() is not None:
    raise ImportError(namespace_trap())
