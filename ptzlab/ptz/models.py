"""The PTZ encoder: a ResNet-18-topology network with a CoordConv stem that regresses (pan, tilt, zoom).

Written here so that torchvision is not a dependency. Shapes at the classroom preset (C = 64, width w):

====================  =====================  ==========================================
stage                 output (N, ch, H, W)   what it is
====================  =====================  ==========================================
input                 (N, 6, 64, 64)         current view (ch 0-2) + goal view (ch 3-5)
CoordConv stem 7x7/2  (N, w, 32, 32)         + 2 coordinate channels (row, col in [-1, 1])
max-pool 3x3/2        (N, w, 16, 16)
layer1 (2 blocks)     (N, w, 16, 16)
layer2 (2 blocks)     (N, 2w, 8, 8)
layer3 (2 blocks)     (N, 4w, 4, 4)
layer4 (2 blocks)     (N, 8w, 2, 2)
global average pool   (N, 8w)                ``ResNetTrunk`` returns this
Linear + sigmoid      (N, 3)                 (p, t, z) in [0, 1]
====================  =====================  ==========================================

``stem_pool=False`` drops the max-pool (the usual ResNet change for small inputs): at C = 64 every later
map is then twice as large (layer1 32 x 32 ... layer4 4 x 4), the sizes the paper's ResNet-18 has at its
C = 128, for 1.6-1.9x the time per training step here (the all-noise row of Table 1 ships so).

Checkpoints are plain dicts (``format='ptzlab'``, ``kind='ptz_encoder'``, ``config``, ``state_dict``) that
load with ``torch.load(..., weights_only=True)``; every mismatch is a :class:`~ptzlab.base.checkpoints.CheckpointError`
naming the file. Files written with architecture options the package no longer has (GroupNorm, input
standardisation, a flattening head, a plain stem) record them in their config (``norm``, ``input_norm``,
``head``, ``coordconv``); those at the one value still built load, any other is refused by name
(:data:`RETIRED_ARCH_OPTIONS`).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from ptzlab.base.checkpoints import (
    FORMAT,
    CheckpointError,
    check_state_shapes,
    config_choice,
    config_int,
    load_checkpoint,
    save_atomic,
)

ENCODER_KIND = "ptz_encoder"

# config keys that define the architecture: a checkpoint whose weights do not fit them is rejected
ARCH_KEYS = ("width", "crop_size", "stem_pool")

# architecture options tried and not adopted (docs/results.md, "The training recipe"), at the one value
# every encoder has: files written while they existed record them, and load only at that value
RETIRED_ARCH_OPTIONS = {"norm": "batch", "input_norm": "none", "coordconv": True, "head": "pool"}

# The ranges a checkpoint's architecture fields must lie in before anything is built: the shipped encoders
# have width 16 at crop size 64, the paper's ResNet-18 width 64 at 128; a width of 512 is already a
# 700-million-parameter network. (A crafted file with width=3000 would otherwise allocate ~23 GB.)
WIDTH_RANGE = (1, 512)
CROP_SIZE_RANGE = (8, 1024)


def _check_positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return value


class CoordConv2d(nn.Module):
    """A convolution that sees two extra input channels: the row and column coordinate of each pixel.
    Lesson 2 §2.

    The coordinates run linearly from -1 (top / left) to 1 (bottom / right). Input (N, C_in, H, W) float;
    output (N, C_out, H', W') as for ``nn.Conv2d(C_in + 2, C_out, ...)``.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        stride: int = 1,
        padding: int = 0,
        bias: bool = False,
    ):
        super().__init__()
        self.conv = nn.Conv2d(
            in_channels + 2, out_channels, kernel_size, stride, padding, bias=bias
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, _, h, w = x.shape
        rows = (
            torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
            .view(1, 1, h, 1)
            .expand(n, 1, h, w)
        )
        cols = (
            torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
            .view(1, 1, 1, w)
            .expand(n, 1, h, w)
        )
        return self.conv(torch.cat([x, rows, cols], dim=1))


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convolutions with a residual connection (1x1 projection when needed).

    Lesson 2 §2.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNetTrunk(nn.Module):
    """ResNet-18 topology (BasicBlock x [2, 2, 2, 2], channels w, 2w, 4w, 8w; BatchNorm) with a CoordConv
    stem and a global average pool. Lesson 2 §2.

    Parameters
    ----------
    in_channels : int
        Input channels (6 for the PTZ encoder: current + goal view).
    width : int
        Base width w (64 = the paper's ResNet-18; 16-32 for the classroom preset).
    stem_pool : bool
        Keep ResNet-18's 3x3 stride-2 max-pool after the stem (True, the paper's); False halves the
        downsampling (maps 2x larger, about 4x the trunk's arithmetic).

    Input (N, in_channels, H, W) float; output (N, 8 * width) float features (``out_features``).
    """

    def __init__(self, in_channels: int, width: int, stem_pool: bool = True):
        super().__init__()
        _check_positive_int("in_channels", in_channels)
        _check_positive_int("width", width)
        self.in_channels, self.width, self.stem_pool = in_channels, width, bool(stem_pool)
        # the 7x7 stride-2 stem sees two coordinate channels, as the paper's does; without the pool it keeps
        # an Identity in its place, so the parameter names do not move
        self.stem = nn.Sequential(
            CoordConv2d(in_channels, width, 7, 2, 3, bias=False),
            nn.BatchNorm2d(width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1) if stem_pool else nn.Identity(),
        )
        layers, channels = [], width
        for i, mult in enumerate((1, 2, 4, 8)):
            out = width * mult
            stride = 1 if i == 0 else 2
            layers.append(nn.Sequential(BasicBlock(channels, out, stride), BasicBlock(out, out, 1)))
            channels = out
        self.layers = nn.Sequential(*layers)
        self.out_features = channels
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        # zero-init the last norm of each residual branch: every block starts as the identity
        for m in self.modules():
            if isinstance(m, BasicBlock):
                nn.init.zeros_(m.bn2.weight)

    def feature_map(self, x: torch.Tensor) -> torch.Tensor:
        """Layer4's map before the pool: (N, in_channels, H, W) -> (N, 8 * width, H', W') float."""
        if x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected input (N, {self.in_channels}, H, W), got {tuple(x.shape)}")
        return self.layers(self.stem(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.feature_map(x).mean(dim=(2, 3))


class PTZEncoder(nn.Module):
    """Predicts where a goal view lies in the current view: (N, 6, C, C) in [-1, 1] -> (N, 3) (p, t, z) in [0, 1].
    Lesson 2 §2.

    ``p``/``t`` = goal-centre x/y relative to the current view's left/top edge divided by C, ``z`` = goal
    side / C; (0, 0, 0) means "no overlap".

    Parameters
    ----------
    width : int
        ResNet base width (the trunk returns 8 * width features).
    crop_size : int
        C, the side of the views it is trained on (recorded; other sizes still run but are out of domain).
    stem_pool : bool
        The max-pool after the stem (True, the paper's ResNet-18; see the module docstring).

    The head is the paper's: the trunk's global average pool, a Linear to 3, a sigmoid.
    """

    def __init__(self, width: int = 16, crop_size: int = 64, stem_pool: bool = True):
        super().__init__()
        _check_positive_int("crop_size", crop_size)
        self.crop_size = crop_size
        self.trunk = ResNetTrunk(6, width, stem_pool=stem_pool)
        self.head = nn.Linear(self.trunk.out_features, 3)
        self.config = {"width": width, "crop_size": crop_size, "stem_pool": bool(stem_pool)}

    @property
    def width(self) -> int:
        return self.trunk.width

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4 or x.shape[1] != 6:
            raise ValueError(f"PTZEncoder expects (N, 6, C, C) input, got shape {tuple(x.shape)}")
        return torch.sigmoid(self.head(self.trunk(x)))

    @torch.no_grad()
    def predict(self, x: torch.Tensor, batch_size: int = 256) -> torch.Tensor:
        """(p, t, z) for many pairs in eval mode, batched; x (N, 6, C, C) in [-1, 1] on any device.

        Returns float32 (N, 3) on x's device. Restores the training mode it found.
        """
        was_training = self.training
        self.eval()
        device = next(self.parameters()).device
        try:
            outs = [
                self(x[i : i + batch_size].to(device)).to(x.device)
                for i in range(0, len(x), batch_size)
            ]
        finally:
            self.train(was_training)
        return torch.cat(outs) if outs else torch.zeros(0, 3, device=x.device)


def encoder_from_config(config: dict) -> PTZEncoder:
    """Build an untrained :class:`PTZEncoder` from a (checkpoint) config dict. Lesson 2 §4."""
    return PTZEncoder(
        width=int(config["width"]),
        crop_size=int(config["crop_size"]),
        stem_pool=bool(config.get("stem_pool", True)),
    )  # files written before it: pooled


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DistributedDataParallel / torch.compile wrapper (or the model itself).

    Lesson 2 §3.
    """
    while True:
        if hasattr(model, "module") and isinstance(model.module, nn.Module):
            model = model.module
        elif hasattr(model, "_orig_mod"):
            model = model._orig_mod
        else:
            return model


def save_encoder(model: nn.Module, path, half: bool = False, **meta) -> Path:
    """Write a PTZ encoder checkpoint atomically. Lesson 2.

    Parameters
    ----------
    model : PTZEncoder (possibly wrapped in DDP)
    path : str or Path
    half : bool
        Store floating-point tensors as float16 (halves the file; loaded back as float32).
    **meta
        Extra config entries recorded with the architecture (training data, curriculum, steps, seed, ...);
        values must be plain Python (str, int, float, bool, list, dict, None).

    Returns
    -------
    Path of the written file. The dict is ``{'format': 'ptzlab', 'kind': 'ptz_encoder', 'config': {...},
    'state_dict': {...}}``.
    """
    model = unwrap(model)
    if not isinstance(model, PTZEncoder):
        raise ValueError(f"save_encoder needs a PTZEncoder, got {type(model).__name__}")
    clash = set(meta) & set(ARCH_KEYS)
    if clash:
        raise ValueError(
            f"meta keys {sorted(clash)} are architecture keys taken from the model itself"
        )
    state = {}
    for key, tensor in model.state_dict().items():
        t = tensor.detach().cpu()
        state[key] = t.half() if half and t.is_floating_point() else t.clone()
    config = dict(model.config)
    config.update(meta)
    config["dtype"] = "float16" if half else "float32"
    return save_atomic(
        {"format": FORMAT, "kind": ENCODER_KIND, "config": config, "state_dict": state}, path
    )


def validate_encoder_config(config, path="<config>", where: str = "config") -> dict:
    """Check a checkpoint's encoder config field by field; return the architecture keys.
    Lesson 2 §4.

    Parameters
    ----------
    config : dict
        A ``ptz_encoder`` checkpoint's ``config``.
    path : str or Path
        The file, named in errors.
    where : str
        How errors name the dict.

    Returns
    -------
    dict with every key of ``ARCH_KEYS``: ``width`` int in ``WIDTH_RANGE``, ``crop_size`` int in
    ``CROP_SIZE_RANGE``, ``stem_pool`` a bool (True in files written before it existed).

    Raises
    ------
    CheckpointError
        naming the file, the field, its value and the allowed range; or a field of
        :data:`RETIRED_ARCH_OPTIONS` at another value than the one still built (an option the package no
        longer has, e.g. ``head='flatten'``).
    """
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: {where} is a {type(config).__name__}, not a dict")
    for key, kept in RETIRED_ARCH_OPTIONS.items():
        if key in config and (config[key] != kept or type(config[key]) is not type(kept)):
            raise CheckpointError(
                f"{path}: {where} field {key}={config[key]!r} is an architecture option this version no longer "
                f"has (every encoder now has {key}={kept!r}); the file needs the version that wrote it"
            )
    return {
        "width": config_int(path, config, "width", *WIDTH_RANGE, where=where),
        "crop_size": config_int(path, config, "crop_size", *CROP_SIZE_RANGE, where=where),
        "stem_pool": config_choice(path, config, "stem_pool", (True, False), True, where=where),
    }


def load_encoder(path, crop_size: int | None = None, device=None) -> PTZEncoder:
    """Load a PTZ encoder saved by :func:`save_encoder`, in eval mode, float32, with ``.crop_size`` and ``.config``.
    Lesson 2 §4.

    Nothing is allocated for the network before the file is known to fit it: the config's fields are
    checked against known ranges (:func:`validate_encoder_config`), then the encoder it describes is
    built on the ``meta`` device (shapes without memory) and its state dict's names and shapes are
    compared with the file's tensors. Building on ``meta`` rather than computing the shapes by hand
    keeps the check exact for every architecture option (the stem pool) with no second copy of the
    architecture's arithmetic to drift from it.

    Parameters
    ----------
    path : str or Path
    crop_size : int, optional
        When given, the checkpoint must have been trained at this crop size.
    device : torch.device or str, optional
        Where to put the module (default CPU).

    Raises
    ------
    CheckpointError
        naming the file: missing, truncated, corrupt or foreign file, another kind of checkpoint, a
        config field missing or outside its range (or an architecture option no longer built), weights that do not fit the recorded architecture, or
        another crop size.
    """
    path = Path(path)
    ckpt = load_checkpoint(path, kind=ENCODER_KIND)
    config = ckpt.get("config")
    state = ckpt.get("state_dict")
    if not isinstance(config, dict) or not isinstance(state, dict):
        raise CheckpointError(
            f"{path} has no 'config'/'state_dict' dicts; not a PTZ encoder checkpoint"
        )
    arch = validate_encoder_config(config, path)
    if crop_size is not None and arch["crop_size"] != int(crop_size):
        raise CheckpointError(
            f"{path} was trained at crop size {arch['crop_size']}, but crop size {crop_size} was asked for"
        )
    with torch.device("meta"):
        skeleton = encoder_from_config(arch)
    check_state_shapes(
        path,
        state,
        skeleton.state_dict(),
        f"PTZEncoder(width={arch['width']}, crop_size={arch['crop_size']}, stem_pool={arch['stem_pool']})",
    )
    model = encoder_from_config(arch)
    expected = model.state_dict()
    model.load_state_dict({k: v.to(expected[k].dtype) for k, v in state.items()})
    model.config = dict(config)
    model.eval()
    if device is not None:
        model.to(device)
    return model
