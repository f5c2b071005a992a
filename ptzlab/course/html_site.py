"""Relative links of a static rendering, kept working beside its pages.

The notebooks link to files of the repository (``../docs/results.md#table-1``). From the folder the pages
are written to, such a path leads nowhere, so :class:`LinkedFiles` puts what a link names into that folder,
at its place relative to the repository root, and rewrites the link to it:

* a markdown file becomes an HTML page (``OUTDIR/docs/results.html``) whose headings carry GitHub's anchors
  (so ``#table-1`` still lands), whose math is drawn (:mod:`ptzlab.course.tex_svg`) and whose own relative links
  are followed the same way;
* any other file of the repository (an image, a data file) is copied as it is.

Web addresses, anchors within a page and paths outside the repository (or to nothing) are left as they are.
"""

from __future__ import annotations

import html
import os
import re
from pathlib import Path

from ptzlab.base.output_files import write_atomic
from ptzlab.base.runtime import repo_root
from ptzlab.course.tex_svg import render_math

#: A markdown link or image target: ``[text](target)`` / ``![alt](target)``.
LINK = re.compile(r"(\]\()([^)\s]+)(\))")
#: The look of a rendered markdown page (a readable column, tables with rules, code on grey).
PAGE_CSS = (
    "body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; line-height: 1.5; "
    "max-width: 920px; margin: 2em auto; padding: 0 1em; color: #1f2328 } "
    "table { border-collapse: collapse; margin: 1em 0 } th, td { border: 1px solid #d0d7de; "
    "padding: 4px 10px } code { background: #f2f3f5; padding: 0 3px; border-radius: 3px } "
    "pre { background: #f6f8fa; padding: 10px; overflow-x: auto } img { max-width: 100% }"
)


def github_anchor(heading: str) -> str:
    """GitHub's anchor of a heading's text: 'Where PTZ 2k L = 1 loses the rest' -> 'where-ptz-2k-l--1-loses-the-rest'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def markdown_page(markdown: str, title: str) -> str:
    """A standalone HTML page of a markdown text (GitHub-flavoured tables; headings with GitHub's anchors).

    ``markdown`` may hold inline HTML (e.g. drawn formulas); a second heading with the same anchor gets
    ``-1``, ``-2``, ... as on GitHub.
    """
    import mistune  # a dependency of nbconvert, which the static build needs anyway

    seen: dict[str, int] = {}

    class AnchoredHeadings(mistune.HTMLRenderer):
        def heading(self, text: str, level: int, **attrs) -> str:
            slug = github_anchor(html.unescape(re.sub(r"<[^>]+>", "", text)))
            count = seen.get(slug, 0)
            seen[slug] = count + 1
            slug = slug if count == 0 else f"{slug}-{count}"
            return f'<h{level} id="{html.escape(slug, quote=True)}">{text}</h{level}>\n'

    render = mistune.create_markdown(
        renderer=AnchoredHeadings(escape=False), plugins=["table", "strikethrough", "url"]
    )
    return (
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1.0'>"
        f"<title>{html.escape(title)}</title><style>{PAGE_CSS}</style></head>"
        f"<body>{render(markdown)}</body></html>"
    )


def first_heading(markdown: str, default: str) -> str:
    """The text of the first ``#`` heading of a markdown text (emphasis and code marks dropped), else ``default``."""
    match = re.search(r"^#{1,6}\s+(.+?)\s*#*\s*$", markdown, re.M)
    return re.sub(r"[*_`]", "", match.group(1)).strip() if match else default


class LinkedFiles:
    """The repository files a static rendering links to, published into its output folder.

    Parameters
    ----------
    out_dir : path
        The folder of the pages (exists).
    root : path or None
        The repository root (default :func:`ptzlab.base.runtime.repo_root`); only files under it are published.

    Attributes
    ----------
    published : dict
        Repository path -> its path under ``out_dir``, for every file published so far.
    """

    def __init__(self, out_dir, root=None):
        self.out = Path(out_dir).resolve()
        self.root = Path(repo_root() if root is None else root).resolve()
        self.published: dict[Path, Path] = {}

    def rewrite(self, markdown: str, source_dir, page_dir) -> str:
        """``markdown`` (written in ``source_dir``) with its links to repository files pointing at their
        published copies, relative to ``page_dir`` (where the page showing it lies)."""
        source_dir, page_dir = Path(source_dir).resolve(), Path(page_dir).resolve()

        def replace(match: re.Match) -> str:
            target = match.group(2)
            if re.match(r"[a-zA-Z][\w+.-]*:", target) or target.startswith("#"):
                return match.group(0)  # a web address, or an anchor in the page
            file, hash_, section = target.partition("#")
            path = (source_dir / file).resolve()
            if not path.is_file() or not path.is_relative_to(self.root):
                return match.group(0)
            relative = Path(os.path.relpath(self.publish(path), page_dir)).as_posix()
            return f"{match.group(1)}{relative}{hash_}{section}{match.group(3)}"

        return LINK.sub(replace, markdown)

    def publish(self, path) -> Path:
        """Publish one repository file (a markdown file as a page, else a copy) and return where it is."""
        path = Path(path).resolve()
        if path in self.published:
            return self.published[path]
        relative = path.relative_to(self.root)
        target = self.out / (
            relative.with_suffix(".html") if path.suffix.lower() == ".md" else relative
        )
        self.published[path] = target  # before rendering: a link cycle stops here
        target.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".md":
            text = path.read_text(encoding="utf-8")
            body, _ = render_math(self.rewrite(text, path.parent, target.parent))
            write_atomic(
                target, markdown_page(body, first_heading(text, path.stem))
            )  # the output layer
        else:
            write_atomic(target, path.read_bytes())
        return target
