"""Search pairs: goals certified out of view by the recorded poses (or another room), their labels, training."""

import numpy as np
import pytest
import torch

from ptzlab.navigation import search_pairs
from ptzlab.navigation import training as policy_training
from ptzlab.navigation.policy import EndToEndPolicy, PTZPolicy
from ptzlab.navigation.search_pairs import (
    SearchPairsUnavailable,
    SearchPool,
    SearchSettings,
    certified_out_of_view,
    draw_search_pool,
    search_labels,
)
from ptzlab.navigation.training import PolicyTrainConfig, train_policy
from ptzlab.ptz.models import PTZEncoder
from ptzlab.world.physics import FORWARD, TURN_LEFT, TURN_RIGHT
from ptzlab.world.ptz_geometry import true_ptz
from ptzlab.world.rooms import get_layout

C = 16


def explored_split(room="train-0", episodes=4, frames=12, seed=0, size=C):
    """A few random-exploration episodes in ``room`` with their poses (as ``load_exploration`` returns)."""
    from ptzlab.world.explore import explore
    from ptzlab.world.physics import Physics
    from ptzlab.world.render import render_views

    layout = get_layout(room)
    rng = np.random.default_rng(seed)
    poses, actions, _ = explore(
        Physics(layout), layout.sample_free_poses(episodes, rng), frames - 1, rng
    )
    views = render_views(layout, poses.reshape(-1, 3), size).reshape(
        episodes, frames, size, size, 3
    )
    return {
        "frames": views,
        "actions": actions,
        "poses": poses.astype(np.float32),
        "rooms": [room] * episodes,
    }


def test_every_pool_step_is_out_of_view_by_the_geometry():
    split = explored_split()
    items = draw_search_pool(split, SearchSettings(0.3, pool=300), max_len=5, seed=0)
    assert items.shape == (300, 5)
    layout = get_layout("train-0")
    for ep, start, length, gep, gframe in items:
        assert 1 <= length <= 5 and start + length <= 11
        cur = split["poses"][ep, start : start + length]
        goal = np.repeat(split["poses"][gep, gframe][None], length, 0)
        assert np.all(true_ptz(layout, cur, goal, 0.0) == 0)  # not in view at any zoom


def test_an_uncertified_pair_never_enters_the_pool(monkeypatch):
    """Whatever the certifier rejects is never drawn: with every same-room pair rejected, one room is an error,
    and with a second room only cross-room pairs are kept."""
    split = explored_split()
    monkeypatch.setattr(
        search_pairs, "true_ptz", lambda layout, p, g, z: np.ones((len(p), 3))
    )  # all "in view"
    with pytest.raises(ValueError, match="found only 0 certified"):
        draw_search_pool(split, SearchSettings(0.3, pool=50), 3, 0, max_rounds=3)
    other = explored_split("train-3", seed=1)
    two = {k: np.concatenate([split[k], other[k]]) for k in ("frames", "actions", "poses")}
    two["rooms"] = split["rooms"] + other["rooms"]
    items = draw_search_pool(two, SearchSettings(0.3, pool=100), 3, 0)
    rooms = np.asarray(two["rooms"])
    assert np.all(rooms[items[:, 0]] != rooms[items[:, 3]])


def test_a_split_without_poses_or_another_room_is_a_named_error():
    split = explored_split()
    no_poses = {k: v for k, v in split.items() if k != "poses"}
    with pytest.raises(SearchPairsUnavailable, match="another room or recorded poses"):
        draw_search_pool(no_poses, SearchSettings(0.2), 1, 0)
    assert not certified_out_of_view(["a"], None, ["a"], None)[
        0
    ]  # same room, no poses: never certified
    assert certified_out_of_view(["a"], None, ["b"], None)[0]


def test_settings_are_checked():
    for bad in (
        dict(share=0.0),
        dict(share=1.0),
        dict(share=0.2, label="stop"),
        dict(share=0.2, pool=0),
    ):
        with pytest.raises(ValueError):
            SearchSettings(**bad).validate()
    assert SearchSettings(0.25).count(64) == 16 and SearchSettings(0.01).count(8) == 1
    with pytest.raises(ValueError, match="unknown fields"):
        PolicyTrainConfig(search={"share": 0.2, "colour": 1}).validate()


def test_labels_turn_left_or_continue_the_last_turn():
    prev = np.array([[-1, TURN_RIGHT, FORWARD, TURN_LEFT], [-1, FORWARD, FORWARD, FORWARD]])
    assert np.all(search_labels(prev, "turn_left") == TURN_LEFT)
    assert search_labels(prev, "continue_turn").tolist() == [
        [TURN_LEFT, TURN_RIGHT, TURN_RIGHT, TURN_LEFT],
        [TURN_LEFT] * 4,
    ]
    split = explored_split()
    items = draw_search_pool(split, SearchSettings(0.3, pool=64), 4, 0)
    pool = SearchPool(items, split["actions"], "continue_turn", "cpu")
    ep, frame, gep, gframe, prev_t, target, mask = pool.batch(np.arange(64))
    assert torch.all(prev_t[:, 0] == -1) and torch.all(target[~mask] == search_pairs.IGNORED)
    assert torch.all(target[mask] != FORWARD)  # a search label is always a turn


def test_the_paper_recipe_is_unchanged_and_search_training_runs():
    """``search=None`` leaves the recipe (and so every shipped row's provenance) as it was; with search pairs
    the recipe records them and both families train on certified pairs."""
    assert "search" not in PolicyTrainConfig().recipe()
    assert PolicyTrainConfig(search={"share": 0.3}).recipe()["search"] == {"share": 0.3}
    data = {"train": explored_split(seed=2), "val": explored_split("train-1", episodes=2, seed=3)}
    torch.manual_seed(0)
    enc = PTZEncoder(width=4, crop_size=C).eval()
    cfg = dict(
        max_len=3,
        epochs=2,
        batch_size=8,
        val_samples=16,
        search={"share": 0.25, "label": "turn_left", "pool": 32},
    )
    info = train_policy(
        PTZPolicy(enc), data, PolicyTrainConfig(**cfg), device="cpu", progress=False
    )
    assert len(info["history"]) == 2 and np.isfinite(info["best_val_loss"])
    info = train_policy(
        EndToEndPolicy(width=2, crop_size=C),
        data,
        PolicyTrainConfig(**cfg),
        device="cpu",
        progress=False,
    )
    assert np.isfinite(info["best_val_loss"])


def test_search_pool_features_equal_direct_encoder_calls():
    split = explored_split()
    torch.manual_seed(0)
    enc = PTZEncoder(width=4, crop_size=C).eval()
    pool = SearchPool(
        draw_search_pool(split, SearchSettings(0.3, pool=16), 3, 0),
        split["actions"],
        "turn_left",
        "cpu",
    )
    frames = torch.from_numpy(np.array(split["frames"]))
    feats = policy_training.search_pool_features(enc, frames, pool, device="cpu")
    ep, start, length, gep, gframe = pool.items[5]
    from ptzlab.ptz.crops import views_to_input

    x = torch.cat(
        [
            views_to_input(frames[ep, start : start + length], C),
            views_to_input(frames[[gep] * length, [gframe] * length], C),
        ],
        1,
    )
    with torch.no_grad():
        assert torch.allclose(feats[5, :length], enc(x).float(), atol=1e-5)
    assert torch.all(feats[5, length:] == 0)
