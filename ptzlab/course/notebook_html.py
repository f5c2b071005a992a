"""A static, fully executed rendering of the notebooks: one HTML page per notebook, built by one command.

    python -m ptzlab notebooks --html OUTDIR [--instructor] [--test-budget] [--only 01 04] [--timeout SECONDS]

By default the pages are the **student version**: each notebook is first made into the student notebook
that ``python -m ptzlab exercises build`` writes (:func:`ptzlab.exercises.notebooks.student_notebook`:
every solution region replaced by ``raise NotImplementedError()``; the cells after an exercise then use
ptzlab's reference, as they do for a student). ``--instructor`` builds the notebooks as they are, solutions
included, into pages named so: ``OUTDIR/<name>-instructor.html`` and ``OUTDIR/index-instructor.html``, each
titled "... (instructor's version, with solutions)" and opening with a note saying so; the two versions can
share one folder.

Each notebook runs top to bottom on a fresh kernel of this Python (full budgets; ``--test-budget`` sets
``PTZLAB_TEST=1`` for a quick build), talking to it over local IPC sockets, and is exported to
``OUTDIR/<name>.html`` with its figures, its Meshcat scenes (self-contained ``text/html`` iframes, made by
the kernel while it runs) and its widgets as pictures; ``OUTDIR/index.html`` links the pages. Nothing in
``notebooks/`` is changed.

Before export, :func:`static_outputs` turns live-only outputs into static ones:

* a widget view (``application/vnd.jupyter.widget-view+json``) is dropped where the output also carries
  a picture (the snapshot of :class:`ptzlab.viz.static_widget.SnapshotBox`, or any image / HTML); a
  widget without one becomes a one-line note, and is counted;
* stream text is shown as a terminal leaves it (:func:`ptzlab.base.progress.final_text`): a progress bar
  reads as its final line, not as every redraw;
* the notebook's saved widget state is removed (no widget views remain to use it).

and :func:`static_markdown` makes the markdown work offline: its formulas are drawn at build time as
inline SVG (:mod:`ptzlab.course.tex_svg`, no MathJax), and its links to repository files (``../docs/results.md``)
point at copies published beside the pages (:class:`ptzlab.course.html_site.LinkedFiles`: markdown as HTML pages
with GitHub's anchors). The pages load nothing from the network: the export template leaves out the
require.js, MathJax and Mermaid scripts nbconvert would fetch from a CDN. Each page is titled with its
notebook's first heading, its number written one way for every lesson (``01 · Noise: ...``,
:func:`uniform_heading`).
"""

from __future__ import annotations

import argparse
import html
import os
import re
import sys
import tempfile
import time
from pathlib import Path

from ptzlab.base.data_paths import notebooks_dir as shipped_notebooks
from ptzlab.base.inputs import InputError, seconds_budget
from ptzlab.base.output_files import check_output_dir, write_atomic
from ptzlab.base.progress import final_text
from ptzlab.base.runtime import TEST_FLAG
from ptzlab.course.html_site import LinkedFiles, first_heading
from ptzlab.course.notebook_screenshot import screenshot
from ptzlab.course.tex_svg import render_math
from ptzlab.viz.static_widget import SNAPSHOT_CLASS, WIDGET_VIEW_MIME

#: Output types that stand in for a widget view in a static rendering.
FALLBACK_MIMES = ("text/html", "image/png", "image/jpeg", "image/svg+xml")
#: What a widget without a picture becomes.
NO_FALLBACK_NOTE = "<p><em>(an interactive widget: run the notebook to use it)</em></p>"
#: The matplotlib backend of the executing kernel (figures as PNG outputs, whatever MPLBACKEND says).
INLINE_BACKEND = "module://matplotlib_inline.backend_inline"
#: The separator between a lesson's number and its name in every page title and first heading.
TITLE_SEPARATOR = " · "
#: A lesson number and the separator a notebook's heading writes after it (a middle dot, a dash, a colon).
_NUMBERED = re.compile(r"^(\d{2})\s*(?:[·•—–:|]|-{1,2})\s*")
#: What an instructor's build adds to each page's title (and the notebook's first cell says).
INSTRUCTOR_TITLE = " (instructor's version, with solutions)"
INSTRUCTOR_NOTE = (
    "**Instructor's version, with solutions.** The exercise cells below show their solutions; "
    "the student version (`python -m ptzlab notebooks --html OUTDIR`, without `--instructor`) "
    "replaces each by `raise NotImplementedError()`."
)
#: Seconds one cell may run before the build stops with an error.
DEFAULT_TIMEOUT = 1800.0
#: The export template: JupyterLab's, less the scripts it would load from a CDN (require.js, MathJax and
#: Mermaid; no output here needs them, the formulas are drawn at build time).
OFFLINE_TEMPLATE = (
    "{%- extends 'index.html.j2' -%}"
    "{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}"
    "{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}"
    "{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}"
)


def notebooks_dir() -> Path:
    """The notebooks: the checkout's ``notebooks/`` (an installed package's shipped copies otherwise; see
    :func:`ptzlab.base.data_paths.notebooks_dir`)."""
    return shipped_notebooks()


def notebook_paths(folder=None, only=None) -> list[Path]:
    """The notebooks to build, sorted by name.

    Parameters
    ----------
    folder : path or None
        Where the notebooks are (default :func:`notebooks_dir`).
    only : sequence of str or None
        Name prefixes, e.g. ``['01', '04']`` or ``['04_room_navigator']``; None takes every notebook.

    Raises
    ------
    InputError
        The folder holds no notebooks, or a prefix matches none.
    """
    folder = Path(notebooks_dir() if folder is None else folder)
    found = sorted(folder.glob("*.ipynb"))
    if not found:
        raise InputError(f"no notebooks (*.ipynb) in {str(folder)!r}")
    if not only:
        return found
    chosen = []
    for prefix in only:
        match = [p for p in found if p.stem.startswith(str(prefix))]
        if not match:
            raise InputError(
                f"--only {prefix!r} matches no notebook; choose from {[p.stem for p in found]}"
            )
        chosen += [p for p in match if p not in chosen]
    return sorted(chosen)


def static_outputs(nb) -> dict:
    """Make an executed notebook's outputs static, in place (see the module docstring).

    Parameters
    ----------
    nb : nbformat.NotebookNode
        An executed notebook (version 4).

    Returns
    -------
    dict
        ``widgets_as_pictures`` (widget views replaced by their picture), ``widgets_without_picture``
        (replaced by :data:`NO_FALLBACK_NOTE`), ``meshcat_scenes`` (HTML outputs holding a Meshcat viewer),
        ``figures`` (PNG / JPEG / SVG outputs).
    """
    counts = {
        "widgets_as_pictures": 0,
        "widgets_without_picture": 0,
        "meshcat_scenes": 0,
        "figures": 0,
    }
    for cell in nb.cells:
        if cell.get("cell_type") != "code":
            continue
        outputs = []
        for output in cell.get("outputs", []):
            if output.get("output_type") == "stream":
                if (
                    outputs
                    and outputs[-1].get("output_type") == "stream"
                    and outputs[-1].get("name") == output.get("name")
                ):
                    outputs[-1]["text"] += output["text"]
                else:
                    outputs.append(output)
                continue
            data = output.get("data")
            if data is not None and WIDGET_VIEW_MIME in data:
                del data[WIDGET_VIEW_MIME]
                if any(mime in data for mime in FALLBACK_MIMES):
                    counts["widgets_as_pictures"] += 1
                else:
                    data["text/html"] = NO_FALLBACK_NOTE
                    counts["widgets_without_picture"] += 1
            if data is not None:
                if "MeshCat" in str(data.get("text/html", "")) and SNAPSHOT_CLASS not in str(
                    data["text/html"]
                ):
                    counts["meshcat_scenes"] += 1
                counts["figures"] += any(mime in data for mime in FALLBACK_MIMES[1:])
            outputs.append(output)
        for output in outputs:
            if output.get("output_type") == "stream":
                output["text"] = final_text(output["text"])
        cell["outputs"] = [
            o for o in outputs if o.get("output_type") != "stream" or o["text"].strip()
        ]
    nb.metadata.pop("widgets", None)
    return counts


def kernel_env(test_budget: bool) -> dict:
    """The executing kernel's environment: this one, the test flag set or cleared, inline figures."""
    env = dict(os.environ)
    env["MPLBACKEND"] = INLINE_BACKEND
    if test_budget:
        env[TEST_FLAG] = "1"
    else:
        env.pop(TEST_FLAG, None)
    return env


def kernel_transport() -> str:
    """``'ipc'`` (Unix sockets beside the connection file: local only, and the kernel prints no warning about
    unencrypted TCP) where the OS has them, else ``'tcp'``."""
    return "ipc" if os.name == "posix" else "tcp"


def execute_notebook(
    path, test_budget: bool = False, timeout: float = DEFAULT_TIMEOUT, student: bool = False
):
    """Run a notebook top to bottom on a fresh kernel of this Python; returns the executed notebook.

    With ``student=True`` the notebook is first made into its student version
    (:func:`ptzlab.exercises.notebooks.student_notebook`, solutions removed). The kernel starts in the
    notebook's folder, is reached over :func:`kernel_transport`, and exits normally at the end (its atexit
    handlers run: a Meshcat server a widget or scene started stops there). A failing cell raises
    ``nbclient.exceptions.CellExecutionError`` naming the cell.
    """
    # nbformat / nbclient / jupyter_client: heavy optional imports, needed by this build only
    import nbformat
    from jupyter_client.kernelspec import KernelSpec, KernelSpecManager
    from jupyter_client.manager import KernelManager
    from nbclient import NotebookClient

    class ThisPython(KernelSpecManager):
        """Every kernel name gives an IPython kernel of the interpreter running the build."""

        def get_kernel_spec(self, kernel_name):
            return KernelSpec(
                argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                display_name="Python 3 (ptzlab)",
                language="python",
                resource_dir="",
            )

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    if student:
        # lazy: ptzlab.exercises loads its whole registry of exercises (pymunk among it); only --student
        # notebooks need it
        from ptzlab.exercises.notebooks import student_notebook

        nb = student_notebook(nb, path.name)
    transport = kernel_transport()
    with tempfile.TemporaryDirectory(prefix="ptzlab-kernel-") as sockets:
        # IPC sockets are files: an absolute path, or the kernel (started in the notebook's folder) and this
        # client would look for them in different folders
        where = {"ip": os.path.join(sockets, "kernel")} if transport == "ipc" else {}
        km = KernelManager(
            kernel_name="python3", kernel_spec_manager=ThisPython(), transport=transport, **where
        )
        client = NotebookClient(
            nb,
            km=km,
            timeout=int(timeout),
            startup_timeout=120,
            store_widget_state=False,
            resources={"metadata": {"path": str(path.parent)}},
        )
        try:
            client.execute(env=kernel_env(test_budget))
        finally:
            if km.has_kernel:
                km.shutdown_kernel(now=False)
    return nb


def static_markdown(nb, source_dir, page_dir, linked: LinkedFiles) -> dict:
    """Make a notebook's markdown cells work offline, in place: formulas drawn, repository links published.

    Parameters
    ----------
    nb : nbformat.NotebookNode
    source_dir : path
        The notebook's folder (relative links start there).
    page_dir : path
        The folder of the page that will show it.
    linked : LinkedFiles
        Publishes the files the links name (shared by every page of one build).

    Returns
    -------
    dict
        ``formulas`` (drawn), ``raw_formulas`` (mathtext could not draw them: shown as italic TeX).
    """
    counts = {"formulas": 0, "raw_formulas": 0}
    for cell in nb.cells:
        if cell.get("cell_type") == "markdown":
            cell["source"], drawn = render_math(
                linked.rewrite(cell["source"], source_dir, page_dir)
            )
            counts["formulas"] += drawn["formulas"]
            counts["raw_formulas"] += drawn["raw"]
    return counts


def uniform_heading(text: str) -> str:
    """A lesson heading with its number followed by :data:`TITLE_SEPARATOR`: ``'04 — The room navigator'``
    -> ``'04 · The room navigator'``; a heading without a leading two-digit number is returned as it is."""
    return _NUMBERED.sub(lambda m: m.group(1) + TITLE_SEPARATOR, text, count=1)


def notebook_title(nb, default: str) -> str:
    """The text of a notebook's first markdown heading (:func:`uniform_heading`), else ``default``."""
    for cell in nb.cells:
        if cell.get("cell_type") == "markdown" and re.search(r"^#", cell["source"], re.M):
            return uniform_heading(first_heading(cell["source"], default))
    return default


def uniform_first_heading(nb) -> None:
    """Write the notebook's first markdown heading as :func:`uniform_heading` does, in place."""
    for cell in nb.cells:
        if cell.get("cell_type") == "markdown":
            match = re.search(r"^(#{1,6}\s+)(.+)$", cell["source"], re.MULTILINE)
            if match:
                start, end = match.span(2)
                cell["source"] = (
                    cell["source"][:start] + uniform_heading(match.group(2)) + cell["source"][end:]
                )
                return


def new_markdown_cell(source: str):
    """An nbformat markdown cell (nbformat: a heavy optional import, needed by this build only)."""
    import nbformat

    return nbformat.v4.new_markdown_cell(source)


def export_html(nb, folder, title: str | None = None) -> str:
    """The HTML page of an executed, static notebook (JupyterLab's look; images of ``folder`` embedded;
    no script loaded from the network), titled ``title`` (default: its first heading)."""
    import jinja2
    from nbconvert import HTMLExporter  # heavy optional import, needed by this build only

    exporter = HTMLExporter(
        template_name="lab",
        embed_images=True,
        template_file="ptzlab_offline.html.j2",
        extra_loaders=[jinja2.DictLoader({"ptzlab_offline.html.j2": OFFLINE_TEMPLATE})],
    )
    title = notebook_title(nb, "notebook") if title is None else title
    body, _ = exporter.from_notebook_node(
        nb, resources={"metadata": {"path": str(folder), "name": title}}
    )
    return body


def page_name(stem: str, instructor: bool) -> str:
    """The file name of a notebook's page: ``<stem>.html``, or ``<stem>-instructor.html`` for the instructor's."""
    return f"{stem}-instructor.html" if instructor else f"{stem}.html"


def build_html(
    out_dir,
    notebooks=None,
    test_budget: bool = False,
    timeout: float = DEFAULT_TIMEOUT,
    log=print,
    instructor: bool = False,
) -> list[dict]:
    """Execute notebooks and write each as a static HTML page, plus an index page.

    Parameters
    ----------
    out_dir : path
        Folder for the pages (created if missing, with its parents).
    notebooks : sequence of paths or None
        Default: every notebook of :func:`notebooks_dir`.
    test_budget : bool
        Run with ``PTZLAB_TEST=1`` (small budgets: seconds per notebook); default the full budgets.
    timeout : float
        Seconds one cell may run.
    log : callable or None
        Called with one line per finished notebook (None: silent).
    instructor : bool
        False (default): the student version, solutions removed, pages ``<name>.html`` and ``index.html``.
        True: the notebooks as they are, solutions shown, pages ``<name>-instructor.html`` and
        ``index-instructor.html``, titled with :data:`INSTRUCTOR_TITLE` and opening with :data:`INSTRUCTOR_NOTE`.

    Returns
    -------
    list of dict
        Per notebook: ``name``, ``title``, ``html`` (the page's path), ``version`` (``'student'`` or
        ``'instructor'``), ``seconds`` (execution and export),
        and the counts of :func:`static_outputs` and :func:`static_markdown`. The repository files the
        pages link to are published under ``out_dir`` too (e.g. ``docs/results.html``).
    """
    out = check_output_dir(out_dir, "--html", make_dirs=True)
    paths = notebook_paths() if notebooks is None else [Path(p) for p in notebooks]
    linked = LinkedFiles(out)
    results = []
    for path in paths:
        started = time.perf_counter()
        nb = execute_notebook(
            path, test_budget=test_budget, timeout=timeout, student=not instructor
        )
        if instructor:
            nb.cells.insert(0, new_markdown_cell(INSTRUCTOR_NOTE))
        uniform_first_heading(nb)
        counts = static_outputs(nb) | static_markdown(nb, path.parent, out, linked)
        page = out / page_name(path.stem, instructor)
        title = notebook_title(nb, path.stem) + (INSTRUCTOR_TITLE if instructor else "")
        write_atomic(
            page, export_html(nb, path.parent, title)
        )  # whole pages only (the output layer)
        result = {
            "name": path.stem,
            "title": title,
            "html": page,
            "seconds": time.perf_counter() - started,
            "version": "instructor" if instructor else "student",
            **counts,
        }
        results.append(result)
        if log is not None:
            log(
                f"{path.stem}: {result['seconds']:.0f} s, {counts['figures']} figures, "
                f"{counts['widgets_as_pictures']} widgets as pictures, {counts['meshcat_scenes']} Meshcat scenes, "
                f"{counts['formulas']} formulas -> {page}"
            )
    index = out / ("index-instructor.html" if instructor else "index.html")
    write_atomic(index, index_html(results, test_budget, instructor))
    return results


def index_html(results, test_budget: bool, instructor: bool = False) -> str:
    """A small page linking the built notebooks (titled as the instructor's version when ``instructor``)."""
    budget = "test budgets (PTZLAB_TEST=1)" if test_budget else "full budgets"
    items = "".join(
        f'<li><a href="{html.escape(r["html"].name)}">{html.escape(r.get("title", r["name"]))}</a></li>'
        for r in results
    )
    title = "ptzlab notebooks" + (INSTRUCTOR_TITLE if instructor else "")
    version = (
        "the instructor's version: the exercises' solutions are shown"
        if instructor
        else "the student version: the exercises' solutions are removed"
    )
    return (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head>"
        f"<body style='font-family: sans-serif; max-width: 900px; margin: 2em auto'>"
        f"<h1>{html.escape(title)}</h1><p>Executed top to bottom with {budget}; {version}.</p>"
        f"<ul>{items}</ul></body></html>"
    )


def cli(argv: list[str]) -> int:
    """``python -m ptzlab notebooks --html OUTDIR [--instructor] [--test-budget] [--only …] [--timeout S]``, or
    ``--screenshot PNG [--test-budget]``."""
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab notebooks",
        description="Execute the notebooks and write a static HTML rendering "
        "(figures, Meshcat scenes, widgets as pictures).",
    )
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--html", metavar="OUTDIR", help="folder for the HTML pages")
    target.add_argument(
        "--screenshot",
        metavar="PNG",
        help="a headless-Chromium picture of notebook 04's "
        "drive widget and Meshcat scene (ptzlab.course.notebook_screenshot); the README's picture",
    )
    parser.add_argument(
        "--instructor",
        action="store_true",
        help="the instructor's version, solutions shown (pages NAME-instructor.html); "
        "default: the student version, solutions removed",
    )
    parser.add_argument(
        "--test-budget",
        action="store_true",
        help="run with PTZLAB_TEST=1: small budgets, a quick build (default: full budgets)",
    )
    parser.add_argument(
        "--only", nargs="+", metavar="PREFIX", help="notebooks whose names start so, e.g. 01 04"
    )
    parser.add_argument(
        "--notebooks",
        default=None,
        metavar="DIR",
        help="folder of the notebooks (default notebooks/)",
    )
    parser.add_argument(
        "--timeout",
        type=seconds_budget,
        default=DEFAULT_TIMEOUT,
        help=f"seconds one cell may run (default {DEFAULT_TIMEOUT:.0f})",
    )
    args = parser.parse_args(argv)
    if args.screenshot is not None:
        if args.only:
            raise InputError("--only is for --html; --screenshot always shoots notebook 04")
        screenshot(args.screenshot, args.notebooks, test_budget=args.test_budget)
        return 0
    paths = notebook_paths(args.notebooks, args.only)
    started = time.perf_counter()
    results = build_html(
        args.html,
        paths,
        test_budget=args.test_budget,
        timeout=args.timeout,
        instructor=args.instructor,
    )
    index = "index-instructor.html" if args.instructor else "index.html"
    version = "instructor's version, with solutions" if args.instructor else "student version"
    print(
        f"{len(results)} notebooks ({version}) in {time.perf_counter() - started:.0f} s -> {Path(args.html) / index}"
    )
    return 0
