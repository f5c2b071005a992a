"""The static HTML rendering: widget views replaced by their pictures, progress bars as final lines, and
notebooks 01 and 04 executed under the test budget into pages with figures, widgets and Meshcat scenes.
The pages work offline: titled, formulas drawn (no MathJax, no script from a CDN, no raw ``$...$``), and
links to repository files (``../docs/results.md#table-1``) leading to published copies with that anchor.
The default build is the student version (solutions removed, as ``exercises build`` writes them); the
instructor's version is built only on request and says so in its file names and titles. Every lesson's
title writes its number one way, ``f \tan a`` keeps TeX's thin space, and the kernels print no warning."""

from __future__ import annotations

import html
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import nbformat
import pytest

from ptzlab import cli
from ptzlab.course import notebook_html, tex_svg
from ptzlab.course.html_site import LinkedFiles, github_anchor
from ptzlab.viz.static_widget import SNAPSHOT_CLASS, WIDGET_VIEW_MIME


def widget_output(**extra):
    data = {
        "text/plain": "SnapshotBox(...)",
        WIDGET_VIEW_MIME: {"model_id": "abc", "version_major": 2},
        **extra,
    }
    return nbformat.v4.new_output("display_data", data=data)


def test_static_outputs_replaces_widget_views_and_shows_final_progress_lines():
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("x")
    cell.outputs = [
        widget_output(**{"text/html": f'<div class="{SNAPSHOT_CLASS}"><img src="data:,"></div>'}),
        widget_output(),  # no picture: a note
        nbformat.v4.new_output("stream", name="stdout", text="\rbuilding: 0%| | 0/400"),
        nbformat.v4.new_output("stream", name="stdout", text="\rbuilding: 100%|#| 400/400\ndone\n"),
        nbformat.v4.new_output("stream", name="stdout", text="\rnavigate: 0%\r" + " " * 30 + "\r"),
        nbformat.v4.new_output(
            "display_data", data={"text/html": "<iframe srcdoc='MeshCat.Viewer'></iframe>"}
        ),
        nbformat.v4.new_output(
            "display_data", data={"image/png": "iVBOR", "text/plain": "<Figure>"}
        ),
    ]
    nb.cells = [cell, nbformat.v4.new_markdown_cell("text")]
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    counts = notebook_html.static_outputs(nb)
    assert counts == {
        "widgets_as_pictures": 1,
        "widgets_without_picture": 1,
        "meshcat_scenes": 1,
        "figures": 1,
    }
    first, second, stream, scene, figure = cell.outputs
    assert WIDGET_VIEW_MIME not in first.data and SNAPSHOT_CLASS in first.data["text/html"]
    assert (
        WIDGET_VIEW_MIME not in second.data
        and second.data["text/html"] == notebook_html.NO_FALLBACK_NOTE
    )
    assert stream.text == "building: 100%|#| 400/400\ndone\n"  # merged, one final line, bar erased
    assert "widgets" not in nb.metadata
    assert "MeshCat" in scene.data["text/html"] and figure.data["image/png"] == "iVBOR"


def test_every_lesson_title_uses_one_separator():
    titles = [
        notebook_html.notebook_title(nbformat.read(p, as_version=4), p.stem)
        for p in notebook_html.notebook_paths()
    ]
    assert [t[:5] for t in titles] == ["01 · ", "02 · ", "03 · ", "04 · ", "05 · "], titles
    assert notebook_html.uniform_heading("04 — The room navigator") == "04 · The room navigator"
    assert notebook_html.uniform_heading("05 - Policy: data") == "05 · Policy: data"
    assert notebook_html.uniform_heading("Results: Table 1") == "Results: Table 1"
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_markdown_cell("intro\n\n# 04 — The room\n\n## 1 — a")]
    )
    notebook_html.uniform_first_heading(nb)
    assert nb.cells[0].source == "intro\n\n# 04 · The room\n\n## 1 — a"


def test_a_function_name_keeps_its_thin_space():
    """mathtext sets ``f \\tan a`` as "ftan a": no space between the symbol and the function name."""
    import io

    import matplotlib
    from matplotlib.font_manager import FontProperties
    from matplotlib.mathtext import math_to_image

    def width(svg: bytes) -> float:
        return float(re.search(rb'<svg[^>]*\bwidth="([\d.]+)pt"', svg).group(1))

    def raw(tex: str) -> bytes:
        buffer = io.BytesIO()
        with matplotlib.rc_context({"mathtext.fontset": "cm", "svg.fonttype": "path"}):
            math_to_image(
                f"${tex}$",
                buffer,
                prop=FontProperties(size=tex_svg.DRAW_PT),
                dpi=tex_svg.DRAW_DPI,
                format="svg",
            )
        return buffer.getvalue()

    assert width(raw(r"f \tan a")) == width(raw(r"f\tan a"))  # mathtext drops the space
    assert (
        width(tex_svg.tex_svg(r"f \tan a").svg) == width(raw(r"f\,\tan a")) > width(raw(r"f\tan a"))
    )
    assert width(tex_svg.tex_svg(r"S/2 - f \tan a").svg) == width(raw(r"S/2 - f\,\tan a"))
    assert (
        tex_svg.to_mathtext(r"1 - \tan a / \tan 45^\circ") == r"1 - \tan a / \tan 45^\circ"
    )  # after operators
    assert tex_svg.to_mathtext(r"2\sin x + \sinh y") == r"2\,\sin x + \sinh y"


EXERCISE_SOURCE = (
    '# EXERCISE double\ndef double(x):\n    """Twice x."""\n    ### BEGIN SOLUTION\n'
    "    return 2 * x  # the-secret-answer\n    ### END SOLUTION"
)


def test_the_default_build_is_the_student_version_and_the_instructors_is_named(tmp_path, capfd):
    folder = tmp_path / "nbs"
    folder.mkdir()
    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_markdown_cell("# 07 — Doubling\n\nText."),
            nbformat.v4.new_code_cell(EXERCISE_SOURCE),
            nbformat.v4.new_code_cell("print('ran', 'to the end')"),
        ]
    )
    nbformat.write(nb, folder / "07_double.ipynb")
    out = tmp_path / "out"
    assert (
        cli.main(["notebooks", "--html", str(out), "--notebooks", str(folder), "--test-budget"])
        == 0
    )
    err = capfd.readouterr().err
    assert "without encryption" not in err and "Kernel is running over TCP" not in err, err[-2000:]
    student = (out / "07_double.html").read_text(encoding="utf-8")
    text = visible_text(student)
    assert "the-secret-answer" not in text and "BEGIN SOLUTION" not in text
    assert "NotImplementedError" in text and "to the end" in text  # every cell ran
    assert PageParts(student).title == "07 · Doubling"
    index = (out / "index.html").read_text(encoding="utf-8")
    assert "student version" in index and "with solutions" not in index
    assert sorted(p.name for p in out.glob("*.html")) == ["07_double.html", "index.html"]
    (result,) = notebook_html.build_html(
        out, [folder / "07_double.ipynb"], test_budget=True, log=None, instructor=True
    )
    assert result["html"] == out / "07_double-instructor.html" and result["version"] == "instructor"
    teacher = result["html"].read_text(encoding="utf-8")
    assert "the-secret-answer" in visible_text(teacher) and "Instructor" in visible_text(teacher)
    assert PageParts(teacher).title == "07 · Doubling (instructor's version, with solutions)"
    assert (
        "instructor" in PageParts((out / "index-instructor.html").read_text(encoding="utf-8")).title
    )
    assert "the-secret-answer" not in visible_text(
        (out / "07_double.html").read_text(encoding="utf-8")
    )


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


class PageParts(HTMLParser):
    """The title, the ``src``/``href`` of every element, element ids, and the text outside code, styles
    and scripts of an HTML page."""

    def __init__(self, page: str):
        super().__init__()
        self.title, self.links, self.ids, self.prose = "", [], set(), []
        self._stack = []
        self.feed(page)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.links += [(tag, attrs[k]) for k in ("src", "href") if attrs.get(k)]
        if attrs.get("id"):
            self.ids.add(attrs["id"])
        if tag not in ("img", "br", "meta", "link", "input", "hr"):
            self._stack.append(tag)

    def handle_endtag(self, tag):
        if tag in self._stack:
            del self._stack[len(self._stack) - 1 - self._stack[::-1].index(tag) :]

    def handle_data(self, data):
        if self._stack and self._stack[-1] == "title":
            self.title += data
        elif not {"code", "pre", "style", "script", "iframe"} & set(self._stack):
            self.prose.append(data)


def offline_problems(page_path: Path) -> list[str]:
    """What keeps an HTML page from working offline: no title, a script or stylesheet from the network,
    MathJax, raw ``$...$`` math left in its prose, or a relative link to a missing file or anchor."""
    parts = PageParts(page_path.read_text(encoding="utf-8"))
    problems = [] if parts.title.strip() else ["empty <title>"]
    prose = " ".join(parts.prose)
    problems += [f"raw math {m!r}" for m in re.findall(r"\$[^$\s][^$]*\$", prose)]
    if re.search(r"mathjax", prose + " ".join(link for _, link in parts.links), re.I):
        problems.append("MathJax")
    for tag, link in parts.links:
        url = urlsplit(link)
        if url.scheme in ("http", "https") or link.startswith("//"):
            if tag in ("script", "link", "img", "iframe"):
                problems.append(f"<{tag}> loads {link} from the network")
            continue
        if url.scheme or not (url.path or url.fragment):
            continue  # data: URIs and the like
        target = (page_path.parent / unquote(url.path)).resolve() if url.path else page_path
        if not target.is_file():
            problems.append(f"{link}: no file {target}")
        elif (
            url.fragment
            and target.suffix == ".html"
            and url.fragment not in PageParts(target.read_text(encoding="utf-8")).ids
        ):
            problems.append(f"{link}: no element with id {url.fragment!r}")
    return problems


def test_math_is_drawn_at_build_time_outside_code():
    text = (
        "one $f(u) = 6u^5$ and `$HOME` code, a price of $5, an escaped \\$ and\n\n"
        "$$\\frac{a}{b},\n\\qquad \\hat p = k / n.$$\n\n```\n$x$\n```"
    )
    out, counts = tex_svg.render_math(text)
    assert counts == {"formulas": 2, "raw": 0}
    assert out.count('<img class="ptzlab-math" alt=') == 2 and 'alt="f(u) = 6u^5"' in out
    assert "`$HOME`" in out and "$5" in out and "```\n$x$\n```" in out
    assert 'class="ptzlab-math-display"' in out and "data:image/svg+xml;base64," in out
    formula = tex_svg.tex_svg(
        r"p = \tfrac12\,(1 - \tan a / \tan 45^\circ)"
    )  # macros mathtext lacks
    assert (
        formula.svg.startswith(b"<?xml") and b"<svg" in formula.svg and 0.8 < formula.height < 2.5
    )
    assert 0 < formula.depth < formula.height
    assert "ptzlab-math-raw" in tex_svg.formula_html(
        r"\undefinedmacro{x}"
    )  # shown as TeX, no dollars


def test_every_formula_of_the_notebooks_is_drawn_and_links_reach_published_docs(tmp_path):
    linked = LinkedFiles(tmp_path)
    for path in notebook_html.notebook_paths():
        nb = nbformat.read(path, as_version=4)
        counts = notebook_html.static_markdown(nb, path.parent, tmp_path, linked)
        assert counts["raw_formulas"] == 0, path.name
        if path.stem.startswith("03"):
            assert counts["formulas"] > 0
            markdown = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
            assert "](docs/results.html#table-1)" in markdown and "../docs/" not in markdown
    results = tmp_path / "docs" / "results.html"
    page = PageParts(results.read_text(encoding="utf-8"))
    assert "table-1" in page.ids and "figure-4" in page.ids and page.title.startswith("Results")
    assert ("a", "protocol.html") in page.links and (tmp_path / "docs" / "protocol.html").is_file()
    assert (
        offline_problems(results) == []
        and offline_problems(tmp_path / "docs" / "protocol.html") == []
    )
    assert github_anchor("Where PTZ 2k L = 1 loses the rest") == "where-ptz-2k-l--1-loses-the-rest"


def test_links_outside_the_repository_or_to_the_web_are_left_alone(tmp_path):
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    (root / "docs" / "a.md").write_text(
        "# A\n\n![plot](p.png) and [b](b.md#x) and [web](https://example.org)\n"
    )
    (root / "docs" / "p.png").write_bytes(b"\x89PNG")
    (root / "docs" / "b.md").write_text("# B\n\n## X\n\nback to [a](a.md)\n")
    out = tmp_path / "out"
    out.mkdir()
    linked = LinkedFiles(out, root=root)
    text = linked.rewrite(
        "[a](../docs/a.md) [gone](../docs/none.md) [up](../../x.md) [here](#top)",
        root / "notebooks",
        out,
    )
    assert text == "[a](docs/a.html) [gone](../docs/none.md) [up](../../x.md) [here](#top)"
    assert (out / "docs" / "p.png").read_bytes() == b"\x89PNG" and (
        out / "docs" / "b.html"
    ).is_file()
    assert offline_problems(out / "docs" / "a.html") == []
    (out / "docs" / "b.html").unlink()
    assert any(
        "no file" in p for p in offline_problems(out / "docs" / "a.html")
    )  # the checker can fail
    (out / "bad.html").write_text(
        "<html><head><title></title><script src='https://cdn.x/y.js'></script>"
        "</head><body>$x^2$ <a href='docs/a.html#nowhere'>a</a></body></html>"
    )
    problems = offline_problems(out / "bad.html")
    assert len(problems) == 4 and "empty <title>" in problems, problems


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("html")
    paths = notebook_html.notebook_paths(only=["01", "04"])
    return out, {
        r["name"]: r for r in notebook_html.build_html(out, paths, test_budget=True, log=None)
    }


def test_built_pages_have_figures_widgets_as_pictures_and_no_widget_progress(built):
    out, results = built
    assert sorted(results) == ["01_noise", "04_room_navigator"]
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="01_noise.html"' in index and "test budgets" in index
    for name, result in results.items():
        page = result["html"].read_text(encoding="utf-8")
        assert result["html"] == out / f"{name}.html"
        assert result["widgets_without_picture"] == 0 and result["widgets_as_pictures"] >= 1
        assert (
            result["figures"] >= 3
            and len(re.findall(r'<img [^>]*src="data:image/png;base64,', page)) >= result["figures"]
        )
        assert SNAPSHOT_CLASS in page and WIDGET_VIEW_MIME not in page
        assert "widget-state+json" not in page
        text = visible_text(page)
        # (a student page's check cells print "not yet, 0/3 points": a score, not a bar)
        assert not re.search(r"(?<![\w/])0/\d+\b(?! points)", text), "a progress bar stopped at 0/N"
        assert "FloatProgress" not in text and "HBox(children" not in text and "\r" not in text


def test_built_pages_work_offline(built):
    out, results = built
    for name, result in results.items():
        assert offline_problems(result["html"]) == [], name
        assert result["formulas"] > 0 and result["raw_formulas"] == 0
        assert PageParts(result["html"].read_text(encoding="utf-8")).title == result["title"]
    assert results["01_noise"]["title"] == "01 · Noise: what can a network learn from it?"
    assert results["04_room_navigator"]["title"].startswith("04 · ")
    assert offline_problems(out / "index.html") == []


def test_built_pages_are_the_student_version(built):
    """Every solution line of the notebooks' exercise cells is gone from the pages; the placeholder is shown."""
    from ptzlab.exercises.notebooks import BEGIN, END

    _, results = built
    for name, result in results.items():
        text = visible_text(result["html"].read_text(encoding="utf-8"))
        source = nbformat.read(notebook_html.notebooks_dir() / f"{name}.ipynb", as_version=4)
        solutions = [
            cell.source.split(BEGIN, 1)[1].split(END, 1)[0]
            for cell in source.cells
            if cell.cell_type == "code" and BEGIN in cell.source
        ]
        assert solutions and result["version"] == "student" and "NotImplementedError" in text, name
        for solution in solutions:
            lines = [line.strip() for line in solution.splitlines() if len(line.strip()) > 25]
            leaked = [line for line in lines if html.escape(line) in text or line in text]
            assert not leaked, (name, leaked[:3])


def test_notebook_04_page_holds_meshcat_scenes(built):
    _, results = built
    result = results["04_room_navigator"]
    page = result["html"].read_text(encoding="utf-8")
    assert result["meshcat_scenes"] >= 1
    iframes = re.findall(r"<iframe [^>]*?srcdoc=", page)  # the exporter may reorder attributes
    assert (
        len(iframes) >= result["meshcat_scenes"] + 2
    )  # the scenes, the drive widget's viewer and its update
    assert (
        len(re.findall(r'<iframe [^>]*?data-ptzlab-scene="\w+"', page)) == 1
    )  # the viewer, marked once
    assert "MeshCat.Viewer" in page.replace("&quot;", '"')
