"""Widgets as pictures: PNG sizes, images at their true aspect, wrapping rows, the static HTML snapshot."""

from __future__ import annotations

import base64
import io
import re

import ipywidgets as widgets
import numpy as np
import pytest
from PIL import Image

from ptzlab.viz import static_widget
from ptzlab.viz.static_widget import (
    SNAPSHOT_CLASS,
    WIDGET_VIEW_MIME,
    SnapshotBox,
    fit_image,
    png_size,
    widget_html,
)


def png(width: int, height: int) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.full((height, width, 3), 120, np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def test_png_size_reads_the_header_and_refuses_other_data():
    assert png_size(png(37, 11)) == (37, 11)
    with pytest.raises(ValueError, match="PNG"):
        png_size(b"GIF89a" + bytes(30))


def test_fit_image_keeps_the_true_aspect_and_is_never_stretched():
    image = widgets.Image(format="png")
    layout = image.layout
    fit_image(image, png(256, 128))
    assert (image.width, image.height) == ("256", "128")
    assert image.layout is layout  # updated in place, no new Layout widget
    assert layout.width == "256px" and layout.height == "auto" and layout.max_width == "100%"
    assert layout.align_self == "flex-start" and layout.object_fit == "contain"
    fit_image(image, png(64, 64))
    assert (image.width, image.height, layout.width) == ("64", "64", "64px")
    with pytest.raises(ValueError, match="positive"):
        static_widget.image_layout(0, 10)


def test_wrap_row_wraps_inside_the_column():
    row = static_widget.wrap_row([widgets.Label("a"), widgets.Label("b")])
    assert row.layout.flex_flow == "row wrap" and row.layout.max_width == "100%"


def test_snapshot_box_bundle_carries_the_widget_view_and_a_picture():
    image = widgets.Image(format="png")
    fit_image(image, png(40, 20))
    slider = widgets.IntSlider(value=7, description="octaves")
    box = SnapshotBox(
        [
            static_widget.wrap_row([slider, image]),
            widgets.HTML("<b>caption</b>"),
            widgets.Label("x < y"),
            widgets.Button(description="forward"),
            widgets.Dropdown(options=["clip", "minmax"], value="minmax", description="mode"),
        ]
    )
    bundle = box._repr_mimebundle_()
    assert (
        WIDGET_VIEW_MIME in bundle and "text/plain" in bundle
    )  # live frontends still get the widget
    page = bundle["text/html"]
    assert page.startswith(f'<div class="{SNAPSHOT_CLASS}"')
    (src,) = re.findall(r'<img src="data:image/png;base64,([^"]+)" width="40" height="20"', page)
    assert base64.b64decode(src) == image.value
    assert "<b>caption</b>" in page and "x &lt; y" in page and ">forward</button>" in page
    assert "octaves</span> <code>7</code>" in page and "<code>minmax</code>" in page
    slider.value = 3  # the snapshot follows the widget
    assert "<code>3</code>" in box._repr_mimebundle_()["text/html"]


def test_widget_html_leaves_hidden_widgets_out_and_sizes_html_panes():
    hidden = widgets.Label("secret", layout=widgets.Layout(display="none"))
    pane = widgets.HTML("<iframe></iframe>", layout=widgets.Layout(width="100%"))
    page = widget_html(widgets.HBox([hidden, pane]))
    assert "secret" not in page and '<div style="width: 100%; max-width: 100%"><iframe>' in page
    assert "flex-wrap: wrap" in page and "flex-direction: row" in page
    assert "flex-direction: column" in widget_html(widgets.VBox([]))


def test_noise_explorer_fits_a_column_and_shows_its_image_at_size():
    from ptzlab.viz.noise_explorer import noise_explorer

    box = noise_explorer(size=32)
    row, caption = box.children
    image = row.children[1]
    assert isinstance(box, SnapshotBox) and row.layout.flex_flow == "row wrap"
    assert (image.width, image.height) == ("64", "64") and image.layout.height == "auto"
    page = box._repr_mimebundle_()["text/html"]
    assert 'width="64" height="64"' in page and "fractal: periods=4" in page
