"""The results files (table1.json, fig4.json): load, validate, merge, write back; the paper's numbers;
Table 1 tables and the checks of the paper's findings."""

import json
import shutil

import numpy as np
import pytest
import torch

from ptzlab.base.output_files import write_json_atomic
from ptzlab.paper import numbers as paper
from ptzlab.paper import results, table1
from ptzlab.paper.results import ROW_ORDER
from ptzlab.training.baselines import constant_guess_loss


def make_rows(domains=("photos", "rooms")):
    """Synthetic results in the table1.json row format, every training set on every domain."""
    rows = []
    for d_i, domain in enumerate(domains):
        for i, train in enumerate(ROW_ORDER):
            rows.append(
                {
                    "train": train,
                    "domain": domain,
                    "overlap_iou": [
                        0.5 + 0.45 * i / len(ROW_ORDER) - 0.01 * d_i,
                        0.01,
                    ],  # in [0, 1] for any row count
                    "nonoverlap_success": [0.95 - 0.9 * i / len(ROW_ORDER), 0.02],
                    "in_domain": {"overlap_iou": [0.8, 0.01], "nonoverlap_success": [0.95, 0.01]},
                    "train_seconds": 60.0 * (i + 1),
                    "steps": 100 * (i + 1),
                    "machine": "test",
                    "seed": 0,
                }
            )
    return rows


def write(tmp_path, obj):
    path = tmp_path / "table1.json"
    path.write_text(json.dumps(obj))
    return path


def test_load_table1_round_trip(tmp_path):
    rows = make_rows()
    loaded = results.load_table1(write(tmp_path, {"rows": rows}))
    assert len(loaded) == len(rows)
    assert loaded[0]["overlap_iou"] == pytest.approx((0.5, 0.01))
    assert loaded[0]["in_domain"]["nonoverlap_success"] == pytest.approx((0.95, 0.01))


def test_load_table1_missing_file_names_the_command(tmp_path):
    with pytest.raises(results.Table1NotFoundError, match="ptzlab table1"):
        results.load_table1(tmp_path / "nope.json")
    with pytest.raises(FileNotFoundError):
        results.load_table1(tmp_path / "nope.json")


@pytest.mark.parametrize(
    "bad, match",
    [
        ("not json{", "not valid JSON"),
        ([1, 2], "list 'rows'"),
        ({"rows": [{"train": "fractal", "domain": "photos", "overlap_iou": [0.5, 0.1]}]}, "lacks"),
        (
            {
                "rows": [
                    {
                        "train": "fractal",
                        "domain": "photos",
                        "overlap_iou": [1.5, 0.1],
                        "nonoverlap_success": [0.5, 0.1],
                    }
                ]
            },
            r"\[0, 1\]",
        ),
        (
            {
                "rows": [
                    {
                        "train": "fractal",
                        "domain": "photos",
                        "overlap_iou": [0.5, 0.1, 3],
                        "nonoverlap_success": [0.5, 0.1],
                    }
                ]
            },
            "mean, std",
        ),
    ],
)
def test_load_table1_rejects_malformed(tmp_path, bad, match):
    path = tmp_path / "table1.json"
    path.write_text(bad if isinstance(bad, str) else json.dumps(bad))
    with pytest.raises(ValueError, match=match):
        results.load_table1(path)


# Table 1 of the paper (noise2ptz-paper.tex, tab:noise_comp), as printed: percent, mean and std
PRINTED_TABLE1 = {
    "Shape": ((72.1, 0.4), (48.2, 1.1)),
    "Perlin": ((61.6, 0.4), (65.3, 0.6)),
    "Fractal": ((87.3, 0.5), (80.1, 0.6)),
    "All noises combined": ((92.2, 0.1), (93.2, 0.5)),
    "Habitat": ((97.1, 0.1), (98.8, 0.1)),
    "Habitat w/o non-overlap": ((96.4, 0.1), (1.5, 0.1)),
    "Fractal w/o curriculum": ((78.0, 0.4), (2.7, 0.3)),
}


def test_paper_table1_matches_the_printed_table():
    by_paper_name = {
        paper.PAPER_TABLE1_NAMES[row]: row for row, cell in paper.PAPER_TABLE1.items() if cell
    }
    assert sorted(by_paper_name) == sorted(PRINTED_TABLE1)  # every printed row, none invented
    for name, printed in PRINTED_TABLE1.items():
        for metric, (mean, std) in zip(paper.METRICS, printed):
            assert paper.paper_value(by_paper_name[name], metric) == pytest.approx(
                (mean / 100, std / 100)
            ), name
    assert (
        paper.paper_value("gaussian", "overlap_iou") is None
    )  # reported as failing, without numbers
    with pytest.raises(ValueError, match="metric"):
        paper.paper_value("fractal", "accuracy")


def test_paper_fig4_bars_are_figure_4_policies():
    names = {s.name for s in results.all_specs()}
    assert set(paper.PAPER_FIG4) <= names and set(paper.PAPER_FIG4_NAMES) <= set(paper.PAPER_FIG4)
    assert (
        len(paper.PAPER_FIG4) == 3 + 9 + 4
    )  # (a): PTZ and end-to-end; (b): the paper's four other encoders
    assert paper.PAPER_FIG4["2k_ptz_lstm_1"] == 0.86 and paper.PAPER_FIG4["60k_lstm_15"] == 0.79
    assert all(0 <= v <= 1 for v in paper.PAPER_FIG4.values())


def test_frame_orders_rows_and_converts_to_percent():
    rows = make_rows()[::-1]  # reversed: the frame must restore the canonical order
    frame = results.table1_frame(rows, "photos")
    assert [r["train"] for r in frame] == list(ROW_ORDER)
    first = frame[0]
    assert first["ours_overlap_iou"] == pytest.approx(50.0)
    assert first["paper_overlap_iou"] == pytest.approx(72.1)
    assert first["train_minutes"] == pytest.approx(1.0)
    assert frame[ROW_ORDER.index("gaussian")]["paper_nonoverlap_success"] is None
    assert len(results.table1_frame(rows)) == 2 * len(ROW_ORDER)
    with pytest.raises(ValueError, match="domain"):
        results.table1_frame(rows, "mars")


def test_markdown_has_every_row_and_the_paper():
    rows = make_rows()
    md = results.table1_markdown(rows, "photos")
    body = [line for line in md.splitlines() if line.startswith("| ") and "trained on" not in line]
    assert len(body) == len(ROW_ORDER)
    for train in ROW_ORDER:
        assert any(line.startswith(f"| {results.ROW_LABELS[train]} |") for line in body), train
    assert "92.2 ± 0.1" in md and "50.0 ± 1.0" in md and "Wang" in md
    both = results.table1_markdown(rows)
    assert both.count("| rooms |") == len(ROW_ORDER)  # domain column present for both domains


def test_paper_findings_report_agreement_and_disagreement():
    rows = make_rows(("photos",))
    by = {r["train"]: r for r in rows}
    by["fractal"]["overlap_iou"] = [0.9, 0.01]
    by["perlin"]["overlap_iou"] = [0.6, 0.01]
    by["shapes"]["overlap_iou"] = [0.7, 0.01]
    by["all_noise"]["overlap_iou"] = [0.905, 0.01]  # above fractal, but within the spread
    by["fractal"]["nonoverlap_success"] = [0.85, 0.01]
    by["fractal_no_curriculum"]["nonoverlap_success"] = [0.6, 0.01]  # does NOT collapse
    by["rooms_no_nonoverlap"]["nonoverlap_success"] = [0.05, 0.01]
    by["gaussian"]["overlap_iou"] = [0.3, 0.01]
    found = table1.paper_findings(rows, "photos")
    verdicts = [f["verdict"] for f in found]
    assert len(found) == 7
    assert verdicts[0] == "agrees"  # fractal clearly above Perlin and shapes
    assert verdicts[1] == "too close to call"  # all noises vs fractal: 0.5 points, std 1 each
    assert verdicts[3] == "agrees" and verdicts[4] == "disagrees" and verdicts[5] == "agrees"
    assert verdicts[6] == "agrees"
    assert [f["holds"] for f in found][4] is False
    text = table1.findings_text(rows, "photos")
    assert "[DISAGREES] without the curriculum" in text and "[agrees]" in text
    assert "[too close to call]" in text
    missing = table1.paper_findings([r for r in rows if r["train"] != "rooms"], "photos")
    assert missing[2]["verdict"] == "not checked" and "rooms" in missing[2]["evidence"]


def test_constant_guess_loss_floor():
    only_overlap = constant_guess_loss(1.0, crop_size=16, count=4000)
    mixed = constant_guess_loss(2 / 3, crop_size=16, count=4000)
    assert constant_guess_loss(0.0, crop_size=16, count=100) == 0.0  # all labels (0, 0, 0)
    assert 0.05 < only_overlap < mixed < 0.5  # no-overlap labels raise the floor
    assert constant_guess_loss(1.0, crop_size=16, count=4000) == only_overlap  # seeded
    with pytest.raises(ValueError, match="count"):
        constant_guess_loss(1.0, count=0)


class _ConstantEncoder(torch.nn.Module):
    """Always answers (0, 0, 0): 'no overlap'."""

    def __init__(self, crop_size):
        super().__init__()
        self.crop_size = crop_size
        self.config = {"steps": 7}
        self.bias = torch.nn.Parameter(torch.zeros(3))

    def forward(self, x):
        return self.bias.expand(len(x), 3)


def test_evaluate_rows_makes_table1_rows():
    images = np.random.default_rng(0).integers(0, 256, (4, 32, 32, 3), dtype=np.uint8)
    rows = table1.evaluate_rows(
        {"gaussian": _ConstantEncoder(16)},
        {"photos": images, "rooms": images},
        passes=2,
        pairs_per_pass=60,
    )
    assert [(r["train"], r["domain"]) for r in rows] == [
        ("gaussian", "photos"),
        ("gaussian", "rooms"),
    ]
    assert rows[0]["overlap_iou"][0] == 0.0 and rows[0]["nonoverlap_success"][0] == 1.0
    assert rows[0]["steps"] == 7
    assert "Gaussian (control)" in results.table1_markdown(rows, "photos")


@pytest.mark.parametrize("name", ["table1.json", "fig4.json"])
def test_shipped_results_load_and_write_back_byte_identical(tmp_path, name):
    shipped = results.results_dir() / name
    copy = tmp_path / name
    shutil.copy(shipped, copy)
    data = json.loads(copy.read_text())
    write_json_atomic(copy, data)
    assert copy.read_bytes() == shipped.read_bytes()
    assert not list(tmp_path.glob("*.tmp"))  # the temporary file was renamed, not left behind
    if name == "table1.json":
        rows = results.load_table1(copy)
        assert {r["domain"] for r in rows} == set(results.DOMAINS) and len(rows) == len(
            data["rows"]
        )
    else:
        loaded = results.load_fig4(copy)
        assert loaded == data
        first = loaded["policies"][0]
        again = results.merge_fig4(copy, first)  # replacing a record by itself changes nothing
        assert again == data and copy.read_bytes() == shipped.read_bytes()


def test_table1_write_results_merges_and_writes_json_and_markdown(tmp_path, monkeypatch):
    monkeypatch.setenv("PTZLAB_CACHE", str(tmp_path / "cache"))
    rows = make_rows()
    path, md = table1.write_results(rows[:3], tmp_path / "out")
    path, md = table1.write_results(rows[2:5], tmp_path / "out")
    stored = json.loads(path.read_text())
    assert path.read_text() == json.dumps(stored, indent=1) + "\n"
    assert len(stored["rows"]) == 5 and md.read_text().startswith("# Table 1")
    assert [r["train"] for r in results.load_table1(path)] == [
        "shapes",
        "perlin",
        "fractal",
        "all_noise",
        "rooms",
    ]


def test_fig4_missing_file_is_empty_and_bad_files_are_named(tmp_path):
    assert results.load_fig4(tmp_path / "none.json") == {"policies": []}
    (tmp_path / "list.json").write_text("[]")
    with pytest.raises(ValueError, match="no 'policies' list"):
        results.load_fig4(tmp_path / "list.json")
    data = results.store_fig4_references(tmp_path / "f.json", [{"name": "random", "success": 0.1}])
    assert data == {"policies": [], "references": [{"name": "random", "success": 0.1}]}


def test_two_processes_merging_into_one_fig4_file_lose_nothing(tmp_path):
    import subprocess
    import sys
    import textwrap

    path = tmp_path / "fig4.json"
    script = textwrap.dedent(f"""
        import sys
        from ptzlab.paper.results import merge_fig4
        for i in range(25):
            merge_fig4({str(path)!r}, {{"name": f"{{sys.argv[1]}}_{{i}}", "success": 0.5}})
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script, tag]) for tag in ("a", "b")]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    from ptzlab.paper.results import load_fig4

    names = {r["name"] for r in load_fig4(path)["policies"]}
    assert names == {f"{t}_{i}" for t in "ab" for i in range(25)}
    assert not list(tmp_path.glob("*.tmp"))
