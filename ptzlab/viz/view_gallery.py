"""Galleries of first-person views: one row per room (training vs test textures), and episode filmstrips."""

from __future__ import annotations

import numpy as np

from ptzlab.world.actions import ACTIONS
from ptzlab.world.render import render_views
from ptzlab.world.rooms import get_layout, split_of

# the film strip's short labels: stop, forward, left, right
_SHORT_NAMES = tuple(name.removeprefix("turn_") for name in ACTIONS)


def room_gallery(rooms, per_room: int = 4, size: int = 64, seed: int = 0):
    """First-person views at random free poses, one row per room.

    Parameters
    ----------
    rooms : sequence of str
        Room ids, e.g. ``('train-0', 'train-1', 'test-0')``.
    per_room : int
        Views per row (>= 1).
    size : int
        Image side S in pixels (>= 8).
    seed : int
        Fixes the poses: same arguments, same pictures.

    Returns
    -------
    matplotlib.figure.Figure
        ``len(rooms)`` x ``per_room`` panels; each row is labelled with its room id and split.

    Lesson 4 §2.
    """
    import matplotlib.pyplot as plt

    rooms = list(rooms)
    if not rooms:
        raise ValueError("rooms must name at least one room")
    if isinstance(per_room, bool) or int(per_room) != per_room or per_room < 1:
        raise ValueError(f"per_room must be an integer >= 1, got {per_room!r}")
    per_room = int(per_room)
    fig, axes = plt.subplots(
        len(rooms), per_room, figsize=(1.6 * per_room, 1.7 * len(rooms)), squeeze=False
    )
    for row, room in enumerate(rooms):
        layout = get_layout(room)
        rng = np.random.default_rng([int(seed), row])
        views = render_views(layout, layout.sample_free_poses(per_room, rng), size)
        for col, ax in enumerate(axes[row]):
            ax.imshow(views[col])
            ax.set_xticks([])
            ax.set_yticks([])
        axes[row, 0].set_ylabel(f"{room}\n({split_of(room)})", fontsize=9)
    fig.tight_layout()
    return fig


def filmstrip(frames, actions=None, every: int = 1, max_frames: int = 10, title: str | None = None):
    """A row of frames from one episode, each titled with the action taken next.

    Parameters
    ----------
    frames : array-like
        uint8 (T, S, S, 3) views of one episode.
    actions : array-like or None
        int (T - 1,) action indices (0 stop, 1 forward, 2 turn_left, 3 turn_right); ``actions[t]`` leads
        from frame t to frame t + 1.
    every : int
        Show every ``every``-th frame (>= 1).
    max_frames : int
        At most this many panels (>= 1).
    title : str or None
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure

    Lesson 4 §6.
    """
    import matplotlib.pyplot as plt

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(
            f"frames must be uint8 (T, S, S, 3) with T >= 1, got {frames.dtype} {frames.shape}"
        )
    if int(every) < 1 or int(max_frames) < 1:
        raise ValueError(f"every and max_frames must be >= 1, got {every!r}, {max_frames!r}")
    if actions is not None:
        actions = np.asarray(actions)
        if actions.shape != (len(frames) - 1,):
            raise ValueError(
                f"actions must have shape ({len(frames) - 1},) for {len(frames)} frames, "
                f"got {actions.shape}"
            )
    shown = np.arange(0, len(frames), int(every))[: int(max_frames)]
    fig, axes = plt.subplots(1, len(shown), figsize=(1.5 * len(shown), 1.9), squeeze=False)
    for ax, t in zip(axes[0], shown):
        ax.imshow(frames[t])
        ax.set_xticks([])
        ax.set_yticks([])
        label = f"t={t}"
        if actions is not None and t < len(actions):
            label += f"\n{_SHORT_NAMES[int(actions[t])]}"
        ax.set_title(label, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
