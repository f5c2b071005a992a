"""The two scales of ``docs/protocol.md``, one code path: ``classroom`` (2 CPU cores, minutes) and ``paper`` (a GPU).

A :class:`Preset` is passed around as an object; :func:`get_preset` turns a command line's ``--preset``
name into one. The classroom preset's width and batch are Table 1's recipe (``ptzlab.table1.RECIPE``) and
the defaults of ``ptzlab.train.TrainConfig``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Preset:
    """Sizes that travel together. ``image_size`` = 2 * ``crop_size``; tolerance scales as C/128 * 10 px."""

    name: str
    image_size: int  # side of the source images (2C)
    crop_size: int  # C: side of the current/goal views fed to the encoder
    width: int  # ResNet-18 base width (64 = the paper's)
    batch_size: int

    @property
    def tolerance_px(self) -> float:
        """Non-overlap success radius in pixels: 10 px at C=128, scaled by C/128."""
        return 10.0 * self.crop_size / 128.0

    def as_dict(self) -> dict:
        return asdict(self)


CLASSROOM = Preset("classroom", image_size=128, crop_size=64, width=16, batch_size=64)
PAPER = Preset("paper", image_size=256, crop_size=128, width=64, batch_size=512)
PRESETS = {preset.name: preset for preset in (CLASSROOM, PAPER)}


def get_preset(name: str) -> Preset:
    """Look up a preset by name (at a command line's edge); a ValueError lists the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None
