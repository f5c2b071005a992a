"""Drive the agent by hand: forward / turn-left / turn-right / reset buttons that step a room environment and
refresh the first-person view, the top-down map and the Meshcat 3D pose.

The logic lives in plain functions so it can be tested (widget callbacks never fire under nbval):
:func:`start_drive` resets an environment into a :class:`DriveState`, :func:`drive_step` applies one action
and returns the next state, and :func:`render_panels` turns a state into the PNG images the widget shows.
:class:`DriveWidget` only wires buttons to those functions. It drives an environment of its own (a copy of
the one it is given), so cells that move the notebook's environment afterwards leave it working, and an error
from a press is shown in its status line instead of vanishing into the kernel's log.

Actions (``ptzlab.world``'s order): 0 ``stop``, 1 ``forward`` (0.3 m), 2 ``turn_left`` (20 deg),
3 ``turn_right`` (20 deg); :func:`drive_step` also accepts the names, ``'left'``/``'right'`` and ``'reset'``.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np

from ptzlab.viz.meshcat_embed import new_scene_id, update_html
from ptzlab.viz.meshcat_view import RoomScene
from ptzlab.viz.static_widget import SnapshotBox, fit_image, wrap_row
from ptzlab.viz.topdown import plot_topdown
from ptzlab.world.actions import ACTIONS

#: The Meshcat scene's nodes a press moves (all a press sends to an embedded viewer).
MOVING_NODES = ("ptzlab/agent", "ptzlab/path")
_ALIASES = {"left": "turn_left", "right": "turn_right"}


@dataclass(frozen=True)
class DriveState:
    """Where a hand-driven episode stands.

    Attributes
    ----------
    env : RoomEnv-like
        The environment being driven (``reset``, ``step``, ``pose``, ``layout``).
    obs : numpy.ndarray
        uint8 (S, S, 3): the current first-person view.
    pose : numpy.ndarray
        float64 (3,): ``(x, y, heading)`` in metres / radians (CCW).
    trajectory : numpy.ndarray
        float64 (T, 3): every pose since the last reset, the current one last (T = steps + 1).
    steps : int
        Actions taken since the last reset.
    collisions : int
        How many of them were blocked by a wall or obstacle.
    collided : bool
        Whether the last action was blocked.
    done : bool
        The episode ended (``stop`` chosen or the step limit reached); only ``'reset'`` is allowed next.
    last_action : str or None
        Name of the last action (``'reset'`` right after a reset).

    Lesson 4 §3.
    """

    env: object = field(repr=False)
    obs: np.ndarray = field(repr=False)
    pose: np.ndarray
    trajectory: np.ndarray = field(repr=False)
    steps: int = 0
    collisions: int = 0
    collided: bool = False
    done: bool = False
    last_action: str | None = None

    @property
    def message(self) -> str:
        """One line for a status bar, e.g. ``'forward: x=1.20 m, y=2.00 m, heading=20 deg (blocked)'``."""
        x, y, h = self.pose
        text = (
            f"{self.last_action}: x={x:.2f} m, y={y:.2f} m, heading={np.degrees(h):.0f} deg, "
            f"step {self.steps}, collisions {self.collisions}"
        )
        if self.collided:
            text += " (blocked by a wall)"
        if self.done:
            text += " -- episode over, press reset"
        return text


def parse_action(action) -> int | str:
    """An action index in {0, 1, 2, 3}, or ``'reset'``; ValueError for anything else.

    Accepts ints (and NumPy integers) 0-3, the names in :data:`ACTIONS`, ``'left'``, ``'right'`` and
    ``'reset'`` (case-insensitive).

    Lesson 4 §3.
    """
    if isinstance(action, str):
        name = _ALIASES.get(action.strip().lower(), action.strip().lower())
        if name == "reset":
            return "reset"
        if name in ACTIONS:
            return ACTIONS.index(name)
        raise ValueError(
            f"unknown action {action!r}; expected one of {ACTIONS + ('left', 'right', 'reset')}"
        )
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"action must be an int in 0..3 or an action name, got {action!r}")
    if not 0 <= int(action) <= 3:
        raise ValueError(
            f"action index must be in 0..3 (stop, forward, turn_left, turn_right), got {action}"
        )
    return int(action)


def start_drive(env, seed=None, pose=None) -> DriveState:
    """Reset ``env`` and return the first state.

    Parameters
    ----------
    env : RoomEnv-like
        ``reset(seed=..., options=...) -> (obs, info)`` with ``info['pose']``.
    seed : int or None
        Passed to ``env.reset`` (fixes the random start pose).
    pose : array-like of 3 floats or None
        Start here instead of at a random free pose (ValueError from the env if it is inside a wall).

    Lesson 4 §3.
    """
    options = None if pose is None else {"pose": np.asarray(pose, dtype=float)}
    obs, info = env.reset(seed=seed, options=options)
    p = np.asarray(info["pose"], dtype=float).copy()
    return DriveState(
        env=env, obs=np.asarray(obs), pose=p, trajectory=p[None].copy(), last_action="reset"
    )


def drive_step(state: DriveState, action) -> DriveState:
    """Apply one action to the state's environment and return the next state.

    Parameters
    ----------
    state : DriveState
        The latest state for its environment (an older one is refused: the env has moved on).
    action : int or str
        0-3, an action name, ``'left'``/``'right'``, or ``'reset'`` (a new episode from a random pose).

    Returns
    -------
    DriveState
        ``trajectory`` grows by one pose (reset starts a new one); ``collisions`` counts blocked moves.

    Raises
    ------
    ValueError
        Unknown action, or ``state`` is stale (the env's pose is no longer ``state.pose``).
    RuntimeError
        A move after the episode ended; press reset first.

    Lesson 4 §3.
    """
    if not isinstance(state, DriveState):
        raise ValueError(
            f"state must be a DriveState from start_drive/drive_step, got {type(state).__name__}"
        )
    parsed = parse_action(action)
    if parsed == "reset":
        return start_drive(state.env)
    if state.done:
        raise RuntimeError("the episode has ended; drive_step(state, 'reset') starts a new one")
    current = np.asarray(state.env.pose, dtype=float)
    if not np.allclose(current, state.pose):
        raise ValueError(
            f"stale state: the environment is at {current.round(3).tolist()} but the state says "
            f"{state.pose.round(3).tolist()}; use the state returned by the last drive_step"
        )
    obs, _, terminated, truncated, info = state.env.step(parsed)
    pose = np.asarray(info["pose"], dtype=float).copy()
    collided = bool(info.get("collided", False))
    return DriveState(
        env=state.env,
        obs=np.asarray(obs),
        pose=pose,
        trajectory=np.vstack([state.trajectory, pose[None]]),
        steps=state.steps + 1,
        collisions=state.collisions + int(collided),
        collided=collided,
        done=bool(terminated or truncated),
        last_action=ACTIONS[parsed],
    )


def image_png(image: np.ndarray, scale: int = 4) -> bytes:
    """PNG bytes of a uint8 (H, W, 3) image enlarged ``scale`` times with nearest-neighbour pixels.

    Lesson 4 §3.
    """
    from PIL import Image

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
    if int(scale) < 1:
        raise ValueError(f"scale must be an integer >= 1, got {scale!r}")
    big = np.repeat(np.repeat(img, int(scale), axis=0), int(scale), axis=1)
    buffer = io.BytesIO()
    Image.fromarray(big).save(buffer, format="PNG")
    return buffer.getvalue()


def map_png(state: DriveState, size_inches: float = 4.0, dpi: int = 80) -> bytes:
    """PNG bytes of the top-down map: the room, the agent and its view cone, the path since reset.

    Lesson 4 §3.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size_inches, size_inches), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    plot_topdown(state.env.layout, pose=state.pose, trajectory=state.trajectory, ax=ax)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def render_panels(state: DriveState, view_scale: int = 4) -> dict:
    """What the widget shows for ``state``: ``{'view': PNG bytes, 'map': PNG bytes, 'status': str}``.

    Lesson 4 §3.
    """
    return {
        "view": image_png(state.obs, view_scale),
        "map": map_png(state),
        "status": state.message,
    }


def own_env(env):
    """A fresh environment for a widget to drive: the room, view size and step limit of ``env``.

    Parameters
    ----------
    env : RoomEnv or str
        An environment of ``ptzlab.world`` (``room``, ``image_size`` and ``max_steps`` are read), or a
        room name such as ``'train-0'`` (64 px views, the default step limit).

    Returns
    -------
    RoomEnv
        Not yet reset; nothing the caller does to ``env`` afterwards moves it.

    Lesson 4 §3.
    """
    # lazy: pymunk (through ptzlab.world.env); ptzlab.viz.drive_widget stays pymunk-free to import
    from ptzlab.world import make_env

    if isinstance(env, str):
        return make_env(env)
    missing = [name for name in ("room", "image_size", "max_steps") if not hasattr(env, name)]
    if missing:
        raise ValueError(
            f"env must be a room environment of ptzlab.world (or a room name); "
            f"{type(env).__name__} has no {', '.join(missing)}"
        )
    return make_env(env.room, image_size=env.image_size, max_steps=env.max_steps)


class DriveWidget:
    """Buttons that drive an agent, with its first-person view, the top-down map and a Meshcat view.

    Parameters
    ----------
    env : RoomEnv or str
        The room to drive in, e.g. ``ptzlab.world.make_env('train-0')`` or ``'train-0'``. The widget drives
        its own environment (:func:`own_env`: the same room, view size and step limit) and never moves
        ``env``: cells that step or reset ``env`` later do not disturb the buttons.
    seed : int or None
        Start pose seed for the first reset.
    meshcat : {'static', 'live', None}
        'static' embeds the Meshcat scene once as a self-contained page (~0.9 MB; works anywhere, saved
        notebooks and static HTML included) and after each press sends it only the agent's pose and path
        (:func:`ptzlab.viz.meshcat_embed.update_html`: about 2 kB, 16 bytes more per step of the path), so
        a press adds kilobytes to the notebook, not another 0.9 MB embed; 'live' shows the viewer served by the
        local Meshcat server (the browser must run on this machine); None leaves the 3D view out.
    view_scale : int
        Enlargement of the first-person view.

    Notes
    -----
    Display it as the last expression of a cell (``DriveWidget(env)``) or with ``display(w.widget)``. The
    buttons and the status line sit above the first-person view and the map; the 3D view takes the column's
    full width below them, so the widget fits a notebook column of about 900 px. Every image is shown at
    its own aspect. The display also carries a static picture of the current view (a
    :class:`ptzlab.viz.static_widget.SnapshotBox`), shown wherever widgets are not live.

    The Meshcat server, if any, stops by itself when the widget is garbage-collected or the kernel exits
    (:class:`ptzlab.viz.meshcat_view.RoomScene`); a notebook needs no cleanup cell. :meth:`close` stops it
    at once (scripts). :meth:`press` is what each button calls; an error it meets (from the env, the
    action or the drawing) is shown in the status line, kept in :attr:`error`, and leaves the state as it was.

    Lesson 4 §3.
    """

    def __init__(self, env, seed=None, meshcat: str | None = "static", view_scale: int = 4):
        import ipywidgets as widgets

        if meshcat not in ("static", "live", None):
            raise ValueError(f"meshcat must be 'static', 'live' or None, got {meshcat!r}")
        self.mode = meshcat
        self.view_scale = int(view_scale)
        self.env = own_env(env)
        self.error: Exception | None = None
        self.state = start_drive(self.env, seed=seed)
        self.scene = None
        if meshcat is not None:
            self.scene = RoomScene(self.env.layout, pose=self.state.pose)
        self.view = widgets.Image(format="png")
        self.map = widgets.Image(format="png")
        self.status = widgets.Label()
        self.meshcat_view = widgets.HTML(layout=widgets.Layout(width="100%"))  # a line of its own
        self.meshcat_update = widgets.HTML(layout=widgets.Layout(width="0px", height="0px"))
        self.scene_id = new_scene_id()
        self.buttons = {}
        for action, label, icon in (
            ("turn_left", "left", "rotate-left"),
            ("forward", "forward", "arrow-up"),
            ("turn_right", "right", "rotate-right"),
            ("reset", "reset", "refresh"),
        ):
            button = widgets.Button(
                description=label, icon=icon, layout=widgets.Layout(width="110px")
            )
            button.on_click(lambda _button, a=action: self.press(a))
            self.buttons[action] = button
        panes = [self.view, self.map] + (
            [self.meshcat_view, self.meshcat_update] if self.scene is not None else []
        )
        self.widget = SnapshotBox(
            [wrap_row(list(self.buttons.values()), gap="2px"), self.status, wrap_row(panes)]
        )
        self.refresh()
        if self.mode == "live":
            self.meshcat_view.value = (
                f'<iframe src="{self.scene.url()}" style="width: 100%; height: 340px; '
                f'border: none"></iframe>'
            )
        elif self.mode == "static":  # embedded once; presses send only the update
            self.meshcat_view.value = self.scene.iframe_html(340, scene_id=self.scene_id)

    def press(self, action) -> DriveState:
        """Apply ``action`` (see :func:`drive_step`) and refresh every panel; returns the new state.

        Never raises: a failure (an unknown action, a move after the episode ended, an environment error)
        is shown as ``'error: <Type>: <message>'`` in the status line and kept in :attr:`error` (None
        after a press that worked); the state stays as it was.
        """
        try:
            state = drive_step(self.state, action)
            self.state = state
            self.refresh()
        except Exception as err:  # a button callback's exception would only reach the kernel's log
            self.error = err
            self.status.value = f"error: {type(err).__name__}: {err}"
        else:
            self.error = None
        return self.state

    def refresh(self) -> None:
        """Redraw the panels from :attr:`state` (movement buttons are disabled once the episode is over)."""
        panels = render_panels(self.state, self.view_scale)
        fit_image(self.view, panels["view"])
        fit_image(self.map, panels["map"])
        self.status.value = panels["status"]
        for action, button in self.buttons.items():
            button.disabled = self.state.done and action != "reset"
        if self.scene is not None:
            self.scene.set_pose(self.state.pose)
            self.scene.set_path(self.state.trajectory)  # one pose after a reset: the old path goes
            if self.mode == "static":
                self.meshcat_update.value = update_html(
                    self.scene_id, self.scene.commands(MOVING_NODES)
                )

    def close(self) -> None:
        """Stop the Meshcat server (if any) and close the widgets now (a notebook can leave both to the
        kernel's exit)."""
        if self.scene is not None:
            self.scene.close()
        self.widget.close()

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)
