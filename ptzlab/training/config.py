"""The settings of one PTZ encoder training run (:class:`TrainConfig`), its recipe, and what a saved run
must share.

:class:`TrainConfig` is recorded in every training state and encoder file. :data:`RECIPE` is the training
recipe Table 1's rows share (its entries are :class:`TrainConfig`'s defaults; :func:`recipe_with` applies
overrides, e.g. a row's own entries or the CLI's ``--set``). :data:`RESUME_KEYS` are the settings a
training state must share with the run that resumes it, and :data:`RETIRED_SETTINGS` the settings that
are not options (:func:`retired_setting` names a file that records one at another value). The training
itself is ``ptzlab.training.train``; the Table 1 driver is ``ptzlab.paper.table1``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ptzlab.base.runtime import PRECISIONS
from ptzlab.ptz.crops import DEFAULT_IN_VIEW_PROB, DEFAULT_MIN_ZOOM, check_min_zoom
from ptzlab.ptz.models import CROP_SIZE_RANGE, WIDTH_RANGE
from ptzlab.ptz.presets import CLASSROOM


@dataclass
class TrainConfig:
    """Everything that defines a PTZ training run (recorded in every checkpoint).

    The defaults are the training recipe (:data:`RECIPE`, Table 1's) at the classroom preset's sizes
    (:data:`ptzlab.ptz.presets.CLASSROOM`: crop 64, width 16, batch 64). Lesson 3.

    Attributes
    ----------
    data : str
        Name of the training set (``ptzlab.data.sets.load`` name) - recorded; the images are passed in.
    crop_size : int
        C; the source images must be at least 2C x 2C.
    width : int
        ResNet base width.
    batch_size : int
        Pairs per optimizer step (over all processes when data-parallel).
    lr, stage2_lr : float
        Adam learning rate of stage 1 and of stage 2 (a run without the curriculum is all stage 2).
    curriculum : bool
        Overlap-only stage 1 then stage 2 at overlap 2/3; False = stage 2 (overlap 2/3) from the start.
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
        Smallest zoom of in-view training pairs (:func:`ptzlab.ptz.crops.sample_pairs`); 0.5 is the protocol,
        lower trains for goals further ahead (the ``all_noise_wide_zoom`` row).
    augment : bool
        Photometric augmentation of each pair (:func:`ptzlab.ptz.augment.augment_pairs`; the recipe's).
    stem_pool : bool
        The max-pool after the encoder's stem (:class:`ptzlab.ptz.models.PTZEncoder`; the all-noise rows drop it).
    precision : {'fp32', 'bf16', 'auto'}
        Forward-pass arithmetic: bf16 autocast (weights, Adam and the loss stay fp32) trains 1.4x (width 16)
        to 1.8x (width 64) faster on CPUs with AVX512-BF16 / AMX; 'auto' picks bf16 where the device has it
        natively (:func:`ptzlab.base.runtime.has_fast_bf16`), else fp32. A speed setting, like threads: the run
        records the precision it resolved to, and a resumed run may continue in another.
    seed : int
    """

    data: str = "all_noise"
    crop_size: int = CLASSROOM.crop_size
    width: int = CLASSROOM.width
    batch_size: int = CLASSROOM.batch_size
    lr: float = 1e-3
    stage2_lr: float = 1e-4
    curriculum: bool = True
    nonoverlap: bool = True
    max_steps: int | None = None
    max_seconds: float | None = None
    stage1_fraction: float = 0.6
    plateau_patience: int = 0
    eval_every: int = 100
    val_pairs: int = 512
    min_zoom: float = DEFAULT_MIN_ZOOM
    augment: bool = True
    stem_pool: bool = True
    precision: str = "auto"
    seed: int = 0

    def validate(self) -> TrainConfig:
        """Raise ValueError naming the first bad field; return self."""
        for name in ("crop_size", "width", "batch_size", "eval_every", "val_pairs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        for name, (low, high) in (
            ("crop_size", CROP_SIZE_RANGE),
            ("width", WIDTH_RANGE),
            ("batch_size", (1, MAX_BATCH)),
        ):
            if (
                not low <= getattr(self, name) <= high
            ):  # beyond these, memory runs out before a step is taken
                raise ValueError(
                    f"{name} must be an integer in [{low}, {high}], got {getattr(self, name)!r}"
                )
        if self.max_steps is None and self.max_seconds is None:
            raise ValueError("set a budget: max_steps and/or max_seconds")
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool)
            or not isinstance(self.max_steps, int)
            or self.max_steps < 1
        ):
            raise ValueError(f"max_steps must be a positive int or None, got {self.max_steps!r}")
        if self.max_seconds is not None and not (self.max_seconds > 0):
            raise ValueError(f"max_seconds must be > 0 or None, got {self.max_seconds!r}")
        for name in ("lr", "stage2_lr"):
            if not (0 < getattr(self, name) <= MAX_LR):  # NaN fails too
                raise ValueError(f"{name} must be in (0, {MAX_LR:g}], got {getattr(self, name)!r}")
        if not 0.0 < self.stage1_fraction < 1.0:
            raise ValueError(f"stage1_fraction must be in (0, 1), got {self.stage1_fraction!r}")
        check_min_zoom(self.min_zoom, self.crop_size)
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.plateau_patience < 0:
            raise ValueError(f"plateau_patience must be >= 0, got {self.plateau_patience!r}")
        return self

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


#: The training recipe shared by every Table 1 row (chosen by short experiments; docs/results.md, "The
#: training recipe"): these :class:`TrainConfig` fields at their defaults (width and batch are the classroom
#: preset's). A row may set entries of its own (``ptzlab.paper.table1.RowSpec.recipe``); a shipped checkpoint
#: is reused only when its config agrees with its row's recipe.
RECIPE_KEYS = ("width", "batch_size", "lr", "stage2_lr", "stage1_fraction", "augment", "precision")
RECIPE = {key: TrainConfig.__dataclass_fields__[key].default for key in RECIPE_KEYS}

#: The TrainConfig fields Table 1 sets per row (or per run), not recipe entries: no override sets them.
PER_ROW_SETTINGS = (
    "crop_size",
    "curriculum",
    "data",
    "eval_every",
    "max_seconds",
    "max_steps",
    "min_zoom",
    "nonoverlap",
    "seed",
    "val_pairs",
)


def recipe_with(overrides: dict | None = None) -> dict:
    """:data:`RECIPE` with ``overrides`` applied, a new dict (``TrainConfig`` field -> value; strings such
    as the CLI's ``--set width=32`` are converted to the field's type: int, float, bool from
    ``1/0/true/false``). Raises ValueError naming an unknown or ill-typed field, or one of
    :data:`PER_ROW_SETTINGS`. Lesson 3."""
    known = {f.name: f for f in fields(TrainConfig)}
    recipe = dict(RECIPE)
    for key, value in (overrides or {}).items():
        if key not in known or key in PER_ROW_SETTINGS:
            raise ValueError(
                f"cannot override {key!r}: the recipe's fields are TrainConfig's, less those Table 1 "
                f"sets per row ({sorted(PER_ROW_SETTINGS)})"
            )
        kind = type(known[key].default)
        if isinstance(value, str) and kind is not str:
            try:
                if kind is bool:
                    if value.lower() not in ("1", "0", "true", "false"):
                        raise ValueError(value)
                    value = value.lower() in ("1", "true")
                else:
                    value = kind(value)
            except ValueError:
                raise ValueError(f"recipe entry {key}={value!r} is not a {kind.__name__}") from None
        recipe[key] = value
    return recipe


#: The largest batch and learning rate a run accepts (beyond them a run only runs out of memory or diverges)
#: and the most training images one run builds.
MAX_BATCH = 65536
MAX_LR = 10.0
MAX_IMAGES = 10_000_000

#: The settings a training state must share with the run that resumes it.
RESUME_KEYS = (
    "data",
    "crop_size",
    "width",
    "batch_size",
    "curriculum",
    "nonoverlap",
    "stem_pool",
    "seed",
    "augment",
    "min_zoom",
)

#: The value a training state's config stands for when it has no entry for the setting.
DEFAULTS_OF_MISSING_KEYS = {"min_zoom": DEFAULT_MIN_ZOOM, "stem_pool": True}

#: Settings that are not options, each at the one value every run trains with: a constant learning rate
#: within a stage, the crops' in-view probability, no weight averaging (EMA), batch norm, no input
#: normalisation, CoordConv in the stem, a pooled head. A training state or an encoder file whose config
#: records another value was not trained by this recipe and is refused by name (docs/results.md,
#: "The training recipe").
RETIRED_SETTINGS = {
    "lr_schedule": "constant",
    "in_view_prob": DEFAULT_IN_VIEW_PROB,
    "ema_decay": 0.0,
    "norm": "batch",
    "input_norm": "none",
    "coordconv": True,
    "head": "pool",
}


def retired_setting(config: dict) -> str | None:
    """The first ``key=value`` of ``config`` that records a :data:`RETIRED_SETTINGS` entry at another value (None if none).
    Lesson 3."""
    for key, kept in RETIRED_SETTINGS.items():
        if key in config and config[key] != kept:
            return f"{key}={config[key]!r}"
    return None
