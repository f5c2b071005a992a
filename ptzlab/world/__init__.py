"""The 2D room world: floor plans (rooms), textures, pymunk physics, a vectorised raycaster (render),
the navigation task's rules (task: success, step limit, reward, termination), gymnasium environments
(env: ``RoomEnv``, ``GoalRoomEnv`` and their vector versions ``BatchRoomEnv``, ``BatchGoalRoomEnv``), the
'rooms' PTZ views (views) and random-exploration data (explore).

Every public name of the submodules is importable from here (``from ptzlab.world import NAME``): the
floor plans' names load with the package, the others on first use (``env`` and ``physics`` load pymunk),
except ``explore.explore``, whose name is its module's (``from ptzlab.world.explore import explore``).

Entry point: ``make_env(room, image_size=64, seed=None)`` with room 'train-0'..'train-9' or 'test-0'..'test-4'.
"""

from __future__ import annotations

import importlib

from ptzlab.world.rooms import (
    AGENT_RADIUS,
    CAMERA_HEIGHT,
    ROOM_IDS,
    WALL_HEIGHT,
    Layout,
    get_layout,
)

#: public name -> the submodule that defines it (loaded on first use; rooms' names are imported above)
_EXPORTS = {
    "DEFAULT_MAX_STEPS": "env",
    "OBS_TYPES": "env",
    "RENDER_MODES": "env",
    "BatchRoomEnv": "env",
    "BatchGoalRoomEnv": "env",
    "RoomEnv": "env",
    "GoalRoomEnv": "env",
    "make_env": "env",
    "FRAMES": "explore",
    "STEPS": "explore",
    "FORMAT_VERSION": "explore",
    "SPLITS": "explore",
    "TRAIN_ROOMS": "explore",
    "DATASETS": "explore",
    "ExplorationDataMissing": "explore",
    "dataset_dir": "explore",
    "exploration_seed": "explore",
    "collect_exploration": "explore",
    "exploration_fingerprint": "explore",
    "load_exploration": "explore",
    "cli": "explore",
    "NOISE_SPLITS": "noise_rooms",
    "WALL_TEXTURES_PER_ROOM": "noise_rooms",
    "NotNoiseError": "noise_rooms",
    "noise_room_ids": "noise_rooms",
    "layout_seed": "noise_rooms",
    "noise_layout": "noise_rooms",
    "texture_provenance": "noise_rooms",
    "check_noise_only": "noise_rooms",
    "noise_room_views": "noise_rooms",
    "ACTIONS": "physics",
    "FORWARD_METRES": "physics",
    "TURN_RADIANS": "physics",
    "CONTACT_GAP": "physics",
    "wrap_angle": "physics",
    "validate_action": "physics",
    "physics_of": "physics",
    "Physics": "physics",
    "HALF_FOV": "ptz_geometry",
    "goal_wall_points": "ptz_geometry",
    "true_ptz": "ptz_geometry",
    "episodes_ptz": "ptz_geometry",
    "start_facing_poses": "ptz_geometry",
    "start_facing_zoom": "ptz_geometry",
    "goal_in_view_at_start": "ptz_geometry",
    "exploration_ptz": "ptz_geometry",
    "FOV_DEGREES": "render",
    "SHADE_LEVELS": "render",
    "LIGHT_DIRECTION": "render",
    "FAR": "render",
    "texture_size": "render",
    "shade_atlas": "render",
    "shade_level": "render",
    "segment_tables": "render",
    "cast_rays": "render",
    "validate_poses": "render",
    "MAX_IMAGE_SIZE": "render",
    "check_image_size": "render",
    "render_views": "render",
    "MAX_STEPS": "task",
    "SUCCESS_RADIUS": "task",
    "SUCCESS_ANGLE": "task",
    "SUCCESS_REWARD": "task",
    "reached_goal": "task",
    "goal_step_outcome": "task",
    "TEXTURE_SIZE": "textures",
    "PHOTO_SOURCES": "textures",
    "TRAIN_WALL": "textures",
    "TEST_WALL": "textures",
    "TRAIN_FLOOR": "textures",
    "TEST_FLOOR": "textures",
    "CEILING": "textures",
    "TextureError": "textures",
    "NOISE_PREFIX": "textures",
    "NOISE_TEXTURE_KINDS": "textures",
    "noise_texture_name": "textures",
    "parse_noise_texture": "textures",
    "set_noise_generator": "textures",
    "noise_texture": "textures",
    "texture_path": "textures",
    "procedural_texture": "textures",
    "PROCEDURAL": "textures",
    "photo_tile": "textures",
    "build_photo_textures": "textures",
    "read_texture_file": "textures",
    "load_texture": "textures",
    "mean_color": "textures",
    "main": "textures",
    "room_views": "views",
    "views_of_layouts": "views",
}

__all__ = [
    *_EXPORTS,
    "AGENT_RADIUS",
    "CAMERA_HEIGHT",
    "ROOM_IDS",
    "WALL_HEIGHT",
    "Layout",
    "get_layout",
]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.world.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.world' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
