"""Plots of our results beside the paper's: Table 1 bar charts, Figure 4 (a) and (b), training-loss curves.

Every figure is drawn to be read at a notebook's width (about 9 inches): human names for rows and policies
(``'PTZ (all noises), 2k, L=1'``, ``'end-to-end, 60k, L=15'``), the paper's name beside ours where the two
differ, horizontal bars where there are many rows, and legends outside the axes so that they hide no data.

The numbers come from :mod:`ptzlab.paper.results` (our files) and :mod:`ptzlab.paper.numbers` (the paper's).
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ptzlab.base.output_files import atomic_output
from ptzlab.paper.fig4.long import (
    LONG_SUFFIX,
    LR_CHOICE_FILE,
    learning_curves,
    read_lr_choice,
    reference_successes,
)
from ptzlab.paper.numbers import METRICS, PAPER_FIG4, PAPER_FIG4_NAMES, PAPER_TABLE1_NAMES
from ptzlab.paper.results import (
    ABLATION_ENCODERS,
    DATA_SETS,
    DOMAINS,
    MAX_LENS,
    ROW_LABELS,
    all_specs,
    ordered_rows,
    table1_frame,
)

WIDTH_IN = 9.0  # a notebook's width
LABEL_WIDTH = 34  # characters per line of a wrapped tick label

METRIC_TITLES = {
    "overlap_iou": "Overlap-IoU (goal view inside the current view)",
    "nonoverlap_success": "non-overlap success (goal view elsewhere)",
}
DOMAIN_TITLES = {"photos": "photos (real photographs)", "rooms": "rooms (views of held-out rooms)"}
OURS_COLOUR = "tab:blue"
PAPER_STYLE = {"facecolor": "lightgray", "edgecolor": "gray", "hatch": "//"}

# Figure 4 (a): one hue per group, light to dark for L = 1, 5, 15 (as in the paper)
FIG4A_COLOURS = {
    "2k_ptz": ("#c6e2f7", "#74acd6", "#2e75ad"),
    "2k": ("#f8dcc0", "#eeac72", "#e07f2a"),
    "30k": ("#c6f5c6", "#74c476", "#3a9a3a"),
    "60k": ("#f6c6c6", "#dd7b7b", "#c03a3a"),
}
# Figure 4 (b): one colour per encoder, in the order of ``ABLATION_ENCODERS``
ABLATION_COLOURS = (
    "#4c72b0",
    "#dd8452",
    "#55a868",
    "#c44e52",
    "#8172b3",
    "#937860",
    "#da8bc3",
    "#8c8c8c",
    "#64b5cd",
    "#ccb974",
    "#2f4b7c",
    "#a05195",
)


# --------------------------------------------------------------------------------------------- names
def row_label(train: str) -> str:
    """A Table 1 row's name as the plots show it: ours, and the paper's where it uses other words.

    Parameters
    ----------
    train : str
        Our row name, e.g. ``'rooms_no_nonoverlap'``.

    Returns
    -------
    str
        e.g. ``'rooms w/o non-overlap (paper: Habitat w/o non-overlap)'``; unknown rows keep their name.
    """
    label = ROW_LABELS.get(train, train)
    paper = PAPER_TABLE1_NAMES.get(train)
    if paper is not None and paper.split()[0].lower() not in label.lower():
        label = f"{label} (paper: {paper})"
    return label


def encoder_name(train: str) -> str:
    """A Table 1 row's short name, without the notes in brackets: ``'dead leaves'``, ``'rooms'``."""
    return ROW_LABELS.get(train, train).split(" (")[0]


def policy_label(name: str) -> str:
    """A Figure 4 policy's human name.

    Parameters
    ----------
    name : str
        The policy's name in ``fig4.json``, e.g. ``'60k_lstm_15'`` or ``'2k_ptz_lstm_1_fractal'``.

    Returns
    -------
    str
        ``'end-to-end, 60k, L=15'``, ``'PTZ (fractal), 2k, L=1'``, with the paper's name of the encoder
        where it differs from ours (``'PTZ (rooms w/o non-overlap; paper: Habitat), 2k, L=1'``); unknown
        names are returned unchanged.
    """
    spec = {s.name: s for s in all_specs()}.get(name)
    if spec is None:
        return name
    kind = (
        "end-to-end"
        if spec.encoder is None
        else f"PTZ ({encoder_name(spec.encoder)}{paper_encoder_note(name)})"
    )
    return f"{kind}, {spec.data}, L={spec.max_len}"


def paper_encoder_note(name: str) -> str:
    """``'; paper: Habitat'`` where the paper names a Figure 4 policy's encoder otherwise, else ``''``."""
    if name not in PAPER_FIG4_NAMES:
        return ""
    return f"; paper: {PAPER_FIG4_NAMES[name].removeprefix('2k_ptz_lstm_1_').capitalize()}"


def wrap(label: str, width: int = LABEL_WIDTH) -> str:
    """``label`` broken into lines of at most ``width`` characters (at spaces)."""
    return "\n".join(textwrap.wrap(label, width)) or label


def _below_legend(fig, handles, ncol: int):
    """A figure legend under the axes, outside them (constrained layout makes room for it)."""
    return fig.legend(
        handles=handles, loc="outside lower center", ncol=ncol, frameon=False, fontsize=9
    )


# ------------------------------------------------------------------------------------------ Table 1
def plot_table1(rows: Sequence[Mapping], domain: str = "photos"):
    """Horizontal bars, ours against the paper's, for Overlap-IoU and non-overlap success, with std bars.

    Parameters
    ----------
    rows : the output of :func:`ptzlab.paper.results.load_table1`.
    domain : ``'photos'`` or ``'rooms'``: which of our test domains to show.

    Returns
    -------
    matplotlib.figure.Figure
        two axes (Overlap-IoU, non-overlap success) with one row of bars per training set (the row's name on
        the y axis, :func:`row_label`), percent on x; per axis one bar container labelled
        ``'ours (<domain>)'`` with a bar per row and one labelled ``'paper (Habitat test set)'`` with a
        bar per row the paper reports. The legend sits below the axes.
    """
    if domain not in DOMAINS:
        raise ValueError(f"domain must be one of {DOMAINS}, got {domain!r}")
    records = table1_frame(rows, domain)
    if not records:
        raise ValueError(
            f"no rows for domain {domain!r} in the results (domains present: "
            f"{sorted({r['domain'] for r in rows})})"
        )
    labels = [wrap(row_label(r["train"])) for r in records]
    lines = sum(label.count("\n") + 1 for label in labels)
    fig, axes = plt.subplots(
        1, 2, figsize=(WIDTH_IN, 1.9 + 0.3 * lines), sharey=True, layout="constrained"
    )
    y = np.arange(len(records))
    height = 0.4
    for ax, metric in zip(axes, METRICS):
        ours = [r[f"ours_{metric}"] for r in records]
        ax.barh(
            y - height / 2,
            ours,
            height,
            xerr=[r[f"ours_{metric}_std"] for r in records],
            capsize=2,
            color=OURS_COLOUR,
            label=f"ours ({domain})",
        )
        with_paper = [i for i, r in enumerate(records) if r[f"paper_{metric}"] is not None]
        if with_paper:
            ax.barh(
                y[with_paper] + height / 2,
                [records[i][f"paper_{metric}"] for i in with_paper],
                height,
                xerr=[records[i][f"paper_{metric}_std"] for i in with_paper],
                capsize=2,
                label="paper (Habitat test set)",
                **PAPER_STYLE,
            )
        for i, r in enumerate(records):
            if r[f"paper_{metric}"] is None:
                ax.text(
                    1, y[i] + height / 2, "paper: no number", va="center", fontsize=7, color="gray"
                )
        ax.set_title(wrap(METRIC_TITLES[metric], 30), fontsize=10)
        ax.set_xlim(0, 100)
        ax.set_xlabel("percent (mean ± std over 5 passes)", fontsize=9)
        ax.axvline(90, color="tab:green", lw=0.9, ls="--")
        ax.grid(axis="x", alpha=0.3)
        ax.tick_params(axis="y", length=0)
        ax.spines[["top", "right"]].set_visible(False)
    axes[0].set_yticks(y, labels, fontsize=8)
    axes[0].invert_yaxis()  # the paper's rows on top, in its order
    handles = [
        Patch(color=OURS_COLOUR, label=f"ours, tested on {domain}"),
        Patch(label="the paper (2300 Habitat home images)", **PAPER_STYLE),
        Line2D([], [], color="tab:green", lw=0.9, ls="--", label="90 %"),
    ]
    _below_legend(fig, handles, ncol=3)
    fig.suptitle(f"Table 1: PTZ encoders tested on {DOMAIN_TITLES[domain]}", fontsize=11)
    return fig


# ----------------------------------------------------------------------------------------- Figure 4
def _interval(rows) -> np.ndarray:
    """(2, N) distances from each success to the ends of its 95 % interval (never negative)."""
    succ = np.array([r["success"] for r in rows], dtype=float)
    lo = np.array([r["ci95"][0] for r in rows], dtype=float)
    hi = np.array([r["ci95"][1] for r in rows], dtype=float)
    return np.clip([succ - lo, hi - succ], 0, None)


def _episodes_note(rows) -> str:
    n = rows[0].get("episodes")
    return "" if n is None else f", {n} episodes each"


def fig4a_rows(results: Mapping) -> list[tuple[str, int, dict]]:
    """The policies of Figure 4 (a) present in ``results``: ``(group, j, record)`` in the paper's bar order.

    ``group`` is ``'2k_ptz'`` (PTZ policies on D_2k) or a data set (``'2k'``, ``'30k'``, ``'60k'``: end-to-end)
    and ``j`` the index of the record's L in ``MAX_LENS``.
    """
    by_name = {r["name"]: r for r in results.get("policies", [])}
    out = []
    for group, names in (
        ("2k_ptz", [f"2k_ptz_lstm_{L}" for L in MAX_LENS]),
        *((d, [f"{d}_lstm_{L}" for L in MAX_LENS]) for d in DATA_SETS),
    ):
        out += [(group, j, by_name[n]) for j, n in enumerate(names) if n in by_name]
    return out


def fig4b_rows(results: Mapping) -> list[tuple[str, dict]]:
    """The policies of Figure 4 (b) present in ``results``: ``(encoder, record)`` in ``ABLATION_ENCODERS`` order."""
    by_name = {r["name"]: r for r in results.get("policies", [])}
    names = {
        e: "2k_ptz_lstm_1" if e == "all_noise" else f"2k_ptz_lstm_1_{e}" for e in ABLATION_ENCODERS
    }
    return [(e, by_name[n]) for e, n in names.items() if n in by_name]


def plot_fig4a(results: Mapping, show_paper: bool = True):
    """Figure 4 (a), data efficiency: PTZ policies on D_2k against end-to-end policies on D_2k, D_30k, D_60k.

    Parameters
    ----------
    results : the content of ``fig4.json`` (:func:`ptzlab.paper.results.load_fig4`).
    show_paper : mark the paper's bar heights (black ticks).

    Returns
    -------
    matplotlib.figure.Figure or None
        one axis: a bar per policy with its 95 % Wilson interval, grouped as in the paper (PTZ (all
        noises) 2k, end-to-end 2k, 30k, 60k; light to dark for L = 1, 5, 15), ticks ``'L=1'`` ... under
        each bar and the group's name under each group, and beside a bar (white diamond, with its interval)
        the same family's ``*_long`` row where ``results`` has one; None when no policy of (a) is in
        ``results``. Lesson 5 §6.
    """
    chosen = fig4a_rows(results)
    if not chosen:
        return None
    groups = list(dict.fromkeys(g for g, _, _ in chosen))
    x = np.array([groups.index(g) * (len(MAX_LENS) + 1) + j for g, j, _ in chosen], dtype=float)
    rows = [r for _, _, r in chosen]
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 4.6), layout="constrained")
    ax.bar(
        x,
        [r["success"] for r in rows],
        width=0.9,
        color=[FIG4A_COLOURS[g][j] for g, j, _ in chosen],
        yerr=_interval(rows),
        ecolor="#333333",
        capsize=3,
    )
    handles = [
        tuple(Patch(color=FIG4A_COLOURS[groups[0]][j]) for j in range(len(MAX_LENS))),
        Line2D(
            [],
            [],
            color="#333333",
            marker="|",
            ls="none",
            markersize=10,
            label="95 % Wilson interval",
        ),
    ]
    labels = [
        "ours, light to dark: L = " + ", ".join(str(L) for L in MAX_LENS),
        "95 % Wilson interval",
    ]
    by_name = {r["name"]: r for r in results.get("policies", [])}
    longer = [(xi, by_name.get(r["name"] + LONG_SUFFIX)) for xi, r in zip(x, rows)]
    longer = [(xi, r) for xi, r in longer if r is not None]
    if longer:  # the same family retrained until its validation success stops rising (*_long)
        lx = np.array([xi for xi, _ in longer]) + 0.22
        ax.errorbar(
            lx,
            [r["success"] for _, r in longer],
            yerr=_interval([r for _, r in longer]),
            fmt="D",
            markersize=6,
            markerfacecolor="white",
            markeredgecolor="#222222",
            ecolor="#222222",
            capsize=2,
            zorder=6,
        )
        handles.append(
            Line2D(
                [], [], marker="D", ls="none", markerfacecolor="white", markeredgecolor="#222222"
            )
        )
        labels.append("trained until validation success stops rising (*_long)")
    if show_paper:
        ref = [(xi, PAPER_FIG4[r["name"]]) for xi, r in zip(x, rows) if r["name"] in PAPER_FIG4]
        if ref:
            ax.scatter(*zip(*ref), marker="_", s=450, color="black", linewidths=2.5, zorder=5)
            handles.append(
                Line2D([], [], color="black", marker="_", ls="none", markersize=14, mew=2.5)
            )
            labels.append("the paper's bar")
    ax.set_xticks(x, [f"L={MAX_LENS[j]}" for _, j, _ in chosen], fontsize=9)
    centres = [x[[g == group for g, _, _ in chosen]].mean() for group in groups]
    names = ax.secondary_xaxis("bottom")
    names.set_xticks(centres, [group_name(g) for g in groups], fontsize=9)
    names.tick_params(length=0, pad=16)
    names.spines["bottom"].set_visible(False)
    names.set_xlabel("L: the longest sub-trajectory the policy is trained on", fontsize=9)
    ax.set_ylabel("navigation success rate")
    ax.set_ylim(0, 1)
    ax.grid(axis="y", alpha=0.3)
    ax.spines[["top", "right"]].set_visible(False)
    ax.set_title(
        f"(a) data efficiency: success on the navigation test{_episodes_note(rows)}", fontsize=10
    )
    fig.legend(
        handles,
        labels,
        handler_map={tuple: HandlerTuple(ndivide=None, pad=0)},
        loc="outside lower center",
        ncol=len(handles) if len(handles) <= 3 else 2,
        frameon=False,
        fontsize=9,
    )
    return fig


def group_name(group: str) -> str:
    """The name of a bar group of Figure 4 (a): ``'PTZ (all noises), 2k'`` or ``'end-to-end, 30k'``."""
    return "PTZ (all noises), 2k" if group == "2k_ptz" else f"end-to-end, {group}"


def _success_along_x(ax, y, labels, fontsize: int) -> None:
    """A horizontal bar chart's axes: ``labels`` at ``y`` top to bottom, success 0..1 along x, light grid."""
    ax.set_yticks(y, labels, fontsize=fontsize)
    ax.invert_yaxis()
    ax.tick_params(axis="y", length=0)
    ax.set_xlabel("navigation success rate")
    ax.set_xlim(0, 1)
    ax.grid(axis="x", alpha=0.3)
    ax.spines[["top", "right"]].set_visible(False)


def plot_fig4b(results: Mapping, show_paper: bool = True):
    """Figure 4 (b), the encoder ablation: the PTZ policy (D_2k, L = 1) with each Table 1 encoder.

    Parameters
    ----------
    results : the content of ``fig4.json`` (:func:`ptzlab.paper.results.load_fig4`).
    show_paper : mark the paper's bar heights (black ticks).

    Returns
    -------
    matplotlib.figure.Figure or None
        one axis with a horizontal bar per encoder (its name on the y axis, the paper's beside it where it
        differs), success on x with its 95 % Wilson interval; None when no policy of (b) is in ``results``.
    """
    chosen = fig4b_rows(results)
    if not chosen:
        return None
    rows = [r for _, r in chosen]
    labels = []
    for e, r in chosen:
        label = encoder_name(e)
        if r["name"] in PAPER_FIG4_NAMES:
            label += f" ({paper_encoder_note(r['name']).removeprefix('; ')})"
        elif r["name"] not in PAPER_FIG4:
            label += " (ours)"
        labels.append(wrap(label))
    y = np.arange(len(rows))
    colours = [
        ABLATION_COLOURS[ABLATION_ENCODERS.index(e) % len(ABLATION_COLOURS)] for e, _ in chosen
    ]
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 1.8 + 0.36 * len(rows)), layout="constrained")
    ax.barh(
        y,
        [r["success"] for r in rows],
        height=0.75,
        color=colours,
        xerr=_interval(rows),
        ecolor="#333333",
        capsize=3,
    )
    handles = [
        Line2D(
            [],
            [],
            color="#333333",
            marker="_",
            ls="none",
            markersize=10,
            label="95 % Wilson interval",
        )
    ]
    if show_paper:
        ref = [(PAPER_FIG4[r["name"]], yi) for yi, r in zip(y, rows) if r["name"] in PAPER_FIG4]
        if ref:
            ax.scatter(*zip(*ref), marker="|", s=300, color="black", linewidths=2.5, zorder=5)
            handles.append(
                Line2D(
                    [],
                    [],
                    color="black",
                    marker="|",
                    ls="none",
                    markersize=14,
                    mew=2.5,
                    label="the paper's bar",
                )
            )
    _success_along_x(ax, y, labels, fontsize=9)
    ax.set_title(
        f"(b) the PTZ policy (2k, L=1) with encoders pre-trained on other data{_episodes_note(rows)}",
        fontsize=10,
    )
    _below_legend(fig, handles, ncol=2)
    return fig


def fig4c_rows(results: Mapping) -> list[tuple[dict, dict | None]]:
    """Figure 4 (c)'s policies present in ``results`` (panel ``'c'``, in bar order) with the paper-recipe row
    each extends (``ptzlab.paper.fig4.search.paper_recipe_row``), or None."""
    # lazy: the search rows' provenance loads the world (pymunk); plots stay importable without it
    from ptzlab.paper.fig4.search import panel_c_records, paper_recipe_row

    by_name = {r["name"]: r for r in results.get("policies", [])}
    return [(r, by_name.get(paper_recipe_row(r["name"]))) for r in panel_c_records(results)]


def search_label(record: Mapping) -> str:
    """A panel (c) bar's name: the policy family and what search it learnt or was given."""
    search = record.get("search") or {}
    family = (
        "end-to-end, " + record["data"]
        if record.get("encoder") is None
        else f"PTZ ({encoder_name(record['encoder'])}), {record['data']}"
    ) + f", L={record['max_len']}"
    if "rule_px" in search:
        return f"{family} + rule: turn left within {search['rule_px']:g} px of (0, 0)"
    chosen = (
        search.get("chosen")
        or ((record.get("train") or {}).get("config") or {}).get("search")
        or {}
    )
    what = (
        f"{chosen.get('label', '?').replace('_', ' ')}, share {chosen.get('share', float('nan')):g}"
    )
    trained = ", stopped on validation success" if record["name"].endswith(LONG_SUFFIX) else ""
    return f"{family} + search pairs ({what}){trained}"


def plot_fig4c(results: Mapping, show_paper: bool = False):
    """Figure 4 (c), ours: each policy trained with search pairs (or given the search rule) beside the paper's
    recipe of the same family (light bar), with 95 % Wilson intervals; None when no (c) policy is present.
    ``show_paper`` is accepted for the same call as (a) and (b); the paper has no such bars."""
    chosen = fig4c_rows(results)
    if not chosen:
        return None
    y = np.arange(len(chosen), dtype=float)
    fig, ax = plt.subplots(figsize=(WIDTH_IN, 1.8 + 0.5 * len(chosen)), layout="constrained")
    rows = [r for r, _ in chosen]
    ax.barh(
        y - 0.2,
        [r["success"] for r in rows],
        height=0.4,
        color="#1f77b4",
        xerr=_interval(rows),
        ecolor="#333333",
        capsize=3,
    )
    base = [(yi, b) for yi, (_, b) in zip(y, chosen) if b is not None]
    if base:
        ax.barh(
            [yi + 0.2 for yi, _ in base],
            [b["success"] for _, b in base],
            height=0.4,
            color="#aec7e8",
            xerr=_interval([b for _, b in base]),
            ecolor="#777777",
            capsize=2,
        )
    _success_along_x(ax, y, [wrap(search_label(r), 46) for r in rows], fontsize=8)
    ax.set_title(f"(c) ours: policies that learn to search{_episodes_note(rows)}", fontsize=10)
    handles = [
        Patch(color="#1f77b4", label="with search"),
        Patch(
            color="#aec7e8",
            label="without search pairs: the paper's recipe (*_long: the *_long row)",
        ),
        Line2D(
            [],
            [],
            color="#333333",
            marker="_",
            ls="none",
            markersize=10,
            label="95 % Wilson interval",
        ),
    ]
    _below_legend(fig, handles, ncol=3)
    return fig


def plot_fig4(results: Mapping, out_dir, show_paper: bool = True) -> list[Path]:
    """Write Figure 4 (a), (b) and (c) as PNGs (``fig4a_data_efficiency.png``, ``fig4b_noise_ablation.png``,
    ``fig4c_search.png``).

    Parameters
    ----------
    results : the content of ``fig4.json``.
    out_dir : str or Path
        the folder to write to (created when missing).
    show_paper : mark the paper's bar heights.

    Returns
    -------
    list of Path
        the PNGs written (a panel none of whose policies is in ``results`` is skipped).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for plot, fname in (
        (plot_fig4a, "fig4a_data_efficiency.png"),
        (plot_fig4b, "fig4b_noise_ablation.png"),
        (plot_fig4c, "fig4c_search.png"),
        (_plot_curves_of(out_dir), LEARNING_CURVES_PNG),
    ):
        fig = plot(results, show_paper=show_paper)
        if fig is None:
            continue
        path = out_dir / fname
        try:
            with atomic_output(
                path
            ) as tmp:  # the output layer: whole files only, a full disk one line
                fig.savefig(tmp, dpi=100, format="png")
        finally:
            plt.close(fig)
        paths.append(path)
    return paths


LEARNING_CURVES_PNG = "fig4_e2e_learning_curves.png"


def _plot_curves_of(out_dir: Path):
    """``plot(results, show_paper)`` drawing the end-to-end learning curves: the ``*_long`` rows' and the
    learning-rate candidates' of ``out_dir``'s choice file (``ptzlab.paper.fig4.long``)."""
    return lambda results, show_paper: plot_learning_curves(
        learning_curves(results, read_lr_choice(out_dir / LR_CHOICE_FILE)),
        reference_successes(results),
    )


def plot_learning_curves(
    curves: Mapping[str, Mapping[str, Sequence[Mapping]]],
    references: Mapping[str, Mapping[str, float]] | None = None,
    columns: int = 3,
):
    """Small multiples, a panel per family: validation success (top) and validation loss (below) against
    training steps, one line per run, the loss-stopped rows' validation success as gray horizontal lines.

    Parameters
    ----------
    curves : panel title -> label -> the run's validations, each a mapping with ``step`` (int),
        ``val_success`` (in [0, 1], drawn as dots), ``val_success_mean`` (the smoothed one, drawn as a line;
        ``val_success`` without it) and ``val_loss`` (float), as ``ptzlab.paper.fig4.long.learning_curves``
        gives them.
    references : panel title -> label -> a validation success drawn as a gray horizontal line (dashed,
        then dotted) in that panel, e.g. the loss-stopped rows'.
    columns : panels per row of the figure.

    Returns
    -------
    matplotlib.figure.Figure or None (no curve).
    """
    panels = {title: {label: c for label, c in runs.items() if c} for title, runs in curves.items()}
    panels = {title: runs for title, runs in panels.items() if runs}
    if not panels:
        return None
    columns = min(columns, len(panels))
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(
        2 * rows,
        columns,
        figsize=(WIDTH_IN, 3.3 * rows + 0.4),
        height_ratios=[1.7, 1.0] * rows,
        sharex="col",
        layout="constrained",
        squeeze=False,
    )
    for i, (title, runs) in enumerate(panels.items()):
        ax_s, ax_l = (
            axes[2 * (i // columns), i % columns],
            axes[2 * (i // columns) + 1, i % columns],
        )
        for label, c in runs.items():
            steps = [p["step"] for p in c]
            (line,) = ax_s.plot(
                steps, [p.get("val_success_mean", p["val_success"]) for p in c], label=label
            )
            ax_s.plot(steps, [p["val_success"] for p in c], ".", color=line.get_color(), alpha=0.4)
            ax_l.plot(steps, [p["val_loss"] for p in c], marker=".", ms=3, color=line.get_color())
        for (label, value), style in zip(
            (references or {}).get(title, {}).items(), ("--", ":", "-.")
        ):
            ax_s.axhline(value, ls=style, lw=1, color="gray", label=label)
        ax_s.set_title(title, fontsize=9)
        ax_s.set_ylim(0, 1)
        ax_s.legend(fontsize=6, loc="best", frameon=False)
        ax_l.set_xlabel("training steps", fontsize=8)
        if i % columns == 0:
            ax_s.set_ylabel("validation success", fontsize=8)
            ax_l.set_ylabel("validation loss", fontsize=8)
    for ax in axes.flat:
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.spines[["top", "right"]].set_visible(False)
    for j in range(len(panels), rows * columns):  # the empty places of the last row
        axes[2 * (j // columns), j % columns].set_visible(False)
        axes[2 * (j // columns) + 1, j % columns].set_visible(False)
    fig.suptitle(
        "End-to-end policies trained until validation success stops rising\n"
        "dots: each validation; line: the stop rule's running mean; below: cross-entropy on the "
        "validation split",
        fontsize=9,
    )
    return fig


def plot_ours_vs_paper(results: Mapping, ax=None):
    """Horizontal bars: our success (with its 95 % interval) beside the paper's, for every policy both have.

    Parameters
    ----------
    results : the content of ``fig4.json``.
    ax : matplotlib Axes to draw on; a new figure when None.

    Returns
    -------
    matplotlib.axes.Axes
        one pair of bars per policy (:func:`policy_label` on the y axis), the legend below the axes.
    """
    rows = [r for r in results.get("policies", []) if r["name"] in PAPER_FIG4]
    if ax is None:
        fig, ax = plt.subplots(figsize=(WIDTH_IN, 1.8 + 0.34 * len(rows)), layout="constrained")
        fig.suptitle("Figure 4: our navigation success beside the paper's", fontsize=10)
    y = np.arange(len(rows))
    ax.barh(
        y - 0.2,
        [r["success"] for r in rows],
        0.4,
        xerr=_interval(rows),
        color=OURS_COLOUR,
        capsize=2,
        label="ours (95 % Wilson interval)",
    )
    ax.barh(y + 0.2, [PAPER_FIG4[r["name"]] for r in rows], 0.4, label="the paper", **PAPER_STYLE)
    ax.set_yticks(y, [policy_label(r["name"]) for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.tick_params(axis="y", length=0)
    ax.set_xlabel("navigation success rate")
    ax.set_xlim(0, 1)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False, fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)
    return ax


# ------------------------------------------------------------------------------------ loss curves
def _history_arrays(history) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(steps, losses, stages or None) from a loss sequence or a mapping with 'loss' (+ 'step', 'stage')."""
    if isinstance(history, Mapping):
        if "loss" not in history:
            raise ValueError(f"a history mapping needs a 'loss' entry, got keys {sorted(history)}")
        loss = np.asarray(history["loss"], dtype=float)
        steps = history.get("step", history.get("steps"))
        steps = np.arange(1, len(loss) + 1) if steps is None else np.asarray(steps, dtype=float)
        stage = history.get("stage")
        stage = None if stage is None else np.asarray(stage)
    else:
        loss = np.asarray(history, dtype=float)
        steps, stage = np.arange(1, len(loss) + 1), None
    if loss.ndim != 1:
        raise ValueError(f"a loss history must be a 1-D sequence, got shape {loss.shape}")
    if steps.shape != loss.shape or (stage is not None and stage.shape != loss.shape):
        raise ValueError(f"history steps/stages must match the {loss.size} losses")
    return steps, loss, stage


def smooth_losses(loss: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average of a 1-D float array (same length; the first values average fewer)."""
    loss = np.asarray(loss, dtype=float)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    csum = np.cumsum(np.insert(loss, 0, 0.0))
    idx = np.arange(1, loss.size + 1)
    lo = np.maximum(idx - window, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


def plot_loss_curves(
    histories: Sequence,
    labels: Sequence[str],
    ax=None,
    window: int | None = None,
    logy: bool = True,
    title: str = "training loss (L1)",
    reference: Mapping | None = None,
):
    """Training-loss curves of several runs on one axis, raw (faint) and smoothed.

    Parameters
    ----------
    histories : sequence of runs; each a 1-D sequence of per-step losses, or a mapping with ``'loss'``
        and optionally ``'step'`` (same length) and ``'stage'`` (curriculum stage per entry; a dotted
        vertical line marks where it changes), e.g. ``ptzlab.training.train.train_ptz(...).history``. An empty
        run (too short to log a step) is listed in the legend as such.
    labels : one legend label per run.
    ax : matplotlib Axes to draw on; a new figure when None.
    window : moving-average window in entries; default about 1/25 of the longest run.
    logy : log-scaled loss axis.
    title : axis title.
    reference : mapping label -> loss, optional
        Horizontal dashed lines, e.g. ``{'best constant guess': constant_guess_loss(1.0)}``.

    Returns
    -------
    matplotlib.figure.Figure
        with one smoothed line per run labelled by ``labels`` (plus a faint raw line each) and one
        labelled dashed line per ``reference`` entry; the legend sits below the axis.
    """
    histories, labels = list(histories), list(labels)
    if len(histories) != len(labels) or not histories:
        raise ValueError(
            f"need one label per history and at least one run; got {len(histories)} "
            f"histories and {len(labels)} labels"
        )
    parsed = [_history_arrays(h) for h in histories]
    if window is None:
        window = max(1, max(loss.size for _, loss, _ in parsed) // 25)
    if ax is None:
        fig, ax = plt.subplots(figsize=(WIDTH_IN, 4.2), layout="constrained")
    else:
        fig = ax.figure
    for (steps, loss, stage), label, colour in zip(
        parsed, labels, plt.rcParams["axes.prop_cycle"].by_key()["color"] * len(parsed)
    ):
        if loss.size == 0:  # a run too short to log a step: say so instead of failing
            ax.plot([], [], color=colour, lw=2, label=f"{label} (no steps logged)")
            continue
        ax.plot(steps, loss, color=colour, alpha=0.25, lw=0.8)
        ax.plot(steps, smooth_losses(loss, window), color=colour, lw=2, label=label)
        if stage is not None:
            for k in np.flatnonzero(stage[1:] != stage[:-1]) + 1:
                ax.axvline(steps[k], color=colour, ls=":", lw=1.2)
    for (name, value), colour in zip(
        (reference or {}).items(), ("black", "gray", "tab:brown", "tab:pink")
    ):
        ax.axhline(
            float(value), color=colour, ls="--", lw=1.2, label=f"{name} ({float(value):.3f})"
        )
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("L1 loss (mean over p, t, z)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False, fontsize=8)
    return fig


def plot_row_histories(
    rows: Sequence[Mapping],
    trains: Sequence[str] | None = None,
    domain: str = "photos",
    title: str = "training loss of the shipped encoders",
):
    """Loss curves of the runs behind Table 1, from the ``history`` that ``ptzlab.paper.table1`` stores per row.

    Parameters
    ----------
    rows : the output of :func:`ptzlab.paper.results.load_table1`.
    trains : training sets to show, in order (default: every row of ``domain`` that has a history).
        Names without a row or without a history are skipped.
    domain : which domain's rows to read (a row's history is the same for both domains).
    title : axis title.

    Returns
    -------
    matplotlib.figure.Figure or None
        :func:`plot_loss_curves` of the chosen runs (dotted lines: where stage 2 began); None when no
        chosen row has a history (e.g. results written before histories were recorded).
    """
    by_train = {
        r["train"]: r
        for r in ordered_rows(list(rows), domain)
        if isinstance(r.get("history"), Mapping) and r["history"].get("loss")
    }
    names = [n for n in (trains if trains is not None else by_train) if n in by_train]
    if not names:
        return None
    return plot_loss_curves(
        [by_train[n]["history"] for n in names], [ROW_LABELS.get(n, n) for n in names], title=title
    )
