"""The notebooks' prose agrees with the findings their cells compute.

A notebook's markdown may state a result only where the shipped results files back it. For every finding
that :func:`ptzlab.table1.paper_findings` and :func:`ptzlab.fig4.check_findings` compute, a few key phrases
say how prose would state it as holding or as failing; a clause of markdown (a sentence, or a part of one
after "but", a semicolon or a dash) that states it the other way than the computed verdict fails the test.
Counts of rows ("all twelve rows", "13 rows") are checked against ``assets/results/table1.json``.

Claims about the code and the world are computed too: "period P with K octaves" no longer dividing the side
is asked of ``ptzlab.noise.check_periods``; arithmetic such as "16·2⁴ = 256" is redone; a distance "X m
ahead" in the comment of a pose is measured in the notebook's room; shipped weights are attributed to the
command that writes them; and the markdown that states an exercise does not name its answer.

The checks run on strings, so the tests at the bottom feed them deliberately wrong sentences and require a
failure: a checker that cannot fail would pass anything.
"""
import json
import re
from pathlib import Path

import pytest

from ptzlab import fig4, noise, table1
from ptzlab.results import load_fig4, load_table1
from ptzlab.runtime import assets_dir

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
NUMBER_WORDS = {w: i for i, w in enumerate(
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen "
    "seventeen eighteen nineteen twenty".split())}

# (finding text as computed, phrases stating that it holds, phrases stating that it does not); regexes, case-blind
TABLE1_CLAIMS = [
    ("fractal noise beats Perlin noise and shapes",
     [r"fractal (noise )?(beats|is ahead of|tops|outscores) perlin"],
     [r"fractal (noise )?(does not|doesn't|fails to|did not) beat perlin", r"perlin (noise )?(is ahead|beats fractal)"]),
    ("all noises beats every single noise",
     [r"all[ -]nois\w* (beats|is above) every single noise"],
     [r"all[ -]nois\w* (does not|doesn't|fails to) beat every single noise", r"single noise beats all[ -]noise"]),
    ("all noises comes within 10 points of natural (rooms) training",
     [r"all[ -]nois\w* comes? (close|within \d+ points) (to|of) natural"],
     [r"all[ -]nois\w* (does not|doesn't|fails to) come (close|within)"]),
    ("without non-overlap pairs, non-overlap success collapses (< 20)",
     [r"no non-overlap pairs, no .no overlap. answer", r"without (no-|non-)overlap pairs,? (non-overlap success )?collapses"],
     [r"without (no-|non-)overlap pairs[^.;]*(still|keeps?) (answers?|says?) .no overlap"]),
    ("without the curriculum, fractal's non-overlap success collapses (< 20)",
     [r"without the curriculum,? (fractal's )?non-overlap success collapses"],
     [r"without the curriculum,? (fractal's )?non-overlap success (does not|doesn't) collapse",
      r"without the curriculum[^.;]*keeps (its )?non-overlap success"]),
    ("with the curriculum, fractal keeps non-overlap success (>= 50)",
     [r"with the curriculum,? fractal keeps (its )?non-overlap success(?! less)(?!,? but)",
      r"with the curriculum,? fractal (matches|reaches) the paper's non-overlap"],
     [r"with the curriculum,? fractal (keeps less|does not keep|falls short|loses)"]),
    ("Gaussian noise fails (Overlap-IoU more than 10 points below all noises)",
     [r"gaussian noise (fails|is useless)"],
     [r"gaussian noise (does not fail|works|succeeds)"]),
]
FIG4_CLAIMS = [
    ("PTZ 2k L=1 success >= 0.86 (paper)",
     [r"(ours|our ptz policy|the ptz policy|the shipped ptz policy)[^.;]*reach(es)? (the paper's )?0\.86"],
     [r"(ours|our ptz policy|our policies|the shipped ptz policy)[^.;]*(falls?|stays?) (well )?(short|below)"]),
    ("PTZ 2k L=1 beats every end-to-end 2k/30k policy",
     [r"ptz[^.;]*beats every (end-to-end )?(2k/30k|30k)", r"beats every end-to-end 2k/30k"],
     [r"(only ties|ties|trails|does not beat|doesn't beat|falls behind|loses to)[^.;]*\b30k\b",
      r"\b30k\b[^.;]*(beats|ties|matches) (the )?(shipped )?ptz"]),
    ("PTZ 2k L=1 beats every end-to-end 60k policy (paper: 0.86 vs 0.79)",
     [r"ptz[^.;]*beats every (end-to-end )?60k", r"ptz[^.;]*beats (even )?the best 60k"],
     [r"(ties|trails|does not beat|doesn't beat|falls behind|loses to)[^.;]*\b60k\b"]),
    ("encoders: all noises >= fractal >= shapes >= Perlin (paper)",
     [r"(encoder|ordering|order)[^.;]*all[ -]nois\w* (>=|≥|ahead of) fractal (>=|≥|ahead of) shapes"],
     [r"(encoder|ordering|order) of the paper[^.;]*(does not|doesn't) (hold|reproduce)"]),
    ("all noises beats rooms without non-overlap pairs (paper: 0.86 vs 0.63)",
     [r"all[ -]nois\w* (encoder |policy )?beats (the )?rooms"],
     [r"all[ -]nois\w* (encoder |policy )?(does not beat|trails|loses to) (the )?rooms"]),
    ("PTZ 2k L=1 success >= 0.80 (this project's target)",
     [r"(ours|our ptz policy|the ptz policy|the shipped ptz policy)[^.;]*reach(es)? (the target )?0\.80"],
     [r"(ours|our ptz policy|the shipped ptz policy)[^.;]*(misses|falls short of) (the target|0\.80)"]),
    ("PTZ 2k L=1's 95% interval lies above those of every end-to-end 2k/30k policy",
     [r"interval[^.;]*(lies )?above (those of )?every (end-to-end )?2k/30k"],
     [r"intervals?[^.;]*overlap[^.;]*\b(2k|30k)\b"]),
    ("PTZ at 2k: L=1 >= L=5 >= L=15 (paper)",
     [r"l ?= ?1 (>=|≥) l ?= ?5 (>=|≥) l ?= ?15 (holds|reproduces)"],
     [r"(longer sub-trajectories|l ?= ?(5|15)) (beat|outscore|are better than) l ?= ?1"]),
    ("end-to-end L=1: success rises with data, 2k < 30k < 60k (paper)",
     [r"end-to-end l ?= ?1[^.;]*rises with (the )?data"],
     [r"end-to-end l ?= ?1[^.;]*(does not|doesn't) rise with (the )?data"]),
    ("end-to-end L=5: success rises with data, 2k < 30k < 60k (paper)",
     [r"end-to-end l ?= ?5[^.;]*rises with (the )?data"],
     [r"end-to-end l ?= ?5[^.;]*(does not|doesn't) rise with (the )?data"]),
    ("end-to-end L=15: success rises with data, 2k < 30k < 60k (paper)",
     [r"end-to-end l ?= ?15[^.;]*rises with (the )?data"],
     [r"end-to-end l ?= ?15[^.;]*(does not|doesn't) rise with (the )?data"]),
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
        assert holds is not None, f"the computed findings no longer include {finding!r}: update this test"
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
            problems.append(f"{m.group(0)!r}: the table has {sorted(allowed)} (training sets, rows)")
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
    problems = (contradictions(text, TABLE1_CLAIMS, table1_verdicts(rows))
                + contradictions(text, FIG4_CLAIMS, fig4_verdicts(fig4_results))
                + row_count_errors(text, rows))
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


def test_the_claims_cover_every_computed_finding(rows, fig4_results):
    assert set(table1_verdicts(rows)) == {c[0] for c in TABLE1_CLAIMS}
    assert set(fig4_verdicts(fig4_results)) == {c[0] for c in FIG4_CLAIMS}


# ------------------------------------------------------------------ the checker can fail
def test_a_wrong_fig4_sentence_fails():
    verdicts = {claim: {False} for claim, _, _ in FIG4_CLAIMS}  # made-up verdicts: the checker must use them
    verdicts["PTZ 2k L=1 beats every end-to-end 2k/30k policy"] = {True}
    wrong = ("The shipped PTZ policy on 2k transitions beats every 2k end-to-end policy, but it only ties the "
             "best 30k one and trails the best 60k one.")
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
    assert contradictions("As in the paper, fractal noise beats Perlin noise.", TABLE1_CLAIMS, verdicts)
    assert not contradictions("Fractal does not beat Perlin at our budget.", TABLE1_CLAIMS, verdicts)
    assert True in verdicts["Gaussian noise fails (Overlap-IoU more than 10 points below all noises)"]
    assert contradictions("Here Gaussian noise works about as well as fractal.", TABLE1_CLAIMS, verdicts)


def test_a_wrong_row_count_fails(rows):
    n = len({r["train"] for r in rows})
    assert n != 12
    assert row_count_errors("Written from the shipped table1.json (all twelve rows, 5 passes each).", rows)
    assert row_count_errors(f"the table has {n + 1} rows", rows)
    assert not row_count_errors(f"the table has {n} rows", rows)


# ------------------------------------------------------------------ claims about the code and the world
SUPERSCRIPTS = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹", "0123456789")
# exercise -> (words of its reference solution that answer it, regexes a statement must not contain)
EXERCISE_ANSWERS = {
    "constant_guess_loss": ("np.median", [r"\bmedian"]),
}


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
            problems.append(f"{m.group(0)!r}: works at side {size}, the text says it does not divide")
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
        pose = np.array(eval(m.group(1), {"__builtins__": {}, "np": np}), dtype=float)   # the repo notebook's literal
        ahead = float(ray_distances(layout.walls, pose[:2], [pose[2]])[0])
        for claim in re.finditer(r"(\d+(?:\.\d+)?) m (?:ahead|away)", m.group(2)):
            if abs(float(claim.group(1)) - ahead) > 0.01:
                problems.append(f"{m.group(0).strip()!r}: the nearest surface ahead is {ahead:.2f} m away")
    return problems


def weights_attribution_errors(cells) -> list[str]:
    """A cell naming shipped weights ``assets/weights/ptz_<row>.pt`` says who trains them: never a notebook
    (none writes there), and `python -m ptzlab table1` only for a row of Table 1."""
    problems = []
    for _, source in cells:
        for m in re.finditer(r"assets/weights/ptz_(\w+)\.pt", source):
            if re.search(r"train\w*( it)? in notebook", source, re.I):
                problems.append(f"{m.group(0)}: said to be trained in a notebook; `python -m ptzlab table1` trains it")
            if "python -m ptzlab table1" in source and m.group(1) not in table1.ROWS:
                problems.append(f"{m.group(0)}: {m.group(1)!r} is no row of `python -m ptzlab table1`")
    return problems


def giveaway_errors(cells) -> list[str]:
    """Markdown before an exercise's cell that names its answer (:data:`EXERCISE_ANSWERS`)."""
    problems = []
    for i, (kind, source) in enumerate(cells):
        m = re.match(r"# EXERCISE (\w+)", source) if kind == "code" else None
        if not m or m.group(1) not in EXERCISE_ANSWERS:
            continue
        answer, patterns = EXERCISE_ANSWERS[m.group(1)]
        assert answer in source, f"{m.group(1)}'s solution no longer uses {answer!r}: update EXERCISE_ANSWERS"
        for before_kind, before in cells[:i]:
            for pattern in patterns:
                if before_kind == "markdown" and re.search(pattern, before, re.I):
                    problems.append(f"the text before exercise {m.group(1)} gives its answer: {pattern!r}")
    return problems


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_claims_about_the_code_and_the_world_hold(path):
    from ptzlab.presets import CLASSROOM
    from ptzlab.world import get_layout

    cells = cells_of(path)
    text = "\n".join(source for _, source in cells)
    problems = (octave_claim_errors(markdown_of(path), CLASSROOM.image_size) + arithmetic_errors(text)
                + weights_attribution_errors(cells) + giveaway_errors(cells))
    room = re.search(r"get_layout\(\"([\w-]+)\"\)", text)
    if room:
        code = "\n".join(source for kind, source in cells if kind == "code")
        problems += distance_claim_errors(code, get_layout(room.group(1)))
    assert not problems, f"{path.name}:\n" + "\n".join(problems)


def test_the_computed_claims_are_found_where_the_notebooks_make_them():
    """The checks above see the claims they are for (a pattern that matched nothing would pass anything)."""
    explore = markdown_of(notebook("01"))
    assert re.search(r"period \d+ with \d+ octaves", explore) and re.search(r"\d+·2[⁰¹²³⁴⁵⁶⁷⁸⁹]+ = \d+", explore)
    code = "\n".join(s for k, s in cells_of(notebook("04")) if k == "code")
    assert re.search(r"motion_pose = np\.array\(.*#.*\d m ahead", code)
    assert "assets/weights/ptz_all_noise.pt" in markdown_of(notebook("04"))
    assert any(s.startswith("# EXERCISE constant_guess_loss") for _, s in cells_of(notebook("03")))


def test_wrong_claims_about_the_code_and_the_world_fail():
    from ptzlab.world import get_layout

    assert octave_claim_errors("Try period 16 with 4 octaves (no longer divisible)", 128)   # 4 works
    assert octave_claim_errors("Try period 16 with 6 octaves", 128)                         # 5 already fails
    assert not octave_claim_errors("Try period 16 with 5 octaves", 128)
    assert arithmetic_errors("needs 16·2⁴ = 128 cells") and not arithmetic_errors("needs 16·2⁴ = 256 cells")
    assert arithmetic_errors("8·2² = 16") and not arithmetic_errors("8·2² = 32 cells")
    layout = get_layout("train-0")
    wrong = "pose = np.array([2.5, 2.0, -np.pi / 2])    # facing the south wall of train-0, 2 m away"
    assert distance_claim_errors(wrong, layout)
    assert not distance_claim_errors(wrong.replace("2 m away", "0.65 m ahead"), layout)
    said = [("markdown", "(`assets/weights/ptz_all_noise.pt`, trained in notebook 03)")]
    assert weights_attribution_errors(said)
    assert weights_attribution_errors([("markdown", "`assets/weights/ptz_bogus.pt` by `python -m ptzlab table1`")])
    assert not weights_attribution_errors([("markdown", "`assets/weights/ptz_all_noise.pt`, by `python -m ptzlab table1`")])
    exercise = ("code", "# EXERCISE constant_guess_loss\nreturn np.median(x)")
    assert giveaway_errors([("markdown", "Under the L1 loss that guess is the median label"), exercise])
    assert not giveaway_errors([("markdown", "Which constant minimises it?"), exercise,
                                ("markdown", "The median, as you found.")])
