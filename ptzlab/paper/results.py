"""Our results files: what ``assets/results/table1.json`` and ``fig4.json`` hold, read, checked and written.

``table1.json`` (written by ``python -m ptzlab table1``) holds a list ``rows``; each row is a dict with

``train``               the training data (``'all_noise'``, ``'fractal'``, ``'rooms_no_nonoverlap'``, ...)
``domain``              the natural test domain, ``'photos'`` or ``'rooms'``
``overlap_iou``         ``[mean, std]`` over 5 evaluation passes, fractions in [0, 1]
``nonoverlap_success``  ``[mean, std]``, fractions in [0, 1]
``in_domain``           the same two metrics on held-out images of the row's own training distribution
``in_domain_grey``      the same, on those images in greyscale (optional)
``tta``                 the same two metrics with answers pooled over ``views`` symmetric views (optional)
``train_seconds``, ``steps``, ``machine``, ``seed``, ``history`` (the training loss, optional)

``fig4.json`` (written by ``python -m ptzlab fig4``) holds a list ``policies``, one record per Figure 4
policy (:func:`all_specs`) in the paper's bar order, with ``name``, ``encoder``, ``data``, ``max_len``,
``panel``, ``success``, ``ci95``, ``spl``, ``mean_steps``, ``episodes`` and its training record; a dict
``protocol`` (the navigation test) and a list ``references`` (rows that learn nothing, scored on the same
episodes).

Both files are written atomically (:func:`ptzlab.base.output_files.write_json_atomic`: a temporary file, then a rename), as JSON
indented by one space. All numbers in this module are fractions in [0, 1]; tables show them as percent.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ptzlab.base import data_paths, output_files
from ptzlab.base.inputs import InputError
from ptzlab.base.output_files import check_regular_output, write_json_atomic
from ptzlab.paper.numbers import METRICS, TABLE1_SOURCE, paper_value


# ------------------------------------------------------------------------------------------- shared
def results_dir() -> Path:
    """``results/`` of :func:`ptzlab.base.data_paths.output_root` (the checkout's ``assets/results``), where
    commands write results files by default."""
    return data_paths.output_path("results")


def locked(path):
    """Hold an exclusive lock on results file ``path`` for a read-modify-write (through ``<path>.lock``
    beside it, :func:`ptzlab.base.output_files.locked`), so that several processes (two ``fig4`` runs on
    disjoint policies, say) can update one results file."""
    return output_files.locked(path)


class ResultsFileError(InputError):
    """A results file that cannot be read or whose content breaks its schema; the message names the file
    and the record and key at fault. Commands refuse it before any training (a run never drops rows)."""


def read_json(path) -> object:
    """The JSON content of ``path``; a file that is not JSON (or not a regular file) is a
    :class:`ResultsFileError` (a ValueError) naming it."""
    path = Path(path)
    check_regular_output(path, "results file")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ResultsFileError(
            f"{path} is not valid JSON: {exc}; move it aside (or fix it) and run again"
        ) from None
    except OSError as exc:
        raise ResultsFileError(f"cannot read results file {path}: {exc.strerror or exc}") from None


# ------------------------------------------------------------------------------------ Table 1 rows
METRIC_LABELS = {"overlap_iou": "Overlap-IoU", "nonoverlap_success": "Non-overlap success"}
DOMAINS = ("photos", "rooms")

# Display order and names: the paper's rows first, then the Gaussian control and our extra noises.
ROW_ORDER = (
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
    "noise_rooms",
    "rooms_motion",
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
    "noise_rooms": "noise rooms, motion pairs (ours)",
    "rooms_motion": "rooms, motion pairs (ours; reference)",
}

REQUIRED_KEYS = ("train", "domain", "overlap_iou", "nonoverlap_success")


class Table1NotFoundError(FileNotFoundError, ValueError):
    """The results file does not exist yet; the message names the command that writes it."""


def default_table1_path() -> Path:
    """``results/table1.json`` where :mod:`ptzlab.base.data_paths` finds it (else where ``python -m ptzlab table1``
    writes it)."""
    return data_paths.path_for("results/table1.json")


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
        out[metric] = _mean_std(
            row[metric], f"row {index} ({row['train']}/{row['domain']}) {metric}"
        )
    for key in ("in_domain", "in_domain_grey", "tta"):
        scores = row.get(key)
        if scores is None:
            continue
        if not isinstance(scores, Mapping):
            raise ValueError(f"row {index} {key} must be a dict of metrics, got {scores!r}")
        out[key] = {
            **scores,
            **{m: _mean_std(scores[m], f"row {index} {key} {m}") for m in METRICS if m in scores},
        }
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
    data = read_json(path)
    rows = data.get("rows") if isinstance(data, Mapping) else None
    if not isinstance(rows, list):
        raise ResultsFileError(f"{path} must hold a JSON object with a list 'rows'")
    try:
        return [validate_row(row, i) for i, row in enumerate(rows)]
    except (ValueError, TypeError) as exc:
        raise ResultsFileError(
            f"{path}: {exc}; move it aside (or fix the row) and run again"
        ) from None


def ordered_rows(rows: Sequence[Mapping], domain: str | None) -> list[Mapping]:
    """Rows of one domain (or all, for None) in :data:`ROW_ORDER`; unknown training sets last, alphabetically."""
    if domain is not None and domain not in DOMAINS:
        raise ValueError(f"domain must be one of {DOMAINS} or None, got {domain!r}")
    chosen = [r for r in rows if domain is None or r["domain"] == domain]
    rank = {name: i for i, name in enumerate(ROW_ORDER)}
    return sorted(
        chosen,
        key=lambda r: (
            rank.get(r["train"], len(ROW_ORDER)),
            r["train"],
            DOMAINS.index(r["domain"]) if r["domain"] in DOMAINS else len(DOMAINS),
        ),
    )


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
    for raw in ordered_rows([validate_row(r, i) for i, r in enumerate(rows)], domain):
        rec = {
            "train": raw["train"],
            "label": ROW_LABELS.get(raw["train"], raw["train"]),
            "domain": raw["domain"],
        }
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
    head = (
        ["trained on"]
        + (["test domain"] if domain is None else [])
        + [
            "Overlap-IoU (ours)",
            "Overlap-IoU (paper)",
            "Non-overlap (ours)",
            "Non-overlap (paper)",
            "in-domain IoU / non-overlap",
            "in-domain grey",
            "pooled views IoU / non-overlap",
            "train min",
        ]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rec in records:
        cells = [rec["label"]] + ([rec["domain"]] if domain is None else [])
        for metric in METRICS:
            cells.append(_pct(rec[f"ours_{metric}"], rec[f"ours_{metric}_std"]))
            cells.append(_pct(rec[f"paper_{metric}"], rec[f"paper_{metric}_std"]))
        for key in ("in_domain", "in_domain_grey"):
            cells.append(
                f"{_pct(rec[f'{key}_overlap_iou'])} / {_pct(rec[f'{key}_nonoverlap_success'])}"
            )
        cells.append(
            "—"
            if rec["tta_views"] is None
            else f"{_pct(rec['tta_overlap_iou'])} / {_pct(rec['tta_nonoverlap_success'])} ({rec['tta_views']})"
        )
        cells.append("—" if rec["train_minutes"] is None else f"{rec['train_minutes']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        f"Paper: {TABLE1_SOURCE}. Percent, mean ± std over evaluation passes of fresh random pairs "
        "(5 for the shipped table). Pooled views: the same encoder's answers on the same test pairs "
        "pooled over that many flips and rotations of both views (test-time augmentation, "
        "`ptzlab.ptz.tta`); the paper's numbers are single answers."
    )
    return "\n".join(lines)


# -------------------------------------------------------------------------------- Figure 4 policies
DATA_SETS = ("2k", "30k", "60k")
MAX_LENS = (1, 5, 15)
# beyond the paper: dead leaves and spectral noise, 'rooms' (in-domain renders with non-overlap pairs, an
# upper reference for what a better encoder buys), all noises trained on zooms down to 0.25 (far goals) and
# all noises with dead leaves and spectral noise added to the training mix, and with tiled noise too, and
# the all-noise encoder trained on in-room motion pairs of noise-textured rooms (docs/results.md, "Noise that moves")
ABLATION_ENCODERS = (
    "all_noise",
    "fractal",
    "shapes",
    "perlin",
    "rooms_no_nonoverlap",
    "dead_leaves",
    "spectral",
    "rooms",
    "all_noise_wide_zoom",
    "all_noise_plus",
    "all_noise_tiled",
    "noise_rooms",
)


@dataclass(frozen=True)
class PolicySpec:
    """One bar of Figure 4: ``name``, ``encoder`` (Table-1 row or None = end-to-end), ``data``, ``max_len``."""

    name: str
    encoder: str | None
    data: str
    max_len: int
    panel: str  # 'a' or 'b'


def all_specs() -> list[PolicySpec]:
    """Every policy of Figure 4 (a) and (b), in the paper's bar order (2k_ptz_lstm_1 appears once)."""
    specs = [PolicySpec(f"2k_ptz_lstm_{L}", "all_noise", "2k", L, "a") for L in MAX_LENS]
    specs += [PolicySpec(f"{d}_lstm_{L}", None, d, L, "a") for d in DATA_SETS for L in MAX_LENS]
    specs += [
        PolicySpec(f"2k_ptz_lstm_1_{e}", e, "2k", 1, "b")
        for e in ABLATION_ENCODERS
        if e != "all_noise"
    ]
    return specs


def default_fig4_path() -> Path:
    """``results/fig4.json`` where :mod:`ptzlab.base.data_paths` finds it (else where ``python -m ptzlab fig4``
    writes it)."""
    return data_paths.path_for("results/fig4.json")


def load_fig4(path=None, complete: bool = False) -> dict:
    """Read a Figure 4 results file.

    Parameters
    ----------
    path : str or Path, optional
        defaults to ``assets/results/fig4.json`` (see :func:`default_fig4_path`).
    complete : bool
        Also check that every record holds what the tables and plots read (:func:`check_fig4_record`);
        otherwise only that each is a record with a ``name``.

    Returns
    -------
    dict
        the file's content, with a ``policies`` list; ``{'policies': []}`` when the file does not exist.

    Raises
    ------
    ResultsFileError
        (a ValueError) naming the file, record and key when the file is not JSON, has no ``policies``
        list or holds a record that breaks the schema.
    """
    path = Path(path) if path is not None else default_fig4_path()
    if not path.exists():
        return {"policies": []}
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("policies"), list):
        raise ResultsFileError(f"{path} has no 'policies' list")
    for key in ("policies", "references"):
        records = data.get(key) or []
        if not isinstance(records, list):
            raise ResultsFileError(
                f"{path}: {key!r} is a {type(records).__name__}, not a list of records"
            )
        for index, record in enumerate(records):
            check_fig4_record(path, key, index, record, complete)
    return data


def _fraction(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 <= value <= 1.0


def check_fig4_record(path, key: str, index: int, record, complete: bool = True) -> None:
    """ResultsFileError naming ``path``, the record and the key when a ``policies`` or ``references``
    record is not a dict with a ``name`` (str) or (``complete``) lacks what the tables and plots read:
    ``success`` and ``spl`` (fractions in [0, 1]) and ``ci95`` (two fractions)."""
    if not isinstance(record, Mapping):
        raise ResultsFileError(f"{path}: {key}[{index}] is a {type(record).__name__}, not a record")
    name = record.get("name")
    if not isinstance(name, str) or not name:
        raise ResultsFileError(f"{path}: {key}[{index}] lacks the key 'name' (a policy name)")
    if not complete:
        return
    for field in ("success", "spl"):
        if not _fraction(record.get(field)):
            raise ResultsFileError(
                f"{path}: {key}[{index}] ({name}) key {field!r} is "
                f"{'missing' if field not in record else repr(record[field])}, "
                "not a fraction in [0, 1]"
            )
    ci = record.get("ci95")
    if not (
        isinstance(ci, Sequence)
        and not isinstance(ci, str)
        and len(ci) == 2
        and all(map(_fraction, ci))
    ):
        raise ResultsFileError(
            f"{path}: {key}[{index}] ({name}) key 'ci95' is "
            f"{'missing' if 'ci95' not in record else repr(ci)}, not two fractions in [0, 1]"
        )


def merge_fig4(path, record: dict, protocol: dict | None = None) -> dict:
    """Insert or replace one policy's record (by ``name``) in a Figure 4 results file.

    Parameters
    ----------
    path : str or Path
        the ``fig4.json`` to update (created when missing).
    record : dict
        one policy's results, with at least ``name``.
    protocol : dict, optional
        the navigation test's settings; replaces the file's ``protocol`` when given.

    Returns
    -------
    dict
        the file's new content: policies in the paper's bar order (:func:`all_specs`; unknown names last),
        written atomically.
    """
    order = {s.name: i for i, s in enumerate(all_specs())}
    with locked(path):
        data = load_fig4(path)
        rows = [r for r in data["policies"] if r.get("name") != record["name"]] + [record]
        rows.sort(key=lambda r: order.get(r["name"], len(order)))
        data["policies"] = rows
        if protocol is not None:
            data["protocol"] = protocol
        write_json_atomic(path, data)
    return data


def store_fig4_references(path, rows: list[dict]) -> dict:
    """Replace the ``references`` list of a Figure 4 results file (written atomically); returns the content."""
    with locked(path):
        data = {**load_fig4(path), "references": rows}
        write_json_atomic(path, data)
    return data


def update_fig4(path, **fields) -> dict:
    """Set top-level entries of a Figure 4 results file (written atomically); returns the content.

    Parameters
    ----------
    path : str or Path
        the ``fig4.json`` (created when missing).
    **fields
        JSON-able entries: ``protocol``, ``losses`` (``ptzlab.paper.fig4.losses.loss_anatomy``), ``run`` (the last
        run's ``seconds``, ``machine``, ...), ...; ``policies`` is refused (use :func:`merge_fig4`).
    """
    if "policies" in fields:
        raise ValueError("update_fig4 does not replace 'policies'; merge records with merge_fig4")
    with locked(path):
        data = {**load_fig4(path), **fields}
        write_json_atomic(path, data)
    return data
