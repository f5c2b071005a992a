"""Navigation policies of the paper (§III-B): PTZ-enabled, end-to-end, random; their training and checkpoints.

Every policy maps (current view, goal view, previous action) to logits over the four actions
(0 stop, 1 forward, 2 turn_left, 3 turn_right) through an LSTM, and shares one interface:

* ``policy.reset(batch)`` forgets the LSTM state (call it at the start of every batch of episodes);
* ``policy.act(obs, goal, prev_action) -> actions`` takes one step for a batch of episodes, carrying the
  LSTM state from the previous call (unless ``policy.stateless``); it returns the argmax action
  (``policy.action_selection == 'argmax'``) or a draw from the softmax seeded by ``policy.sampling_seed``
  at every ``reset`` (``'sample'``). The selection is part of the checkpoint's config (``ptzlab.paper.fig4.driver``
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
    the same ResNet-18 topology (``ptzlab.ptz.models.ResNetTrunk(6, width)``), trained from pixels jointly
    with an LSTM of state size 128.
``RandomPolicy``
    uniformly random actions (a floor for the evaluation).

A PTZ policy may carry one explicit search rule (``PTZPolicy.set_search_rule(N)``, stored in its
checkpoint): turn left whenever the encoder's (p, t) lies within N px of (0, 0), else act by the head.

Training lives in :mod:`ptzlab.navigation.training` (``train_policy``, ``PolicyTrainConfig``: sub-trajectories of
exploration data, cross-entropy, early stopping on the shared :class:`ptzlab.training.loop.TrainingLoop`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ptzlab.base.checkpoints import (
    CheckpointError,
    check_state_shapes,
    config_choice,
    config_int,
    load_checkpoint,
    save_atomic,
)
from ptzlab.base.data_paths import resolve_record
from ptzlab.base.runtime import default_device
from ptzlab.ptz.crops import views_to_input
from ptzlab.ptz.models import CROP_SIZE_RANGE, WIDTH_RANGE, ResNetTrunk, load_encoder
from ptzlab.world.actions import ACTIONS, NO_ACTION, NUM_ACTIONS

POLICY_KIND = "policy"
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

    Lesson 5 §2.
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


def frames_tensor(frames) -> torch.Tensor:
    """A uint8 array (e.g. a read-only memory map from ``load_exploration``) as a torch tensor (copied
    only when NumPy marks it read-only). Lesson 5 §2."""
    if isinstance(frames, torch.Tensor):
        return frames
    arr = np.asarray(frames)
    if not arr.flags.writeable:
        arr = np.array(arr)
    return torch.from_numpy(arr)


def sample_actions(logits: torch.Tensor, generator: torch.Generator) -> np.ndarray:
    """One draw per row from the softmax of ``logits`` float (B, 4): int64 (B,) actions (CPU ``generator``).

    Lesson 5 §7.
    """
    probs = torch.softmax(logits.float().cpu(), -1)
    return torch.multinomial(probs, 1, generator=generator)[:, 0].numpy().astype(np.int64)


# ---------------------------------------------------------------------------------------- policies
class NavigationPolicy(nn.Module):
    """Base class: features of (current, goal) + previous-action one-hot → LSTM → ReLU → 4 logits.

    Subclasses define ``feature_size`` and ``encode(current, goal) -> (N, feature_size)``.

    Lesson 5 §2.
    """

    policy_type = "base"

    def __init__(
        self, feature_size: int, hidden_size: int, crop_size: int, stateless: bool = False
    ):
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
    def set_action_selection(self, mode: str, seed: int = 0) -> NavigationPolicy:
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
            raise ValueError(
                f"goal {tuple(goal.shape)} does not match current {tuple(current.shape)}"
            )
        feats = self.encode(
            current.reshape(b * t, *current.shape[2:]), goal.reshape(b * t, *goal.shape[2:])
        )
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
        prev = torch.as_tensor(np.asarray(prev_action), dtype=torch.int64, device=device).reshape(
            -1
        )
        if prev.shape[0] != self._batch:
            raise ValueError(f"prev_action has {prev.shape[0]} entries, expected {self._batch}")
        was_training = self.training
        self.eval()
        try:
            feats = self.encode(cur, gol)[:, None]
            if (
                self.stateless
            ):  # feed-forward use (trained with L = 1): no memory, no previous action
                logits, _ = self.core(feats, torch.full_like(prev[:, None], NO_ACTION))
            else:
                logits, self._state = self.core(feats, prev[:, None], self._state)
        finally:
            self.train(was_training)
        return self.search_rule(feats[:, 0], logits[:, 0])

    def search_rule(self, features: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
        """The logits (B, 4) an explicit search rule leaves (none here: the head's own)."""
        return logits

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
        return {
            "type": self.policy_type,
            "crop_size": self.crop_size,
            "hidden_size": self.hidden_size,
            "stateless": self.stateless,
            "action_selection": self.action_selection,
            "sampling_seed": self.sampling_seed,
        }


class PTZPolicy(NavigationPolicy):
    """Frozen PTZ encoder → (p, t, z) + previous action → LSTM(``hidden_size``=512) → 4 logits.

    Parameters
    ----------
    encoder : a PTZ encoder (``ptzlab.load_encoder``): maps (N, 6, C, C) in [-1, 1] to (N, 3) in [0, 1]
        and has ``.crop_size``. It is frozen here: ``requires_grad`` False and always in eval mode.
    hidden_size : LSTM state size (paper: 512).
    encoder_name : the Table-1 row the encoder comes from (``'all_noise'``, ...), recorded in checkpoints.
    encoder_path : where the encoder checkpoint lives, recorded so that ``load_policy`` can find it.

    Lesson 5 §2.
    """

    policy_type = "ptz"

    def __init__(
        self,
        encoder: nn.Module,
        hidden_size: int = 512,
        encoder_name=None,
        encoder_path=None,
        stateless: bool = False,
    ):
        crop = getattr(encoder, "crop_size", None)
        if crop is None:
            raise ValueError("encoder has no .crop_size; load it with ptzlab.load_encoder")
        super().__init__(
            feature_size=3, hidden_size=hidden_size, crop_size=int(crop), stateless=stateless
        )
        self.encoder = encoder
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.encoder.eval()
        self.encoder_name = encoder_name
        self.encoder_path = None if encoder_path is None else str(encoder_path)
        self.search_rule_px = None

    def set_search_rule(self, no_overlap_px: float | None) -> PTZPolicy:
        """Turn left whenever the encoder's (p, t) lies within ``no_overlap_px`` pixels of (0, 0) (its
        "no overlap" answer), else act by the head; None = the head alone. Returns the policy."""
        if no_overlap_px is not None and not (0.0 <= float(no_overlap_px) <= self.crop_size):
            raise ValueError(
                f"search rule radius must lie in [0, {self.crop_size}] px, got {no_overlap_px!r}"
            )
        self.search_rule_px = None if no_overlap_px is None else float(no_overlap_px)
        return self

    def search_rule(self, features: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
        """With a search rule (:meth:`set_search_rule`), rows whose (p, t) (``features`` (B, 3)) lie within
        its radius get logits that pick turn_left by argmax and by any draw; the others keep the head's."""
        if self.search_rule_px is None:
            return logits
        near = torch.hypot(features[:, 0], features[:, 1]) * self.crop_size < self.search_rule_px
        search = torch.full_like(logits, -1e9)
        search[:, ACTIONS.index("turn_left")] = 0.0
        return torch.where(near[:, None], search, logits)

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
        rule = {} if self.search_rule_px is None else {"search_rule_px": self.search_rule_px}
        return {
            **super().config(),
            "encoder": self.encoder_name,
            "encoder_path": self.encoder_path,
            **rule,
        }


class EndToEndPolicy(NavigationPolicy):
    """``ResNetTrunk(6, width)`` on (current, goal) pixels + previous action → LSTM(128) → 4 logits.

    Parameters
    ----------
    width : ResNet-18 base width (features are 8*width wide).
    crop_size : side C of the views (64 for the classroom preset).
    hidden_size : LSTM state size (paper: 128).

    Lesson 5 §2.
    """

    policy_type = "end_to_end"

    def __init__(
        self, width: int = 16, crop_size: int = 64, hidden_size: int = 128, stateless: bool = False
    ):
        if width < 1:
            raise ValueError(f"width must be >= 1, got {width}")
        super().__init__(
            feature_size=8 * width,
            hidden_size=hidden_size,
            crop_size=crop_size,
            stateless=stateless,
        )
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

    Lesson 5 §2.
    """

    policy_type = "random"

    def __init__(self, seed: int = 0, actions=(0, 1, 2, 3), crop_size: int | None = None):
        actions = tuple(int(a) for a in actions)
        if not actions or any(a < 0 or a >= NUM_ACTIONS for a in actions):
            raise ValueError(
                f"actions must be a non-empty subset of 0..{NUM_ACTIONS - 1}, got {actions}"
            )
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

    Lesson 5.
    """
    if not isinstance(policy, NavigationPolicy):
        raise ValueError(
            f"save_policy needs a PTZPolicy or EndToEndPolicy, got {type(policy).__name__}"
        )
    state = {
        k: (
            v.detach().to("cpu", torch.float16)
            if compact and v.is_floating_point()
            else v.detach().cpu()
        )
        for k, v in policy.trainable_state_dict().items()
    }
    obj = {
        "format": "ptzlab",
        "kind": POLICY_KIND,
        "config": policy.config(),
        "state_dict": state,
        "meta": meta,
    }
    return save_atomic(obj, path)


def _resolve(path_str):
    return resolve_record(path_str)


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
    dict with ``type`` in ``POLICY_TYPES``, ``crop_size`` int in ``ptzlab.ptz.models.CROP_SIZE_RANGE``,
    ``hidden_size`` int in ``HIDDEN_SIZE_RANGE``, ``stateless`` bool, ``action_selection`` in
    ``ACTION_SELECTIONS`` (default 'argmax': files written before the field existed acted greedily) and
    ``sampling_seed`` int >= 0 (default 0); for ``'end_to_end'`` also ``width``
    int in ``ptzlab.ptz.models.WIDTH_RANGE``; for ``'ptz'`` also ``encoder`` and ``encoder_path`` (str or None)
    and ``search_rule_px`` (a radius in [0, crop_size] px, or None: :meth:`PTZPolicy.set_search_rule`).

    Raises
    ------
    CheckpointError
        naming the file, the field, its value and the allowed range.

    Lesson 5 §9.
    """
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: config is a {type(config).__name__}, not a dict")
    out = {
        "type": config_choice(path, config, "type", POLICY_TYPES),
        "crop_size": config_int(path, config, "crop_size", *CROP_SIZE_RANGE),
        "hidden_size": config_int(path, config, "hidden_size", *HIDDEN_SIZE_RANGE),
        "stateless": config_choice(path, config, "stateless", (True, False), False),
        "action_selection": config_choice(
            path, config, "action_selection", ACTION_SELECTIONS, "argmax"
        ),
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
        rule = config.get("search_rule_px")
        if rule is not None and (
            isinstance(rule, bool)
            or not isinstance(rule, (int, float))
            or not 0 <= rule <= out["crop_size"]
        ):
            raise CheckpointError(
                f"{path}: config field search_rule_px={rule!r} is not a radius in "
                f"[0, {out['crop_size']}] px"
            )
        out["search_rule_px"] = rule
    return out


def _policy_skeleton(cfg: dict) -> NavigationPolicy:
    """The trainable part of the policy ``cfg`` describes (validated), built on the current device."""
    if cfg["type"] == "end_to_end":
        return EndToEndPolicy(
            width=cfg["width"], crop_size=cfg["crop_size"], hidden_size=cfg["hidden_size"]
        )
    # a PTZ policy stores only its LSTM and head: the base class has exactly those
    return NavigationPolicy(
        feature_size=3, hidden_size=cfg["hidden_size"], crop_size=cfg["crop_size"]
    )


def load_policy(path, encoder: nn.Module | None = None, device=None) -> NavigationPolicy:
    """Load a policy checkpoint in eval mode, acting as it was evaluated.

    The checkpoint's ``action_selection`` ('argmax' or 'sample', with its ``sampling_seed``) is set on
    the policy (:meth:`NavigationPolicy.set_action_selection`); a file without the field acts by argmax.

    Nothing is allocated for the policy before the file is known to fit it: the config's fields are
    checked against known ranges (:func:`validate_policy_config`), then the LSTM and head (and, end to
    end, the ResNet trunk) it describes are built on the ``meta`` device (shapes without memory) and
    their names and shapes compared with the file's tensors. Only then is the PTZ policy's encoder
    loaded (:func:`ptzlab.ptz.models.load_encoder`, which checks its own file the same way) and the policy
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

    Lesson 5 §9.
    """
    ck = load_checkpoint(path, kind=POLICY_KIND)
    cfg = validate_policy_config(ck.get("config"), path)
    kind = cfg["type"]
    state = ck.get("state_dict")
    with torch.device("meta"):
        skeleton = _policy_skeleton(cfg)
    check_state_shapes(
        path,
        state,
        skeleton.state_dict(),
        f"{kind} policy (crop_size={cfg['crop_size']}, hidden_size={cfg['hidden_size']}"
        + (f", width={cfg['width']})" if kind == "end_to_end" else ")"),
    )
    if kind == "ptz":
        if encoder is None:
            if not cfg.get("encoder_path"):
                raise CheckpointError(
                    f"{path}: PTZ policy records no encoder_path; pass encoder=..."
                )
            encoder = load_encoder(_resolve(cfg["encoder_path"]))
        if int(getattr(encoder, "crop_size", -1)) != cfg["crop_size"]:
            raise CheckpointError(
                f"{path}: policy was trained with a crop-size-{cfg['crop_size']} encoder, but the encoder "
                f"given has crop size {getattr(encoder, 'crop_size', None)}"
            )
        policy = PTZPolicy(
            encoder,
            hidden_size=cfg["hidden_size"],
            encoder_name=cfg.get("encoder"),
            encoder_path=cfg.get("encoder_path"),
            stateless=cfg["stateless"],
        )
        policy.set_search_rule(cfg["search_rule_px"])
    else:
        policy = EndToEndPolicy(
            width=cfg["width"],
            crop_size=cfg["crop_size"],
            hidden_size=cfg["hidden_size"],
            stateless=cfg["stateless"],
        )
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    policy.load_state_dict(state, strict=kind == "end_to_end")  # names and shapes checked above
    policy.set_action_selection(cfg["action_selection"], cfg["sampling_seed"])
    policy.meta = ck.get("meta", {})
    return policy.to(device or default_device()).eval()
