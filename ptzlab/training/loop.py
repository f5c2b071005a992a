"""What every trainer of the package shares: the plateau rule, the training clock, resumable checkpoints, progress.

Two trainers build on :class:`TrainingLoop`: :class:`ptzlab.training.train.TrainingRun` (PTZ encoders: crop pairs,
L1 loss, the curriculum) and :class:`ptzlab.navigation.training.PolicyRun` (navigation policies:
sub-trajectories, cross-entropy, early stopping). Each keeps only what differs - its data, its loss, the
settings a checkpoint must share to be resumed, the few counters of its own - and inherits the rest:

* :class:`Plateau`, the one rule for "the validation loss stopped improving": ``patience`` validations in a
  row without a relative gain of ``min_delta`` over the last loss that counted (the encoder's curriculum
  switches stage on it, a policy stops on it);
* the training clock (:meth:`TrainingLoop.start_clock`, :meth:`TrainingLoop.tick`);
* one checkpoint format (:meth:`TrainingLoop.state_dict`, :meth:`TrainingLoop.resume`,
  :func:`read_training_state`): ``format``, ``kind``, ``config``, ``model``, ``optimizer``, ``step``,
  ``seconds``, ``history``, ``plateau`` and the trainer's own entries, written atomically
  (:func:`ptzlab.base.checkpoints.save_atomic`), read with ``weights_only=True``;
* a text progress bar (:meth:`TrainingLoop.show_progress`).
"""

from __future__ import annotations

import signal
import time

from ptzlab.base.checkpoints import CheckpointError, load_checkpoint, save_atomic
from ptzlab.base.output_files import Interrupted
from ptzlab.base.progress import progress_bar

#: The entries every training-state checkpoint has (a trainer adds its own).
STATE_KEYS = ("config", "model", "optimizer", "step", "seconds", "history", "plateau")


class Plateau:
    """Plateau detection on a sequence of validation losses. Lesson 3.

    Parameters
    ----------
    patience : int >= 1, or None (or 0)
        How many validations in a row may bring no relative improvement of ``min_delta`` before
        ``should_stop`` turns True; None or 0 never stops.
    min_delta : float in [0, 1)
        The relative improvement that counts: ``loss < reference * (1 - min_delta)``, where the reference
        is the loss of the last validation that counted (the first always counts).

    Attributes
    ----------
    best : float
        The lowest loss so far (``update`` returns True when it is new: the weights to keep).
    reference : float
        The loss of the last validation that counted as an improvement.
    bad : int
        Validations in a row since then.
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
        """True once ``patience`` validations in a row brought no counted improvement."""
        return bool(self.patience) and self.bad >= self.patience

    def state(self) -> dict:
        """JSON-able state (for resumable checkpoints)."""
        return {"best": self.best, "reference": self.reference, "bad": self.bad}

    def load(self, state: dict) -> Plateau:
        """Restore ``state()``; returns self."""
        self.best, self.reference, self.bad = (
            float(state["best"]),
            float(state["reference"]),
            int(state["bad"]),
        )
        return self


def read_training_state(path, kind: str) -> dict:
    """A training-state checkpoint of ``kind`` with every entry of :data:`STATE_KEYS` and ``format``/``kind``.
    Lesson 3.

    Raises
    ------
    CheckpointError
        naming the file: missing, corrupt, of another kind, or without one of the entries (another
        trainer's or version's file).
    """
    state = load_checkpoint(path, kind=kind)
    missing = [key for key in STATE_KEYS if key not in state]
    if missing:
        raise CheckpointError(
            f"{path} is a {kind} checkpoint without {missing}: written by another version; "
            "delete it to start afresh"
        )
    return state


class TrainingLoop:
    """The state one training run shares with every other: model, optimizer, step, clock, history, plateau.
    Lesson 3.

    Parameters
    ----------
    model : torch.nn.Module
        What is trained (its :meth:`weights` go into the checkpoint).
    optimizer : torch.optim.Optimizer
    checkpoint : Path or None
        Where :meth:`save` writes the training state.
    patience, min_delta
        The :class:`Plateau` rule of the validation loss (attribute ``val_plateau``).

    Subclasses set ``kind`` (the checkpoint kind) and define :meth:`config_record` (the settings a
    checkpoint records and a resumed run must share); they may add entries to the checkpoint with
    :meth:`extra_state` / :meth:`load_extra_state` and choose what of the model is saved with
    :meth:`weights` / :meth:`load_weights`.
    """

    kind = "training_state"

    def __init__(
        self,
        model,
        optimizer,
        checkpoint=None,
        patience: int | None = None,
        min_delta: float = 0.01,
    ):
        self.model, self.optimizer, self.checkpoint = model, optimizer, checkpoint
        self.step, self.seconds = 0, 0.0
        self.history = {}
        self.val_plateau = Plateau(patience, min_delta)
        self.bar = None
        self._t_last = time.perf_counter()

    # --- the clock
    def start_clock(self) -> None:
        """Start (or restart after a pause) timing training; the time since the last tick is not counted."""
        self._t_last = time.perf_counter()

    def tick(self) -> None:
        """Add the time since the last tick (or start) to ``seconds``."""
        now = time.perf_counter()
        self.seconds += now - self._t_last
        self._t_last = now

    # --- progress
    def show_progress(
        self, desc: str, total: int | None, unit: str = "step", initial: int = 0
    ) -> None:
        """A text progress bar (:func:`ptzlab.base.progress.progress_bar`); ``advance`` moves it, ``close`` ends it."""
        self.bar = progress_bar(total=total, initial=initial, desc=desc, unit=unit)

    def advance(self, n: int = 1, **postfix) -> None:
        """Move the progress bar ``n`` units and show ``postfix`` (when there is a bar)."""
        if self.bar is not None:
            if n:
                self.bar.update(n)
            if postfix:
                self.bar.set_postfix(**postfix)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    # --- checkpoints
    def config_record(self) -> dict:  # pragma: no cover - every trainer defines it
        """The JSON-able settings recorded in the checkpoint."""
        raise NotImplementedError

    def weights(self) -> dict:
        """The tensors of the model that the checkpoint keeps (default: all of them)."""
        return self.model.state_dict()

    def load_weights(self, state: dict) -> None:
        self.model.load_state_dict(state)

    def extra_state(self) -> dict:
        """The trainer's own checkpoint entries (default none)."""
        return {}

    def load_extra_state(self, state: dict) -> None:
        """Restore the entries of :meth:`extra_state` from a checkpoint dict."""

    def state_dict(self) -> dict:
        """The whole training state: the shared entries (:data:`STATE_KEYS`) and the trainer's own."""
        return {
            "format": "ptzlab",
            "kind": self.kind,
            "config": self.config_record(),
            "model": {k: v.detach().cpu() for k, v in self.weights().items()},
            "optimizer": self.optimizer.state_dict(),
            "step": self.step,
            "seconds": self.seconds,
            "history": self.history,
            "plateau": self.val_plateau.state(),
            **self.extra_state(),
        }

    def save(self) -> None:
        """Write :meth:`state_dict` atomically to ``checkpoint`` (nothing without one)."""
        if self.checkpoint is not None:
            save_atomic(self.state_dict(), self.checkpoint)

    def interrupted(self, exc: KeyboardInterrupt) -> Interrupted:
        """After Ctrl-C or SIGTERM: save the state now (atomically: a second interrupt leaves the previous one)
        and return the :class:`~ptzlab.base.output_files.Interrupted` to raise, whose note says where the state is
        and that the same command resumes from it (``python -m ptzlab`` prints it, exit 130 / 143)."""
        signum = getattr(exc, "signum", signal.SIGINT)
        if self.checkpoint is None:
            return Interrupted(
                signum, f"stopped at step {self.step}; no training state is kept (no checkpoint)"
            )
        self.save()
        return Interrupted(
            signum,
            f"the training state at step {self.step} is saved in {str(self.checkpoint)!r}: "
            "the same command resumes from it",
        )

    def resume(self, state: dict) -> None:
        """Continue from a checkpoint dict (:func:`read_training_state`): weights, optimizer, counters."""
        self.load_weights(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.step, self.seconds = int(state["step"]), float(state["seconds"])
        self.history = state["history"]
        self.val_plateau.load(state["plateau"])
        self.load_extra_state(state)


def cpu_copy(tensors: dict) -> dict:
    """Detached CPU copies of a dict of tensors (weights to keep while training goes on).
    Lesson 3."""
    return {k: v.detach().clone().cpu() for k, v in tensors.items()}
