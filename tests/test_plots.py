"""Plots: Table 1 bars, Figure 4 (a) and (b), loss curves; readable names, legends outside the data."""

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from test_results import make_rows  # noqa: E402

from ptzlab.paper import numbers as paper  # noqa: E402
from ptzlab.paper import plots, results
from ptzlab.paper.results import ROW_ORDER  # noqa: E402


def legend_clear_of_axes(fig, legend):
    """True when the legend's box and every axis's data area do not overlap (in display pixels)."""
    fig.canvas.draw()
    box = legend.get_window_extent()
    return all(
        not box.overlaps(ax.get_window_extent())
        for ax in fig.axes
        if ax.get_label() != "<colorbar>"
    )


def fig4_results(success=0.5):
    """A fig4.json-like dict with every Figure 4 policy."""
    return {
        "policies": [
            {
                "name": s.name,
                "encoder": s.encoder,
                "data": s.data,
                "max_len": s.max_len,
                "panel": s.panel,
                "success": success,
                "ci95": [success - 0.1, success + 0.1],
                "spl": 0.4,
                "episodes": 150,
            }
            for s in results.all_specs()
        ]
    }


def test_plot_table1_has_the_expected_bars():
    rows = make_rows()
    fig = plots.plot_table1(rows, domain="rooms")
    try:
        assert isinstance(fig, matplotlib.figure.Figure)
        axes = fig.axes
        assert len(axes) == 2
        with_paper = sum(v is not None for v in paper.PAPER_TABLE1.values())
        for ax, metric in zip(axes, paper.METRICS):
            bars = {
                c.get_label(): c
                for c in ax.containers
                if isinstance(c, matplotlib.container.BarContainer)
            }
            assert len(bars["ours (rooms)"]) == len(ROW_ORDER)
            assert len(bars["paper (Habitat test set)"]) == with_paper
            widths = [p.get_width() for p in bars["ours (rooms)"]]  # horizontal bars
            expected = [100 * r[metric][0] for r in make_rows() if r["domain"] == "rooms"]
            assert widths == pytest.approx(expected)
    finally:
        plt.close(fig)


def test_plot_table1_rejects_absent_domain():
    with pytest.raises(ValueError, match="no rows"):
        plots.plot_table1(make_rows(domains=("photos",)), domain="rooms")


def test_smooth_losses_is_a_trailing_mean():
    out = plots.smooth_losses(np.array([1.0, 3.0, 5.0, 7.0]), 2)
    assert out == pytest.approx([1.0, 2.0, 4.0, 6.0])
    with pytest.raises(ValueError):
        plots.smooth_losses(np.ones(3), 0)


def test_plot_loss_curves_accepts_lists_and_histories():
    runs = [
        np.linspace(1, 0.1, 50),
        {
            "loss": np.linspace(1, 0.3, 40),
            "step": np.arange(40) * 10,
            "stage": np.r_[np.ones(20), 2 * np.ones(20)],
        },
    ]
    fig = plots.plot_loss_curves(runs, ["a", "b"])
    try:
        ax = fig.axes[0]
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
        assert len(ax.lines) == 2 * 2 + 1  # raw + smoothed per run, one stage-switch marker
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="one label"):
        plots.plot_loss_curves(runs, ["only one"])
    with pytest.raises(ValueError, match="loss"):
        plots.plot_loss_curves([{"lost": [1, 2]}], ["x"])
    with pytest.raises(ValueError, match="1-D"):
        plots.plot_loss_curves([np.ones((2, 2))], ["x"])
    fig = plots.plot_loss_curves([[], [0.5, 0.4]], ["short", "long"])
    try:
        assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
            "short (no steps logged)",
            "long",
        ]
    finally:
        plt.close(fig)


def test_reference_lines_on_loss_plot():
    fig = plots.plot_loss_curves([np.linspace(1, 0.1, 30)], ["run"], reference={"floor": 0.2})
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert labels == ["run", "floor (0.200)"]
        assert any(np.allclose(line.get_ydata(), 0.2) for line in ax.lines)
    finally:
        plt.close(fig)


def test_plot_row_histories_reads_stored_runs():
    rows = make_rows(("photos",))
    rows[2]["history"] = {
        "step": [20, 40, 60],
        "loss": [0.3, 0.2, 0.25],
        "stage": [1, 1, 2],
    }  # fractal
    rows[6]["history"] = {
        "step": [20, 40],
        "loss": [0.3, 0.28],
        "stage": [2, 2],
    }  # fractal_no_curriculum
    fig = plots.plot_row_histories(rows, ["fractal_no_curriculum", "fractal", "perlin"])
    try:
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert labels == ["fractal w/o curriculum", "fractal"]  # perlin has no history: skipped
        assert len(fig.axes[0].lines) == 2 * 2 + 1  # raw + smoothed each, one stage switch
    finally:
        plt.close(fig)
    assert plots.plot_row_histories(make_rows(("photos",))) is None


def test_plot_table1_names_rows_and_keeps_the_legend_off_the_bars():
    fig = plots.plot_table1(make_rows(), domain="photos")
    try:
        ticks = [t.get_text().replace("\n", " ") for t in fig.axes[0].get_yticklabels()]
        assert ticks == [plots.row_label(t) for t in ROW_ORDER]  # the paper's rows first, top down
        assert "rooms w/o non-overlap (paper: Habitat w/o non-overlap)" in ticks
        assert all(
            t.get_rotation() == 0 for t in fig.axes[0].get_yticklabels()
        )  # horizontal, readable
        assert fig.axes[0].get_title().replace("\n", " ").startswith("Overlap-IoU")
        assert all(ax.get_xlabel().startswith("percent") for ax in fig.axes)
        assert fig.get_size_inches()[0] <= plots.WIDTH_IN
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == [
            "ours, tested on photos",
            "the paper (2300 Habitat home images)",
            "90 %",
        ]
        assert legend_clear_of_axes(fig, legend)
    finally:
        plt.close(fig)


def test_policy_labels_are_human_names():
    assert plots.policy_label("60k_lstm_15") == "end-to-end, 60k, L=15"
    assert plots.policy_label("2k_ptz_lstm_1") == "PTZ (all noises), 2k, L=1"
    assert plots.policy_label("2k_ptz_lstm_1_dead_leaves") == "PTZ (dead leaves), 2k, L=1"
    assert (
        plots.policy_label("2k_ptz_lstm_1_rooms_no_nonoverlap")
        == "PTZ (rooms w/o non-overlap; paper: Habitat), 2k, L=1"
    )
    assert plots.policy_label("no_such_policy") == "no_such_policy"


def test_fig4a_groups_bars_like_the_paper_with_readable_labels():
    fig = plots.plot_fig4a(fig4_results())
    try:
        ax = fig.axes[0]
        assert ax.get_ylabel() == "navigation success rate"
        assert [t.get_text() for t in ax.get_xticklabels()] == ["L=1", "L=5", "L=15"] * 4
        groups = [t.get_text() for t in ax.child_axes[0].get_xticklabels()]
        assert groups == [
            "PTZ (all noises), 2k",
            "end-to-end, 2k",
            "end-to-end, 30k",
            "end-to-end, 60k",
        ]
        assert len(ax.patches) == 12
        (legend,) = fig.legends
        texts = [t.get_text() for t in legend.get_texts()]
        assert "the paper's bar" in texts and "95 % Wilson interval" in texts
        assert not any("_lstm_" in t for t in texts)  # no raw policy ids
        assert legend_clear_of_axes(fig, legend)
    finally:
        plt.close(fig)


def test_fig4a_marks_a_long_row_beside_its_familys_bar():
    base = fig4_results()
    plain = plots.plot_fig4a(base)
    try:
        assert not [line for line in plain.axes[0].lines if line.get_marker() == "D"]
    finally:
        plt.close(plain)
    row = {**next(r for r in base["policies"] if r["name"] == "30k_lstm_5"), "success": 0.123}
    row["name"] = "30k_lstm_5_long"
    fig = plots.plot_fig4a({**base, "policies": base["policies"] + [row]})
    try:
        ax = fig.axes[0]
        (marker,) = [line for line in ax.lines if line.get_marker() == "D"]
        bar = ax.patches[7]  # the 30k group (third), L = 5 (second): the 8th bar
        assert marker.get_ydata()[0] == pytest.approx(0.123)
        assert bar.get_x() < marker.get_xdata()[0] < bar.get_x() + bar.get_width()
        (legend,) = fig.legends
        assert any("*_long" in t.get_text() for t in legend.get_texts())
        assert legend_clear_of_axes(fig, legend)
    finally:
        plt.close(fig)


def test_fig4b_names_each_encoder_and_marks_beyond_the_paper():
    fig = plots.plot_fig4b(fig4_results())
    try:
        ax = fig.axes[0]
        ticks = [t.get_text().replace("\n", " ") for t in ax.get_yticklabels()]
        assert len(ticks) == len(results.ABLATION_ENCODERS) and ticks[0] == "all noises"
        assert "rooms w/o non-overlap (paper: Habitat)" in ticks and "dead leaves (ours)" in ticks
        assert ax.get_xlabel() == "navigation success rate"
        assert [p.get_width() for p in ax.patches] == pytest.approx([0.5] * len(ticks))
        (legend,) = fig.legends
        assert legend_clear_of_axes(fig, legend)
    finally:
        plt.close(fig)
    assert plots.plot_fig4b({"policies": []}) is None


def test_ours_vs_paper_legend_sits_outside_the_axes():
    ax = plots.plot_ours_vs_paper(fig4_results())
    try:
        legend = ax.get_legend()
        assert [t.get_text() for t in legend.get_texts()] == [
            "ours (95 % Wilson interval)",
            "the paper",
        ]
        assert legend_clear_of_axes(ax.figure, legend)
        ticks = [t.get_text() for t in ax.get_yticklabels()]
        assert ticks[0] == "PTZ (all noises), 2k, L=1" and "end-to-end, 60k, L=15" in ticks
    finally:
        plt.close(ax.figure)


def test_loss_curve_legend_is_below_the_axis():
    fig = plots.plot_loss_curves([np.linspace(1, 0.1, 30)], ["run"])
    try:
        assert legend_clear_of_axes(fig, fig.axes[0].get_legend())
    finally:
        plt.close(fig)


def test_learning_curves_draw_a_panel_per_family_with_its_references():
    def run(success):
        return [
            {
                "step": 10 * (k + 1),
                "val_success": s,
                "val_success_mean": s,
                "val_loss": 1.0 / (k + 1),
            }
            for k, s in enumerate(success)
        ]

    assert plots.plot_learning_curves({}) is None
    assert plots.plot_learning_curves({"empty": {"a run": []}}) is None
    curves = {
        "learning rate": {"lr 0.001": run([0.2, 0.4]), "lr 0.003": run([0.3, 0.5])},
        "60k_lstm_5": {"60k_lstm_5_long": run([0.1, 0.6, 0.7])},
        "60k_lstm_1": {"60k_lstm_1_long": run([0.2]), "60k_lstm_1_search_long": []},
        "30k_lstm_5": {"30k_lstm_5_long": run([0.5])},
    }
    references = {"60k_lstm_5": {"60k_lstm_5, stopped on the loss": 0.55}}
    fig = plots.plot_learning_curves(curves, references, columns=3)
    try:
        shown = [ax for ax in fig.axes if ax.get_visible()]
        assert len(fig.axes) == 12 and len(shown) == 8  # 2 rows of 3 panels, each success over loss
        titles = [ax.get_title() for ax in shown if ax.get_title()]
        assert titles == list(curves)
        panel = next(ax for ax in shown if ax.get_title() == "60k_lstm_5")
        (reference,) = [line for line in panel.lines if line.get_linestyle() == "--"]
        assert list(reference.get_ydata()) == [0.55, 0.55]
        labels = [t.get_text() for t in panel.get_legend().get_texts()]
        assert labels == ["60k_lstm_5_long", "60k_lstm_5, stopped on the loss"]
        empty_run = next(ax for ax in shown if ax.get_title() == "60k_lstm_1")
        assert [t.get_text() for t in empty_run.get_legend().get_texts()] == ["60k_lstm_1_long"]
    finally:
        plt.close(fig)
