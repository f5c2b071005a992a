"""The 2D room world: floor plans (rooms), textures, pymunk physics, a vectorised raycaster (render),
the navigation task's rules (task: success, step limit, reward, termination), gymnasium environments
(env: ``RoomEnv``, ``GoalRoomEnv`` and their vector versions ``BatchRoomEnv``, ``BatchGoalRoomEnv``), the
'rooms' PTZ views (views) and random-exploration data (explore).

Entry point: ``make_env(room, image_size=64, seed=None)`` with room 'train-0'..'train-9' or 'test-0'..'test-4'.
"""

from __future__ import annotations

from ptzlab.world.rooms import (
    AGENT_RADIUS,
    CAMERA_HEIGHT,
    ROOM_IDS,
    WALL_HEIGHT,
    Layout,
    get_layout,
)

ENV_NAMES = ("make_env", "RoomEnv", "GoalRoomEnv", "BatchRoomEnv", "BatchGoalRoomEnv")

__all__ = [
    *ENV_NAMES,
    "get_layout",
    "ROOM_IDS",
    "Layout",
    "WALL_HEIGHT",
    "CAMERA_HEIGHT",
    "AGENT_RADIUS",
]


def __getattr__(name):
    # env (and pymunk) load lazily so that ``ptzlab.world.rooms`` / ``render`` stay light to import
    if name in ENV_NAMES:
        from ptzlab.world import env

        return getattr(env, name)
    raise AttributeError(f"module 'ptzlab.world' has no attribute {name!r}")
