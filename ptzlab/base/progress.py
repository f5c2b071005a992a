"""Progress bars that read well live and in static output: one plain-text line, updated in place.

Every long loop of the package shows its progress through :func:`progress_bar`: a text
:class:`tqdm.std.tqdm` bar (never a widget). Live, in a terminal or a notebook, the line is rewritten in
place with carriage returns; in a static rendering of an executed notebook (HTML, nbval, a notebook
viewer) the stored text shows the final line, e.g.
``building all_noise (128px): 100%|██████████| 400/400 [00:03<00:00, 120img/s]``, where a widget bar
would read ``0% 0/400``.

Inside a notebook kernel the bar writes to ``sys.stdout`` (stderr is shown as an error there); elsewhere
to ``sys.stderr``, so that a command's own output stays clean in a pipe. The bar is redrawn at most every
:data:`LIVE_INTERVAL` seconds on a live display and every :data:`LOG_INTERVAL` seconds in a log file, so
the stored text holds a handful of carriage-return-separated states, not thousands.
A function whose ``progress`` argument defaults to None shows its bar exactly where someone watches a cell
run, in a notebook kernel (:func:`wanted`), and stays quiet in scripts and tests unless asked.
:func:`final_text` is what a terminal shows of such text (each line after its last carriage return).
"""

from __future__ import annotations

import sys

from tqdm.std import tqdm

#: Width of every bar in characters (fixed: neither a notebook nor a log file reports its width).
WIDTH = 90
#: Seconds between redraws on a live display (a terminal or a notebook kernel).
LIVE_INTERVAL = 0.5
#: Seconds between redraws in a file or pipe, where every redraw stays in the file.
LOG_INTERVAL = 10.0


def in_kernel() -> bool:
    """True inside a Jupyter kernel (an IPython shell with a kernel); False in a script or a terminal."""
    ipython = sys.modules.get("IPython")
    if ipython is None:
        return False
    shell = ipython.get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


def wanted(progress) -> bool:
    """Whether to show a bar: ``progress`` itself when it is a bool, and for None whether this runs inside a
    notebook kernel (:func:`in_kernel`), where every call of more than a few seconds should show one."""
    return in_kernel() if progress is None else bool(progress)


def progress_bar(
    iterable=None,
    total=None,
    desc: str | None = None,
    unit: str = "it",
    disable: bool = False,
    leave: bool = True,
    file=None,
    **kwargs,
) -> tqdm:
    """A plain-text progress bar, live and static alike.

    Parameters
    ----------
    iterable : iterable or None
        What to loop over (``for x in progress_bar(items)``); None for a manual bar (``bar.update(n)``).
    total : int or None
        Number of expected steps; None takes ``len(iterable)`` when it has one.
    desc : str or None
        Text before the bar, e.g. ``'collect D_2k'``.
    unit : str
        Name of one step in the rate (``'img'`` gives ``120img/s``).
    disable : bool
        Print nothing at all (``progress=False`` of the callers).
    leave : bool
        Keep the final line when the bar closes (False erases it: for inner loops).
    file : text stream or None
        Where to write; None: ``sys.stdout`` in a notebook kernel, ``sys.stderr`` elsewhere (looked up at
        call time, so redirected streams are honoured).
    **kwargs
        Passed on to :class:`tqdm.std.tqdm` (e.g. ``initial``, ``postfix``).

    Returns
    -------
    tqdm.std.tqdm
        A text bar of :data:`WIDTH` characters; use it as an iterator or a context manager and call
        ``update``, ``set_postfix`` and ``close`` as with any tqdm bar.
    """
    if file is None:
        file = sys.stdout if in_kernel() else sys.stderr
    live = in_kernel() or _is_tty(file)
    kwargs.setdefault("mininterval", LIVE_INTERVAL if live else LOG_INTERVAL)
    kwargs.setdefault("ncols", WIDTH)
    kwargs.setdefault("dynamic_ncols", False)
    return tqdm(
        iterable,
        total=total,
        desc=desc,
        unit=unit,
        disable=disable,
        leave=leave,
        file=file,
        **kwargs,
    )


def final_text(text: str) -> str:
    """What a terminal shows of ``text``: each line as left by its carriage returns.

    Every ``'\\r'`` moves back to the start of the line and what follows overwrites what was there, so
    ``'a: 10%\\ra: 50%\\ra: 100%\\n'`` reads ``'a: 100%\\n'``. A line that ends up blank (a bar erased
    with ``leave=False``) is dropped.

    Parameters
    ----------
    text : str
        Stream output as written, carriage returns included.

    Returns
    -------
    str
        The same text without carriage returns; unchanged when it has none.
    """
    if "\r" not in text:
        return text
    lines = []
    pieces = text.split("\n")
    for k, piece in enumerate(pieces):
        shown = ""
        for segment in piece.split("\r"):
            shown = segment + shown[len(segment) :]
        if "\r" in piece and not shown.strip():
            if k == len(pieces) - 1:
                lines.append("")  # keep the newline before the erased line
            continue
        lines.append(shown.rstrip() if "\r" in piece else shown)
    return "\n".join(lines)


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
