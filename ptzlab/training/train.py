"""PTZ encoder training: L1 loss, Adam, the overlap-first curriculum, budgets, atomic checkpoints, resume, DDP.

The loop itself is :func:`fit`, about twenty lines: draw a batch of crop pairs at the curriculum's overlap
probability, augment it, take one Adam step on the L1 loss (:func:`train_step`), log, validate, switch
stage, checkpoint. What is not the loop lives in :class:`TrainingRun`, a small object with one named
method per chore (the loss history, validation, the curriculum switch, the budgets, data-parallel
agreement) on top of what every trainer of the package shares (:class:`ptzlab.training.loop.TrainingLoop`:
the training clock, the plateau rule, the checkpoint format, resume, progress); :func:`train_ptz` builds a
run, calls :func:`fit` and returns a :class:`TrainResult`. The settings are
:class:`ptzlab.training.config.TrainConfig`; data-parallel agreement is :class:`ptzlab.training.data_parallel.DistributedRun`.

The curriculum (the paper's): stage 1 trains on overlap pairs only (overlap probability 1) at lr 1e-3
until the validation loss stops improving (or a share of the budget is spent); stage 2 mixes in the
no-overlap pairs (overlap probability 2/3) at lr 1e-4. Without the curriculum the run is in stage 2 from
its first step (overlap probability 2/3, lr ``stage2_lr``). ``nonoverlap=False`` never shows a no-overlap
pair (the paper's "natural w/o non-overlap" row) and has no switch either: one stage, overlap
probability 1, lr ``stage2_lr``.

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
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ptzlab.base.checkpoints import CheckpointError, claim_training_outputs, remove_stale_tmp
from ptzlab.base.inputs import (
    InputError,
    float_in,
    int_in,
    minutes_budget,
    positive_float,
    read_images_file,
    seed_value,
    step_count,
    thread_count,
)
from ptzlab.base.output_files import check_output_file
from ptzlab.base.runtime import (
    PRECISIONS,
    autocast,
    budget,
    default_device,
    machine_description,
    resolve_precision,
    use_channels_last,
)
from ptzlab.data import sets as datasets
from ptzlab.ptz.augment import augment_pairs
from ptzlab.ptz.crops import DEFAULT_MIN_ZOOM, PairSampler
from ptzlab.ptz.models import (
    CROP_SIZE_RANGE,
    WIDTH_RANGE,
    PTZEncoder,
    load_encoder,
    save_encoder,
    unwrap,
)
from ptzlab.ptz.presets import PRESETS, Preset, get_preset
from ptzlab.training.config import (
    DEFAULTS_OF_MISSING_KEYS,
    MAX_BATCH,
    MAX_IMAGES,
    RESUME_KEYS,
    TrainConfig,
    retired_setting,
)
from ptzlab.training.data_parallel import DistributedRun
from ptzlab.training.loop import TrainingLoop, read_training_state

TRAIN_STATE_KIND = "train_state"
OVERLAP_PROB = 2.0 / 3.0


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint (if any) is kept as it was.
    Lesson 3."""


@dataclass
class TrainResult:
    """What :func:`train_ptz` returns. Lesson 2 §3.

    ``model`` is the trained :class:`PTZEncoder` (eval mode, unwrapped from DDP); ``history`` has lists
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

    @property
    def samples_per_second(self) -> float:
        return self.steps * self.config.batch_size / max(self.seconds, 1e-9)


# ------------------------------------------------------------------------------------------- the loop
def ptz_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L1 loss between predicted and true (p, t, z), both float (B, 3); a scalar tensor.
    Lesson 3 §1."""
    return F.l1_loss(pred, target)


def train_step(
    model,
    optimizer,
    x: torch.Tensor,
    y: torch.Tensor,
    precision: str = "fp32",
    channels_last: bool = False,
) -> float:
    """One optimizer step on a batch of crop pairs; returns its L1 loss. Lesson 2 §3.

    Parameters
    ----------
    model : PTZEncoder (or its DDP wrapper), in training mode
    optimizer : torch.optim.Optimizer over the model's parameters
    x : float (B, 6, C, C) in [-1, 1]
        Current view (channels 0-2) and goal view (3-5), on the model's device.
    y : float (B, 3)
        True (p, t, z) in [0, 1].
    precision : {'fp32', 'bf16'}
        The forward pass's arithmetic (:func:`ptzlab.base.runtime.autocast`); the loss, the gradients and Adam
        stay fp32.
    channels_last : bool
        Feed ``x`` in the channels-last memory format (speed only; the model must be in it too).

    Returns
    -------
    float, the batch's mean absolute error over the three coordinates.

    Raises
    ------
    TrainingDiverged
        the loss is NaN or infinite (no step is taken).
    """
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    with autocast(precision, x.device):
        pred = model(x)
    loss = ptz_loss(pred.float(), y)
    if not torch.isfinite(loss).all():
        raise TrainingDiverged(f"loss became {float(loss.detach())}")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def overlap_prob(cfg: TrainConfig, stage: int) -> float:
    """The share of overlap pairs in a training batch of ``stage`` (1 or 2): 1 in stage 1 and without
    no-overlap pairs, else 2/3 (:data:`OVERLAP_PROB`). Lesson 3 §2."""
    if not cfg.nonoverlap:
        return 1.0
    if cfg.curriculum and stage == 1:
        return 1.0
    return OVERLAP_PROB


def budget_share(cfg: TrainConfig, step: int, seconds: float) -> float:
    """Share of the budget spent, in [0, 1] (the larger of the step and time shares).
    Lesson 3 §2."""
    shares = []
    if cfg.max_steps is not None:
        shares.append(step / cfg.max_steps)
    if cfg.max_seconds is not None:
        shares.append(seconds / cfg.max_seconds)
    return min(max(shares), 1.0)


def stage1_over(cfg: TrainConfig, step: int, seconds: float, bad_evals: int) -> bool:
    """Stage 1 ends on a plateau (``bad_evals`` >= ``plateau_patience`` > 0) or at ``stage1_fraction`` spent.
    Lesson 3 §2."""
    return bool(
        cfg.plateau_patience > 0
        and bad_evals >= cfg.plateau_patience
        or budget_share(cfg, step, seconds) >= cfg.stage1_fraction
    )


def fit(run: TrainingRun, callback=None) -> str:
    """Train ``run`` until its budget is spent: the whole training loop. Lesson 2 §3.

    Parameters
    ----------
    run : TrainingRun
        The model, optimizer, pair samplers, generator and bookkeeping (fresh or resumed).
    callback : callable(step, loss), optional
        Called after every step; an exception it raises stops the run at once (like a kill).

    Returns
    -------
    str, why it stopped: ``'steps'`` or ``'seconds'``.
    """
    cfg = run.config
    while not run.budget_spent():
        x, y = run.sampler.sample(
            run.local_batch, overlap_prob(cfg, run.stage), run.generator, min_zoom=cfg.min_zoom
        )
        if cfg.augment:
            x = augment_pairs(x, run.generator)
        loss = train_step(run.train_model, run.optimizer, x, y, cfg.precision, run.channels_last)
        run.record(loss)  # step count, training clock, loss history, progress bar
        if callback is not None:
            callback(run.step, loss)
        if run.step % cfg.eval_every == 0:
            run.validate()  # validation loss; stage 1 counts validations without a 1 % gain
        if run.stage == 1 and run.stage1_over():
            run.start_stage2()  # the curriculum switch: overlap 2/3, lr stage2_lr
        if run.checkpoint_due():
            run.save()
    return run.stopped_by()


# ------------------------------------------------------------------------------- around the loop
def check_images(images, crop_size: int, what: str) -> None:
    """ValueError unless ``images`` are uint8 (N, S, S, 3), N >= 1, S >= 2 * ``crop_size``.
    Lesson 3."""
    shape = tuple(images.shape)
    if len(shape) != 4 or shape[3] != 3 or shape[0] < 1:
        raise ValueError(f"{what} must be uint8 (N, S, S, 3) with N >= 1, got shape {shape}")
    if shape[1] < 2 * crop_size or shape[2] < 2 * crop_size:
        raise ValueError(
            f"{what} are {shape[1]}x{shape[2]}, smaller than 2C = {2 * crop_size} for crop size {crop_size}"
        )
    dtype = images.dtype
    if dtype not in (np.uint8, torch.uint8):
        raise ValueError(f"{what} must have dtype uint8, got {dtype}")


# oneDNN's bf16 weight gradient of layer4's first (3x3, stride-2) conv over a 1x1 feature map - crops below
# 32 px - comes back NaN at times (torch 2.13 CPU build, seen at crop 16 within 0-200 steps; none in
# thousands of steps at crops 32 and 64)
MIN_BF16_CPU_CROP = 32


def training_precision(cfg: TrainConfig, device) -> str:
    """'fp32' or 'bf16' for this run; 'auto' stays fp32 for CPU crops below :data:`MIN_BF16_CPU_CROP`.
    Lesson 3."""
    small_cpu_crop = torch.device(device).type == "cpu" and cfg.crop_size < MIN_BF16_CPU_CROP
    if cfg.precision == "bf16" and small_cpu_crop:
        raise ValueError(
            f"precision 'bf16' on the CPU needs crop_size >= {MIN_BF16_CPU_CROP}, got {cfg.crop_size}: "
            "oneDNN's bf16 weight gradients over 1x1 feature maps can be NaN; use 'fp32' or 'auto'"
        )
    if cfg.precision == "auto" and small_cpu_crop:
        return "fp32"
    return resolve_precision(cfg.precision, device)


@torch.no_grad()
def validation_loss(model, xy, batch_size: int, channels_last: bool = False) -> float:
    """Mean L1 of ``model`` (eval mode, then back to training) on the pairs ``xy`` = (x (N, 6, C, C), y (N, 3)).
    Lesson 3."""
    x, y = xy
    model.eval()
    total = 0.0
    for i in range(0, len(x), batch_size):
        xb = x[i : i + batch_size]
        if channels_last:
            xb = xb.contiguous(memory_format=torch.channels_last)
        total += float(F.l1_loss(model(xb), y[i : i + batch_size], reduction="sum"))
    model.train()
    return total / (3 * len(x))


def load_train_state(path, cfg: TrainConfig) -> dict:
    """Read a ``train_state`` checkpoint and check it belongs to a run with ``cfg``'s defining settings.
    Lesson 3.

    Raises CheckpointError naming the file and the first setting that differs (or that only an option
    the package no longer has could have set).
    """
    state = read_training_state(path, TRAIN_STATE_KIND)
    saved = {**DEFAULTS_OF_MISSING_KEYS, **state.get("config", {})}
    retired = retired_setting(saved)
    if retired is not None:
        raise CheckpointError(
            f"{path} is a training state with {retired}, an option this version no longer has; "
            "use another --checkpoint path (or --fresh)"
        )
    for key in RESUME_KEYS:
        if saved.get(key) != getattr(cfg, key):
            raise CheckpointError(
                f"{path} is a training state with {key}={saved.get(key)!r}, but this run has {key}={getattr(cfg, key)!r}; "
                "use another --checkpoint path or matching settings"
            )
    return state


class TrainingRun(TrainingLoop):
    """One encoder training run: what differs from the shared :class:`~ptzlab.training.loop.TrainingLoop`.
    Lesson 3.

    The data (crop pairs cut from the images by :class:`ptzlab.ptz.crops.PairSampler` at the stage's overlap
    probability), the loss (L1, :func:`train_step`), the curriculum's two stages (stage 1 ends on a
    :class:`~ptzlab.training.loop.Plateau` of the validation loss or a share of the budget), the step and
    time budgets and data-parallel agreement; the checkpoint adds ``stage``, ``switch_step``, ``interval``
    (the partial logging interval) and the RNG states to the shared entries.

    Parameters
    ----------
    config : TrainConfig
        Validated, with ``precision`` already resolved ('fp32' or 'bf16').
    images, val_images : uint8 (N, S, S, 3) arrays or tensors, S >= 2 * crop_size
        Training and validation images.
    device : torch.device
    dist : DistributedRun
        This process's place in a data-parallel run (a single process otherwise).
    checkpoint : Path or None
        Where the training state is written.
    checkpoint_every_seconds, checkpoint_every_steps : float, int or None
        Checkpoint interval (whichever comes first).

    Attributes
    ----------
    model : PTZEncoder
        The encoder being trained (unwrapped); ``train_model`` is what the step runs (its DDP wrapper
        when data-parallel).
    sampler, val_sampler : ptzlab.ptz.crops.PairSampler
    generator : torch.Generator
        CPU generator of every pair and augmentation draw (the same pairs on any device).
    step, seconds, stage, switch_step
        Steps taken, training seconds (validation and checkpoints not counted), stage 1 or 2, and the
        step stage 2 began at (None before).
    history : dict of lists
        ``step``, ``loss``, ``stage`` (one entry per logged interval), ``val_step``, ``val_loss``.
    """

    kind = TRAIN_STATE_KIND

    def __init__(
        self,
        config: TrainConfig,
        images,
        val_images,
        device,
        dist: DistributedRun,
        checkpoint=None,
        checkpoint_every_seconds: float = 120.0,
        checkpoint_every_steps: int | None = None,
        init_weights=None,
    ):
        cfg = config
        self.device, self.dist = device, dist
        self.local_batch = cfg.batch_size // dist.world
        self.sampler = pair_source(images, cfg.crop_size, device)
        self.val_sampler = pair_source(val_images, cfg.crop_size, device)
        torch.manual_seed(cfg.seed)
        model = PTZEncoder(cfg.width, cfg.crop_size, stem_pool=cfg.stem_pool).to(device)
        if init_weights is not None:
            model.load_state_dict(starting_weights(init_weights, cfg).state_dict())
        self.channels_last = use_channels_last(
            device
        )  # speed only; off where oneDNN's kernels are unsafe (AVX2)
        if self.channels_last:
            model = model.to(memory_format=torch.channels_last)
        self.config, self.stage = cfg, 1 if (cfg.curriculum and cfg.nonoverlap) else 2
        super().__init__(
            model,
            torch.optim.Adam(model.parameters(), lr=self.lr()),
            checkpoint,
            patience=cfg.plateau_patience,
            min_delta=0.01,
        )
        self.switch_step = None
        self.generator = torch.Generator()
        self.generator.manual_seed(cfg.seed * 1000 + dist.rank)
        self.train_model = self.model
        self.history = {"step": [], "loss": [], "stage": [], "val_step": [], "val_loss": []}
        self.interval_loss, self.interval_n = 0.0, 0
        self.log_every = max(1, min(cfg.eval_every, 20))
        self.checkpoint_every_seconds, self.checkpoint_every_steps = (
            checkpoint_every_seconds,
            checkpoint_every_steps,
        )
        self._val_sets = {}

    # --- what the shared loop saves
    def config_record(self) -> dict:
        return self.config.as_dict()

    def extra_state(self) -> dict:
        return {
            "stage": self.stage,
            "switch_step": -1 if self.switch_step is None else self.switch_step,
            "interval": [float(self.interval_loss), int(self.interval_n)],
            "generator": self.generator.get_state().cpu(),
            "torch_rng": torch.get_rng_state(),
        }

    def load_extra_state(self, state: dict) -> None:
        self.stage = int(state["stage"])
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr()
        self.switch_step = None if int(state["switch_step"]) < 0 else int(state["switch_step"])
        self.interval_loss, self.interval_n = float(state["interval"][0]), int(state["interval"][1])
        if self.dist.main:
            self.generator.set_state(state["generator"])
        else:  # other ranks: a distinct but reproducible continuation
            self.generator.manual_seed(self.config.seed * 1000 + self.dist.rank + 7 * self.step)
        torch.set_rng_state(state["torch_rng"])

    # --- data-parallel, progress: before the loop
    def wrap_for_ddp(self) -> None:
        """Train through a DistributedDataParallel wrapper (gradients averaged over the processes)."""
        if self.dist.enabled:
            from torch.nn.parallel import DistributedDataParallel  # only data-parallel runs need it

            ids = [self.device.index] if self.device.type == "cuda" else None
            self.train_model = DistributedDataParallel(self.model, device_ids=ids)

    def show_progress(self) -> None:
        """A text progress bar with the live loss and stage (rank 0 only)."""
        if self.dist.main:
            super().show_progress(
                f"train {self.config.data}", self.config.max_steps, initial=self.step
            )

    def start_clock(self) -> None:
        """Start timing training (called once the run is built, and after each checkpoint)."""
        super().start_clock()
        self._last_ckpt_time, self._last_ckpt_step = self._t_last, self.step

    # --- what fit calls
    def budget_spent(self) -> bool:
        """True once the step or time budget is used up (any process's, when data-parallel)."""
        return self.dist.any(budget_share(self.config, self.step, self.seconds) >= 1.0, self.device)

    def stopped_by(self) -> str:
        """'steps' when the step budget ended the run, else 'seconds'."""
        return (
            "steps"
            if self.config.max_steps is not None and self.step >= self.config.max_steps
            else "seconds"
        )

    def lr(self) -> float:
        """This stage's learning rate."""
        return self.config.stage2_lr if self.stage == 2 else self.config.lr

    def record(self, loss: float) -> None:
        """Count the step, add its time to the clock and its loss to the interval, log every ``log_every``."""
        self.step += 1
        self.tick()
        self.interval_loss += loss
        self.interval_n += 1
        if self.step % self.log_every == 0:
            self.log_interval()
        self.advance(1)

    def log_interval(self) -> None:
        """Append the mean loss of the steps since the last entry to the history."""
        mean = self.interval_loss / self.interval_n
        self.history["step"].append(self.step)
        self.history["loss"].append(mean)
        self.history["stage"].append(self.stage)
        self.advance(0, loss=f"{mean:.4f}", stage=self.stage, lr=f"{self.lr():.0e}")
        self.interval_loss, self.interval_n = 0.0, 0

    def validate(self) -> float:
        """Validation loss on the fixed pairs of this stage's overlap probability; in stage 1 it feeds the
        plateau rule (validations without a 1 % improvement). Not counted as training time."""
        p = overlap_prob(self.config, self.stage)
        if p not in self._val_sets:
            gen = torch.Generator()
            gen.manual_seed(self.config.seed + 7919)
            self._val_sets[p] = self.val_sampler.sample(
                self.config.val_pairs, p, gen, min_zoom=self.config.min_zoom
            )
        v = self.dist.mean(
            validation_loss(self.model, self._val_sets[p], self.local_batch, self.channels_last),
            self.device,
        )
        self.history["val_step"].append(self.step)
        self.history["val_loss"].append(v)
        if self.stage == 1:
            self.val_plateau.update(v)
        super().start_clock()  # validation is not training time
        return v

    @property
    def bad_evals(self) -> int:
        """Stage 1's validations in a row without a 1 % improvement (the plateau rule's count)."""
        return self.val_plateau.bad

    def stage1_over(self) -> bool:
        """Stage 1 ends by :func:`stage1_over` (on every process of a distributed run when on one)."""
        over = stage1_over(self.config, self.step, self.seconds, self.bad_evals)
        return self.dist.any(over, self.device)

    def start_stage2(self) -> None:
        """The curriculum switch: no-overlap pairs join (overlap 2/3) at lr ``stage2_lr``."""
        self.stage, self.switch_step = (
            2,
            self.step,
        )  # the bar's postfix shows the stage; the result records the step
        for group in self.optimizer.param_groups:
            group["lr"] = self.config.stage2_lr

    def checkpoint_due(self) -> bool:
        """A checkpoint interval (steps or seconds) has passed since the last one."""
        steps = self.checkpoint_every_steps
        due = (steps is not None and self.step - self._last_ckpt_step >= steps) or (
            time.perf_counter() - self._last_ckpt_time >= self.checkpoint_every_seconds
        )
        return self.dist.any(due, self.device)

    def save(self) -> None:
        """Write the whole training state atomically (rank 0, when there is a checkpoint path)."""
        if self.dist.main:
            super().save()
        self.start_clock()

    # --- after the loop
    def finish(self) -> None:
        """Log the last, partial interval and write the final checkpoint."""
        if self.interval_n:
            self.log_interval()
        self.save()


def check_intervals(checkpoint_every_seconds, checkpoint_every_steps) -> None:
    """ValueError unless the checkpoint interval is seconds > 0 and steps a positive int or None.
    Lesson 3."""
    if not (isinstance(checkpoint_every_seconds, (int, float)) and checkpoint_every_seconds > 0):
        raise ValueError(
            f"checkpoint_every_seconds must be a number > 0, got {checkpoint_every_seconds!r}"
        )
    if checkpoint_every_steps is not None and (
        isinstance(checkpoint_every_steps, bool)
        or not isinstance(checkpoint_every_steps, int)
        or checkpoint_every_steps < 1
    ):
        raise ValueError(
            f"checkpoint_every_steps must be a positive int or None, got {checkpoint_every_steps!r}"
        )


def starting_weights(path, cfg: TrainConfig) -> PTZEncoder:
    """The encoder at ``path`` that a run fine-tunes, checked to have the run's architecture.
    Lesson 3."""
    start = load_encoder(path)
    theirs = {k: start.config.get(k) for k in ("width", "crop_size", "stem_pool")}
    ours = {"width": cfg.width, "crop_size": cfg.crop_size, "stem_pool": cfg.stem_pool}
    if theirs != ours:
        raise ValueError(f"{path}: encoder {theirs} does not match the run's {ours}")
    return start.float()


def _rendered_pairs(data) -> bool:
    """Whether ``data`` is pre-rendered pairs (``ptzlab.data.motion_pairs.MotionPairs`` or a
    ``MotionPairSampler``) rather than images (a uint8 (N, S, S, 3) array or tensor)."""
    if isinstance(data, (np.ndarray, torch.Tensor)):
        return False
    # deferred: the motion-pair module loads the world (pymunk, the renderer); a run on images never does
    from ptzlab.data.motion_pairs import MotionPairs, MotionPairSampler

    return isinstance(data, (MotionPairs, MotionPairSampler))


def pair_source(data, crop_size: int, device):
    """What a run draws its pairs from: crop pairs cut from images (``ptzlab.ptz.crops.PairSampler``), or
    pre-rendered pairs (``ptzlab.data.motion_pairs.MotionPairs``, or a ``MotionPairSampler`` that mixes
    crops in). Lesson 3."""
    if not _rendered_pairs(data):
        return PairSampler(data, crop_size, device=device)
    # deferred: the motion-pair module loads the world (pymunk, the renderer)
    from ptzlab.data.motion_pairs import MotionPairSampler

    if isinstance(data, MotionPairSampler):
        return data
    if data.crop_size != crop_size:
        raise ValueError(
            f"motion pairs are {data.crop_size} px, the run's crop size is {crop_size}"
        )
    return MotionPairSampler(data, device)


def held_out(images, val_images, crop_size: int):
    """(training, validation) images, both checked (:func:`check_images`): ``val_images``, or by default the
    last 1/16 of ``images`` (at least 1), which are then not trained on. Pre-rendered pairs
    (``MotionPairs`` or a ``MotionPairSampler``) come with their own validation pairs, which are required.
    Lesson 3."""
    if _rendered_pairs(images):
        if not _rendered_pairs(val_images):
            raise ValueError(
                "training on rendered pairs needs val_images: validation pairs (MotionPairs)"
            )
        return images, val_images
    check_images(images, crop_size, "training images")
    if val_images is None:
        n_val = max(1, len(images) // 16)
        if len(images) < 2:
            raise ValueError(
                "need at least 2 images to hold one out for validation (or pass val_images)"
            )
        images, val_images = images[:-n_val], images[-n_val:]
    check_images(val_images, crop_size, "validation images")
    return images, val_images


def train_ptz(
    images,
    val_images=None,
    config: TrainConfig | None = None,
    *,
    checkpoint=None,
    resume: bool = True,
    checkpoint_every_seconds: float = 120.0,
    checkpoint_every_steps: int | None = None,
    device=None,
    progress: bool = True,
    ddp: bool = False,
    callback=None,
    init_weights=None,
    **overrides,
) -> TrainResult:
    """Train a PTZ encoder on crop pairs cut from ``images`` (:class:`TrainingRun`, then :func:`fit`).
    Lesson 2 §3.

    Parameters
    ----------
    images : uint8 (N, S, S, 3) numpy array or torch tensor, S >= 2 * crop_size
        Training images (noise, or room views); or pre-rendered pairs (``ptzlab.data.motion_pairs.MotionPairs``,
        or a ``MotionPairSampler``), drawn at the curriculum's overlap share like crop pairs.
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
    device : torch.device, optional; default: cuda when present, else CPU
    progress : bool, show a text progress bar with the live loss and stage
    ddp : bool
        Data-parallel under torchrun (see module docstring).
    callback : callable(step, loss), optional
        Called after every step (e.g. to plot live); an exception it raises stops the run at once
        (without a final checkpoint, like a kill).
    init_weights : path, optional
        An encoder file (``ptzlab.ptz.models.save_encoder``) of the run's architecture to start from (fine-tuning)
        instead of a fresh initialisation; a resumed run continues from its checkpoint either way.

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
    check_intervals(checkpoint_every_seconds, checkpoint_every_steps)
    device = torch.device(device) if device is not None else default_device()
    dist = DistributedRun(ddp, device)
    if dist.enabled and device.type == "cuda":
        device = torch.device("cuda", dist.rank % torch.cuda.device_count())
    cfg = replace(cfg, precision=training_precision(cfg, device))  # record what runs, not 'auto'
    images, val_images = held_out(images, val_images, cfg.crop_size)
    if cfg.batch_size % dist.world:
        raise ValueError(
            f"batch_size {cfg.batch_size} is not divisible by the {dist.world} processes"
        )

    checkpoint = Path(checkpoint) if checkpoint is not None else None
    run = TrainingRun(
        cfg,
        images,
        val_images,
        device,
        dist,
        checkpoint,
        checkpoint_every_seconds,
        checkpoint_every_steps,
        init_weights,
    )
    if checkpoint is not None and resume and checkpoint.exists():
        run.resume(load_train_state(checkpoint, cfg))
        if dist.main and progress:
            print(
                f"resuming {checkpoint} at step {run.step} (stage {run.stage}, {run.seconds:.0f} s trained)",
                file=sys.stderr,
            )
    run.wrap_for_ddp()
    if progress:
        run.show_progress()
    run.model.train()
    run.start_clock()
    try:
        stopped_by = fit(run, callback)
        run.finish()
    except TrainingDiverged as err:
        where = f"; the last good checkpoint {checkpoint} is kept" if checkpoint is not None else ""
        raise TrainingDiverged(
            f"{err} at step {run.step + 1} (stage {run.stage}, lr {run.lr():g}){where}"
        ) from None
    except (
        KeyboardInterrupt
    ) as exc:  # Ctrl-C or SIGTERM: the state saved now, not at the next interval
        raise run.interrupted(exc) from None
    finally:
        run.close()
    run.model.eval()
    return TrainResult(
        model=unwrap(run.model),
        config=cfg,
        steps=run.step,
        seconds=run.seconds,
        stage=run.stage,
        switch_step=run.switch_step,
        history=run.history,
        stopped_by=stopped_by,
    )


def encoder_meta(result: TrainResult, **extra) -> dict:
    """Config entries recorded with a trained encoder: training data, curriculum, steps, seed, budget, machine.
    Lesson 3."""
    cfg = result.config
    meta = {
        "train_data": cfg.data,
        "curriculum": cfg.curriculum,
        "nonoverlap": cfg.nonoverlap,
        "steps": result.steps,
        "train_seconds": round(result.seconds, 1),
        "seed": cfg.seed,
        "batch_size": cfg.batch_size,
        "lr": cfg.lr,
        "stage2_lr": cfg.stage2_lr,
        "augment": cfg.augment,
        "min_zoom": cfg.min_zoom,
        "precision": cfg.precision,
        "switch_step": result.switch_step,
        "machine": machine_description(),
    }
    meta.update(extra)
    return meta


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m ptzlab train", description="Train one PTZ encoder.")
    p.add_argument(
        "--data",
        default="all_noise",
        help=f"training set name for ptzlab.data.sets.load, one of {', '.join(datasets.NAMES)} (default "
        "all_noise); with --images, any name to record",
    )
    p.add_argument(
        "--preset",
        default="classroom",
        choices=sorted(PRESETS),
        help="classroom (128/64, width 16, batch 64: Table 1's) or paper (256/128, width 64, batch 512)",
    )
    p.add_argument("--minutes", type=minutes_budget, default=None, help="time budget in minutes")
    p.add_argument("--steps", type=step_count, default=None, help="step budget")
    p.add_argument(
        "--out",
        default=None,
        help="encoder file to write (default ptz_<data>_<preset>.pt here); "
        "its folder must exist (see --make-dirs)",
    )
    p.add_argument(
        "--make-dirs",
        action="store_true",
        help="create the folders of --out and --checkpoint when they do not exist",
    )
    p.add_argument(
        "--images",
        default=None,
        help="train on uint8 (N, 2C, 2C, 3) images from this .npy file "
        "instead of ptzlab.data.sets (the last 1/16 are held out for validation)",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        help="training-state file (default <out>.state); resumes if present",
    )
    p.add_argument(
        "--fresh",
        action="store_true",
        help="discard an existing training state instead of resuming",
    )
    p.add_argument("--no-curriculum", action="store_true", help="overlap 2/3 from the first step")
    p.add_argument("--no-nonoverlap", action="store_true", help="never show no-overlap pairs")
    p.add_argument("--width", type=int_in(*WIDTH_RANGE), default=None)
    p.add_argument("--batch-size", type=int_in(1, MAX_BATCH), default=None)
    p.add_argument(
        "--crop-size",
        type=int_in(*CROP_SIZE_RANGE),
        default=None,
        help="override the preset's crop size (images are 2C)",
    )
    p.add_argument(
        "--num-images",
        type=int_in(1, MAX_IMAGES),
        default=None,
        help="training images (default 10000; 64 under the test flag)",
    )
    p.add_argument("--lr", type=float_in(0.0, 10.0), default=1e-3)
    p.add_argument(
        "--no-augment", action="store_true", help="no photometric augmentation of the pairs"
    )
    p.add_argument(
        "--min-zoom",
        type=positive_float,
        default=DEFAULT_MIN_ZOOM,
        help="smallest zoom of in-view pairs (protocol 0.5; lower finds goals further ahead)",
    )
    p.add_argument(
        "--no-stem-pool",
        action="store_true",
        help="drop the max-pool after the stem (feature maps 2x larger, ~1.5x the training time)",
    )
    p.add_argument(
        "--precision",
        default="auto",
        choices=PRECISIONS,
        help="forward-pass arithmetic: bf16 autocast is 1.4-1.8x faster on CPUs with AVX512-BF16/AMX; "
        "auto (default) = bf16 where the device has it natively, else fp32",
    )
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument(
        "--checkpoint-minutes",
        type=minutes_budget,
        default=2.0,
        help="minutes between training-state checkpoints (default 2)",
    )
    p.add_argument("--ddp", action="store_true", help="data-parallel under torchrun (gloo on CPU)")
    p.add_argument("--cpu", action="store_true", help="train on the CPU even when a GPU is present")
    p.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch CPU threads (1 is fastest when other jobs share the cores)",
    )
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def _cli_config(args, preset: Preset, crop: int) -> TrainConfig:
    """The run's settings from the command line, validated before any data is built (InputError naming
    the option)."""
    cfg = TrainConfig(
        data=args.data,
        crop_size=crop,
        width=preset.width if args.width is None else args.width,
        batch_size=preset.batch_size if args.batch_size is None else args.batch_size,
        lr=args.lr,
        curriculum=not args.no_curriculum,
        nonoverlap=not args.no_nonoverlap,
        augment=not args.no_augment,
        min_zoom=args.min_zoom,
        stem_pool=not args.no_stem_pool,
        precision=args.precision,
        seed=args.seed,
        max_steps=args.steps,
        max_seconds=None if args.minutes is None else 60.0 * args.minutes,
    )
    try:
        return cfg.validate()
    except ValueError as err:
        raise InputError(f"bad training settings: {err}") from None


def cli(argv: list[str]) -> int:
    """``python -m ptzlab train --data all_noise --preset classroom --minutes M --out PATH [--no-curriculum]``.
    Lesson 3.

    Every argument and both output paths (``--out``, ``--checkpoint``) are checked before any data is
    built or any step trained; a bad one is an :class:`~ptzlab.base.inputs.InputError` naming it.
    """
    args = _parse(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    preset = get_preset(args.preset)  # the one place a preset name is looked up
    crop = preset.crop_size if args.crop_size is None else args.crop_size
    if args.minutes is None and args.steps is None:
        args.minutes = budget(10.0, 0.05)
    n_images = budget(10000, 64) if args.num_images is None else args.num_images
    cfg = _cli_config(args, preset, crop)
    out = check_output_file(
        args.out if args.out is not None else f"ptz_{args.data}_{preset.name}.pt",
        "--out",
        args.make_dirs,
    )
    ckpt = check_output_file(
        args.checkpoint if args.checkpoint is not None else out.with_name(out.name + ".state"),
        "--checkpoint",
        args.make_dirs,
    )
    if out.resolve() == ckpt.resolve():
        raise InputError(
            f"--checkpoint {str(ckpt)!r} is the --out file; give the training state another name"
        )
    images = read_images_file(args.images, crop) if args.images else None  # before any lock or data
    if not args.images and args.data not in datasets.NAMES:
        raise InputError(
            f"--data must be one of {', '.join(datasets.NAMES)} (or pass --images), got {args.data!r}"
        )
    device = torch.device("cpu") if args.cpu else default_device()
    is_main = not args.ddp or int(os.environ.get("RANK", "0")) == 0
    if is_main:  # one writer per file (a second run refuses); temporary files that killed runs left beside them
        claim_training_outputs(out, ckpt)
        remove_stale_tmp(out)
        remove_stale_tmp(ckpt)
    if args.fresh and ckpt.exists() and is_main:
        ckpt.unlink()
    if images is not None:
        val = None
        n_images = len(images)
    else:
        images = datasets.load(
            args.data, n_images, 2 * crop, seed=args.seed, progress=not args.no_progress
        )
        val = datasets.load(
            args.data, max(8, n_images // 16), 2 * crop, seed=args.seed + 10_000, progress=False
        )
    result = train_ptz(
        images,
        val,
        cfg,
        checkpoint=ckpt,
        checkpoint_every_seconds=60.0 * args.checkpoint_minutes,
        device=device,
        progress=not args.no_progress,
        ddp=args.ddp,
    )
    if is_main:
        save_encoder(
            result.model,
            out,
            **encoder_meta(
                result,
                preset=preset.name,
                num_images=n_images,
                world_size=int(os.environ.get("WORLD_SIZE", "1")),
            ),
        )
        print(
            f"{out}: {result.steps} steps in {result.seconds:.0f} s "
            f"({result.samples_per_second:.0f} samples/s), stage {result.stage}, "
            f"final loss {result.history['loss'][-1] if result.history['loss'] else float('nan'):.4f}"
        )
        ckpt.unlink(missing_ok=True)  # finished: the next run with this --out starts afresh
    if args.ddp:
        import torch.distributed as tdist

        if tdist.is_initialized():
            tdist.barrier()  # rank 0 may still be saving: tear down together (gloo aborts otherwise)
            tdist.destroy_process_group()
    return 0
