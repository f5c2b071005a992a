"""The README's picture of a notebook: notebook 04's drive section executed, rendered and shot by headless
Chromium (``python -m ptzlab notebooks --screenshot``). Needs Chromium, like the Meshcat browser test: when it
is missing the screenshot test fails on purpose."""

from __future__ import annotations

import nbformat
import numpy as np
import pytest
from PIL import Image

from ptzlab import cli
from ptzlab.course import notebook_screenshot
from ptzlab.course.notebook_html import notebooks_dir

README_PICTURE = notebooks_dir().parent / "docs" / "images" / "notebook_04_drive.png"


def _meshcat_sky(image: np.ndarray) -> float:
    """The fraction of pixels in Meshcat's blue background (sky gradient), which only a drawn WebGL scene has."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return float(((b > 110) & (b - r > 60) & (b - g > 15)).mean())


@pytest.mark.browser
def test_the_screenshot_shows_the_widget_and_a_drawn_meshcat_scene(tmp_path):
    out = tmp_path / "drive.png"
    assert cli.main(["notebooks", "--screenshot", str(out), "--test-budget"]) == 0
    image = np.asarray(Image.open(out).convert("RGB"))
    assert (
        image.shape[1] == notebook_screenshot.WINDOW[0]
        and 900 < image.shape[0] < notebook_screenshot.WINDOW[1]
    )
    assert _meshcat_sky(image) > 0.05  # the scene was drawn, not an empty frame
    assert (
        len(np.unique(image.reshape(-1, 3)[::7], axis=0)) > 2000
    )  # photos, plots and text, not a flat page


def test_the_committed_picture_is_such_a_screenshot():
    image = np.asarray(Image.open(README_PICTURE).convert("RGB"))
    assert image.shape[1] == notebook_screenshot.WINDOW[0] and _meshcat_sky(image) > 0.05


def test_the_section_is_cut_at_its_headings_and_a_missing_one_is_named():
    nb = nbformat.read(notebooks_dir() / notebook_screenshot.NOTEBOOK, as_version=4)
    cells = notebook_screenshot.section_cells(nb)
    assert cells[0].source.startswith("## 3. Drive the agent") and any(
        "DriveWidget(" in c.source for c in cells
    )
    assert not any(c.source.startswith("## 4.") for c in cells)
    with pytest.raises(ValueError, match="no markdown cell starts with '## 9.'"):
        notebook_screenshot.section_cells(nb, first="## 9.")


def test_the_empty_page_below_the_cells_is_trimmed():
    page = np.full((500, 40, 3), 255, np.uint8)
    page[100:120, 5:30] = 0
    assert notebook_screenshot.trim_bottom(page, margin=10).shape == (130, 40, 3)
    assert notebook_screenshot.trim_bottom(np.full((50, 4, 3), 255, np.uint8)).shape == (50, 4, 3)


def test_without_chromium_it_is_one_line_naming_the_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("PTZLAB_CHROMIUM", raising=False)
    assert cli.main(["notebooks", "--screenshot", str(tmp_path / "x.png")]) == 2
    assert "apt-get install -y chromium" in capsys.readouterr().err
