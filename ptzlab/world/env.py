"""A gymnasium-style environment of the room world (gymnasium itself is not a dependency).

``RoomEnv`` follows gymnasium's API: ``reset(seed=None, options=None) -> (obs, info)`` and
``step(action) -> (obs, reward, terminated, truncated, info)``, with ``action_space`` a :class:`Discrete`
(4) and ``observation_space`` a :class:`Box` of uint8 (S, S, 3) images. ``terminated`` is True when the agent
chose ``stop``; ``truncated`` when ``max_steps`` actions have been taken. Stepping a finished episode
without ``reset`` raises RuntimeError. The reward is always 0.0: goals and success belong to
``ptzlab.navigation``; this env only moves the agent and renders what it sees.

``info``: ``pose`` float64 (3,) (x, y, heading) metres / radians CCW, ``room`` str, ``collided`` bool,
``step`` int (actions taken this episode).

``BatchRoomEnv`` holds many agents (in one or several rooms), steps them all with one call and renders
all their views with one renderer call per room.
"""
from __future__ import annotations

import numpy as np

from ptzlab.world.physics import ACTIONS, STOP, Physics, validate_action
from ptzlab.world.render import check_image_size, render_views
from ptzlab.world.rooms import ROOM_IDS, get_layout

DEFAULT_MAX_STEPS = 500


class Discrete:
    """The integers {0, …, n-1} (gymnasium's ``Discrete``): ``n``, ``shape`` (), ``dtype`` int64."""

    def __init__(self, n: int, seed=None):
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        self.n = int(n)
        self.shape = ()
        self.dtype = np.dtype(np.int64)
        self.np_random = np.random.default_rng(seed)

    def seed(self, seed=None):
        """Reseed :meth:`sample`."""
        self.np_random = np.random.default_rng(seed)

    def sample(self) -> int:
        """A uniformly random element."""
        return int(self.np_random.integers(self.n))

    def contains(self, x) -> bool:
        """True for an integer (not bool) in [0, n)."""
        if isinstance(x, (bool, np.bool_)):
            return False
        try:
            return int(x) == x and 0 <= int(x) < self.n
        except (TypeError, ValueError):
            return False

    def __contains__(self, x):
        return self.contains(x)

    def __repr__(self):
        return f"Discrete({self.n})"


class Box:
    """An array space with elementwise bounds (gymnasium's ``Box``): ``low``, ``high``, ``shape``, ``dtype``."""

    def __init__(self, low, high, shape, dtype=np.uint8, seed=None):
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self.low = np.full(self.shape, low, self.dtype)
        self.high = np.full(self.shape, high, self.dtype)
        self.np_random = np.random.default_rng(seed)

    def sample(self) -> np.ndarray:
        """A uniformly random array of ``shape`` and ``dtype``."""
        if self.dtype.kind in "ui":
            return self.np_random.integers(self.low, self.high, endpoint=True, dtype=self.dtype)
        return self.np_random.uniform(self.low, self.high).astype(self.dtype)

    def contains(self, x) -> bool:
        """True for an array of this shape and dtype within the bounds."""
        x = np.asarray(x)
        return x.shape == self.shape and x.dtype == self.dtype and bool(np.all((x >= self.low) & (x <= self.high)))

    def __contains__(self, x):
        return self.contains(x)

    def __repr__(self):
        return f"Box({self.low.flat[0]}, {self.high.flat[0]}, {self.shape}, {self.dtype})"


def _check_room(room) -> str:
    if room not in ROOM_IDS:
        raise ValueError(f"unknown room {room!r}; expected one of {', '.join(ROOM_IDS)}")
    return room



class RoomEnv:
    """One agent in one room.

    Parameters
    ----------
    room : str
        'train-0'..'train-9' or 'test-0'..'test-4'.
    image_size : int
        Side S of the square uint8 (S, S, 3) observations.
    seed : int or None
        Seeds start poses (and ``action_space.sample``) until ``reset(seed=...)`` reseeds.
    max_steps : int
        Episode length after which ``truncated`` is True.
    """

    metadata = {"render_modes": ["rgb_array"]}
    actions = ACTIONS

    def __init__(self, room: str, image_size: int = 64, seed=None, max_steps: int = DEFAULT_MAX_STEPS):
        self.room = _check_room(room)
        self.image_size = check_image_size(image_size, "image_size")
        if int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        self.max_steps = int(max_steps)
        self.layout = get_layout(room)
        self.physics = Physics(self.layout)
        self.action_space = Discrete(4, seed=seed)
        self.observation_space = Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)
        self.render_mode = "rgb_array"
        self._rng = np.random.default_rng(seed)
        self._pose = None
        self._obs = None
        self._steps = 0
        self._done = False
        self._collided = False

    @property
    def pose(self) -> np.ndarray:
        """Current pose float64 (3,), or RuntimeError before the first reset."""
        if self._pose is None:
            raise RuntimeError("call reset() before using the environment")
        return self._pose.copy()

    def _info(self) -> dict:
        return {"pose": self._pose.copy(), "room": self.room, "collided": bool(self._collided), "step": self._steps}

    def _observe(self) -> np.ndarray:
        self._obs = render_views(self.layout, self._pose[None], self.image_size)[0]
        return self._obs.copy()

    def reset(self, seed=None, options=None):
        """Start an episode at a random free pose (or ``options={'pose': (x, y, heading)}``).

        Returns
        -------
        obs : uint8 (S, S, 3)
        info : dict
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.action_space.seed(seed)
        options = options or {}
        unknown = set(options) - {"pose"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; supported: 'pose'")
        if options.get("pose") is not None:
            pose = self.physics.check_pose(options["pose"])
        else:
            pose = self.layout.sample_free_poses(1, self._rng)[0]
        self._pose = pose
        self._steps = 0
        self._done = False
        self._collided = False
        return self._observe(), self._info()

    def set_pose(self, pose) -> np.ndarray:
        """Place the agent at ``pose`` (x, y, heading) without ending the episode; returns the new view.

        Raises ValueError for a pose inside (or touching) a wall or obstacle.
        """
        self._pose = self.physics.check_pose(pose)
        self._collided = False
        return self._observe()

    def step(self, action):
        """Take one action (0 stop, 1 forward 0.3 m, 2 turn_left 20°, 3 turn_right 20°).

        Returns
        -------
        obs : uint8 (S, S, 3)
        reward : float (always 0.0)
        terminated : bool, the agent chose stop
        truncated : bool, ``max_steps`` reached
        info : dict with pose, room, collided, step
        """
        action = validate_action(action)
        if self._pose is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has ended (stop chosen or max_steps reached); call reset() first")
        self._pose, self._collided = self.physics.move(self._pose, action)
        self._steps += 1
        terminated = action == STOP
        truncated = (not terminated) and self._steps >= self.max_steps
        self._done = terminated or truncated
        return self._observe(), 0.0, terminated, truncated, self._info()

    def render(self) -> np.ndarray:
        """The current view, uint8 (S, S, 3) (``render_mode='rgb_array'``)."""
        if self._obs is None:
            raise RuntimeError("call reset() before render()")
        return self._obs.copy()

    def close(self):
        """Nothing to release (kept for the gymnasium API)."""


def make_env(room: str, image_size: int = 64, seed=None, max_steps: int = DEFAULT_MAX_STEPS) -> RoomEnv:
    """The entry point: a :class:`RoomEnv` in ``room`` rendering ``image_size``² views."""
    return RoomEnv(room, image_size=image_size, seed=seed, max_steps=max_steps)


class BatchRoomEnv:
    """Many agents stepped and rendered together.

    Parameters
    ----------
    rooms : str or sequence of str
        A room id for all agents, or one room id per agent (cycled to ``n`` when ``n`` is given).
    image_size : int
    n : int or None
        Number of agents (default: ``len(rooms)``, or 1 for a single room id).
    seed : int or None
    max_steps : int

    Notes
    -----
    ``step(actions)`` takes int (n,) actions and returns ``obs`` uint8 (n, S, S, 3), ``reward`` float32 (n,),
    ``terminated`` / ``truncated`` bool (n,), and ``info`` with ``pose`` float64 (n, 3), ``room`` list,
    ``collided`` bool (n,), ``step`` int64 (n,). Agents whose episode ended must be reset
    (``reset(options={'indices': [...]})`` resets only those) before they are stepped again; stepping them
    raises RuntimeError.
    """

    def __init__(self, rooms, image_size: int = 64, n=None, seed=None, max_steps: int = DEFAULT_MAX_STEPS):
        rooms = [rooms] if isinstance(rooms, str) else list(rooms)
        if not rooms:
            raise ValueError("rooms must name at least one room")
        n = len(rooms) if n is None else int(n)
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.rooms = [_check_room(rooms[i % len(rooms)]) for i in range(n)]
        self.n = n
        self.image_size = check_image_size(image_size, "image_size")
        self.max_steps = int(max_steps)
        self.layouts = {r: get_layout(r) for r in set(self.rooms)}
        self.physics = {r: Physics(self.layouts[r]) for r in self.layouts}
        self._groups = {r: np.flatnonzero(np.array(self.rooms) == r) for r in self.layouts}
        self.action_space = Discrete(4, seed=seed)
        self.observation_space = Box(0, 255, (n, self.image_size, self.image_size, 3), np.uint8)
        self._rng = np.random.default_rng(seed)
        self._poses = None
        self._steps = np.zeros(n, np.int64)
        self._done = np.zeros(n, bool)
        self._collided = np.zeros(n, bool)

    def _observe(self) -> np.ndarray:
        out = np.empty((self.n, self.image_size, self.image_size, 3), np.uint8)
        for room, idx in self._groups.items():
            out[idx] = render_views(self.layouts[room], self._poses[idx], self.image_size)
        return out

    def _info(self) -> dict:
        return {"pose": self._poses.copy(), "room": list(self.rooms), "collided": self._collided.copy(),
                "step": self._steps.copy()}

    def reset(self, seed=None, options=None):
        """Reset all agents (or ``options['indices']``) to random free poses (or ``options['poses']`` (k, 3))."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.action_space.seed(seed)
        options = options or {}
        unknown = set(options) - {"indices", "poses"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; supported: 'indices', 'poses'")
        indices = np.arange(self.n) if options.get("indices") is None else np.asarray(options["indices"], np.int64)
        if self._poses is None:
            if len(indices) != self.n:
                raise RuntimeError("the first reset() must reset all agents")
            self._poses = np.zeros((self.n, 3))
        if indices.size and (indices.min() < 0 or indices.max() >= self.n):
            raise ValueError(f"indices must lie in [0, {self.n}), got {indices}")
        given = options.get("poses")
        if given is not None:
            given = np.asarray(given, np.float64)
            if given.shape != (len(indices), 3):
                raise ValueError(f"poses must have shape ({len(indices)}, 3), got {given.shape}")
        for k, i in enumerate(indices):
            room = self.rooms[i]
            if given is not None:
                self._poses[i] = self.physics[room].check_pose(given[k])
            else:
                self._poses[i] = self.layouts[room].sample_free_poses(1, self._rng)[0]
        self._steps[indices] = 0
        self._done[indices] = False
        self._collided[indices] = False
        return self._observe(), self._info()

    def step(self, actions):
        """Step every agent with ``actions`` int (n,); see the class notes for the returned arrays."""
        if self._poses is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.n,):
            raise ValueError(f"actions must have shape ({self.n},), got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer) or actions.min() < 0 or actions.max() > 3:
            raise ValueError(f"actions must be integers in Discrete(4), got {np.unique(actions)}")
        if self._done.any():
            raise RuntimeError(f"agents {np.flatnonzero(self._done).tolist()} have ended their episodes; "
                               "reset them with reset(options={'indices': [...]}) first")
        for room, idx in self._groups.items():
            self._poses[idx], self._collided[idx] = self.physics[room].move_batch(self._poses[idx], actions[idx])
        self._steps += 1
        terminated = actions == STOP
        truncated = ~terminated & (self._steps >= self.max_steps)
        self._done = terminated | truncated
        return self._observe(), np.zeros(self.n, np.float32), terminated, truncated, self._info()

    def close(self):
        """Nothing to release."""
