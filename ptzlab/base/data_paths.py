"""Where ptzlab finds the data it ships, and where its commands write by default.

Shipped data are the files of the repository's ``assets/`` folder, each named by its path inside it (a
*data name*, always with ``/``): ``textures/<name>.png`` (the room world's photo tiles), ``paper/*.png`` (the
paper's Figure 4 panels), ``results/*.json`` (paper numbers are code, ``ptzlab.paper.numbers``; our reference
results are files), ``weights/ptz_<row>.pt`` (encoders) and ``weights/policies/<name>.pt`` (navigation
policies). A data name is looked for in these folders, in this order (:func:`search_roots`); the first that
holds the file wins:

1. ``$PTZLAB_DATA``, when set: a folder laid out like ``assets/`` (a clone's ``assets/``, or a course's
   shared copy of it). Set to anything but an existing folder, it is an error, not skipped.
2. The checkout ptzlab runs from: ``<clone>/assets`` when the imported package sits in a clone of the
   repository (its ``pyproject.toml`` beside the package folder; an editable install counts).
3. The user's data: ``<cache>/assets``, where commands write outside a checkout (:func:`output_root`);
   ``<cache>`` is :func:`ptzlab.base.runtime.cache_dir` (``$PTZLAB_CACHE``, else ``~/.cache/ptzlab``). Not
   searched in a checkout, whose commands write into the checkout.
4. The installed package's own data: ``ptzlab/_data`` inside the installed package, the part of
   ``assets/`` that the wheel ships (``docs/install.md`` says which files and why). Not searched in a
   checkout, which has all of ``assets/``.

A file found nowhere is a :class:`DataMissing` (an ``InputError``: one line, exit status 2 on the command
line) that names the folders searched and the command that makes or gets the file (:func:`how_to_get`).
Notebooks and commands check what they need up front (:func:`require`), before any training.

Writing: commands write where they are told (``--out-dir``, ``--results`` ...) and otherwise into
:func:`output_root`: ``$PTZLAB_DATA`` when set, else the checkout's ``assets/``, else ``<cache>/assets``.
Nothing is ever written into the installed package's folder.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

from ptzlab.base.inputs import InputError
from ptzlab.base.runtime import cache_dir, checkout_root

DATA_ENV = "PTZLAB_DATA"
PACKAGE_DATA = (
    "_data"  # the folder inside the installed package that holds the wheel's share of assets/
)
RECORD_PREFIX = (
    "assets"  # results files name shipped files 'assets/<data name>' (the checkout's layout)
)
CLONE_HINT = f"or clone the repository and set {DATA_ENV}=<clone>/assets"


class DataMissing(InputError, FileNotFoundError):
    """A shipped data file that none of the searched folders holds (or a ``$PTZLAB_DATA`` that is no folder).

    The message is one line: the data name, the folders searched, and the command that gets the file."""


def package_dir() -> Path:
    """The folder of the imported ``ptzlab`` package (in a clone or in site-packages)."""
    return Path(__file__).resolve().parents[1]  # ptzlab/base/data_paths.py


def checkout() -> Path | None:
    """The clone that holds the imported package, or None when it is installed (a wheel in site-packages)."""
    return checkout_root()


def package_data_dir() -> Path:
    """``ptzlab/_data`` of the installed package (the wheel's share of ``assets/``; absent in a clone)."""
    return package_dir() / PACKAGE_DATA


def user_data_dir() -> Path:
    """``<cache>/assets``: where commands write outside a checkout (``$PTZLAB_CACHE``, else ``~/.cache/ptzlab``)."""
    return cache_dir() / "assets"


def _env_root() -> Path | None:
    value = os.environ.get(DATA_ENV, "").strip()
    if not value:
        return None
    root = Path(value).expanduser()
    if not root.is_dir():
        raise DataMissing(
            f"{DATA_ENV}={value!r} is not a folder (set it to a folder laid out like the "
            "repository's assets/, or unset it)"
        )
    return root


def search_roots() -> list[tuple[str, Path]]:
    """The folders searched for shipped data, in order, as ``(label, folder)`` pairs (see the module text).

    Raises :class:`DataMissing` when ``$PTZLAB_DATA`` is set but is not a folder."""
    roots = []
    env = _env_root()
    if env is not None:
        roots.append((f"${DATA_ENV}", env))
    clone = checkout()
    if clone is not None:
        roots.append(("the checkout", clone / "assets"))
    else:
        roots += [
            ("the user's data", user_data_dir()),
            ("the installed package", package_data_dir()),
        ]
    return roots


def output_root() -> Path:
    """Where commands write by default: ``$PTZLAB_DATA`` when set, else the checkout's ``assets/``, else
    ``<cache>/assets``. Never the installed package's folder."""
    env = _env_root()
    if env is not None:
        return env
    clone = checkout()
    return clone / "assets" if clone is not None else user_data_dir()


def _check_name(name) -> str:
    text = str(name).replace(os.sep, "/")
    parts = PurePosixPath(text).parts
    if not text or text.startswith("/") or not parts or any(p in ("..", ".") for p in parts):
        raise ValueError(
            f"a data name is a relative path inside assets/ such as 'weights/ptz_all_noise.pt', "
            f"got {name!r}"
        )
    return "/".join(parts)


def locate(name) -> Path | None:
    """The file for data name ``name`` (e.g. ``'weights/ptz_all_noise.pt'``) in the first searched folder
    that holds it, or None."""
    name = _check_name(name)
    for _, root in search_roots():
        path = root / name
        if path.is_file():
            return path
    return None


def _how(name: str) -> str | None:
    stem = PurePosixPath(name).stem
    if name.startswith("textures/"):
        return "rebuild the photo textures with 'python -m ptzlab.world.textures'"
    if name.startswith("weights/policies/"):
        return f"train it with 'python -m ptzlab fig4 --only {stem}'"
    if name.startswith("weights/ptz_"):
        return f"train it with 'python -m ptzlab table1 --rows {stem[len('ptz_') :]}'"
    if name.startswith("results/table1"):
        return "write it with 'python -m ptzlab table1'"
    if name.startswith("results/fig4"):
        return "write it with 'python -m ptzlab fig4'"
    if name == "results/matcher_reference.json":
        return "write it with 'python experiments/matcher_reference.py' in a clone"
    return None


def how_to_get(name) -> str:
    """The command that makes or gets data file ``name`` (one phrase, for error messages)."""
    how = _how(_check_name(name))
    return f"{how}, {CLONE_HINT}" if how else f"it ships with the repository: {CLONE_HINT}"


def _searched() -> str:
    return ", ".join(f"{label} ({root})" for label, root in search_roots())


def find(name) -> Path:
    """The file for data name ``name``; :class:`DataMissing` (one line: where it looked, how to get it) if
    no searched folder holds it."""
    path = locate(name)
    if path is None:
        raise DataMissing(f"{_check_name(name)} is missing from {_searched()}: {how_to_get(name)}")
    return path


def require(*names) -> list[Path]:
    """Check up front that every data name in ``names`` is present; returns their files in order.

    Raises one :class:`DataMissing` naming every missing file and the command that gets each."""
    found = [locate(n) for n in names]
    missing = [_check_name(n) for n, p in zip(names, found) if p is None]
    if missing:
        hows = "; ".join(f"{n}: {_how(n) or 'it ships with the repository'}" for n in missing)
        raise DataMissing(f"{', '.join(missing)} missing from {_searched()} ({hows}; {CLONE_HINT})")
    return found


def path_for(name) -> Path:
    """The file for data name ``name`` when one is found (:func:`locate`), else where a command writes it
    (``output_root() / name``). For defaults that a command may read or make; never for writing a file
    that was found."""
    return locate(name) or output_root() / _check_name(name)


def output_path(name) -> Path:
    """Where a command writes data file ``name`` by default: ``output_root() / name``."""
    return output_root() / _check_name(name)


def record_name(path) -> str:
    """How a results file names ``path``: ``'assets/<data name>'`` when it lies in a searched folder (so the
    record reads the same in a clone and an installed package), else its absolute path."""
    path = Path(path).resolve()
    for _, root in search_roots():
        try:
            return f"{RECORD_PREFIX}/{path.relative_to(root.resolve()).as_posix()}"
        except ValueError:
            continue
    return str(path)


def resolve_record(text) -> Path:
    """The file a results file's path names: an absolute path as it is; ``'assets/<data name>'`` through
    the search (:func:`path_for`); any other relative path against the checkout (or the working folder)."""
    path = Path(text)
    if path.is_absolute():
        return path
    parts = PurePosixPath(str(text).replace(os.sep, "/")).parts
    if len(parts) > 1 and parts[0] == RECORD_PREFIX:
        return path_for("/".join(parts[1:]))
    clone = checkout()
    return (clone / path) if clone is not None else path.resolve()


def notebooks_dir() -> Path:
    """The instructor's notebooks: the checkout's ``notebooks/``, or for an installed package its shipped
    copies (``ptzlab/_data/notebooks``, to be read or copied, never run in place: see ``python -m ptzlab lab``)."""
    clone = checkout()
    return clone / "notebooks" if clone is not None else package_data_dir() / "notebooks"
