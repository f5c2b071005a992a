"""Lesson 1 (notebook 01): the noise images the PTZ encoder trains on — fractal/Perlin, Gaussian,
spectral, tiled and dead-leaves generators (fields), drawn shapes (drawn) and their argument checks
(checks).

Every public name of the submodules is importable from here (``from ptzlab.noise import NAME``); the
submodule loads on first use, so importing one piece never loads the rest (torch, pymunk).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "KINDS": "checks",
    "PAPER_PERIODS": "checks",
    "PAPER_OCTAVES": "checks",
    "MODES": "checks",
    "MAX_SIZE": "checks",
    "check_int": "checks",
    "check_common": "checks",
    "int_choices": "checks",
    "check_mode": "checks",
    "check_periods": "checks",
    "image_rng": "checks",
    "STREAM": "checks",
    "SHAPE_SETTINGS": "drawn",
    "SHAPE_TYPES": "drawn",
    "shapes": "drawn",
    "dead_leaves_radii": "drawn",
    "dead_leaves": "drawn",
    "gaussian": "fields",
    "perlin": "fields",
    "fractal": "fields",
    "spectral": "fields",
    "generate": "fields",
    "SPECTRAL_ALPHA_MAX": "fields",
    "neighbour_correlation": "fields",
    "radial_power_spectrum": "fields",
    "tiled": "fields",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.noise.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.noise' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
