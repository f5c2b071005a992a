"""The notebooks' prose agrees with the findings their cells compute.

A notebook's markdown may state a result only where the shipped results files back it. For every finding
that :func:`ptzlab.table1.paper_findings` and :func:`ptzlab.fig4.check_findings` compute, a few key phrases
say how prose would state it as holding or as failing; a clause of markdown (a sentence, or a part of one
after "but", a semicolon or a dash) that states it the other way than the computed verdict fails the test.
Counts of rows ("all twelve rows", "13 rows") are checked against ``assets/results/table1.json``.

The checks run on strings, so the tests at the bottom feed them deliberately wrong sentences and require a
failure: a checker that cannot fail would pass anything.
"""
import json
import re
from pathlib import Path

import pytest

from ptzlab import fig4, table1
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


def markdown_of(path: Path) -> str:
    nb = json.loads(path.read_text())
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown")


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
