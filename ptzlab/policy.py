"""Navigation policies of the paper (§III-B): PTZ-enabled, end-to-end, random; their training and checkpoints.

Every policy maps (current view, goal view, previous action) to logits over the four actions
(0 stop, 1 forward, 2 turn_left, 3 turn_right) through an LSTM, and shares one interface:

* ``policy.reset(batch)`` forgets the LSTM state (call it at the start of every batch of episodes);
* ``policy.act(obs, goal, prev_action) -> actions`` takes one step for a batch of episodes, carrying the
  LSTM state from the previous call (unless ``policy.stateless``); it returns the argmax action
  (``policy.action_selection == 'argmax'``) or a draw from the softmax seeded by ``policy.sampling_seed``
  at every ``reset`` (``'sample'``). The selection is part of the checkpoint's config (``ptzlab.fig4``
  chooses it per policy on validation episodes), so a loaded policy acts as it was evaluated;
* ``policy(current, goal, prev_action, state=None) -> (logits, state)`` runs whole sequences (training).

Pipelines
---------
``PTZPolicy(encoder)``
    a *frozen* PTZ encoder turns (current, goal) into (p, t, z); with the previous action as a one-hot
    vector this 7-vector feeds an LSTM(512) → ReLU → Linear(4). The encoder's weights never get
    gradients and it stays in eval mode (batch-norm statistics frozen) even when the policy is
    ``.train()``-ed.
``EndToEndPolicy(width)``
    the same ResNet-18 topology (``ptzlab.models.ResNetTrunk(6, width)``), trained from pixels jointly
    with an LSTM of state size 128.
``RandomPolicy``
    uniformly random actions (a floor for the evaluation).

Training (``train_policy``) samples sub-trajectories of length ``l ~ U{1..L}`` from the exploration
data (``ptzlab.world.explore.load_exploration``): frames ``s .. s+l-1`` are the current views, frame
``s+l`` (the sub-trajectory's last frame) is the goal of every step, and the targets are the actions
``a_s .. a_{s+l-1}`` that exploration actually took. The loss is cross-entropy (class-balanced by
default); the previous action of a sub-trajectory's first step is "none" (an all-zero one-hot), as at the
start of a navigation episode. A policy trained with L = 1 never saw memory or a previous action, so it
runs ``stateless`` (each step from a zero state, previous action "none": the paper's feed-forward case).
Training stops at a validation plateau (``PolicyTrainConfig.patience`` evaluations without a relative
improvement of ``min_delta``), at ``max_seconds`` of training, or after ``epochs``, whichever comes first,
and keeps the weights of the best validation loss (``EarlyStopping``).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ptzlab.checkpoints import (CheckpointError, check_state_shapes, config_choice, config_int, load_checkpoint,
                                save_atomic)
from ptzlab.models import CROP_SIZE_RANGE, WIDTH_RANGE, ResNetTrunk, load_encoder
from ptzlab.progress import progress_bar
from ptzlab.runtime import default_device, repo_root

ACTIONS = ("stop", "forward", "turn_left", "turn_right")
NUM_ACTIONS = len(ACTIONS)
NO_ACTION = -1  # "previous action" at the start of an episode / sub-trajectory
POLICY_KIND = "policy"
TRAIN_STATE_KIND = "policy_train_state"
POLICY_TYPES = ("ptz", "end_to_end")
ACTION_SELECTIONS = ("argmax", "sample")  # greedy, or one seeded draw from the softmax per step
# the range a checkpoint's LSTM size must lie in before anything is built (the paper: 512 and 128)
HIDDEN_SIZE_RANGE = (1, 4096)


# ----------------------------------------------------------------------------------------- inputs
def action_one_hot(actions: torch.Tensor) -> torch.Tensor:
    """One-hot code of previous actions.

    Parameters
    ----------
    actions : int64 tensor (...), values in {-1, 0, 1, 2, 3}; -1 means "no previous action".

    Returns
    -------
    float32 tensor (..., 4): the one-hot row, all zeros for -1.
    """
    actions = torch.as_tensor(actions)
    if actions.dtype.is_floating_point:
        raise ValueError(f"actions must be integers, got dtype {actions.dtype}")
    if actions.numel() and (int(actions.min()) < NO_ACTION or int(actions.max()) >= NUM_ACTIONS):
        raise ValueError(
            f"actions must lie in [{NO_ACTION}, {NUM_ACTIONS - 1}] (-1 = none), got "
            f"[{int(actions.min())}, {int(actions.max())}]"
        )
    return F.one_hot((actions + 1).long(), NUM_ACTIONS + 1)[..., 1:].float()


def views_to_input(views, crop_size: int, device=None) -> torch.Tensor:
    """uint8 RGB views (N, C, C, 3) → float32 (N, 3, C, C) in [-1, 1], i.e. ``(x/255 - 0.5)/0.5``.

    The same normalisation as ``ptzlab.crops.normalize_views``, done on ``device`` (torch) so that
    training batches are converted where the network runs.

    Raises
    ------
    ValueError
        for a non-uint8 array, a shape other than (N, C, C, 3) or a side other than ``crop_size``.
    """
    t = torch.as_tensor(np.ascontiguousarray(views) if isinstance(views, np.ndarray) else views)
    if t.dtype != torch.uint8:
        raise ValueError(f"views must be uint8 RGB, got dtype {t.dtype}")
    if t.ndim != 4 or t.shape[-1] != 3 or t.shape[1] != t.shape[2]:
        raise ValueError(f"views must have shape (N, S, S, 3), got {tuple(t.shape)}")
    if t.shape[1] != crop_size:
        raise ValueError(
            f"views are {t.shape[1]}x{t.shape[2]} but the policy expects {crop_size}x{crop_size} "
            "(render the env at the encoder's crop size)"
        )
    if device is not None:
        t = t.to(device, non_blocking=True)
    return t.permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)


def frames_tensor(frames) -> torch.Tensor:
    """A uint8 array (e.g. a read-only memory map from ``load_exploration``) as a torch tensor (copied
    only when NumPy marks it read-only)."""
    if isinstance(frames, torch.Tensor):
        return frames
    arr = np.asarray(frames)
    if not arr.flags.writeable:
        arr = np.array(arr)
    return torch.from_numpy(arr)


def sample_actions(logits: torch.Tensor, generator: torch.Generator) -> np.ndarray:
    """One draw per row from the softmax of ``logits`` float (B, 4): int64 (B,) actions (CPU ``generator``)."""
    probs = torch.softmax(logits.float().cpu(), -1)
    return torch.multinomial(probs, 1, generator=generator)[:, 0].numpy().astype(np.int64)


# ---------------------------------------------------------------------------------------- policies
class NavigationPolicy(nn.Module):
    """Base class: features of (current, goal) + previous-action one-hot → LSTM → ReLU → 4 logits.

    Subclasses define ``feature_size`` and ``encode(current, goal) -> (N, feature_size)``.
    """

    policy_type = "base"

    def __init__(self, feature_size: int, hidden_size: int, crop_size: int, stateless: bool = False):
        super().__init__()
        self.stateless = bool(stateless)
        if hidden_size < 1:
            raise ValueError(f"hidden_size must be >= 1, got {hidden_size}")
        if crop_size < 8:
            raise ValueError(f"crop_size must be >= 8, got {crop_size}")
        self.crop_size = int(crop_size)
        self.hidden_size = int(hidden_size)
        self.feature_size = int(feature_size)
        self.lstm = nn.LSTM(feature_size + NUM_ACTIONS, hidden_size, batch_first=True)
        self.head = nn.Linear(hidden_size, NUM_ACTIONS)
        self.action_selection = "argmax"
        self.sampling_seed = 0
        self._state = None
        self._batch = None

    # -- action selection -------------------------------------------------------------------------
    def set_action_selection(self, mode: str, seed: int = 0) -> "NavigationPolicy":
        """How ``act`` picks an action from the logits.

        Parameters
        ----------
        mode : {'argmax', 'sample'}
            the greedy action, or one draw from the softmax per step.
        seed : int
            the torch generator's seed for 'sample', set again at every ``reset`` (same episodes, same draws).

        Returns
        -------
        the policy itself.
        """
        if mode not in ACTION_SELECTIONS:
            raise ValueError(f"action selection must be one of {ACTION_SELECTIONS}, got {mode!r}")
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"sampling seed must be an integer >= 0, got {seed!r}")
        self.action_selection, self.sampling_seed = mode, int(seed)
        return self

    @property
    def sampling(self) -> bool:
        """True when ``act`` draws from the softmax (``action_selection == 'sample'``); settable."""
        return self.action_selection == "sample"

    @sampling.setter
    def sampling(self, value: bool) -> None:
        self.action_selection = "sample" if value else "argmax"

    # -- pieces ---------------------------------------------------------------------------------
    def encode(self, current: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:  # pragma: no cover
        """(N, 3, C, C), (N, 3, C, C) in [-1, 1] → (N, feature_size) float32."""
        raise NotImplementedError

    def core(self, features: torch.Tensor, prev_action: torch.Tensor, state=None):
        """LSTM over precomputed features.

        Parameters
        ----------
        features : float32 (B, T, feature_size)
        prev_action : int64 (B, T) in {-1..3}
        state : LSTM state ``(h, c)``, each (1, B, hidden), or None for a fresh start.

        Returns
        -------
        logits : float32 (B, T, 4); state : the LSTM state after the last step.
        """
        if features.ndim != 3 or features.shape[-1] != self.feature_size:
            raise ValueError(
                f"features must be (B, T, {self.feature_size}), got {tuple(features.shape)}"
            )
        if tuple(prev_action.shape) != tuple(features.shape[:2]):
            raise ValueError(
                f"prev_action must be (B, T) = {tuple(features.shape[:2])}, got {tuple(prev_action.shape)}"
            )
        x = torch.cat([features, action_one_hot(prev_action).to(features.device)], dim=-1)
        out, state = self.lstm(x, state)
        return self.head(F.relu(out)), state

    def forward(self, current, goal, prev_action, state=None):
        """Whole sequences from pixels.

        Parameters
        ----------
        current : float32 (B, T, 3, C, C) in [-1, 1]
        goal : float32 (B, T, 3, C, C) or (B, 3, C, C) (one goal per sequence) in [-1, 1]
        prev_action : int64 (B, T) in {-1..3}

        Returns
        -------
        logits (B, T, 4), LSTM state.
        """
        if current.ndim != 5:
            raise ValueError(f"current must be (B, T, 3, C, C), got {tuple(current.shape)}")
        b, t = current.shape[:2]
        if goal.ndim == 4:
            goal = goal[:, None].expand(b, t, *goal.shape[1:])
        if goal.shape != current.shape:
            raise ValueError(f"goal {tuple(goal.shape)} does not match current {tuple(current.shape)}")
        feats = self.encode(current.reshape(b * t, *current.shape[2:]), goal.reshape(b * t, *goal.shape[2:]))
        return self.core(feats.reshape(b, t, -1), prev_action, state)

    # -- stepping interface ------------------------------------------------------------------------
    def reset(self, batch: int) -> None:
        """Forget the LSTM state; the next ``act`` starts ``batch`` fresh episodes."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self._state = None
        self._batch = int(batch)
        self._generator = torch.Generator().manual_seed(int(self.sampling_seed))

    @torch.no_grad()
    def step_logits(self, obs, goal, prev_action) -> torch.Tensor:
        """One step for a batch of episodes: logits (B, 4), carrying the LSTM state across calls.

        obs, goal : uint8 (B, C, C, 3) views; prev_action : int (B,) in {-1..3} (-1 at episode start).
        """
        if self._batch is None:
            raise RuntimeError("call policy.reset(batch) before the first act()")
        device = next(self.parameters()).device
        cur = views_to_input(obs, self.crop_size, device)
        gol = views_to_input(goal, self.crop_size, device)
        if cur.shape[0] != self._batch or gol.shape[0] != self._batch:
            raise ValueError(
                f"obs/goal batches {cur.shape[0]}/{gol.shape[0]} differ from reset(batch={self._batch})"
            )
        prev = torch.as_tensor(np.asarray(prev_action), dtype=torch.int64, device=device).reshape(-1)
        if prev.shape[0] != self._batch:
            raise ValueError(f"prev_action has {prev.shape[0]} entries, expected {self._batch}")
        was_training = self.training
        self.eval()
        try:
            feats = self.encode(cur, gol)[:, None]
            if self.stateless:  # feed-forward use (trained with L = 1): no memory, no previous action
                logits, _ = self.core(feats, torch.full_like(prev[:, None], NO_ACTION))
            else:
                logits, self._state = self.core(feats, prev[:, None], self._state)
        finally:
            self.train(was_training)
        return logits[:, 0]

    def act(self, obs, goal, prev_action) -> np.ndarray:
        """Actions int64 (B,) for a batch of episodes (see ``step_logits``): the argmax of the logits, or,
        when ``self.action_selection`` is 'sample', a draw from their softmax (seeded by
        ``self.sampling_seed`` at every ``reset``)."""
        logits = self.step_logits(obs, goal, prev_action)
        if self.action_selection == "argmax":
            return logits.argmax(-1).cpu().numpy().astype(np.int64)
        return sample_actions(logits, self._generator)

    def config(self) -> dict:
        """JSON-able description stored in checkpoints."""
        return {"type": self.policy_type, "crop_size": self.crop_size, "hidden_size": self.hidden_size,
                "stateless": self.stateless, "action_selection": self.action_selection,
                "sampling_seed": self.sampling_seed}


class PTZPolicy(NavigationPolicy):
    """Frozen PTZ encoder → (p, t, z) + previous action → LSTM(``hidden_size``=512) → 4 logits.

    Parameters
    ----------
    encoder : a PTZ encoder (``ptzlab.load_encoder``): maps (N, 6, C, C) in [-1, 1] to (N, 3) in [0, 1]
        and has ``.crop_size``. It is frozen here: ``requires_grad`` False and always in eval mode.
    hidden_size : LSTM state size (paper: 512).
    encoder_name : the Table-1 row the encoder comes from (``'all_noise'``, ...), recorded in checkpoints.
    encoder_path : where the encoder checkpoint lives, recorded so that ``load_policy`` can find it.
    """

    policy_type = "ptz"

    def __init__(self, encoder: nn.Module, hidden_size: int = 512, encoder_name=None, encoder_path=None,
                 stateless: bool = False):
        crop = getattr(encoder, "crop_size", None)
        if crop is None:
            raise ValueError("encoder has no .crop_size; load it with ptzlab.load_encoder")
        super().__init__(feature_size=3, hidden_size=hidden_size, crop_size=int(crop), stateless=stateless)
        self.encoder = encoder
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.encoder.eval()
        self.encoder_name = encoder_name
        self.encoder_path = None if encoder_path is None else str(encoder_path)

    def train(self, mode: bool = True):
        """Train the LSTM head only; the encoder stays in eval mode (frozen batch-norm statistics)."""
        super().train(mode)
        self.encoder.eval()
        return self

    @torch.no_grad()
    def encode(self, current, goal):
        """(N, 3, C, C), (N, 3, C, C) in [-1, 1] → PTZ (N, 3) in [0, 1] from the frozen encoder."""
        return self.encoder(torch.cat([current, goal], dim=1)).float()

    def trainable_state_dict(self) -> dict:
        """The LSTM and head weights (the encoder is stored separately, as its own checkpoint)."""
        return {k: v for k, v in self.state_dict().items() if not k.startswith("encoder.")}

    def config(self) -> dict:
        return {**super().config(), "encoder": self.encoder_name, "encoder_path": self.encoder_path}


class EndToEndPolicy(NavigationPolicy):
    """``ResNetTrunk(6, width)`` on (current, goal) pixels + previous action → LSTM(128) → 4 logits.

    Parameters
    ----------
    width : ResNet-18 base width (features are 8*width wide).
    crop_size : side C of the views (64 for the classroom preset).
    hidden_size : LSTM state size (paper: 128).
    """

    policy_type = "end_to_end"

    def __init__(self, width: int = 16, crop_size: int = 64, hidden_size: int = 128, stateless: bool = False):
        if width < 1:
            raise ValueError(f"width must be >= 1, got {width}")
        super().__init__(feature_size=8 * width, hidden_size=hidden_size, crop_size=crop_size, stateless=stateless)
        self.width = int(width)
        self.trunk = ResNetTrunk(6, width)

    def encode(self, current, goal):
        """(N, 3, C, C), (N, 3, C, C) in [-1, 1] → trunk features (N, 8*width)."""
        return self.trunk(torch.cat([current, goal], dim=1))

    def trainable_state_dict(self) -> dict:
        return self.state_dict()

    def config(self) -> dict:
        return {**super().config(), "width": self.width}


class RandomPolicy:
    """Uniformly random actions over ``actions`` (default: all four, so it sometimes stops early).

    Same stepping interface as the learnt policies: ``reset(batch)``, ``act(obs, goal, prev) -> (B,)``.
    """

    policy_type = "random"

    def __init__(self, seed: int = 0, actions=(0, 1, 2, 3), crop_size: int | None = None):
        actions = tuple(int(a) for a in actions)
        if not actions or any(a < 0 or a >= NUM_ACTIONS for a in actions):
            raise ValueError(f"actions must be a non-empty subset of 0..{NUM_ACTIONS - 1}, got {actions}")
        self.actions = np.array(actions, dtype=np.int64)
        self.seed = seed
        self.crop_size = crop_size
        self._rng = np.random.default_rng(seed)
        self._batch = None

    def reset(self, batch: int) -> None:
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self._batch = int(batch)

    def act(self, obs, goal, prev_action) -> np.ndarray:
        if self._batch is None:
            raise RuntimeError("call policy.reset(batch) before the first act()")
        return self._rng.choice(self.actions, size=len(obs))

    def eval(self):
        return self


# ------------------------------------------------------------------------------------- checkpoints
def save_policy(policy: NavigationPolicy, path, compact: bool = True, **meta) -> Path:
    """Write a policy checkpoint (kind ``'policy'``) atomically.

    A PTZ policy stores only its LSTM and head plus the encoder's name, path and crop size (the
    encoder is its own checkpoint); an end-to-end policy stores everything. ``compact`` keeps the
    floating-point weights as float16 (half the size; ``load_policy`` restores float32). ``meta``
    (JSON-able: data set, max_len, epochs, ...) is stored under ``'meta'``.
    """
    if not isinstance(policy, NavigationPolicy):
        raise ValueError(f"save_policy needs a PTZPolicy or EndToEndPolicy, got {type(policy).__name__}")
    state = {
        k: (v.detach().to("cpu", torch.float16) if compact and v.is_floating_point() else v.detach().cpu())
        for k, v in policy.trainable_state_dict().items()
    }
    obj = {"format": "ptzlab", "kind": POLICY_KIND, "config": policy.config(), "state_dict": state, "meta": meta}
    return save_atomic(obj, path)


def _resolve(path_str):
    p = Path(path_str)
    return p if p.is_absolute() else repo_root() / p


def validate_policy_config(config, path="<config>") -> dict:
    """Check a policy checkpoint's config field by field, before anything is built.

    Parameters
    ----------
    config : dict
        A ``policy`` checkpoint's ``config``.
    path : str or Path
        The file, named in errors.

    Returns
    -------
    dict with ``type`` in ``POLICY_TYPES``, ``crop_size`` int in ``ptzlab.models.CROP_SIZE_RANGE``,
    ``hidden_size`` int in ``HIDDEN_SIZE_RANGE``, ``stateless`` bool, ``action_selection`` in
    ``ACTION_SELECTIONS`` (default 'argmax': files written before the field existed acted greedily) and
    ``sampling_seed`` int >= 0 (default 0); for ``'end_to_end'`` also ``width``
    int in ``ptzlab.models.WIDTH_RANGE``; for ``'ptz'`` also ``encoder`` and ``encoder_path`` (str or None).

    Raises
    ------
    CheckpointError
        naming the file, the field, its value and the allowed range.
    """
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: config is a {type(config).__name__}, not a dict")
    out = {
        "type": config_choice(path, config, "type", POLICY_TYPES),
        "crop_size": config_int(path, config, "crop_size", *CROP_SIZE_RANGE),
        "hidden_size": config_int(path, config, "hidden_size", *HIDDEN_SIZE_RANGE),
        "stateless": config_choice(path, config, "stateless", (True, False), False),
        "action_selection": config_choice(path, config, "action_selection", ACTION_SELECTIONS, "argmax"),
        "sampling_seed": config_int(path, config, "sampling_seed", 0, 2**63 - 1, 0),
    }
    if out["type"] == "end_to_end":
        out["width"] = config_int(path, config, "width", *WIDTH_RANGE)
    else:
        for key in ("encoder", "encoder_path"):
            value = config.get(key)
            if value is not None and not isinstance(value, str):
                raise CheckpointError(f"{path}: config field {key}={value!r} is not a string")
            out[key] = value
    return out


def _policy_skeleton(cfg: dict) -> NavigationPolicy:
    """The trainable part of the policy ``cfg`` describes (validated), built on the current device."""
    if cfg["type"] == "end_to_end":
        return EndToEndPolicy(width=cfg["width"], crop_size=cfg["crop_size"], hidden_size=cfg["hidden_size"])
    # a PTZ policy stores only its LSTM and head: the base class has exactly those
    return NavigationPolicy(feature_size=3, hidden_size=cfg["hidden_size"], crop_size=cfg["crop_size"])


def load_policy(path, encoder: nn.Module | None = None, device=None) -> NavigationPolicy:
    """Load a policy checkpoint in eval mode, acting as it was evaluated.

    The checkpoint's ``action_selection`` ('argmax' or 'sample', with its ``sampling_seed``) is set on
    the policy (:meth:`NavigationPolicy.set_action_selection`); a file without the field acts by argmax.

    Nothing is allocated for the policy before the file is known to fit it: the config's fields are
    checked against known ranges (:func:`validate_policy_config`), then the LSTM and head (and, end to
    end, the ResNet trunk) it describes are built on the ``meta`` device (shapes without memory) and
    their names and shapes compared with the file's tensors. Only then is the PTZ policy's encoder
    loaded (:func:`ptzlab.models.load_encoder`, which checks its own file the same way) and the policy
    built.

    Parameters
    ----------
    path : a file written by ``save_policy``.
    encoder : for a PTZ policy, the encoder to pair it with; by default the one recorded in the
        checkpoint (``encoder_path``, relative to the repository root or absolute).
    device : where to put it (default: cuda when present).

    Raises
    ------
    CheckpointError
        for a missing/corrupt/foreign file, a config field missing or outside its range, weights that
        do not fit the recorded architecture, or an encoder whose crop size differs from the one the
        policy was trained with.
    """
    ck = load_checkpoint(path, kind=POLICY_KIND)
    cfg = validate_policy_config(ck.get("config"), path)
    kind = cfg["type"]
    state = ck.get("state_dict")
    with torch.device("meta"):
        skeleton = _policy_skeleton(cfg)
    check_state_shapes(path, state, skeleton.state_dict(),
                       f"{kind} policy (crop_size={cfg['crop_size']}, hidden_size={cfg['hidden_size']}"
                       + (f", width={cfg['width']})" if kind == "end_to_end" else ")"))
    if kind == "ptz":
        if encoder is None:
            if not cfg.get("encoder_path"):
                raise CheckpointError(f"{path}: PTZ policy records no encoder_path; pass encoder=...")
            encoder = load_encoder(_resolve(cfg["encoder_path"]))
        if int(getattr(encoder, "crop_size", -1)) != cfg["crop_size"]:
            raise CheckpointError(
                f"{path}: policy was trained with a crop-size-{cfg['crop_size']} encoder, but the encoder "
                f"given has crop size {getattr(encoder, 'crop_size', None)}"
            )
        policy = PTZPolicy(encoder, hidden_size=cfg["hidden_size"], encoder_name=cfg.get("encoder"),
                           encoder_path=cfg.get("encoder_path"), stateless=cfg["stateless"])
    else:
        policy = EndToEndPolicy(width=cfg["width"], crop_size=cfg["crop_size"], hidden_size=cfg["hidden_size"],
                                stateless=cfg["stateless"])
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    policy.load_state_dict(state, strict=kind == "end_to_end")  # names and shapes checked above
    policy.set_action_selection(cfg["action_selection"], cfg["sampling_seed"])
    policy.meta = ck.get("meta", {})
    return policy.to(device or default_device()).eval()


# ---------------------------------------------------------------------------------------- training
@dataclass
class PolicyTrainConfig:
    """Hyper-parameters of ``train_policy`` (all JSON-able, recorded in checkpoints).

    ``epochs`` is the most passes over the data; one epoch draws ``samples_per_epoch`` sub-trajectories
    (default: one per start frame of every training episode, i.e. 49 per episode).
    ``class_weights='balanced'`` weighs the cross-entropy by inverse action frequency in the training
    split (exploration turns far more often than it walks: after every collision it turns 5-12 times, so
    an unweighted classifier on an imperfect encoder learns never to walk); ``None`` = plain cross-entropy.

    Stopping: the validation loss is measured every ``val_every`` epochs (a fraction sees a plateau
    early); training stops once ``patience`` evaluations in a row bring no relative improvement of
    ``min_delta`` (0.01 = 1 %) over the best loss so far (``None``: no early stopping), once
    ``max_seconds`` of training have passed (resumed time included; ``None``: no cap), or after
    ``epochs``, whichever comes first. The weights of the lowest validation loss are kept.
    """

    max_len: int = 1
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    samples_per_epoch: int | None = None
    val_samples: int = 512
    seed: int = 0
    class_weights: str | None = "balanced"
    patience: int | None = None
    min_delta: float = 0.01
    max_seconds: float | None = None
    val_every: float = 1.0
    extra: dict = field(default_factory=dict)

    def validate(self):
        if self.max_len < 1:
            raise ValueError(f"max_len must be >= 1, got {self.max_len}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"epochs and batch_size must be >= 1, got {self.epochs}, {self.batch_size}")
        if not (self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.class_weights not in (None, "balanced"):
            raise ValueError(f"class_weights must be None or 'balanced', got {self.class_weights!r}")
        if self.patience is not None and (isinstance(self.patience, bool) or int(self.patience) != self.patience
                                          or self.patience < 1):
            raise ValueError(f"patience must be None or an integer >= 1, got {self.patience!r}")
        if not (0.0 <= self.min_delta < 1.0):
            raise ValueError(f"min_delta must lie in [0, 1), got {self.min_delta!r}")
        if self.max_seconds is not None and not (self.max_seconds > 0):
            raise ValueError(f"max_seconds must be None or > 0, got {self.max_seconds!r}")
        if not (0.0 < self.val_every <= self.epochs):
            raise ValueError(f"val_every must lie in (0, epochs], got {self.val_every!r}")

    def recipe(self) -> dict:
        """The fields that decide what is trained (``extra`` left out): what results record and compare."""
        return {k: v for k, v in asdict(self).items() if k != "extra"}


class EarlyStopping:
    """Plateau detection on a sequence of validation losses.

    Parameters
    ----------
    patience : int >= 1 or None
        how many evaluations in a row may bring no relative improvement of ``min_delta`` before
        ``should_stop`` turns True; None never stops.
    min_delta : float in [0, 1)
        the relative improvement that counts: ``loss < reference * (1 - min_delta)``, where the reference
        is the loss of the last evaluation that counted.

    ``update(loss)`` returns True when ``loss`` is the lowest so far (the weights to keep), whether or
    not it counts as an improvement for the patience.
    """

    def __init__(self, patience: int | None, min_delta: float = 0.01):
        self.patience, self.min_delta = patience, float(min_delta)
        self.best = float("inf")
        self.reference = float("inf")
        self.bad = 0

    def update(self, loss: float) -> bool:
        """Record one validation loss; True when it is the lowest so far."""
        loss = float(loss)
        if loss < self.reference * (1.0 - self.min_delta) or self.reference == float("inf"):
            self.reference, self.bad = loss, 0
        else:
            self.bad += 1
        lowest = loss < self.best
        if lowest:
            self.best = loss
        return lowest

    @property
    def should_stop(self) -> bool:
        """True once ``patience`` evaluations in a row brought no counted improvement."""
        return self.patience is not None and self.bad >= self.patience

    def state(self) -> dict:
        """JSON-able state (for resumable checkpoints)."""
        return {"best": self.best, "reference": self.reference, "bad": self.bad}

    def load(self, state: dict) -> "EarlyStopping":
        """Restore ``state()``; returns self."""
        self.best, self.reference, self.bad = float(state["best"]), float(state["reference"]), int(state["bad"])
        return self


def balanced_class_weights(actions: torch.Tensor) -> torch.Tensor:
    """Cross-entropy weights (NUM_ACTIONS,) float32 inversely proportional to each action's frequency in
    ``actions`` (int64, any shape, values 0..NUM_ACTIONS-1); actions that never occur get weight 0."""
    counts = torch.bincount(actions.reshape(-1), minlength=NUM_ACTIONS).float()
    return torch.where(counts > 0, counts.sum() / (counts.clamp(min=1) * (counts > 0).sum()), torch.zeros_like(counts))


def sample_subtrajectories(num_episodes: int, num_frames: int, max_len: int, count: int, rng) -> np.ndarray:
    """Random sub-trajectories (episode, start, length) with ``length ~ U{1..max_len}``.

    Parameters
    ----------
    num_episodes, num_frames : the data's shape (E, T) of frames; T-1 actions per episode.
    max_len : L; lengths are capped at T-1.
    count : how many to draw. rng : ``numpy.random.Generator``.

    Returns
    -------
    int64 (count, 3): episode in [0, E), start s and length l with s + l <= T - 1 (goal = frame s+l).
    """
    if num_episodes < 1 or num_frames < 2:
        raise ValueError(f"need >= 1 episode of >= 2 frames, got {num_episodes} x {num_frames}")
    lmax = min(int(max_len), num_frames - 1)
    ep = rng.integers(0, num_episodes, size=count)
    length = rng.integers(1, lmax + 1, size=count)
    start = (rng.random(count) * (num_frames - length)).astype(np.int64)  # s in [0, T-1-l]
    return np.stack([ep, start, length], axis=1).astype(np.int64)


def _batch_indices(sub: np.ndarray, max_len: int):
    """Padded step indices for sub-trajectories: frame index, goal index, targets, prev actions, mask.

    Returns arrays of shape (B, Lb) with Lb = max length in the batch: ``frame`` (start + k),
    ``offset`` (goal distance l - k), ``mask`` (k < l) and ``k``.
    """
    lb = int(sub[:, 2].max())
    k = np.arange(lb)[None, :]
    mask = k < sub[:, 2:3]
    frame = sub[:, 1:2] + np.minimum(k, sub[:, 2:3] - 1)
    offset = np.where(mask, sub[:, 2:3] - k, 1)
    return frame, offset, mask, k


class _SequenceData:
    """Torch views of one exploration split on ``device``: frames (E,T,S,S,3) uint8, actions (E,T-1)."""

    def __init__(self, split: dict, device):
        frames = np.asarray(split["frames"])
        actions = np.asarray(split["actions"])
        if frames.ndim != 5 or frames.dtype != np.uint8:
            raise ValueError(f"frames must be uint8 (E, T, S, S, 3), got {frames.dtype} {frames.shape}")
        if actions.shape != frames.shape[:1] + (frames.shape[1] - 1,):
            raise ValueError(f"actions {actions.shape} must be (E, T-1) for frames {frames.shape[:2]}")
        self.frames = frames_tensor(frames).to(device)
        self.actions = torch.from_numpy(actions.astype(np.int64)).to(device)
        self.num_episodes, self.num_frames = frames.shape[:2]
        self.side = frames.shape[2]
        self.device = device

    def batch(self, sub: np.ndarray, max_len: int):
        """Tensors for a batch of sub-trajectories: ep (B,1), frame, goal-frame, offset (B,Lb), targets,
        prev actions (B,Lb) and mask (B,Lb) bool; targets are -100 (ignored) where masked.

        The previous action is "none" (-1) at a sub-trajectory's first step (its LSTM state starts from
        zero there, as at the start of a navigation episode) and the action taken before the frame at later
        steps. (Feeding exploration's real previous action at the first step lets the network copy it:
        exploration repeats actions 1-5 times, so that shortcut wins the loss and the policy then turns
        forever at test time.)"""
        frame, offset, mask, k = _batch_indices(sub, max_len)
        dev = self.device
        ep = torch.from_numpy(sub[:, :1]).to(dev)
        frame_t = torch.from_numpy(frame).to(dev)
        goal_t = torch.from_numpy(sub[:, 1:2] + sub[:, 2:3]).to(dev).expand_as(frame_t)
        mask_t = torch.from_numpy(mask).to(dev)
        tgt = self.actions[ep.expand_as(frame_t), frame_t]
        prev = torch.where(torch.from_numpy(k).to(dev) == 0, torch.full_like(tgt, NO_ACTION),
                           self.actions[ep.expand_as(frame_t), (frame_t - 1).clamp(min=0)])
        tgt = torch.where(mask_t, tgt, torch.full_like(tgt, -100))
        return ep, frame_t, goal_t, torch.from_numpy(offset).to(dev), tgt, prev, mask_t


@torch.no_grad()
def precompute_ptz_features(encoder: nn.Module, frames, max_offset: int, batch_size: int = 256,
                            device=None, progress: bool = False) -> torch.Tensor:
    """PTZ of every (frame t, goal t + d) pair of every episode, d = 1..max_offset.

    Parameters
    ----------
    encoder : frozen PTZ encoder (crop size C). frames : uint8 (E, T, C, C, 3).

    Returns
    -------
    float32 tensor (E, T, max_offset, 3) on ``device``; entries whose goal frame t+d >= T are zero.
    """
    frames = frames_tensor(frames)
    e, t = frames.shape[:2]
    device = device or next(encoder.parameters()).device
    crop = int(encoder.crop_size)
    if frames.shape[2] != crop:
        raise ValueError(f"frames are {frames.shape[2]} px but the encoder's crop size is {crop}")
    out = torch.zeros(e, t, max_offset, 3, device=device)
    ei, ti, di = np.meshgrid(np.arange(e), np.arange(t), np.arange(1, max_offset + 1), indexing="ij")
    keep = ti + di < t
    ei, ti, di = ei[keep], ti[keep], di[keep]
    flat = frames.reshape(e * t, *frames.shape[2:])
    encoder.eval()
    bar = progress_bar(range(0, len(ei), batch_size), desc="PTZ features", disable=not progress, leave=False)
    for lo in bar:
        sl = slice(lo, lo + batch_size)
        cur = views_to_input(flat[torch.from_numpy(ei[sl] * t + ti[sl])], crop, device)
        gol = views_to_input(flat[torch.from_numpy(ei[sl] * t + ti[sl] + di[sl])], crop, device)
        out[ei[sl], ti[sl], di[sl] - 1] = encoder(torch.cat([cur, gol], 1)).float()
    return out


def _policy_logits(policy, data: _SequenceData, feats, sub, max_len):
    """Logits (B, Lb, 4), targets (B, Lb) for a batch of sub-trajectories."""
    ep, frame, goal, offset, tgt, prev, mask = data.batch(sub, max_len)
    if feats is not None:  # PTZ policy with precomputed features
        x = feats[ep.expand_as(frame), frame, offset - 1]
        logits, _ = policy.core(x, prev)
    else:
        b, lb = frame.shape
        epx = ep.expand_as(frame)
        cur = data.frames[epx, frame].reshape(b * lb, data.side, data.side, 3)
        gol = data.frames[epx, goal].reshape(b * lb, data.side, data.side, 3)
        c = views_to_input(cur, policy.crop_size)
        g = views_to_input(gol, policy.crop_size)
        logits, _ = policy.core(policy.encode(c, g).reshape(b, lb, -1), prev)
    return logits, tgt


def train_policy(policy: NavigationPolicy, data: dict, config: PolicyTrainConfig, checkpoint=None,
                 device=None, progress: bool = True, log=None, ptz_features: dict | None = None) -> dict:
    """Train ``policy`` on exploration data with cross-entropy on sub-trajectories until validation stops
    improving (``PolicyTrainConfig``: patience, time cap, epochs); keep the best on val.

    Parameters
    ----------
    policy : ``PTZPolicy`` or ``EndToEndPolicy``.
    data : ``{'train': split, 'val': split}``, each split a dict with ``frames`` uint8 (E, T, C, C, 3)
        and ``actions`` int64 (E, T-1) (as ``ptzlab.world.explore.load_exploration`` returns).
    config : ``PolicyTrainConfig``.
    checkpoint : path of the training-state file (atomic, written after every validation); an existing
        file with the same config resumes from its last validation.
    device : default cuda when present.
    log : optional callable(str), called after every validation with
        ``'epoch E/EPOCHS step S train ... val ... acc ...'``.
    ptz_features : optional ``{'train': tensor, 'val': tensor}`` from ``precompute_ptz_features`` with
        ``max_offset >= config.max_len`` (computed here when omitted; pass them to share across runs).

    Returns
    -------
    dict with ``history`` (per validation: epoch (float), step, train_loss, val_loss, val_acc),
    ``best_index`` (1-based position of the best validation in ``history``), ``best_epoch`` (its epoch;
    with ``val_every=1`` also its position), ``best_step``, ``best_val_loss``, ``best_val_acc``,
    ``train_seconds`` (this call plus resumed time), ``steps``, ``epochs_done`` (float) and ``stopped``
    ('plateau', 'max_seconds' or 'epochs'). The policy ends with the weights of the best validation, in
    eval mode.
    """
    config.validate()
    if not isinstance(policy, NavigationPolicy):
        raise ValueError(f"train_policy needs a PTZPolicy or EndToEndPolicy, got {type(policy).__name__}")
    for split in ("train", "val"):
        if split not in data:
            raise ValueError(f"data must have a '{split}' split, got keys {sorted(data)}")
    device = torch.device(device) if device is not None else default_device()
    policy.to(device)
    train = _SequenceData(data["train"], device)
    val = _SequenceData(data["val"], device)
    if train.side != policy.crop_size:
        raise ValueError(f"frames are {train.side} px but the policy expects {policy.crop_size} px")
    feats = {"train": None, "val": None}
    if isinstance(policy, PTZPolicy) and ptz_features is not None:
        for name, d in (("train", train), ("val", val)):
            f = ptz_features[name]
            if tuple(f.shape[:2]) != (d.num_episodes, d.num_frames) or f.shape[2] < config.max_len:
                raise ValueError(f"ptz_features['{name}'] {tuple(f.shape)} do not cover {d.num_episodes} "
                                 f"episodes x {d.num_frames} frames with offsets up to {config.max_len}")
            feats[name] = f.to(device)
    elif isinstance(policy, PTZPolicy):
        for name, d in (("train", train), ("val", val)):
            feats[name] = precompute_ptz_features(policy.encoder, d.frames, config.max_len, device=device,
                                                  progress=progress)
    weight = None
    if config.class_weights == "balanced":
        weight = balanced_class_weights(train.actions)
    params = [p for p in policy.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    per_epoch = config.samples_per_epoch or train.num_episodes * (train.num_frames - 1)
    steps_per_epoch = max(1, math.ceil(per_epoch / config.batch_size))
    period = max(1, int(round(config.val_every * steps_per_epoch)))  # steps between validations
    max_steps = config.epochs * steps_per_epoch
    periods = math.ceil(max_steps / period)
    val_sub = sample_subtrajectories(val.num_episodes, val.num_frames, config.max_len, config.val_samples,
                                     np.random.default_rng(config.seed + 10_000))
    cfg_dict = {**asdict(config), "policy": policy.config()}
    stopper = EarlyStopping(config.patience, config.min_delta)
    history, best, best_index, start_period, spent, stopped = [], None, 0, 0, 0.0, None
    if checkpoint is not None and Path(checkpoint).is_file():
        st = load_checkpoint(checkpoint, kind=TRAIN_STATE_KIND)
        if st["config"] != cfg_dict:
            raise CheckpointError(f"{checkpoint} was written for another configuration: {st['config']}")
        policy.load_state_dict(st["model"], strict=False)
        opt.load_state_dict(st["optimizer"])
        history, best_index, best = list(st["history"]), int(st["best_index"]), st["best_model"]
        start_period, spent, stopped = int(st["period"]), float(st["train_seconds"]), st.get("stopped")
        stopper.load(st["stopper"])
    t0 = time.perf_counter()
    bar = progress_bar(range(start_period, periods), desc=f"policy L={config.max_len}", disable=not progress,
                       initial=start_period, total=periods)
    for k in (range(0) if stopped else bar):
        rng = np.random.default_rng([config.seed, k])
        policy.train()
        total, n = 0.0, 0
        for _ in range(min(period, max_steps - k * period)):
            sub = sample_subtrajectories(train.num_episodes, train.num_frames, config.max_len,
                                         config.batch_size, rng)
            logits, tgt = _policy_logits(policy, train, feats["train"], sub, config.max_len)
            loss = F.cross_entropy(logits.reshape(-1, NUM_ACTIONS), tgt.reshape(-1), weight=weight,
                                   ignore_index=-100)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"policy loss became {loss.item()} at step {k * period + n}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total, n = total + loss.item(), n + 1
        step = k * period + n
        epoch = round(step / steps_per_epoch, 4)
        vloss, vacc = evaluate_policy_loss(policy, val, feats["val"], val_sub, config)
        history.append({"epoch": int(epoch) if epoch == int(epoch) else epoch, "step": step,
                        "train_loss": total / n, "val_loss": vloss, "val_acc": vacc})
        if stopper.update(vloss):
            best_index = len(history)
            best = {key: v.detach().clone().cpu() for key, v in policy.trainable_state_dict().items()}
        seconds = spent + time.perf_counter() - t0
        if stopper.should_stop:
            stopped = "plateau"
        elif config.max_seconds is not None and seconds >= config.max_seconds:
            stopped = "max_seconds"
        elif step >= max_steps:
            stopped = "epochs"
        bar.set_postfix(train=f"{total / n:.3f}", val=f"{vloss:.3f}", acc=f"{vacc:.2f}")
        if checkpoint is not None:
            save_atomic({"format": "ptzlab", "kind": TRAIN_STATE_KIND, "config": cfg_dict,
                         "model": {key: v.detach().cpu() for key, v in policy.trainable_state_dict().items()},
                         "optimizer": opt.state_dict(), "history": history, "best_index": best_index,
                         "best_model": best, "period": k + 1, "stopper": stopper.state(), "stopped": stopped,
                         "train_seconds": seconds}, checkpoint)
        if log is not None:
            log(f"epoch {history[-1]['epoch']}/{config.epochs} step {step} train {total / n:.4f} "
                f"val {vloss:.4f} acc {vacc:.3f}")
        if stopped:
            break
    if best is not None:
        policy.load_state_dict({key: v.to(device) for key, v in best.items()}, strict=False)
    policy.eval()
    top = history[best_index - 1] if best_index > 0 else {}
    return {"history": history, "best_index": best_index, "best_epoch": top.get("epoch", -1),
            "best_step": top.get("step", -1), "best_val_loss": top.get("val_loss", float("inf")),
            "best_val_acc": top.get("val_acc"), "train_seconds": spent + time.perf_counter() - t0,
            "steps": history[-1]["step"] if history else 0,
            "epochs_done": history[-1]["epoch"] if history else 0, "stopped": stopped or "epochs"}


@torch.no_grad()
def evaluate_policy_loss(policy, data: _SequenceData, feats, sub, config: PolicyTrainConfig, batch_size=256):
    """Mean cross-entropy and action accuracy on fixed sub-trajectories ``sub`` (int64 (M, 3))."""
    policy.eval()
    loss_sum, correct, count = 0.0, 0, 0
    for lo in range(0, len(sub), batch_size):
        logits, tgt = _policy_logits(policy, data, feats, sub[lo:lo + batch_size], config.max_len)
        flat_t = tgt.reshape(-1)
        keep = flat_t != -100
        flat_l = logits.reshape(-1, NUM_ACTIONS)[keep]
        loss_sum += F.cross_entropy(flat_l, flat_t[keep], reduction="sum").item()
        correct += (flat_l.argmax(-1) == flat_t[keep]).sum().item()
        count += int(keep.sum())
    return loss_sum / max(count, 1), correct / max(count, 1)
