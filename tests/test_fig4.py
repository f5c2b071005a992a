"""Figure 4 driver: the policy list, fig4.json merging, plots, and a tiny end-to-end smoke run."""

import json

import numpy as np
import pytest
import torch

from ptzlab.paper import numbers as paper
from ptzlab.paper import plots, results
from ptzlab.paper.fig4 import driver as fig4

SIZE = 16


def tiny_exploration(episodes=3, frames=12, seed=0):
    """A few short random-exploration episodes rendered at 16 px (same rule as ptzlab.world.explore)."""
    from ptzlab.world.explore import explore
    from ptzlab.world.physics import Physics
    from ptzlab.world.render import render_views
    from ptzlab.world.rooms import get_layout

    out = {}
    for split, room in (("train", "train-0"), ("val", "train-1")):
        layout = get_layout(room)
        rng = np.random.default_rng([seed, len(split)])
        poses, actions, collided = explore(
            Physics(layout), layout.sample_free_poses(episodes, rng), frames - 1, rng
        )
        views = render_views(layout, poses.reshape(-1, 3), SIZE).reshape(
            episodes, frames, SIZE, SIZE, 3
        )
        out[split] = {
            "frames": views,
            "actions": actions,
            "poses": poses.astype(np.float32),
            "collided": collided,
            "rooms": [room] * episodes,
        }
    return out


def test_specs_cover_figure_4_a_and_b():
    names = [s.name for s in results.all_specs()]
    assert len(names) == len(set(names)) == 3 + 9 + 11
    assert "2k_ptz_lstm_1_all_noise_wide_zoom" in names  # beyond the paper: the far-goal encoder
    assert "2k_ptz_lstm_1_all_noise_plus" in names  # beyond the paper: the wider noise mix
    assert "2k_ptz_lstm_1_all_noise_tiled" in names  # and with tiled noise
    assert len(plots.ABLATION_COLOURS) >= len(
        results.ABLATION_ENCODERS
    )  # every bar of panel (b) has a colour
    assert names[:3] == ["2k_ptz_lstm_1", "2k_ptz_lstm_5", "2k_ptz_lstm_15"]
    assert "60k_lstm_15" in names and "2k_ptz_lstm_1_fractal" in names
    e2e = [s for s in results.all_specs() if s.encoder is None]
    assert {s.data for s in e2e} == {"2k", "30k", "60k"} and {s.max_len for s in e2e} == {1, 5, 15}
    assert [s.name for s in fig4.select_specs("2k_lstm_1, 60k_lstm_5")] == [
        "2k_lstm_1",
        "60k_lstm_5",
    ]
    with pytest.raises(ValueError, match="unknown Figure 4 policies"):
        fig4.select_specs(["2k_lstm_2"])


def test_end_to_end_budget_is_equal_across_data_sets():
    b = fig4.Fig4Budget(e2e_samples=12_000, e2e_epochs=3, e2e_pairs_per_batch=120)
    cfgs = {s.name: fig4.train_config(s, b, 0) for s in results.all_specs() if s.encoder is None}
    for L in (1, 5, 15):
        seen = {
            d: cfgs[f"{d}_lstm_{L}"].samples_per_epoch * cfgs[f"{d}_lstm_{L}"].epochs
            for d in results.DATA_SETS
        }
        assert len(set(seen.values())) == 1  # same sub-trajectories whatever the data set
        pairs = seen["2k"] * (L + 1) / 2
        assert pairs == pytest.approx(12_000, rel=0.05)


def test_merge_result_replaces_by_name_and_keeps_the_paper_order(tmp_path):
    path = tmp_path / "fig4.json"
    row = lambda name, s: {"name": name, "success": s, "ci95": [0, 1], "spl": s, "episodes": 10}
    results.merge_fig4(path, row("60k_lstm_15", 0.5))
    results.merge_fig4(path, row("2k_ptz_lstm_1", 0.7))
    data = results.merge_fig4(path, row("60k_lstm_15", 0.6), protocol={"seed": 0})
    assert [r["name"] for r in data["policies"]] == ["2k_ptz_lstm_1", "60k_lstm_15"]
    assert data["policies"][1]["success"] == 0.6 and json.loads(path.read_text())["protocol"] == {
        "seed": 0
    }
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        results.load_fig4(tmp_path / "bad.json")


def test_plots_are_written_for_both_panels(tmp_path):
    rows = [
        {"name": s.name, "success": 0.5, "ci95": [0.4, 0.6], "spl": 0.4, "episodes": 150}
        for s in results.all_specs()
    ]
    paths = plots.plot_fig4({"policies": rows}, tmp_path)
    assert [p.name for p in paths] == ["fig4a_data_efficiency.png", "fig4b_noise_ablation.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    ax = plots.plot_ours_vs_paper({"policies": rows})
    assert len(ax.patches) == 2 * len(paper.PAPER_FIG4)
    table = fig4.results_table({"policies": rows[:2]})
    assert "2k_ptz_lstm_1" in table and "0.86" in table  # the paper's bar next to ours


def test_fig4_smoke_run_trains_evaluates_merges_and_resumes(tmp_path):
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    torch.manual_seed(0)
    save_encoder(PTZEncoder(width=4, crop_size=SIZE), tmp_path / "enc" / "ptz_all_noise.pt")
    data = tiny_exploration()
    calls = []

    def load(name):
        calls.append(name)
        return data

    b = fig4.Fig4Budget(
        ptz_epochs=2,
        ptz_batch=8,
        e2e_width=2,
        e2e_samples=64,
        e2e_epochs=1,
        e2e_pairs_per_batch=16,
        episodes_per_room=1,
        val_samples=16,
    )
    kw = dict(
        only=["2k_ptz_lstm_1", "2k_lstm_1", "2k_ptz_lstm_1_fractal"],
        results_path=tmp_path / "res" / "fig4.json",
        policies_dir=tmp_path / "pol",
        encoders_dir=tmp_path / "enc",
        work_dir=tmp_path / "work",
        budget_override=b,
        load_data=load,
        progress=False,
    )
    logs = []
    out = fig4.run_fig4(log=logs.append, **kw)
    names = [r["name"] for r in out["policies"]]
    assert names == ["2k_ptz_lstm_1", "2k_lstm_1"]  # no fractal encoder here: skipped, said so
    assert any("ptz_fractal.pt is missing" in m for m in logs)
    for r in out["policies"]:
        assert 0 <= r["ci95"][0] <= r["success"] <= r["ci95"][1] <= 1
        assert r["episodes"] == 5 and r["data"] == "2k" and r["max_len"] == 1 and r["machine"]
        recorded_training_time = r["train_seconds"]  # a recorded field, not a speed check
        assert recorded_training_time > 0 and (tmp_path / "pol" / f"{r['name']}.pt").is_file()
    assert out["policies"][0]["encoder"] == "all_noise" and out["policies"][1]["encoder"] is None
    assert out["protocol"]["episodes_per_room"] == 1
    assert (tmp_path / "res" / "fig4a_data_efficiency.png").is_file()
    # the learning-free reference rows, scored on the same episodes
    refs = {r["name"]: r for r in out["references"]}
    assert list(refs) == list(fig4.REFERENCES)
    assert all(
        r["episodes"] == 5 and 0 <= r["ci95"][0] <= r["success"] <= r["ci95"][1] <= 1
        for r in refs.values()
    )
    assert refs["oracle_ptz_rule"]["success"] >= refs["oracle_ptz_rule_protocol_zoom"]["success"]
    assert "reference: oracle_pose" in fig4.results_table(out)
    # a second run finds everything done (except the skipped one) and trains nothing
    logs.clear()
    figure = tmp_path / "res" / "fig4a_data_efficiency.png"
    figure.unlink()
    again = fig4.run_fig4(log=logs.append, **{**kw, "only": ["2k_ptz_lstm_1", "2k_lstm_1"]})
    assert again["policies"] == out["policies"] and any("already in" in m for m in logs)
    assert (
        figure.is_file()
    )  # the figures are redrawn from the results even when nothing is retrained
    # a lost result with its weights kept is re-evaluated from the saved policy, not retrained
    (tmp_path / "res" / "fig4.json").unlink()
    logs.clear()
    third = fig4.run_fig4(log=logs.append, **{**kw, "only": ["2k_lstm_1"]})
    assert any("loaded trained weights" in m for m in logs)
    assert third["policies"][0]["success"] == out["policies"][1]["success"]
    assert third["references"] == out["references"]  # rebuilt with the new file, the same numbers


def test_missing_exploration_data_names_the_collect_command(tmp_path, monkeypatch):
    from ptzlab.ptz.models import PTZEncoder, save_encoder
    from ptzlab.world import explore

    save_encoder(PTZEncoder(width=4, crop_size=SIZE), tmp_path / "ptz_all_noise.pt")
    monkeypatch.setenv("PTZLAB_CACHE", str(tmp_path / "empty_cache"))
    with pytest.raises(
        explore.ExplorationDataMissing, match="python -m ptzlab collect --dataset 2k"
    ):
        fig4.run_fig4(
            only="2k_ptz_lstm_1",
            results_path=tmp_path / "f.json",
            encoders_dir=tmp_path,
            policies_dir=tmp_path / "p",
            work_dir=tmp_path / "w",
            progress=False,
            log=lambda m: None,
            load_data=lambda name: explore.load_exploration(name, root=tmp_path / "empty_cache"),
        )


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--only", "nonsense"], "--only: unknown Figure 4 policies ['nonsense']"),
        (["--only", "2k_ptz_lstm_1,nonsense"], "--only: unknown Figure 4 policies ['nonsense']"),
        (
            ["--episodes-per-room", "0"],
            "argument --episodes-per-room: expected an integer in [1, 10000]",
        ),
        (["--threads", "-2"], "argument --threads: expected an integer in [1, 1024]"),
        (["--seed", "-1"], "argument --seed: expected an integer in [0, 4294967295]"),
    ],
)
def test_cli_rejects_bad_arguments_in_one_line(argv, message, capsys, monkeypatch):
    monkeypatch.setattr(fig4, "run_fig4", lambda *a, **k: pytest.fail("ran before the check"))
    with pytest.raises(SystemExit) as exit_:
        fig4.cli(argv + ["--results", "/nonexistent/fig4.json"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and message in err and "Traceback" not in err


def test_cli_checks_the_results_path_first(tmp_path, capsys, monkeypatch):
    from ptzlab.cli import main

    monkeypatch.setattr(fig4, "run_fig4", lambda *a, **k: pytest.fail("ran before the check"))
    for results_file, message in (
        (tmp_path, "is a folder"),
        (tmp_path / "no" / "fig4.json", "does not exist"),
    ):
        assert main(["fig4", "--results", str(results_file)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert (
            len(err) == 1
            and err[0].startswith("python -m ptzlab fig4: error: --results")
            and message in err[0]
        )
    assert not (tmp_path / "no").exists()


def test_reproduce_runs_stages_in_order_and_summarises(tmp_path, monkeypatch, capsys):
    from ptzlab.paper import reproduce

    ran = []
    for name in reproduce.STAGES:
        monkeypatch.setitem(
            reproduce.STAGE_FUNCTIONS, name, lambda p, s, n=name: ran.append(n) or f"{n} ok"
        )
    done = reproduce.reproduce(reproduce.CLASSROOM, times_path=tmp_path / "reproduce.json")
    assert ran == list(reproduce.STAGES) and done["fig4"][0] == "fig4 ok"
    assert list(json.loads((tmp_path / "reproduce.json").read_text())["stages"]) == list(
        reproduce.STAGES
    )
    assert "stage 4/4 fig4: fig4 ok" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown stages"):
        reproduce.reproduce(reproduce.CLASSROOM, stages=["fig5"])
    t1 = tmp_path / "table1.json"
    t1.write_text(
        json.dumps(
            {
                "rows": [
                    {
                        "train": "all_noise",
                        "domain": "photos",
                        "overlap_iou": [0.91, 0.01],
                        "nonoverlap_success": [0.95, 0.01],
                    }
                ]
            }
        )
    )
    f4 = tmp_path / "fig4.json"
    results.merge_fig4(
        f4,
        {
            "name": "2k_ptz_lstm_1",
            "success": 0.9,
            "ci95": [0.84, 0.94],
            "spl": 0.8,
            "mean_steps": 12.0,
            "episodes": 150,
        },
    )
    text = reproduce.summary(t1, f4)
    assert "| all_noise | 91.0 / 95.0 | - | 92.2 / 93.2 |" in text
    assert "| 2k_ptz_lstm_1 | 0.90 [0.84, 0.94] | - | - | 0.80 | 12.0 | 0.86 |" in text


def test_findings_are_checked_with_numbers():
    rows = {
        "2k_ptz_lstm_1": 0.9,
        "2k_ptz_lstm_1_fractal": 0.8,
        "2k_ptz_lstm_1_shapes": 0.85,
        "2k_ptz_lstm_1_perlin": 0.3,
        "60k_lstm_15": 0.95,
    }
    rows.update({f"{d}_lstm_{L}": 0.2 for d in ("2k", "30k") for L in (1, 5, 15)})
    rows.update({"2k_ptz_lstm_5": 0.5, "2k_ptz_lstm_15": 0.6})
    res = {
        "policies": [
            {"name": n, "success": v, "ci95": [v - 0.05, v + 0.05]} for n, v in rows.items()
        ]
    }
    found = {f["claim"].split(" (")[0]: f for f in fig4.check_findings(res)}
    reach, beat_2k_30k = (
        found["PTZ 2k L=1 success >= 0.86"],
        found["PTZ 2k L=1 beats every end-to-end 2k/30k policy"],
    )
    beat_60k = found["PTZ 2k L=1 beats every end-to-end 60k policy"]
    order, rooms = (
        found["encoders: all noises >= fractal >= shapes >= Perlin"],
        found["all noises beats rooms without non-overlap pairs"],
    )
    assert reach["holds"] is True and beat_2k_30k["holds"] is True
    assert found["PTZ 2k L=1 success >= 0.80"]["holds"] is True
    assert (
        found["PTZ 2k L=1's 95% interval lies above those of every end-to-end 2k/30k policy"][
            "holds"
        ]
        is True
    )
    assert found["PTZ at 2k: L=1 >= L=5 >= L=15"]["holds"] is False  # 0.9, 0.5, 0.6
    assert (
        found["end-to-end L=15: success rises with data, 2k < 30k < 60k"]["holds"] is False
    )  # 0.2, 0.2, 0.95
    assert beat_2k_30k["detail"].startswith("0.90 vs best")
    assert beat_60k["holds"] is None  # 60k_lstm_1 / _5 not measured
    assert order["holds"] is False  # shapes above fractal
    assert rooms["holds"] is None
    text = fig4.findings_text(res)
    assert "DOES NOT HOLD" in text and "not measured" in text


def test_results_record_training_selection_losses_and_wall_time(tmp_path):
    from ptzlab.navigation.policy import ACTION_SELECTIONS, load_policy
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    torch.manual_seed(0)
    save_encoder(PTZEncoder(width=4, crop_size=SIZE), tmp_path / "enc" / "ptz_all_noise.pt")
    data = tiny_exploration()
    b = fig4.Fig4Budget(
        ptz_epochs=3,
        ptz_batch=8,
        e2e_width=2,
        e2e_samples=64,
        e2e_epochs=2,
        e2e_pairs_per_batch=16,
        episodes_per_room=1,
        val_samples=16,
        val_episodes_per_room=1,
        patience=1,
    )
    out = fig4.run_fig4(
        only=["2k_ptz_lstm_1", "2k_lstm_1"],
        results_path=tmp_path / "fig4.json",
        policies_dir=tmp_path / "pol",
        encoders_dir=tmp_path / "enc",
        work_dir=tmp_path / "w",
        budget_override=b,
        load_data=lambda name: data,
        progress=False,
        log=lambda m: None,
        plots=False,
    )
    for r in out["policies"]:
        assert {"train_seconds", "train_steps", "train_epochs", "best_val_loss", "stopped"} <= set(
            r
        )
        assert r["train_steps"] >= 1 and r["stopped"] in ("plateau", "max_seconds", "epochs")
        sel = r["action_selection"]
        assert sel["chosen"] in ACTION_SELECTIONS and set(sel["validation"]) == set(
            ACTION_SELECTIONS
        )
        assert set(sel["test"]) == set(
            ACTION_SELECTIONS
        )  # PTZ 2k L=1 and the only (best) end-to-end policy
        assert sel["test"][sel["chosen"]] == r["success"]
        # the checkpoint acts as it was evaluated
        policy = load_policy(tmp_path / "pol" / f"{r['name']}.pt", device="cpu")
        assert policy.action_selection == sel["chosen"] and policy.sampling_seed == sel["seed"]
        assert set(r["provenance"]) == {"encoder_sha256", "data_fingerprint", "recipe"}
    assert out["policies"][1]["provenance"]["encoder_sha256"] is None
    losses = out["losses"]
    assert set(losses["geometry_cap"]) == set(fig4.REFERENCES)
    assert {"overlap_iou", "says_no_overlap", "visible", "pairs"} <= set(losses["encoder"])
    assert losses["encoder"]["pairs"] == 5 and 0 <= losses["head_perfect_answers"]["success"] <= 1
    assert (
        set(fig4.LOSS_KEYS) <= set(losses)
        and 0 <= losses["head_trained_on_perfect_answers"]["success"] <= 1
    )
    split = losses["goal_in_view_at_start"]
    for key in ("policy", "head_perfect_answers", "head_trained_on_perfect_answers"):
        parts = split[key]
        assert (
            parts["in_view"]["episodes"] == split["episodes"]
            and parts["out_of_view"]["episodes"] == 5 - split["episodes"]
        )
    ptz = next(r for r in out["policies"] if r["name"] == "2k_ptz_lstm_1")
    won = sum((p["success"] or 0) * p["episodes"] for p in split["policy"].values())
    assert won == pytest.approx(ptz["success"] * 5)  # the split re-evaluates the policy as fig4 did
    assert "(e) PTZ 2k L=1, goal in view at the start" in fig4.losses_table(out)
    assert out["run"]["seconds"] > 0 and out["run"]["trained_or_evaluated"] == [
        "2k_ptz_lstm_1",
        "2k_lstm_1",
    ]
    assert "| 2k_ptz_lstm_1 |" in fig4.results_table(out) and " ep, " in fig4.results_table(out)


def test_a_changed_encoder_data_or_recipe_retrains_and_an_unchanged_one_does_not(tmp_path):
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    torch.manual_seed(0)
    enc = tmp_path / "enc" / "ptz_all_noise.pt"
    save_encoder(PTZEncoder(width=4, crop_size=SIZE), enc)
    data = {**tiny_exploration(), "manifest": {"name": "2k", "world": "w0"}}
    b = fig4.Fig4Budget(
        ptz_epochs=2, ptz_batch=8, episodes_per_room=1, val_samples=16, val_episodes_per_room=1
    )

    def run(budget=b, data=data):
        logs = []
        fig4.run_fig4(
            only=["2k_ptz_lstm_1"],
            results_path=tmp_path / "fig4.json",
            policies_dir=tmp_path / "pol",
            encoders_dir=tmp_path / "enc",
            work_dir=tmp_path / "w",
            budget_override=budget,
            load_data=lambda name: data,
            progress=False,
            log=logs.append,
            plots=False,
        )
        return sum("trained in" in m for m in logs), logs

    assert run()[0] == 1
    trained, logs = run()
    assert trained == 0 and any("up to date" in m for m in logs)  # unchanged: kept
    assert json.loads((tmp_path / "fig4.json").read_text())["run"]["trained_or_evaluated"] == [
        "2k_ptz_lstm_1"
    ]
    torch.manual_seed(1)
    save_encoder(PTZEncoder(width=4, crop_size=SIZE), enc)  # another encoder file
    trained, logs = run()
    assert trained == 1 and any("encoder_sha256 changed" in m for m in logs)
    trained, logs = run(
        data={**data, "manifest": {"name": "2k", "world": "w1"}}
    )  # data of another world
    assert trained == 1 and any("data_fingerprint changed" in m for m in logs)
    trained, logs = run(
        budget=fig4.Fig4Budget(**{**b.__dict__, "patience": 3}),
        data={**data, "manifest": {"name": "2k", "world": "w1"}},
    )  # another recipe
    assert trained == 1 and any("recipe changed" in m for m in logs)


def test_references_follow_the_episodes(tmp_path, monkeypatch):
    from ptzlab.world import rooms

    path = tmp_path / "fig4.json"
    b = fig4.Fig4Budget(episodes_per_room=1, val_episodes_per_room=1)
    kw = dict(
        only=["2k_ptz_lstm_1"],
        results_path=path,
        policies_dir=tmp_path / "p",
        encoders_dir=tmp_path / "none",
        work_dir=tmp_path / "w",
        budget_override=b,
        load_data=lambda name: tiny_exploration(),
        progress=False,
        plots=False,
    )
    logs = []
    fig4.run_fig4(log=logs.append, **kw)
    assert any("references evaluated" in m for m in logs)
    logs.clear()
    fig4.run_fig4(log=logs.append, **kw)
    assert not any("references evaluated" in m for m in logs)
    monkeypatch.setattr(rooms, "world_fingerprint", lambda: "another-world")  # the world changed
    logs.clear()
    fig4.run_fig4(log=logs.append, **kw)
    assert any("references evaluated" in m for m in logs)
    assert json.loads(path.read_text())["protocol"]["world"] == "another-world"


def test_results_of_other_episodes_are_removed_and_plot_only_draws_what_is_left(tmp_path, capsys):
    from ptzlab.paper.results import load_fig4, merge_fig4

    data = tiny_exploration()
    b = fig4.Fig4Budget(
        ptz_epochs=2,
        ptz_batch=8,
        e2e_width=2,
        e2e_samples=64,
        e2e_epochs=1,
        e2e_pairs_per_batch=16,
        episodes_per_room=1,
        val_samples=16,
        val_episodes_per_room=1,
        patience=1,
    )
    path = tmp_path / "fig4.json"
    merge_fig4(
        path,
        {
            "name": "60k_lstm_15",
            "success": 0.9,
            "ci95": [0.8, 1.0],
            "spl": 0.9,
            "episodes_sha": "another-world",
        },
    )
    out = fig4.run_fig4(
        only=["2k_lstm_1"],
        results_path=path,
        policies_dir=tmp_path / "pol",
        encoders_dir=tmp_path / "enc",
        work_dir=tmp_path / "w",
        budget_override=b,
        load_data=lambda name: data,
        progress=False,
        log=lambda m: None,
        plots=False,
    )
    assert [r["name"] for r in out["policies"]] == ["2k_lstm_1"]  # the other world's record is gone
    assert [r["name"] for r in load_fig4(path)["policies"]] == ["2k_lstm_1"]
    assert fig4.cli(["--plot-only", "--results", str(path)]) == 0
    assert (
        tmp_path / "fig4a_data_efficiency.png"
    ).is_file()  # panel (b) has no result yet: not drawn
    assert "not measured" in capsys.readouterr().out


def test_the_budget_comes_from_the_preset_object_and_run_fig4_takes_one():
    from ptzlab.ptz.presets import CLASSROOM, PAPER, Preset

    assert (
        fig4.Fig4Budget.for_preset(PAPER).e2e_width == 64
        and fig4.Fig4Budget.for_preset(CLASSROOM).e2e_width
    )
    with pytest.raises(ValueError, match="no Figure 4 budget"):
        fig4.Fig4Budget.for_preset(Preset("other", crop_size=32, width=8, batch_size=8))
    with pytest.raises(ValueError, match="must be a ptzlab.ptz.presets.Preset"):
        fig4.run_fig4("classroom", plots=False)


def test_a_head_on_perfect_answers_acts_by_one_rule_with_each_default():
    from ptzlab.navigation import episodes as navigation
    from ptzlab.navigation.policy import PTZPolicy
    from ptzlab.navigation.rules import OraclePTZPolicy
    from ptzlab.ptz.models import PTZEncoder

    episodes = navigation.make_episodes(per_room=1, seed=0)
    torch.manual_seed(0)
    head = PTZPolicy(PTZEncoder(width=4, crop_size=SIZE), hidden_size=8, stateless=True)
    poses = np.array([e.start for e in episodes], dtype=np.float64)
    acts = {}
    for mode in ("argmax", "sample"):
        head.set_action_selection(mode, 0)
        perfect = fig4.PerfectAnswerPolicy(episodes, head)
        assert perfect.action_selection == mode  # the head's own
        oracle = OraclePTZPolicy(episodes, 0.5, head=head)
        assert oracle.action_selection == "sample"  # the oracle's default, whatever the head's
        perfect.reset(len(episodes))
        acts[mode] = perfect.act_from_pose(poses, None)
    y = torch.as_tensor(perfect.ptz(poses), dtype=torch.float32)[:, None]
    logits, _ = head.core(y, torch.full((len(episodes), 1), -1))
    assert (acts["argmax"] == logits[:, 0].argmax(-1).numpy()).all()
    with pytest.raises(ValueError, match="action selection"):
        OraclePTZPolicy(episodes, head=head, action_selection="greedy")


def test_the_paper_recipe_rows_keep_the_provenance_fig4_json_records():
    """Panel (c) adds rows beside (a) and (b): every shipped (a)/(b) record's recipe and encoder are what
    today's code computes, so ``python -m ptzlab fig4`` sees none of them stale."""
    from ptzlab.base.output_files import file_sha256
    from ptzlab.base.runtime import assets_dir
    from ptzlab.paper.fig4.provenance import policy_recipe

    shipped = {
        r["name"]: r for r in results.load_fig4(assets_dir() / "results" / "fig4.json")["policies"]
    }
    budgets = fig4.Fig4Budget()  # the classroom budgets the shipped rows were trained with
    checked = 0
    for spec in results.all_specs():
        record = shipped.get(spec.name)
        if record is None:
            continue
        seed = record["seed"]
        assert (
            policy_recipe(spec, fig4.train_config(spec, budgets, seed), budgets, seed)
            == record["provenance"]["recipe"]
        ), spec.name
        enc = fig4.encoder_path(spec.encoder) if spec.encoder else None
        if enc is not None and enc.is_file():
            assert file_sha256(enc) == record["provenance"]["encoder_sha256"], spec.name
        checked += 1
    assert checked >= 22
    assert not {s.name for s in fig4.search_specs()} & {s.name for s in results.all_specs()}
    assert all(s.panel == "c" for s in fig4.search_specs())


def test_panel_c_rows_choose_their_search_on_validation_and_record_it(tmp_path, monkeypatch):
    """A search row trains each candidate of its grid, keeps the best on the validation episodes and records
    the choice, the grid and the goal-in-view split; the rule row wraps the shipped head with a radius."""
    from ptzlab.navigation.policy import load_policy
    from ptzlab.paper.fig4 import search as fig4_search
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    torch.manual_seed(0)
    save_encoder(PTZEncoder(width=4, crop_size=SIZE), tmp_path / "enc" / "ptz_all_noise.pt")
    monkeypatch.setitem(
        fig4_search.PTZ_SEARCH_GRID,
        1,
        [{"label": "turn_left", "share": s, "pool": 16} for s in (0.2, 0.5)],
    )
    monkeypatch.setattr(fig4_search, "RULE_PX_GRID", (5.0, 10.0))
    monkeypatch.setitem(
        fig4_search.END_TO_END_SEARCH_GRID,
        1,
        [{"label": "turn_left", "share": s, "pool": 16} for s in (0.3, 0.6)],
    )
    data = tiny_exploration()
    b = fig4.Fig4Budget(
        ptz_epochs=2,
        ptz_batch=8,
        e2e_width=2,
        e2e_samples=64,
        e2e_epochs=1,
        e2e_pairs_per_batch=16,
        episodes_per_room=1,
        val_samples=16,
        val_episodes_per_room=1,
        patience=1,
    )
    out = fig4.run_fig4(
        only=[
            "2k_ptz_lstm_1",
            "2k_ptz_lstm_1_search",
            "2k_ptz_lstm_1_search_rule",
            "2k_lstm_1",
            "2k_lstm_1_search",
        ],
        results_path=tmp_path / "fig4.json",
        policies_dir=tmp_path / "pol",
        encoders_dir=tmp_path / "enc",
        work_dir=tmp_path / "w",
        budget_override=b,
        load_data=lambda name: data,
        progress=False,
        log=lambda m: None,
        plots=False,
    )
    rows = {r["name"]: r for r in out["policies"]}
    search = rows["2k_ptz_lstm_1_search"]
    assert (
        search["panel"] == "c" and search["provenance"]["recipe"]["search_grid"][1]["share"] == 0.5
    )
    grid = search["search"]["grid"]
    assert [g["settings"]["share"] for g in grid] == [0.2, 0.5]
    best = max(
        grid, key=lambda g: g["selection"]["validation"][g["selection"]["chosen"]]["success"]
    )
    assert (
        search["search"]["chosen"] == best["settings"]
        and search["train"]["config"]["search"] == best["settings"]
    )
    assert (
        search["start_view"]["in_view"]["episodes"]
        + search["start_view"]["out_of_view"]["episodes"]
        == 5
    )
    rule = rows["2k_ptz_lstm_1_search_rule"]
    assert rule["search"]["rule_px"] in (5.0, 10.0) and rule["train_seconds"] == 0.0
    assert (
        load_policy(tmp_path / "pol" / "2k_ptz_lstm_1_search_rule.pt", device="cpu").search_rule_px
        == rule["search"]["rule_px"]
    )
    assert "search_grid" not in rows["2k_ptz_lstm_1"]["provenance"]["recipe"]  # panel (a) as it was
    e2e = rows[
        "2k_lstm_1_search"
    ]  # end to end: its own grid, each candidate from the paper recipe's weights
    assert e2e["search"]["init"] == "2k_lstm_1" and [
        g["settings"]["share"] for g in e2e["search"]["grid"]
    ] == [0.3, 0.6]
    from ptzlab.base.output_files import file_sha256

    assert e2e["provenance"]["recipe"]["init"] == {
        "from": "2k_lstm_1",
        "sha256": file_sha256(tmp_path / "pol" / "2k_lstm_1.pt"),
    }
    assert "| 2k_ptz_lstm_1_search |" in fig4.search_table(
        out
    ) and "explicit rule" in fig4.search_findings_text(out)
    assert (
        fig4.best_end_to_end(out) == "2k_lstm_1"
    )  # search rows are not the paper's end-to-end policies


def test_results_md_states_panel_c_as_fig4_json_records_it():
    from ptzlab.base.runtime import assets_dir, repo_root

    shipped = results.load_fig4(assets_dir() / "results" / "fig4.json")
    text = (repo_root() / "docs" / "results.md").read_text()
    assert fig4.search_table(shipped) in text and fig4.search_findings_text(shipped) in text
    assert fig4.losses_table(shipped) in text  # with (e)'s split for the panel (c) rows
