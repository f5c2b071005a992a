"""The licence and the citation: LICENSE at the root (declared in the package metadata), CITATION.cff in
CFF 1.2 with the software and the paper as preferred-citation, and the README's link and BibTeX, which
agree with each other and with the paper's LaTeX source where it is on the machine."""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
TITLE = "Visual Pre-training for Navigation: What Can We Learn from Noise?"
AUTHORS = [("Yanwei", "Wang"), ("Ching-Yun", "Ko"), ("Pulkit", "Agrawal")]
ARXIV = "2207.00052"


def _cff() -> dict:
    return yaml.safe_load((REPO / "CITATION.cff").read_text())


def test_the_code_has_a_licence_and_the_package_declares_it():
    text = (REPO / "LICENSE").read_text()
    assert (
        text.startswith("MIT License\n") and "Permission is hereby granted, free of charge" in text
    )
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]


def test_citation_cff_is_cff_1_2_with_the_software_and_the_paper():
    cff = _cff()
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    for key in ("message", "title", "authors"):
        assert cff[key], key
    assert all("name" in a or "family-names" in a for a in cff["authors"])
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert cff["version"] == project["version"] and cff["license"] == project["license"]
    paper = cff["preferred-citation"]
    assert paper["type"] == "article" and paper["title"] == TITLE and paper["year"] == 2022
    assert [(a["given-names"], a["family-names"]) for a in paper["authors"]] == AUTHORS
    assert (
        paper["doi"] == f"10.48550/arXiv.{ARXIV}"
        and paper["url"] == f"https://arxiv.org/abs/{ARXIV}"
    )
    allowed = {
        "cff-version",
        "message",
        "title",
        "type",
        "authors",
        "version",
        "license",
        "abstract",
        "keywords",
        "preferred-citation",
        "doi",
        "url",
        "repository-code",
        "date-released",
        "identifiers",
    }
    assert set(cff) <= allowed, set(cff) - allowed  # CFF 1.2 keys only


def test_the_paper_source_names_the_same_title_and_authors():
    tex = Path(os.environ.get("PTZLAB_PAPER_TEX", "/work/shared/paper/noise2ptz-paper.tex"))
    if not tex.is_file():
        pytest.skip(
            f"the paper's LaTeX source {tex} is not on this machine (PTZLAB_PAPER_TEX names it)"
        )
    source = tex.read_text()
    title = re.search(r"\\title\{\\LARGE \\bf\s*(.*?)\s*\}", source, re.S)[1]
    assert " ".join(title.split()) == TITLE
    author = re.search(r"\\author\{(.*?)\\thanks", source, re.S)[1]
    names = [re.sub(r"\$\^\{\d\}\$", "", n).strip() for n in author.split(" and ")]
    assert names == [f"{g} {f}" for g, f in AUTHORS]


def test_the_readme_links_the_paper_and_gives_its_bibtex():
    readme = (REPO / "README.md").read_text()
    assert f"https://arxiv.org/abs/{ARXIV}" in readme and "[LICENSE](LICENSE)" in readme
    assert "[CITATION.cff](CITATION.cff)" in readme
    (bib,) = re.findall(r"```bibtex\n(.*?)```", readme, re.S)
    fields = dict(re.findall(r"(\w+)\s*=\s*\{(.*)\},?\n", bib))
    assert fields["title"] == TITLE and fields["year"] == "2022"
    assert fields["author"] == " and ".join(f"{f}, {g}" for g, f in AUTHORS)
    assert fields["doi"] == _cff()["preferred-citation"]["doi"] and ARXIV in fields["journal"]
