"""The agent's action set, shared by the world, the policies and the widgets (NumPy only, no pymunk).

Actions (the paper's order): 0 ``stop``, 1 ``forward`` :data:`FORWARD_METRES`, 2 ``turn_left``
:data:`TURN_RADIANS` (counter-clockwise), 3 ``turn_right``; :data:`NO_ACTION` (-1) stands for "no
previous action" at the start of an episode or sub-trajectory.
"""

from __future__ import annotations

import math

import numpy as np

ACTIONS = ("stop", "forward", "turn_left", "turn_right")
NUM_ACTIONS = len(ACTIONS)
STOP, FORWARD, TURN_LEFT, TURN_RIGHT = range(4)
NO_ACTION = -1  # "previous action" at the start of an episode / sub-trajectory
FORWARD_METRES = 0.3
TURN_RADIANS = math.radians(20.0)


def validate_action(action) -> int:
    """The action as an int in {0, 1, 2, 3}, or ValueError naming the bad value.

    Python and NumPy integers (also 0-d integer arrays) are accepted; bools, floats and strings are not,
    as in gymnasium's ``Discrete(4).contains``.

    Lesson 4 §3.
    """
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action[()]
    if (
        isinstance(action, (bool, np.bool_))
        or not isinstance(action, (int, np.integer))
        or not 0 <= action < 4
    ):
        raise ValueError(
            f"action must be an integer in Discrete(4) = {{0 stop, 1 forward, 2 turn_left, "
            f"3 turn_right}}, got {action!r}"
        )
    return int(action)
