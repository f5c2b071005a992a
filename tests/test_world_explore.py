"""Random-exploration data: the policy's rules, data-set shapes and manifest, frame/action semantics, errors."""

import json

import numpy as np
import pytest

from ptzlab.world import explore as ex
from ptzlab.world import get_layout
from ptzlab.world.physics import FORWARD, TURN_LEFT, TURN_RIGHT, Physics
from ptzlab.world.render import render_views

SIZE = 16


@pytest.fixture(scope="module")
def d2k(tmp_path_factory):
    root = tmp_path_factory.mktemp("explore")
    ex.collect_exploration("2k", SIZE, root=root, progress=False)
    return root, ex.load_exploration("2k", SIZE, root=root)


def test_dataset_specs_match_the_design():
    count = lambda name, split: sum(c for _, c in ex.DATASETS[name][split])
    assert (count("2k", "train"), count("2k", "val")) == (20, 20)
    assert ex.DATASETS["2k"]["train"][0][0] != ex.DATASETS["2k"]["val"][0][0]
    assert (count("30k", "train"), count("30k", "val")) == (400, 200)
    assert (count("60k", "train"), count("60k", "val")) == (1000, 200)
    assert sum(count("60k", s) for s in ex.SPLITS) * ex.STEPS == 58_800
    assert len({r for r, _ in ex.DATASETS["60k"]["train"]}) == 10


def test_shapes_dtypes_and_manifest(d2k):
    root, data = d2k
    for split in ex.SPLITS:
        part = data[split]
        assert part["frames"].shape == (20, 50, SIZE, SIZE, 3) and part["frames"].dtype == np.uint8
        assert part["actions"].shape == (20, 49) and part["actions"].dtype == np.int64
        assert part["poses"].shape == (20, 50, 3) and part["poses"].dtype == np.float32
        assert part["collided"].shape == (20, 49) and part["collided"].dtype == bool
        assert set(np.unique(part["actions"])) <= {FORWARD, TURN_LEFT, TURN_RIGHT}
    assert data["train"]["rooms"] == ["train-0"] * 20 and data["val"]["rooms"] == ["train-1"] * 20
    manifest = json.loads((ex.dataset_dir("2k", SIZE, root) / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["image_size"] == SIZE
    assert manifest["splits"]["train"]["transitions"] == 980


def test_frame_t_plus_one_is_the_render_after_action_t(d2k):
    _, data = d2k
    part = data["train"]
    layout = get_layout("train-0")
    physics = Physics(layout)
    for e in (0, 7, 19):
        poses = part["poses"][e].astype(np.float64)
        np.testing.assert_array_equal(render_views(layout, poses, SIZE), part["frames"][e])
        for t in range(ex.STEPS):
            new, collided = physics.move(poses[t], part["actions"][e, t])
            np.testing.assert_allclose(new[:2], poses[t + 1, :2], atol=1e-4)
            assert abs(np.angle(np.exp(1j * (new[2] - poses[t + 1, 2])))) < 1e-4
            assert collided == part["collided"][e, t]


def test_exploration_policy_rules():
    layout = get_layout("train-5")
    rng = np.random.default_rng(0)
    starts = layout.sample_free_poses(200, rng)
    poses, actions, collided = ex.explore(Physics(layout), starts, 49, rng)
    assert poses.shape == (200, 50, 3) and actions.shape == (200, 49)
    assert collided.any()
    followed = 0
    for e in range(200):
        a, c = actions[e], collided[e]
        assert not c[a != FORWARD].any()  # only forward moves collide
        # after a collision the agent turns one way at least 5 times (fewer only at the episode's end)
        for t in np.flatnonzero(c):
            turn = a[t + 1 : t + 6]
            if len(turn):
                assert turn[0] in (TURN_LEFT, TURN_RIGHT) and (turn == turn[0]).all()
                followed += 1
    assert followed > 20
    # all three primitives occur (turns dominate: every collision adds 5-12 of them)
    counts = np.bincount(actions.ravel(), minlength=4)
    assert counts[0] == 0 and counts[1:].min() > 0.1 * counts.sum()


def test_loading_a_missing_dataset_names_the_command(tmp_path):
    with pytest.raises(ex.ExplorationDataMissing, match="python -m ptzlab collect --dataset 30k"):
        ex.load_exploration("30k", root=tmp_path)
    with pytest.raises(FileNotFoundError):
        ex.load_exploration("60k", root=tmp_path)
    with pytest.raises(ValueError, match="unknown exploration data set"):
        ex.load_exploration("5k", root=tmp_path)


def test_incomplete_or_corrupt_dataset_is_not_loaded(d2k, tmp_path):
    folder = ex.dataset_dir("2k", SIZE, tmp_path)
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps({"complete": False}))
    with pytest.raises(ex.ExplorationDataMissing, match="not collected"):
        ex.load_exploration("2k", SIZE, root=tmp_path)
    root, _ = d2k
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    target = ex.dataset_dir("2k", SIZE, copy) / "val_actions.npy"
    np.save(target, np.zeros((3, 3), np.int64))
    with pytest.raises(ex.ExplorationDataMissing, match="corrupt"):
        ex.load_exploration("2k", SIZE, root=copy)


def test_collect_is_deterministic_and_reuses_a_complete_copy(d2k, tmp_path):
    root, data = d2k
    folder = ex.collect_exploration("2k", SIZE, root=tmp_path, progress=False)
    again = ex.load_exploration("2k", SIZE, root=tmp_path)
    np.testing.assert_array_equal(again["train"]["actions"], data["train"]["actions"])
    np.testing.assert_array_equal(again["val"]["frames"], data["val"]["frames"])
    stamp = (folder / "manifest.json").stat().st_mtime_ns
    ex.collect_exploration("2k", SIZE, root=tmp_path, progress=False)
    assert (folder / "manifest.json").stat().st_mtime_ns == stamp
    assert not list(tmp_path.glob("*.tmp-*"))


def test_cli_collects_into_the_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PTZLAB_CACHE", str(tmp_path))
    assert ex.cli(["--dataset", "2k", "--size", str(SIZE), "--no-progress"]) == 0
    assert "1960 transitions" in capsys.readouterr().out
    assert ex.load_exploration("2k", SIZE)["train"]["frames"].shape[0] == 20
    with pytest.raises(SystemExit):
        ex.cli(["--dataset", "7k"])


def test_explore_through_the_env_equals_the_walk_on_the_physics():
    """The env-stepped walk gives exactly the poses, actions and collisions of ``move_batch`` applied directly."""
    from ptzlab.bench.collect import explore_direct

    layout = get_layout("train-7")
    starts = layout.sample_free_poses(30, np.random.default_rng(5))
    got = ex.explore(Physics(layout), starts, 49, np.random.default_rng(6))
    want = explore_direct(Physics(layout), starts, 49, np.random.default_rng(6))
    for a, b in zip(got, want):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def test_explore_bad_input_raises():
    layout = get_layout("train-0")
    seg = layout.walls[0]
    wall_pose = [(seg[0] + seg[2]) / 2, (seg[1] + seg[3]) / 2, 0.0]
    free = layout.sample_free_poses(2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="pose .* of agent 1 in room train-0 is not valid"):
        ex.explore(Physics(layout), np.stack([free[0], wall_pose]), 5)
    with pytest.raises(ValueError, match="starts must have shape"):
        ex.explore(Physics(layout), free[:, :2], 5)
    with pytest.raises(ValueError, match="steps"):
        ex.explore(Physics(layout), free, -1)
    poses, actions, collided = ex.explore(Physics(layout), free[:0], 5)
    assert poses.shape == (0, 6, 3) and actions.shape == (0, 5) and collided.shape == (0, 5)
    poses, actions, _ = ex.explore(Physics(layout), free, 0)
    assert poses.shape == (2, 1, 3) and actions.shape == (2, 0)
    np.testing.assert_allclose(poses[:, 0], free)


def test_a_copy_of_another_world_is_not_loaded_and_the_fingerprint_names_the_content(
    d2k, monkeypatch
):
    root, data = d2k
    manifest = json.loads((ex.dataset_dir("2k", SIZE, root) / "manifest.json").read_text())
    assert manifest["world"] == ex.world_fingerprint()
    fp = ex.exploration_fingerprint(data)
    assert fp == ex.exploration_fingerprint(ex.load_exploration("2k", SIZE, root=root))
    monkeypatch.setattr(ex, "world_fingerprint", lambda: "another-world")
    with pytest.raises(ex.ExplorationDataMissing, match="another world"):
        ex.load_exploration("2k", SIZE, root=root)
    assert ex.exploration_fingerprint(data) != fp
