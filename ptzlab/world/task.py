"""The navigation task's rules: success, the step limit, reward and termination of a goal episode.

The goal environments (:class:`ptzlab.world.env.BatchGoalRoomEnv`, :class:`ptzlab.world.env.GoalRoomEnv`)
apply these rules; :mod:`ptzlab.navigation.episodes` draws the test's episodes and evaluates policies on top of them.

* **Success**: the *true* pose is checked before each action; it succeeds when the agent is within
  :data:`SUCCESS_RADIUS` metres of the goal position and :data:`SUCCESS_ANGLE` radians of the goal heading
  (:func:`reached_goal`).
* **Step limit**: at most :data:`MAX_STEPS` actions. The pose after the last allowed action is not checked,
  since no action follows it; the episode is then ``truncated``.
* **Reward and termination**: the action that reaches a successful pose earns :data:`SUCCESS_REWARD` and
  ends the episode (``terminated``); ``stop`` anywhere else ends it too, with reward 0 (a failure: the
  policy's own stop is never taken as success); every other action earns 0.
"""

from __future__ import annotations

import math

import numpy as np

from ptzlab.world.physics import STOP, wrap_angle

MAX_STEPS = 50
"""Actions per navigation episode."""
SUCCESS_RADIUS = 0.5
"""Metres between the agent's and the goal's positions at which a pose may count as success."""
SUCCESS_ANGLE = math.radians(30.0)
"""Radians between the agent's and the goal's headings at which a pose may count as success."""
SUCCESS_REWARD = 1.0
"""Reward of the action that reaches the goal (every other action earns 0)."""


def reached_goal(
    pose, goal, radius: float = SUCCESS_RADIUS, angle: float = SUCCESS_ANGLE
) -> np.ndarray:
    """The success test: within ``radius`` metres of the goal position and ``angle`` radians of its heading.

    Parameters
    ----------
    pose, goal : float (..., 3) = (x, y, heading) in metres / radians (CCW).

    Returns
    -------
    bool array (...).

    Lesson 5 §5.
    """
    pose = np.asarray(pose, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    if pose.shape[-1:] != (3,) or goal.shape[-1:] != (3,):
        raise ValueError(
            f"poses must end in (x, y, heading), got shapes {pose.shape} and {goal.shape}"
        )
    dist = np.hypot(pose[..., 0] - goal[..., 0], pose[..., 1] - goal[..., 1])
    return (dist <= radius) & (np.abs(wrap_angle(pose[..., 2] - goal[..., 2])) <= angle)


def goal_step_outcome(stepped, actions, steps, max_steps: int, poses, goals):
    """What one step earns under the task's rules, for ``n`` agents of which those of ``stepped`` acted.

    Parameters
    ----------
    stepped : bool (n,), the agents that took this step.
    actions : int (n,), their actions (0 stop, 1 forward, 2 turn_left, 3 turn_right).
    steps : int (n,), actions taken this episode, this one included.
    max_steps : the step limit; the pose after the ``max_steps``-th action is not checked.
    poses, goals : float64 (n, 3), the poses after the step and the goal poses.

    Returns
    -------
    success : bool (n,), reached the goal with this action.
    reward : float64 (n,), ``SUCCESS_REWARD`` where ``success``, else 0.
    terminated : bool (n,), ``success`` or ``stop``.

    Lesson 5 §5.
    """
    stepped, actions, steps = np.asarray(stepped, bool), np.asarray(actions), np.asarray(steps)
    check = stepped & (actions != STOP) & (steps < max_steps)
    success = np.zeros(len(stepped), bool)
    success[check] = reached_goal(np.asarray(poses)[check], np.asarray(goals)[check])
    return success, np.where(success, SUCCESS_REWARD, 0.0), stepped & ((actions == STOP) | success)
