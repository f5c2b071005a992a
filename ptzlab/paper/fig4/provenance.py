"""What a Figure 4 result depends on, so that nothing stale is kept (fig4.json's ``provenance``).

A policy's record and checkpoint carry :func:`policy_provenance`: its encoder file's SHA-256
(:func:`ptzlab.base.output_files.file_sha256`), its exploration data's fingerprint and its recipe (training settings, end-to-end
width, action-selection episodes in :func:`validation_rooms`); :func:`stale_reason` says which entry
changed. Results are also tied to their episodes (:func:`episodes_fingerprint`, which includes
``ptzlab.world.rooms.world_fingerprint()``).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from ptzlab.base.output_files import file_sha256
from ptzlab.paper.results import PolicySpec
from ptzlab.world import (
    rooms as world_rooms,
)  # world_rooms.world_fingerprint() is looked up at each call
from ptzlab.world.explore import exploration_fingerprint
from ptzlab.world.rooms import rooms_of_split


def validation_rooms() -> list[str]:
    """The training rooms of the action-selection episodes: the second and third training rooms (D_2k's
    validation room and one more), never a test room."""
    return list(rooms_of_split("train"))[1:3]


def episodes_fingerprint(episodes) -> str:
    """16 hexadecimal characters naming a list of episodes (rooms, starts, goals) and today's world."""
    digest = hashlib.sha256(world_rooms.world_fingerprint().encode())
    for e in episodes:
        digest.update(e.room.encode())
        digest.update(np.round(np.asarray([*e.start, *e.goal], dtype=np.float64), 6).tobytes())
    return digest.hexdigest()[:16]


def policy_provenance(
    spec: PolicySpec, cfg, budgets, data: dict, encoder_file=None, seed: int = 0
) -> dict:
    """What a policy's result depends on, as recorded in fig4.json and its checkpoint (``provenance``).

    ``cfg`` is its ``PolicyTrainConfig``, ``budgets`` its ``ptzlab.paper.fig4.driver.Fig4Budget``.

    Returns
    -------
    dict with ``encoder_sha256`` (the encoder file's SHA-256, None end to end), ``data_fingerprint``
    (``ptzlab.world.explore.exploration_fingerprint``) and ``recipe`` (the ``PolicyTrainConfig`` recipe,
    the end-to-end width and the action-selection settings).
    """
    return {
        "encoder_sha256": None if encoder_file is None else file_sha256(encoder_file),
        "data_fingerprint": exploration_fingerprint(data),
        "recipe": policy_recipe(spec, cfg, budgets, seed),
    }


def policy_recipe(spec: PolicySpec, cfg, budgets, seed: int = 0) -> dict:
    """A policy's ``provenance['recipe']``: the ``PolicyTrainConfig`` recipe, the end-to-end width and the
    action-selection settings, as the dict reads back from JSON."""
    recipe = {
        "train": cfg.recipe(),
        "e2e_width": None if spec.encoder is not None else budgets.e2e_width,
        "selection": {
            "rooms": validation_rooms(),
            "episodes_per_room": budgets.val_episodes_per_room,
            "seed": seed,
        },
    }
    return json.loads(json.dumps(recipe))


def stale_reason(recorded: dict | None, expected: dict) -> str | None:
    """Why a recorded ``provenance`` no longer holds (None when every entry of ``expected`` matches)."""
    if not isinstance(recorded, dict):
        return "no provenance recorded"
    for key, value in expected.items():
        if recorded.get(key) != value:
            return f"{key} changed"
    return None
