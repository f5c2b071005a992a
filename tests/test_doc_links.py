"""Relative links in the README, docs/ and the notebooks' markdown point at files that exist and, where they
name a section (``file.md#anchor``), at a heading of that file (GitHub's anchors: lower case, punctuation
dropped, spaces as hyphens). A test at the bottom feeds the checker a broken link and requires a failure.
"""

import re
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading: 'Where PTZ 2k L = 1 loses the rest' -> 'where-ptz-2k-l--1-loses-the-rest'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors_of(path: Path) -> set[str]:
    return {anchor(h) for h in re.findall(r"^#+ (.*)$", path.read_text(), re.M)}


def broken_links(text: str, folder: Path) -> list[str]:
    """The relative links of markdown ``text`` (found in ``folder``) whose file or section does not exist."""
    out = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # web addresses, and anchors within the page
        file, _, section = target.partition("#")
        path = (folder / file).resolve()
        if not path.exists():
            out.append(f"{target}: no file {file}")
        elif section and path.suffix == ".md" and section not in anchors_of(path):
            out.append(f"{target}: no heading with anchor #{section} in {file}")
    return out


def markdown_sources():
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        yield path, path.read_text()
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = nbformat.read(path, as_version=4).cells
        yield path, "\n".join(c.source for c in cells if c.cell_type == "markdown")


@pytest.mark.parametrize(
    "path,text", list(markdown_sources()), ids=lambda v: v.name if isinstance(v, Path) else ""
)
def test_relative_links_resolve(path, text):
    assert broken_links(text, path.parent) == []


def test_a_broken_link_fails(tmp_path):
    (tmp_path / "a.md").write_text("# Exact matching does not navigate\n")
    assert broken_links("see [here](a.md#exact-matching-does-not-navigate)", tmp_path) == []
    assert broken_links("see [here](a.md#what-did-not-lift-it)", tmp_path)
    assert broken_links("see [here](missing.md)", tmp_path)
    assert anchor("Where PTZ 2k L = 1 loses the rest") == "where-ptz-2k-l--1-loses-the-rest"
