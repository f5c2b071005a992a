"""Table 1 of the paper at classroom scale: one PTZ encoder per training set, evaluated on photos and rooms.

``python -m ptzlab table1 [--preset classroom] [--rows all_noise fractal ...] [--minutes-per-row M]``

For every row it loads ``assets/weights/ptz_<row>.pt`` when that file's config matches the row and its
recipe (``ptzlab.training.config.RECIPE`` and the row's own entries, :func:`row_recipe`), else trains one (resumable: the
training state goes to the cache folder) and saves it there. Each encoder is evaluated, as loaded from its file, on

* ``photos``  - windows of real photographs (``ptzlab.data.sets.load('photos', ...)``),
* ``rooms``   - first-person views of the held-out test rooms (``'rooms_test'``),
* ``in_domain`` - held-out images of its own training distribution (another seed),
* ``in_domain_grey`` - the same images in greyscale (how much of the matching is colour alone),

each as mean +/- std over 5 passes of fresh random pairs (``ptzlab.ptz.metrics.evaluate_encoder``). Results
merge into ``assets/results/table1.json`` (rows not rerun are kept; its schema is ``ptzlab.paper.results``) and
``assets/results/table1.md``. :func:`evaluate_rows` scores live encoders the same way (the notebooks),
:func:`paper_findings` checks the paper's findings on the rows (the training-loss floor of an encoder that
learned nothing is ``ptzlab.training.baselines.constant_guess_loss``).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from ptzlab.base import data_paths
from ptzlab.base.checkpoints import CheckpointError, load_checkpoint
from ptzlab.base.inputs import int_in, minutes_budget, seed_value, thread_count
from ptzlab.base.output_files import check_output_dir, write_atomic, write_json_atomic
from ptzlab.base.runtime import budget, cache_dir, default_device, running_as_test
from ptzlab.data import sets as datasets
from ptzlab.data.sets import grey_images
from ptzlab.paper.results import (
    METRICS,
    ROW_LABELS,
    load_table1,
    locked,
    ordered_rows,
    read_json,
    table1_markdown,
    validate_row,
)
from ptzlab.ptz.crops import DEFAULT_MIN_ZOOM
from ptzlab.ptz.metrics import evaluate_encoder
from ptzlab.ptz.models import ARCH_KEYS, load_encoder, save_encoder, validate_encoder_config
from ptzlab.ptz.presets import CLASSROOM, PRESETS, Preset, get_preset
from ptzlab.ptz.tta import SymmetryTTA
from ptzlab.training.config import MAX_IMAGES, recipe_with, retired_setting
from ptzlab.training.motion import (
    MOTION_MINUTES,
    MOTION_RECIPE,
    MOTION_ROWS,
    MOTION_SETTINGS,
    train_motion_encoder,
)
from ptzlab.training.train import TrainConfig, encoder_meta, train_ptz
from ptzlab.world.rooms import world_fingerprint

DOMAINS = {"photos": "photos", "rooms": "rooms_test"}  # test domain -> ptzlab.data.sets name


@dataclass(frozen=True)
class RowSpec:
    """A Table 1 row: which data set it trains on and how (curriculum / no-overlap pairs, smallest zoom of
    its in-view training pairs; every row is *evaluated* by the protocol, z ~ U(0.5, 1)).

    ``recipe`` holds (key, value) pairs of ``ptzlab.training.config.RECIPE`` that this row sets otherwise."""

    data: str
    curriculum: bool = True
    nonoverlap: bool = True
    min_zoom: float = DEFAULT_MIN_ZOOM
    recipe: tuple = ()


ROWS: dict[str, RowSpec] = {
    "shapes": RowSpec("shapes"),
    "perlin": RowSpec("perlin"),
    "fractal": RowSpec("fractal"),
    # the shipped encoder, trained ten times as long as the other rows, drops the stem's max-pool: at C = 64
    # its later maps then have the sizes of the paper's ResNet-18 at C = 128 (better on held-out noise, photos
    # and rooms in the same 55 minutes: docs/results.md, "A finer last feature map")
    "all_noise": RowSpec("all_noise", recipe=(("stem_pool", False),)),
    "rooms": RowSpec("rooms_train"),
    "rooms_no_nonoverlap": RowSpec("rooms_train", nonoverlap=False),
    "fractal_no_curriculum": RowSpec("fractal", curriculum=False),
    "gaussian": RowSpec("gaussian"),
    "dead_leaves": RowSpec("dead_leaves"),
    "spectral": RowSpec("spectral"),
    # beyond the paper: trained on in-view zooms down to 0.25, so that a goal 1.5 m ahead (the navigation
    # test's start) reads as "in view" down to a quarter of the view (Figure 4 (b))
    "all_noise_wide_zoom": RowSpec("all_noise", min_zoom=0.25),
    # beyond the paper: the paper's mix with dead leaves and spectral noise added (1/6 of the images each),
    # the all-noise row's recipe (more "no overlap" answers found on rooms: docs/results.md, "Wider noise mixes")
    "all_noise_plus": RowSpec("all_noise_plus", recipe=(("stem_pool", False),)),
    # beyond the paper: all_noise_plus with tiled (wallpaper) noise added, 1/7 of the images each: noise that
    # shows one content at several offsets, as the test rooms' textures do
    "all_noise_tiled": RowSpec("all_noise_tiled", recipe=(("stem_pool", False),)),
    # beyond the paper: the all-noise encoder trained on, as well, view pairs rendered in rooms whose every
    # texture is generated noise, moving as the agent does (ptzlab.training.motion; docs/results.md, "Noise
    # that moves"); and its reference, the same pairs in the training rooms with their own textures
    "noise_rooms": RowSpec("noise_rooms", recipe=MOTION_RECIPE),
    "rooms_motion": RowSpec("rooms_motion", recipe=MOTION_RECIPE),
}
# the data sets whose rows get the long budget (--minutes-all-noise)
ALL_NOISE_DATA = ("all_noise", "all_noise_plus", "all_noise_tiled")
# the rows that train on one of those data sets (all get the long budget)
ALL_NOISE_ROWS = tuple(row for row, spec in ROWS.items() if spec.data in ALL_NOISE_DATA)

# recipe entries that change speed, not what is learnt: recorded in each file (as resolved), not matched
SPEED_KEYS = ("precision",)
NUM_IMAGES = 8000
EVAL_IMAGES = 1000
MINUTES_PER_ROW, MINUTES_ALL_NOISE = (
    5.5,
    55.0,
)  # a plain run's budgets: the shipped rows' (assets/weights/)
TTA_VIEWS = 8  # every row is also scored with its answers pooled over the square's 8 symmetries (ptzlab.ptz.tta)


def row_recipe(row: str, overrides: dict | None = None) -> dict:
    """The recipe ``row`` trains with: ``ptzlab.training.config.RECIPE``, then the row's own entries
    (``ROWS[row].recipe``), then ``overrides`` (see ``ptzlab.training.config.recipe_with``)."""
    return recipe_with({**dict(ROWS[row].recipe), **(overrides or {})})


def weights_path(row: str, weights_dir=None) -> Path:
    """``ptz_<row>.pt`` under ``weights_dir``, by default ``weights/`` of :func:`ptzlab.base.data_paths.output_root`
    (the checkout's ``assets/weights``; outside a checkout ``<cache>/assets/weights``)."""
    return Path(weights_dir or data_paths.output_path("weights")) / f"ptz_{row}.pt"


def expected_config(row: str, preset: Preset = CLASSROOM, recipe: dict | None = None) -> dict:
    """The config entries a reusable checkpoint for ``row`` at ``preset`` must carry (``recipe`` default:
    the row's; a motion-pair row's settings too, ``ptzlab.training.motion.MOTION_SETTINGS``)."""
    spec = ROWS[row]
    # files written before min_zoom existed ran at the protocol's zoom and carry no min_zoom entry
    zoom = {} if spec.min_zoom == DEFAULT_MIN_ZOOM else {"min_zoom": spec.min_zoom}
    # rows trained on room views depend on the world they were rendered in
    world = {"world": world_fingerprint()} if spec.data.startswith("rooms") else {}
    motion = MOTION_SETTINGS if row in MOTION_ROWS else {}
    return {
        "table1_row": row,
        "train_data": spec.data,
        "curriculum": spec.curriculum,
        "nonoverlap": spec.nonoverlap,
        "crop_size": preset.crop_size,
        "preset": preset.name,
        **zoom,
        **world,
        **motion,
        **{
            k: v
            for k, v in (row_recipe(row) if recipe is None else recipe).items()
            if k not in SPEED_KEYS
        },
    }


def stale_rooms_rows(rows: Sequence[Mapping]) -> list[str]:
    """The rows (``train`` names) whose rooms-column result was measured in another world than today's
    (``world`` differs from ``ptzlab.world.rooms.world_fingerprint()``, or was not recorded)."""
    today = world_fingerprint()
    return [r["train"] for r in rows if r.get("domain") == "rooms" and r.get("world") != today]


def matching_checkpoint(path: Path, expected: dict) -> tuple[bool, str]:
    """(True, '') when ``path`` is a PTZ encoder whose config has every ``expected`` entry, else (False, why).

    This decides whether ``python -m ptzlab table1`` reuses a file or trains its row again. A file is
    also refused when its config records an option the package no longer has at another value than the
    one it trains with (``ptzlab.training.config.RETIRED_SETTINGS``, e.g. ``lr_schedule='cosine'``) or an
    architecture it no longer builds (``ptzlab.ptz.models.validate_encoder_config``).
    """
    if not path.exists():
        return False, "no checkpoint"
    try:
        config = load_checkpoint(path, kind="ptz_encoder").get("config", {})
        validate_encoder_config(config, path)
    except CheckpointError as exc:
        return False, str(exc)
    retired = retired_setting(config)
    if retired is not None:
        return False, f"{retired} in the file, an option this version no longer has"
    for key, value in expected.items():
        if config.get(key) != value:
            return False, f"{key}={config.get(key)!r} in the file, the row needs {value!r}"
    return True, ""


def _load_images(name: str, count: int, size: int, seed: int):
    return datasets.load(name, count, size, seed=seed, progress=False)


def state_path(out: Path, preset: Preset = CLASSROOM) -> Path:
    """The resumable training state of the encoder ``out`` (in the cache; distinct per weights folder)."""
    import hashlib

    tag = hashlib.sha1(str(Path(out).resolve()).encode()).hexdigest()[:8]
    return cache_dir() / "table1" / f"{Path(out).stem}_{preset.name}_{tag}.state"


def train_row(
    row: str,
    preset: Preset,
    minutes: float,
    out: Path,
    seed: int = 0,
    num_images: int = NUM_IMAGES,
    recipe: dict | None = None,
    device=None,
    progress: bool = True,
    fresh: bool = False,
):
    """Train the encoder of one row within ``minutes`` and save it (float16) to ``out``; returns the TrainResult.

    A killed run resumes from its training state in the cache (``fresh=True`` discards it); the state is
    removed once the encoder is saved.
    """
    spec = ROWS[row]
    recipe = row_recipe(row) if recipe is None else dict(recipe)
    if row in MOTION_ROWS:
        return train_motion_row(row, preset, out, seed, recipe, progress, fresh)
    size = 2 * preset.crop_size
    images = _load_images(spec.data, num_images, size, seed)
    val = _load_images(spec.data, max(16, num_images // 16), size, seed + 10_000)
    state = state_path(out, preset)
    if fresh and state.exists():
        state.unlink()
    kwargs = dict(
        data=spec.data,
        crop_size=preset.crop_size,
        curriculum=spec.curriculum,
        nonoverlap=spec.nonoverlap,
        min_zoom=spec.min_zoom,
        max_seconds=60.0 * minutes,
        seed=seed,
        checkpoint=state,
        checkpoint_every_seconds=120.0,
        device=device,
        progress=progress,
        eval_every=budget(100, 5),
        val_pairs=budget(512, 32),
        **recipe,
    )
    try:
        result = train_ptz(images, val, **kwargs)
    except CheckpointError as exc:  # a stale state of other settings: start afresh
        print(f"[table1] {row}: discarding {state} ({exc})", flush=True)
        state.unlink(missing_ok=True)
        result = train_ptz(images, val, **kwargs)
    hist = {k: result.history[k] for k in ("step", "loss", "stage")}
    save_encoder(
        result.model,
        out,
        half=True,
        **encoder_meta(
            result,
            table1_row=row,
            preset=preset.name,
            num_images=num_images,
            budget_minutes=minutes,
            **({"world": world_fingerprint()} if spec.data.startswith("rooms") else {}),
            **{k: v for k, v in recipe.items() if k not in (*ARCH_KEYS, *SPEED_KEYS)},
        ),
        history=hist,
    )
    state.unlink(missing_ok=True)
    return result


def motion_minutes() -> float:
    """The motion-pair rows' own budget: ``MOTION_MINUTES`` (3 seconds under the test flag)."""
    return budget(MOTION_MINUTES, 0.05)


def train_motion_row(
    row: str, preset: Preset, out: Path, seed: int, recipe: dict, progress: bool, fresh: bool
):
    """Train a motion-pair row (:data:`ptzlab.training.motion.MOTION_ROWS`) for its own budget,
    ``MOTION_MINUTES``, resumable from its state in the cache; returns its validation scores."""
    if preset.crop_size != 64:
        raise ValueError(
            f"row {row} renders its pairs at crop 64 (the classroom preset), not {preset.crop_size}"
        )
    state = state_path(out, preset)
    if fresh:
        state.unlink(missing_ok=True)
    world = {"world": world_fingerprint()} if ROWS[row].data.startswith("rooms") else {}
    scores = train_motion_encoder(
        MOTION_ROWS[row],
        motion_minutes(),
        out,
        seed=seed,
        checkpoint=state,
        progress=progress,
        recipe=recipe,
        **MOTION_SETTINGS,
        **world,
    )
    state.unlink(missing_ok=True)
    return scores


EVAL_DOMAINS = ("photos", "rooms", "in_domain")
# the images of a row's in-domain column where its training data are pairs, not images
IN_DOMAIN_IMAGES = {"rooms_motion": "rooms_train"}


def evaluate_row(
    model,
    row: str,
    preset: Preset,
    eval_images: int,
    seed: int = 0,
    passes: int = 5,
    pairs_per_pass: int | None = None,
    tta_views: int = 0,
    domains=EVAL_DOMAINS,
) -> dict:
    """Metrics of one encoder: {'photos': {...}, 'rooms': {...} or an error string, 'in_domain': {...},
    'in_domain_grey': {...}}, for the ``domains`` asked for (a subset of :data:`EVAL_DOMAINS`). With
    ``tta_views`` > 0 each test domain's dict also holds ``'tta'``: the same metrics, on the same pairs, of
    :class:`ptzlab.ptz.tta.SymmetryTTA` over that many views."""

    def score(images, net=model) -> dict:
        res = evaluate_encoder(
            net, images, passes=passes, pairs_per_pass=pairs_per_pass, seed=seed + 1
        )
        return {"overlap_iou": res["overlap_iou"], "nonoverlap_success": res["nonoverlap_success"]}

    pooled = SymmetryTTA(model, tta_views) if tta_views else None
    size = 2 * preset.crop_size
    out = {}
    sets = dict(DOMAINS)
    sets["in_domain"] = IN_DOMAIN_IMAGES.get(row, ROWS[row].data)
    for domain, name in sets.items():
        if domain not in domains:
            continue
        data_seed = seed + 20_000 if domain == "in_domain" else seed
        try:
            images = _load_images(name, eval_images, size, data_seed)
        except (ImportError, ValueError, FileNotFoundError) as exc:
            out[domain] = f"unavailable: {exc}"
            continue
        out[domain] = score(images)
        if domain == "in_domain":
            out["in_domain_grey"] = score(grey_images(images))
        elif pooled is not None:
            out[domain]["tta"] = {
                "views": pooled.views,
                "nonoverlap_share": pooled.nonoverlap_share,
                **score(images, pooled),
            }
    return out


def merge_rows(old: list[dict], new: list[dict]) -> list[dict]:
    """Rows of ``old`` whose (train, domain) is not in ``new``, then ``new``, in the table's row order."""
    fresh = {(r["train"], r["domain"]) for r in new}
    rows = [r for r in old if (r.get("train"), r.get("domain")) not in fresh] + list(new)
    order = {name: i for i, name in enumerate(ROWS)}
    return sorted(rows, key=lambda r: (order.get(r["train"], len(order)), r["domain"] != "photos"))


def recorded_rows(path: Path) -> list[dict]:
    """The rows of an existing ``table1.json`` (an empty list when there is none), as written. Raises
    :class:`ptzlab.paper.results.ResultsFileError` (one line, exit 2) naming the file, row and key when the file is
    not JSON, has no list ``rows`` or a row breaks the schema (a NaN metric, no ``domain``): checked before
    any training, so a run never drops the rows it holds."""
    path = Path(path)
    if not path.exists():
        return []
    load_table1(path)  # every row validated, errors name the file and the key
    return list(read_json(path)["rows"])


def write_results(rows: list[dict], out_dir: Path) -> tuple[Path, Path]:
    """Merge ``rows`` into ``out_dir/table1.json`` row by row (the rows of other runs kept) and rewrite
    ``out_dir/table1.md``; returns both paths. Both are written through the output layer under a lock
    beside ``table1.json`` (:func:`ptzlab.paper.results.locked`), so runs that share the folder keep each
    other's rows whatever caches they use."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "table1.json"
    md = out_dir / "table1.md"
    with locked(path):
        merged = merge_rows(recorded_rows(path), rows)
        write_json_atomic(path, {"rows": merged})
        write_atomic(md, markdown(merged))
    return path, md


def markdown(rows: list[dict]) -> str:
    """Both domains' tables next to the paper's numbers, with the budget and machine of the rows."""
    parts = [
        "# Table 1, classroom scale (ours) next to the paper",
        "",
        "Written by `python -m ptzlab table1`. Each cell: percent, mean ± std over 5 passes of fresh "
        "random pairs; `in-domain` = held-out images of the row's own training distribution.",
        "",
    ]
    for domain in ("photos", "rooms"):
        sub = [r for r in rows if r["domain"] == domain]
        parts += [f"## Test domain: {domain}", ""]
        parts += [
            table1_markdown(sub, domain) if sub else f"(pending: no {domain} results yet)",
            "",
        ]
    machines = sorted({r.get("machine", "?") for r in rows})
    parts += ["Machine: " + "; ".join(machines), ""]
    return "\n".join(parts)


def evaluate_rows(
    encoders: Mapping,
    domains: Mapping,
    passes: int = 5,
    pairs_per_pass: int | None = None,
    seed: int = 0,
) -> list[dict]:
    """Evaluate live encoders on test images and return rows in the ``table1.json`` format.

    Parameters
    ----------
    encoders : mapping training-set name (e.g. ``'fractal'``, ``'fractal_no_curriculum'``) -> PTZ encoder
    domains : mapping domain name (``'photos'``, ``'rooms'``) -> uint8 images (N, 2C, 2C, 3)
    passes, pairs_per_pass, seed : passed to :func:`ptzlab.ptz.metrics.evaluate_encoder`.

    Returns
    -------
    list of dict
        one row per (encoder, domain) with ``train``, ``domain``, ``overlap_iou`` and
        ``nonoverlap_success`` as ``(mean, std)`` fractions, and ``steps`` when the encoder's config
        records them; usable with :func:`ptzlab.paper.results.table1_markdown` and :func:`ptzlab.paper.plots.plot_table1`.
    """
    rows = []
    for train, encoder in encoders.items():
        for domain, images in domains.items():
            scores = evaluate_encoder(
                encoder, images, passes=passes, pairs_per_pass=pairs_per_pass, seed=seed
            )
            row = {"train": str(train), "domain": str(domain)}
            row.update({m: tuple(float(v) for v in scores[m]) for m in METRICS})
            steps = (getattr(encoder, "config", None) or {}).get("steps")
            if steps is not None:
                row["steps"] = steps
            rows.append(validate_row(row, len(rows)))
    return rows


COLLAPSE_PCT = 20.0  # non-overlap success below this counts as "collapsed"
KEPT_PCT = (
    50.0  # non-overlap success at or above this counts as "kept" (the paper's curriculum row: 80.1)
)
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


class _DomainCells:
    """One domain's Table-1 rows as percent cells, for the findings' rules."""

    def __init__(self, rows: Sequence[Mapping], domain: str):
        self.domain = domain
        self.by_train = {
            r["train"]: r
            for r in ordered_rows([validate_row(r, i) for i, r in enumerate(rows)], domain)
        }

    def cell(self, train: str, metric: str) -> tuple[float, float]:
        """(mean, std) of ``metric`` for the row trained on ``train``, in percent."""
        mean, std = self.by_train[train][metric]
        return 100.0 * mean, 100.0 * std

    def fmt(self, train: str, metric: str) -> str:
        return f"{self.cell(train, metric)[0]:.1f}"

    def finding(self, finding: str, needed, rule) -> dict:
        """``rule()`` -> (holds, evidence) as a finding; 'not checked' when a row in ``needed`` is missing."""
        missing = [n for n in needed if n not in self.by_train]
        if missing:
            return {
                "finding": finding,
                "verdict": "not checked",
                "holds": None,
                "evidence": f"no {self.domain} rows for {', '.join(missing)}",
            }
        holds, evidence = rule()
        verdict = {True: "agrees", False: "disagrees", None: "too close to call"}[holds]
        return {"finding": finding, "verdict": verdict, "holds": holds, "evidence": evidence}

    def beats(self, winner: str, others) -> tuple[bool | None, str]:
        """``winner``'s Overlap-IoU clearly above each of ``others`` (None: too close to call)."""
        results = [
            _clearly_above(self.cell(winner, "overlap_iou"), self.cell(o, "overlap_iou"))
            for o in others
        ]
        holds = False if False in results else (None if None in results else True)
        parts = ", ".join(
            f"{ROW_LABELS.get(n, n)} {self.fmt(n, 'overlap_iou')}" for n in (winner, *others)
        )
        return holds, f"Overlap-IoU {parts}"

    def close_to_natural(self) -> tuple[bool, str]:
        gaps = [self.cell("rooms", m)[0] - self.cell("all_noise", m)[0] for m in METRICS]
        return bool(max(gaps) <= CLOSE_PCT), (
            f"all noises {self.fmt('all_noise', 'overlap_iou')} / {self.fmt('all_noise', 'nonoverlap_success')} vs "
            f"rooms {self.fmt('rooms', 'overlap_iou')} / {self.fmt('rooms', 'nonoverlap_success')} (IoU / non-overlap)"
        )

    def collapses(self, train: str) -> tuple[bool, str]:
        v = self.cell(train, "nonoverlap_success")[0]
        return bool(
            v < COLLAPSE_PCT
        ), f"non-overlap success {v:.1f} (Overlap-IoU {self.fmt(train, 'overlap_iou')})"

    def kept(self) -> tuple[bool, str]:
        v = self.cell("fractal", "nonoverlap_success")[0]
        return bool(v >= KEPT_PCT), f"non-overlap success {v:.1f} (paper 80.1)"

    def gaussian_fails(self) -> tuple[bool, str]:
        g, a = self.cell("gaussian", "overlap_iou")[0], self.cell("all_noise", "overlap_iou")[0]
        return bool(a - g > CLOSE_PCT), (
            f"Overlap-IoU Gaussian {g:.1f} vs all noises {a:.1f}; non-overlap "
            f"{self.fmt('gaussian', 'nonoverlap_success')} vs "
            f"{self.fmt('all_noise', 'nonoverlap_success')}"
        )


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
    c = _DomainCells(rows, domain)
    return [
        c.finding(
            "fractal noise beats Perlin noise and shapes",
            ("fractal", "perlin", "shapes"),
            lambda: c.beats("fractal", ("perlin", "shapes")),
        ),
        c.finding(
            "all noises beats every single noise",
            ("all_noise", "shapes", "perlin", "fractal"),
            lambda: c.beats("all_noise", ("shapes", "perlin", "fractal")),
        ),
        c.finding(
            f"all noises comes within {CLOSE_PCT:.0f} points of natural (rooms) training",
            ("all_noise", "rooms"),
            c.close_to_natural,
        ),
        c.finding(
            f"without non-overlap pairs, non-overlap success collapses (< {COLLAPSE_PCT:.0f})",
            ("rooms_no_nonoverlap",),
            lambda: c.collapses("rooms_no_nonoverlap"),
        ),
        c.finding(
            f"without the curriculum, fractal's non-overlap success collapses (< {COLLAPSE_PCT:.0f})",
            ("fractal_no_curriculum",),
            lambda: c.collapses("fractal_no_curriculum"),
        ),
        c.finding(
            f"with the curriculum, fractal keeps non-overlap success (>= {KEPT_PCT:.0f})",
            ("fractal",),
            c.kept,
        ),
        c.finding(
            f"Gaussian noise fails (Overlap-IoU more than {CLOSE_PCT:.0f} points below all noises)",
            ("gaussian", "all_noise"),
            c.gaussian_fails,
        ),
    ]


def findings_text(rows: Sequence[Mapping], domain: str = "photos") -> str:
    """:func:`paper_findings` as plain lines: '[agrees]', '[DISAGREES]', '[too close to call]' or
    '[not checked]', the finding, then our numbers."""
    return "\n".join(
        f"[{'DISAGREES' if f['verdict'] == 'disagrees' else f['verdict']}] {f['finding']}: "
        f"{f['evidence']}"
        for f in paper_findings(rows, domain)
    )


def result_rows(
    row: str,
    metrics: dict,
    cfg: dict,
    weights_name: str,
    preset: Preset,
    in_domain,
    in_domain_grey,
    started: float,
) -> list[dict]:
    """table1.json rows (one per test domain scored) of ``row``'s encoder, whose file records ``cfg``, from
    :func:`evaluate_row`'s ``metrics``; each is printed as it is made."""
    out = []
    for domain in DOMAINS:
        if domain not in metrics:
            continue
        res = metrics[domain]
        if not isinstance(res, dict):
            print(f"[table1] {row}: {domain} pending ({res})", flush=True)
            continue
        out.append(
            {
                "train": row,
                "domain": domain,
                "overlap_iou": res["overlap_iou"],
                "nonoverlap_success": res["nonoverlap_success"],
                "in_domain": in_domain,
                "in_domain_grey": in_domain_grey,
                "train_seconds": cfg.get("train_seconds"),
                "steps": cfg.get("steps"),
                "machine": cfg.get("machine"),
                "seed": cfg.get("seed"),
                "preset": preset.name,
                "train_data": cfg.get("train_data"),
                "width": cfg.get("width"),
                "batch_size": cfg.get("batch_size"),
                "curriculum": cfg.get("curriculum"),
                "nonoverlap": cfg.get("nonoverlap"),
                "switch_step": cfg.get("switch_step"),
                "budget_minutes": cfg.get("budget_minutes"),
                "weights": weights_name,
                "history": cfg.get("history"),
                **({"world": world_fingerprint()} if domain == "rooms" else {}),
                **({"tta": res["tta"]} if "tta" in res else {}),
            }
        )
        print(
            f"[table1] {row} on {domain}: IoU {res['overlap_iou'][0]:.3f}±{res['overlap_iou'][1]:.3f}, "
            f"non-overlap {res['nonoverlap_success'][0]:.3f}±{res['nonoverlap_success'][1]:.3f}"
            f" (in-domain {in_domain and [round(in_domain[k][0], 3) for k in in_domain]}, "
            f"{time.perf_counter() - started:.0f} s)",
            flush=True,
        )
        if "tta" in res:
            tta = res["tta"]
            print(
                f"[table1] {row} on {domain}, {tta['views']} views pooled: IoU {tta['overlap_iou'][0]:.3f}, "
                f"non-overlap {tta['nonoverlap_success'][0]:.3f}",
                flush=True,
            )
    return out


def run_table1(
    rows,
    preset: Preset = CLASSROOM,
    minutes_per_row: float = 4.0,
    minutes_all_noise: float = 15.0,
    seed: int = 0,
    retrain: bool = False,
    weights_dir=None,
    out_dir=None,
    num_images: int = NUM_IMAGES,
    eval_images: int = EVAL_IMAGES,
    pairs_per_pass: int | None = None,
    device=None,
    progress: bool = True,
    overrides: dict | None = None,
    tta_views: int = TTA_VIEWS,
    rooms_only: bool = False,
) -> list[dict]:
    """Train-or-load, evaluate and record every row in ``rows``; returns the new result rows (merged on disk).

    ``rooms_only`` re-evaluates only the rooms column of rows whose weights are reused (after the world
    changed: the photos and in-domain scores of an unchanged encoder do not change); a row that trains is
    evaluated on every domain.

    ``overrides`` (recipe entries, see :func:`row_recipe`) change what a reused file must match and what a
    trained one is trained with. ``tta_views`` > 0 also scores each test domain with that many symmetric
    views pooled (:class:`ptzlab.ptz.tta.SymmetryTTA`; key ``tta`` of the row), 0 skips it."""
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        raise ValueError(f"unknown Table 1 rows {unknown}; choose from {list(ROWS)}")
    out_dir = Path(out_dir or data_paths.output_path("results"))
    device = device or default_device()
    old_rows = recorded_rows(out_dir / "table1.json")  # a corrupt file refused before any training
    stale = stale_rooms_rows(old_rows)
    if (
        stale
    ):  # every row run here is evaluated again; the rooms-trained ones retrain (expected_config)
        print(
            f"[table1] rooms column of another world for {stale}; re-evaluating the rows asked for",
            flush=True,
        )
    new_rows = []
    for row in rows:
        path = weights_path(row, weights_dir)
        recipe = row_recipe(row, overrides)
        ok, why = matching_checkpoint(path, expected_config(row, preset, recipe))
        t0 = time.perf_counter()
        if ok and not retrain:
            print(f"[table1] {row}: using {path}", flush=True)
        else:
            minutes = (
                motion_minutes()
                if row in MOTION_ROWS
                else minutes_all_noise
                if row in ALL_NOISE_ROWS
                else minutes_per_row
            )
            print(
                f"[table1] {row}: training {minutes:g} min on {ROWS[row].data} ({why or 'retrain'})",
                flush=True,
            )
            try:
                train_row(
                    row,
                    preset,
                    minutes,
                    path,
                    seed=seed,
                    num_images=num_images,
                    device=device,
                    progress=progress,
                    fresh=retrain,
                    recipe=recipe,
                )
            except (ImportError, ValueError) as exc:
                if ROWS[row].data.startswith("rooms"):
                    print(f"[table1] {row}: skipped, room views unavailable ({exc})", flush=True)
                    continue
                raise
        model = load_encoder(path, crop_size=preset.crop_size).to(device)
        reused = ok and not retrain
        previous = [r for r in old_rows if r.get("train") == row and r.get("domain") == "rooms"]
        only_rooms = rooms_only and reused and bool(previous)
        metrics = evaluate_row(
            model,
            row,
            preset,
            eval_images,
            seed=seed,
            pairs_per_pass=pairs_per_pass,
            tta_views=tta_views,
            domains=("rooms",) if only_rooms else EVAL_DOMAINS,
        )
        if only_rooms:  # the unchanged encoder's in-domain scores, as recorded
            in_domain, in_domain_grey = (
                previous[0].get("in_domain"),
                previous[0].get("in_domain_grey"),
            )
        else:
            in_domain = metrics["in_domain"] if isinstance(metrics["in_domain"], dict) else None
            in_domain_grey = metrics.get("in_domain_grey")
        new_rows += result_rows(
            row, metrics, model.config, path.name, preset, in_domain, in_domain_grey, t0
        )
        write_results(new_rows, out_dir)  # after every row: a kill keeps what is done
    return new_rows


def cli(argv: list[str]) -> int:
    """``python -m ptzlab table1 [--rows ROW ...] [--weights-dir DIR] [--out-dir DIR] ...``.

    Every argument, the recipe overrides and both folders are checked before any row is trained; a bad
    one is an argparse error (exit status 2) naming it.
    """
    p = argparse.ArgumentParser(prog="python -m ptzlab table1", description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="classroom", choices=sorted(PRESETS))
    p.add_argument(
        "--rows",
        nargs="+",
        default=list(ROWS),
        choices=list(ROWS),
        metavar="ROW",
        help=f"rows to run (default all): {' '.join(ROWS)}",
    )
    p.add_argument(
        "--minutes-per-row",
        type=minutes_budget,
        default=None,
        help=f"training budget of each image row (default {MINUTES_PER_ROW:g}, as shipped; the motion-pair rows "
        f"{', '.join(MOTION_ROWS)} train for their own {MOTION_MINUTES:g})",
    )
    p.add_argument(
        "--minutes-all-noise",
        type=minutes_budget,
        default=None,
        help=f"budget of the all-noise rows ({', '.join(ALL_NOISE_ROWS)}; default {MINUTES_ALL_NOISE:g}, as shipped)",
    )
    p.add_argument(
        "--retrain", action="store_true", help="train even when a matching checkpoint exists"
    )
    p.add_argument(
        "--rooms-only",
        action="store_true",
        help="re-evaluate only the rooms column of reused encoders (after the world changed)",
    )
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument(
        "--num-images",
        type=int_in(1, MAX_IMAGES),
        default=None,
        help=f"training images per row (default {NUM_IMAGES})",
    )
    p.add_argument(
        "--eval-images",
        type=int_in(1, MAX_IMAGES),
        default=None,
        help=f"test images per domain (default {EVAL_IMAGES})",
    )
    p.add_argument(
        "--weights-dir",
        default=None,
        help="default weights/ of the data folder (the checkout's assets/)",
    )
    p.add_argument(
        "--out-dir",
        default=None,
        help="default results/ of the data folder (the checkout's assets/)",
    )
    p.add_argument(
        "--make-dirs",
        action="store_true",
        help="create the parent folders of --weights-dir and --out-dir",
    )
    p.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch CPU threads (1 is fastest on shared cores)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a recipe entry (a TrainConfig field, e.g. width=32 or stem_pool=0) for an "
        "experiment; pair it with --weights-dir and --out-dir, since the shipped files follow the rows' recipes",
    )
    p.add_argument(
        "--tta-views",
        type=int,
        default=TTA_VIEWS,
        choices=(0, 1, 2, 4, 8),
        help=f"also score each row with this many symmetric views pooled (ptzlab.ptz.tta; default "
        f"{TTA_VIEWS}, 0 = skip)",
    )
    p.add_argument("--cpu", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    bad = [item for item in args.set if "=" not in item]
    if bad:
        p.error(f"--set needs KEY=VALUE, got {bad}")
    overrides = dict(item.split("=", 1) for item in args.set)
    try:  # a bad entry (an unknown field, width=0) fails here, before any training
        TrainConfig.from_dict({**recipe_with(overrides), "max_steps": 1}).validate()
    except ValueError as err:
        p.error(f"--set: {err}")
    test = running_as_test()
    if test and (args.weights_dir is None or args.out_dir is None) and args.retrain:
        p.error(
            "under the test flag, --retrain needs --weights-dir and --out-dir (shipped files stay)"
        )
    for flag, folder in (("--weights-dir", args.weights_dir), ("--out-dir", args.out_dir)):
        if folder is not None:
            check_output_dir(folder, flag, args.make_dirs)
    if args.threads:
        torch.set_num_threads(args.threads)
    run_table1(
        args.rows,
        get_preset(args.preset),  # the one place a preset name is looked up
        minutes_per_row=args.minutes_per_row
        if args.minutes_per_row is not None
        else budget(MINUTES_PER_ROW, 0.02),
        minutes_all_noise=args.minutes_all_noise
        if args.minutes_all_noise is not None
        else budget(MINUTES_ALL_NOISE, 0.02),
        seed=args.seed,
        retrain=args.retrain,
        weights_dir=args.weights_dir,
        out_dir=args.out_dir,
        num_images=budget(NUM_IMAGES, 64) if args.num_images is None else args.num_images,
        eval_images=budget(EVAL_IMAGES, 32) if args.eval_images is None else args.eval_images,
        pairs_per_pass=budget(None, 64),
        device=torch.device("cpu") if args.cpu else None,
        progress=not args.no_progress,
        overrides=overrides,
        tta_views=args.tta_views,
        rooms_only=args.rooms_only,
    )
    return 0
