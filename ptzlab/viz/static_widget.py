"""Widgets that also read as pictures: a static HTML snapshot carried with every widget display.

A live notebook shows an ipywidgets widget through its widget view; everywhere else (an HTML export,
nbval, a notebook viewer) that view is an empty placeholder. :class:`SnapshotBox` is an ``ipywidgets.VBox``
whose display bundle also holds ``text/html``: :func:`widget_html` of its current state (images as
``<img>`` at their true size, HTML panes such as a Meshcat scene as they are, labels, buttons and the
controls' values as text). JupyterLab, Notebook 7 and VS Code prefer the widget view while a kernel is
live; a static rendering shows the snapshot (``python -m ptzlab notebooks --html`` drops the widget view
where a snapshot exists).

Layout helpers keep widgets inside a notebook column (about 900 px): :func:`fit_image` sets an
``ipywidgets.Image`` to the pixel size of its PNG, shrinking with the column and never stretched, and
:func:`wrap_row` is an ``HBox`` whose children wrap onto the next line instead of overflowing.
"""

from __future__ import annotations

import base64
import html
import struct

import ipywidgets as widgets

#: The CSS class of every snapshot's outer ``<div>`` (how a static rendering finds them).
SNAPSHOT_CLASS = "ptzlab-widget-snapshot"
#: MIME type of the live widget view in a display bundle.
WIDGET_VIEW_MIME = "application/vnd.jupyter.widget-view+json"

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` in pixels of PNG bytes, read from the IHDR header.

    Raises
    ------
    ValueError
        ``data`` is not a PNG image.

    Lesson 1 §7.
    """
    data = bytes(data)
    if len(data) < 24 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise ValueError("not PNG data: expected the PNG signature followed by an IHDR chunk")
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def _image_style(width: int, height: int) -> dict:
    if int(width) < 1 or int(height) < 1:
        raise ValueError(f"an image needs a positive width and height, got {width} x {height}")
    return {
        "width": f"{int(width)}px",
        "max_width": "100%",
        "height": "auto",
        "object_fit": "contain",
        "align_self": "flex-start",
        "flex": "0 1 auto",
    }


def image_layout(width: int, height: int) -> widgets.Layout:
    """The layout of an image shown at ``width`` x ``height`` pixels, shrunk (aspect kept) in a narrow column.

    ``align_self='flex-start'`` keeps a flex row from stretching the image to the row's height, and
    ``height='auto'`` with ``max_width='100%'`` keeps its aspect when the column is narrower than the image.

    Lesson 1 §7.
    """
    return widgets.Layout(**_image_style(width, height))


def fit_image(image: widgets.Image, png: bytes) -> None:
    """Show ``png`` in ``image`` at its own pixel size (its width and height, and its layout's width).

    Lesson 1 §7.
    """
    width, height = png_size(png)
    image.value = png
    image.width, image.height = str(width), str(height)
    for name, value in _image_style(width, height).items():
        setattr(image.layout, name, value)


def wrap_row(children, gap: str = "8px") -> widgets.HBox:
    """An ``HBox`` that wraps its children onto new lines when the column is too narrow.

    Lesson 1 §7.
    """
    return widgets.HBox(
        list(children),
        layout=widgets.Layout(
            flex_flow="row wrap", max_width="100%", align_items="flex-start", grid_gap=gap
        ),
    )


class SnapshotBox(widgets.VBox):
    """An ``ipywidgets.VBox`` whose display also carries a ``text/html`` snapshot of its current view.

    Use it exactly as a ``VBox``; the snapshot is taken each time the box is displayed (the last line of
    a cell, ``display(box)``), so a static rendering shows the widget as it was drawn then.

    Lesson 1 §7.
    """

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        if bundle is None:
            return None
        bundle = dict(bundle)
        bundle["text/html"] = snapshot_html(self)
        return bundle


def snapshot_html(widget) -> str:
    """:func:`widget_html` of ``widget`` inside a ``<div class="ptzlab-widget-snapshot">`` (max width 100%).

    Lesson 1 §7.
    """
    return (
        f'<div class="{SNAPSHOT_CLASS}" style="max-width: 100%; overflow-x: auto">'
        f"{widget_html(widget)}</div>"
    )


def widget_html(widget) -> str:
    """A static HTML picture of a widget tree as it is now.

    Parameters
    ----------
    widget : ipywidgets.Widget
        Boxes become flex ``<div>`` rows / columns (wrapping like the widget), ``Image`` an ``<img>`` with
        its PNG (or other format) inline at its size, ``HTML`` its markup as is (at its layout's width, e.g.
        ``'100%'`` for a line of its own), ``Label`` its text,
        ``Button`` a disabled button, and every other control with a ``value`` one line
        ``description: value``. Hidden widgets (``layout.display = 'none'``) are left out.

    Returns
    -------
    str
        HTML without scripts of its own (an HTML pane's markup, e.g. a Meshcat iframe, is kept as it is).

    Lesson 1.
    """
    layout = getattr(widget, "layout", None)
    if layout is not None and getattr(layout, "display", None) == "none":
        return ""
    if isinstance(widget, widgets.Box):
        row = isinstance(widget, widgets.HBox)
        wrap = "wrap" if row else "nowrap"
        inner = "".join(widget_html(child) for child in widget.children)
        direction = "row" if row else "column"
        return (
            f'<div style="display: flex; flex-direction: {direction}; flex-wrap: {wrap}; gap: 6px; '
            f'align-items: flex-start; max-width: 100%">{inner}</div>'
        )
    if isinstance(widget, widgets.Image):
        return _image_html(widget)
    if isinstance(widget, (widgets.HTML, widgets.HTMLMath)):
        width = getattr(layout, "width", None)
        style = f"width: {html.escape(width, quote=True)}; " if width else ""
        return f'<div style="{style}max-width: 100%">{widget.value}</div>'
    if isinstance(widget, widgets.Label):
        return f"<div>{html.escape(str(widget.value))}</div>"
    if isinstance(widget, widgets.Button):
        return f'<button disabled style="min-width: 80px; margin: 2px">{html.escape(widget.description)}</button>'
    if hasattr(widget, "value"):
        shown = getattr(widget, "label", None) if hasattr(widget, "options") else None
        value = widget.value if shown is None else shown
        if isinstance(value, float):
            value = f"{value:.3g}"
        name = html.escape(str(getattr(widget, "description", "") or ""))
        return (
            f'<div style="font-size: 90%"><span style="display: inline-block; min-width: 90px">{name}</span> '
            f"<code>{html.escape(str(value))}</code></div>"
        )
    return ""


def _image_html(image: widgets.Image) -> str:
    data = bytes(image.value or b"")
    if not data:
        return ""
    fmt = image.format or "png"
    width, height = image.width, image.height
    if fmt == "png" and (not width or not height):
        width, height = png_size(data)
    size = "".join(
        f' {name}="{value}"' for name, value in (("width", width), ("height", height)) if value
    )
    encoded = base64.b64encode(data).decode("ascii")
    return (
        f'<img src="data:image/{fmt};base64,{encoded}"{size} style="max-width: 100%; height: auto">'
    )
