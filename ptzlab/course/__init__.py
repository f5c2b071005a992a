"""Running the course: static HTML of the notebooks (notebook_html, html_site, tex_svg), their
screenshots (notebook_screenshot) and JupyterLab (lab).

Every public name of the submodules is importable from here (``from ptzlab.course import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "LINK": "html_site",
    "PAGE_CSS": "html_site",
    "github_anchor": "html_site",
    "markdown_page": "html_site",
    "first_heading": "html_site",
    "LinkedFiles": "html_site",
    "WORKING_COPY": "lab",
    "notebooks_dir": "lab",
    "working_copy": "lab",
    "lab_command": "lab",
    "FALLBACK_MIMES": "notebook_html",
    "NO_FALLBACK_NOTE": "notebook_html",
    "INLINE_BACKEND": "notebook_html",
    "TITLE_SEPARATOR": "notebook_html",
    "INSTRUCTOR_TITLE": "notebook_html",
    "INSTRUCTOR_NOTE": "notebook_html",
    "DEFAULT_TIMEOUT": "notebook_html",
    "OFFLINE_TEMPLATE": "notebook_html",
    "notebook_paths": "notebook_html",
    "static_outputs": "notebook_html",
    "kernel_env": "notebook_html",
    "kernel_transport": "notebook_html",
    "execute_notebook": "notebook_html",
    "static_markdown": "notebook_html",
    "uniform_heading": "notebook_html",
    "notebook_title": "notebook_html",
    "uniform_first_heading": "notebook_html",
    "new_markdown_cell": "notebook_html",
    "export_html": "notebook_html",
    "page_name": "notebook_html",
    "build_html": "notebook_html",
    "index_html": "notebook_html",
    "NOTEBOOK": "notebook_screenshot",
    "FIRST": "notebook_screenshot",
    "STOP": "notebook_screenshot",
    "WINDOW": "notebook_screenshot",
    "VIRTUAL_TIME_MS": "notebook_screenshot",
    "chromium": "notebook_screenshot",
    "section_cells": "notebook_screenshot",
    "browser_screenshot": "notebook_screenshot",
    "trim_bottom": "notebook_screenshot",
    "screenshot": "notebook_screenshot",
    "DRAW_PT": "tex_svg",
    "DRAW_DPI": "tex_svg",
    "SCALE": "tex_svg",
    "DISPLAY_SCALE": "tex_svg",
    "FUNCTION_NAMES": "tex_svg",
    "MACROS": "tex_svg",
    "Formula": "tex_svg",
    "to_mathtext": "tex_svg",
    "formula_html": "tex_svg",
    "render_math": "tex_svg",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.course.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.course' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
