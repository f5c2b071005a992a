"""``python -m ptzlab lab``: open the notebooks in JupyterLab, with this Python's Jupyter.

Jupyter refuses to start as root without ``--allow-root`` (containers and course servers run as root),
so the command adds it there; any other option is passed on to ``jupyter lab`` unchanged.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

from ptzlab.inputs import InputError
from ptzlab.runtime import repo_root


def notebooks_dir() -> Path:
    """``notebooks/`` of the checkout that holds the package."""
    return repo_root() / "notebooks"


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
                    "command does not know are passed on to 'jupyter lab' (e.g. --port 8890 --no-browser).")
    parser.add_argument("--dir", default=None, help="folder to open (default: the checkout's notebooks/)")
    parser.add_argument("--print-command", action="store_true",
                        help="print the jupyter command instead of running it")
    return parser.parse_known_args(argv)


def cli(argv: list[str]) -> int:
    """Replace this process with ``jupyter lab <notebooks>`` (:func:`lab_command`)."""
    args, extra = _parse(argv)
    folder = Path(args.dir) if args.dir is not None else notebooks_dir()
    if not folder.is_dir():
        where = "--dir" if args.dir is not None else "the notebooks folder"
        raise InputError(f"{where} {str(folder)!r} does not exist (the notebooks ship with the repository: "
                         "run this from a clone installed with 'pip install -r environment.txt', or pass --dir)")
    if importlib.util.find_spec("jupyterlab") is None:
        raise InputError(f"JupyterLab is not installed for {sys.executable} "
                         "(install the course environment: pip install -r environment.txt)")
    command = lab_command(folder, extra, as_root=hasattr(os, "geteuid") and os.geteuid() == 0)
    if args.print_command:
        print(" ".join(command))
        return 0
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, command)  # Ctrl-C and the exit status are jupyter's own
    return 0  # pragma: no cover - execv does not return
