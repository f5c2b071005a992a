"""Numbers that docs/*.md, README.md and the notebooks' text present as shipped results agree with
``assets/results/``; the preset table of docs/protocol.md agrees with ``ptzlab/ptz/presets.py``; the package
tree of docs/package.md lists every folder of ``ptzlab/`` (the README gives their layer order), and its "read these
first" list is the core path, files that exist.

Each check formats the expected text from a results file the way the prose states it (percent to one
decimal, successes to two) and requires it in the document, whitespace and ``**`` emphasis ignored, so a
rerun that changes a result fails here until the prose follows. Numbers of runs that the results files do
not hold (screens, experiment scripts) are stated beside the command that measures them and are not
checked. The tests at the bottom feed the checkers wrong text and require a failure.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "assets" / "results"
CORE_PATH = (
    "noise/fields.py",
    "ptz/crops.py",
    "ptz/models.py",
    "training/train.py",
    "world/",
    "navigation/policy.py",
    "navigation/episodes.py",
)
"""The core path (relative to ``ptzlab/``), in lesson order: docs/package.md's "read these first"."""


# ----------------------------------------------------------------------------------------- helpers
def norm(text: str) -> str:
    """Whitespace collapsed, ``*`` emphasis and backticks dropped, en dashes as hyphens."""
    return re.sub(r"\s+", " ", re.sub(r"[*`]", "", text).replace("–", "-")).strip()


def missing(text: str, expected) -> list[str]:
    """The expected phrases that ``text`` does not contain (both normalised)."""
    body = norm(text)
    return [e for e in expected if norm(e) not in body]


def tables(text: str, header_start: str) -> list[list[list[str]]]:
    """Cells of every markdown table whose header line starts with ``header_start`` (header and rule left out)."""
    lines = text.splitlines()
    out = []
    for start in [i for i, line in enumerate(lines) if line.startswith(header_start)]:
        rows = []
        for line in lines[start + 2 :]:
            if not line.startswith("|"):
                break
            rows.append([norm(c) for c in line.strip().strip("|").split("|")])
        out.append(rows)
    return out


def table_rows(text: str, header_start: str) -> list[list[str]]:
    """Cells of the one markdown table whose header line starts with ``header_start``."""
    found = tables(text, header_start)
    if len(found) != 1:
        raise AssertionError(f"expected one table starting {header_start!r}, found {len(found)}")
    return found[0]


def pct(value) -> str:
    return f"{100 * value:.1f}"


def pair(scores) -> str:
    """'79.1 / 68.5' from a mapping with ``overlap_iou`` and ``nonoverlap_success`` ([mean, std] or mean)."""
    first = lambda v: v[0] if isinstance(v, (list, tuple)) else v
    return f"{pct(first(scores['overlap_iou']))} / {pct(first(scores['nonoverlap_success']))}"


@pytest.fixture(scope="module")
def table1():
    """(train, domain) -> the validated row of ``table1.json``."""
    from ptzlab.paper.results import load_table1

    return {(r["train"], r["domain"]): r for r in load_table1()}


@pytest.fixture(scope="module")
def trials():
    """(trial, domain) -> record of ``table1_trials.jsonl`` (records without a trial name left out)."""
    out = {}
    for line in (RESULTS / "table1_trials.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if "trial" in rec:
            out[(rec["trial"], rec["domain"])] = rec
    return out


@pytest.fixture(scope="module")
def fig4_results():
    from ptzlab.paper.results import load_fig4

    return load_fig4()


def success(results: dict, name: str) -> str:
    """'0.47 [0.39, 0.55]' for a Figure 4 policy or reference."""
    rec = {r["name"]: r for r in results["policies"] + results["references"]}[name]
    return f"{rec['success']:.2f} [{rec['ci95'][0]:.2f}, {rec['ci95'][1]:.2f}]"


def read(relative: str) -> str:
    return (ROOT / relative).read_text()


# ---------------------------------------------------------------------------------- docs/results.md
TABLE1_DOC_ORDER = (
    "shapes",
    "perlin",
    "fractal",
    "all_noise",
    "rooms",
    "rooms_no_nonoverlap",
    "fractal_no_curriculum",
    "gaussian",
    "dead_leaves",
    "spectral",
    "all_noise_wide_zoom",
    "all_noise_plus",
    "all_noise_tiled",
)


def table1_summary_errors(text: str, table1: dict) -> list[str]:
    """Rows of results.md's Table 1 summary whose minutes, photos, rooms or paper cells differ from table1.json."""
    from ptzlab.paper.numbers import paper_value

    rows = table_rows(text, "| trained on | train min | photos | rooms | paper |")
    errors = (
        []
        if len(rows) == len(TABLE1_DOC_ORDER)
        else [f"{len(rows)} rows, expected {len(TABLE1_DOC_ORDER)}"]
    )
    for train, cells in zip(TABLE1_DOC_ORDER, rows):
        minutes = table1[(train, "photos")]["train_seconds"] / 60
        want = [
            f"{minutes:.1f}".removesuffix(".0"),
            pair(table1[(train, "photos")]),
            pair(table1[(train, "rooms")]),
        ]
        if cells[1:4] != want:
            errors.append(f"{train}: {cells[1:4]} != {want}")
        iou, non = paper_value(train, "overlap_iou"), paper_value(train, "nonoverlap_success")
        if iou is not None and not cells[4].startswith(f"{pct(iou[0])} / {pct(non[0])}"):
            errors.append(f"{train}: paper {cells[4]!r}")
    return errors


def test_results_table1_summary_is_table1_json(table1):
    assert table1_summary_errors(read("docs/results.md"), table1) == []


def test_results_pooled_views_table_is_table1_json(table1):
    rows = table_rows(
        read("docs/results.md"), "| trained on | photos, one answer | photos, 8 views |"
    )
    trains = {
        "all noises": "all_noise",
        "all noises, zoom 0.25-1": "all_noise_wide_zoom",
        "Perlin": "perlin",
        "fractal": "fractal",
        "fractal w/o curriculum": "fractal_no_curriculum",
    }
    assert [r[0] for r in rows] == list(trains)
    for cells in rows:
        photos, rooms = table1[(trains[cells[0]], "photos")], table1[(trains[cells[0]], "rooms")]
        assert cells[1:] == [pair(photos), pair(photos["tta"]), pair(rooms), pair(rooms["tta"])], (
            cells[0]
        )


def test_results_wider_mixes_table_is_table1_json_and_the_trial_records(table1, trials):
    rows = table_rows(read("docs/results.md"), "| 55 min, both cores |")
    shipped = {0: "all_noise", 1: "all_noise_plus", 3: "all_noise_tiled"}
    replicates = {2: "all_noise_plus_seed1", 4: "all_noise_tiled_seed1"}
    assert len(rows) == 5
    for i, train in shipped.items():
        photos, rooms = table1[(train, "photos")], table1[(train, "rooms")]
        want = [
            f"{photos['steps']:,}",
            pair(photos),
            pair(rooms),
            pair(photos["tta"]),
            pair(rooms["tta"]),
        ]
        assert rows[i][1:] == want, train
    for i, trial in replicates.items():
        photos = trials[(trial, "photos")]["on_table1_pairs"]
        rooms = trials[(trial, "rooms")]["on_table1_pairs"]  # other layouts: shown in brackets
        want = [
            f"{trials[(trial, 'photos')]['steps']:,}",
            pair(photos),
            f"({pair(rooms)})",
            pair(photos["tta"]),
            f"({pair(rooms['tta'])})",
        ]
        assert rows[i][1:] == want, trial


def test_results_recipe_tables_state_the_shipped_row_and_the_trial_records(table1, trials):
    text = read("docs/results.md")
    shipped = table1[("all_noise", "photos")]
    records = {
        "in_view_prob": "all_noise_in_view_prob_0.35",
        "32,000 images": "all_noise_32000_images",
        "width 32": "all_noise_width32_pooled",
    }
    found = tables(text, "| all noises, 55 min | steps | photos | in-domain |")
    assert len(found) == 2
    for rows in found:
        assert [[f"{shipped['steps']:,}", pair(shipped), pair(shipped["in_domain"])]] == [
            r[1:] for r in rows if "shipped" in r[0]
        ]
        for cells in rows:
            for key, trial in records.items():
                if key in cells[0]:
                    rec = trials[(trial, "photos")]
                    assert cells[1:] == [f"{rec['steps']:,}", pair(rec), pair(rec["in_domain"])], (
                        cells[0]
                    )
    assert "79.0 / 61.8" not in text  # the all-noise file's rooms scores on other layouts


def test_results_figure4_tables_and_findings_are_fig4_json(fig4_results):
    from ptzlab.paper.fig4 import driver as fig4

    text = read("docs/results.md")
    for block in (
        fig4.results_table(fig4_results),
        fig4.findings_text(fig4_results),
        fig4.losses_table(fig4_results),
    ):
        assert block in text


def results_prose(table1: dict, results: dict, matcher: dict) -> list[str]:
    """Phrases of results.md's prose, formatted from the results files."""
    t = lambda train, domain: table1[(train, domain)]
    iou = lambda train, domain: pct(t(train, domain)["overlap_iou"][0])
    non = lambda train, domain: t(train, domain)["nonoverlap_success"][0] * 100
    collapse = sorted(non("fractal_no_curriculum", d) for d in ("photos", "rooms"))
    gap = sorted(
        100 * (matcher[d]["overlap_iou"][0] - t("all_noise_tiled", d)["overlap_iou"][0])
        for d in ("photos", "rooms")
    )
    split = results["losses"]["goal_in_view_at_start"]["policy"]
    return [
        f"non-overlap success collapses to {collapse[0]:.0f}-{collapse[1]:.0f} %",
        f"Gaussian noise fails: IoU {100 * t('gaussian', 'photos')['overlap_iou'][0]:.0f} on photos",
        f"Fractal is not ahead of Perlin ({iou('fractal', 'photos')} against {iou('perlin', 'photos')} IoU on "
        f"photos, {iou('fractal', 'rooms')} against {iou('perlin', 'rooms')} on rooms)",
        f"({non('fractal', 'photos'):.0f}-{non('perlin', 'photos'):.0f} % against {non('shapes', 'photos'):.0f} %)",
        f"({pair(t('rooms', 'photos'))} on photos, {pair(t('rooms', 'rooms'))} on rooms)",
        f"All noises reaches {pair(t('all_noise', 'photos'))} on photos and {pair(t('all_noise', 'rooms'))} on rooms",
        f"reaches {pair(t('all_noise_tiled', 'photos')['tta'])} and {pair(t('all_noise_tiled', 'rooms')['tta'])}.",
        f"which scores {100 * t('all_noise', 'rooms')['overlap_iou'][0]:.0f} / "
        f"{100 * t('all_noise', 'rooms')['nonoverlap_success'][0]:.0f} on Table 1's rooms pairs",
        f"| template matching (no learning) | {pair(matcher['photos'])} | {pair(matcher['rooms'])} | "
        f"{pair(matcher['in_domain'])} | {pair(matcher['in_domain_grey'])} |",
        f"| all noises + dead leaves + spectral + tiled | {pair(t('all_noise_tiled', 'photos'))} | "
        f"{pair(t('all_noise_tiled', 'rooms'))} |",
        f"the encoders' missing {gap[0]:.0f}-{gap[1]:.0f} IoU points",
        f"told apart {100 * matcher['rooms']['nonoverlap_success'][0]:.0f} % of the time",
        f"The PTZ policy on 2k transitions scores {success(results, '2k_ptz_lstm_1')}",
        f"30k with L = 5 reaches {success(results, '30k_lstm_5')} and 60k with L = 5 {success(results, '60k_lstm_5')}",
        f"the PTZ policy is level with the best end-to-end one ({split['in_view']['success']:.2f}",
        f"the true-pose oracle {success(results, 'oracle_pose')}",
        f"random {success(results, 'random')}",
    ]


@pytest.fixture(scope="module")
def matcher():
    return json.loads((RESULTS / "matcher_reference.json").read_text())["scores"]


def test_results_prose_states_the_shipped_numbers(table1, fig4_results, matcher):
    assert missing(read("docs/results.md"), results_prose(table1, fig4_results, matcher)) == []


def last_record(name: str, **fields) -> dict:
    recs = [json.loads(line) for line in (RESULTS / "benchmarks.jsonl").read_text().splitlines()]
    recs = [r for r in recs if r["name"] == name and all(r.get(k) == v for k, v in fields.items())]
    assert recs, f"no benchmark record {name} {fields}"
    return recs[-1]


def test_results_speed_table_is_benchmarks_jsonl():
    rows = table_rows(
        read("docs/results.md"), "| benchmark | ptzlab | baseline (same process) | ratio |"
    )
    checks = {
        "noise/fractal": "noise: fractal",
        "noise/perlin": "noise: Perlin",
        "crops": "crops:",
        "augment": "augment:",
        "render": "render: 64²",
        "render/128": "render: 128²",
    }
    for name, start in checks.items():
        (cells,) = [r for r in rows if r[0].startswith(start)]
        rec = last_record(name)
        baseline = f"{rec['baseline']:,.1f}" if rec["baseline"] < 100 else f"{rec['baseline']:,.0f}"
        ratio = f"{rec['ratio']:.1f}×" if rec["ratio"] < 15 else f"{rec['ratio']:.0f}×"
        assert [cells[1].split(" ")[0], cells[2].split(" ")[0], cells[3]] == [
            f"{rec['value']:,.0f}",
            baseline,
            ratio,
        ], name
    collect = last_record("collect/60k-rate")
    assert [r[3] for r in rows if r[0].startswith("collect:")] == [f"{collect['ratio']:.1f}×"]


# --------------------------------------------------------------------------------- docs/protocol.md
def preset_table_errors(text: str) -> list[str]:
    """Rows of protocol.md's preset table that differ from ``ptzlab.ptz.presets.PRESETS``."""
    from ptzlab.ptz.metrics import tolerance_px
    from ptzlab.ptz.presets import PRESETS

    rows = table_rows(
        text, "| preset | image | crop C | tolerance | encoder width | batch | where |"
    )
    found = {re.sub(r" \(default\)$", "", r[0]): r for r in rows}
    errors = [] if set(found) == set(PRESETS) else [f"presets {sorted(found)} != {sorted(PRESETS)}"]
    for name, preset in PRESETS.items():
        c = preset.crop_size
        want = [
            f"{2 * c} × {2 * c}",
            f"{c} × {c}",
            f"{tolerance_px(c):g} px",
            str(preset.width),
            str(preset.batch_size),
        ]
        if name in found and found[name][1:6] != want:
            errors.append(f"{name}: {found[name][1:6]} != {want}")
    return errors


def test_protocol_preset_table_is_presets_py():
    assert preset_table_errors(read("docs/protocol.md")) == []


def test_protocol_states_the_navigation_rules_the_code_applies():
    import math

    from ptzlab.navigation import episodes as navigation
    from ptzlab.world import physics, task

    expected = [
        f"{len(navigation.TEST_ROOMS)} test rooms × {navigation.EPISODES_PER_ROOM} episodes",
        f"at {navigation.GOAL_CLEARANCE_M:g} m or more",
        f"{navigation.FORWARD_STEPS} forward steps ({navigation.FORWARD_STEPS * physics.FORWARD_METRES:g} m)",
        f"At most {task.MAX_STEPS} actions",
        f"within {task.SUCCESS_RADIUS:g} m of the goal position and within {math.degrees(task.SUCCESS_ANGLE):g}° "
        f"of its heading",
        f"1 `forward` {physics.FORWARD_METRES:g} m, 2 `turn_left` {math.degrees(physics.TURN_RADIANS):g}°",
    ]
    assert missing(read("docs/protocol.md"), expected) == []


# --------------------------------------------------------------------------------- docs/teaching.md
def fmt_seconds(seconds: float) -> str:
    s = round(seconds)
    return f"{s} s" if s < 60 else f"{s // 60} min {s % 60} s"


def test_teaching_course_times_are_the_notebook_benchmarks():
    text = read("docs/teaching.md")
    rows = table_rows(text, "| notebook | the lesson |")
    assert len(rows) == 5
    ratios = []
    for cells in rows:
        name = cells[0]
        alone, beside = (
            last_record(f"notebooks/{name}/alone"),
            last_record(f"notebooks/{name}/beside_itself"),
        )
        assert cells[-1] == f"{fmt_seconds(alone['value'])} / {fmt_seconds(beside['value'])}", name
        ratios.append(beside["value"] / alone["value"])
    assert missing(text, [f"{min(ratios):.1f}-{max(ratios):.1f}× the time alone"]) == []


def teaching_prose(table1: dict, matcher: dict) -> list[str]:
    from ptzlab.navigation.episodes import wilson_interval
    from ptzlab.paper.numbers import PAPER_FIG4

    t = lambda train, domain: table1[(train, domain)]
    shared = last_record("threads/shared", precision="fp32")
    alone = last_record("threads/alone", precision="fp32")
    bf_shared = last_record("threads/shared", precision="bf16", threads=2)
    bf_alone = last_record("threads/alone", precision="bf16", threads=2)
    one_thread = last_record("threads/shared", precision="bf16", threads=1)
    lo, hi = wilson_interval(75, 150)
    return [
        f"({pct(t('perlin', 'photos')['overlap_iou'][0])} against {pct(t('fractal', 'photos')['overlap_iou'][0])} "
        f"Overlap-IoU on photos",
        f"lifts the mix on rooms to {pair(t('all_noise_tiled', 'rooms'))}",
        f"collapses to {pct(t('fractal_no_curriculum', 'photos')['nonoverlap_success'][0])} %",
        f"correctly on {pct(t('fractal_no_curriculum', 'photos')['in_domain']['nonoverlap_success'][0])} % of "
        f"held-out fractal pairs",
        f"Template matching scores {100 * matcher['photos']['overlap_iou'][0]:.0f} Overlap-IoU on photos",
        f"({PAPER_FIG4['2k_ptz_lstm_1']:.2f} against {PAPER_FIG4['60k_lstm_15']:.2f} at L = 15)",
        f"run {shared['ratio']:.1f}× faster with it than with OpenMP's default ({shared['value']:.1f} against "
        f"{shared['baseline']:.1f} steps/s each; alone it costs {100 * (1 - alone['ratio']):.0f} %)",
        f"({bf_shared['value']:.2f} steps/s each with the package's policy, {bf_shared['baseline']:.1f} with OpenMP's "
        f"default, against {bf_alone['value']:.1f} and {bf_alone['baseline']:.0f} alone)",
        f"({one_thread['value']:.1f} steps/s)",
        f"150 episodes give intervals about ±{(hi - lo) / 2:.2f} wide near 0.5",
    ]


def test_teaching_prose_states_the_shipped_numbers(table1, matcher):
    text = read("docs/teaching.md")
    assert missing(text, teaching_prose(table1, matcher)) == []
    results = norm(read("docs/results.md"))
    for cited in re.findall(
        r"matches colours: ([\d.]+) IoU on held-out noise but ([\d.]+)", norm(text)
    ):
        assert all(
            n in results for n in cited
        )  # the no-augmentation run, measured by results.md's command


# ------------------------------------------------------------------------------ README and notebooks
def test_readme_results_state_the_shipped_numbers(table1, fig4_results):
    t = lambda train, domain: table1[(train, domain)]
    expected = [
        f"| all noises (55 min) | {pair(t('all_noise', 'photos'))} | {pair(t('all_noise', 'rooms'))} |",
        f"| the same, 8 views pooled | {pair(t('all_noise', 'photos')['tta'])} | {pair(t('all_noise', 'rooms')['tta'])} |",
        f"tiled (ours, 55 min) | {pair(t('all_noise_tiled', 'photos'))} | {pair(t('all_noise_tiled', 'rooms'))} |",
        f"| fractal w/o curriculum (5.5 min) | {pair(t('fractal_no_curriculum', 'photos'))} | "
        f"{pair(t('fractal_no_curriculum', 'rooms'))} |",
        f"The PTZ policy on 2k transitions reaches {success(fig4_results, '2k_ptz_lstm_1')}",
        f"(30k, L = 5: {fig4_success(fig4_results, '30k_lstm_5')}; 60k, L = 5: {fig4_success(fig4_results, '60k_lstm_5')})",
    ]
    assert missing(read("README.md"), expected) == []


def fig4_success(results: dict, name: str) -> str:
    return f"{next(r for r in results['policies'] if r['name'] == name)['success']:.2f}"


def notebook_markdown(name: str) -> str:
    nb = json.loads((ROOT / "notebooks" / name).read_text())
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown")


RESULT_LIKE = re.compile(
    r"\b\d{1,2}\.\d / \d{1,2}\.\d\b|\b0\.\d\d \[0\.\d\d, [01]\.\d\d\]|\b\d{1,2}\.\d ?%"
)


def test_notebook_text_states_no_result_the_files_do_not_back():
    """The notebooks' markdown (read only here) quotes no Table 1 pair, success interval or percentage;
    their numbers are printed by cells from the results files. The one worked interval is Wilson's."""
    from ptzlab.navigation.episodes import wilson_interval

    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        text = norm(notebook_markdown(path.name))
        assert RESULT_LIKE.findall(text) == [], path.name
    lo, hi = wilson_interval(50, 150)
    assert f"with 150 episodes, 0.33 could well be {lo:.2f} or {hi:.2f}" in norm(
        notebook_markdown("05_policy_data_efficiency.ipynb")
    )


# ------------------------------------------------------------------- the package tree (docs/package.md)
TREE_ENTRY = re.compile(r"^[├└]── (\S+)")
PATH_LIKE = re.compile(r"`([\w/]+(?:\.py|/))`")


def package_tree(text: str) -> list[str]:
    """The entries (``noise/``, ``cli.py``) of the one ``text`` block that starts with ``ptzlab/``."""
    blocks = re.findall(r"^```text\nptzlab/\n(.*?)^```$", text, flags=re.S | re.M)
    if len(blocks) != 1:
        raise AssertionError(f"expected one package tree, found {len(blocks)}")
    return [m.group(1) for line in blocks[0].splitlines() if (m := TREE_ENTRY.match(line))]


def package_folders() -> list[str]:
    """``ptzlab/``'s subpackages (``noise/``) and its command line module, sorted."""
    folders = [p.name + "/" for p in (ROOT / "ptzlab").iterdir() if (p / "__init__.py").is_file()]
    return sorted(folders) + ["cli.py"]


def tree_errors(text: str) -> list[str]:
    """The package tree must list every subpackage and ``cli.py`` once, and nothing else; where the text
    states the layer order (``base/`` < ``noise/`` < ...), the tree's folders follow it."""
    entries = package_tree(text)
    errors = [
        f"{name} is in ptzlab/ but not in the tree"
        for name in package_folders()
        if name not in entries
    ]
    errors += [
        f"{name} is in the tree but not in ptzlab/"
        for name in entries
        if name not in package_folders()
    ]
    errors += [
        f"{name} is in the tree twice" for name in sorted(set(entries)) if entries.count(name) > 1
    ]
    order = [line for line in text.splitlines() if line.startswith("`base/` < ")]
    if order and [e for e in entries if e.endswith("/")] != PATH_LIKE.findall(order[0]):
        errors.append(f"the tree's folders {entries} are not in the layer order {order[0]}")
    return errors


def core_path_errors(text: str) -> list[str]:
    """docs/package.md's "read these first" must list CORE_PATH, in order, before anything else, each a
    file or folder of ``ptzlab/``."""
    section = text.split("## Read these first", 1)[-1].split("\n## ", 1)[0]
    items = re.findall(r"^\d+\. `([^`]+)`", section, flags=re.M)
    errors = (
        []
        if items[: len(CORE_PATH)] == list(CORE_PATH)
        else [f"core path {items} != {list(CORE_PATH)}"]
    )
    errors += [
        f"{name} is not in ptzlab/" for name in items if not (ROOT / "ptzlab" / name).exists()
    ]
    return errors


def test_package_tree_lists_every_folder_in_the_layer_order():
    assert tree_errors(read("docs/package.md")) == []


def test_package_doc_lists_the_core_path_first():
    assert core_path_errors(read("docs/package.md")) == []
    assert all((ROOT / "ptzlab" / name).exists() for name in CORE_PATH)


def readme_layers(section: str) -> list[str]:
    """The folders and files of the README's one-line layer chain (``base/`` → ``noise/`` → ... → ``cli.py``)."""
    chain = " ".join(section.split()).split("imports run downward only", 1)[0]
    return PATH_LIKE.findall(chain)


def test_readme_package_section_is_the_layers_and_the_core_path():
    """The README gives the layers in the order of docs/package.md's tree (which it links) and the core path."""
    readme, doc = read("README.md"), read("docs/package.md")
    section = readme.split("## The package", 1)[1].split("\n## ", 1)[0]
    assert "(docs/package.md)" in section
    assert readme_layers(section) == package_tree(doc)
    swapped = section.replace("`noise/` (lesson 1) → `ptz/`", "`ptz/` (lesson 1) → `noise/`")
    assert swapped != section and readme_layers(swapped) != package_tree(doc)
    read_first = section.split("Read these first", 1)[1].split(". ", 1)[0]
    assert PATH_LIKE.findall(read_first) == list(CORE_PATH)


# ------------------------------------------------------------------------------ the checkers can fail
def test_the_checkers_fail_on_wrong_numbers(table1):
    good = read("docs/results.md")
    assert table1_summary_errors(good.replace("| 64.2 / 27.0 |", "| 64.2 / 27.1 |"), table1)
    protocol = read("docs/protocol.md")
    assert preset_table_errors(protocol.replace("| 5 px | 16 | 64 |", "| 5 px | 32 | 128 |"))
    assert missing(
        "All noises reaches 86.3 / 82.7 on photos", ["All noises reaches 86.3 / 82.8 on photos"]
    )
    assert missing("a **b**\n c", ["a b c"]) == []
    doc = read("docs/package.md")
    without_viz = "\n".join(line for line in doc.splitlines() if not line.startswith("├── viz/"))
    assert "viz/ is in ptzlab/ but not in the tree" in tree_errors(without_viz)
    swapped = (
        doc.replace("├── noise/", "├── tmp/")
        .replace("├── ptz/", "├── noise/")
        .replace("├── tmp/", "├── ptz/")
    )
    assert tree_errors(swapped) and "not in the layer order" in tree_errors(swapped)[0]
    assert tree_errors(doc.replace("└── cli.py", "├── cli.py\n└── old.py")) == [
        "old.py is in the tree but not in ptzlab/"
    ]
    assert core_path_errors(doc.replace("7. `navigation/episodes.py`", "7. `navigation.py`"))
    assert core_path_errors(doc.replace("1. `noise/fields.py`", "1. `noise/field.py`"))
