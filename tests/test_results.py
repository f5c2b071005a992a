"""Table 1 helpers: loading/validating results, markdown next to the paper, bar plots, loss curves."""
import json

import matplotlib
import numpy as np
import pytest
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ptzlab.viz import table1_plots as tp  # noqa: E402


def make_rows(domains=("photos", "rooms")):
    """Synthetic results in the table1.json row format, every training set on every domain."""
    rows = []
    for d_i, domain in enumerate(domains):
        for i, train in enumerate(tp.ROW_ORDER):
            rows.append({
                "train": train, "domain": domain,
                "overlap_iou": [0.5 + 0.04 * i - 0.01 * d_i, 0.01],
                "nonoverlap_success": [0.9 - 0.05 * i, 0.02],
                "in_domain": {"overlap_iou": [0.8, 0.01], "nonoverlap_success": [0.95, 0.01]},
                "train_seconds": 60.0 * (i + 1), "steps": 100 * (i + 1), "machine": "test", "seed": 0,
            })
    return rows


def write(tmp_path, obj):
    path = tmp_path / "table1.json"
    path.write_text(json.dumps(obj))
    return path


def test_load_table1_round_trip(tmp_path):
    rows = make_rows()
    loaded = tp.load_table1(write(tmp_path, {"rows": rows}))
    assert len(loaded) == len(rows)
    assert loaded[0]["overlap_iou"] == pytest.approx((0.5, 0.01))
    assert loaded[0]["in_domain"]["nonoverlap_success"] == pytest.approx((0.95, 0.01))


def test_load_table1_missing_file_names_the_command(tmp_path):
    with pytest.raises(tp.Table1NotFoundError, match="ptzlab table1"):
        tp.load_table1(tmp_path / "nope.json")
    with pytest.raises(FileNotFoundError):
        tp.load_table1(tmp_path / "nope.json")


@pytest.mark.parametrize("bad, match", [
    ("not json{", "not valid JSON"),
    ([1, 2], "list 'rows'"),
    ({"rows": [{"train": "fractal", "domain": "photos", "overlap_iou": [0.5, 0.1]}]}, "lacks"),
    ({"rows": [{"train": "fractal", "domain": "photos", "overlap_iou": [1.5, 0.1],
                "nonoverlap_success": [0.5, 0.1]}]}, r"\[0, 1\]"),
    ({"rows": [{"train": "fractal", "domain": "photos", "overlap_iou": [0.5, 0.1, 3],
                "nonoverlap_success": [0.5, 0.1]}]}, "mean, std"),
])
def test_load_table1_rejects_malformed(tmp_path, bad, match):
    path = tmp_path / "table1.json"
    path.write_text(bad if isinstance(bad, str) else json.dumps(bad))
    with pytest.raises(ValueError, match=match):
        tp.load_table1(path)


def test_paper_numbers_match_design():
    assert tp.paper_value("all_noise", "overlap_iou") == (0.922, 0.001)
    assert tp.paper_value("fractal_no_curriculum", "nonoverlap_success") == (0.027, 0.003)
    assert tp.paper_value("gaussian", "overlap_iou") is None
    with pytest.raises(ValueError, match="metric"):
        tp.paper_value("fractal", "accuracy")


def test_frame_orders_rows_and_converts_to_percent():
    rows = make_rows()[::-1]  # reversed: the frame must restore the canonical order
    frame = tp.table1_frame(rows, "photos")
    assert [r["train"] for r in frame] == list(tp.ROW_ORDER)
    first = frame[0]
    assert first["ours_overlap_iou"] == pytest.approx(50.0)
    assert first["paper_overlap_iou"] == pytest.approx(72.1)
    assert first["train_minutes"] == pytest.approx(1.0)
    assert frame[tp.ROW_ORDER.index("gaussian")]["paper_nonoverlap_success"] is None
    assert len(tp.table1_frame(rows)) == 2 * len(tp.ROW_ORDER)
    with pytest.raises(ValueError, match="domain"):
        tp.table1_frame(rows, "mars")


def test_markdown_has_every_row_and_the_paper():
    rows = make_rows()
    md = tp.table1_markdown(rows, "photos")
    body = [line for line in md.splitlines() if line.startswith("| ") and "trained on" not in line]
    assert len(body) == len(tp.ROW_ORDER)
    for train in tp.ROW_ORDER:
        assert any(line.startswith(f"| {tp.ROW_LABELS[train]} |") for line in body), train
    assert "92.2 ± 0.1" in md and "50.0 ± 1.0" in md and "Wang" in md
    both = tp.table1_markdown(rows)
    assert both.count("| rooms |") == len(tp.ROW_ORDER)  # domain column present for both domains


def test_plot_table1_has_the_expected_bars():
    rows = make_rows()
    fig = tp.plot_table1(rows, domain="rooms")
    try:
        assert isinstance(fig, matplotlib.figure.Figure)
        axes = fig.axes
        assert len(axes) == 2
        with_paper = sum(v is not None for v in tp.PAPER_TABLE1.values())
        for ax, metric in zip(axes, tp.METRICS):
            bars = {c.get_label(): c for c in ax.containers if isinstance(c, matplotlib.container.BarContainer)}
            assert len(bars["ours (rooms)"]) == len(tp.ROW_ORDER)
            assert len(bars["paper (Habitat test set)"]) == with_paper
            heights = [p.get_height() for p in bars["ours (rooms)"]]
            expected = [100 * r[metric][0] for r in make_rows() if r["domain"] == "rooms"]
            assert heights == pytest.approx(expected)
    finally:
        plt.close(fig)


def test_plot_table1_rejects_absent_domain():
    with pytest.raises(ValueError, match="no rows"):
        tp.plot_table1(make_rows(domains=("photos",)), domain="rooms")


def test_smooth_losses_is_a_trailing_mean():
    out = tp.smooth_losses(np.array([1.0, 3.0, 5.0, 7.0]), 2)
    assert out == pytest.approx([1.0, 2.0, 4.0, 6.0])
    with pytest.raises(ValueError):
        tp.smooth_losses(np.ones(3), 0)


def test_plot_loss_curves_accepts_lists_and_histories():
    runs = [np.linspace(1, 0.1, 50), {"loss": np.linspace(1, 0.3, 40), "step": np.arange(40) * 10,
                                       "stage": np.r_[np.ones(20), 2 * np.ones(20)]}]
    fig = tp.plot_loss_curves(runs, ["a", "b"])
    try:
        ax = fig.axes[0]
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
        assert len(ax.lines) == 2 * 2 + 1  # raw + smoothed per run, one stage-switch marker
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="one label"):
        tp.plot_loss_curves(runs, ["only one"])
    with pytest.raises(ValueError, match="loss"):
        tp.plot_loss_curves([{"lost": [1, 2]}], ["x"])
    with pytest.raises(ValueError, match="1-D"):
        tp.plot_loss_curves([np.ones((2, 2))], ["x"])
    fig = tp.plot_loss_curves([[], [0.5, 0.4]], ["short", "long"])
    try:
        assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["short (no steps logged)", "long"]
    finally:
        plt.close(fig)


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
    found = tp.paper_findings(rows, "photos")
    verdicts = [f["verdict"] for f in found]
    assert len(found) == 7
    assert verdicts[0] == "agrees"  # fractal clearly above Perlin and shapes
    assert verdicts[1] == "too close to call"  # all noises vs fractal: 0.5 points, std 1 each
    assert verdicts[3] == "agrees" and verdicts[4] == "disagrees" and verdicts[5] == "agrees"
    assert verdicts[6] == "agrees"
    assert [f["holds"] for f in found][4] is False
    text = tp.findings_text(rows, "photos")
    assert "[DISAGREES] without the curriculum" in text and "[agrees]" in text
    assert "[too close to call]" in text
    missing = tp.paper_findings([r for r in rows if r["train"] != "rooms"], "photos")
    assert missing[2]["verdict"] == "not checked" and "rooms" in missing[2]["evidence"]


def test_constant_guess_loss_floor():
    only_overlap = tp.constant_guess_loss(1.0, crop_size=16, count=4000)
    mixed = tp.constant_guess_loss(2 / 3, crop_size=16, count=4000)
    assert tp.constant_guess_loss(0.0, crop_size=16, count=100) == 0.0  # all labels (0, 0, 0)
    assert 0.05 < only_overlap < mixed < 0.5  # no-overlap labels raise the floor
    assert tp.constant_guess_loss(1.0, crop_size=16, count=4000) == only_overlap  # seeded
    with pytest.raises(ValueError, match="count"):
        tp.constant_guess_loss(1.0, count=0)


def test_reference_lines_on_loss_plot():
    fig = tp.plot_loss_curves([np.linspace(1, 0.1, 30)], ["run"], reference={"floor": 0.2})
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert labels == ["run", "floor (0.200)"]
        assert any(np.allclose(line.get_ydata(), 0.2) for line in ax.lines)
    finally:
        plt.close(fig)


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
    rows = tp.evaluate_rows({"gaussian": _ConstantEncoder(16)}, {"photos": images, "rooms": images},
                            passes=2, pairs_per_pass=60)
    assert [(r["train"], r["domain"]) for r in rows] == [("gaussian", "photos"), ("gaussian", "rooms")]
    assert rows[0]["overlap_iou"][0] == 0.0 and rows[0]["nonoverlap_success"][0] == 1.0
    assert rows[0]["steps"] == 7
    assert "Gaussian (control)" in tp.table1_markdown(rows, "photos")


def test_plot_row_histories_reads_stored_runs():
    rows = make_rows(("photos",))
    rows[2]["history"] = {"step": [20, 40, 60], "loss": [0.3, 0.2, 0.25], "stage": [1, 1, 2]}  # fractal
    rows[6]["history"] = {"step": [20, 40], "loss": [0.3, 0.28], "stage": [2, 2]}  # fractal_no_curriculum
    fig = tp.plot_row_histories(rows, ["fractal_no_curriculum", "fractal", "perlin"])
    try:
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert labels == ["fractal w/o curriculum", "fractal"]  # perlin has no history: skipped
        assert len(fig.axes[0].lines) == 2 * 2 + 1  # raw + smoothed each, one stage switch
    finally:
        plt.close(fig)
    assert tp.plot_row_histories(make_rows(("photos",))) is None
