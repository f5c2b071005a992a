"""Navigation policies: shapes, LSTM state across steps, frozen encoder, training/resume, checkpoints."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.base.checkpoints import CheckpointError, load_checkpoint, save_atomic
from ptzlab.navigation.policy import (
    EndToEndPolicy,
    PTZPolicy,
    RandomPolicy,
    action_one_hot,
    load_policy,
    save_policy,
)
from ptzlab.navigation.training import (
    PolicyTrainConfig,
    SequenceData,
    precompute_ptz_features,
    sample_subtrajectories,
    train_policy,
)
from ptzlab.ptz.crops import pairs_to_input, views_to_input
from ptzlab.ptz.models import PTZEncoder, save_encoder
from ptzlab.training.loop import Plateau

C = 16


def tiny_encoder(seed=0):
    torch.manual_seed(seed)
    return PTZEncoder(width=4, crop_size=C).eval()


def fake_data(episodes=4, frames=12, seed=0):
    rng = np.random.default_rng(seed)
    split = lambda e: {
        "frames": rng.integers(0, 256, (e, frames, C, C, 3), dtype=np.uint8),
        "actions": rng.integers(1, 4, (e, frames - 1)).astype(np.int64),
    }
    return {"train": split(episodes), "val": split(2)}


def test_action_one_hot_codes_none_as_zeros_and_rejects_bad_values():
    oh = action_one_hot(torch.tensor([[-1, 0, 3]]))
    assert oh.shape == (1, 3, 4)
    assert oh[0, 0].sum() == 0 and oh[0, 1, 0] == 1 and oh[0, 2, 3] == 1
    with pytest.raises(ValueError, match="lie in"):
        action_one_hot(torch.tensor([4]))
    with pytest.raises(ValueError, match="integers"):
        action_one_hot(torch.tensor([0.5]))


def test_views_to_input_range_and_bad_input():
    v = np.zeros((2, C, C, 3), np.uint8)
    v[1] = 255
    x = views_to_input(v, C)
    assert x.shape == (2, 3, C, C) and x[0].max() == -1 and x[1].min() == 1
    with pytest.raises(ValueError, match="uint8"):
        views_to_input(v.astype(np.float32), C)
    with pytest.raises(ValueError, match="expects 32x32"):
        views_to_input(v, 32)


def test_pairs_to_input_stacks_current_then_goal_and_checks_both():
    rng = np.random.default_rng(0)
    cur, goal = rng.integers(0, 256, (2, 3, C, C, 3), dtype=np.uint8)
    x = pairs_to_input(cur, goal, C)
    assert x.shape == (3, 6, C, C) and x.dtype == torch.float32
    assert torch.equal(x[:, :3], views_to_input(cur, C)) and torch.equal(
        x[:, 3:], views_to_input(goal, C)
    )
    with pytest.raises(ValueError, match="views are 32x32"):
        pairs_to_input(cur, np.zeros((3, 32, 32, 3), np.uint8), C)


@pytest.mark.parametrize(
    "make", [lambda: PTZPolicy(tiny_encoder()), lambda: EndToEndPolicy(width=2, crop_size=C)]
)
def test_forward_shapes(make):
    policy = make()
    cur = torch.rand(3, 5, 3, C, C) * 2 - 1
    goal = torch.rand(3, 3, C, C) * 2 - 1
    prev = torch.full((3, 5), -1, dtype=torch.int64)
    logits, (h, c) = policy(cur, goal, prev)
    assert logits.shape == (3, 5, 4)
    assert h.shape == (1, 3, policy.hidden_size)
    policy.reset(3)
    a = policy.act(
        np.zeros((3, C, C, 3), np.uint8), np.zeros((3, C, C, 3), np.uint8), np.full(3, -1)
    )
    assert a.shape == (3,) and a.dtype == np.int64 and set(a) <= {0, 1, 2, 3}


def test_ptz_policy_sizes_match_the_paper():
    policy = PTZPolicy(tiny_encoder())
    assert policy.hidden_size == 512 and policy.lstm.input_size == 3 + 4
    e2e = EndToEndPolicy(width=2, crop_size=C)
    assert e2e.hidden_size == 128 and e2e.lstm.input_size == 16 + 4


def test_lstm_carries_state_across_steps_and_resets_between_episodes():
    torch.manual_seed(0)
    policy = PTZPolicy(tiny_encoder()).eval()
    rng = np.random.default_rng(1)
    obs = rng.integers(0, 256, (4, 2, C, C, 3), dtype=np.uint8)
    goal = rng.integers(0, 256, (2, C, C, 3), dtype=np.uint8)
    prev = np.array([[-1, -1], [2, 3], [1, 1], [3, 2]])  # (T=4, B=2)
    policy.reset(2)
    stepped = torch.stack([policy.step_logits(obs[t], goal, prev[t]) for t in range(4)], 1)
    whole, _ = policy(
        torch.stack([views_to_input(obs[t], C) for t in range(4)], 1),
        views_to_input(goal, C),
        torch.as_tensor(prev.T),
    )
    assert torch.allclose(stepped, whole, atol=1e-5)  # state carried = the sequence run at once
    # same inputs at step 0 and step 3 give different logits only because of the carried state
    policy.reset(2)
    first = policy.step_logits(obs[0], goal, prev[0])
    second = policy.step_logits(obs[0], goal, prev[0])
    assert not torch.allclose(first, second)
    policy.reset(2)
    again = policy.step_logits(obs[0], goal, prev[0])
    assert torch.allclose(first, again)


def test_act_before_reset_and_wrong_batch_raise():
    policy = PTZPolicy(tiny_encoder())
    v = np.zeros((2, C, C, 3), np.uint8)
    with pytest.raises(RuntimeError, match="reset"):
        policy.act(v, v, [-1, -1])
    policy.reset(3)
    with pytest.raises(ValueError, match="reset"):
        policy.act(v, v, [-1, -1])


def test_encoder_stays_frozen_and_in_eval_mode_while_training():
    enc = tiny_encoder()
    before = {k: v.clone() for k, v in enc.state_dict().items()}  # includes BN running statistics
    policy = PTZPolicy(enc)
    policy.train()
    assert not policy.encoder.training and policy.lstm.training
    assert all(not p.requires_grad for p in policy.encoder.parameters())
    head_before = policy.head.weight.clone()
    train_policy(
        policy,
        fake_data(),
        PolicyTrainConfig(max_len=3, epochs=2, batch_size=8, val_samples=16),
        device="cpu",
        progress=False,
    )
    for k, v in enc.state_dict().items():
        assert torch.equal(v, before[k]), f"encoder tensor {k} changed during policy training"
    assert not torch.equal(policy.head.weight, head_before)


def test_end_to_end_trunk_does_learn():
    torch.manual_seed(0)
    policy = EndToEndPolicy(width=2, crop_size=C)
    w0 = next(policy.trunk.parameters()).clone()
    train_policy(
        policy,
        fake_data(),
        PolicyTrainConfig(max_len=2, epochs=1, batch_size=8, val_samples=8),
        device="cpu",
        progress=False,
    )
    w1 = next(policy.trunk.parameters())
    assert not torch.equal(w0, w1)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 20), st.integers(2, 60), st.integers(1, 20), st.integers(0, 10_000))
def test_subtrajectories_stay_inside_their_episode(episodes, frames, max_len, seed):
    sub = sample_subtrajectories(episodes, frames, max_len, 64, np.random.default_rng(seed))
    ep, start, length = sub.T
    assert ((0 <= ep) & (ep < episodes)).all()
    assert ((1 <= length) & (length <= min(max_len, frames - 1))).all()
    assert ((start >= 0) & (start + length <= frames - 1)).all()


def test_batch_targets_goals_and_previous_actions():
    data = fake_data(episodes=3, frames=10)
    seq = SequenceData(data["train"], torch.device("cpu"))
    sub = np.array([[1, 2, 3], [0, 5, 1]])
    ep, frame, goal, offset, tgt, prev, mask = seq.batch(sub)
    acts = data["train"]["actions"]
    assert frame[0].tolist() == [2, 3, 4] and goal[0].tolist() == [5, 5, 5]  # goal = last frame s+l
    assert tgt[0].tolist() == acts[1, 2:5].tolist()
    assert prev[0].tolist() == [-1, acts[1, 2], acts[1, 3]]
    assert offset[0].tolist() == [3, 2, 1]
    assert mask[1].tolist() == [True, False, False] and tgt[1, 1:].tolist() == [-100, -100]


def test_precomputed_features_equal_direct_encoder_calls():
    enc = tiny_encoder()
    frames = fake_data(episodes=2, frames=6)["train"]["frames"]
    feats = precompute_ptz_features(enc, frames, max_offset=3, batch_size=5, device="cpu")
    assert feats.shape == (2, 6, 3, 3)
    x = torch.cat([views_to_input(frames[1, 2:3], C), views_to_input(frames[1, 4:5], C)], 1)
    with torch.no_grad():
        assert torch.allclose(feats[1, 2, 1], enc(x)[0], atol=1e-5)
    assert feats[1, 5].abs().sum() == 0  # no goal beyond the episode


class BrightnessEncoder(torch.nn.Module):
    """A stand-in 'PTZ encoder' whose output is the goal view's mean brightness (in [0, 1])."""

    crop_size = C

    def __init__(self):
        super().__init__()
        self.dummy = torch.nn.Parameter(torch.zeros(1))

    def forward(self, x):
        return ((x[:, 3:].mean((1, 2, 3)) + 1) / 2)[:, None].expand(-1, 3) + self.dummy


def test_training_lowers_loss_on_learnable_data():
    """Actions that follow from the goal view (bright goal -> forward, dark -> turn) are learnt."""
    rng = np.random.default_rng(0)
    level = rng.integers(0, 2, (8, 12)) * 200 + 20
    frames = np.broadcast_to(level[:, :, None, None, None], (8, 12, C, C, 3)).astype(np.uint8)
    actions = np.where(level[:, 1:] > 127, 1, 2).astype(
        np.int64
    )  # depends on the next (goal) frame
    data = {
        "train": {"frames": frames, "actions": actions},
        "val": {"frames": frames, "actions": actions},
    }
    torch.manual_seed(0)
    policy = PTZPolicy(BrightnessEncoder(), hidden_size=32)
    info = train_policy(
        policy,
        data,
        PolicyTrainConfig(max_len=1, epochs=15, batch_size=32, lr=1e-2, val_samples=64),
        device="cpu",
        progress=False,
    )
    hist = info["history"]
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]
    assert max(h["val_acc"] for h in hist) > 0.95
    assert info["best_epoch"] == int(np.argmin([h["val_loss"] for h in hist])) + 1


def test_resume_after_interruption_matches_an_uninterrupted_run(tmp_path):
    cfg = PolicyTrainConfig(max_len=3, epochs=3, batch_size=8, val_samples=16, seed=3)
    data = fake_data()

    def fresh():
        torch.manual_seed(0)
        return PTZPolicy(tiny_encoder())

    full = train_policy(fresh(), data, cfg, device="cpu", progress=False)

    class Killed(Exception):
        pass

    def kill_at_2(msg):
        if msg.startswith("epoch 2/"):
            raise Killed

    ck = tmp_path / "state.pt"
    with pytest.raises(Killed):
        train_policy(fresh(), data, cfg, checkpoint=ck, device="cpu", progress=False, log=kill_at_2)
    resumed = train_policy(fresh(), data, cfg, checkpoint=ck, device="cpu", progress=False)
    assert resumed["epochs_done"] == 3
    for a, b in zip(full["history"], resumed["history"]):
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=1e-5)
    other = PolicyTrainConfig(max_len=3, epochs=4, batch_size=8, val_samples=16, seed=3)
    with pytest.raises(CheckpointError, match="another configuration"):
        train_policy(fresh(), data, other, checkpoint=ck, device="cpu", progress=False)


def test_bad_training_config_and_data():
    with pytest.raises(ValueError, match="max_len"):
        train_policy(
            PTZPolicy(tiny_encoder()), fake_data(), PolicyTrainConfig(max_len=0), device="cpu"
        )
    with pytest.raises(ValueError, match="'val' split"):
        train_policy(
            PTZPolicy(tiny_encoder()),
            {"train": fake_data()["train"]},
            PolicyTrainConfig(),
            device="cpu",
        )


def test_save_load_roundtrip_and_crop_size_mismatch(tmp_path):

    enc = tiny_encoder()
    enc_path = save_encoder(enc, tmp_path / "enc.pt")
    torch.manual_seed(0)
    policy = PTZPolicy(enc, encoder_name="all_noise", encoder_path=enc_path).eval()
    path = save_policy(policy, tmp_path / "p.pt", compact=False, data="2k")
    loaded = load_policy(path, device="cpu")
    assert loaded.meta["data"] == "2k" and loaded.encoder_name == "all_noise"
    cur = torch.rand(2, 3, 3, C, C) * 2 - 1
    prev = torch.full((2, 3), -1)
    assert torch.allclose(
        policy(cur, cur[:, 0], prev)[0], loaded(cur, cur[:, 0], prev)[0], atol=1e-6
    )
    with pytest.raises(CheckpointError, match="crop size"):
        load_policy(path, encoder=PTZEncoder(width=4, crop_size=32), device="cpu")
    e2e = EndToEndPolicy(width=2, crop_size=C).eval()
    p2 = save_policy(e2e, tmp_path / "e.pt")  # compact float16 weights
    l2 = load_policy(p2, device="cpu")
    assert isinstance(l2, EndToEndPolicy) and l2.lstm.weight_ih_l0.dtype == torch.float32
    assert torch.allclose(e2e(cur, cur[:, 0], prev)[0], l2(cur, cur[:, 0], prev)[0], atol=5e-2)


def test_load_policy_rejects_foreign_and_corrupt_files(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_policy(bad)

    enc_file = save_encoder(tiny_encoder(), tmp_path / "enc.pt")
    with pytest.raises(CheckpointError, match="expected 'policy'"):
        load_policy(enc_file)


def test_random_policy_is_seeded_and_validates():
    v = np.zeros((5, C, C, 3), np.uint8)
    a, b = RandomPolicy(seed=1), RandomPolicy(seed=1)
    a.reset(5)
    b.reset(5)
    assert (a.act(v, v, None) == b.act(v, v, None)).all()
    two = RandomPolicy(seed=0, actions=(1, 2))
    two.reset(5)
    assert set(np.concatenate([two.act(v, v, None) for _ in range(20)])) == {1, 2}
    with pytest.raises(ValueError, match="subset"):
        RandomPolicy(actions=(4,))


def test_stateless_policy_forgets_between_steps_and_ignores_the_previous_action():
    policy = PTZPolicy(tiny_encoder(), stateless=True).eval()
    v = np.random.default_rng(0).integers(0, 256, (2, C, C, 3), dtype=np.uint8)
    policy.reset(2)
    a = policy.step_logits(v, v, [-1, -1])
    b = policy.step_logits(v, v, [1, 3])
    assert torch.allclose(a, b)
    assert policy.config()["stateless"] is True


def test_sampled_actions_are_seeded_per_reset_and_follow_the_softmax():
    policy = PTZPolicy(tiny_encoder(), hidden_size=8).eval()
    policy.set_action_selection("sample", 5)
    v = np.random.default_rng(0).integers(0, 256, (400, C, C, 3), dtype=np.uint8)
    policy.reset(400)
    first = policy.act(v, v, np.full(400, -1))
    policy.reset(400)
    assert (policy.act(v, v, np.full(400, -1)) == first).all()  # same seed, same draws
    policy.reset(400)
    probs = torch.softmax(policy.step_logits(v, v, np.full(400, -1)), -1).mean(0).numpy()
    freq = np.bincount(first, minlength=4) / 400
    assert np.abs(freq - probs).max() < 0.1


def test_early_stopping_stops_on_a_plateau_and_keeps_the_lowest():
    stop = Plateau(patience=2, min_delta=0.01)
    lowest = [stop.update(v) for v in (1.0, 0.9, 0.895, 0.893)]  # under 1 % twice after 0.9
    assert lowest == [True, True, True, True] and stop.should_stop
    stop = Plateau(patience=2, min_delta=0.01)
    for v in (1.0, 0.9, 0.95, 0.8):  # a 1 % improvement resets the count
        stop.update(v)
    assert not stop.should_stop and stop.best == 0.8
    assert not Plateau(None).should_stop


def test_training_stops_at_a_plateau_with_the_best_weights():
    data = fake_data()
    torch.manual_seed(0)
    policy = PTZPolicy(tiny_encoder(), hidden_size=8)
    cfg = PolicyTrainConfig(
        max_len=1, epochs=200, batch_size=8, val_samples=16, lr=1e-5, patience=1, min_delta=0.5
    )
    info = train_policy(policy, data, cfg, device="cpu", progress=False)
    assert (
        info["stopped"] == "plateau" and len(info["history"]) == 2
    )  # no 50 % gain: stop after one more
    best = min(info["history"], key=lambda h: h["val_loss"])
    assert info["best_val_loss"] == best["val_loss"] and info["best_step"] == best["step"]
    # the kept weights give the best validation loss again
    again = train_policy(
        policy,
        data,
        PolicyTrainConfig(max_len=1, epochs=1, batch_size=8, val_samples=16, lr=1e-12),
        device="cpu",
        progress=False,
    )
    assert again["history"][0]["val_loss"] == pytest.approx(best["val_loss"], rel=1e-3)


def test_the_time_cap_is_honoured_and_validation_runs_within_an_epoch():
    torch.manual_seed(0)
    cfg = PolicyTrainConfig(max_len=1, epochs=50, batch_size=4, val_samples=8, max_seconds=1e-9)
    info = train_policy(
        PTZPolicy(tiny_encoder(), hidden_size=8), fake_data(), cfg, device="cpu", progress=False
    )
    assert info["stopped"] == "max_seconds" and len(info["history"]) == 1
    cfg = PolicyTrainConfig(max_len=1, epochs=1, batch_size=4, val_samples=8, val_every=0.25)
    info = train_policy(
        PTZPolicy(tiny_encoder(), hidden_size=8), fake_data(), cfg, device="cpu", progress=False
    )
    assert (
        len(info["history"]) == 4 and info["history"][0]["epoch"] < 1 and info["epochs_done"] == 1
    )
    with pytest.raises(ValueError, match="patience"):
        PolicyTrainConfig(patience=0).validate()


def test_action_selection_is_stored_and_load_policy_acts_that_way(tmp_path):
    torch.manual_seed(0)
    policy = PTZPolicy(tiny_encoder(), hidden_size=8).eval()
    with torch.no_grad():
        policy.head.weight.mul_(0.01)  # near-uniform softmax: draws differ from argmax
    enc = tmp_path / "enc.pt"
    save_encoder(policy.encoder, enc)
    policy.encoder_path = str(enc)
    v = np.random.default_rng(0).integers(0, 256, (64, C, C, 3), dtype=np.uint8)
    prev = np.full(64, -1)
    with pytest.raises(ValueError, match="action selection"):
        policy.set_action_selection("greedy")
    save_policy(policy.set_action_selection("sample", 7), tmp_path / "s.pt", compact=False)
    save_policy(policy.set_action_selection("argmax"), tmp_path / "a.pt", compact=False)
    sampled, greedy = (
        load_policy(tmp_path / "s.pt", device="cpu"),
        load_policy(tmp_path / "a.pt", device="cpu"),
    )
    assert (sampled.action_selection, sampled.sampling_seed, greedy.action_selection) == (
        "sample",
        7,
        "argmax",
    )
    sampled.reset(64)
    first = sampled.act(v, v, prev)
    sampled.reset(64)
    assert (sampled.act(v, v, prev) == first).all()  # reproducible under its seed
    greedy.reset(64)
    assert (greedy.act(v, v, prev) != first).any()  # and not the argmax
    ck = load_checkpoint(
        tmp_path / "s.pt", kind="policy"
    )  # a file written before the field existed
    for key in ("action_selection", "sampling_seed"):
        ck["config"].pop(key)
    save_atomic(ck, tmp_path / "old.pt")
    assert load_policy(tmp_path / "old.pt", device="cpu").action_selection == "argmax"


def test_policy_and_encoder_training_states_share_one_format(tmp_path):
    from ptzlab.training.loop import STATE_KEYS, read_training_state
    from ptzlab.training.train import train_ptz

    cfg = PolicyTrainConfig(max_len=2, epochs=1, batch_size=8, val_samples=8)
    train_policy(
        PTZPolicy(tiny_encoder(), hidden_size=8),
        fake_data(),
        cfg,
        checkpoint=tmp_path / "p.pt",
        device="cpu",
        progress=False,
    )
    images = np.random.default_rng(0).integers(0, 256, (4, 2 * C, 2 * C, 3), dtype=np.uint8)
    train_ptz(
        images,
        crop_size=C,
        width=4,
        batch_size=4,
        max_steps=2,
        val_pairs=8,
        device="cpu",
        progress=False,
        checkpoint=tmp_path / "e.state",
    )
    policy_state = read_training_state(tmp_path / "p.pt", "policy_train_state")
    encoder_state = read_training_state(tmp_path / "e.state", "train_state")
    for state in (policy_state, encoder_state):
        assert set(STATE_KEYS) <= set(state) and set(state["plateau"]) == {
            "best",
            "reference",
            "bad",
        }
    assert (
        policy_state["step"] == policy_state["history"][-1]["step"] and encoder_state["step"] == 2
    )
    del policy_state["plateau"]
    save_atomic(policy_state, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match=r"old\.pt.*without \['plateau'\]"):
        train_policy(
            PTZPolicy(tiny_encoder(), hidden_size=8),
            fake_data(),
            cfg,
            checkpoint=tmp_path / "old.pt",
            device="cpu",
            progress=False,
        )


def test_the_sampling_alias_is_gone_and_selection_goes_through_its_checks():
    policy = PTZPolicy(tiny_encoder(), hidden_size=8)
    assert not hasattr(policy, "sampling")
    with pytest.raises(ValueError, match="action selection"):
        policy.set_action_selection("softmax")


def test_the_search_rule_turns_left_on_no_overlap_and_is_stored(tmp_path):
    """Within the radius of (0, 0) the rule's policy turns left by argmax and by every draw; elsewhere it is
    the head; the radius travels in the checkpoint and a foreign one is a CheckpointError."""
    torch.manual_seed(0)
    policy = PTZPolicy(tiny_encoder(), hidden_size=8, stateless=True).eval()
    feats = torch.tensor([[0.0, 0.0, 0.0], [0.05, 0.05, 0.3], [0.5, 0.5, 0.8]])
    logits = torch.randn(3, 4)
    assert torch.equal(policy.search_rule(feats, logits), logits)  # no rule: the head's own logits
    policy.set_search_rule(
        10.0
    )  # 10 px at crop 16: (0.05, 0.05) is 1.1 px away, (0.5, 0.5) 11.3 px
    ruled = policy.search_rule(feats, logits)
    assert ruled[:2].argmax(-1).tolist() == [2, 2] and torch.equal(ruled[2], logits[2])
    assert torch.multinomial(torch.softmax(ruled[:2], -1), 50, replacement=True).eq(2).all()
    with pytest.raises(ValueError, match="search rule radius"):
        policy.set_search_rule(-1)
    enc = tmp_path / "enc.pt"
    save_encoder(policy.encoder, enc)
    policy.encoder_path = str(enc)
    save_policy(policy, tmp_path / "rule.pt")
    assert load_policy(tmp_path / "rule.pt", device="cpu").search_rule_px == 10.0
    assert (
        "search_rule_px" not in PTZPolicy(tiny_encoder()).config()
    )  # the paper's policies: as before
    ck = load_checkpoint(tmp_path / "rule.pt", kind="policy")
    ck["config"]["search_rule_px"] = "near"
    save_atomic(ck, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="search_rule_px"):
        load_policy(tmp_path / "bad.pt", device="cpu")
