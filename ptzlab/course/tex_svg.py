"""TeX math in markdown, drawn at build time: ``$...$`` and ``$$...$$`` become inline SVG pictures.

A static page then shows its formulas offline, without MathJax or any other script. The drawing is
matplotlib's mathtext (a large subset of TeX math, Computer Modern glyphs as SVG paths); the few macros it
lacks and the notebooks use are rewritten first (:data:`MACROS`). Each formula becomes one
``<img class="ptzlab-math">`` whose ``src`` is the SVG as a ``data:`` URI, sized in ``em`` so that it
follows the text's font size, and whose ``alt`` is the TeX source (copyable, read by screen readers).

* :func:`tex_svg` - one formula as SVG bytes with its size and baseline.
* :func:`render_math` - every formula of a markdown text, code spans and fenced blocks left alone.
"""

from __future__ import annotations

import base64
import html
import io
import re
from dataclasses import dataclass
from functools import lru_cache

#: Point size the formulas are drawn at; their CSS size is relative to it (1 em = this size).
DRAW_PT = 12.0
#: Drawing resolution; only the SVG's rounding to whole units depends on it.
DRAW_DPI = 144
#: A formula's size relative to the surrounding text (Computer Modern reads small beside sans-serif).
SCALE = 1.1
#: The same for display math (``$$...$$``): mathtext sets nested fractions small, as TeX's text style does.
DISPLAY_SCALE = 1.6
#: Function names (TeX's \\tan and the like) that :data:`MACROS` spaces from a symbol before them.
FUNCTION_NAMES = (
    "arccos",
    "arcsin",
    "arctan",
    "arg",
    "cos",
    "cosh",
    "cot",
    "det",
    "dim",
    "exp",
    "inf",
    "lim",
    "ln",
    "log",
    "max",
    "min",
    "sin",
    "sinh",
    "sup",
    "tan",
    "tanh",
)
#: TeX that mathtext does not know -> what it does (regex, replacement), applied in order.
MACROS = (
    (r"\\[td]frac(\d)(\d)", r"\\frac{\1}{\2}"),  # \tfrac12
    (r"\\[td]frac\b", r"\\frac"),
    (r"\\text\{", r"\\mathrm{"),
    (r"\\le\b", r"\\leq"),
    (r"\\ge\b", r"\\geq"),
    # TeX puts a thin space between a symbol and a function name (f \tan a reads "f tan a"); mathtext
    # puts none ("ftan a"), so it is written out.
    (r"(?<=[\w)\]}'])\s*\\(" + "|".join(FUNCTION_NAMES) + r")\b", r"\\,\\\1"),
    (r"\s+", " "),  # a display formula may span lines
)
#: Code (fenced blocks, inline spans, kept as they are) or math, in a markdown text.
_TOKENS = re.compile(
    r"(?P<code>```.*?```|~~~.*?~~~|(?P<ticks>`+).+?(?P=ticks))"
    r"|\$\$(?P<display>.+?)\$\$"
    r"|(?<![\\$])\$(?=\S)(?P<inline>[^$\n]+?)(?<=[^\s\\])\$(?![$\d])",
    re.S,
)


@dataclass(frozen=True)
class Formula:
    """One drawn formula: ``svg`` bytes, its ``height`` and its ``depth`` below the baseline, in em."""

    svg: bytes
    height: float
    depth: float


def to_mathtext(tex: str) -> str:
    """``tex`` with the macros of :data:`MACROS` rewritten (no surrounding dollars)."""
    for pattern, replacement in MACROS:
        tex = re.sub(pattern, replacement, tex)
    return tex.strip()


@lru_cache(maxsize=1024)
def tex_svg(tex: str) -> Formula:
    """Draw one formula (TeX without the dollars) as SVG.

    Raises
    ------
    ValueError
        mathtext cannot parse it (its message names the place).
    """
    import matplotlib
    from matplotlib.font_manager import FontProperties
    from matplotlib.mathtext import math_to_image

    buffer = io.BytesIO()
    with matplotlib.rc_context(
        {"mathtext.fontset": "cm", "svg.fonttype": "path", "svg.hashsalt": "ptzlab"}
    ):
        depth = math_to_image(
            f"${to_mathtext(tex)}$",
            buffer,
            prop=FontProperties(size=DRAW_PT),
            dpi=DRAW_DPI,
            format="svg",
        )
    svg = re.sub(
        rb"<metadata>.*?</metadata>\s*", b"", buffer.getvalue(), flags=re.S
    )  # no creation date
    height = float(re.search(rb'<svg[^>]*\bheight="([\d.]+)pt"', svg).group(1))
    px_per_em = DRAW_PT * DRAW_DPI / 72.0
    # the SVG's units are points at DRAW_DPI / 72 scale; its height in those units is pixels / (DRAW_DPI / 72)
    return Formula(
        svg=svg, height=height * DRAW_DPI / 72.0 / px_per_em, depth=float(depth) / px_per_em
    )


def formula_html(tex: str, display: bool = False) -> str:
    """The ``<img>`` of one formula (a centred block of its own for display math).

    A formula mathtext cannot draw is shown as its TeX in italics (class ``ptzlab-math-raw``), never
    with its dollars.
    """
    alt = html.escape(re.sub(r"\s+", " ", tex).strip(), quote=True)
    try:
        formula = tex_svg(tex)
    except ValueError:
        return f'<span class="ptzlab-math-raw" style="font-style: italic">{alt}</span>'
    src = "data:image/svg+xml;base64," + base64.b64encode(formula.svg).decode("ascii")
    scale = DISPLAY_SCALE if display else SCALE
    style = (
        f"height: {formula.height * scale:.3f}em; vertical-align: {-formula.depth * scale:.3f}em"
    )
    image = f'<img class="ptzlab-math" alt="{alt}" src="{src}" style="{style}">'
    if display:
        return f'<div class="ptzlab-math-display" style="text-align: center; margin: 0.8em 0">{image}</div>'
    return image


def render_math(markdown: str) -> tuple[str, dict]:
    """Replace every ``$...$`` and ``$$...$$`` of a markdown text by :func:`formula_html`.

    Code spans and fenced code blocks are left as they are, and so is an escaped ``\\$`` or a lone dollar
    (``$5``). Returns the new text and counts: ``formulas`` drawn, ``raw`` (left as italic TeX because
    mathtext could not draw them).
    """
    counts = {"formulas": 0, "raw": 0}

    def replace(match: re.Match) -> str:
        if match.group("code") is not None:
            return match.group(0)
        display = match.group("display") is not None
        out = formula_html(
            match.group("display") if display else match.group("inline"), display=display
        )
        counts["raw" if "ptzlab-math-raw" in out else "formulas"] += 1
        return f"\n\n{out}\n\n" if display else out

    return _TOKENS.sub(replace, markdown), counts
