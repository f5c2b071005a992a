"""The two scales of ``docs/protocol.md``, one code path: ``classroom`` (2 CPU cores, minutes) and ``paper`` (a GPU)."""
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


PRESETS = {
    "classroom": Preset("classroom", image_size=128, crop_size=64, width=32, batch_size=128),
    "paper": Preset("paper", image_size=256, crop_size=128, width=64, batch_size=512),
}


def get_preset(name: str) -> Preset:
    """Look up a preset by name; a ValueError lists the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None
