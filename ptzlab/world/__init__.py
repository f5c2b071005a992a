"""Lesson 4 (notebook 04): the 2D room world — the action set (actions), floor plans (rooms), textures,
pymunk physics, a vectorised raycaster (render), the navigation task's rules (task: success, step limit,
reward, termination), gymnasium environments (env: ``RoomEnv``, ``GoalRoomEnv`` and their vector versions
``BatchRoomEnv``, ``BatchGoalRoomEnv``), the 'rooms' PTZ views (views), the noise rooms (noise_rooms),
what a perfect PTZ encoder would answer (ptz_geometry) and random-exploration data (explore).

Entry point: ``make_env(room, image_size=64, seed=None)`` with room 'train-0'..'train-9' or 'test-0'..'test-4'.

Every public name of the submodules is importable from here (``from ptzlab.world import NAME``; the
function ``explore.explore`` and the command-line entry points only from their modules, since
``ptzlab.world.explore`` names the module); the submodule loads on first use, so importing one piece never
loads the rest (pymunk loads with physics and env only).
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "ACTIONS": "actions",
    "NUM_ACTIONS": "actions",
    "STOP": "actions",
    "FORWARD": "actions",
    "TURN_LEFT": "actions",
    "TURN_RIGHT": "actions",
    "NO_ACTION": "actions",
    "FORWARD_METRES": "actions",
    "TURN_RADIANS": "actions",
    "validate_action": "actions",
    "WALL_HEIGHT": "rooms",
    "CAMERA_HEIGHT": "rooms",
    "AGENT_RADIUS": "rooms",
    "TEXTURE_METRES": "rooms",
    "FLOOR_TILE_METRES": "rooms",
    "DOOR_WIDTH": "rooms",
    "MIN_GAP": "rooms",
    "FOOTPRINT_LONG": "rooms",
    "FOOTPRINT_SHORT": "rooms",
    "OPEN_ROOM_MIN": "rooms",
    "SIDE_ROOM_MIN": "rooms",
    "NEAR_WALL": "rooms",
    "BOX_COUNT": "rooms",
    "PILLAR_COUNT": "rooms",
    "ROOM_IDS": "rooms",
    "split_of": "rooms",
    "rooms_of_split": "rooms",
    "point_segment_distance": "rooms",
    "points_in_polygon": "rooms",
    "Layout": "rooms",
    "generate_layout": "rooms",
    "get_layout": "rooms",
    "world_fingerprint": "rooms",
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
    "noise_texture": "textures",
    "texture_path": "textures",
    "procedural_texture": "textures",
    "PROCEDURAL": "textures",
    "photo_tile": "textures",
    "build_photo_textures": "textures",
    "read_texture_file": "textures",
    "load_texture": "textures",
    "mean_color": "textures",
    "CONTACT_GAP": "physics",
    "wrap_angle": "physics",
    "physics_of": "physics",
    "Physics": "physics",
    "FOV_DEGREES": "render",
    "SHADE_LEVELS": "render",
    "LIGHT_DIRECTION": "render",
    "FAR": "render",
    "texture_size": "render",
    "shade_atlas": "render",
    "shade_level": "render",
    "segment_tables": "render",
    "cast_rays": "render",
    "ray_distances": "render",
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
    "room_views": "views",
    "views_of_layouts": "views",
    "NOISE_SPLITS": "noise_rooms",
    "WALL_TEXTURES_PER_ROOM": "noise_rooms",
    "NotNoiseError": "noise_rooms",
    "noise_room_ids": "noise_rooms",
    "layout_seed": "noise_rooms",
    "noise_layout": "noise_rooms",
    "texture_provenance": "noise_rooms",
    "check_noise_only": "noise_rooms",
    "noise_room_views": "noise_rooms",
    "HALF_FOV": "ptz_geometry",
    "goal_wall_points": "ptz_geometry",
    "true_ptz": "ptz_geometry",
    "episodes_ptz": "ptz_geometry",
    "start_facing_poses": "ptz_geometry",
    "start_facing_zoom": "ptz_geometry",
    "goal_in_view_at_start": "ptz_geometry",
    "exploration_ptz": "ptz_geometry",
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
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ptzlab.world.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ptzlab.world' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
