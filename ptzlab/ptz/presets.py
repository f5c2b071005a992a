"""The two scales of ``docs/protocol.md``, one code path: ``classroom`` (2 CPU cores, minutes) and ``paper`` (a GPU).

A :class:`Preset` is passed around as an object, from the command line (``--preset``, turned into one by
:func:`get_preset` at the edge) through ``ptzlab.training.train``, ``ptzlab.paper.table1``, ``ptzlab.paper.fig4.driver`` and
``ptzlab.paper.reproduce``; results record its ``name``. The classroom preset's width and batch are Table 1's
recipe (``ptzlab.training.config.RECIPE``) and the defaults of ``ptzlab.training.train.TrainConfig``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    """Sizes that travel together. Lesson 2.

    Attributes
    ----------
    name : str
        'classroom' or 'paper' (what results record).
    crop_size : int
        C: side of the current/goal views fed to the encoder; the source images are 2C (``image_size``).
    width : int
        ResNet-18 base width (64 = the paper's).
    batch_size : int
        Crop pairs per optimizer step.
    """

    name: str
    crop_size: int
    width: int
    batch_size: int

    @property
    def image_size(self) -> int:
        """Side of the source images: 2C."""
        return 2 * self.crop_size

    @property
    def tolerance_px(self) -> float:
        """The no-overlap success radius at this crop size (:func:`ptzlab.ptz.metrics.tolerance_px`)."""
        from ptzlab.ptz.metrics import tolerance_px  # lazy: presets stay importable without torch

        return tolerance_px(self.crop_size)


CLASSROOM = Preset("classroom", crop_size=64, width=16, batch_size=64)
PAPER = Preset("paper", crop_size=128, width=64, batch_size=512)
PRESETS = {preset.name: preset for preset in (CLASSROOM, PAPER)}


def get_preset(name: str) -> Preset:
    """Look up a preset by name (at a command line's edge); a ValueError lists the known ones.

    Lesson 2.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None
