"""A picture of a lesson as students see it: a notebook's cells executed, rendered, and shot by headless Chromium.

    python -m ptzlab notebooks --screenshot docs/images/notebook_04_drive.png [--test-budget]

runs ``notebooks/04_room_navigator.ipynb`` top to bottom on a fresh kernel (:func:`ptzlab.course.notebook_html.execute_notebook`,
full budgets: the notebook takes about 10 s, the whole command about a minute), keeps its section "3. Drive the agent" (the
drive-the-agent widget with its first-person view, top-down map and Meshcat view, and the cell that
drives it in code), makes their outputs static and exports them as the static
HTML pages do (:mod:`ptzlab.course.notebook_html`: JupyterLab's look, widgets as their pictures, Meshcat scenes as
self-contained viewers), and has headless Chromium take the screenshot (WebGL in software, SwiftShader).
The blank page below the last cell is trimmed. The README's first picture is made by this command.

Chromium is ``$PTZLAB_CHROMIUM``, else ``chromium`` or ``chromium-browser`` on ``PATH`` (Debian:
``apt-get install -y chromium``); without it the command stops with a one-line error.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ptzlab.base.inputs import InputError

#: The notebook, and the headings of the first section kept and of the first one left out.
NOTEBOOK = "04_room_navigator.ipynb"
FIRST = "## 3. Drive the agent"
STOP = "## 4."
#: Browser window (CSS pixels): wide enough for the widget's three panels side by side.
WINDOW = (1100, 2600)
#: The rendering waits this long (virtual time, milliseconds) for Meshcat's scenes to draw.
VIRTUAL_TIME_MS = 8000


def chromium() -> str:
    """The headless browser to use; InputError naming how to install it when there is none."""
    path = (
        os.environ.get("PTZLAB_CHROMIUM")
        or shutil.which("chromium")
        or shutil.which("chromium-browser")
    )
    if not path:
        raise InputError(
            "--screenshot needs headless Chromium: install it (Debian: apt-get install -y chromium) "
            "or set PTZLAB_CHROMIUM to its path"
        )
    return path


def section_cells(nb, first: str = FIRST, stop: str = STOP) -> list:
    """The cells from the markdown cell starting with ``first`` up to (not including) the one starting with
    ``stop``; ValueError when either heading is missing."""
    starts = [
        i
        for i, c in enumerate(nb.cells)
        if c.cell_type == "markdown" and c.source.startswith(first)
    ]
    if not starts:
        raise ValueError(f"no markdown cell starts with {first!r}")
    ends = [
        i
        for i, c in enumerate(nb.cells)
        if i > starts[0] and c.cell_type == "markdown" and c.source.startswith(stop)
    ]
    if not ends:
        raise ValueError(f"no markdown cell after {first!r} starts with {stop!r}")
    return nb.cells[starts[0] : ends[0]]


def browser_screenshot(
    page: Path, png: Path, window=WINDOW, virtual_time_ms: int = VIRTUAL_TIME_MS
) -> None:
    """Headless Chromium's screenshot of the HTML file ``page`` (``window`` CSS pixels) written to ``png``."""
    with tempfile.TemporaryDirectory(prefix="ptzlab-chromium-") as profile:
        # --disable-gpu leaves WebGL to SwiftShader (software); newer Chromium only allows that fallback with
        # --enable-unsafe-swiftshader. --no-sandbox: Chromium's own sandbox refuses to start as root.
        cmd = [
            chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--no-first-run",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            f"--virtual-time-budget={virtual_time_ms}",
            f"--window-size={window[0]},{window[1]}",
            f"--screenshot={png}",
            page.resolve().as_uri(),
        ]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    if not png.is_file():
        raise InputError(
            f"chromium wrote no screenshot (exit {result.returncode}): "
            f"{' '.join(result.stderr.split()[-40:])}"
        )


def trim_bottom(image: np.ndarray, margin: int = 24) -> np.ndarray:
    """``image`` (H, W, 3) uint8 without the rows below the last one that differs from its bottom row's colour
    (the empty page), keeping ``margin`` of them."""
    background = image[-1:, :, :].astype(np.int16)
    differs = np.abs(image.astype(np.int16) - background).max(axis=(1, 2)) > 8
    rows = np.flatnonzero(differs)
    last = int(rows[-1]) + 1 + margin if rows.size else image.shape[0]
    return image[: min(last, image.shape[0])]


def screenshot(out, notebooks_dir=None, test_budget: bool = False, log=print) -> dict:
    """Execute the notebook, render the two sections and write their screenshot to ``out`` (PNG).

    Returns
    -------
    dict
        ``png`` (the path), ``width`` and ``height`` (pixels), ``cells`` (rendered), ``meshcat_scenes`` and
        ``widgets_as_pictures`` (from :func:`ptzlab.course.notebook_html.static_outputs`).
    """
    import nbformat
    from PIL import Image

    # lazy: notebook_html imports this module at its top (a cycle otherwise), and loads nbconvert's
    # machinery and ipywidgets
    from ptzlab.course.notebook_html import (
        execute_notebook,
        export_html,
        static_outputs,
    )
    from ptzlab.course.notebook_html import notebooks_dir as default_dir

    out = Path(out)
    path = Path(notebooks_dir or default_dir()) / NOTEBOOK
    if not path.is_file():
        raise InputError(f"--screenshot: {path} is missing")
    chromium()  # before minutes of work
    nb = execute_notebook(path, test_budget=test_budget)
    part = nbformat.v4.new_notebook(metadata=nb.metadata)
    try:
        part.cells = section_cells(nb)
    except ValueError as err:
        raise InputError(f"--screenshot: {path.name}: {err}") from None
    counts = static_outputs(part)
    with tempfile.TemporaryDirectory(prefix="ptzlab-screenshot-") as tmp:
        page, shot = Path(tmp) / "page.html", Path(tmp) / "shot.png"
        page.write_text(export_html(part, path.parent, "ptzlab: drive the agent"), encoding="utf-8")
        browser_screenshot(page, shot)
        image = trim_bottom(np.asarray(Image.open(shot).convert("RGB")))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_name(f".{out.name}.{os.getpid()}.part")
    Image.fromarray(image).save(tmp_out, format="PNG", optimize=True)
    os.replace(tmp_out, out)
    result = {
        "png": out,
        "width": image.shape[1],
        "height": image.shape[0],
        "cells": len(part.cells),
        "meshcat_scenes": counts["meshcat_scenes"],
        "widgets_as_pictures": counts["widgets_as_pictures"],
    }
    if log is not None:
        log(
            f"{path.name}, section 3 ({result['cells']} cells, {result['widgets_as_pictures']} widget as "
            f"picture, {result['meshcat_scenes']} Meshcat scenes) -> {out} ({result['width']} x {result['height']})"
        )
    return result
