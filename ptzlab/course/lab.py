"""``python -m ptzlab lab``: open the notebooks in JupyterLab, with this Python's Jupyter.

Jupyter refuses to start as root without ``--allow-root`` (containers and course servers run as root),
so the command adds it there; any other option is passed on to ``jupyter lab`` unchanged.

In a checkout it opens the clone's ``notebooks/``. An installed package (a wheel, no clone) carries copies of
the notebooks that are never run in place (Jupyter saves into the folder it opens): the command copies the
missing ones into ``./ptzlab-notebooks`` (:data:`WORKING_COPY`, existing files are kept) and opens that.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import sys
from pathlib import Path

from ptzlab.base import data_paths
from ptzlab.base.inputs import InputError

WORKING_COPY = "ptzlab-notebooks"  # where an installed package's notebooks are copied to be opened


def notebooks_dir() -> Path:
    """The notebooks: the checkout's ``notebooks/``, or an installed package's shipped copies."""
    return data_paths.notebooks_dir()


def working_copy(folder=WORKING_COPY) -> tuple[Path, list[Path]]:
    """Copy the installed package's notebooks that ``folder`` lacks into it (created when missing; files
    already there are kept, a student's work included). Returns ``(folder, [copied files])``."""
    source = notebooks_dir()
    shipped = sorted(source.glob("*.ipynb"))
    if not shipped:
        raise InputError(
            f"the installed package carries no notebooks ({source} is empty or missing): "
            "pass --dir, or clone the repository and run this in the clone"
        )
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{str(folder)!r} is a file, not a folder for the notebooks (pass --dir)")
    folder.mkdir(parents=True, exist_ok=True)
    copied = []
    for nb in shipped:
        if not (folder / nb.name).exists():
            shutil.copyfile(nb, folder / nb.name)
            copied.append(folder / nb.name)
    return folder, copied


def lab_command(folder, extra: list[str], as_root: bool) -> list[str]:
    """The ``jupyter lab`` command line (argv list) that opens ``folder``.

    Parameters
    ----------
    folder : str or Path
        The folder JupyterLab opens.
    extra : list of str
        Options passed on to ``jupyter lab`` (``--port 8890``, ``--no-browser`` ...).
    as_root : bool
        Add ``--allow-root`` (unless ``extra`` has it already).
    """
    command = [sys.executable, "-m", "jupyter", "lab", str(folder), *extra]
    if as_root and "--allow-root" not in extra:
        command.append("--allow-root")
    return command


def _parse(argv):
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab lab",
        description="Open the notebooks in JupyterLab (adds --allow-root when run as root). Options this "
        "command does not know are passed on to 'jupyter lab' (e.g. --port 8890 --no-browser).",
    )
    parser.add_argument(
        "--dir",
        default=None,
        help="folder to open (default: the checkout's notebooks/; for an "
        f"installed package ./{WORKING_COPY}, filled with its notebooks)",
    )
    parser.add_argument(
        "--print-command",
        action="store_true",
        help="print the jupyter command instead of running it",
    )
    return parser.parse_known_args(argv)


def cli(argv: list[str]) -> int:
    """Replace this process with ``jupyter lab <notebooks>`` (:func:`lab_command`)."""
    args, extra = _parse(argv)
    installed = args.dir is None and data_paths.checkout() is None
    if installed and not args.print_command:
        folder, copied = working_copy()
        if copied:
            print(f"copied {len(copied)} notebooks into {folder}/", flush=True)
    else:
        folder = Path(
            WORKING_COPY if installed else args.dir if args.dir is not None else notebooks_dir()
        )
    if not folder.is_dir() and not (installed and args.print_command):
        where = "--dir" if args.dir is not None else "the notebooks folder"
        raise InputError(
            f"{where} {str(folder)!r} does not exist (the notebooks ship with the repository: "
            "run this from a clone installed with 'pip install -r environment.txt', or pass --dir)"
        )
    if importlib.util.find_spec("jupyterlab") is None:
        raise InputError(
            f"JupyterLab is not installed for {sys.executable} "
            "(install the course environment: pip install -r environment.txt)"
        )
    command = lab_command(folder, extra, as_root=hasattr(os, "geteuid") and os.geteuid() == 0)
    if args.print_command:
        print(" ".join(command))
        return 0
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, command)  # Ctrl-C and the exit status are jupyter's own
    return 0  # pragma: no cover - execv does not return
