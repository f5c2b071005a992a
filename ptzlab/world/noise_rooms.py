"""Noise rooms: layouts of the room world whose every surface carries generated noise, and nothing else.

A noise room is a layout of :func:`ptzlab.world.rooms.generate_layout` (the same home-scale floor plans,
doorways and furniture as the fixed rooms) drawn with a seed of its own, never one of the ten training or
five test layouts' seeds. Its wall and obstacle textures (6 per room), its floor and its ceiling are
``ptzlab.noise.fields`` images (:data:`ptzlab.world.textures.NOISE_TEXTURE_KINDS`: Perlin, fractal, shapes) named
``'noise/<kind>/<seed>'`` (:func:`ptzlab.world.textures.noise_texture_name`): no photo, no texture file, no
hand-drawn pattern. :func:`check_noise_only` is the guard: it refuses a layout any of whose textures is
not generated noise, or whose pixels differ from what the generator makes for that name.

Room ids: ``'noise-train-<i>'`` (what an encoder trains on) and ``'noise-val-<i>'`` (held out, for
choosing settings); :func:`noise_layout` builds one (cached), :func:`noise_room_views` renders views.
"""

from __future__ import annotations

import dataclasses
import functools
import zlib

import numpy as np

from ptzlab.world import textures as tex
from ptzlab.world.rooms import ROOM_IDS, Layout, generate_layout
from ptzlab.world.views import views_of_layouts

NOISE_SPLITS = ("train", "val")
WALL_TEXTURES_PER_ROOM = 8
"""Noise textures drawn per room for walls and obstacles (the layout generator uses up to 6 of them)."""


class NotNoiseError(ValueError):
    """A layout that should carry only generated noise has another texture. Lesson 3 §4."""


def noise_room_ids(split: str, count: int) -> tuple[str, ...]:
    """``('noise-<split>-0', ..., 'noise-<split>-<count-1>')`` for split 'train' or 'val'.

    Lesson 3 §4.
    """
    if split not in NOISE_SPLITS:
        raise ValueError(f"noise room split must be one of {NOISE_SPLITS}, got {split!r}")
    if isinstance(count, bool) or int(count) != count or count < 1:
        raise ValueError(f"noise room count must be an integer >= 1, got {count!r}")
    return tuple(f"noise-{split}-{i}" for i in range(int(count)))


def layout_seed(room_id: str) -> int:
    """The layout seed of a noise room: CRC-32 of its id with a salt, never a fixed room's seed.

    Lesson 3 §4.
    """
    seed = zlib.crc32(("noise-rooms/" + room_id).encode())
    fixed = {zlib.crc32(r.encode()) for r in ROOM_IDS}
    if seed in fixed:  # never happens for the ids above; a guard against a future id scheme
        raise ValueError(f"noise room {room_id!r} would share a seed with a fixed room")
    return seed


def _texture_names(seed: int, count: int) -> list[str]:
    """``count`` noise texture names, kinds cycling through the noise mix, seeds drawn from ``seed``."""
    rng = np.random.default_rng([seed, 1])
    kinds = rng.permutation(np.resize(np.array(tex.NOISE_TEXTURE_KINDS), count))
    seeds = rng.integers(0, 2**31 - 1, count)
    return [tex.noise_texture_name(str(k), int(s)) for k, s in zip(kinds, seeds)]


@functools.cache
def noise_layout(room_id: str) -> Layout:
    """The noise room ``room_id`` ('noise-train-<i>' or 'noise-val-<i>'), checked by :func:`check_noise_only`.

    Returns
    -------
    Layout
        Walls, obstacles, floor and ceiling textured with ``ptzlab.noise.fields`` images only.

    Lesson 3 §4.
    """
    parts = room_id.split("-") if isinstance(room_id, str) else []
    if (
        len(parts) != 3
        or parts[0] != "noise"
        or parts[1] not in NOISE_SPLITS
        or not parts[2].isdigit()
    ):
        raise ValueError(
            f"noise room id must be 'noise-train-<i>' or 'noise-val-<i>', got {room_id!r}"
        )
    seed = layout_seed(room_id)
    names = _texture_names(seed, WALL_TEXTURES_PER_ROOM + 2)
    walls, floor, ceiling = names[:-2], names[-2], names[-1]
    layout = dataclasses.replace(
        generate_layout(room_id, seed, walls, floor), ceiling_texture=ceiling
    )
    check_noise_only(layout)
    return layout


def texture_provenance(layout: Layout) -> dict:
    """Where each texture of ``layout`` comes from: ``{name: 'noise:<kind>:seed=<s>' or 'not noise'}``
    over its wall/obstacle textures, floor and ceiling. Lesson 3 §4."""
    names = [str(n) for n in layout.texture_names] + [
        str(layout.floor_texture),
        str(layout.ceiling_texture),
    ]
    out = {}
    for name in names:
        parsed = tex.parse_noise_texture(name)
        out[name] = "not noise" if parsed is None else f"noise:{parsed[0]}:seed={parsed[1]}"
    return out


def check_noise_only(layout: Layout) -> None:
    """The guard: NotNoiseError unless every texture of ``layout`` is generated noise.

    Every wall and obstacle texture name, the floor's and the ceiling's must be a noise texture name
    (``'noise/<kind>/<seed>'``), and every wall texture's pixels must equal what ``ptzlab.noise.fields`` makes for
    that name (a photo or a file's pixels behind a noise name are refused too). The floor and ceiling are
    loaded by name at render time, so their names suffice.

    Lesson 3 §4.
    """
    if not isinstance(layout, Layout):
        raise NotNoiseError(f"expected a ptzlab.world.rooms.Layout, got {type(layout).__name__}")
    refused = [n for n, where in texture_provenance(layout).items() if where == "not noise"]
    if refused:
        raise NotNoiseError(
            f"layout {layout.room_id!r} has textures that are not generated noise: {refused}"
        )
    if len(layout.textures) != len(layout.texture_names):
        raise NotNoiseError(
            f"layout {layout.room_id!r}: {len(layout.textures)} textures for "
            f"{len(layout.texture_names)} names"
        )
    for name, pixels in zip(layout.texture_names, layout.textures):
        made = tex.noise_texture(name, int(np.asarray(pixels).shape[0]))
        if np.asarray(pixels).shape != made.shape or not np.array_equal(pixels, made):
            raise NotNoiseError(
                f"layout {layout.room_id!r}: the pixels of texture {name!r} are not what "
                "ptzlab.noise.fields generates for it"
            )


def noise_room_views(count: int, size: int, seed: int = 0, rooms: int = 40) -> np.ndarray:
    """Static first-person views at random free poses of the noise rooms 'noise-train-0' .. (``rooms`` of
    them), every texture generated noise (checked by ``ptzlab.world.noise_rooms.check_noise_only``).

    Returns
    -------
    numpy.ndarray
        uint8 (count, size, size, 3); same arguments, same bytes.

    Lesson 3 §4.
    """
    layouts = [noise_layout(r) for r in noise_room_ids("train", rooms)]
    return views_of_layouts(layouts, count, size, np.random.default_rng([int(seed), 2]))
