"""PTZ encoder training: L1 loss, Adam, the overlap-first curriculum, budgets, atomic checkpoints, resume, DDP.

The curriculum (paper, DESIGN.md): stage 1 trains on overlap pairs only (overlap probability 1) at lr 1e-3
until the validation loss stops improving (or a share of the budget is spent); stage 2 mixes in the
no-overlap pairs (overlap probability 2/3) at lr 1e-4. Without the curriculum the run starts at overlap
probability 2/3 and lr 1e-3 and stays there. ``nonoverlap=False`` never shows a no-overlap pair (the
paper's "natural w/o non-overlap" row).

Budgets are steps and/or seconds (whichever ends first). Every ``checkpoint_every_seconds`` /
``checkpoint_every_steps`` the whole training state (model, optimizer, stage, step, RNG state, loss
history) is written atomically (kind ``'train_state'``); a run started again with the same checkpoint
path resumes from there, so a killed run loses at most one interval. A non-finite loss stops the run with
:class:`TrainingDiverged`, leaving the last good checkpoint untouched.

Data-parallel: launched by torchrun (``python -m torch.distributed.run --nproc_per_node 2 -m ptzlab train
--preset paper --ddp ...``) each process trains a DistributedDataParallel replica on its share of the
batch (gloo on CPU, nccl on GPUs); rank 0 alone writes checkpoints and shows progress.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ptzlab import datasets
from ptzlab.checkpoints import CheckpointError, load_checkpoint, remove_stale_tmp, save_atomic
from ptzlab.crops import DEFAULT_IN_VIEW_PROB, DEFAULT_MIN_ZOOM, check_min_zoom, check_prob
from ptzlab.models import HEADS, NORMS, INPUT_NORMS, PTZEncoder, save_encoder, unwrap
from ptzlab.presets import PRESETS, get_preset
from ptzlab.runtime import (PRECISIONS, InputError, autocast, budget, check_output_file, default_device,
                            machine_description, non_negative_int, positive_float, positive_int, resolve_precision,
                            use_channels_last)

TRAIN_STATE_KIND = "train_state"
OVERLAP_PROB = 2.0 / 3.0


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint (if any) is kept as it was."""


@dataclass
class TrainConfig:
    """Everything that defines a PTZ training run (recorded in every checkpoint).

    Attributes
    ----------
    data : str
        Name of the training set (``ptzlab.datasets.load`` name) - recorded; the images are passed in.
    crop_size : int
        C; the source images must be at least 2C x 2C.
    width : int
        ResNet base width.
    batch_size : int
        Pairs per optimizer step (over all processes when data-parallel).
    lr, stage2_lr : float
        Adam learning rate of stage 1 (and of the whole run without curriculum) and of stage 2.
    lr_schedule : {'constant', 'cosine'}
        'cosine' decays each stage's lr to 10 % of it over that stage's share of the budget.
    curriculum : bool
        Overlap-only stage 1 then stage 2 at overlap 2/3; False = overlap 2/3 from the start.
    nonoverlap : bool
        False: overlap probability 1 throughout (no curriculum switch, no no-overlap pairs).
    max_steps : int or None
    max_seconds : float or None
        Budgets (at least one must be set); the run stops at whichever ends first.
    stage1_fraction : float in (0, 1)
        Stage 1 ends at the latest after this share of the budget.
    plateau_patience : int
        Stage 1 also ends after this many validations without a 1 % improvement (0 disables).
    eval_every : int
        Steps between validations (plateau test and history).
    val_pairs : int
        Size of the fixed validation pair set (drawn once from the validation images).
    min_zoom : float in (0, 1]
        Smallest zoom of in-view training pairs (:func:`ptzlab.crops.sample_pairs`); 0.5 is the protocol,
        lower trains for goals further ahead (the ``all_noise_wide_zoom`` row).
    in_view_prob : float in [0, 1]
        Share of in-view pairs among the overlap training (and validation) pairs; 0.5 is the protocol,
        lower shows more partial goals (z = 1, only the centre in view).
    augment : bool
        Photometric augmentation of each pair (see :func:`ptzlab.augment.augment_pairs`).
    norm, input_norm, coordconv, stem_pool, head
        Encoder architecture options (:class:`ptzlab.models.PTZEncoder`).
    ema_decay : float in [0, 1)
        0 (default) ships the last iterate; above 0 the run also keeps an exponential moving average of the
        weights and BatchNorm statistics (``torch.optim.swa_utils.AveragedModel``, updated after every step:
        ``ema = decay * ema + (1 - decay) * weights``, i.e. an average over the last ~1 / (1 - decay) steps)
        and returns it as the trained model (the last iterate stays in ``TrainResult.raw_model``).
    precision : {'fp32', 'bf16', 'auto'}
        Forward-pass arithmetic: bf16 autocast (weights, Adam and the loss stay fp32) trains 1.4x (width 16)
        to 1.8x (width 64) faster on CPUs with AVX512-BF16 / AMX; 'auto' picks bf16 where the device has it
        natively (:func:`ptzlab.runtime.has_fast_bf16`), else fp32. A speed setting, like threads: the run
        records the precision it resolved to, and a resumed run may continue in another.
    seed : int
    """

    data: str = "all_noise"
    crop_size: int = 64
    width: int = 32
    batch_size: int = 128
    lr: float = 1e-3
    stage2_lr: float = 1e-4
    lr_schedule: str = "constant"
    curriculum: bool = True
    nonoverlap: bool = True
    max_steps: int | None = None
    max_seconds: float | None = None
    stage1_fraction: float = 0.6
    plateau_patience: int = 0
    eval_every: int = 100
    val_pairs: int = 512
    min_zoom: float = DEFAULT_MIN_ZOOM
    in_view_prob: float = DEFAULT_IN_VIEW_PROB
    augment: bool = False
    norm: str = "batch"
    input_norm: str = "none"
    coordconv: bool = True
    stem_pool: bool = True
    head: str = "pool"
    precision: str = "fp32"
    ema_decay: float = 0.0
    seed: int = 0

    def validate(self) -> "TrainConfig":
        """Raise ValueError naming the first bad field; return self."""
        for name in ("crop_size", "width", "batch_size", "eval_every", "val_pairs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.max_steps is None and self.max_seconds is None:
            raise ValueError("set a budget: max_steps and/or max_seconds")
        if self.max_steps is not None and (isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int)
                                           or self.max_steps < 1):
            raise ValueError(f"max_steps must be a positive int or None, got {self.max_steps!r}")
        if self.max_seconds is not None and not (self.max_seconds > 0):
            raise ValueError(f"max_seconds must be > 0 or None, got {self.max_seconds!r}")
        for name in ("lr", "stage2_lr"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 < self.stage1_fraction < 1.0:
            raise ValueError(f"stage1_fraction must be in (0, 1), got {self.stage1_fraction!r}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {NORMS}, got {self.norm!r}")
        if self.input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm must be one of {INPUT_NORMS}, got {self.input_norm!r}")
        check_min_zoom(self.min_zoom, self.crop_size)
        check_prob("in_view_prob", self.in_view_prob)
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay!r}")
        if self.plateau_patience < 0:
            raise ValueError(f"plateau_patience must be >= 0, got {self.plateau_patience!r}")
        return self

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass
class TrainResult:
    """What :func:`train_ptz` returns.

    ``model`` is the trained :class:`PTZEncoder` (eval mode, unwrapped from DDP): the weight average when
    ``config.ema_decay > 0``, whose last iterate is then ``raw_model`` (else None); ``history`` has lists
    ``step``, ``loss`` (mean training L1 of each logged interval), ``stage``, ``val_step``, ``val_loss``.
    ``switch_step`` is the step at which stage 2 began (None if it never did).
    """

    model: PTZEncoder
    config: TrainConfig
    steps: int
    seconds: float
    stage: int
    switch_step: int | None
    history: dict = field(default_factory=dict)
    stopped_by: str = ""
    raw_model: PTZEncoder | None = None

    @property
    def samples_per_second(self) -> float:
        return self.steps * self.config.batch_size / max(self.seconds, 1e-9)


def ptz_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L1 loss between predicted and true (p, t, z), both float (B, 3); a scalar tensor."""
    return F.l1_loss(pred, target)


def _pair_sampler(images, crop_size: int, device):
    """A :class:`ptzlab.crops.PairSampler` holding ``images`` on ``device`` (converted once)."""
    from ptzlab.crops import PairSampler

    return PairSampler(images, crop_size, device=device)


def _check_images(images, crop_size: int, what: str):
    shape = tuple(images.shape)
    if len(shape) != 4 or shape[3] != 3 or shape[0] < 1:
        raise ValueError(f"{what} must be uint8 (N, S, S, 3) with N >= 1, got shape {shape}")
    if shape[1] < 2 * crop_size or shape[2] < 2 * crop_size:
        raise ValueError(f"{what} are {shape[1]}x{shape[2]}, smaller than 2C = {2 * crop_size} for crop size {crop_size}")
    dtype = images.dtype
    if dtype not in (np.uint8, torch.uint8):
        raise ValueError(f"{what} must have dtype uint8, got {dtype}")


class _Dist:
    """torch.distributed facts for this process (a single process when not launched by torchrun)."""

    def __init__(self, enabled: bool, device):
        self.enabled = enabled
        self.rank, self.world = 0, 1
        if enabled:
            import torch.distributed as dist

            if not dist.is_initialized():
                if "RANK" not in os.environ:
                    raise ValueError("--ddp needs torchrun: python -m torch.distributed.run --nproc_per_node N "
                                     "-m ptzlab train --ddp ...")
                backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
                dist.init_process_group(backend)
            self.rank, self.world = dist.get_rank(), dist.get_world_size()

    @property
    def main(self) -> bool:
        return self.rank == 0

    def mean(self, value: float, device) -> float:
        if not self.enabled:
            return value
        import torch.distributed as dist

        t = torch.tensor([float(value)], dtype=torch.float64, device=device)
        dist.all_reduce(t)
        return float(t.item()) / self.world

    def any(self, flag: bool, device) -> bool:
        if not self.enabled:
            return flag
        import torch.distributed as dist

        t = torch.tensor([1.0 if flag else 0.0], device=device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() > 0)


# oneDNN's bf16 weight gradient of layer4's first (3x3, stride-2) conv over a 1x1 feature map - crops below
# 32 px - comes back NaN at times (torch 2.13 CPU build, seen at crop 16 within 0-200 steps; none in
# thousands of steps at crops 32 and 64)
MIN_BF16_CPU_CROP = 32


def _resolve_training_precision(cfg: TrainConfig, device) -> str:
    """'fp32' or 'bf16' for this run; 'auto' stays fp32 for CPU crops below MIN_BF16_CPU_CROP."""
    small_cpu_crop = torch.device(device).type == "cpu" and cfg.crop_size < MIN_BF16_CPU_CROP
    if cfg.precision == "bf16" and small_cpu_crop:
        raise ValueError(f"precision 'bf16' on the CPU needs crop_size >= {MIN_BF16_CPU_CROP}, got {cfg.crop_size}: "
                         "oneDNN's bf16 weight gradients over 1x1 feature maps can be NaN; use 'fp32' or 'auto'")
    if cfg.precision == "auto" and small_cpu_crop:
        return "fp32"
    return resolve_precision(cfg.precision, device)


def _stage_lr(cfg: TrainConfig, stage: int, progress_in_stage: float) -> float:
    base = cfg.stage2_lr if stage == 2 else cfg.lr
    if cfg.lr_schedule == "cosine":
        p = min(max(progress_in_stage, 0.0), 1.0)
        return base * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * p)))
    return base


def _overlap_prob(cfg: TrainConfig, stage: int) -> float:
    if not cfg.nonoverlap:
        return 1.0
    if cfg.curriculum and stage == 1:
        return 1.0
    return OVERLAP_PROB


def _progress(cfg: TrainConfig, step: int, seconds: float) -> float:
    """Share of the budget spent, in [0, 1] (the larger of the step and time shares)."""
    shares = []
    if cfg.max_steps is not None:
        shares.append(step / cfg.max_steps)
    if cfg.max_seconds is not None:
        shares.append(seconds / cfg.max_seconds)
    return min(max(shares), 1.0)


def _validation_set(val_sampler, cfg: TrainConfig, overlap_prob: float):
    gen = torch.Generator()
    gen.manual_seed(cfg.seed + 7919)
    return val_sampler.sample(cfg.val_pairs, overlap_prob, gen, min_zoom=cfg.min_zoom, in_view_prob=cfg.in_view_prob)


@torch.no_grad()
def _validation_loss(model, xy, batch_size: int, channels_last: bool) -> float:
    x, y = xy
    model.eval()
    total = 0.0
    for i in range(0, len(x), batch_size):
        xb = x[i:i + batch_size]
        if channels_last:
            xb = xb.contiguous(memory_format=torch.channels_last)
        total += float(F.l1_loss(model(xb), y[i:i + batch_size], reduction="sum"))
    model.train()
    return total / (3 * len(x))


def _weight_average(model, decay: float):
    """An ``AveragedModel`` keeping the EMA of ``model``'s weights and buffers (None when decay is 0)."""
    if decay <= 0:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


def _state_dict_for(cfg: TrainConfig, model, optimizer, stage, step, seconds, switch_step, best_val, bad_evals,
                    history, generator, interval=(0.0, 0), ema=None) -> dict:
    return {
        "format": "ptzlab", "kind": TRAIN_STATE_KIND, "config": cfg.as_dict(),
        "model": {k: v.detach().cpu() for k, v in unwrap(model).state_dict().items()},
        "optimizer": optimizer.state_dict(),
        "stage": stage, "step": step, "seconds": seconds,
        "switch_step": -1 if switch_step is None else switch_step,
        "best_val": best_val, "bad_evals": bad_evals,
        "history": history, "interval": [float(interval[0]), int(interval[1])],
        "generator": generator.get_state().cpu(),
        "torch_rng": torch.get_rng_state(),
        "ema": None if ema is None else {k: v.detach().cpu() for k, v in ema.state_dict().items()},
    }


RESUME_KEYS = ("data", "crop_size", "width", "batch_size", "curriculum", "nonoverlap", "norm", "input_norm",
               "coordconv", "stem_pool", "head", "seed", "augment", "min_zoom", "in_view_prob", "ema_decay")


# states written before a setting existed ran at its default
_DEFAULTS_OF_LATER_KEYS = {"min_zoom": DEFAULT_MIN_ZOOM, "in_view_prob": DEFAULT_IN_VIEW_PROB, "ema_decay": 0.0,
                           "stem_pool": True, "head": "pool"}


def load_train_state(path, cfg: TrainConfig) -> dict:
    """Read a ``train_state`` checkpoint and check it belongs to a run with ``cfg``'s defining settings.

    Raises CheckpointError naming the file and the first setting that differs.
    """
    state = load_checkpoint(path, kind=TRAIN_STATE_KIND)
    saved = {**_DEFAULTS_OF_LATER_KEYS, **state.get("config", {})}
    for key in RESUME_KEYS:
        if saved.get(key) != getattr(cfg, key):
            raise CheckpointError(
                f"{path} is a training state with {key}={saved.get(key)!r}, but this run has {key}={getattr(cfg, key)!r}; "
                "use another --checkpoint path or matching settings")
    return state


def train_ptz(images, val_images=None, config: TrainConfig | None = None, *, checkpoint=None, resume: bool = True,
              checkpoint_every_seconds: float = 120.0, checkpoint_every_steps: int | None = None,
              device=None, progress: bool = True, ddp: bool = False, callback=None, **overrides) -> TrainResult:
    """Train a PTZ encoder on crop pairs cut from ``images``.

    Parameters
    ----------
    images : uint8 (N, S, S, 3) numpy array or torch tensor, S >= 2 * crop_size
        Training images (noise, or room views).
    val_images : same type, optional
        Held-out images for the validation loss (plateau test); default: the last 1/16 of ``images``
        (at least 1), which are then not trained on.
    config : TrainConfig, optional
        Settings; keyword ``overrides`` replace fields (e.g. ``max_steps=200, curriculum=False``).
    checkpoint : path, optional
        Where the training state is written every interval (and at the end); when it exists and
        ``resume`` is true the run continues from it.
    checkpoint_every_seconds, checkpoint_every_steps : float, int
        Checkpoint interval (whichever comes first).
    device : torch.device, optional
        Default: cuda when present, else CPU.
    progress : bool
        Show a tqdm bar with the live loss and stage.
    ddp : bool
        Data-parallel under torchrun (see module docstring).
    callback : callable(step, loss), optional
        Called after every step (e.g. to plot live); an exception it raises stops the run at once
        (without a final checkpoint, like a kill).

    Returns
    -------
    TrainResult

    Raises
    ------
    ValueError
        bad settings or images.
    TrainingDiverged
        the loss became NaN/inf; the last checkpoint written before stays the good one.
    """
    cfg = TrainConfig(**{**(config.as_dict() if config else {}), **overrides}).validate()
    if not (isinstance(checkpoint_every_seconds, (int, float)) and checkpoint_every_seconds > 0):
        raise ValueError(f"checkpoint_every_seconds must be a number > 0, got {checkpoint_every_seconds!r}")
    if checkpoint_every_steps is not None and (isinstance(checkpoint_every_steps, bool) or not isinstance(
            checkpoint_every_steps, int) or checkpoint_every_steps < 1):
        raise ValueError(f"checkpoint_every_steps must be a positive int or None, got {checkpoint_every_steps!r}")
    device = torch.device(device) if device is not None else default_device()
    dist = _Dist(ddp, device)
    if dist.enabled and device.type == "cuda":
        device = torch.device("cuda", dist.rank % torch.cuda.device_count())
    cfg = replace(cfg, precision=_resolve_training_precision(cfg, device))  # record what runs, not 'auto'
    _check_images(images, cfg.crop_size, "training images")
    if val_images is None:
        n_val = max(1, len(images) // 16)
        if len(images) < 2:
            raise ValueError("need at least 2 images to hold one out for validation (or pass val_images)")
        images, val_images = images[:-n_val], images[-n_val:]
    _check_images(val_images, cfg.crop_size, "validation images")
    if cfg.batch_size % dist.world:
        raise ValueError(f"batch_size {cfg.batch_size} is not divisible by the {dist.world} processes")
    local_batch = cfg.batch_size // dist.world

    train_sampler = _pair_sampler(images, cfg.crop_size, device)
    val_sampler = _pair_sampler(val_images, cfg.crop_size, device)

    torch.manual_seed(cfg.seed)
    model = PTZEncoder(cfg.width, cfg.crop_size, norm=cfg.norm, coordconv=cfg.coordconv,
                       input_norm=cfg.input_norm, stem_pool=cfg.stem_pool, head=cfg.head).to(device)
    channels_last = use_channels_last(device)  # speed only; off where oneDNN's kernels are unsafe (AVX2)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    ema = _weight_average(model, cfg.ema_decay)
    generator = torch.Generator()  # CPU: the same pairs on any device
    generator.manual_seed(cfg.seed * 1000 + dist.rank)

    step, seconds, stage, switch_step = 0, 0.0, 1 if (cfg.curriculum and cfg.nonoverlap) else 2, None
    best_val, bad_evals = float("inf"), 0
    history = {"step": [], "loss": [], "stage": [], "val_step": [], "val_loss": []}
    checkpoint = Path(checkpoint) if checkpoint is not None else None
    resumed_interval = None
    if checkpoint is not None and resume and checkpoint.exists():
        state = load_train_state(checkpoint, cfg)
        unwrap(model).load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        if ema is not None:
            ema.load_state_dict(state["ema"])
        step, seconds, stage = int(state["step"]), float(state["seconds"]), int(state["stage"])
        switch_step = None if int(state["switch_step"]) < 0 else int(state["switch_step"])
        best_val, bad_evals = float(state["best_val"]), int(state["bad_evals"])
        history = state["history"]
        resumed_interval = state.get("interval")
        if dist.main:
            generator.set_state(state["generator"])
        else:  # other ranks: a distinct but reproducible continuation
            generator.manual_seed(cfg.seed * 1000 + dist.rank + 7 * step)
        torch.set_rng_state(state["torch_rng"])
        if dist.main and progress:
            print(f"resuming {checkpoint} at step {step} (stage {stage}, {seconds:.0f} s trained)", file=sys.stderr)

    train_model = model
    if dist.enabled:
        from torch.nn.parallel import DistributedDataParallel

        train_model = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)

    val_sets = {}

    def val_loss_now() -> float:
        p = _overlap_prob(cfg, stage)
        if p not in val_sets:
            val_sets[p] = _validation_set(val_sampler, cfg, p)
        return dist.mean(_validation_loss(model, val_sets[p], local_batch, channels_last), device)

    def save_state():
        if checkpoint is not None and dist.main:
            save_atomic(_state_dict_for(cfg, model, optimizer, stage, step, seconds, switch_step, best_val,
                                        bad_evals, history, generator, (interval_loss, interval_n), ema), checkpoint)

    bar = None
    if progress and dist.main:
        from tqdm.auto import tqdm

        total = cfg.max_steps if cfg.max_steps is not None else None
        bar = tqdm(total=total, initial=step, desc=f"train {cfg.data}", unit="step", dynamic_ncols=True)

    stage_start_progress = 0.0 if switch_step is None else _progress(cfg, switch_step, seconds)
    if switch_step is not None:
        stage_start_progress = history.get("switch_progress", stage_start_progress)
    last_ckpt_time, last_ckpt_step = time.perf_counter(), step
    interval_loss, interval_n = 0.0, 0
    if resumed_interval is not None:
        interval_loss, interval_n = float(resumed_interval[0]), int(resumed_interval[1])
    log_every = max(1, min(cfg.eval_every, 20))
    stopped_by = ""
    model.train()
    t_last = time.perf_counter()
    try:
        while True:
            prog = _progress(cfg, step, seconds)
            stop = prog >= 1.0
            if dist.enabled:
                stop = dist.any(stop, device)
            if stop:
                stopped_by = "steps" if cfg.max_steps is not None and step >= cfg.max_steps else "seconds"
                break
            # stage share of the budget for the lr schedule
            if stage == 1:
                in_stage = prog / cfg.stage1_fraction
            else:
                in_stage = (prog - stage_start_progress) / max(1e-9, 1.0 - stage_start_progress)
            lr = _stage_lr(cfg, stage, in_stage)
            for group in optimizer.param_groups:
                group["lr"] = lr

            x, y = train_sampler.sample(local_batch, _overlap_prob(cfg, stage), generator, min_zoom=cfg.min_zoom,
                                        in_view_prob=cfg.in_view_prob)
            if cfg.augment:
                from ptzlab.augment import augment_pairs

                x = augment_pairs(x, generator)
            if channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            with autocast(cfg.precision, device):
                pred = train_model(x)
            loss = ptz_loss(pred.float(), y)
            if not torch.isfinite(loss).all():
                where = f"; the last good checkpoint {checkpoint} is kept" if checkpoint is not None else ""
                raise TrainingDiverged(f"loss became {float(loss.detach())} at step {step + 1} (stage {stage}, lr {lr:g}){where}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if ema is not None:
                ema.update_parameters(model)
            step += 1
            now = time.perf_counter()
            seconds += now - t_last
            t_last = now
            loss_value = float(loss.detach())
            interval_loss += loss_value
            interval_n += 1
            if callback is not None:
                callback(step, loss_value)
            if step % log_every == 0:
                history["step"].append(step)
                history["loss"].append(interval_loss / interval_n)
                history["stage"].append(stage)
                if bar is not None:
                    bar.set_postfix(loss=f"{interval_loss / interval_n:.4f}", stage=stage, lr=f"{lr:.0e}")
                interval_loss, interval_n = 0.0, 0
            if bar is not None:
                bar.update(1)

            if step % cfg.eval_every == 0:
                v = val_loss_now()
                history["val_step"].append(step)
                history["val_loss"].append(v)
                if stage == 1:
                    if v < best_val * 0.99:
                        best_val, bad_evals = v, 0
                    else:
                        bad_evals += 1
                t_last = time.perf_counter()  # validation time is not training time
            if stage == 1:
                plateau = cfg.plateau_patience > 0 and bad_evals >= cfg.plateau_patience
                switch = plateau or _progress(cfg, step, seconds) >= cfg.stage1_fraction
                if dist.enabled:
                    switch = dist.any(switch, device)
                if switch:
                    stage, switch_step = 2, step
                    stage_start_progress = _progress(cfg, step, seconds)
                    history["switch_progress"] = stage_start_progress
                    if bar is not None:
                        bar.write(f"curriculum: stage 2 (overlap {OVERLAP_PROB:.2f}, lr {cfg.stage2_lr:g}) at step "
                                  f"{step} ({'plateau' if plateau else 'budget share'})")

            due = (checkpoint_every_steps is not None and step - last_ckpt_step >= checkpoint_every_steps) or \
                  (time.perf_counter() - last_ckpt_time >= checkpoint_every_seconds)
            if dist.enabled:
                due = dist.any(due, device)
            if due:
                save_state()
                last_ckpt_time, last_ckpt_step = time.perf_counter(), step
                t_last = time.perf_counter()
        if interval_n:  # the last, partial logging interval
            history["step"].append(step)
            history["loss"].append(interval_loss / interval_n)
            history["stage"].append(stage)
        save_state()
    finally:
        if bar is not None:
            bar.close()
    model.eval()
    last = unwrap(model)
    return TrainResult(model=last if ema is None else ema.module.eval(), config=cfg, steps=step, seconds=seconds,
                       stage=stage, switch_step=switch_step, history=history, stopped_by=stopped_by,
                       raw_model=None if ema is None else last)


def encoder_meta(result: TrainResult, **extra) -> dict:
    """Config entries recorded with a trained encoder: training data, curriculum, steps, seed, budget, machine."""
    cfg = result.config
    meta = {"train_data": cfg.data, "curriculum": cfg.curriculum, "nonoverlap": cfg.nonoverlap,
            "steps": result.steps, "train_seconds": round(result.seconds, 1), "seed": cfg.seed,
            "batch_size": cfg.batch_size, "lr": cfg.lr, "stage2_lr": cfg.stage2_lr, "augment": cfg.augment,
            "lr_schedule": cfg.lr_schedule, "min_zoom": cfg.min_zoom, "in_view_prob": cfg.in_view_prob,
            "precision": cfg.precision, "ema_decay": cfg.ema_decay,
            "switch_step": result.switch_step,
            "machine": machine_description()}
    meta.update(extra)
    return meta


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m ptzlab train", description="Train one PTZ encoder.")
    p.add_argument("--data", default="all_noise",
                   help=f"training set name for ptzlab.datasets.load, one of {', '.join(datasets.NAMES)} (default "
                        "all_noise); with --images, any name to record")
    p.add_argument("--preset", default="classroom", choices=sorted(PRESETS),
                   help="classroom (128/64, width 32) or paper (256/128, width 64)")
    p.add_argument("--minutes", type=positive_float, default=None, help="time budget in minutes")
    p.add_argument("--steps", type=positive_int, default=None, help="step budget")
    p.add_argument("--out", default=None, help="encoder file to write (default ptz_<data>_<preset>.pt here); "
                   "its folder must exist (see --make-dirs)")
    p.add_argument("--make-dirs", action="store_true",
                   help="create the folders of --out and --checkpoint when they do not exist")
    p.add_argument("--images", default=None, help="train on uint8 (N, 2C, 2C, 3) images from this .npy file "
                   "instead of ptzlab.datasets (the last 1/16 are held out for validation)")
    p.add_argument("--checkpoint", default=None, help="training-state file (default <out>.state); resumes if present")
    p.add_argument("--fresh", action="store_true", help="discard an existing training state instead of resuming")
    p.add_argument("--no-curriculum", action="store_true", help="overlap 2/3 from the first step")
    p.add_argument("--no-nonoverlap", action="store_true", help="never show no-overlap pairs")
    p.add_argument("--width", type=positive_int, default=None)
    p.add_argument("--batch-size", type=positive_int, default=None)
    p.add_argument("--crop-size", type=positive_int, default=None,
                   help="override the preset's crop size (images are 2C)")
    p.add_argument("--num-images", type=positive_int, default=None,
                   help="training images (default 10000; 64 under the test flag)")
    p.add_argument("--lr", type=positive_float, default=1e-3)
    p.add_argument("--lr-schedule", default="constant", choices=("constant", "cosine"))
    p.add_argument("--augment", action="store_true", help="photometric augmentation of the pairs")
    p.add_argument("--min-zoom", type=positive_float, default=DEFAULT_MIN_ZOOM,
                   help="smallest zoom of in-view pairs (protocol 0.5; lower finds goals further ahead)")
    p.add_argument("--input-norm", default="none", choices=INPUT_NORMS)
    p.add_argument("--no-stem-pool", action="store_true",
                   help="drop the max-pool after the stem (feature maps 2x larger, ~1.5x the training time)")
    p.add_argument("--head", default="pool", choices=HEADS,
                   help="pool: global average pool before the Linear (the paper's); flatten: the Linear reads "
                        "the whole last map")
    p.add_argument("--precision", default="auto", choices=PRECISIONS,
                   help="forward-pass arithmetic: bf16 autocast is 1.4-1.8x faster on CPUs with AVX512-BF16/AMX; "
                        "auto (default) = bf16 where the device has it natively, else fp32")
    p.add_argument("--ema-decay", type=float, default=0.0,
                   help="ship an exponential moving average of the weights (e.g. 0.999; default 0 = last iterate)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--checkpoint-minutes", type=positive_float, default=2.0,
                   help="minutes between training-state checkpoints (default 2)")
    p.add_argument("--ddp", action="store_true", help="data-parallel under torchrun (gloo on CPU)")
    p.add_argument("--cpu", action="store_true", help="train on the CPU even when a GPU is present")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="torch CPU threads (1 is fastest when other jobs share the cores)")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def _cli_config(args, preset, crop: int) -> TrainConfig:
    """The run's settings from the command line, validated before any data is built (InputError naming
    the option)."""
    cfg = TrainConfig(
        data=args.data, crop_size=crop, width=preset.width if args.width is None else args.width,
        batch_size=preset.batch_size if args.batch_size is None else args.batch_size, lr=args.lr,
        lr_schedule=args.lr_schedule, curriculum=not args.no_curriculum, nonoverlap=not args.no_nonoverlap,
        augment=args.augment, min_zoom=args.min_zoom, input_norm=args.input_norm, stem_pool=not args.no_stem_pool,
        head=args.head, precision=args.precision, ema_decay=args.ema_decay, seed=args.seed, max_steps=args.steps,
        max_seconds=None if args.minutes is None else 60.0 * args.minutes)
    try:
        return cfg.validate()
    except ValueError as err:
        raise InputError(f"bad training settings: {err}") from None


def cli(argv: list[str]) -> int:
    """``python -m ptzlab train --data all_noise --preset classroom --minutes M --out PATH [--no-curriculum]``.

    Every argument and both output paths (``--out``, ``--checkpoint``) are checked before any data is
    built or any step trained; a bad one is an :class:`~ptzlab.runtime.InputError` naming it.
    """
    args = _parse(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    preset = get_preset(args.preset)
    crop = preset.crop_size if args.crop_size is None else args.crop_size
    if args.minutes is None and args.steps is None:
        args.minutes = budget(10.0, 0.05)
    n_images = budget(10000, 64) if args.num_images is None else args.num_images
    cfg = _cli_config(args, preset, crop)
    out = check_output_file(args.out if args.out else f"ptz_{args.data}_{args.preset}.pt", "--out", args.make_dirs)
    ckpt = check_output_file(args.checkpoint if args.checkpoint else out.with_name(out.name + ".state"),
                             "--checkpoint", args.make_dirs)
    if out.resolve() == ckpt.resolve():
        raise InputError(f"--checkpoint {str(ckpt)!r} is the --out file; give the training state another name")
    if args.images and not Path(args.images).is_file():
        raise InputError(f"--images {args.images!r} does not exist or is not a file")
    if not args.images and args.data not in datasets.NAMES:
        raise InputError(f"--data must be one of {', '.join(datasets.NAMES)} (or pass --images), got {args.data!r}")
    device = torch.device("cpu") if args.cpu else default_device()
    is_main = not args.ddp or int(os.environ.get("RANK", "0")) == 0
    if is_main:  # temporary files that killed runs left beside the outputs
        remove_stale_tmp(out)
        remove_stale_tmp(ckpt)
    if args.fresh and ckpt.exists() and is_main:
        ckpt.unlink()
    if args.images:
        images, val = np.load(args.images, allow_pickle=False), None
        n_images = len(images)
    else:
        images = datasets.load(args.data, n_images, 2 * crop, seed=args.seed, progress=not args.no_progress)
        val = datasets.load(args.data, max(8, n_images // 16), 2 * crop, seed=args.seed + 10_000, progress=False)
    result = train_ptz(
        images, val, cfg, checkpoint=ckpt, checkpoint_every_seconds=60.0 * args.checkpoint_minutes, device=device,
        progress=not args.no_progress, ddp=args.ddp)
    if is_main:
        save_encoder(result.model, out, **encoder_meta(result, preset=args.preset, num_images=n_images,
                                                       world_size=int(os.environ.get("WORLD_SIZE", "1"))))
        print(f"{out}: {result.steps} steps in {result.seconds:.0f} s "
              f"({result.samples_per_second:.0f} samples/s), stage {result.stage}, "
              f"final loss {result.history['loss'][-1] if result.history['loss'] else float('nan'):.4f}")
        ckpt.unlink(missing_ok=True)  # finished: the next run with this --out starts afresh
    if args.ddp:
        import torch.distributed as tdist

        if tdist.is_initialized():
            tdist.barrier()  # rank 0 may still be saving: tear down together (gloo aborts otherwise)
            tdist.destroy_process_group()
    return 0
