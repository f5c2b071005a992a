"""The room world as gymnasium environments: one agent or a batch, with or without a goal.

Four classes, one stepping path (:meth:`BatchRoomEnv.step`, which moves agents with
:meth:`ptzlab.world.physics.Physics.move_batch`):

* :class:`BatchRoomEnv` — a ``gymnasium.vector.VectorEnv`` of ``num_envs`` agents in one or several rooms.
  All agents are moved with one physics call per room and their views rendered with one
  :func:`ptzlab.world.render.render_views` call per room.
* :class:`BatchGoalRoomEnv` — the same with a goal pose per agent (the navigation test's task).
* :class:`RoomEnv` — a ``gymnasium.Env`` with one agent (a :class:`BatchRoomEnv` of one inside).
* :class:`GoalRoomEnv` — a ``gymnasium.Env`` with one agent and a goal.

Actions (``Discrete(4)``): 0 stop, 1 forward 0.3 m, 2 turn_left 20°, 3 turn_right 20°. A pose is
(x, y, heading) float64 in metres / radians counter-clockwise; a heading outside [-π, π] is wrapped into
[-π, π) (one inside is kept exactly as given).

Observations (``obs_type``)
---------------------------
``'rgb'`` (default): the agent's view, uint8 (S, S, 3), S = ``image_size``. ``'pose'``: the true pose, float64
(3,), for code that needs no pixels (random exploration, the pose oracle); nothing is rendered while
stepping. The goal environments observe a ``Dict``: ``{'view', 'goal'}`` (current view and the view from the
goal pose, both uint8 (S, S, 3)) for ``'rgb'``, ``{'pose', 'goal'}`` (float64 (3,) each) for ``'pose'``.

Episodes
--------
Without a goal: ``terminated`` when the agent chose ``stop``, ``truncated`` after ``max_steps`` actions,
reward always 0.0. With a goal, the navigation task's rules (:mod:`ptzlab.world.task`): the *true* pose is
checked before each action — success when it lies within 0.5 m of the goal position with heading within
30° of the goal heading (:func:`ptzlab.world.task.reached_goal`). The action that reaches such a pose gets
reward 1.0 and ``terminated``; ``stop`` elsewhere ends the episode (``terminated``, reward 0.0, a failure);
after ``max_steps`` actions (default :data:`ptzlab.world.task.MAX_STEPS`, 50) the episode is ``truncated`` —
the pose after the last allowed action is not checked, since no action follows it. A start pose that already passes the check gives an episode that is over at
reset (``info['success']`` True).

``info`` (per agent; arrays over agents in the batched envs): ``pose`` float64 (3,), ``room`` str,
``collided`` bool (a blocked forward move), ``step`` int (actions taken this episode); the goal envs add
``goal`` float64 (3,) and ``success`` bool; the batched envs add ``stepped`` bool (which agents took this
step).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ptzlab.world.actions import ACTIONS, STOP, validate_action
from ptzlab.world.physics import physics_of
from ptzlab.world.render import check_image_size, render_views
from ptzlab.world.rooms import ROOM_IDS, Layout, get_layout
from ptzlab.world.task import MAX_STEPS, goal_step_outcome, reached_goal

DEFAULT_MAX_STEPS = 500
"""Episode length of the goal-free envs (the goal envs default to :data:`ptzlab.world.task.MAX_STEPS`)."""
OBS_TYPES = ("rgb", "pose")
RENDER_MODES = ("rgb_array",)


def _check_room(room) -> Layout:
    """The layout of a room id (or a ``Layout`` itself), else ValueError naming the valid ids."""
    if isinstance(room, Layout):
        return room
    if room not in ROOM_IDS:
        raise ValueError(f"unknown room {room!r}; expected one of {', '.join(ROOM_IDS)}")
    return get_layout(room)


def _check_positive(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_choice(value, choices, name: str) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def _check_options(options, allowed) -> dict:
    options = {} if options is None else dict(options)
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(
            f"unknown reset options {sorted(unknown)}; supported: {', '.join(map(repr, allowed))}"
        )
    return options


def _keep_heading(checked: np.ndarray, given) -> np.ndarray:
    """``checked`` (a validated pose, heading wrapped) with the given heading kept where it was in [-π, π]."""
    heading = float(np.asarray(given, np.float64)[2])
    if -np.pi <= heading <= np.pi:
        checked[2] = heading
    return checked


def _pose_space(layouts) -> spaces.Box:
    """Box float64 (3,) of poses: x, y within the rooms' bounds, heading in [-π, π]."""
    bounds = np.array([layout.bounds for layout in layouts], np.float64)
    low = np.array([bounds[:, 0].min(), bounds[:, 1].min(), -np.pi])
    high = np.array([bounds[:, 2].max(), bounds[:, 3].max(), np.pi])
    return spaces.Box(low, high, (3,), np.float64)


def _view_space(size: int) -> spaces.Box:
    return spaces.Box(0, 255, (size, size, 3), np.uint8)


# ------------------------------------------------------------------------------------------ batched
class BatchRoomEnv(VectorEnv):
    """Many agents stepped and rendered together (gymnasium's vector API, no autoreset).

    Parameters
    ----------
    rooms : str or Layout, or a sequence of them
        A room id ('train-0'..'train-9', 'test-0'..'test-4') for all agents, or one per agent (cycled to
        ``n`` when ``n`` is given).
    image_size : int
        Side S of the square uint8 (S, S, 3) views, >= 8.
    n : int or None
        Number of agents ``num_envs`` (default: ``len(rooms)``, or 1 for a single room).
    seed : int or None
        Seeds the random start poses (and the action spaces' ``sample``) until ``reset(seed=...)`` reseeds.
    max_steps : int
        Actions per episode after which an agent's episode is ``truncated``.
    obs_type : {'rgb', 'pose'}
        Views uint8 (n, S, S, 3), or true poses float64 (n, 3) (nothing rendered while stepping).
    render_mode : {'rgb_array'}

    Notes
    -----
    ``metadata['autoreset_mode']`` is ``AutoresetMode.DISABLED``: an agent whose episode has ended stays
    where it ended — on later steps its action is ignored, it is not moved or re-rendered, and it reports
    reward 0, ``terminated``/``truncated`` False and ``info['stepped']`` False — until
    ``reset(options={'reset_mask': mask})`` starts a new episode for the agents where ``mask`` is True.
    This is what lock-step evaluation needs: every agent runs until its own episode ends.

    ``step(actions)`` takes int (n,) actions and returns ``obs``, ``reward`` float64 (n,), ``terminated`` /
    ``truncated`` bool (n,), and ``info`` with ``pose`` float64 (n, 3), ``room`` list of n ids, ``collided``
    bool (n,), ``step`` int64 (n,) and ``stepped`` bool (n,).

    Lesson 4 §6.
    """

    metadata = {"render_modes": list(RENDER_MODES), "autoreset_mode": AutoresetMode.DISABLED}
    actions = ACTIONS

    def __init__(
        self,
        rooms,
        image_size: int = 64,
        n=None,
        seed=None,
        max_steps: int = DEFAULT_MAX_STEPS,
        obs_type: str = "rgb",
        render_mode: str = "rgb_array",
    ):
        rooms = [rooms] if isinstance(rooms, (str, Layout)) else list(rooms)
        if not rooms:
            raise ValueError("rooms must name at least one room")
        n = len(rooms) if n is None else _check_positive(n, "n")
        layouts = [_check_room(rooms[i % len(rooms)]) for i in range(n)]
        self.layouts: dict[str, Layout] = {}
        for layout in layouts:
            if self.layouts.setdefault(layout.room_id, layout) is not layout:
                raise ValueError(f"two different layouts are named {layout.room_id!r}")
        self.rooms = [layout.room_id for layout in layouts]
        self.num_envs = n
        self.image_size = check_image_size(image_size, "image_size")
        self.max_steps = _check_positive(max_steps, "max_steps")
        self.obs_type = _check_choice(obs_type, OBS_TYPES, "obs_type")
        self.render_mode = _check_choice(render_mode, RENDER_MODES, "render_mode")
        self.physics = {room: physics_of(layout) for room, layout in self.layouts.items()}
        room_of = np.array(self.rooms)
        self._groups = {
            room: np.flatnonzero(room_of == room) for room in self.layouts
        }  # agents per room
        self.single_action_space = spaces.Discrete(4, seed=seed)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = self._single_space()
        self.observation_space = batch_space(self.single_observation_space, n)
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
            self.action_space.seed(seed)
        self._poses = None
        self._views = None
        self._steps = np.zeros(n, np.int64)
        self._done = np.zeros(n, bool)
        self._collided = np.zeros(n, bool)
        self._stepped = np.zeros(n, bool)

    # ---- hooks the goal env extends
    def _single_space(self) -> spaces.Space:
        if self.obs_type == "pose":
            return _pose_space(self.layouts.values())
        return _view_space(self.image_size)

    _option_names = ("reset_mask", "poses")
    _pose_names = {"poses": "pose", "starts": "start pose", "goals": "goal pose"}

    def _begin(self, mask: np.ndarray, options: dict) -> None:
        """Place the agents of ``mask`` at ``options['poses']`` (k, 3) or at random free poses."""
        self._poses[mask] = self._given_or_sampled(mask, options.get("poses"), "poses")

    def _outcome(self, stepped: np.ndarray, actions: np.ndarray):
        """(reward float64 (n,), terminated bool (n,)) of a step taken by the agents of ``stepped``."""
        return np.zeros(self.num_envs, np.float64), stepped & (actions == STOP)

    def _observation(self):
        return self._poses.copy() if self.obs_type == "pose" else self._views.copy()

    def _info(self) -> dict:
        return {
            "pose": self._poses.copy(),
            "room": list(self.rooms),
            "collided": self._collided.copy(),
            "step": self._steps.copy(),
            "stepped": self._stepped.copy(),
        }

    # ---- helpers
    def _given_or_sampled(self, mask: np.ndarray, given, name: str) -> np.ndarray:
        """Validated poses float64 (k, 3) for the k agents of ``mask``: ``given`` (k, 3), or random free poses."""
        indices = np.flatnonzero(mask)
        out = np.empty((len(indices), 3))
        if given is not None:
            given = np.asarray(given, np.float64)
            if given.shape != (len(indices), 3):
                raise ValueError(
                    f"{name} must have shape ({len(indices)}, 3) (one per reset agent), "
                    f"got {given.shape}"
                )
            for k, i in enumerate(indices):
                try:
                    checked = self.physics[self.rooms[i]].check_pose(
                        given[k].copy()
                    )  # check_pose wraps in place
                except ValueError as exc:
                    raise ValueError(
                        f"{self._pose_names[name]} {tuple(given[k])} of agent {i} in room "
                        f"{self.rooms[i]} is not valid: {exc}"
                    ) from exc
                out[k] = _keep_heading(checked, given[k])
        else:
            for k, i in enumerate(indices):
                out[k] = self.layouts[self.rooms[i]].sample_free_poses(1, self.np_random)[0]
        return out

    def _render(self, poses: np.ndarray, mask: np.ndarray, out: np.ndarray) -> None:
        """Render ``poses[mask]`` into ``out[mask]``, one renderer call per room."""
        for room, idx in self._groups.items():
            idx = idx[mask[idx]]
            if len(idx):
                out[idx] = render_views(self.layouts[room], poses[idx], self.image_size)

    def _reset_mask(self, options: dict) -> np.ndarray:
        mask = options.get("reset_mask")
        if mask is None:
            return np.ones(self.num_envs, bool)
        if (
            not isinstance(mask, np.ndarray)
            or mask.dtype != np.bool_
            or mask.shape != (self.num_envs,)
        ):
            raise ValueError(
                f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},), "
                f"got {mask!r}"
            )
        if not mask.any():
            raise ValueError("options['reset_mask'] must be True for at least one agent")
        if self._poses is None and not mask.all():
            raise RuntimeError("the first reset() must reset all agents")
        return mask.copy()

    # ---- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start new episodes for all agents (or those of ``options['reset_mask']``).

        Parameters
        ----------
        seed : int or None
            Reseeds the random start poses.
        options : dict or None
            ``'reset_mask'``: bool numpy array (n,), the agents to reset (default all);
            ``'poses'``: float (k, 3) start poses of the k reset agents (default: uniformly random free poses).

        Returns
        -------
        obs : the observations of all agents (see the class notes).
        info : dict (see the module docstring).

        Raises
        ------
        ValueError
            unknown options, a malformed mask, or a pose inside (or against) a wall or obstacle.
        """
        super().reset(seed=seed)
        options = _check_options(options, self._option_names)
        mask = self._reset_mask(options)
        if self._poses is None:
            self._poses = np.zeros((self.num_envs, 3))
        self._begin(mask, options)
        self._steps[mask] = 0
        self._done[mask] = False
        self._collided[mask] = False
        self._stepped[:] = False
        if self.obs_type == "rgb":
            if self._views is None:
                self._views = np.zeros(
                    (self.num_envs, self.image_size, self.image_size, 3), np.uint8
                )
            self._render(self._poses, mask, self._views)
        self._after_reset(mask)
        return self._observation(), self._info()

    def _after_reset(self, mask: np.ndarray) -> None:
        pass

    def step(self, actions):
        """Step every agent whose episode is running with its action.

        Parameters
        ----------
        actions : int array (n,) in {0 stop, 1 forward, 2 turn_left, 3 turn_right}
            Entries of agents whose episode has ended are ignored (but must still be valid actions).

        Returns
        -------
        obs, reward float64 (n,), terminated bool (n,), truncated bool (n,), info dict (see the class notes).

        Raises
        ------
        RuntimeError
            before the first ``reset()``.
        ValueError
            for actions of the wrong shape or outside Discrete(4).
        """
        if self._poses is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer) or actions.min() < 0 or actions.max() > 3:
            raise ValueError(f"actions must be integers in Discrete(4), got {np.unique(actions)}")
        stepped = ~self._done
        moving = stepped & (actions != STOP)
        self._collided[:] = False
        for room, idx in self._groups.items():
            idx = idx[moving[idx]]
            if len(idx):
                self._poses[idx], self._collided[idx] = self.physics[room].move_batch(
                    self._poses[idx], actions[idx]
                )
        self._steps[stepped] += 1
        self._stepped = stepped
        reward, terminated = self._outcome(stepped, actions)
        truncated = stepped & ~terminated & (self._steps >= self.max_steps)
        self._done |= terminated | truncated
        if self.obs_type == "rgb":
            self._render(self._poses, moving, self._views)
        return self._observation(), reward, terminated, truncated, self._info()

    def set_poses(self, poses, mask=None):
        """Place agents at ``poses`` without starting new episodes (no step is counted); returns the observation.

        Parameters
        ----------
        poses : float (k, 3), one pose per agent of ``mask``.
        mask : bool numpy array (n,) or None (all agents).

        Raises
        ------
        RuntimeError before the first reset; ValueError for a pose inside a wall or obstacle.
        """
        if self._poses is None:
            raise RuntimeError("call reset() before set_poses()")
        mask = (
            np.ones(self.num_envs, bool) if mask is None else self._reset_mask({"reset_mask": mask})
        )
        self._poses[mask] = self._given_or_sampled(mask, poses, "poses")
        self._collided[mask] = False
        if self.obs_type == "rgb":
            self._render(self._poses, mask, self._views)
        return self._observation()

    @property
    def ended(self) -> np.ndarray:
        """bool (n,): whose episode has ended (stop, goal reached or ``max_steps``); False before a reset."""
        return self._done.copy()

    @property
    def poses(self) -> np.ndarray:
        """Current poses float64 (n, 3), or RuntimeError before the first reset."""
        if self._poses is None:
            raise RuntimeError("call reset() before using the environment")
        return self._poses.copy()

    def render(self) -> np.ndarray:
        """The agents' current views as one array uint8 (n, S, S, 3) (one renderer call per room)."""
        if self._poses is None:
            raise RuntimeError("call reset() before render()")
        if self.obs_type == "rgb":
            return self._views.copy()
        out = np.empty((self.num_envs, self.image_size, self.image_size, 3), np.uint8)
        self._render(self._poses, np.ones(self.num_envs, bool), out)
        return out


class BatchGoalRoomEnv(BatchRoomEnv):
    """Many agents, each with a goal pose: the navigation test as a vector env (no autoreset).

    Parameters are those of :class:`BatchRoomEnv`; ``max_steps`` defaults to the navigation test's 50.
    Observations are a ``Dict``: ``{'view': uint8 (n, S, S, 3), 'goal': uint8 (n, S, S, 3)}`` (the goal views
    are rendered once per reset) or, with ``obs_type='pose'``, ``{'pose': float64 (n, 3), 'goal': float64
    (n, 3)}``. Reward 1.0 for the action that reaches the goal; episode rules in the module docstring.
    ``info`` adds ``goal`` float64 (n, 3) and ``success`` bool (n,).

    ``reset(options=...)`` takes ``'reset_mask'``, ``'starts'`` (k, 3) and ``'goals'`` (k, 3) for the k reset
    agents; a missing one is drawn uniformly among free poses (start and goal independently).

    Lesson 5 §5.
    """

    _option_names = ("reset_mask", "starts", "goals")

    def __init__(
        self,
        rooms,
        image_size: int = 64,
        n=None,
        seed=None,
        max_steps: int | None = None,
        obs_type: str = "rgb",
        render_mode: str = "rgb_array",
    ):
        super().__init__(
            rooms,
            image_size=image_size,
            n=n,
            seed=seed,
            max_steps=MAX_STEPS if max_steps is None else max_steps,
            obs_type=obs_type,
            render_mode=render_mode,
        )
        self._goals = np.zeros((self.num_envs, 3))
        self._goal_views = None
        self._success = np.zeros(self.num_envs, bool)

    def _single_space(self) -> spaces.Space:
        if self.obs_type == "pose":
            pose = _pose_space(self.layouts.values())
            return spaces.Dict({"pose": pose, "goal": pose})
        view = _view_space(self.image_size)
        return spaces.Dict({"view": view, "goal": view})

    def _begin(self, mask: np.ndarray, options: dict) -> None:
        goals = self._given_or_sampled(mask, options.get("goals"), "goals")
        starts = self._given_or_sampled(mask, options.get("starts"), "starts")
        self._goals[mask] = goals
        self._poses[mask] = starts
        if self.obs_type == "rgb":
            if self._goal_views is None:
                self._goal_views = np.zeros(
                    (self.num_envs, self.image_size, self.image_size, 3), np.uint8
                )
            self._render(self._goals, mask, self._goal_views)

    def _after_reset(self, mask: np.ndarray) -> None:
        # the check before the first action: a start that already passes it ends the episode at once
        self._success[mask] = reached_goal(self._poses[mask], self._goals[mask])
        self._done[mask] = self._success[mask]

    def _outcome(self, stepped: np.ndarray, actions: np.ndarray):
        success, reward, terminated = goal_step_outcome(
            stepped, actions, self._steps, self.max_steps, self._poses, self._goals
        )
        self._success |= success
        return reward, terminated

    def _observation(self):
        if self.obs_type == "pose":
            return {"pose": self._poses.copy(), "goal": self._goals.copy()}
        return {"view": self._views.copy(), "goal": self._goal_views.copy()}

    def _info(self) -> dict:
        info = super()._info()
        info["goal"] = self._goals.copy()
        info["success"] = self._success.copy()
        return info

    @property
    def goals(self) -> np.ndarray:
        """Goal poses float64 (n, 3), or RuntimeError before the first reset."""
        if self._poses is None:
            raise RuntimeError("call reset() before using the environment")
        return self._goals.copy()


# ------------------------------------------------------------------------------------------ one agent
class RoomEnv(gym.Env):
    """One agent in one room (a :class:`BatchRoomEnv` of one, so it steps exactly like the batch).

    Parameters
    ----------
    room : str
        'train-0'..'train-9' or 'test-0'..'test-4'.
    image_size : int
        Side S of the square uint8 (S, S, 3) views, >= 8.
    seed : int or None
        Seeds start poses (and ``action_space.sample``) until ``reset(seed=...)`` reseeds.
    max_steps : int
        Episode length after which ``truncated`` is True.
    obs_type : {'rgb', 'pose'}
        The view uint8 (S, S, 3) or the true pose float64 (3,).
    render_mode : {'rgb_array'}

    Notes
    -----
    ``reset(seed=None, options=None) -> (obs, info)``, ``options={'pose': (x, y, heading)}`` to start there.
    ``step(action) -> (obs, reward, terminated, truncated, info)``; stepping an ended episode without
    ``reset`` raises RuntimeError. See the module docstring for ``info`` and the episode rules.

    Lesson 4 §3.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}
    actions = ACTIONS
    _batch_class = BatchRoomEnv

    def __init__(
        self,
        room: str,
        image_size: int = 64,
        seed=None,
        max_steps: int = DEFAULT_MAX_STEPS,
        obs_type: str = "rgb",
        render_mode: str = "rgb_array",
    ):
        self._batch = self._batch_class(
            room,
            image_size=image_size,
            n=1,
            max_steps=max_steps,
            obs_type=obs_type,
            render_mode=render_mode,
        )
        self.room = self._batch.rooms[0]
        self.layout = self._batch.layouts[self.room]
        self.physics = self._batch.physics[self.room]
        self.image_size = self._batch.image_size
        self.max_steps = self._batch.max_steps
        self.obs_type = self._batch.obs_type
        self.render_mode = self._batch.render_mode
        self.action_space = spaces.Discrete(4, seed=seed)
        self.observation_space = self._batch.single_observation_space
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._last = None

    _option_names = ("pose",)
    _start_option = "pose"

    def _batch_options(self, options: dict) -> dict:
        pose = options.get("pose")
        if pose is None:
            pose = self.layout.sample_free_poses(1, self.np_random)[0]
        return {"poses": np.asarray(pose, np.float64)[None]}

    @staticmethod
    def _first(obs):
        return {k: v[0] for k, v in obs.items()} if isinstance(obs, dict) else obs[0]

    def _single_info(self, info: dict) -> dict:
        out = {
            "pose": info["pose"][0],
            "room": info["room"][0],
            "collided": bool(info["collided"][0]),
            "step": int(info["step"][0]),
        }
        if "success" in info:
            out["goal"] = info["goal"][0]
            out["success"] = bool(info["success"][0])
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        Parameters
        ----------
        seed : int or None
            Reseeds ``self.np_random`` (the random start poses).
        options : dict or None
            ``{'pose': (x, y, heading)}`` starts there (default: a uniformly random free pose).

        Returns
        -------
        obs : uint8 (S, S, 3) (or float64 (3,) for ``obs_type='pose'``)
        info : dict with pose, room, collided, step

        Raises
        ------
        ValueError
            unknown options, or a pose inside (or against) a wall or obstacle.
        """
        super().reset(seed=seed)
        options = _check_options(options, self._option_names)
        obs, info = self._batch.reset(options=self._batch_options(options))
        self._last = bool(self._batch.ended[0])
        return self._first(obs), self._single_info(info)

    def step(self, action):
        """Take one action (0 stop, 1 forward 0.3 m, 2 turn_left 20°, 3 turn_right 20°).

        Returns
        -------
        obs : uint8 (S, S, 3) (or float64 (3,))
        reward : float
        terminated : bool (stop chosen, or the goal reached in the goal env)
        truncated : bool (``max_steps`` actions taken)
        info : dict

        Raises
        ------
        ValueError for an action outside Discrete(4); RuntimeError before reset or after the episode ended.
        """
        action = validate_action(action)
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        if self._last:
            raise RuntimeError(
                "the episode has ended (stop chosen, goal reached or max_steps reached); "
                "call reset() first"
            )
        obs, reward, terminated, truncated, info = self._batch.step(np.array([action]))
        self._last = bool(terminated[0] or truncated[0])
        return (
            self._first(obs),
            float(reward[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            self._single_info(info),
        )

    @property
    def pose(self) -> np.ndarray:
        """Current pose float64 (3,), or RuntimeError before the first reset."""
        return self._batch.poses[0]

    def set_pose(self, pose) -> np.ndarray:
        """Place the agent at ``pose`` (x, y, heading) without ending the episode; returns the new observation.

        Before the first ``reset`` it starts an episode there. Raises ValueError for a pose inside (or
        touching) a wall or obstacle.
        """
        if self._last is None:
            return self.reset(options={self._start_option: pose})[0]
        return self._first(self._batch.set_poses(np.asarray(pose, np.float64)[None]))

    def render(self) -> np.ndarray:
        """The current view, uint8 (S, S, 3) (``render_mode='rgb_array'``)."""
        return self._batch.render()[0]

    def close(self):
        """Nothing to release (the physics spaces are freed at exit)."""


class GoalRoomEnv(RoomEnv):
    """One agent with a goal: one episode of the navigation test as a gymnasium env.

    Parameters are those of :class:`RoomEnv`; ``max_steps`` defaults to the navigation test's 50.
    Observations are a ``Dict`` ``{'view': uint8 (S, S, 3), 'goal': uint8 (S, S, 3)}`` (or ``{'pose',
    'goal'}`` float64 (3,) each for ``obs_type='pose'``); reward 1.0 for the action that reaches the goal.
    ``reset(options={'start': pose, 'goal': pose})``; a missing one is drawn uniformly among free poses.
    ``info`` adds ``goal`` and ``success``.

    Lesson 5 §5.
    """

    _batch_class = BatchGoalRoomEnv
    _option_names = ("start", "goal")
    _start_option = "start"

    def __init__(
        self,
        room: str,
        image_size: int = 64,
        seed=None,
        max_steps: int | None = None,
        obs_type: str = "rgb",
        render_mode: str = "rgb_array",
    ):
        super().__init__(
            room,
            image_size=image_size,
            seed=seed,
            max_steps=max_steps,
            obs_type=obs_type,
            render_mode=render_mode,
        )

    def _batch_options(self, options: dict) -> dict:
        goal = options.get("goal")
        if goal is None:
            goal = self.layout.sample_free_poses(1, self.np_random)[0]
        start = options.get("start")
        while start is None:  # a drawn start never already passes the success check
            start = self.layout.sample_free_poses(1, self.np_random)[0]
            if reached_goal(start, goal):
                start = None
        return {
            "starts": np.asarray(start, np.float64)[None],
            "goals": np.asarray(goal, np.float64)[None],
        }

    @property
    def goal(self) -> np.ndarray:
        """The goal pose float64 (3,), or RuntimeError before the first reset."""
        return self._batch.goals[0]


def make_env(
    room: str, image_size: int = 64, seed=None, max_steps: int = DEFAULT_MAX_STEPS
) -> RoomEnv:
    """The entry point: a :class:`RoomEnv` in ``room`` rendering ``image_size``² views.

    Lesson 4 §3.
    """
    return RoomEnv(room, image_size=image_size, seed=seed, max_steps=max_steps)
