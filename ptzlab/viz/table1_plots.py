"""Table 1 of the paper next to ours: loading ``assets/results/table1.json``, tables, bar plots, loss curves.

The paper's numbers (:data:`PAPER_TABLE1`) are Table 1 of

    Yanwei Wang, Ching-Yun Ko and Pulkit Agrawal, "Visual Pre-training for Navigation: What Can We Learn
    from Noise?" (MIT; arXiv:2207.00052), measured on 2300 natural home images rendered from Gibson scenes
    by Habitat-Sim, with a ResNet-18 at 128 x 128 px crops.

Ours come from ``python -m ptzlab table1`` (``ptzlab.table1``), which writes a JSON file with a list
``rows``; each row is a dict with

``train``               the training data (``'all_noise'``, ``'fractal'``, ``'rooms_no_nonoverlap'``, ...)
``domain``              the natural test domain, ``'photos'`` or ``'rooms'``
``overlap_iou``         ``[mean, std]`` over 5 evaluation passes, fractions in [0, 1]
``nonoverlap_success``  ``[mean, std]``, fractions in [0, 1]
``in_domain``           the same two metrics on held-out images of the row's own training distribution
``in_domain_grey``      the same, on those images in greyscale (optional)
``train_seconds``, ``steps``, ``machine``, ``seed``

All numbers inside this module are fractions in [0, 1]; tables and plots show them as percentages.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ptzlab.runtime import assets_dir

METRICS = ("overlap_iou", "nonoverlap_success")
METRIC_LABELS = {"overlap_iou": "Overlap-IoU", "nonoverlap_success": "Non-overlap success"}
DOMAINS = ("photos", "rooms")

# Table 1 of Wang, Ko & Agrawal (arXiv:2207.00052), as fractions: (mean, std) over evaluation passes.
# Our natural "rooms" rows stand in for the paper's Habitat rows (trained on static renders of the
# training scenes). The paper reports that Gaussian noise fails but gives no numbers for it, and it has
# no dead-leaves or spectral rows: those are None.
PAPER_TABLE1: dict[str, dict | None] = {
    "shapes": {"overlap_iou": (0.721, 0.004), "nonoverlap_success": (0.482, 0.011)},
    "perlin": {"overlap_iou": (0.616, 0.004), "nonoverlap_success": (0.653, 0.006)},
    "fractal": {"overlap_iou": (0.873, 0.005), "nonoverlap_success": (0.801, 0.006)},
    "all_noise": {"overlap_iou": (0.922, 0.001), "nonoverlap_success": (0.932, 0.005)},
    "rooms": {"overlap_iou": (0.971, 0.001), "nonoverlap_success": (0.988, 0.001)},
    "rooms_no_nonoverlap": {"overlap_iou": (0.964, 0.001), "nonoverlap_success": (0.015, 0.001)},
    "fractal_no_curriculum": {"overlap_iou": (0.780, 0.004), "nonoverlap_success": (0.027, 0.003)},
    "gaussian": None,
    "dead_leaves": None,
    "spectral": None,
    "all_noise_plus": None,
    "all_noise_tiled": None,
}
PAPER_CITATION = (
    "Wang, Ko & Agrawal, 'Visual Pre-training for Navigation: What Can We Learn from Noise?', "
    "Table 1 (2300 Gibson home images, ResNet-18, 128 px crops)"
)

# Display order and names: the paper's rows first, then the Gaussian control and our extra noises.
ROW_ORDER = (
    "shapes", "perlin", "fractal", "all_noise", "rooms", "rooms_no_nonoverlap",
    "fractal_no_curriculum", "gaussian", "dead_leaves", "spectral", "all_noise_wide_zoom", "all_noise_plus",
    "all_noise_tiled",
)
ROW_LABELS = {
    "shapes": "shapes",
    "perlin": "Perlin",
    "fractal": "fractal",
    "all_noise": "all noises",
    "rooms": "rooms (natural; paper: Habitat)",
    "rooms_no_nonoverlap": "rooms w/o non-overlap",
    "fractal_no_curriculum": "fractal w/o curriculum",
    "gaussian": "Gaussian (control)",
    "dead_leaves": "dead leaves (ours)",
    "spectral": "spectral 1/f (ours)",
    "all_noise_wide_zoom": "all noises, zoom 0.25-1 (ours)",
    "all_noise_plus": "all noises + dead leaves + spectral (ours)",
    "all_noise_tiled": "all noises + dead leaves + spectral + tiled (ours)",
}

REQUIRED_KEYS = ("train", "domain", "overlap_iou", "nonoverlap_success")


class Table1NotFoundError(FileNotFoundError, ValueError):
    """The results file does not exist yet; the message names the command that writes it."""


def default_table1_path() -> Path:
    """``assets/results/table1.json``, written by ``python -m ptzlab table1``."""
    return assets_dir() / "results" / "table1.json"


def _mean_std(value, where: str) -> tuple[float, float]:
    """Read a ``[mean, std]`` pair (or a bare mean, std 0) of fractions; ValueError names ``where``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        pair = (float(value), 0.0)
    elif isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        pair = (float(value[0]), float(value[1]))
    else:
        raise ValueError(f"{where} must be [mean, std] (fractions in [0, 1]), got {value!r}")
    mean, std = pair
    if not (0.0 <= mean <= 1.0) or not (std >= 0.0) or math.isnan(std):
        raise ValueError(f"{where} = {value!r}: the mean must lie in [0, 1] and the std be >= 0")
    return pair


def validate_row(row: Mapping, index: int = 0) -> dict:
    """Check one results row and return a normalised copy.

    Parameters
    ----------
    row : mapping with at least ``train`` (str), ``domain`` (str), ``overlap_iou`` and
        ``nonoverlap_success`` (each ``[mean, std]`` fractions in [0, 1]); ``in_domain``,
        ``in_domain_grey`` and ``tta`` (mappings with the same two metrics; ``tta`` also has ``views``)
        and the bookkeeping keys are optional.
    index : position of the row in the file, used in error messages.

    Returns
    -------
    dict
        the row with both metrics (and those of ``in_domain`` / ``in_domain_grey`` / ``tta``, when present)
        as ``(mean, std)`` tuples.
    """
    if not isinstance(row, Mapping):
        raise ValueError(f"table1 row {index} must be a dict, got {type(row).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in row]
    if missing:
        raise ValueError(f"table1 row {index} ({row.get('train', '?')}) lacks the keys {missing}")
    out = dict(row)
    for metric in METRICS:
        out[metric] = _mean_std(row[metric], f"row {index} ({row['train']}/{row['domain']}) {metric}")
    for key in ("in_domain", "in_domain_grey", "tta"):
        scores = row.get(key)
        if scores is None:
            continue
        if not isinstance(scores, Mapping):
            raise ValueError(f"row {index} {key} must be a dict of metrics, got {scores!r}")
        out[key] = {**scores, **{m: _mean_std(scores[m], f"row {index} {key} {m}") for m in METRICS if m in scores}}
    return out


def load_table1(path=None) -> list[dict]:
    """Read the rows of a Table 1 results file.

    Parameters
    ----------
    path : str or Path, optional
        defaults to ``assets/results/table1.json`` (see :func:`default_table1_path`).

    Returns
    -------
    list of dict
        one dict per (training data, test domain), validated by :func:`validate_row`: metrics as
        ``(mean, std)`` fractions in [0, 1].

    Raises
    ------
    Table1NotFoundError
        when the file does not exist (the message names ``python -m ptzlab table1``).
    ValueError
        when it is not JSON with a list ``rows`` of well-formed rows.
    """
    path = Path(path) if path is not None else default_table1_path()
    if not path.is_file():
        raise Table1NotFoundError(
            f"{path} does not exist yet: write it with `python -m ptzlab table1 --preset classroom`"
        )
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    rows = data.get("rows") if isinstance(data, Mapping) else None
    if not isinstance(rows, list):
        raise ValueError(f"{path} must hold a JSON object with a list 'rows'")
    return [validate_row(row, i) for i, row in enumerate(rows)]


def _ordered(rows: Sequence[Mapping], domain: str | None) -> list[Mapping]:
    """Rows of one domain (or all) in :data:`ROW_ORDER`, unknown training sets last, alphabetically."""
    if domain is not None and domain not in DOMAINS:
        raise ValueError(f"domain must be one of {DOMAINS} or None, got {domain!r}")
    chosen = [r for r in rows if domain is None or r["domain"] == domain]
    rank = {name: i for i, name in enumerate(ROW_ORDER)}
    return sorted(
        chosen,
        key=lambda r: (rank.get(r["train"], len(ROW_ORDER)), r["train"], DOMAINS.index(r["domain"])
                       if r["domain"] in DOMAINS else len(DOMAINS)),
    )


def paper_value(train: str, metric: str) -> tuple[float, float] | None:
    """The paper's ``(mean, std)`` fraction for a row and metric, or None when the paper has none."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    entry = PAPER_TABLE1.get(train)
    return None if entry is None else entry[metric]


def table1_frame(rows: Sequence[Mapping], domain: str | None = None) -> list[dict]:
    """Flat records, one per row (and domain), ours next to the paper's, in percent.

    Parameters
    ----------
    rows : the output of :func:`load_table1` (or rows in the same form).
    domain : ``'photos'``, ``'rooms'`` or None for both.

    Returns
    -------
    list of dict
        keys ``train``, ``label``, ``domain``, ``ours_overlap_iou``, ``ours_overlap_iou_std``,
        ``paper_overlap_iou``, ``paper_overlap_iou_std`` and the same four for ``nonoverlap_success``
        (percent; the paper's are None where it has no number), ``in_domain_overlap_iou``,
        ``in_domain_nonoverlap_success``, the same two for ``in_domain_grey`` and for ``tta`` (the
        answers pooled over ``tta_views`` symmetric views; percent or None), ``train_minutes``, ``steps``.
        ``pandas.DataFrame(records)`` turns it into a frame when pandas is installed.
    """
    records = []
    for raw in _ordered([validate_row(r, i) for i, r in enumerate(rows)], domain):
        rec = {"train": raw["train"], "label": ROW_LABELS.get(raw["train"], raw["train"]),
               "domain": raw["domain"]}
        for metric in METRICS:
            mean, std = raw[metric]
            rec[f"ours_{metric}"] = 100.0 * mean
            rec[f"ours_{metric}_std"] = 100.0 * std
            paper = paper_value(raw["train"], metric)
            rec[f"paper_{metric}"] = None if paper is None else 100.0 * paper[0]
            rec[f"paper_{metric}_std"] = None if paper is None else 100.0 * paper[1]
        for key in ("in_domain", "in_domain_grey", "tta"):
            scores = raw.get(key) or {}
            for metric in METRICS:
                rec[f"{key}_{metric}"] = (100.0 * scores[metric][0]) if metric in scores else None
        rec["tta_views"] = (raw.get("tta") or {}).get("views")
        seconds = raw.get("train_seconds")
        rec["train_minutes"] = None if seconds is None else float(seconds) / 60.0
        rec["steps"] = raw.get("steps")
        records.append(rec)
    return records


def _pct(mean, std=None) -> str:
    if mean is None:
        return "—"
    return f"{mean:.1f}" if std is None else f"{mean:.1f} ± {std:.1f}"


def table1_markdown(rows: Sequence[Mapping], domain: str | None = None) -> str:
    """A markdown table of ours next to the paper's numbers (percent, mean ± std over 5 passes).

    Parameters
    ----------
    rows : the output of :func:`load_table1`.
    domain : ``'photos'``, ``'rooms'`` or None for both (then a ``domain`` column is shown).

    Returns
    -------
    str
        a GitHub-flavoured markdown table, one line per row, and a footnote citing the paper.
    """
    records = table1_frame(rows, domain)
    head = ["trained on"] + (["test domain"] if domain is None else []) + [
        "Overlap-IoU (ours)", "Overlap-IoU (paper)", "Non-overlap (ours)", "Non-overlap (paper)",
        "in-domain IoU / non-overlap", "in-domain grey", "pooled views IoU / non-overlap", "train min",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rec in records:
        cells = [rec["label"]] + ([rec["domain"]] if domain is None else [])
        for metric in METRICS:
            cells.append(_pct(rec[f"ours_{metric}"], rec[f"ours_{metric}_std"]))
            cells.append(_pct(rec[f"paper_{metric}"], rec[f"paper_{metric}_std"]))
        for key in ("in_domain", "in_domain_grey"):
            cells.append(f"{_pct(rec[f'{key}_overlap_iou'])} / {_pct(rec[f'{key}_nonoverlap_success'])}")
        cells.append("—" if rec["tta_views"] is None else
                     f"{_pct(rec['tta_overlap_iou'])} / {_pct(rec['tta_nonoverlap_success'])} ({rec['tta_views']})")
        cells.append("—" if rec["train_minutes"] is None else f"{rec['train_minutes']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"Paper: {PAPER_CITATION}. Percent, mean ± std over evaluation passes of fresh random pairs "
                 "(5 for the shipped table). Pooled views: the same encoder's answers on the same test pairs "
                 "pooled over that many flips and rotations of both views (test-time augmentation, "
                 "`ptzlab.tta`); the paper's numbers are single answers.")
    return "\n".join(lines)


def plot_table1(rows: Sequence[Mapping], domain: str = "photos"):
    """Grouped bars, ours vs the paper's, for Overlap-IoU and non-overlap success, with std error bars.

    Parameters
    ----------
    rows : the output of :func:`load_table1`.
    domain : ``'photos'`` or ``'rooms'``: which of our test domains to show.

    Returns
    -------
    matplotlib.figure.Figure
        two axes (Overlap-IoU, non-overlap success), percent on y; per axis one bar container labelled
        ``'ours (<domain>)'`` with a bar per row and one labelled ``'paper (Habitat test set)'`` with a
        bar per row the paper reports.
    """
    import matplotlib.pyplot as plt

    if domain not in DOMAINS:
        raise ValueError(f"domain must be one of {DOMAINS}, got {domain!r}")
    records = table1_frame(rows, domain)
    if not records:
        raise ValueError(f"no rows for domain {domain!r} in the results (domains present: "
                         f"{sorted({r['domain'] for r in rows})})")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True, constrained_layout=True)
    x = np.arange(len(records))
    width = 0.4
    for ax, metric in zip(axes, METRICS):
        ours = [r[f"ours_{metric}"] for r in records]
        ours_err = [r[f"ours_{metric}_std"] for r in records]
        ax.bar(x - width / 2, ours, width, yerr=ours_err, capsize=3, color="tab:blue",
               label=f"ours ({domain})")
        with_paper = [i for i, r in enumerate(records) if r[f"paper_{metric}"] is not None]
        if with_paper:
            ax.bar(x[with_paper] + width / 2, [records[i][f"paper_{metric}"] for i in with_paper], width,
                   yerr=[records[i][f"paper_{metric}_std"] for i in with_paper], capsize=3,
                   color="lightgray", edgecolor="gray", hatch="//", label="paper (Habitat test set)")
        for i, r in enumerate(records):
            if r[f"paper_{metric}"] is None:
                ax.text(x[i] + width / 2, 2, "n/a", ha="center", va="bottom", fontsize=7, color="gray")
        ax.set_title(METRIC_LABELS[metric])
        ax.set_xticks(x, [r["label"] for r in records], rotation=35, ha="right", fontsize=8)
        ax.set_ylim(0, 105)
        ax.axhline(90, color="tab:green", lw=0.8, ls="--")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("percent (mean ± std over 5 passes)")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"Table 1: PTZ encoders tested on {domain} (dashed: the 90 % target)")
    return fig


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


def plot_loss_curves(histories: Sequence, labels: Sequence[str], ax=None, window: int | None = None,
                     logy: bool = True, title: str = "training loss (L1)", reference: Mapping | None = None):
    """Training-loss curves of several runs on one axis, raw (faint) and smoothed.

    Parameters
    ----------
    histories : sequence of runs; each a 1-D sequence of per-step losses, or a mapping with ``'loss'``
        and optionally ``'step'`` (same length) and ``'stage'`` (curriculum stage per entry; a dotted
        vertical line marks where it changes), e.g. ``ptzlab.train.train_ptz(...).history``. An empty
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
        labelled dashed line per ``reference`` entry.
    """
    import matplotlib.pyplot as plt

    histories, labels = list(histories), list(labels)
    if len(histories) != len(labels) or not histories:
        raise ValueError(f"need one label per history and at least one run; got {len(histories)} "
                         f"histories and {len(labels)} labels")
    parsed = [_history_arrays(h) for h in histories]
    if window is None:
        window = max(1, max(loss.size for _, loss, _ in parsed) // 25)
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 3.8), constrained_layout=True)
    else:
        fig = ax.figure
    for (steps, loss, stage), label, colour in zip(parsed, labels, plt.rcParams["axes.prop_cycle"]
                                                    .by_key()["color"] * len(parsed)):
        if loss.size == 0:  # a run too short to log a step: say so instead of failing
            ax.plot([], [], color=colour, lw=2, label=f"{label} (no steps logged)")
            continue
        ax.plot(steps, loss, color=colour, alpha=0.25, lw=0.8)
        ax.plot(steps, smooth_losses(loss, window), color=colour, lw=2, label=label)
        if stage is not None:
            for k in np.flatnonzero(stage[1:] != stage[:-1]) + 1:
                ax.axvline(steps[k], color=colour, ls=":", lw=1.2)
    for (name, value), colour in zip((reference or {}).items(), ("black", "gray", "tab:brown", "tab:pink")):
        ax.axhline(float(value), color=colour, ls="--", lw=1.2, label=f"{name} ({float(value):.3f})")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("L1 loss")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


COLLAPSE_PCT = 20.0  # non-overlap success below this counts as "collapsed"
KEPT_PCT = 50.0  # non-overlap success at or above this counts as "kept" (the paper's curriculum row: 80.1)
CLOSE_PCT = 10.0  # "comes close": within this many points


def _clearly_above(a: tuple[float, float], b: tuple[float, float]) -> bool | None:
    """True if mean a exceeds mean b by more than twice their combined std, False if b exceeds a so,
    None (too close to call) otherwise; inputs are (mean, std) in percent."""
    margin = 2.0 * math.hypot(a[1], b[1])
    if a[0] - b[0] > margin:
        return True
    if b[0] - a[0] > margin:
        return False
    return None


def paper_findings(rows: Sequence[Mapping], domain: str = "photos") -> list[dict]:
    """Check the paper's qualitative findings against our rows of one domain, by fixed rules.

    Findings and rules (percent; "clearly" = by more than twice the combined std of the two cells):

    1. fractal beats Perlin and shapes: fractal's Overlap-IoU clearly above both.
    2. all noises beats every single noise (shapes, Perlin, fractal): its Overlap-IoU clearly above each.
    3. all noises comes close to natural (rooms) training: within 10 points on both metrics.
    4. without non-overlap pairs (rooms w/o non-overlap) non-overlap success collapses: below 20.
    5. without the curriculum, fractal's non-overlap success collapses: below 20.
    6. with the curriculum, fractal keeps non-overlap success: at least 50 (the paper: 80.1).
    7. Gaussian noise fails: its Overlap-IoU more than 10 points below all noises'.

    Returns
    -------
    list of dict
        keys ``finding`` (str), ``verdict`` ('agrees', 'disagrees', 'too close to call' or
        'not checked' when a row is missing), ``holds`` (True, False or None) and ``evidence`` (str,
        our numbers).
    """
    by_train = {r["train"]: r for r in _ordered([validate_row(r, i) for i, r in enumerate(rows)], domain)}

    def cell(train, metric):
        mean, std = by_train[train][metric]
        return 100.0 * mean, 100.0 * std

    def fmt(train, metric):
        return f"{cell(train, metric)[0]:.1f}"

    out = []

    def add(finding, needed, rule):
        if not all(n in by_train for n in needed):
            missing = [n for n in needed if n not in by_train]
            out.append({"finding": finding, "verdict": "not checked", "holds": None,
                        "evidence": f"no {domain} rows for {', '.join(missing)}"})
            return
        holds, evidence = rule()
        verdict = {True: "agrees", False: "disagrees", None: "too close to call"}[holds]
        out.append({"finding": finding, "verdict": verdict, "holds": holds, "evidence": evidence})

    def beats(winner, others):
        def rule():
            results = [_clearly_above(cell(winner, "overlap_iou"), cell(o, "overlap_iou")) for o in others]
            holds = False if False in results else (None if None in results else True)
            parts = ", ".join(f"{ROW_LABELS.get(n, n)} {fmt(n, 'overlap_iou')}" for n in (winner, *others))
            return holds, f"Overlap-IoU {parts}"
        return rule

    add("fractal noise beats Perlin noise and shapes", ("fractal", "perlin", "shapes"),
        beats("fractal", ("perlin", "shapes")))
    add("all noises beats every single noise", ("all_noise", "shapes", "perlin", "fractal"),
        beats("all_noise", ("shapes", "perlin", "fractal")))

    def close_to_natural():
        gaps = [cell("rooms", m)[0] - cell("all_noise", m)[0] for m in METRICS]
        return bool(max(gaps) <= CLOSE_PCT), (
            f"all noises {fmt('all_noise', 'overlap_iou')} / {fmt('all_noise', 'nonoverlap_success')} vs "
            f"rooms {fmt('rooms', 'overlap_iou')} / {fmt('rooms', 'nonoverlap_success')} (IoU / non-overlap)")

    add(f"all noises comes within {CLOSE_PCT:.0f} points of natural (rooms) training", ("all_noise", "rooms"),
        close_to_natural)

    def collapses(train):
        def rule():
            v = cell(train, "nonoverlap_success")[0]
            return bool(v < COLLAPSE_PCT), (f"non-overlap success {v:.1f} (Overlap-IoU "
                                            f"{fmt(train, 'overlap_iou')})")
        return rule

    add(f"without non-overlap pairs, non-overlap success collapses (< {COLLAPSE_PCT:.0f})",
        ("rooms_no_nonoverlap",), collapses("rooms_no_nonoverlap"))
    add(f"without the curriculum, fractal's non-overlap success collapses (< {COLLAPSE_PCT:.0f})",
        ("fractal_no_curriculum",), collapses("fractal_no_curriculum"))

    def kept():
        v = cell("fractal", "nonoverlap_success")[0]
        return bool(v >= KEPT_PCT), f"non-overlap success {v:.1f} (paper 80.1)"

    add(f"with the curriculum, fractal keeps non-overlap success (>= {KEPT_PCT:.0f})", ("fractal",), kept)

    def gaussian_fails():
        g, a = cell("gaussian", "overlap_iou")[0], cell("all_noise", "overlap_iou")[0]
        return bool(a - g > CLOSE_PCT), (f"Overlap-IoU Gaussian {g:.1f} vs all noises {a:.1f}; non-overlap "
                                         f"{fmt('gaussian', 'nonoverlap_success')} vs "
                                         f"{fmt('all_noise', 'nonoverlap_success')}")

    add(f"Gaussian noise fails (Overlap-IoU more than {CLOSE_PCT:.0f} points below all noises)",
        ("gaussian", "all_noise"), gaussian_fails)
    return out


def findings_text(rows: Sequence[Mapping], domain: str = "photos") -> str:
    """:func:`paper_findings` as plain lines: '[agrees]', '[DISAGREES]', '[too close to call]' or
    '[not checked]', the finding, then our numbers."""
    return "\n".join(f"[{'DISAGREES' if f['verdict'] == 'disagrees' else f['verdict']}] {f['finding']}: "
                     f"{f['evidence']}" for f in paper_findings(rows, domain))


def constant_guess_loss(overlap_prob: float, crop_size: int = 64, count: int = 20000, seed: int = 0) -> float:
    """The L1 loss of the best *constant* prediction under the crop-pair protocol.

    A network that has not learned to match the two views can at best output one fixed ``(p, t, z)``;
    under L1 the best one is the per-coordinate median of the labels. Its loss is the floor that a
    training curve must get below to show that anything was learned. No-overlap pairs (label (0, 0, 0))
    pull the median towards 0 and raise this floor.

    Parameters
    ----------
    overlap_prob : float in [0, 1]
        Share of overlap pairs (1 = curriculum stage 1; 2/3 = the default mix).
    crop_size : int
        C (the labels are fractions of C, so this matters only through integer positions).
    count : int
        Labels drawn (geometry only, no pixels), seeded by ``seed``.

    Returns
    -------
    float
        mean absolute error over the three coordinates, as :func:`ptzlab.train.ptz_loss` computes it.
    """
    import torch

    from ptzlab.crops import PairSampler

    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count must be a positive int, got {count!r}")
    sampler = PairSampler(torch.zeros(1, 2 * crop_size, 2 * crop_size, 3, dtype=torch.uint8), crop_size)
    labels = sampler.draw_boxes(count, overlap_prob, torch.Generator().manual_seed(int(seed)))["label"]
    best = labels.median(dim=0).values
    return float((labels - best).abs().mean())


def evaluate_rows(encoders: Mapping, domains: Mapping, passes: int = 5, pairs_per_pass: int | None = None,
                  seed: int = 0) -> list[dict]:
    """Evaluate live encoders on test images and return rows in the ``table1.json`` format.

    Parameters
    ----------
    encoders : mapping training-set name (e.g. ``'fractal'``, ``'fractal_no_curriculum'``) -> PTZ encoder
    domains : mapping domain name (``'photos'``, ``'rooms'``) -> uint8 images (N, 2C, 2C, 3)
    passes, pairs_per_pass, seed : passed to :func:`ptzlab.metrics.evaluate_encoder`.

    Returns
    -------
    list of dict
        one row per (encoder, domain) with ``train``, ``domain``, ``overlap_iou`` and
        ``nonoverlap_success`` as ``(mean, std)`` fractions, and ``steps`` when the encoder's config
        records them; usable with :func:`table1_markdown` and :func:`plot_table1`.
    """
    from ptzlab.metrics import evaluate_encoder

    rows = []
    for train, encoder in encoders.items():
        for domain, images in domains.items():
            scores = evaluate_encoder(encoder, images, passes=passes, pairs_per_pass=pairs_per_pass, seed=seed)
            row = {"train": str(train), "domain": str(domain)}
            row.update({m: tuple(float(v) for v in scores[m]) for m in METRICS})
            steps = (getattr(encoder, "config", None) or {}).get("steps")
            if steps is not None:
                row["steps"] = steps
            rows.append(validate_row(row, len(rows)))
    return rows


def plot_row_histories(rows: Sequence[Mapping], trains: Sequence[str] | None = None, domain: str = "photos",
                       title: str = "training loss of the shipped encoders"):
    """Loss curves of the runs behind Table 1, from the ``history`` that ``ptzlab.table1`` stores per row.

    Parameters
    ----------
    rows : the output of :func:`load_table1`.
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
    by_train = {r["train"]: r for r in _ordered(list(rows), domain)
                if isinstance(r.get("history"), Mapping) and r["history"].get("loss")}
    names = [n for n in (trains if trains is not None else by_train) if n in by_train]
    if not names:
        return None
    return plot_loss_curves([by_train[n]["history"] for n in names], [ROW_LABELS.get(n, n) for n in names],
                            title=title)
