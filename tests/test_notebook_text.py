"""The notebooks' prose agrees with the findings their cells compute.

A notebook's markdown may state a result only where the shipped results files back it. For every finding
that :func:`ptzlab.paper.table1.paper_findings` and :func:`ptzlab.paper.fig4.driver.check_findings` compute, a few key phrases
say how prose would state it as holding or as failing; a clause of markdown (a sentence, or a part of one
after "but", a semicolon or a dash) that states it the other way than the computed verdict fails the test.
Counts of rows ("all twelve rows", "13 rows") are checked against ``assets/results/table1.json``.

Claims about the code and the world are computed too: "period P with K octaves" no longer dividing the side
is asked of ``ptzlab.noise.fields.check_periods``; arithmetic such as "16·2⁴ = 256" is redone; a distance "X m
ahead" in the comment of a pose is measured in the notebook's room; shipped weights are attributed to the
command that writes them.

So are claims about what the cells print: a colour named for a plotted line is that line's colour; a stage
said of a live training run is one the run is in (the cell runs at the test budget); "under N minutes"
said of a part of a notebook is backed by a measured time; what notebook 04 says the noise-trained encoder
reads in a motion, and which of two causes notebook 05 names for the goals it misses out of view, agree
with the shipped weights' answers. The markdown above an exercise and its docstring do not state its
solution's key expression, and the no-overlap test is one convention in text, docstring and checker.

The checks run on strings, so the tests at the bottom feed them deliberately wrong sentences and require a
failure: a checker that cannot fail would pass anything.
"""

import json
import re
from pathlib import Path

import pytest

from ptzlab.base.runtime import assets_dir
from ptzlab.noise import fields as noise
from ptzlab.paper import table1
from ptzlab.paper.fig4 import driver as fig4
from ptzlab.paper.results import load_fig4, load_table1

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
NUMBER_WORDS = {
    w: i
    for i, w in enumerate(
        "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen "
        "seventeen eighteen nineteen twenty".split()
    )
}

# (finding text as computed, phrases stating that it holds, phrases stating that it does not); regexes, case-blind
TABLE1_CLAIMS = [
    (
        "fractal noise beats Perlin noise and shapes",
        [r"fractal (noise )?(beats|is ahead of|tops|outscores) perlin"],
        [
            r"fractal (noise )?(does not|doesn't|fails to|did not) beat perlin",
            r"perlin (noise )?(is ahead|beats fractal)",
        ],
    ),
    (
        "all noises beats every single noise",
        [r"all[ -]nois\w* (beats|is above) every single noise"],
        [
            r"all[ -]nois\w* (does not|doesn't|fails to) beat every single noise",
            r"single noise beats all[ -]noise",
        ],
    ),
    (
        "all noises comes within 10 points of natural (rooms) training",
        [r"all[ -]nois\w* comes? (close|within \d+ points) (to|of) natural"],
        [r"all[ -]nois\w* (does not|doesn't|fails to) come (close|within)"],
    ),
    (
        "without non-overlap pairs, non-overlap success collapses (< 20)",
        [
            r"no non-overlap pairs, no .no overlap. answer",
            r"without (no-|non-)overlap pairs,? (non-overlap success )?collapses",
        ],
        [r"without (no-|non-)overlap pairs[^.;]*(still|keeps?) (answers?|says?) .no overlap"],
    ),
    (
        "without the curriculum, fractal's non-overlap success collapses (< 20)",
        [r"without the curriculum,? (fractal's )?non-overlap success collapses"],
        [
            r"without the curriculum,? (fractal's )?non-overlap success (does not|doesn't) collapse",
            r"without the curriculum[^.;]*keeps (its )?non-overlap success",
        ],
    ),
    (
        "with the curriculum, fractal keeps non-overlap success (>= 50)",
        [
            r"with the curriculum,? fractal keeps (its )?non-overlap success(?! less)(?!,? but)",
            r"with the curriculum,? fractal (matches|reaches) the paper's non-overlap",
        ],
        [r"with the curriculum,? fractal (keeps less|does not keep|falls short|loses)"],
    ),
    (
        "Gaussian noise fails (Overlap-IoU more than 10 points below all noises)",
        [r"gaussian noise (fails|is useless)"],
        [r"gaussian noise (does not fail|works|succeeds)"],
    ),
]
FIG4_CLAIMS = [
    (
        "PTZ 2k L=1 success >= 0.86 (paper)",
        [
            r"(ours|our ptz policy|the ptz policy|the shipped ptz policy)[^.;]*reach(es)? (the paper's )?0\.86"
        ],
        [
            r"(ours|our ptz policy|our policies|the shipped ptz policy)[^.;]*(falls?|stays?) (well )?(short|below)"
        ],
    ),
    (
        "PTZ 2k L=1 beats every end-to-end 2k/30k policy",
        [r"ptz[^.;]*beats every (end-to-end )?(2k/30k|30k)", r"beats every end-to-end 2k/30k"],
        [
            r"(only ties|ties|trails|does not beat|doesn't beat|falls behind|loses to)[^.;]*\b30k\b",
            r"\b30k\b[^.;]*(beats|ties|matches) (the )?(shipped )?ptz",
        ],
    ),
    (
        "PTZ 2k L=1 beats every end-to-end 60k policy (paper: 0.86 vs 0.79)",
        [r"ptz[^.;]*beats every (end-to-end )?60k", r"ptz[^.;]*beats (even )?the best 60k"],
        [r"(ties|trails|does not beat|doesn't beat|falls behind|loses to)[^.;]*\b60k\b"],
    ),
    (
        "encoders: all noises >= fractal >= shapes >= Perlin (paper)",
        [
            r"(encoder|ordering|order)[^.;]*all[ -]nois\w* (>=|≥|ahead of) fractal (>=|≥|ahead of) shapes"
        ],
        [r"(encoder|ordering|order) of the paper[^.;]*(does not|doesn't) (hold|reproduce)"],
    ),
    (
        "all noises beats rooms without non-overlap pairs (paper: 0.86 vs 0.63)",
        [r"all[ -]nois\w* (encoder |policy )?beats (the )?rooms"],
        [r"all[ -]nois\w* (encoder |policy )?(does not beat|trails|loses to) (the )?rooms"],
    ),
    (
        "PTZ 2k L=1 success >= 0.80 (this project's target)",
        [
            r"(ours|our ptz policy|the ptz policy|the shipped ptz policy)[^.;]*reach(es)? (the target )?0\.80"
        ],
        [
            r"(ours|our ptz policy|the shipped ptz policy)[^.;]*(misses|falls short of) (the target|0\.80)"
        ],
    ),
    (
        "PTZ 2k L=1's 95% interval lies above those of every end-to-end 2k/30k policy",
        [r"interval[^.;]*(lies )?above (those of )?every (end-to-end )?2k/30k"],
        [r"intervals?[^.;]*overlap[^.;]*\b(2k|30k)\b"],
    ),
    (
        "PTZ at 2k: L=1 >= L=5 >= L=15 (paper)",
        [r"l ?= ?1 (>=|≥) l ?= ?5 (>=|≥) l ?= ?15 (holds|reproduces)"],
        [r"(longer sub-trajectories|l ?= ?(5|15)) (beat|outscore|are better than) l ?= ?1"],
    ),
    (
        "end-to-end L=1: success rises with data, 2k < 30k < 60k (paper)",
        [r"end-to-end l ?= ?1[^.;]*rises with (the )?data"],
        [r"end-to-end l ?= ?1[^.;]*(does not|doesn't) rise with (the )?data"],
    ),
    (
        "end-to-end L=5: success rises with data, 2k < 30k < 60k (paper)",
        [r"end-to-end l ?= ?5[^.;]*rises with (the )?data"],
        [r"end-to-end l ?= ?5[^.;]*(does not|doesn't) rise with (the )?data"],
    ),
    (
        "end-to-end L=15: success rises with data, 2k < 30k < 60k (paper)",
        [r"end-to-end l ?= ?15[^.;]*rises with (the )?data"],
        [r"end-to-end l ?= ?15[^.;]*(does not|doesn't) rise with (the )?data"],
    ),
]
VERDICT = r"\W{0,6}(holds|does not hold|doesn't hold)"


def cells_of(path: Path) -> list[tuple[str, str]]:
    """``(cell_type, source)`` of every cell, in order."""
    return [(c["cell_type"], "".join(c["source"])) for c in json.loads(path.read_text())["cells"]]


def markdown_of(path: Path) -> str:
    return "\n".join(source for kind, source in cells_of(path) if kind == "markdown")


def clauses(text: str) -> list[str]:
    """Sentences, split further at 'but', ';' and dashes, whitespace and markdown emphasis normalised."""
    text = re.sub(r"[*_`]", "", re.sub(r"\s+", " ", text))
    parts = re.split(r"(?<=[.!?])\s+(?=[A-Z(\[])|;|\s—\s|\s–\s|,?\s+but\s+", text)
    return [p.strip() for p in parts if p.strip()]


def table1_verdicts(rows) -> dict:
    """finding -> set of computed 'holds' values over both test domains (True, False, None)."""
    out = {}
    for domain in ("photos", "rooms"):
        if any(r["domain"] == domain for r in rows):
            for f in table1.paper_findings(rows, domain):
                out.setdefault(f["finding"], set()).add(f["holds"])
    return out


def fig4_verdicts(results) -> dict:
    return {f["claim"]: {f["holds"]} for f in fig4.check_findings(results)}


def contradictions(text: str, claims, verdicts: dict) -> list[str]:
    """Clauses of ``text`` that state a finding the other way than its computed verdicts.

    A clause saying it holds contradicts a verdict of False (in any domain); one saying it does not hold
    contradicts a verdict of True. A finding quoted word for word and followed by "holds" / "does not hold"
    counts the same way.
    """
    problems = []
    for finding, pos, neg in claims:
        holds = verdicts.get(finding)
        assert holds is not None, (
            f"the computed findings no longer include {finding!r}: update this test"
        )
        quoted = re.escape(re.sub(r"[*_`]", "", finding)) + VERDICT
        for clause in clauses(text):
            says_no = any(re.search(p, clause, re.I) for p in neg)
            says_yes = not says_no and any(re.search(p, clause, re.I) for p in pos)
            m = re.search(quoted, clause, re.I)
            if m:
                says_no = bool(re.search(r"not|n't", m.group(1), re.I))
                says_yes = not says_no
            if says_yes and False in holds:
                problems.append(f"says {finding!r} holds, computed: it does not ({clause!r})")
            if says_no and True in holds:
                problems.append(f"says {finding!r} does not hold, computed: it holds ({clause!r})")
    return problems


def row_count_errors(text: str, rows) -> list[str]:
    """'N rows' / 'all N rows' in ``text`` where N is neither the number of training sets nor of rows."""
    allowed = {len({r["train"] for r in rows}), len(rows)}
    problems = []
    for m in re.finditer(r"\b(\d+|[a-z]+)\s+(?:table\s*1\s+)?rows\b", text, re.I):
        word = m.group(1).lower()
        n = int(word) if word.isdigit() else NUMBER_WORDS.get(word)
        if n is not None and n > 2 and n not in allowed:
            problems.append(
                f"{m.group(0)!r}: the table has {sorted(allowed)} (training sets, rows)"
            )
    return problems


@pytest.fixture(scope="module")
def rows():
    return load_table1()


@pytest.fixture(scope="module")
def fig4_results():
    return load_fig4(assets_dir() / "results" / "fig4.json")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_markdown_agrees_with_computed_findings(path, rows, fig4_results):
    text = markdown_of(path)
    problems = (
        contradictions(text, TABLE1_CLAIMS, table1_verdicts(rows))
        + contradictions(text, FIG4_CLAIMS, fig4_verdicts(fig4_results))
        + row_count_errors(text, rows)
    )
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


def test_the_claims_cover_every_computed_finding(rows, fig4_results):
    assert set(table1_verdicts(rows)) == {c[0] for c in TABLE1_CLAIMS}
    assert set(fig4_verdicts(fig4_results)) == {c[0] for c in FIG4_CLAIMS}


# ------------------------------------------------------------------ the checker can fail
def test_a_wrong_fig4_sentence_fails():
    verdicts = {
        claim: {False} for claim, _, _ in FIG4_CLAIMS
    }  # made-up verdicts: the checker must use them
    verdicts["PTZ 2k L=1 beats every end-to-end 2k/30k policy"] = {True}
    wrong = (
        "The shipped PTZ policy on 2k transitions beats every 2k end-to-end policy, but it only ties the "
        "best 30k one and trails the best 60k one."
    )
    problems = contradictions(wrong, FIG4_CLAIMS, verdicts)
    assert any("2k/30k" in p for p in problems), problems
    right = "The shipped PTZ policy on 2k transitions beats every end-to-end 2k/30k policy."
    assert not contradictions(right, FIG4_CLAIMS, verdicts)


def test_a_quoted_claim_with_the_wrong_verdict_fails():
    claim = "PTZ 2k L=1 success >= 0.86 (paper)"
    verdicts = {c: {True} for c, _, _ in FIG4_CLAIMS} | {claim: {False}}
    assert contradictions(f"- {claim}: **holds**", FIG4_CLAIMS, verdicts)
    assert not contradictions(f"- {claim}: **does not hold**", FIG4_CLAIMS, verdicts)


def test_a_wrong_table1_sentence_fails(rows):
    verdicts = table1_verdicts(rows)
    assert False in verdicts["fractal noise beats Perlin noise and shapes"], "pick another example"
    assert contradictions(
        "As in the paper, fractal noise beats Perlin noise.", TABLE1_CLAIMS, verdicts
    )
    assert not contradictions(
        "Fractal does not beat Perlin at our budget.", TABLE1_CLAIMS, verdicts
    )
    assert (
        True in verdicts["Gaussian noise fails (Overlap-IoU more than 10 points below all noises)"]
    )
    assert contradictions(
        "Here Gaussian noise works about as well as fractal.", TABLE1_CLAIMS, verdicts
    )


def test_a_wrong_row_count_fails(rows):
    n = len({r["train"] for r in rows})
    assert n != 12
    assert row_count_errors(
        "Written from the shipped table1.json (all twelve rows, 5 passes each).", rows
    )
    assert row_count_errors(f"the table has {n + 1} rows", rows)
    assert not row_count_errors(f"the table has {n} rows", rows)


# ------------------------------------------------------------------ claims about the code and the world
SUPERSCRIPTS = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹", "0123456789")


def notebook(stem: str) -> Path:
    (path,) = [p for p in NOTEBOOKS if p.stem.startswith(stem)]
    return path


def octave_claim_errors(text: str, size: int) -> list[str]:
    """'period P with K octaves' said not to divide the side: ``check_periods`` must refuse K octaves at
    ``size`` and accept K - 1 (K is the first count that fails, as the sentence around it explains)."""
    problems = []
    for m in re.finditer(r"periods?\s*=?\s*(\d+) with (\d+) octaves", text, re.I):
        period, octaves = int(m.group(1)), int(m.group(2))
        try:
            noise.check_periods(size, period, octaves)
            problems.append(
                f"{m.group(0)!r}: works at side {size}, the text says it does not divide"
            )
            continue
        except ValueError:
            pass
        try:
            noise.check_periods(size, period, octaves - 1)
        except ValueError:
            problems.append(f"{m.group(0)!r}: already {octaves - 1} octaves fail at side {size}")
    return problems


def arithmetic_errors(text: str) -> list[str]:
    """'a·b^k = n' (k as superscript digits, or '^k') and 'a·b = n' where the product is not n."""
    problems = []
    for m in re.finditer(r"(\d+)\s*[·*×]\s*(\d+)(?:\^(\d+)|([⁰¹²³⁴⁵⁶⁷⁸⁹]+))?\s*=\s*(\d+)", text):
        a, b, n = int(m.group(1)), int(m.group(2)), int(m.group(5))
        k = int((m.group(3) or m.group(4) or "1").translate(SUPERSCRIPTS))
        if a * b**k != n:
            problems.append(f"{m.group(0)!r}: it is {a * b**k}")
    return problems


def distance_claim_errors(code: str, layout) -> list[str]:
    """A pose literal ``name = np.array([x, y, heading])`` whose comment says 'D m ahead/away': D must be
    the distance to the nearest wall or obstacle straight ahead in ``layout`` (to 0.01 m)."""
    import numpy as np

    from ptzlab.viz.topdown import ray_distances

    problems = []
    for m in re.finditer(r"^\s*\w+ = np\.array\((\[[^\]\n]+\])\)\s*#(.*)$", code, re.M):
        pose = np.array(
            eval(m.group(1), {"__builtins__": {}, "np": np}), dtype=float
        )  # the repo notebook's literal
        ahead = float(ray_distances(layout.walls, pose[:2], [pose[2]])[0])
        for claim in re.finditer(r"(\d+(?:\.\d+)?) m (?:ahead|away)", m.group(2)):
            if abs(float(claim.group(1)) - ahead) > 0.01:
                problems.append(
                    f"{m.group(0).strip()!r}: the nearest surface ahead is {ahead:.2f} m away"
                )
    return problems


def weights_attribution_errors(cells) -> list[str]:
    """A cell naming shipped weights ``assets/weights/ptz_<row>.pt`` says who trains them: never a notebook
    (none writes there), and `python -m ptzlab table1` only for a row of Table 1."""
    problems = []
    for _, source in cells:
        for m in re.finditer(r"assets/weights/ptz_(\w+)\.pt", source):
            if re.search(r"train\w*( it)? in notebook", source, re.I):
                problems.append(
                    f"{m.group(0)}: said to be trained in a notebook; `python -m ptzlab table1` trains it"
                )
            if "python -m ptzlab table1" in source and m.group(1) not in table1.ROWS:
                problems.append(
                    f"{m.group(0)}: {m.group(1)!r} is no row of `python -m ptzlab table1`"
                )
    return problems


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_claims_about_the_code_and_the_world_hold(path):
    from ptzlab.ptz.presets import CLASSROOM
    from ptzlab.world import get_layout

    cells = cells_of(path)
    text = "\n".join(source for _, source in cells)
    problems = (
        octave_claim_errors(markdown_of(path), CLASSROOM.image_size)
        + arithmetic_errors(text)
        + weights_attribution_errors(cells)
    )
    room = re.search(r"get_layout\(\"([\w-]+)\"\)", text)
    if room:
        code = "\n".join(source for kind, source in cells if kind == "code")
        problems += distance_claim_errors(code, get_layout(room.group(1)))
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


def test_the_computed_claims_are_found_where_the_notebooks_make_them():
    """The checks above see the claims they are for (a pattern that matched nothing would pass anything)."""
    explore = markdown_of(notebook("01"))
    assert re.search(r"period \d+ with \d+ octaves", explore) and re.search(
        r"\d+·2[⁰¹²³⁴⁵⁶⁷⁸⁹]+ = \d+", explore
    )
    code = "\n".join(s for k, s in cells_of(notebook("04")) if k == "code")
    assert re.search(r"motion_pose = np\.array\(.*#.*\d m ahead", code)
    assert "assets/weights/ptz_all_noise.pt" in markdown_of(notebook("04"))
    assert any(s.startswith("# EXERCISE constant_guess_loss") for _, s in cells_of(notebook("03")))


def test_wrong_claims_about_the_code_and_the_world_fail():
    from ptzlab.world import get_layout

    assert octave_claim_errors("Try period 16 with 4 octaves (no longer divisible)", 128)  # 4 works
    assert octave_claim_errors("Try period 16 with 6 octaves", 128)  # 5 already fails
    assert not octave_claim_errors("Try period 16 with 5 octaves", 128)
    assert arithmetic_errors("needs 16·2⁴ = 128 cells") and not arithmetic_errors(
        "needs 16·2⁴ = 256 cells"
    )
    assert arithmetic_errors("8·2² = 16") and not arithmetic_errors("8·2² = 32 cells")
    layout = get_layout("train-0")
    wrong = (
        "pose = np.array([2.5, 2.0, -np.pi / 2])    # facing the south wall of train-0, 2 m away"
    )
    assert distance_claim_errors(wrong, layout)
    assert not distance_claim_errors(wrong.replace("2 m away", "0.65 m ahead"), layout)
    said = [("markdown", "(`assets/weights/ptz_all_noise.pt`, trained in notebook 03)")]
    assert weights_attribution_errors(said)
    assert weights_attribution_errors(
        [("markdown", "`assets/weights/ptz_bogus.pt` by `python -m ptzlab table1`")]
    )
    assert not weights_attribution_errors(
        [("markdown", "`assets/weights/ptz_all_noise.pt`, by `python -m ptzlab table1`")]
    )


# ------------------------------------------------------------------ claims about what the cells print
# Each check below computes what a cell shows (the plot's colours, the stage a training call runs, the
# measured times, the shipped encoder's answers, the shipped head's actions) and holds the prose to it.
COLOUR_WORDS = (
    "black",
    "grey",
    "gray",
    "pink",
    "blue",
    "orange",
    "green",
    "red",
    "purple",
    "brown",
    "olive",
    "cyan",
)


def colour_matches(word: str, rgb) -> bool:
    """Does the colour ``word`` name ``rgb``? Either matplotlib's colour of that name or its ``tab:`` one."""
    from matplotlib.colors import to_rgb

    word = {"grey": "gray"}.get(word.lower(), word.lower())
    return any(
        max(abs(a - b) for a, b in zip(to_rgb(name), rgb)) < 1e-3 for name in (word, f"tab:{word}")
    )


def line_colours(fig) -> dict:
    """label -> RGB of every labelled line of a figure's first axes."""
    from matplotlib.colors import to_rgb

    return {line.get_label(): to_rgb(line.get_color()) for line in fig.axes[0].get_lines()}


def label_pattern(label: str) -> str:
    """How prose names a line: 'photos' as any photo word, 'dead_leaves' as 'dead leaves'."""
    return r"\bphoto" if label == "photos" else r"\b" + label.replace("_", "[ _-]") + r"\b"


def colour_claim_errors(text: str, colours: dict) -> list[str]:
    """Clauses that give a plotted line (named by its label) a colour other than its own: each colour word
    belongs to the line named last before it in the clause."""
    problems = []
    for clause in clauses(text):
        for m in re.finditer(r"\b(" + "|".join(COLOUR_WORDS) + r")\b", clause, re.I):
            named = [
                (n.start(), label)
                for label in colours
                for n in re.finditer(label_pattern(label), clause[: m.start()], re.I)
            ]
            if not named:
                continue
            label = max(named)[1]
            if not colour_matches(m.group(1), colours[label]):
                problems.append(
                    f"{clause!r}: the {label} line is drawn in {colours[label]}, not {m.group(1)}"
                )
    return problems


def spectra_colours() -> dict:
    """The line colours of notebook 01's spectra cell, from ``plot_power_spectra`` on its batch names."""
    import matplotlib.pyplot as plt
    import numpy as np

    from ptzlab.viz.noise_explorer import plot_power_spectra

    cells = cells_of(notebook("01"))
    (code,) = [s for k, s in cells if k == "code" and "plot_power_spectra(images=batches)" in s]
    assert "for kind in KINDS" in code and "batches['photos']" in code, "update spectra_colours"
    rng = np.random.default_rng(0)
    labels = list(noise.KINDS) + ["photos"]
    fig = plot_power_spectra(
        images={k: rng.integers(0, 256, (2, 32, 32, 3), dtype=np.uint8) for k in labels}
    )
    colours = {k: v for k, v in line_colours(fig).items() if k in labels}
    plt.close(fig)
    return colours


def spectra_texts() -> dict:
    """The prose about notebook 01's spectra: the markdown cell before the plot and docs/teaching.md's sentence."""
    cells = cells_of(notebook("01"))
    i = next(
        i for i, (k, s) in enumerate(cells) if k == "code" and "plot_power_spectra(images=" in s
    )
    md = next(s for k, s in reversed(cells[:i]) if k == "markdown")
    teaching = (Path(__file__).resolve().parents[1] / "docs" / "teaching.md").read_text()
    return {
        "01_noise, the spectra cell": md,
        "docs/teaching.md": " ".join(c for c in clauses(teaching) if "spectra" in c.lower()),
    }


def test_colours_named_in_the_text_are_the_plots():
    colours = spectra_colours()
    assert len(set(colours.values())) == len(colours), f"two lines share a colour: {colours}"
    problems = [
        f"{where}: {p}"
        for where, text in spectra_texts().items()
        for p in colour_claim_errors(text, colours)
    ]
    assert not problems, "\n".join(problems)


STAGE_CLAIM = re.compile(
    r"(?:that is|this is|it is|is in|runs in|trains in|counts as|shows|throughout)\s+"
    r"`?stage[ =](\d)`?|`stage=(\d)`",
    re.I,
)


def stage_claim_errors(text: str, stages: set) -> list[str]:
    """'that is stage N', 'counts as stage N', '`stage=N`' in ``text`` where the run was never in stage N."""
    problems = []
    for m in STAGE_CLAIM.finditer(re.sub(r"\s+", " ", text)):
        n = int(m.group(1) or m.group(2))
        if n not in stages:
            problems.append(f"{m.group(0)!r}: the run is in stage {sorted(stages)} only")
    return problems


def section_before(cells, i: int) -> str:
    """The markdown from the last '## ' heading before cell ``i`` up to it."""
    texts = []
    for kind, source in reversed(cells[:i]):
        if kind != "markdown":
            continue
        heads = [m.start() for m in re.finditer(r"^## ", source, re.M)]
        texts.insert(0, source[heads[-1] :] if heads else source)
        if heads:
            break
    return "\n".join(texts)


def live_run_stages(cells) -> list[tuple[int, set]]:
    """(cell index, stages) of every code cell that assigns ``train_ptz(...)``: the cell runs (test budget,
    random images in place of the notebook's data set) and the stages come from its runs' histories."""
    import numpy as np

    from ptzlab.base.runtime import budget
    from ptzlab.ptz.presets import CLASSROOM

    out = []
    for i, (kind, source) in enumerate(cells):
        if kind != "code" or not re.search(r"^\w+ = train_ptz\(", source, re.M):
            continue
        images = np.random.default_rng(0).integers(
            0, 256, (16, CLASSROOM.image_size, CLASSROOM.image_size, 3), dtype=np.uint8
        )
        space = {
            "noise": images,
            "fractal": images,
            "C": CLASSROOM.crop_size,
            "S": CLASSROOM.image_size,
            "preset": CLASSROOM,
            "budget": budget,
        }
        exec(source, space)  # the repository's own notebook cell
        runs = [v for v in space.values() if hasattr(v, "history") and hasattr(v, "switch_step")]
        assert runs, f"cell {i} made no training run"
        out.append(
            (i, {int(s) for r in runs for s in r.history["stage"]} | {int(r.stage) for r in runs})
        )
    return out


@pytest.mark.parametrize("stem", ["02", "03"])
def test_the_stage_named_is_the_stage_the_call_runs(stem):
    cells = cells_of(notebook(stem))
    runs = live_run_stages(cells)
    assert runs, "no live training call found"
    problems = [
        p for i, stages in runs for p in stage_claim_errors(section_before(cells, i), stages)
    ]
    assert not problems, "\n".join(problems)


PART_TIME = re.compile(r"\bunder (\d+|a|one|two|three|four|five|ten)\s+(seconds?|minutes?)", re.I)


def part_time_errors(cells, times: dict) -> list[str]:
    """'under N seconds|minutes' said of a part of a notebook (any markdown after the introduction, whose
    whole-notebook time tests/test_notebook_timings.py checks). Only the whole notebook is measured, so a
    part's bound is backed only when it is at least the notebook's longest measured time."""
    words = {"a": 1, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "ten": 10}
    longest = max(times.values(), default=None)
    problems = []
    for source in [s for k, s in cells if k == "markdown"][1:]:
        for m in PART_TIME.finditer(re.sub(r"\s+", " ", source)):
            n = int(m.group(1)) if m.group(1).isdigit() else words[m.group(1).lower()]
            bound = n * (60.0 if m.group(2).lower().startswith("minute") else 1.0)
            if longest is None or bound < longest:
                problems.append(
                    f"{m.group(0)!r}: no measurement backs it (the whole notebook: "
                    f"{'unmeasured' if longest is None else f'{longest:.0f} s'})"
                )
    return problems


def measured_times(stem: str) -> dict:
    """{'alone': s, 'beside_itself': s}: the latest full-budget records of ``bench notebooks``."""
    out = {}
    for line in (assets_dir() / "results" / "benchmarks.jsonl").read_text().splitlines():
        rec = json.loads(line) if line.strip() else {}
        for kind in ("alone", "beside_itself"):
            if rec.get("name") == f"notebooks/{stem}/{kind}" and rec.get("budget") == "full":
                out[kind] = float(rec["value"])
    return out


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_times_said_of_a_part_are_measured(path):
    problems = part_time_errors(cells_of(path), measured_times(path.stem))
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


# what notebook 04 says the noise-trained encoder reads in the motions it prints
MOTION_CLAIMS = [
    (
        "the all-noise encoder reads the forward step as a centre zoom",
        [
            r"reads the (forward )?step as a (centre )?zoom",
            r"speaks the language of the agent's actions",
        ],
        [
            r"(forward )?step as neither",
            r"not (yet )?(the |a )?(forward )?step as a (centre )?zoom",
        ],
    ),
    (
        "the all-noise encoder reads both turns as sideways pans",
        [
            r"reads (both |the )?turns?( here)? as (sideways )?pans?",
            r"speaks the language of the agent's actions",
        ],
        [r"turns?( here)? as neither", r"not (the |a )?turns? as (a )?(sideways )?pans?"],
    ),
]
AGREES = 0.1  # an answer within this of the geometry's (p, t, z), in each coordinate, reads the motion as it is


def motion_verdicts(cells) -> dict:
    """Notebook 04's motion cell redone: the shipped all-noise encoder against the geometry for its pose."""
    import numpy as np

    from ptzlab.ptz.models import load_encoder
    from ptzlab.viz.ptz_motion import encoder_ptz, expected_ptz
    from ptzlab.world import get_layout, make_env

    code = "\n".join(s for k, s in cells if k == "code")
    room, size, seed = re.search(
        r'make_env\("([\w-]+)", image_size=(\d+), seed=(\d+)\)', code
    ).groups()
    pose = np.array(
        eval(
            re.search(r"^motion_pose = np\.array\((\[[^\]\n]+\])\)", code, re.M).group(1),
            {"__builtins__": {}, "np": np},
        ),
        dtype=float,
    )  # the repo notebook's literal
    assert "encoder_ptz(encoder, before, after)" in code, "update motion_verdicts"
    layout, env = get_layout(room), make_env(room, image_size=int(size), seed=int(seed))
    encoder = load_encoder(assets_dir() / "weights" / "ptz_all_noise.pt")
    agrees = {}
    for action, name in [(1, "forward"), (2, "turn_left"), (3, "turn_right")]:
        before = env.set_pose(pose)
        after, _, _, _, info = env.step(action)
        answer, geometry = (
            encoder_ptz(encoder, before, after),
            expected_ptz(layout, pose, info["pose"]),
        )
        agrees[name] = bool(
            np.max(np.abs(np.asarray(answer, float).reshape(-1) - geometry)) <= AGREES
        )
    return {
        MOTION_CLAIMS[0][0]: {agrees["forward"]},
        MOTION_CLAIMS[1][0]: {agrees["turn_left"] and agrees["turn_right"]},
    }


def test_what_the_encoder_reads_in_a_motion_is_what_it_answers():
    if not (assets_dir() / "weights" / "ptz_all_noise.pt").exists():
        pytest.skip("no shipped all-noise encoder")
    cells = cells_of(notebook("04"))
    problems = contradictions(markdown_of(notebook("04")), MOTION_CLAIMS, motion_verdicts(cells))
    assert not problems, "\n".join(problems)


# notebook 05: why out-of-view goals are missed, the encoder's answers or the head that acts on them
CAUSE_CLAIMS = [
    (
        "out-of-view goals are missed by the head, not for the encoder's answers",
        [
            r"encoder is not what fails",
            r"^the head is\W",
            r"head[^.;]*never saw (that answer|.?no overlap.?)",
        ],
        [
            r"encoder's answers[^.;]*(are not|aren't) (a )?clean .?no overlap",
            r"(because|since) (of )?the encoder's answers",
            r"the encoder is (the cause|what fails)",
        ],
    ),
]
SAME_ACTIONS = 0.1  # the head acts alike on two inputs when its action distributions differ by at most this (TV)


def cause_verdicts(cells) -> dict:
    """Notebook 05's section 9 redone at full size, from the shipped encoder and L=1 head: the share of the
    encoder's answers for out-of-view frame pairs within 10 px of (0, 0), and how differently the head acts
    on them than on an exact (0, 0, 0). Both small: the head, not the encoder, decides what happens."""
    import numpy as np
    import torch

    from ptzlab.navigation.policy import NO_ACTION, load_policy
    from ptzlab.navigation.search_pairs import SearchPool, SearchSettings, draw_search_pool
    from ptzlab.navigation.training import search_pool_features
    from ptzlab.ptz.models import load_encoder
    from ptzlab.world.explore import load_exploration

    code = "\n".join(s for k, s in cells if k == "code")
    assert (
        'draw_search_pool(data["train"], SearchSettings(share=0.3, pool=budget(512, 32)), max_len=1, seed=0)'
        in code
    )
    assert "* 64 < 10" in code and '2k_ptz_lstm_1.pt"' in code, "update cause_verdicts"
    data = load_exploration("2k", build=True)
    encoder = load_encoder(assets_dir() / "weights" / "ptz_all_noise.pt")
    head = load_policy(assets_dir() / "weights" / "policies" / "2k_ptz_lstm_1.pt", encoder=encoder)
    items = draw_search_pool(data["train"], SearchSettings(share=0.3, pool=512), max_len=1, seed=0)
    pool = SearchPool(items, data["train"]["actions"], "turn_left", "cpu")
    answers = search_pool_features(
        encoder, torch.from_numpy(np.array(data["train"]["frames"])), pool, device="cpu"
    )[:, 0]

    def actions(ptz):
        with torch.no_grad():
            logits, _ = head.core(ptz[:, None].float(), torch.full((len(ptz), 1), NO_ACTION))
        return torch.softmax(logits[:, 0], -1).mean(0).numpy()

    near = float((torch.hypot(answers[:, 0], answers[:, 1]) * 64 < 10).float().mean())
    apart = 0.5 * float(np.abs(actions(torch.zeros(1, 3)) - actions(answers)).sum())
    return {CAUSE_CLAIMS[0][0]: {near >= 0.5 and apart <= SAME_ACTIONS}}


def test_the_cause_named_is_the_one_the_shipped_numbers_show():
    if not (assets_dir() / "weights" / "policies" / "2k_ptz_lstm_1.pt").exists():
        pytest.skip("no shipped L=1 head")
    cells = cells_of(notebook("05"))
    problems = contradictions(markdown_of(notebook("05")), CAUSE_CLAIMS, cause_verdicts(cells))
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------ exercises ask, the text does not answer
# exercise -> (a key expression of its solution, whitespace-free, as the solution code spells it; regexes that
# would state that expression in prose, LaTeX or code). The markdown above an exercise and its docstring
# contain none of them, nor any line of the solution.
EXERCISE_KEYS = {
    "perlin_octave": ("np.floor(pos)", [r"\bnp\.floor\b", r"\bnp\.minimum\b"]),
    "to_grey_levels": ("np.clip(field,0.0,1.0)*255.0", [r"\bnp\.clip\(", r"astype\(\s*np\.uint8"]),
    "fractal_sum": ("enumerate(angle_grids)", [r"\benumerate\(", r"\bsum\(\s*persistence\s*\*\*"]),
    "ptz_label": (
        "label[~inside]=0.0",
        [r"label\[~", r"\(\s*goal\[:,\s*0\]\s*\+\s*goal\[:,\s*2\]\s*\)"],
    ),
    "box_iou": (
        "a[:,2]**2+b[:,2]**2-inter",
        [r"z_?a\^?2\s*\+\s*z_?b\^?2\s*-", r"a\[:,\s*2\]\s*\*\*\s*2", r"clip\(\s*hi\s*-\s*lo"],
    ),
    "says_no_overlap": (
        "np.hypot(pred[:,0]*crop_size,pred[:,1]*crop_size)<=",
        [r"\bnp\.hypot\b", r"hypot\(\s*pred"],
    ),
    "constant_guess_loss": ("np.median", [r"\bmedian"]),
    "overlap_probability": (
        "notnonoverlapor(curriculumandstage==1)",
        [
            r"overlap probability (of |= ?)?1\b",
            r"\(probability 1/3\)",
            r"\b1(\.0)? for overlap pairs only",
            r"without the curriculum[^.;]*in stage 2 from",
            r"not nonoverlap or",
        ],
    ),
    "should_switch": ("min(max(shares),1.0)", [r"min\(\s*max\(", r"plateau\s+or\s+spent"]),
    "ray_distance": (
        "cross(q,e)/denom",
        [r"cross\(\s*q\s*,\s*e\s*\)", r"\bt\s*=\s*\(?\s*\(\s*A\s*-\s*O\s*\)"],
    ),
    "motion_ptz": (
        "(after[2]-before[2]+np.pi)%(2*np.pi)-np.pi",
        [r"\+\s*(np\.)?\\?pi\s*\)\s*(%|\\bmod\b)", r"%\s*\(\s*2\s*\*\s*(np\.)?pi"],
    ),
    "rule_actions": (
        "np.hypot(p,t)<=no_overlap",
        [r"hypot\(\s*p\s*,\s*t\s*\)", r"sqrt\(\s*p\^?2\s*\+\s*t\^?2\s*\)\s*<"],
    ),
    "wilson_interval": (
        "(p+z*z/(2*trials))/denom",
        [
            r"frac\{z\^2\}\{2n\}",
            r"z\^2\s*/\s*\(?2\s*n",
            r"frac\{z\^2\}\{4n\^2\}",
            r"z\^2\s*/\s*\(?4\s*n\^?2",
            r"z\s*\*\s*z\s*/\s*\(?\s*2",
        ],
    ),
}


def squeeze(text: str) -> str:
    return re.sub(r"[\s`]+", "", text)


def exercise_parts(cells):
    """(name, solution code, docstring, the markdown above it) of every exercise cell."""
    import ast

    out = []
    for i, (kind, source) in enumerate(cells):
        m = re.match(r"# EXERCISE (\w+)", source) if kind == "code" else None
        if not m:
            continue
        solution = source.split("### BEGIN SOLUTION", 1)[1].split("### END SOLUTION", 1)[0]
        (fn,) = [
            n
            for n in ast.walk(ast.parse(source))
            if isinstance(n, ast.FunctionDef) and n.name == m.group(1)
        ]
        above = "\n".join(s for k, s in cells[:i] if k == "markdown")
        out.append((m.group(1), solution, ast.get_docstring(fn) or "", above))
    return out


def key_expression_errors(name: str, solution: str, docstring: str, above: str) -> list[str]:
    """The markdown above an exercise or its docstring stating its key expression (:data:`EXERCISE_KEYS`) or
    copying a line of its solution."""
    key, patterns = EXERCISE_KEYS[name]
    problems = (
        []
        if key in squeeze(solution)
        else [f"{name}'s solution does not contain {key!r}: update EXERCISE_KEYS"]
    )
    for where, text in (("the markdown above", above), ("the docstring", docstring)):
        problems += [
            f"{where} of {name} states its key expression: {p!r}"
            for p in patterns
            if re.search(p, text, re.I)
        ]
        lines = [
            re.sub(r"^return", "", squeeze(line.split("#")[0])) for line in solution.splitlines()
        ]
        problems += [
            f"{where} of {name} copies a line of its solution: {line!r}"
            for line in lines
            if len(line) >= 16 and line in squeeze(text)
        ]
    return problems


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_exercise_is_answered_above_it_or_in_its_docstring(path):
    problems = [
        p for parts in exercise_parts(cells_of(path)) for p in key_expression_errors(*parts)
    ]
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


def test_every_exercise_has_a_key_expression():
    from ptzlab.exercises import exercises

    assert set(EXERCISE_KEYS) == {e.name for e in exercises()}
    assert {name for path in NOTEBOOKS for name, *_ in exercise_parts(cells_of(path))} == set(
        EXERCISE_KEYS
    )


# ------------------------------------------------------------------ one no-overlap convention
# ptzlab.ptz.metrics (DESIGN.md's metric): a centre *within* the tolerance of (0, 0), the circle included. The two
# exercises that test it say so in the same words in their text and docstring, and their checkers agree.
WITHIN = re.compile(r"within [^.;]*?of \$?\(0, 0\)\$? \(Euclidean, the circle included\)")
STRICT = re.compile(
    r"<(?!=)\s*(no_overlap|the tolerance|tol)\b|\bless than\b|\bat most\b|\bstrictly\b", re.I
)


def convention_errors(text: str) -> list[str]:
    flat = re.sub(r"[\s`]+", " ", text)
    problems = (
        []
        if WITHIN.search(flat)
        else ["does not say 'within ... of (0, 0) (Euclidean, the circle included)'"]
    )
    problems += [f"states another comparison: {m.group(0)!r}" for m in STRICT.finditer(flat)]
    return problems


@pytest.mark.parametrize("name", ["says_no_overlap", "rule_actions"])
def test_no_overlap_is_one_convention_in_text_docstring_and_checker(name):
    import numpy as np

    from ptzlab.exercises import reference
    from ptzlab.navigation.rules import PTZRule
    from ptzlab.ptz.metrics import nonoverlap_success, tolerance_px

    (path,) = [p for p in NOTEBOOKS if any(n == name for n, *_ in exercise_parts(cells_of(p)))]
    cells = cells_of(path)
    i = next(
        i for i, (k, s) in enumerate(cells) if k == "code" and s.startswith(f"# EXERCISE {name}")
    )
    own_markdown = next(s for k, s in reversed(cells[:i]) if k == "markdown")
    ((_, _, docstring, _),) = [p for p in exercise_parts(cells) if p[0] == name]
    problems = [
        f"{where}: {p}"
        for where, text in (("text", own_markdown), ("docstring", docstring))
        for p in convention_errors(text)
    ]
    c = 64
    tol = tolerance_px(c) / c
    on_circle, outside = (
        np.array([[tol, 0.0, 0.5], [0.0, tol, 0.0]]),
        np.array([[tol * 1.001, 0.0, 0.5]]),
    )
    if nonoverlap_success(on_circle, np.zeros((2, 3)), c) != 1.0:
        problems.append("ptzlab.ptz.metrics does not count the circle itself")
    if name == "says_no_overlap":
        said = reference(name)(np.r_[on_circle, outside], c)
    else:  # the rules turn left for "no overlap" and for a goal left of the band alike: search forward to see which
        rule = PTZRule(no_overlap_px=tol * c, crop_size=c, search_forward=1.0)
        said = rule.actions(np.r_[on_circle, outside]) == 1
    said = [bool(v) for v in said]
    if said != [True, True, False]:
        problems.append(
            f"the checker's reference answers {said} for two centres on the circle and one outside"
        )
    assert not problems, f"{name}:\n" + "\n".join(problems)


# ------------------------------------------------------------------ these checkers can fail, and see their claims
def test_wrong_claims_about_what_the_cells_print_fail():
    colours = {
        "photos": (0.498, 0.498, 0.498),
        "tiled": (0.890, 0.467, 0.761),
    }  # matplotlib's cycle: tab:gray, tab:pink
    assert colour_claim_errors(
        "The real photographs (windows of the scikit-image photos, in pink) lie between.", colours
    )
    assert not colour_claim_errors(
        "The photos (in grey) lie between; tiled noise is pink.", colours
    )
    assert stage_claim_errors("on overlap pairs only (that is stage 1 of the curriculum)", {2})
    assert stage_claim_errors("its progress bar shows `stage=1`", {2})
    assert not stage_claim_errors("what stage 1 trains on; the bar shows `stage=2`", {2})
    cells = [
        ("markdown", "# intro, runs in under 5 minutes"),
        ("markdown", "700 steps (under a minute each)"),
    ]
    assert part_time_errors(cells, {"alone": 171.0, "beside_itself": 274.0})
    assert not part_time_errors(
        cells[:1] + [("markdown", "a few steps under the test flag")], {"alone": 171.0}
    )
    said = "The PTZ encoder therefore already speaks the language of the agent's actions."
    assert contradictions(
        said, MOTION_CLAIMS, {MOTION_CLAIMS[0][0]: {False}, MOTION_CLAIMS[1][0]: {True}}
    )
    assert not contradictions(
        "It reads the turns here as sideways pans, but the forward step as neither.",
        MOTION_CLAIMS,
        {MOTION_CLAIMS[0][0]: {False}, MOTION_CLAIMS[1][0]: {True}},
    )
    wrong = (
        'the encoder\'s answers for a goal that is out of view are not a clean "no overlap", so the head does '
        "not know when to keep turning."
    )
    assert contradictions(wrong, CAUSE_CLAIMS, {CAUSE_CLAIMS[0][0]: {True}})
    assert not contradictions(wrong, CAUSE_CLAIMS, {CAUSE_CLAIMS[0][0]: {False}})
    assert key_expression_errors(
        "wilson_interval",
        "centre = (p + z * z / (2 * trials)) / denom",
        "",
        r"$$\frac{\hat p + \frac{z^2}{2n}}{1 + \frac{z^2}{n}}$$",
    )
    assert key_expression_errors(
        "overlap_probability",
        "if not nonoverlap or (curriculum and stage == 1):",
        "1.0 for overlap pairs only, else the protocol's 2/3.",
        "",
    )
    assert key_expression_errors(
        "constant_guess_loss",
        "x = np.median(labels, axis=0)\nreturn float(np.abs(labels - x).mean())",
        "Returns float(np.abs(labels - x).mean())",
        "",
    )
    assert key_expression_errors(
        "constant_guess_loss", "return np.median(x)", "", "that guess is the median label"
    )
    assert not key_expression_errors(
        "constant_guess_loss", "return np.median(x)", "Which constant?", ""
    )
    cells = [
        ("markdown", "Which constant minimises it?"),
        (
            "code",
            "# EXERCISE constant_guess_loss\n"
            'def constant_guess_loss(x):\n    """The best constant."""\n    ### BEGIN SOLUTION\n'
            "    return np.median(x)\n    ### END SOLUTION\n",
        ),
        ("markdown", "The median, as you found."),
    ]
    assert not [p for parts in exercise_parts(cells) for p in key_expression_errors(*parts)]
    assert convention_errors(
        "True where the centre is at most the tolerance (Euclidean) from (0, 0)."
    )
    assert convention_errors("An answer with sqrt(p^2 + t^2) < no_overlap means no overlap.")
    assert not convention_errors(
        "lies within `no_overlap` of $(0, 0)$\n(Euclidean, the circle included) means"
    )


def test_the_checks_of_printed_results_see_the_claims_they_are_for():
    assert any(
        re.search(r"\bphoto", c) and re.search(r"\bblack\b", c)
        for c in clauses(spectra_texts()["01_noise, the spectra cell"])
    )
    assert STAGE_CLAIM.search(
        re.sub(
            r"\s+",
            " ",
            section_before(
                cells_of(notebook("02")), live_run_stages(cells_of(notebook("02")))[0][0]
            ),
        )
    )
    for claims, stem in ((MOTION_CLAIMS, "04"), (CAUSE_CLAIMS, "05")):
        text = clauses(markdown_of(notebook(stem)))
        for _, pos, neg in claims:
            assert any(re.search(p, c, re.I) for p in pos + neg for c in text), (
                f"{stem}: no clause makes {pos[0]!r}"
            )
