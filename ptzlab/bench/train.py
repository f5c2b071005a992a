"""``python -m ptzlab bench train``: time to accuracy of PTZ training, and training throughput.

Records
-------
``train/5min``, ``train/15min``
    Overlap-IoU on photos (value; ``nonoverlap_success`` alongside) that the classroom preset with the
    all-noise row's Table 1 recipe (``ptzlab.paper.table1.row_recipe('all_noise')``: :data:`ptzlab.training.config.RECIPE`
    and the row's own entries, e.g. no stem max-pool) reaches after 5 and 15 minutes of training from
    scratch on all-noise images; the record's ``config`` is that recipe and ``row`` / ``data`` name the row
    and its training set. ``--row all_noise_plus`` trains that row's recipe on its data instead (the paper's
    mix with dead leaves and spectral noise), ``--row all_noise_tiled`` that mix with tiled noise too.
    ``--seconds S`` replaces the two budgets by S and 3 S.
``train/baseline``
    Only with ``--baseline``: the straightforward configuration (width 16, batch 128, a fixed
    6 + 4 minute curriculum, i.e. 60 % of a 10-minute budget in stage 1, on 4,000 fixed noise images; scaled
    to 2 S with ``--seconds``). When it runs, the time-to-accuracy records carry it as ``baseline`` and
    ``ratio`` = ours / baseline.
``train/throughput/classroom``, ``train/throughput/paper``, ``train/throughput/table1_recipe``
    Training samples/s (forward + backward + Adam, random pairs), in the precision that ``'auto'``
    resolves to here (``precision``): at the classroom size, width 32 and batch 128 with the pooled stem
    (:data:`CLASSROOM_WIDE`, the width and batch this record has always been measured at; the classroom
    preset itself trains width 16, batch 64); the paper preset's encoder at its width and batch; and the
    all-noise row's Table 1 recipe (its width, batch and stem) at the classroom size. Each record names
    its ``width``, ``batch_size`` and ``stem_pool``. The baseline is the same step in fp32, measured in the
    same process, and ``ratio`` = value / baseline (1 where 'auto' is fp32).

Pass ``--threads N`` after the name to fix torch's CPU threads (1 is fastest when the cores are shared).
"""

from __future__ import annotations

import argparse
import time

import torch

from ptzlab.base.inputs import thread_count
from ptzlab.base.runtime import (
    autocast,
    budget,
    default_device,
    machine_description,
    resolve_precision,
    use_channels_last,
)
from ptzlab.data import sets as datasets
from ptzlab.paper.table1 import ALL_NOISE_DATA, NUM_IMAGES, ROWS, row_recipe
from ptzlab.ptz.metrics import evaluate_encoder
from ptzlab.ptz.models import PTZEncoder
from ptzlab.ptz.presets import CLASSROOM, PAPER, Preset
from ptzlab.ptz.tta import SymmetryTTA
from ptzlab.training.train import TrainConfig, train_ptz

BASELINE = {
    "width": 16,
    "batch_size": 128,
    "lr": 1e-3,
    "stage2_lr": 1e-4,
    "stage1_fraction": 0.6,
    "augment": False,
    "precision": "fp32",
}
BASELINE_IMAGES = 4000
# the classroom throughput record's encoder: the classroom crop size at width 32, batch 128, pooled stem
CLASSROOM_WIDE = {"width": 32, "batch_size": 128, "stem_pool": True}


def _photos(n: int, size: int):
    return datasets.load("photos", n, size, seed=0, progress=False)


def time_to_accuracy(
    seconds: float,
    recipe: dict,
    num_images: int,
    seed: int = 0,
    eval_images: int = 500,
    pairs_per_pass: int | None = None,
    device=None,
    data: str = "all_noise",
) -> dict:
    """Train a classroom encoder on ``data`` images (a ``ptzlab.data.sets`` name) for ``seconds`` and
    evaluate it on photos.

    Returns a dict with ``overlap_iou`` and ``nonoverlap_success`` ([mean, std] over 5 passes), ``tta``
    (the same two on the same pairs, answers pooled over the square's 8 symmetries: ``ptzlab.ptz.tta``), ``steps``,
    ``train_seconds`` and ``samples_per_second``.
    """
    preset = CLASSROOM
    size = 2 * preset.crop_size
    images = datasets.load(data, num_images, size, seed=seed, progress=False)
    val = datasets.load(data, max(16, num_images // 16), size, seed=seed + 10_000, progress=False)
    result = train_ptz(
        images,
        val,
        data=data,
        crop_size=preset.crop_size,
        max_seconds=seconds,
        seed=seed,
        progress=False,
        device=device,
        eval_every=budget(100, 5),
        val_pairs=budget(512, 32),
        **recipe,
    )
    photos = _photos(eval_images, size)
    tta = SymmetryTTA(result.model, 8)
    res, pooled = (
        evaluate_encoder(net, photos, passes=5, pairs_per_pass=pairs_per_pass, seed=seed + 1)
        for net in (result.model, tta)
    )
    return {
        "overlap_iou": res["overlap_iou"],
        "nonoverlap_success": res["nonoverlap_success"],
        "tta": {
            "views": tta.views,
            "overlap_iou": pooled["overlap_iou"],
            "nonoverlap_success": pooled["nonoverlap_success"],
        },
        "steps": result.steps,
        "train_seconds": round(result.seconds, 1),
        "samples_per_second": round(result.samples_per_second, 1),
    }


def throughput(
    preset: Preset,
    seconds: float,
    device=None,
    width: int | None = None,
    batch_size: int | None = None,
    precision: str = "fp32",
    stem_pool: bool = True,
    channels_last: bool | None = None,
) -> float:
    """Training samples/s of an encoder at ``preset``'s crop size (its width and batch unless given;
    ``stem_pool`` as :class:`ptzlab.ptz.models.PTZEncoder`) on random pairs, with the forward pass in
    ``precision`` ('fp32' / 'bf16' / 'auto', as :class:`ptzlab.training.train.TrainConfig`), in the channels-last
    memory format where ``channels_last`` (default: where training uses it,
    :func:`ptzlab.base.runtime.use_channels_last`)."""
    device = device or default_device()
    model = PTZEncoder(width or preset.width, preset.crop_size, stem_pool=stem_pool).to(device)
    if channels_last is None:
        channels_last = use_channels_last(device)
    memory_format = torch.channels_last if channels_last else torch.contiguous_format
    model = model.to(memory_format=memory_format)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    batch = budget(batch_size or preset.batch_size, 4)
    x = torch.rand(batch, 6, preset.crop_size, preset.crop_size, device=device) * 2 - 1
    x = x.contiguous(memory_format=memory_format)
    y = torch.rand(batch, 3, device=device)

    def step():
        opt.zero_grad(set_to_none=True)
        with autocast(precision, device):
            pred = model(x)
        torch.nn.functional.l1_loss(pred.float(), y).backward()
        opt.step()

    step()  # warm-up
    if device.type == "cuda":
        torch.cuda.synchronize()
    n, t0 = 0, time.perf_counter()
    while n < 2 or time.perf_counter() - t0 < seconds:
        step()
        n += 1
    if device.type == "cuda":
        torch.cuda.synchronize()
    return n * batch / (time.perf_counter() - t0)


def run(args) -> list[dict]:
    """The records of this benchmark (see module docstring); ``args.extra`` may hold --baseline/--threads."""
    p = argparse.ArgumentParser(prog="python -m ptzlab bench train")
    p.add_argument(
        "--baseline", action="store_true", help="also train the straightforward baseline"
    )
    p.add_argument("--threads", type=thread_count, default=None)
    p.add_argument("--skip-accuracy", action="store_true", help="throughput records only")
    # the rows named for their noise mix (all_noise, all_noise_plus, ...): each mix once, at the protocol's zoom
    p.add_argument(
        "--row",
        default="all_noise",
        choices=[row for row in ALL_NOISE_DATA if ROWS[row].data == row],
        help="the Table 1 row whose recipe and training data the time-to-accuracy runs use",
    )
    extra = p.parse_args(getattr(args, "extra", []) or [])
    if extra.threads:
        torch.set_num_threads(extra.threads)
    recipe, data = row_recipe(extra.row), ROWS[extra.row].data
    recipe_pool = recipe.get(
        "stem_pool", TrainConfig.stem_pool
    )  # RECIPE leaves it at the config's default

    machine = machine_description()
    base_seconds = args.seconds if args.seconds else budget(300.0, 2.0)
    records = []
    if not extra.skip_accuracy:
        pairs = budget(None, 32)
        eval_images = budget(500, 16)
        num_images = budget(NUM_IMAGES, 64)
        baseline = None
        if extra.baseline:
            baseline = time_to_accuracy(
                2 * base_seconds,
                BASELINE,
                budget(BASELINE_IMAGES, 64),
                eval_images=eval_images,
                pairs_per_pass=pairs,
            )
            records.append(
                {
                    "name": "train/baseline",
                    "value": baseline["overlap_iou"][0],
                    "unit": "Overlap-IoU on photos",
                    "baseline": None,
                    "ratio": None,
                    **baseline,
                    "budget_seconds": 2 * base_seconds,
                    "config": BASELINE,
                    "machine": machine,
                }
            )
        for label, secs in (("5min", base_seconds), ("15min", 3 * base_seconds)):
            ours = time_to_accuracy(
                secs, recipe, num_images, eval_images=eval_images, pairs_per_pass=pairs, data=data
            )
            b = baseline["overlap_iou"][0] if baseline else None
            records.append(
                {
                    "name": f"train/{label}",
                    "value": ours["overlap_iou"][0],
                    "unit": "Overlap-IoU on photos",
                    "baseline": b,
                    "ratio": (ours["overlap_iou"][0] / b) if b else None,
                    **ours,
                    "baseline_nonoverlap_success": baseline["nonoverlap_success"]
                    if baseline
                    else None,
                    "budget_seconds": secs,
                    "config": recipe,
                    "row": extra.row,
                    "data": data,
                    "machine": machine,
                }
            )
    t = min(20.0, base_seconds) if args.seconds else budget(20.0, 0.5)
    device = default_device()
    fast = resolve_precision("auto", device)
    for name, preset, width, batch, pool in (
        (
            "classroom",
            CLASSROOM,
            CLASSROOM_WIDE["width"],
            CLASSROOM_WIDE["batch_size"],
            CLASSROOM_WIDE["stem_pool"],
        ),
        ("paper", PAPER, PAPER.width, PAPER.batch_size, True),
        ("table1_recipe", CLASSROOM, recipe["width"], recipe["batch_size"], recipe_pool),
    ):
        fp32 = throughput(preset, t, device, width, batch, precision="fp32", stem_pool=pool)
        value = (
            throughput(preset, t, device, width, batch, precision=fast, stem_pool=pool)
            if fast != "fp32"
            else fp32
        )
        records.append(
            {
                "name": f"train/throughput/{name}",
                "value": value,
                "unit": "samples/s",
                "baseline": fp32,
                "ratio": value / fp32,
                "precision": fast,
                "baseline_precision": "fp32",
                "width": width,
                "batch_size": batch,
                "stem_pool": pool,
                "threads": torch.get_num_threads(),
                "machine": machine,
            }
        )
    if use_channels_last(
        device
    ):  # what the memory format buys where training uses it (never on AVX2 CPUs)
        w, b = recipe["width"], recipe["batch_size"]
        contiguous = throughput(
            CLASSROOM, t, device, w, b, precision=fast, stem_pool=recipe_pool, channels_last=False
        )
        value = throughput(
            CLASSROOM, t, device, w, b, precision=fast, stem_pool=recipe_pool, channels_last=True
        )
        records.append(
            {
                "name": "train/throughput/channels_last",
                "value": value,
                "unit": "samples/s",
                "baseline": contiguous,
                "ratio": value / contiguous,
                "precision": fast,
                "baseline_memory_format": "contiguous",
                "width": w,
                "batch_size": b,
                "stem_pool": recipe_pool,
                "threads": torch.get_num_threads(),
                "machine": machine,
            }
        )
    return records
