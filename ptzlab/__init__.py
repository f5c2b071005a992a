"""ptzlab: visual pre-training for navigation from noise (a teaching reproduction of Wang et al.).

Public entry points (imported lazily so that ``import ptzlab`` stays fast and does not load torch):
``ptzlab.load_encoder(path, crop_size=None, device=None)``, ``ptzlab.load_policy(path, encoder=None,
device=None)``, ``ptzlab.running_as_test()``; and the gymnasium ids ``ptzlab/Room-v0``
(:class:`ptzlab.world.env.RoomEnv`, room ``train-0``) and ``ptzlab/GoalRoom-v0``
(:class:`ptzlab.world.env.GoalRoomEnv`, room ``test-0``), registered here: after ``import ptzlab``,
``gymnasium.make("ptzlab/GoalRoom-v0", room="test-3")`` works.
"""

from ptzlab.base import threads

threads.configure()  # before torch loads: OpenMP threads sleep instead of spinning, one per usable CPU

from ptzlab.base.runtime import running_as_test  # noqa: E402 (after the thread policy)

GYM_IDS = {
    "ptzlab/Room-v0": ("ptzlab.world.env:RoomEnv", "train-0"),
    "ptzlab/GoalRoom-v0": ("ptzlab.world.env:GoalRoomEnv", "test-0"),
}
"""gymnasium id -> (entry point, default room); the env module (and pymunk) loads at ``gymnasium.make``."""


def _register_gym_ids() -> None:
    """Register :data:`GYM_IDS` with gymnasium (entry points as strings: nothing heavy is imported)."""
    import gymnasium

    for env_id, (entry_point, room) in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry_point, kwargs={"room": room})


_register_gym_ids()

__version__ = "0.1.0"


def load_encoder(path, crop_size=None, device=None):
    """A PTZ encoder ``enc`` in eval mode; ``enc(x)`` maps (N, 6, C, C) in [-1, 1] to (N, 3) (p, t, z).

    The same as :func:`ptzlab.ptz.models.load_encoder` (same parameters: ``crop_size`` the crop size the
    checkpoint must have been trained at, ``device`` where to put the module); raises
    :class:`ptzlab.base.checkpoints.CheckpointError` naming the file for a missing, corrupt or foreign file.
    """
    from ptzlab.ptz.models import (
        load_encoder as _load,
    )  # torch is imported only when a model is loaded

    return _load(path, crop_size=crop_size, device=device)


def load_policy(path, encoder=None, device=None):
    """A navigation policy (PTZ-enabled or end-to-end) in eval mode, from a ptzlab checkpoint.

    The same as :func:`ptzlab.navigation.policy.load_policy` (same parameters: ``encoder`` the PTZ encoder to pair a
    PTZ policy with, by default the one its checkpoint records; ``device`` where to put it).
    It acts as it was evaluated: by the checkpoint's ``action_selection`` ('argmax', or 'sample' with its
    ``sampling_seed``; files without the field act by argmax).
    """
    from ptzlab.navigation.policy import (
        load_policy as _load,
    )  # torch is imported only when a policy is loaded

    return _load(path, encoder=encoder, device=device)


__all__ = ["load_encoder", "load_policy", "running_as_test", "__version__"]
