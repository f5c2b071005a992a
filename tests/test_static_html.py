"""The static HTML rendering: widget views replaced by their pictures, progress bars as final lines, and
notebooks 01 and 04 executed under the test budget into pages with figures, widgets and Meshcat scenes."""
from __future__ import annotations

import re

import nbformat
import pytest

from ptzlab import cli, notebook_html
from ptzlab.viz.static_widget import SNAPSHOT_CLASS, WIDGET_VIEW_MIME


def widget_output(**extra):
    data = {"text/plain": "SnapshotBox(...)", WIDGET_VIEW_MIME: {"model_id": "abc", "version_major": 2}, **extra}
    return nbformat.v4.new_output("display_data", data=data)


def test_static_outputs_replaces_widget_views_and_shows_final_progress_lines():
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("x")
    cell.outputs = [
        widget_output(**{"text/html": f'<div class="{SNAPSHOT_CLASS}"><img src="data:,"></div>'}),
        widget_output(),                                                   # no picture: a note
        nbformat.v4.new_output("stream", name="stdout", text="\rbuilding: 0%| | 0/400"),
        nbformat.v4.new_output("stream", name="stdout", text="\rbuilding: 100%|#| 400/400\ndone\n"),
        nbformat.v4.new_output("stream", name="stdout", text="\rnavigate: 0%\r" + " " * 30 + "\r"),
        nbformat.v4.new_output("display_data", data={"text/html": "<iframe srcdoc='MeshCat.Viewer'></iframe>"}),
        nbformat.v4.new_output("display_data", data={"image/png": "iVBOR", "text/plain": "<Figure>"}),
    ]
    nb.cells = [cell, nbformat.v4.new_markdown_cell("text")]
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    counts = notebook_html.static_outputs(nb)
    assert counts == {"widgets_as_pictures": 1, "widgets_without_picture": 1, "meshcat_scenes": 1, "figures": 1}
    first, second, stream, scene, figure = cell.outputs
    assert WIDGET_VIEW_MIME not in first.data and SNAPSHOT_CLASS in first.data["text/html"]
    assert WIDGET_VIEW_MIME not in second.data and second.data["text/html"] == notebook_html.NO_FALLBACK_NOTE
    assert stream.text == "building: 100%|#| 400/400\ndone\n"             # merged, one final line, bar erased
    assert "widgets" not in nb.metadata
    assert "MeshCat" in scene.data["text/html"] and figure.data["image/png"] == "iVBOR"


def test_kernel_env_sets_or_clears_the_test_flag(monkeypatch):
    monkeypatch.setenv("PTZLAB_TEST", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    full = notebook_html.kernel_env(test_budget=False)
    assert "PTZLAB_TEST" not in full and full["MPLBACKEND"] == notebook_html.INLINE_BACKEND
    assert notebook_html.kernel_env(test_budget=True)["PTZLAB_TEST"] == "1"


def test_notebook_selection_and_cli_errors(tmp_path, capsys):
    names = [p.stem for p in notebook_html.notebook_paths(only=["04", "01"])]
    assert names == ["01_noise", "04_room_navigator"]
    assert len(notebook_html.notebook_paths()) == 5
    assert cli.main(["notebooks", "--html", str(tmp_path / "out"), "--only", "99"]) == 2
    assert "--only '99' matches no notebook" in capsys.readouterr().err
    assert cli.main(["notebooks", "--html", str(tmp_path), "--notebooks", str(tmp_path)]) == 2
    assert "no notebooks" in capsys.readouterr().err
    assert "notebooks" in cli.usage()


def visible_text(page: str) -> str:
    """The page without inline data (base64 images, Meshcat scene data) and without tags."""
    page = re.sub(r"data:[\w/+.-]+;base64,[A-Za-z0-9+/=]+", "", page)
    page = re.sub(r"<iframe srcdoc=\"[^\"]*\"", "<iframe", page)
    return re.sub(r"<[^>]+>", " ", page)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("html")
    paths = notebook_html.notebook_paths(only=["01", "04"])
    return out, {r["name"]: r for r in notebook_html.build_html(out, paths, test_budget=True, log=None)}


def test_built_pages_have_figures_widgets_as_pictures_and_no_widget_progress(built):
    out, results = built
    assert sorted(results) == ["01_noise", "04_room_navigator"]
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="01_noise.html"' in index and "test budgets" in index
    for name, result in results.items():
        page = result["html"].read_text(encoding="utf-8")
        assert result["html"] == out / f"{name}.html"
        assert result["widgets_without_picture"] == 0 and result["widgets_as_pictures"] >= 1
        assert result["figures"] >= 3 and len(re.findall(r'<img [^>]*src="data:image/png;base64,', page)) >= result["figures"]
        assert SNAPSHOT_CLASS in page and WIDGET_VIEW_MIME not in page
        assert "widget-state+json" not in page
        text = visible_text(page)
        assert not re.search(r"(?<![\w/])0/\d+\b", text), "a progress bar stopped at 0/N"
        assert "FloatProgress" not in text and "HBox(children" not in text and "\r" not in text


def test_notebook_04_page_holds_meshcat_scenes(built):
    _, results = built
    result = results["04_room_navigator"]
    page = result["html"].read_text(encoding="utf-8")
    assert result["meshcat_scenes"] >= 1
    assert page.count("<iframe srcdoc=") >= result["meshcat_scenes"] + 1   # the scenes and the drive widget's
    assert "MeshCat.Viewer" in page.replace("&quot;", '"')
