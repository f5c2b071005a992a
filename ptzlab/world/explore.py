"""Random exploration of the room world (the paper's data-collection policy) and the data sets D_2k, D_30k, D_60k.

Policy (as in the paper's code): pick one of forward / turn_left / turn_right uniformly and repeat it 1-5
times; after a collision, turn one way (left or right, chosen at random) 5-12 times. Every start location
gives one episode of :data:`FRAMES` frames (49 actions).

Data sets: ``'2k'`` = 20 starts in 'train-0' (train split) + 20 in 'train-1' (val split);
``'30k'`` = 40 train + 20 val starts in each of the 10 training rooms; ``'60k'`` = 100 + 20 per room.

Storage: ``cache_dir()/explore-<name>-s<size>/`` holds ``<split>_frames.npy`` uint8 (E, 50, S, S, 3),
``<split>_actions.npy`` int64 (E, 49), ``<split>_poses.npy`` float32 (E, 50, 3), ``<split>_collided.npy``
bool (E, 49) and ``manifest.json`` (rooms per episode, seeds, shapes, the world it was collected in
(``world``: ``ptzlab.world.rooms.world_fingerprint()``), ``"complete": true`` written last). A copy
collected in another world counts as missing: ``collect_exploration`` rebuilds it.
The folder is built under a temporary name and renamed into place, so a crash never leaves a half data set
that loads. Frames are opened memory-mapped (read-only) by :func:`load_exploration`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import time
import zlib
from pathlib import Path

import numpy as np

from ptzlab.base.inputs import InputError, positive_int
from ptzlab.base.output_files import space_checked, writer_alive
from ptzlab.base.progress import progress_bar
from ptzlab.base.runtime import cache_dir
from ptzlab.world.env import BatchRoomEnv
from ptzlab.world.physics import FORWARD, TURN_LEFT, TURN_RIGHT, Physics, wrap_angle
from ptzlab.world.render import check_image_size, render_views
from ptzlab.world.rooms import get_layout, rooms_of_split, world_fingerprint

FRAMES = 50
"""Frames per episode (one start location)."""
STEPS = FRAMES - 1
FORMAT_VERSION = 1
SPLITS = ("train", "val")

TRAIN_ROOMS = rooms_of_split("train")
DATASETS = {
    "2k": {"train": [("train-0", 20)], "val": [("train-1", 20)]},
    "30k": {"train": [(r, 40) for r in TRAIN_ROOMS], "val": [(r, 20) for r in TRAIN_ROOMS]},
    "60k": {"train": [(r, 100) for r in TRAIN_ROOMS], "val": [(r, 20) for r in TRAIN_ROOMS]},
}
"""name -> split -> [(room, number of start locations)]."""


class ExplorationDataMissing(FileNotFoundError, InputError):
    """An exploration data set has not been collected (or is incomplete/corrupt); ``python -m ptzlab``
    prints it as one line (exit status 2) naming the command that collects it. Lesson 5 §2."""


def _check_name(name: str) -> str:
    if name not in DATASETS:
        raise ValueError(
            f"unknown exploration data set {name!r}; expected one of {sorted(DATASETS)}"
        )
    return name


def explore(physics: Physics, starts, steps: int = STEPS, rng: np.random.Generator | None = None):
    """Run the random exploration policy from many start poses at once (poses only, nothing rendered).

    The agents are stepped through one :class:`ptzlab.world.env.BatchRoomEnv` (``obs_type='pose'``) in the
    room of ``physics``.

    Parameters
    ----------
    physics : Physics
        The room's physics (its layout picks the room).
    starts : array (E, 3) float
        Free start poses (x, y, heading), metres / radians.
    steps : int
        Actions per episode (49 for 50 frames).
    rng : numpy.random.Generator
        Draws the policy's choices (the same generator gives the same walk).

    Returns
    -------
    poses : numpy.ndarray
        float64 (E, steps + 1, 3), heading in [-pi, pi); ``poses[:, t + 1]`` is the pose after ``actions[:, t]``.
    actions : numpy.ndarray
        int64 (E, steps) in {1 forward, 2 turn_left, 3 turn_right}.
    collided : numpy.ndarray
        bool (E, steps), True where ``actions[:, t]`` was a blocked forward move.

    Raises
    ------
    ValueError
        for ``starts`` not of shape (E, 3), a start inside (or against) a wall or obstacle, or ``steps < 0``.

    Lesson 4 §6.
    """
    rng = np.random.default_rng() if rng is None else rng
    starts = np.asarray(starts, np.float64)
    if starts.ndim != 2 or starts.shape[1] != 3:
        raise ValueError(f"starts must have shape (E, 3), got {starts.shape}")
    if isinstance(steps, bool) or int(steps) != steps or steps < 0:
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    steps = int(steps)
    n = len(starts)
    poses = np.zeros((n, steps + 1, 3))
    actions = np.zeros((n, steps), np.int64)
    collided = np.zeros((n, steps), bool)
    if n == 0:
        return poses, actions, collided
    env = BatchRoomEnv(physics.layout, n=n, max_steps=max(steps, 1), obs_type="pose")
    wrapped = starts.copy()
    wrapped[:, 2] = wrap_angle(
        starts[:, 2]
    )  # the walk starts from the wrapped heading, whatever was given
    poses[:, 0], _ = env.reset(
        options={"poses": wrapped}
    )  # ValueError names a start that is not free
    current = np.zeros(n, np.int64)
    remaining = np.zeros(n, np.int64)
    for t in range(steps):
        fresh = remaining == 0
        k = int(fresh.sum())
        current[fresh] = rng.choice(np.array([FORWARD, TURN_LEFT, TURN_RIGHT]), size=k)
        remaining[fresh] = rng.integers(1, 6, size=k)
        actions[:, t] = current
        poses[:, t + 1], _, _, _, info = env.step(current)
        collided[:, t] = info["collided"]
        remaining -= 1
        hit = collided[:, t]
        m = int(hit.sum())
        current[hit] = rng.choice(np.array([TURN_LEFT, TURN_RIGHT]), size=m)
        remaining[hit] = rng.integers(5, 13, size=m)
    env.close()
    return poses, actions, collided


def dataset_dir(name: str, image_size: int = 64, root: Path | None = None) -> Path:
    """``<root or cache_dir()>/explore-<name>-s<size>``. Lesson 4 §6."""
    return (
        Path(root if root is not None else cache_dir())
        / f"explore-{_check_name(name)}-s{check_image_size(image_size, 'image size')}"
    )


def exploration_seed(name: str, split: str, room: str) -> list[int]:
    """The seed of the random generator that draws the starts and the walk of one (split, room) group.

    Lesson 4 §6.
    """
    return [zlib.crc32(f"explore/{name}/{split}/{room}".encode()), FORMAT_VERSION]


def collect_exploration(
    name: str,
    image_size: int = 64,
    root: Path | None = None,
    progress: bool = True,
    force: bool = False,
) -> Path:
    """Collect one exploration data set (if not already complete) and return its folder.

    Parameters
    ----------
    name : {'2k', '30k', '60k'}
    image_size : int, side S of the frames
    root : folder to write into (default ``cache_dir()``)
    progress : bool, show a text progress bar over (split, room) groups
    force : bool, rebuild even when a complete copy exists

    Returns
    -------
    pathlib.Path
        The data set folder (see the module docstring for its files).

    Lesson 4 §6.
    """
    final = dataset_dir(name, image_size, root)
    if not force and _is_complete(final):
        return final
    image_size = check_image_size(image_size)
    final.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_folders(final)
    tmp = final.with_name(final.name + f".tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    spec = DATASETS[name]
    episodes_total = sum(count for split in SPLITS for _, count in spec[split])
    needed = episodes_total * FRAMES * (image_size * image_size * 3 + 3 * 4) + (1 << 20)
    # a full disk named in one line (up front: the frames are a memory map, whose pages a full disk
    # turns into a SIGBUS), the partial folder removed and a complete old copy intact
    with space_checked(final.parent, needed, f"collecting D_{name} at {image_size} px"):
        tmp.mkdir()
        _collect_into(tmp, final, name, image_size, spec, progress)
    return final


def _remove_stale_folders(final: Path) -> None:
    """Delete the ``<name>.tmp-<pid>`` folders that killed collections left beside ``final``."""
    import re

    pattern = re.compile(re.escape(final.name) + r"\.tmp-(?P<pid>\d+)(-old)?")
    for entry in final.parent.glob(final.name + ".tmp-*"):
        match = pattern.fullmatch(entry.name)
        if (
            match
            and entry.is_dir()
            and not entry.is_symlink()
            and not writer_alive(int(match["pid"]), entry.stat().st_mtime)
        ):
            shutil.rmtree(entry, ignore_errors=True)


def _collect_into(
    tmp: Path, final: Path, name: str, image_size: int, spec: dict, progress: bool
) -> None:
    """Collect the data set into folder ``tmp``, then rename it to ``final`` (the manifest written last)."""
    manifest = {
        "format": "ptzlab-exploration",
        "version": FORMAT_VERSION,
        "name": name,
        "image_size": image_size,
        "frames_per_episode": FRAMES,
        "actions": ["stop", "forward", "turn_left", "turn_right"],
        "world": world_fingerprint(),
        "splits": {},
        "complete": False,
    }
    started = time.perf_counter()
    groups = [(split, room, count) for split in SPLITS for room, count in spec[split]]
    bar = progress_bar(
        total=sum(c for _, _, c in groups) * STEPS,
        desc=f"collect D_{name}",
        unit="transition",
        disable=not progress,
    )
    try:
        for split in SPLITS:
            episodes = sum(count for room, count in spec[split])
            frames = np.lib.format.open_memmap(
                tmp / f"{split}_frames.npy",
                mode="w+",
                dtype=np.uint8,
                shape=(episodes, FRAMES, image_size, image_size, 3),
            )
            poses_all = np.zeros((episodes, FRAMES, 3), np.float32)
            actions_all = np.zeros((episodes, STEPS), np.int64)
            collided_all = np.zeros((episodes, STEPS), bool)
            rooms: list[str] = []
            at = 0
            for room, count in spec[split]:
                layout = get_layout(room)
                rng = np.random.default_rng(exploration_seed(name, split, room))
                starts = layout.sample_free_poses(count, rng)
                poses, actions, collided = explore(Physics(layout), starts, STEPS, rng)
                poses = poses.astype(
                    np.float32
                )  # stored precision; frames are renders of exactly these poses
                views = render_views(layout, poses.reshape(-1, 3).astype(np.float64), image_size)
                frames[at : at + count] = views.reshape(count, FRAMES, image_size, image_size, 3)
                poses_all[at : at + count] = poses
                actions_all[at : at + count] = actions
                collided_all[at : at + count] = collided
                rooms += [room] * count
                at += count
                bar.update(count * STEPS)
            frames.flush()
            del frames
            np.save(tmp / f"{split}_poses.npy", poses_all)
            np.save(tmp / f"{split}_actions.npy", actions_all)
            np.save(tmp / f"{split}_collided.npy", collided_all)
            manifest["splits"][split] = {
                "episodes": episodes,
                "transitions": episodes * STEPS,
                "rooms": rooms,
                "starts": {room: count for room, count in spec[split]},
                "collision_rate": float(collided_all.mean()) if episodes else 0.0,
            }
        manifest["seconds"] = round(time.perf_counter() - started, 2)
        manifest["complete"] = True
        with open(tmp / "manifest.json", "w") as fh:
            json.dump(manifest, fh, indent=1)
        old = final.with_name(final.name + f".tmp-{os.getpid()}-old")
        if final.exists():  # the old copy moved aside, not deleted, until the new one is in place
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        bar.close()


def _read_manifest(folder: Path) -> dict | None:
    try:
        with open(folder / "manifest.json") as fh:
            manifest = json.load(fh)
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


def _is_complete(folder: Path) -> bool:
    """A complete copy collected in today's world."""
    manifest = _read_manifest(folder)
    return (
        bool(manifest and manifest.get("complete")) and manifest.get("world") == world_fingerprint()
    )


def exploration_fingerprint(data: dict) -> str:
    """A short hash that names one exploration data set's content, for results that depend on it.

    Parameters
    ----------
    data : dict
        what :func:`load_exploration` returns. Its ``manifest`` (the world fingerprint, rooms, seeds and
        shapes it records; the collection time left out) is hashed with today's
        ``ptzlab.world.rooms.world_fingerprint()``; data without a manifest (built in memory) is hashed
        by its shapes, actions and poses instead.

    Returns
    -------
    str
        16 hexadecimal characters; a data set collected again in the same world by the same code has the
        same fingerprint.

    Lesson 4 §6.
    """
    digest = hashlib.sha256(world_fingerprint().encode())
    manifest = data.get("manifest")
    if isinstance(manifest, dict):
        kept = {k: v for k, v in manifest.items() if k != "seconds"}
        digest.update(json.dumps(kept, sort_keys=True, default=str).encode())
    else:
        for split in SPLITS:
            part = data[split]
            digest.update(repr(tuple(np.shape(part["frames"]))).encode())
            for key in ("actions", "poses"):
                if key in part:
                    digest.update(np.ascontiguousarray(part[key]).tobytes())
    return digest.hexdigest()[:16]


def load_exploration(
    name: str, image_size: int = 64, root: Path | None = None, build: bool = False
) -> dict:
    """Load a collected exploration data set.

    Parameters
    ----------
    name : {'2k', '30k', '60k'}
    image_size : int
    root : folder holding the data sets (default ``cache_dir()``)
    build : bool
        Collect the data set first when it is missing (default False: raise instead).

    Returns
    -------
    dict
        ``{'train': {...}, 'val': {...}, 'manifest': dict}``; each split has ``frames`` uint8
        (E, 50, S, S, 3) (read-only memory map), ``actions`` int64 (E, 49) (action from frame t to t+1),
        ``poses`` float32 (E, 50, 3), ``collided`` bool (E, 49), ``rooms`` list of E room ids.

    Raises
    ------
    ExplorationDataMissing
        (a FileNotFoundError and ValueError) when the data set is missing, incomplete, corrupt or
        collected in another world (its manifest's ``world`` is not today's ``world_fingerprint()``); the
        message names ``python -m ptzlab collect --dataset NAME``.

    Lesson 5 §2.
    """
    folder = dataset_dir(name, image_size, root)
    command = f"python -m ptzlab collect --dataset {name}" + (
        f" --size {image_size}" if image_size != 64 else ""
    )
    if not _is_complete(folder):
        if build:
            collect_exploration(name, image_size, root)
        else:
            old = _read_manifest(folder)
            if old and old.get("complete") and old.get("world") != world_fingerprint():
                raise ExplorationDataMissing(
                    f"exploration data set D_{name} in {folder} was collected in another world (world "
                    f"{old.get('world')!r}, today {world_fingerprint()!r}); run `{command}` to collect it again"
                )
            raise ExplorationDataMissing(
                f"exploration data set D_{name} at {image_size}px is not collected in "
                f"{folder}; run `{command}` (about a minute for 60k)"
            )
    with open(folder / "manifest.json") as fh:
        manifest = json.load(fh)
    out = {"manifest": manifest}
    try:
        for split in SPLITS:
            info = manifest["splits"][split]
            part = {
                "frames": np.load(folder / f"{split}_frames.npy", mmap_mode="r"),
                "actions": np.load(folder / f"{split}_actions.npy"),
                "poses": np.load(folder / f"{split}_poses.npy"),
                "collided": np.load(folder / f"{split}_collided.npy"),
                "rooms": list(info["rooms"]),
            }
            e = info["episodes"]
            expected = {
                "frames": (e, FRAMES, image_size, image_size, 3),
                "actions": (e, STEPS),
                "poses": (e, FRAMES, 3),
                "collided": (e, STEPS),
            }
            for key, shape in expected.items():
                if part[key].shape != shape:
                    raise ValueError(
                        f"{split}_{key}.npy has shape {part[key].shape}, expected {shape}"
                    )
            if part["frames"].dtype != np.uint8:
                raise ValueError(f"{split}_frames.npy holds {part['frames'].dtype}, expected uint8")
            out[split] = part
    except (OSError, ValueError, KeyError, TypeError, EOFError) as err:
        raise ExplorationDataMissing(
            f"exploration data set in {folder} is corrupt ({err}); "
            f"rebuild it with `{command} --force`"
        ) from err
    return out


def cli(argv: list[str]) -> int:
    """``python -m ptzlab collect --dataset 2k|30k|60k [--size 64] [--force]``. Lesson 4 §6."""
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab collect",
        description="collect the random-exploration data sets D_2k, D_30k, D_60k",
    )
    parser.add_argument("--dataset", required=True, choices=sorted(DATASETS), help="which data set")
    parser.add_argument(
        "--size", type=positive_int, default=64, help="frame side in pixels (default 64)"
    )
    parser.add_argument(
        "--force", action="store_true", help="rebuild even if a complete copy exists"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        check_image_size(args.size, "--size")
    except ValueError as err:
        parser.error(str(err))
    started = time.perf_counter()
    folder = collect_exploration(
        args.dataset, args.size, progress=not args.no_progress, force=args.force
    )
    with open(folder / "manifest.json") as fh:
        manifest = json.load(fh)
    total = sum(s["transitions"] for s in manifest["splits"].values())
    print(
        f"D_{args.dataset}: {total} transitions at {args.size}px in {folder} "
        f"({time.perf_counter() - started:.1f} s this run)"
    )
    return 0
