"""The 'rooms' PTZ domain: static first-person views at random free poses of the training or test rooms
(:func:`views_of_layouts` does it for any layouts, e.g. the noise rooms of ``ptzlab.world.noise_rooms``)."""

from __future__ import annotations

import numpy as np

from ptzlab.world.render import render_views
from ptzlab.world.rooms import get_layout, rooms_of_split


def room_views(split: str, count: int, size: int, seed: int = 0) -> np.ndarray:
    """Static first-person views at uniformly random free poses.

    Views are spread evenly over the rooms of the split (10 training rooms for ``'train'``, 5 held-out test
    rooms with unseen textures for ``'test'``) and returned in a seeded random order.

    Parameters
    ----------
    split : {'train', 'test'}
    count : int (>= 0)
    size : int, image side S (>= 8; 2C = 128 for the classroom preset)
    seed : int

    Returns
    -------
    numpy.ndarray
        uint8 (count, size, size, 3); same arguments, same bytes.

    Lesson 4.
    """
    rooms = rooms_of_split(split)
    return views_of_layouts(
        [get_layout(r) for r in rooms],
        count,
        size,
        np.random.default_rng([int(seed), 0 if split == "train" else 1]),
    )


def views_of_layouts(layouts, count: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` views spread evenly over ``layouts`` at uniformly random free poses, in a random order.

    Lesson 4.
    """
    if isinstance(count, bool) or int(count) != count or count < 0:
        raise ValueError(f"count must be an integer >= 0, got {count!r}")
    count = int(count)
    assignment = rng.permutation(np.arange(count) % len(layouts))
    out = np.empty((count, int(size), int(size), 3), np.uint8)
    for index, layout in enumerate(layouts):
        where = np.flatnonzero(assignment == index)
        if len(where) == 0:
            continue
        poses = layout.sample_free_poses(len(where), rng)
        out[where] = render_views(layout, poses, size)
    return out
