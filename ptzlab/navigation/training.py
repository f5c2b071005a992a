"""Training a navigation policy on exploration data (the paper's §III-B recipe) with the shared loop.

Training (:func:`train_policy`) samples sub-trajectories of length ``l ~ U{1..L}`` from the exploration
data (``ptzlab.world.explore.load_exploration``): frames ``s .. s+l-1`` are the current views, frame
``s+l`` (the sub-trajectory's last frame) is the goal of every step, and the targets are the actions
``a_s .. a_{s+l-1}`` that exploration actually took. The loss is cross-entropy (class-balanced by
default); the previous action of a sub-trajectory's first step is "none" (an all-zero one-hot), as at the
start of a navigation episode. A policy trained with L = 1 never saw memory or a previous action, so it
runs ``stateless`` (each step from a zero state, previous action "none": the paper's feed-forward case).

Training stops at a validation plateau (``PolicyTrainConfig.patience`` evaluations without a relative
improvement of ``min_delta``: :class:`ptzlab.training.loop.Plateau`), at ``max_seconds`` of training, or
after ``epochs``, whichever comes first, and keeps the weights of the best validation loss. With
``PolicyTrainConfig.success`` it stops on validation *success* instead (a ``success_fn`` measures it at every
validation): ``success['patience']`` validations in a row without a rise of the mean success of the last
``success['window']`` validations, and keeps the weights at the highest such mean. The
checkpoint, resume, plateau and progress machinery is :class:`ptzlab.training.loop.TrainingLoop`, the
same as the encoder's (:class:`ptzlab.training.train.TrainingRun`); :class:`PolicyRun` adds what differs: the
sub-trajectory data, the cross-entropy loss, the best weights.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ptzlab.base.checkpoints import CheckpointError
from ptzlab.base.progress import progress_bar
from ptzlab.base.runtime import default_device
from ptzlab.navigation.policy import NavigationPolicy, PTZPolicy, frames_tensor
from ptzlab.navigation.search_pairs import IGNORED, SearchPool, SearchSettings, draw_search_pool
from ptzlab.ptz.crops import views_to_input
from ptzlab.training.loop import Plateau, TrainingLoop, cpu_copy, read_training_state
from ptzlab.world.actions import NO_ACTION, NUM_ACTIONS

TRAIN_STATE_KIND = "policy_train_state"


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

    ``success = {'patience': P, 'window': W}`` (integers >= 1; W defaults to 1) stops on validation success
    instead of loss (then ``patience`` must be None): the ``success_fn`` given to :func:`train_policy` is
    called at every validation, and the mean of the last W successes (fewer at the start) is the smoothed
    validation success; training stops once P validations in a row bring no smoothed success strictly above
    the best so far (or after ``epochs``, or at ``max_seconds``); the weights at the highest smoothed success
    (the first validation to reach it) are kept.

    Lesson 5 §2.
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
    search: dict | None = None
    success: dict | None = None
    extra: dict = field(default_factory=dict)

    def validate(self):
        if self.max_len < 1:
            raise ValueError(f"max_len must be >= 1, got {self.max_len}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(
                f"epochs and batch_size must be >= 1, got {self.epochs}, {self.batch_size}"
            )
        if not (self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.class_weights not in (None, "balanced"):
            raise ValueError(
                f"class_weights must be None or 'balanced', got {self.class_weights!r}"
            )
        if self.patience is not None and (
            isinstance(self.patience, bool)
            or int(self.patience) != self.patience
            or self.patience < 1
        ):
            raise ValueError(f"patience must be None or an integer >= 1, got {self.patience!r}")
        if not (0.0 <= self.min_delta < 1.0):
            raise ValueError(f"min_delta must lie in [0, 1), got {self.min_delta!r}")
        if self.max_seconds is not None and not (self.max_seconds > 0):
            raise ValueError(f"max_seconds must be None or > 0, got {self.max_seconds!r}")
        if not (0.0 < self.val_every <= self.epochs):
            raise ValueError(f"val_every must lie in (0, epochs], got {self.val_every!r}")
        if self.search is not None:
            self.search_settings()
        if self.success is not None:
            values = list(self.success.values()) if isinstance(self.success, dict) else []
            if (
                not isinstance(self.success, dict)
                or "patience" not in self.success
                or not set(self.success) <= {"patience", "window"}
                or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in values)
            ):
                raise ValueError(
                    "success must be None or {'patience': P, 'window': W} with integers >= 1 (W "
                    f"optional), got {self.success!r}"
                )
            if self.patience is not None:
                raise ValueError(
                    "success stops on validation success: patience (the loss rule) must be None"
                )

    def search_settings(self) -> SearchSettings | None:
        """The search pairs' settings (``search`` as :class:`ptzlab.navigation.search_pairs.SearchSettings`), or None."""
        if self.search is None:
            return None
        if not isinstance(self.search, dict):
            raise ValueError(
                f"search must be None or a dict of SearchSettings fields, got {self.search!r}"
            )
        try:
            return SearchSettings(**self.search).validate()
        except TypeError as err:
            raise ValueError(f"search has unknown fields: {self.search!r}") from err

    def recipe(self) -> dict:
        """The fields that decide what is trained (``extra`` left out, and ``search`` and ``success`` when off,
        so the paper recipe's records stay as they were): what results record and compare."""
        return {
            k: v
            for k, v in asdict(self).items()
            if k != "extra" and not (k in OPTIONAL_FIELDS and v is None)
        }


#: Config fields left out of records when None (the records written before they existed stay as they were).
OPTIONAL_FIELDS = ("search", "success")


def balanced_class_weights(actions: torch.Tensor) -> torch.Tensor:
    """Cross-entropy weights (NUM_ACTIONS,) float32 inversely proportional to each action's frequency in
    ``actions`` (int64, any shape, values 0..NUM_ACTIONS-1); actions that never occur get weight 0.

    Lesson 5 §2.
    """
    counts = torch.bincount(actions.reshape(-1), minlength=NUM_ACTIONS).float()
    return torch.where(
        counts > 0,
        counts.sum() / (counts.clamp(min=1) * (counts > 0).sum()),
        torch.zeros_like(counts),
    )


def sample_subtrajectories(
    num_episodes: int, num_frames: int, max_len: int, count: int, rng
) -> np.ndarray:
    """Random sub-trajectories (episode, start, length) with ``length ~ U{1..max_len}``.

    Parameters
    ----------
    num_episodes, num_frames : the data's shape (E, T) of frames; T-1 actions per episode.
    max_len : L; lengths are capped at T-1.
    count : how many to draw. rng : ``numpy.random.Generator``.

    Returns
    -------
    int64 (count, 3): episode in [0, E), start s and length l with s + l <= T - 1 (goal = frame s+l).

    Lesson 5 §2.
    """
    if num_episodes < 1 or num_frames < 2:
        raise ValueError(f"need >= 1 episode of >= 2 frames, got {num_episodes} x {num_frames}")
    lmax = min(int(max_len), num_frames - 1)
    ep = rng.integers(0, num_episodes, size=count)
    length = rng.integers(1, lmax + 1, size=count)
    start = (rng.random(count) * (num_frames - length)).astype(np.int64)  # s in [0, T-1-l]
    return np.stack([ep, start, length], axis=1).astype(np.int64)


def batch_indices(sub: np.ndarray):
    """Padded step indices for sub-trajectories: frame index, goal index, targets, prev actions, mask.

    Returns arrays of shape (B, Lb) with Lb = max length in the batch: ``frame`` (start + k),
    ``offset`` (goal distance l - k), ``mask`` (k < l) and ``k``.

    Lesson 5 §2.
    """
    lb = int(sub[:, 2].max())
    k = np.arange(lb)[None, :]
    mask = k < sub[:, 2:3]
    frame = sub[:, 1:2] + np.minimum(k, sub[:, 2:3] - 1)
    offset = np.where(mask, sub[:, 2:3] - k, 1)
    return frame, offset, mask, k


class SequenceData:
    """Torch views of one exploration split on ``device``: frames (E,T,S,S,3) uint8, actions (E,T-1).

    Lesson 5 §2.
    """

    def __init__(self, split: dict, device):
        frames = np.asarray(split["frames"])
        actions = np.asarray(split["actions"])
        if frames.ndim != 5 or frames.dtype != np.uint8:
            raise ValueError(
                f"frames must be uint8 (E, T, S, S, 3), got {frames.dtype} {frames.shape}"
            )
        if actions.shape != frames.shape[:1] + (frames.shape[1] - 1,):
            raise ValueError(
                f"actions {actions.shape} must be (E, T-1) for frames {frames.shape[:2]}"
            )
        self.frames = frames_tensor(frames).to(device)
        self.actions = torch.from_numpy(actions.astype(np.int64)).to(device)
        self.num_episodes, self.num_frames = frames.shape[:2]
        self.side = frames.shape[2]
        self.device = device
        self.facts = {
            "actions": actions,
            "rooms": split.get("rooms"),
            "poses": split.get("poses"),
        }  # search pairs

    def batch(self, sub: np.ndarray):
        """Tensors for a batch of sub-trajectories: ep (B,1), frame, goal-frame, offset (B,Lb), targets,
        prev actions (B,Lb) and mask (B,Lb) bool; targets are ``IGNORED`` (-100) where masked.

        The previous action is "none" (-1) at a sub-trajectory's first step (its LSTM state starts from
        zero there, as at the start of a navigation episode) and the action taken before the frame at later
        steps. (Feeding exploration's real previous action at the first step lets the network copy it:
        exploration repeats actions 1-5 times, so that shortcut wins the loss and the policy then turns
        forever at test time.)"""
        frame, offset, mask, k = batch_indices(sub)
        dev = self.device
        ep = torch.from_numpy(sub[:, :1]).to(dev)
        frame_t = torch.from_numpy(frame).to(dev)
        goal_t = torch.from_numpy(sub[:, 1:2] + sub[:, 2:3]).to(dev).expand_as(frame_t)
        mask_t = torch.from_numpy(mask).to(dev)
        tgt = self.actions[ep.expand_as(frame_t), frame_t]
        prev = torch.where(
            torch.from_numpy(k).to(dev) == 0,
            torch.full_like(tgt, NO_ACTION),
            self.actions[ep.expand_as(frame_t), (frame_t - 1).clamp(min=0)],
        )
        tgt = torch.where(mask_t, tgt, torch.full_like(tgt, IGNORED))
        return ep, frame_t, goal_t, torch.from_numpy(offset).to(dev), tgt, prev, mask_t


@torch.no_grad()
def precompute_ptz_features(
    encoder: nn.Module,
    frames,
    max_offset: int,
    batch_size: int = 256,
    device=None,
    progress: bool = False,
) -> torch.Tensor:
    """PTZ of every (frame t, goal t + d) pair of every episode, d = 1..max_offset.

    Parameters
    ----------
    encoder : frozen PTZ encoder (crop size C). frames : uint8 (E, T, C, C, 3).

    Returns
    -------
    float32 tensor (E, T, max_offset, 3) on ``device``; entries whose goal frame t+d >= T are zero.

    Lesson 5 §2.
    """
    frames = frames_tensor(frames)
    e, t = frames.shape[:2]
    device = device or next(encoder.parameters()).device
    crop = int(encoder.crop_size)
    if frames.shape[2] != crop:
        raise ValueError(f"frames are {frames.shape[2]} px but the encoder's crop size is {crop}")
    out = torch.zeros(e, t, max_offset, 3, device=device)
    ei, ti, di = np.meshgrid(
        np.arange(e), np.arange(t), np.arange(1, max_offset + 1), indexing="ij"
    )
    keep = ti + di < t
    ei, ti, di = ei[keep], ti[keep], di[keep]
    flat = frames.reshape(e * t, *frames.shape[2:])
    encoder.eval()
    bar = progress_bar(
        range(0, len(ei), batch_size), desc="PTZ features", disable=not progress, leave=False
    )
    for lo in bar:
        sl = slice(lo, lo + batch_size)
        cur = views_to_input(flat[torch.from_numpy(ei[sl] * t + ti[sl])], crop, device)
        gol = views_to_input(flat[torch.from_numpy(ei[sl] * t + ti[sl] + di[sl])], crop, device)
        out[ei[sl], ti[sl], di[sl] - 1] = encoder(torch.cat([cur, gol], 1)).float()
    return out


_POOL_FEATURES: dict = {}  # the last pools' features, shared by the candidates of one search grid


@torch.no_grad()
def search_pool_features(
    encoder: nn.Module, frames: torch.Tensor, pool: SearchPool, batch_size: int = 256, device=None
) -> torch.Tensor:
    """The frozen encoder's (p, t, z) of every step of a search pool: float32 (N, Lb, 3) on ``device``
    (zeros on padded steps, whose targets are ignored). The last result is kept for the same encoder,
    frames and pool rows (the candidates of a search grid share their pool). Lesson 5 §9."""
    device = device or next(encoder.parameters()).device
    key = (id(encoder), frames.data_ptr(), tuple(frames.shape), pool.items.tobytes(), str(device))
    if key in _POOL_FEATURES:
        return _POOL_FEATURES[key]
    crop = int(encoder.crop_size)
    ep, frame, gep, gframe, *_, mask = (t.cpu() for t in pool.batch(np.arange(len(pool))))
    cur_idx, goal_idx = (ep[mask], frame[mask]), (gep[mask], gframe[mask])
    flat = torch.zeros(len(cur_idx[0]), 3, device=device)
    encoder.eval()
    for lo in range(0, len(flat), batch_size):
        sl = slice(lo, lo + batch_size)
        cur = views_to_input(frames[cur_idx[0][sl], cur_idx[1][sl]], crop, device)
        gol = views_to_input(frames[goal_idx[0][sl], goal_idx[1][sl]], crop, device)
        flat[sl] = encoder(torch.cat([cur, gol], 1)).float()
    out = torch.zeros(*mask.shape, 3, device=device)
    out[mask.to(device)] = flat
    if len(_POOL_FEATURES) >= 2:  # a training and a validation pool
        _POOL_FEATURES.clear()
    _POOL_FEATURES[key] = out
    return out


def search_logits(policy, data: SequenceData, search: dict, idx: np.ndarray):
    """Logits (B, Lb, 4), targets (B, Lb) for rows ``idx`` (int64 (B,)) of a split's search pool
    (``search``: ``{'pool': SearchPool, 'feats': (N, Lb, 3) or None}``). Lesson 5 §2."""
    ep, frame, gep, gframe, prev, tgt, _ = search["pool"].batch(idx)
    if search["feats"] is not None:  # PTZ policy: the encoder's answers, computed once per pool
        x = search["feats"][torch.from_numpy(np.asarray(idx)).to(data.device), : frame.shape[1]]
        logits, _ = policy.core(x, prev)
        return logits, tgt
    b, lb = frame.shape
    cur = views_to_input(
        data.frames[ep, frame].reshape(b * lb, data.side, data.side, 3), policy.crop_size
    )
    gol = views_to_input(
        data.frames[gep, gframe].reshape(b * lb, data.side, data.side, 3), policy.crop_size
    )
    logits, _ = policy.core(policy.encode(cur, gol).reshape(b, lb, -1), prev)
    return logits, tgt


def flat_steps(parts) -> tuple[torch.Tensor, torch.Tensor]:
    """Logits (M, 4) and targets (M,) of several (logits (B, Lb, 4), targets (B, Lb)) parts, concatenated.

    Lesson 5 §2.
    """
    return (
        torch.cat([lg.reshape(-1, NUM_ACTIONS) for lg, _ in parts]),
        torch.cat([t.reshape(-1) for _, t in parts]),
    )


def policy_logits(policy, data: SequenceData, feats, sub):
    """Logits (B, Lb, 4), targets (B, Lb) for a batch of sub-trajectories. Lesson 5 §2."""
    ep, frame, goal, offset, tgt, prev, mask = data.batch(sub)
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


@torch.no_grad()
def evaluate_policy_loss(
    policy, data: SequenceData, feats, sub, batch_size: int = 256, search=None
):
    """Mean cross-entropy and action accuracy on fixed sub-trajectories ``sub`` (int64 (M, 3)) and, with
    ``search`` (``{'pool', 'feats', 'val_idx'}``), on the search pool's rows ``val_idx`` too.

    Lesson 5 §2.
    """
    policy.eval()
    loss_sum, correct, count = 0.0, 0, 0
    batches = [
        lambda lo=lo: policy_logits(policy, data, feats, sub[lo : lo + batch_size])
        for lo in range(0, len(sub), batch_size)
    ]
    if search is not None:
        rows = search["val_idx"]
        batches += [
            lambda lo=lo: search_logits(policy, data, search, rows[lo : lo + batch_size])
            for lo in range(0, len(rows), batch_size)
        ]
    for batch in batches:
        logits, tgt = batch()
        flat_t = tgt.reshape(-1)
        keep = flat_t != IGNORED
        flat_l = logits.reshape(-1, NUM_ACTIONS)[keep]
        loss_sum += F.cross_entropy(flat_l, flat_t[keep], reduction="sum").item()
        correct += (flat_l.argmax(-1) == flat_t[keep]).sum().item()
        count += int(keep.sum())
    return loss_sum / max(count, 1), correct / max(count, 1)


class PolicyRun(TrainingLoop):
    """One policy's training: what differs from the shared :class:`~ptzlab.training.loop.TrainingLoop`.

    The data (sub-trajectories of ``train``, a fixed validation set drawn from ``val``), the loss
    (cross-entropy over the four actions, class-balanced by default), the validation period
    (``val_every`` epochs) and the weights of the lowest validation loss. The checkpoint keeps the LSTM and
    head (``trainable_state_dict``) plus ``best_index``, ``best_model`` and ``stopped``.

    Parameters
    ----------
    policy : NavigationPolicy, on the data's device
    train, val : SequenceData
    feats : {'train': tensor or None, 'val': tensor or None}
        Precomputed PTZ features (a PTZ policy) or None (end to end: the trunk runs on the frames).
    config : PolicyTrainConfig, validated
    checkpoint : Path or None
    success_fn : callable(policy) -> dict with 'success' (float in [0, 1]) and JSON-able details, or None
        Validation success, measured at every validation when ``config.success`` is set (then required).

    Lesson 5 §2.
    """

    kind = TRAIN_STATE_KIND

    def __init__(
        self,
        policy: NavigationPolicy,
        train: SequenceData,
        val: SequenceData,
        feats: dict,
        config: PolicyTrainConfig,
        checkpoint=None,
        search: dict | None = None,
        success_fn=None,
    ):
        self.weight = (
            balanced_class_weights(train.actions) if config.class_weights == "balanced" else None
        )
        params = [p for p in policy.parameters() if p.requires_grad]
        super().__init__(
            policy,
            torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay),
            checkpoint,
            config.patience,
            config.min_delta,
        )
        self.config, self.train_data, self.val_data, self.feats = config, train, val, feats
        per_epoch = config.samples_per_epoch or train.num_episodes * (train.num_frames - 1)
        self.steps_per_epoch = max(1, math.ceil(per_epoch / config.batch_size))
        self.period = max(
            1, int(round(config.val_every * self.steps_per_epoch))
        )  # steps between validations
        self.max_steps = config.epochs * self.steps_per_epoch
        self.periods = math.ceil(self.max_steps / self.period)
        self.val_sub = sample_subtrajectories(
            val.num_episodes,
            val.num_frames,
            config.max_len,
            config.val_samples,
            np.random.default_rng(config.seed + 10_000),
        )
        self.search = (
            search  # {'train': {...}, 'val': {...}} (see search_pools) or None: the paper's recipe
        )
        record = asdict(config)
        for key in OPTIONAL_FIELDS:  # the training states of the paper's recipe stay resumable
            if record[key] is None:
                record.pop(key)
        self._config_record = {**record, "policy": policy.config()}
        self.history, self.best, self.best_index, self.stopped = [], None, 0, None
        if config.success is not None and success_fn is None:
            raise ValueError(
                "config.success stops on validation success: train_policy needs a success_fn"
            )
        # validation success as a failure rate (1 - success) on the shared rule: min_delta 0, any rise counts
        self.success_fn = success_fn if config.success is not None else None
        self.success_plateau = (
            None if config.success is None else Plateau(config.success["patience"], 0.0)
        )

    # --- what the shared loop saves
    def config_record(self) -> dict:
        return self._config_record

    def weights(self) -> dict:
        return self.model.trainable_state_dict()

    def load_weights(self, state: dict) -> None:
        self.model.load_state_dict(state, strict=False)

    def extra_state(self) -> dict:
        out = {"best_index": self.best_index, "best_model": self.best, "stopped": self.stopped}
        if self.success_plateau is not None:
            out["success_plateau"] = self.success_plateau.state()
        return out

    def load_extra_state(self, state: dict) -> None:
        self.best_index, self.best, self.stopped = (
            int(state["best_index"]),
            state["best_model"],
            state.get("stopped"),
        )
        if self.success_plateau is not None:
            self.success_plateau.load(state["success_plateau"])

    def resume_from(self, path) -> None:
        """Continue from the training state at ``path``; CheckpointError when it has another configuration."""
        state = read_training_state(path, self.kind)
        if state["config"] != self._config_record:
            raise CheckpointError(
                f"{path} was written for another configuration: {state['config']}"
            )
        self.resume(state)
        self.history = list(self.history)

    # --- the loop
    def train_step(self, sub: np.ndarray, search_idx: np.ndarray | None = None) -> float:
        """One Adam step on the cross-entropy of a batch of sub-trajectories (int64 (B, 3)) and of the
        training search pool's rows ``search_idx`` (int64 (n,)); its loss."""
        parts = [policy_logits(self.model, self.train_data, self.feats["train"], sub)]
        if search_idx is not None:
            parts.append(
                search_logits(self.model, self.train_data, self.search["train"], search_idx)
            )
        logits, tgt = flat_steps(parts)
        loss = F.cross_entropy(logits, tgt, weight=self.weight, ignore_index=IGNORED)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"policy loss became {loss.item()} at step {self.step}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.step += 1
        return loss.item()

    def train_period(self, k: int) -> float:
        """The steps between validation ``k`` - 1 and ``k`` (seeded by (seed, k)); their mean loss."""
        rng = np.random.default_rng([self.config.seed, k])
        self.model.train()
        self.step, total, n = k * self.period, 0.0, 0
        settings = self.config.search_settings()
        searches = 0 if settings is None else settings.count(self.config.batch_size)
        for _ in range(min(self.period, self.max_steps - k * self.period)):
            sub = sample_subtrajectories(
                self.train_data.num_episodes,
                self.train_data.num_frames,
                self.config.max_len,
                self.config.batch_size - searches,
                rng,
            )
            idx = rng.integers(0, len(self.search["train"]["pool"]), searches) if searches else None
            total, n = total + self.train_step(sub, idx), n + 1
        return total / n

    def validate(self, train_loss: float) -> dict:
        """Validation loss and accuracy (and success, with ``config.success``) into the history; keep the
        weights when best (lowest loss, or highest success); decide whether to stop."""
        vloss, vacc = evaluate_policy_loss(
            self.model,
            self.val_data,
            self.feats["val"],
            self.val_sub,
            search=None if self.search is None else self.search["val"],
        )
        epoch = round(self.step / self.steps_per_epoch, 4)
        entry = {
            "epoch": int(epoch) if epoch == int(epoch) else epoch,
            "step": self.step,
            "train_loss": train_loss,
            "val_loss": vloss,
            "val_acc": vacc,
        }
        keep = self.val_plateau.update(vloss)
        if self.success_fn is not None:
            measured = dict(self.success_fn(self.model))
            success = float(measured.pop("success"))
            if not 0.0 <= success <= 1.0:
                raise ValueError(f"success_fn returned a success of {success}, outside [0, 1]")
            window = ([h["val_success"] for h in self.history] + [success])[
                -self.config.success.get("window", 1) :
            ]
            mean = sum(window) / len(window)  # the smoothed validation success
            entry.update(val_success=success, val_success_mean=mean, val_success_detail=measured)
            keep = self.success_plateau.update(1.0 - mean)
        self.history.append(entry)
        if keep:
            self.best_index, self.best = len(self.history), cpu_copy(self.weights())
        self.tick()
        self.stopped = self.stop_reason()
        return entry

    def stop_reason(self) -> str | None:
        """'plateau', 'success_plateau', 'max_seconds', 'epochs' or None (go on)."""
        if self.val_plateau.should_stop:
            return "plateau"
        if self.success_plateau is not None and self.success_plateau.should_stop:
            return "success_plateau"
        if self.config.max_seconds is not None and self.seconds >= self.config.max_seconds:
            return "max_seconds"
        return "epochs" if self.step >= self.max_steps else None

    def fit(self, log=None, until_epoch: float | None = None) -> None:
        """Train period by period until a stop reason, validating and checkpointing after each; with
        ``until_epoch``, pause (state saved, no stop reason) at the first validation at or past that epoch."""
        first = math.ceil(self.step / self.period)  # periods done (the last one may be short)
        for k in range(first, self.periods):
            if self.stopped or (
                until_epoch is not None and self.step >= until_epoch * self.steps_per_epoch
            ):
                break
            entry = self.validate(self.train_period(k))
            self.advance(
                1,
                train=f"{entry['train_loss']:.3f}",
                val=f"{entry['val_loss']:.3f}",
                acc=f"{entry['val_acc']:.2f}",
            )
            self.save()
            if log is not None:
                success = (
                    f" success {entry['val_success']:.3f} (mean {entry['val_success_mean']:.3f})"
                    if "val_success" in entry
                    else ""
                )
                log(
                    f"epoch {entry['epoch']}/{self.config.epochs} step {self.step} train {entry['train_loss']:.4f} "
                    f"val {entry['val_loss']:.4f} acc {entry['val_acc']:.3f}{success}"
                )

    def finish(self, device) -> dict:
        """Load the best weights, eval mode; the summary :func:`train_policy` returns."""
        if self.best is not None:
            self.model.load_state_dict(
                {key: v.to(device) for key, v in self.best.items()}, strict=False
            )
        self.model.eval()
        self.tick()
        history = self.history
        top = history[self.best_index - 1] if self.best_index > 0 else {}
        paused = self.stopped is None and self.step < self.max_steps
        return {
            "history": history,
            "best_index": self.best_index,
            "best_epoch": top.get("epoch", -1),
            "best_step": top.get("step", -1),
            "best_val_loss": top.get("val_loss", float("inf")),
            "best_val_acc": top.get("val_acc"),
            "best_val_success": top.get("val_success_mean"),
            "train_seconds": self.seconds,
            "steps": history[-1]["step"] if history else 0,
            "epochs_done": history[-1]["epoch"] if history else 0,
            "stopped": self.stopped or ("paused" if paused else "epochs"),
        }


def _features(
    policy, train: SequenceData, val: SequenceData, max_len: int, ptz_features, device, progress
) -> dict:
    """PTZ features of both splits for a PTZ policy (given, checked, or computed here); None end to end."""
    feats = {"train": None, "val": None}
    if not isinstance(policy, PTZPolicy):
        return feats
    for name, split in (("train", train), ("val", val)):
        if ptz_features is None:
            feats[name] = precompute_ptz_features(
                policy.encoder, split.frames, max_len, device=device, progress=progress
            )
            continue
        f = ptz_features[name]
        if tuple(f.shape[:2]) != (split.num_episodes, split.num_frames) or f.shape[2] < max_len:
            raise ValueError(
                f"ptz_features['{name}'] {tuple(f.shape)} do not cover {split.num_episodes} "
                f"episodes x {split.num_frames} frames with offsets up to {max_len}"
            )
        feats[name] = f.to(device)
    return feats


def search_pools(
    policy, train: SequenceData, val: SequenceData, config: PolicyTrainConfig
) -> dict | None:
    """Each split's certified search pool (:func:`ptzlab.navigation.search_pairs.draw_search_pool`, seeded by the
    config's seed), its PTZ features for a PTZ policy, and the validation rows (``settings.count`` of
    ``val_samples``, beside the ordinary ones); None when the config has no search pairs.

    Lesson 5 §2.
    """
    settings = config.search_settings()
    if settings is None:
        return None
    out = {}
    for offset, (name, split) in enumerate((("train", train), ("val", val))):
        items = draw_search_pool(split.facts, settings, config.max_len, config.seed + offset)
        pool = SearchPool(items, split.facts["actions"], settings.label, split.device)
        feats = (
            search_pool_features(policy.encoder, split.frames, pool, device=split.device)
            if isinstance(policy, PTZPolicy)
            else None
        )
        out[name] = {
            "pool": pool,
            "feats": feats,
            "val_idx": np.arange(min(len(pool), settings.count(config.val_samples))),
        }
    return out


def train_policy(
    policy: NavigationPolicy,
    data: dict,
    config: PolicyTrainConfig,
    checkpoint=None,
    device=None,
    progress: bool = True,
    log=None,
    ptz_features: dict | None = None,
    success_fn=None,
    until_epoch: float | None = None,
) -> dict:
    """Train ``policy`` on exploration data with cross-entropy on sub-trajectories until validation stops
    improving (``PolicyTrainConfig``: patience, time cap, epochs); keep the best on val (:class:`PolicyRun`).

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
    success_fn : callable(policy) -> {'success': float in [0, 1], ...details}, required with
        ``config.success`` (the stop rule on validation success; see ``PolicyTrainConfig``).
    until_epoch : pause at the first validation at or past this epoch (the state is saved without a stop
        reason, ``stopped`` is 'paused'; calling again without it goes on from there), e.g. a budgeted choice
        whose winner trains on.

    With ``config.search`` (``ptzlab.navigation.search_pairs.SearchSettings`` fields) that share of every batch are
    search pairs: sub-trajectories of the same split whose goal frame is certified out of view, labelled
    with the search action (:mod:`ptzlab.navigation.search_pairs`); the validation loss includes the validation
    split's own certified search pairs. Without it, training is the paper's recipe, step for step.

    Returns
    -------
    dict with ``history`` (per validation: epoch (float), step, train_loss, val_loss, val_acc),
    ``best_index`` (1-based position of the best validation in ``history``), ``best_epoch`` (its epoch;
    with ``val_every=1`` also its position), ``best_step``, ``best_val_loss``, ``best_val_acc``,
    ``best_val_success`` (the smoothed validation success of the kept weights; None without
    ``config.success``, whose history entries also have ``val_success``, ``val_success_mean`` (the smoothed
    one) and ``val_success_detail``), ``train_seconds`` (this call plus resumed time), ``steps``,
    ``epochs_done`` (float) and ``stopped`` ('plateau', 'success_plateau', 'max_seconds', 'epochs' or
    'paused'). The policy ends with the weights of the best validation, in
    eval mode.

    Lesson 5 §2.
    """
    config.validate()
    if not isinstance(policy, NavigationPolicy):
        raise ValueError(
            f"train_policy needs a PTZPolicy or EndToEndPolicy, got {type(policy).__name__}"
        )
    for split in ("train", "val"):
        if split not in data:
            raise ValueError(f"data must have a '{split}' split, got keys {sorted(data)}")
    device = torch.device(device) if device is not None else default_device()
    policy.to(device)
    train, val = SequenceData(data["train"], device), SequenceData(data["val"], device)
    if train.side != policy.crop_size:
        raise ValueError(f"frames are {train.side} px but the policy expects {policy.crop_size} px")
    feats = _features(policy, train, val, config.max_len, ptz_features, device, progress)
    run = PolicyRun(
        policy,
        train,
        val,
        feats,
        config,
        checkpoint,
        search=search_pools(policy, train, val, config),
        success_fn=success_fn,
    )
    if checkpoint is not None and Path(checkpoint).is_file():
        run.resume_from(checkpoint)
    if progress:
        run.show_progress(
            f"policy L={config.max_len}",
            run.periods,
            unit="it",
            initial=math.ceil(run.step / run.period),
        )
    run.start_clock()
    try:
        run.fit(log, until_epoch)
    finally:
        run.close()
    return run.finish(device)
