"""A static, fully executed rendering of the notebooks: one HTML page per notebook, built by one command.

    python -m ptzlab notebooks --html OUTDIR [--test-budget] [--only 01 04] [--timeout SECONDS]

Each notebook runs top to bottom on a fresh kernel of this Python (full budgets; ``--test-budget`` sets
``PTZLAB_TEST=1`` for a quick build) and is exported to ``OUTDIR/<name>.html`` with its figures, its
Meshcat scenes (self-contained ``text/html`` iframes, made by the kernel while it runs) and its widgets as
pictures; ``OUTDIR/index.html`` links the pages. Nothing in ``notebooks/`` is changed.

Before export, :func:`static_outputs` turns live-only outputs into static ones:

* a widget view (``application/vnd.jupyter.widget-view+json``) is dropped where the output also carries
  a picture (the snapshot of :class:`ptzlab.viz.static_widget.SnapshotBox`, or any image / HTML); a
  widget without one becomes a one-line note, and is counted;
* stream text is shown as a terminal leaves it (:func:`ptzlab.progress.final_text`): a progress bar
  reads as its final line, not as every redraw;
* the notebook's saved widget state is removed (no widget views remain to use it).

and :func:`static_markdown` makes the markdown work offline: its formulas are drawn at build time as
inline SVG (:mod:`ptzlab.tex_svg`, no MathJax), and its links to repository files (``../docs/results.md``)
point at copies published beside the pages (:class:`ptzlab.html_site.LinkedFiles`: markdown as HTML pages
with GitHub's anchors). The pages load nothing from the network: the export template leaves out the
require.js, MathJax and Mermaid scripts nbconvert would fetch from a CDN. Each page is titled with its
notebook's first heading.
"""
from __future__ import annotations

import argparse
import html
import os
import re
import sys
import time
from pathlib import Path

from ptzlab.html_site import LinkedFiles, first_heading
from ptzlab.progress import final_text
from ptzlab.tex_svg import render_math
from ptzlab.inputs import InputError, seconds_budget
from ptzlab.output_files import check_output_dir, write_atomic
from ptzlab.runtime import repo_root, TEST_FLAG
from ptzlab.viz.static_widget import SNAPSHOT_CLASS, WIDGET_VIEW_MIME

#: Output types that stand in for a widget view in a static rendering.
FALLBACK_MIMES = ("text/html", "image/png", "image/jpeg", "image/svg+xml")
#: What a widget without a picture becomes.
NO_FALLBACK_NOTE = "<p><em>(an interactive widget: run the notebook to use it)</em></p>"
#: The matplotlib backend of the executing kernel (figures as PNG outputs, whatever MPLBACKEND says).
INLINE_BACKEND = "module://matplotlib_inline.backend_inline"
#: Seconds one cell may run before the build stops with an error.
DEFAULT_TIMEOUT = 1800.0
#: The export template: JupyterLab's, less the scripts it would load from a CDN (require.js, MathJax and
#: Mermaid; no output here needs them, the formulas are drawn at build time).
OFFLINE_TEMPLATE = ("{%- extends 'index.html.j2' -%}"
                    "{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}"
                    "{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}"
                    "{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}")


def notebooks_dir() -> Path:
    """``notebooks/`` of the checkout."""
    return repo_root() / "notebooks"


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
            raise InputError(f"--only {prefix!r} matches no notebook; choose from {[p.stem for p in found]}")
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
    counts = {"widgets_as_pictures": 0, "widgets_without_picture": 0, "meshcat_scenes": 0, "figures": 0}
    for cell in nb.cells:
        if cell.get("cell_type") != "code":
            continue
        outputs = []
        for output in cell.get("outputs", []):
            if output.get("output_type") == "stream":
                if outputs and outputs[-1].get("output_type") == "stream" and outputs[-1].get("name") == output.get("name"):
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
                if "MeshCat" in str(data.get("text/html", "")) and SNAPSHOT_CLASS not in str(data["text/html"]):
                    counts["meshcat_scenes"] += 1
                counts["figures"] += any(mime in data for mime in FALLBACK_MIMES[1:])
            outputs.append(output)
        for output in outputs:
            if output.get("output_type") == "stream":
                output["text"] = final_text(output["text"])
        cell["outputs"] = [o for o in outputs if o.get("output_type") != "stream" or o["text"].strip()]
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


def execute_notebook(path, test_budget: bool = False, timeout: float = DEFAULT_TIMEOUT):
    """Run a notebook top to bottom on a fresh kernel of this Python; returns the executed notebook.

    The kernel starts in the notebook's folder and exits normally at the end (its atexit handlers run:
    a Meshcat server a widget or scene started stops there). A failing cell raises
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
            return KernelSpec(argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                              display_name="Python 3 (ptzlab)", language="python", resource_dir="")

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    km = KernelManager(kernel_name="python3", kernel_spec_manager=ThisPython())
    client = NotebookClient(nb, km=km, timeout=int(timeout), startup_timeout=120, store_widget_state=False,
                            resources={"metadata": {"path": str(path.parent)}})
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
            cell["source"], drawn = render_math(linked.rewrite(cell["source"], source_dir, page_dir))
            counts["formulas"] += drawn["formulas"]
            counts["raw_formulas"] += drawn["raw"]
    return counts


def notebook_title(nb, default: str) -> str:
    """The text of a notebook's first markdown heading, else ``default``."""
    for cell in nb.cells:
        if cell.get("cell_type") == "markdown" and re.search(r"^#", cell["source"], re.M):
            return first_heading(cell["source"], default)
    return default


def export_html(nb, folder, title: str | None = None) -> str:
    """The HTML page of an executed, static notebook (JupyterLab's look; images of ``folder`` embedded;
    no script loaded from the network), titled ``title`` (default: its first heading)."""
    import jinja2
    from nbconvert import HTMLExporter  # heavy optional import, needed by this build only

    exporter = HTMLExporter(template_name="lab", embed_images=True, template_file="ptzlab_offline.html.j2",
                            extra_loaders=[jinja2.DictLoader({"ptzlab_offline.html.j2": OFFLINE_TEMPLATE})])
    title = notebook_title(nb, "notebook") if title is None else title
    body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"path": str(folder), "name": title}})
    return body


def build_html(out_dir, notebooks=None, test_budget: bool = False, timeout: float = DEFAULT_TIMEOUT,
               log=print) -> list[dict]:
    """Execute notebooks and write each as a static HTML page, plus an ``index.html``.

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

    Returns
    -------
    list of dict
        Per notebook: ``name``, ``title``, ``html`` (the page's path), ``seconds`` (execution and export),
        and the counts of :func:`static_outputs` and :func:`static_markdown`. The repository files the
        pages link to are published under ``out_dir`` too (e.g. ``docs/results.html``).
    """
    out = check_output_dir(out_dir, "--html", make_dirs=True)
    paths = notebook_paths() if notebooks is None else [Path(p) for p in notebooks]
    linked = LinkedFiles(out)
    results = []
    for path in paths:
        started = time.perf_counter()
        nb = execute_notebook(path, test_budget=test_budget, timeout=timeout)
        counts = static_outputs(nb) | static_markdown(nb, path.parent, out, linked)
        page = out / f"{path.stem}.html"
        title = notebook_title(nb, path.stem)
        write_atomic(page, export_html(nb, path.parent, title))  # whole pages only (the output layer)
        result = {"name": path.stem, "title": title, "html": page, "seconds": time.perf_counter() - started,
                  **counts}
        results.append(result)
        if log is not None:
            log(f"{path.stem}: {result['seconds']:.0f} s, {counts['figures']} figures, "
                f"{counts['widgets_as_pictures']} widgets as pictures, {counts['meshcat_scenes']} Meshcat scenes, "
                f"{counts['formulas']} formulas -> {page}")
    write_atomic(out / "index.html", index_html(results, test_budget))
    return results


def index_html(results, test_budget: bool) -> str:
    """A small page linking the built notebooks."""
    budget = "test budgets (PTZLAB_TEST=1)" if test_budget else "full budgets"
    items = "".join(f'<li><a href="{html.escape(r["html"].name)}">{html.escape(r.get("title", r["name"]))}</a></li>'
                    for r in results)
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>ptzlab notebooks</title></head>"
            f"<body style='font-family: sans-serif; max-width: 900px; margin: 2em auto'>"
            f"<h1>ptzlab notebooks</h1><p>Executed top to bottom with {budget}.</p><ul>{items}</ul></body></html>")


def cli(argv: list[str]) -> int:
    """``python -m ptzlab notebooks --html OUTDIR [--test-budget] [--only …] [--timeout S]``."""
    parser = argparse.ArgumentParser(prog="python -m ptzlab notebooks",
                                     description="Execute the notebooks and write a static HTML rendering "
                                                 "(figures, Meshcat scenes, widgets as pictures).")
    parser.add_argument("--html", required=True, metavar="OUTDIR", help="folder for the HTML pages")
    parser.add_argument("--test-budget", action="store_true",
                        help="run with PTZLAB_TEST=1: small budgets, a quick build (default: full budgets)")
    parser.add_argument("--only", nargs="+", metavar="PREFIX", help="notebooks whose names start so, e.g. 01 04")
    parser.add_argument("--notebooks", default=None, metavar="DIR", help="folder of the notebooks (default notebooks/)")
    parser.add_argument("--timeout", type=seconds_budget, default=DEFAULT_TIMEOUT,
                        help=f"seconds one cell may run (default {DEFAULT_TIMEOUT:.0f})")
    args = parser.parse_args(argv)
    paths = notebook_paths(args.notebooks, args.only)
    started = time.perf_counter()
    results = build_html(args.html, paths, test_budget=args.test_budget, timeout=args.timeout)
    print(f"{len(results)} notebooks in {time.perf_counter() - started:.0f} s -> {Path(args.html) / 'index.html'}")
    return 0
