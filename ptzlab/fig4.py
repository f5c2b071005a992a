"""Figure 4 of the paper: data efficiency of PTZ-enabled vs end-to-end navigation policies.

``python -m ptzlab fig4 [--preset classroom] [--only NAMES] [--episodes-per-room N] [--force]``

(a) end-to-end policies trained on D_2k / D_30k / D_60k with maximum sub-trajectory length
    L ∈ {1, 5, 15} (``2k_lstm_1`` … ``60k_lstm_15``) against PTZ-enabled policies (frozen all-noise
    encoder) trained on D_2k (``2k_ptz_lstm_1`` … ``2k_ptz_lstm_15``);
(b) PTZ-enabled, D_2k, L = 1, with the encoder of each Table-1 row (``2k_ptz_lstm_1_fractal``, ...).

Each policy is trained when missing (weights in ``assets/weights/policies/NAME.pt``, resumable training
state in the cache), evaluated on the seeded navigation episodes of ``ptzlab.navigation`` and merged into
``assets/results/fig4.json`` (list ``policies``) right away, so an interrupted run resumes where it
stopped. The bar charts ``fig4a_data_efficiency.png`` and ``fig4b_noise_ablation.png``
(``ptzlab.plots.plot_fig4``) follow the paper's layout, with the paper's bar heights
(``ptzlab.paper.PAPER_FIG4``) marked for comparison; the policies, their order and the file's schema are
``ptzlab.results`` (``all_specs``, ``load_fig4``, ``merge_fig4``). The same episodes also score four
reference rows that learn nothing (``REFERENCES``, list ``references``): the true-pose oracle, three
rules on a *perfect* encoder's (p, t, z) with goals of any size and with the protocol's zoom range
(``ptzlab.ptz_geometry``), and a random policy.

Training (every policy, end-to-end and PTZ alike) runs to a validation plateau: the validation loss on
the data set's 'val' split (a held-out training room) is measured every epoch (PTZ) or every quarter of
an epoch (end-to-end), and training stops after ``patience`` = 6 evaluations without a 1 % relative
improvement, keeping the best weights, or after ``max_seconds`` = 20 minutes on the 2 cores, whichever
comes first (``Fig4Budget``; ``ptzlab.policy.EarlyStopping``). Each record holds its training seconds,
steps, epochs, best validation loss and why it stopped (``train``).

Action selection: each policy is run on validation episodes in training rooms (``validation_rooms()``,
made by the test's episode rule) both by argmax and by seeded softmax draws; the better one is stored
in its checkpoint (``ptzlab.load_policy`` acts that way) and used on the test episodes. Both modes'
validation success is in every record (``action_selection``), and the test success of both for PTZ
2k L=1 and the best end-to-end policy.

Nothing stale is kept: a record is retrained when its encoder file (SHA-256), its data set
(``ptzlab.world.explore.exploration_fingerprint``) or its recipe (``PolicyTrainConfig.recipe()`` and the
selection settings) differs from what it recorded (``provenance``), and re-evaluated when the episodes
(``episodes_fingerprint``, which includes ``ptzlab.world.rooms.world_fingerprint()``) differ; the
references follow the episodes. ``loss_anatomy`` (key ``losses``) says where the rest is lost, and
``run`` records the last run's wall time.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ptzlab.paper import PAPER_FIG4
from ptzlab.plots import plot_fig4
from ptzlab.results import (DATA_SETS, MAX_LENS, PolicySpec, all_specs, load_fig4, locked, merge_fig4,
                            store_fig4_references, update_fig4, write_json_atomic)
from ptzlab.checkpoints import CheckpointError
from ptzlab.metrics import box_iou, tolerance_px
from ptzlab.policy import (ACTION_SELECTIONS, NO_ACTION, EndToEndPolicy, PTZPolicy, PolicyTrainConfig, RandomPolicy,
                           load_policy, precompute_ptz_features, sample_actions, save_policy, train_policy,
                           views_to_input)
from ptzlab.ptz_geometry import (OraclePTZPolicy, episodes_ptz, exploration_ptz, goal_in_view_at_start,
                                  start_facing_poses)
from ptzlab.inputs import non_negative_int, positive_int
from ptzlab.output_files import check_output_file
from ptzlab.runtime import assets_dir, budget, cache_dir, default_device, machine_description, repo_root
from ptzlab import navigation
from ptzlab.models import load_encoder
from ptzlab.world.explore import exploration_fingerprint, load_exploration
from ptzlab.world import rooms as world_rooms  # world_rooms.world_fingerprint() is looked up at each call
from ptzlab.world.rooms import rooms_of_split

ACTION_SELECTION = ("chosen per policy on validation episodes in training rooms: argmax, or a draw from the "
                    "softmax of the logits (torch generator seeded with the run's seed); stored in the checkpoint")
# Reference rows (no learning) that bracket the bars, evaluated on the same episodes.
REFERENCES = {
    "oracle_pose": "scripted oracle reading the true pose (ptzlab.navigation.OraclePolicy)",
    "oracle_ptz_rule": "three rules on the geometric (p, t, z) of a perfect encoder, goals of any size "
                       "(ptzlab.ptz_geometry, min_zoom 0)",
    "oracle_ptz_rule_protocol_zoom": "the same rules and perfect encoder, but goals seen smaller than the "
                                     "protocol's zoom 0.5 read as no overlap (min_zoom 0.5)",
    "random": "uniformly random forward / left / right",
}


@dataclass
class Fig4Budget:
    """Training budgets of one preset (see the module docstring).

    ``ptz_epochs`` and ``e2e_samples`` are caps (a plateau or ``max_seconds`` usually stops training
    first); ``e2e_samples`` (frame, goal) pairs split into ``e2e_epochs`` equal "epochs" whatever the data
    set, validated every ``e2e_val_every`` epoch. ``patience`` evaluations without a relative improvement
    of ``min_delta`` stop training. Action selection runs ``val_episodes_per_room`` episodes in each of
    ``validation_rooms()``.
    """

    ptz_epochs: int = 400
    ptz_batch: int = 64
    e2e_width: int = 16
    e2e_samples: int = 8_000_000  # most (frame, goal) pairs seen by each end-to-end policy
    e2e_pairs_per_batch: int = 128
    e2e_epochs: int = 200
    e2e_val_every: float = 0.25
    patience: int = 6
    min_delta: float = 0.01
    max_seconds: float = 1200.0
    episodes_per_room: int = 30
    val_episodes_per_room: int = 30
    val_samples: int = 512

    @classmethod
    def for_preset(cls, preset: str) -> "Fig4Budget":
        if preset == "classroom":
            return budget(cls(), cls(ptz_epochs=2, e2e_width=4, e2e_samples=256, e2e_epochs=1,
                                     e2e_pairs_per_batch=32, episodes_per_room=2, val_samples=32,
                                     val_episodes_per_room=1, patience=2, max_seconds=60.0))
        if preset == "paper":
            return cls(ptz_epochs=1000, e2e_width=64, e2e_samples=40_000_000, e2e_epochs=400,
                       e2e_pairs_per_batch=256, max_seconds=4 * 3600.0)
        raise ValueError(f"unknown preset {preset!r}; choose 'classroom' or 'paper'")


def validation_rooms() -> list[str]:
    """The training rooms of the action-selection episodes: the second and third training rooms (D_2k's
    validation room and one more), never a test room."""
    return list(rooms_of_split("train"))[1:3]


def select_specs(only=None) -> list[PolicySpec]:
    """Specs filtered by name (a list, or a comma-separated string); unknown names are a ValueError."""
    specs = all_specs()
    if not only:
        return specs
    names = [n.strip() for n in (only.split(",") if isinstance(only, str) else only) if n.strip()]
    known = {s.name for s in specs}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown Figure 4 policies {bad}; known: {sorted(known)}")
    return [s for s in specs if s.name in names]


def evaluate_references(episodes, seed: int = 0) -> list[dict]:
    """Success, 95% interval, SPL and mean steps of every ``REFERENCES`` row on ``episodes``."""
    policies = {"oracle_pose": navigation.OraclePolicy(),
                "oracle_ptz_rule": OraclePTZPolicy(episodes, min_zoom=0.0),
                "oracle_ptz_rule_protocol_zoom": OraclePTZPolicy(episodes, min_zoom=0.5),
                "random": RandomPolicy(seed=seed, actions=(1, 2, 3))}
    rows = []
    for name, policy in policies.items():
        summ = navigation.evaluate(policy, episodes).summary()
        rows.append({"name": name, "description": REFERENCES[name], "success": summ["success"],
                     "ci95": summ["ci95"], "spl": summ["spl"], "mean_steps": summ["mean_steps"],
                     "episodes": summ["episodes"]})
    return rows


# ---------------------------------------------------------------------------------------- training
def _train_config(spec: PolicySpec, b: Fig4Budget, data: dict, seed: int):
    stop = dict(patience=b.patience, min_delta=b.min_delta, max_seconds=b.max_seconds)
    if spec.encoder is not None:
        return PolicyTrainConfig(max_len=spec.max_len, epochs=b.ptz_epochs, batch_size=b.ptz_batch,
                                 val_samples=b.val_samples, seed=seed, **stop)
    mean_len = (spec.max_len + 1) / 2
    batch = max(1, int(round(b.e2e_pairs_per_batch / mean_len)))
    per_epoch = max(batch, int(b.e2e_samples / mean_len / b.e2e_epochs))
    return PolicyTrainConfig(max_len=spec.max_len, epochs=b.e2e_epochs, batch_size=batch,
                             samples_per_epoch=per_epoch, val_samples=b.val_samples, seed=seed,
                             val_every=min(b.e2e_val_every, float(b.e2e_epochs)), **stop)


def file_sha256(path) -> str:
    """SHA-256 (hexadecimal) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def episodes_fingerprint(episodes) -> str:
    """16 hexadecimal characters naming a list of episodes (rooms, starts, goals) and today's world."""
    digest = hashlib.sha256(world_rooms.world_fingerprint().encode())
    for e in episodes:
        digest.update(e.room.encode())
        digest.update(np.round(np.asarray([*e.start, *e.goal], dtype=np.float64), 6).tobytes())
    return digest.hexdigest()[:16]


def policy_provenance(spec: PolicySpec, cfg, b: Fig4Budget, data: dict, encoder_file=None, seed: int = 0) -> dict:
    """What a policy's result depends on, as recorded in fig4.json and its checkpoint (``provenance``).

    Returns
    -------
    dict with ``encoder_sha256`` (the encoder file's SHA-256, None end to end), ``data_fingerprint``
    (``ptzlab.world.explore.exploration_fingerprint``) and ``recipe`` (the ``PolicyTrainConfig`` recipe,
    the end-to-end width and the action-selection settings).
    """
    recipe = {"train": cfg.recipe(), "e2e_width": None if spec.encoder is not None else b.e2e_width,
              "selection": {"rooms": validation_rooms(), "episodes_per_room": b.val_episodes_per_room,
                            "seed": seed}}
    return {"encoder_sha256": None if encoder_file is None else file_sha256(encoder_file),
            "data_fingerprint": exploration_fingerprint(data),
            "recipe": json.loads(json.dumps(recipe))}  # as it reads back from JSON


def stale_reason(recorded: dict | None, expected: dict) -> str | None:
    """Why a recorded ``provenance`` no longer holds (None when every entry of ``expected`` matches)."""
    if not isinstance(recorded, dict):
        return "no provenance recorded"
    for key, value in expected.items():
        if recorded.get(key) != value:
            return f"{key} changed"
    return None


def choose_action_selection(policy, episodes, seed: int = 0, progress: bool = False) -> dict:
    """Run ``policy`` on (validation) ``episodes`` by argmax and by seeded softmax draws; keep the better.

    The policy ends acting by the chosen mode (ties go to argmax).

    Returns
    -------
    dict ``{'chosen': 'argmax' | 'sample', 'seed': seed, 'validation': {mode: {success, ci95, spl,
    episodes}}}``.
    """
    out = {}
    for mode in ACTION_SELECTIONS:
        policy.set_action_selection(mode, seed)
        summ = navigation.evaluate(policy, episodes, image_size=policy.crop_size, progress=progress).summary()
        out[mode] = {k: summ[k] for k in ("success", "ci95", "spl", "episodes")}
    chosen = "sample" if out["sample"]["success"] > out["argmax"]["success"] else "argmax"
    policy.set_action_selection(chosen, seed)
    return {"chosen": chosen, "seed": seed, "validation": out}


def encoder_path(row: str, weights_dir=None) -> Path:
    """``assets/weights/ptz_<row>.pt`` (the shipped Table-1 encoders)."""
    return Path(weights_dir or assets_dir() / "weights") / f"ptz_{row}.pt"


def _relative(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(repo_root()))
    except ValueError:
        return str(Path(path).resolve())


class PerfectAnswerPolicy(OraclePTZPolicy):
    """A trained PTZ policy's LSTM head fed the geometric ``(p, t, z)`` of a perfect encoder
    (``ptzlab.ptz_geometry.true_ptz``), choosing actions by the head's own ``action_selection``.

    Parameters
    ----------
    episodes : the episodes it will be evaluated on.
    head : a ``ptzlab.policy.PTZPolicy`` (its encoder unused).
    min_zoom : goals seen smaller than this read as no overlap (0.5: what the protocol's encoder reports).
    """

    def __init__(self, episodes, head, min_zoom: float = 0.5):
        super().__init__(episodes, min_zoom=min_zoom, head=head, seed=int(head.sampling_seed))

    def act_from_pose(self, poses, goals) -> np.ndarray:
        y = self.ptz(np.asarray(poses, dtype=np.float64))
        device = next(self.head.parameters()).device
        with torch.no_grad():
            x = torch.as_tensor(y, dtype=torch.float32, device=device)[:, None]
            logits, _ = self.head.core(x, torch.full((len(y), 1), NO_ACTION, dtype=torch.int64, device=device))
        if self.head.action_selection == "sample":
            return sample_actions(logits[:, 0], self._generator)
        return logits[:, 0].argmax(-1).cpu().numpy().astype(np.int64)


@torch.no_grad()
def encoder_answers(encoder, episodes, min_zoom: float = 0.5) -> dict:
    """A PTZ encoder's answers on start-facing goal pairs against the geometry.

    Each episode gives one pair: the current view at the start position facing the goal's heading (1.5 m
    behind the goal, so the goal view is a crop of it) and the goal view. The truth is
    ``ptzlab.ptz_geometry.true_ptz`` with ``min_zoom``.

    Returns
    -------
    dict with ``pairs``, ``visible`` (pairs whose goal is in view at zoom >= ``min_zoom``),
    ``overlap_iou`` (mean IoU of predicted and true boxes over visible pairs), ``says_no_overlap`` (how
    often the encoder answers "no overlap", i.e. a predicted centre within ``ptzlab.metrics.tolerance_px``
    of (0, 0), for a visible goal), ``true_zoom_mean`` and ``min_zoom``.
    """
    crop = int(encoder.crop_size)
    rooms = np.array([e.room for e in episodes])
    goals = np.array([e.goal for e in episodes], dtype=np.float64)
    facing = start_facing_poses(episodes)
    truth = episodes_ptz(episodes, facing, min_zoom)
    device = next(encoder.parameters()).device
    cur = views_to_input(navigation.render_poses(rooms, facing, crop), crop, device)
    gol = views_to_input(navigation.render_poses(rooms, goals, crop), crop, device)
    pred = torch.cat([encoder(torch.cat([cur[i:i + 256], gol[i:i + 256]], 1)).float().cpu()
                      for i in range(0, len(cur), 256)]).double().numpy()
    visible = truth[:, 2] > 0
    centre = np.hypot(pred[:, 0] * crop, pred[:, 1] * crop) <= tolerance_px(crop)
    return {"pairs": len(episodes), "visible": int(visible.sum()), "min_zoom": float(min_zoom),
            "overlap_iou": float(box_iou(pred[visible], truth[visible]).mean()) if visible.any() else None,
            "says_no_overlap": float(centre[visible].mean()) if visible.any() else None,
            "true_zoom_mean": float(truth[visible, 2].mean()) if visible.any() else None}


def split_by_start_view(result, in_view: np.ndarray) -> dict:
    """Success of a ``NavigationResult`` on the episodes whose goal is in view at the start and on the others:
    ``{'in_view': {'success', 'ci95', 'episodes'}, 'out_of_view': {...}}``."""
    out = {}
    for name, mask in (("in_view", in_view), ("out_of_view", ~in_view)):
        k, n = int(result.success[mask].sum()), int(mask.sum())
        out[name] = {"success": k / n if n else None, "ci95": list(navigation.wilson_interval(k, n)), "episodes": n}
    return out


def head_on_perfect_answers(episodes, head, min_zoom: float = 0.5, progress: bool = False):
    """``NavigationResult`` of a PTZ policy's head fed a perfect encoder's answers (:class:`PerfectAnswerPolicy`)."""
    return navigation.evaluate(PerfectAnswerPolicy(episodes, head, min_zoom), episodes, progress=progress)


def train_head_on_perfect_answers(encoder, data: dict, config: PolicyTrainConfig, action_selection: str,
                                  min_zoom: float = 0.5, seed: int = 0) -> PTZPolicy:
    """A fresh stateless L=1 PTZ head trained by ``config`` on a perfect encoder's answers for the exploration
    ``data`` (``ptzlab.ptz_geometry.exploration_ptz``), acting by ``action_selection``; ``encoder`` only sets
    the crop size and is never called."""
    torch.manual_seed(seed)
    head = PTZPolicy(encoder, encoder_name="perfect", stateless=True)
    exact = {split: exploration_ptz(data[split], 1, min_zoom) for split in ("train", "val")}
    train_policy(head, data, config, progress=False, ptz_features=exact)
    return head.set_action_selection(action_selection, seed=seed).eval()


#: The keys of fig4.json's ``losses``; a stored table without one of them is recomputed.
LOSS_KEYS = ("geometry_cap", "encoder", "head_perfect_answers", "head_trained_on_perfect_answers",
             "goal_in_view_at_start", "policy_success")


def loss_anatomy(episodes, references: list[dict], encoder=None, head=None, policy_success=None,
                 min_zoom: float = 0.5, data: dict | None = None, train_config: PolicyTrainConfig | None = None,
                 seed: int = 0, progress: bool = False) -> dict:
    """Where the success that PTZ 2k L=1 does not reach is lost, on the test ``episodes``.

    Parameters
    ----------
    episodes : the test episodes.
    references : fig4.json's ``references`` rows (``evaluate_references``) on those episodes.
    encoder : the shipped all-noise encoder (None: part (b) left out).
    head : the trained PTZ 2k L=1 policy, on ``encoder`` (None: parts (c) and (e) left out).
    policy_success : the policy's own test success, for the last row.
    min_zoom : the protocol's zoom, for (b), (c) and (d).
    data, train_config : D_2k and the 2k L=1 recipe (``_train_config``), for (d) (None: left out).

    Returns
    -------
    dict with ``geometry_cap`` (a): success of each reference (the oracle and a perfect encoder with the
    rules at zoom >= ``min_zoom`` bound what any PTZ policy can reach); ``encoder`` (b):
    :func:`encoder_answers`; ``head_perfect_answers`` (c): success, ci95, spl of the learnt head fed perfect
    answers; ``head_trained_on_perfect_answers`` (d): the same for a head trained by the same recipe on the
    same 2k transitions with a perfect encoder's answers (what the head and its data can do when the answers
    are exact); ``goal_in_view_at_start`` (e): the number of episodes whose goal is in view at the start and
    :func:`split_by_start_view` of the policy and of (c) and (d); ``policy_success``; ``episodes`` /
    ``episodes_sha``.
    """
    in_view = goal_in_view_at_start(episodes, min_zoom)
    out = {"episodes": len(episodes), "episodes_sha": episodes_fingerprint(episodes),
           "geometry_cap": {r["name"]: r["success"] for r in references},
           "encoder": None if encoder is None else encoder_answers(encoder, episodes, min_zoom),
           "head_perfect_answers": None, "head_trained_on_perfect_answers": None,
           "goal_in_view_at_start": {"episodes": int(in_view.sum()), "of": len(episodes), "min_zoom": float(min_zoom)},
           "policy_success": policy_success}
    split = out["goal_in_view_at_start"]
    if head is not None:
        res = head_on_perfect_answers(episodes, head, min_zoom, progress)
        summ = res.summary()
        out["head_perfect_answers"] = {"success": summ["success"], "ci95": summ["ci95"], "spl": summ["spl"],
                                       "min_zoom": float(min_zoom), "action_selection": head.action_selection}
        split["head_perfect_answers"] = split_by_start_view(res, in_view)
        if encoder is not None:
            split["policy"] = split_by_start_view(navigation.evaluate(head, episodes, progress=progress), in_view)
    if data is not None and train_config is not None and encoder is not None:
        mode = head.action_selection if head is not None else "sample"
        trained = train_head_on_perfect_answers(encoder, data, train_config, mode, min_zoom, seed)
        res = head_on_perfect_answers(episodes, trained, min_zoom, progress)
        summ = res.summary()
        out["head_trained_on_perfect_answers"] = {"success": summ["success"], "ci95": summ["ci95"],
                                                  "spl": summ["spl"], "min_zoom": float(min_zoom),
                                                  "action_selection": mode}
        split["head_trained_on_perfect_answers"] = split_by_start_view(res, in_view)
    return out


def run_fig4(preset: str = "classroom", only=None, results_path=None, policies_dir=None, encoders_dir=None,
             work_dir=None, seed: int = 0, force: bool = False, budget_override: Fig4Budget | None = None,
             load_data=None, progress: bool = True, log=print, plots: bool = True) -> dict:
    """Train what is missing or stale and evaluate the Figure 4 policies; returns the fig4.json dict.

    Parameters
    ----------
    preset : 'classroom' or 'paper' (training budgets; the test flag shrinks the classroom one).
    only : names (list or comma-separated) to restrict to; default all of Figure 4.
    results_path, policies_dir, encoders_dir, work_dir : default assets/results/fig4.json,
        assets/weights/policies/, assets/weights/, cache/fig4/.
    force : retrain and re-evaluate even when a result is up to date.
    budget_override : a ``Fig4Budget`` instead of the preset's.
    load_data : callable(name) -> {'train': split, 'val': split[, 'manifest': dict]} (default
        ``ptzlab.world.explore.load_exploration``), for tests with tiny data.

    A record is kept when its ``provenance`` (:func:`policy_provenance`) and ``episodes_sha``
    (:func:`episodes_fingerprint`) match today's; weights whose recorded provenance matches are
    re-evaluated, not retrained. A missing encoder is reported and its policies skipped (build it with
    ``python -m ptzlab table1``); a missing exploration data set raises the loader's error naming
    ``python -m ptzlab collect``. The file's ``run`` holds the wall time of the last call that trained or
    re-evaluated a policy.
    """
    started = time.perf_counter()
    b = budget_override or Fig4Budget.for_preset(preset)
    results_path = Path(results_path or assets_dir() / "results" / "fig4.json")
    policies_dir = Path(policies_dir or assets_dir() / "weights" / "policies")
    work_dir = Path(work_dir or cache_dir() / "fig4")
    if load_data is None:
        load_data = load_exploration
    specs = select_specs(only)
    existing = load_fig4(results_path)
    records = {r["name"]: r for r in existing["policies"]}
    episodes = navigation.make_episodes(per_room=b.episodes_per_room, seed=seed)
    ep_sha = episodes_fingerprint(episodes)
    val_episodes = navigation.make_episodes(rooms=validation_rooms(), per_room=b.val_episodes_per_room, seed=seed)
    protocol = {"rooms": list(navigation.TEST_ROOMS), "episodes_per_room": b.episodes_per_room,
                "max_steps": navigation.MAX_STEPS, "success_radius_m": navigation.SUCCESS_RADIUS,
                "success_angle_deg": 30.0, "start_forward_steps": navigation.FORWARD_STEPS,
                "spl_shortest_path_m": navigation.FORWARD_STEPS * navigation.STEP_LENGTH, "seed": seed,
                "budget": asdict(b), "preset": preset, "world": world_rooms.world_fingerprint(), "episodes_sha": ep_sha,
                "action_selection": ACTION_SELECTION, "validation_rooms": validation_rooms(),
                "validation_episodes_per_room": b.val_episodes_per_room}
    others = [r["name"] for r in existing["policies"] if r.get("episodes_sha") != ep_sha]
    if others:  # results of other episodes (another world or protocol) are never shown beside today's
        with locked(results_path):
            data = load_fig4(results_path)
            data["policies"] = [r for r in data["policies"] if r.get("episodes_sha") == ep_sha]
            write_json_atomic(results_path, data)
        log(f"fig4: removed the results of other episodes for {others} (each is retrained or re-evaluated "
            "when selected)")
    old_protocol = existing.get("protocol") or {}
    if force or "references" not in existing or old_protocol.get("episodes_sha") != ep_sha:
        store_fig4_references(results_path, evaluate_references(episodes, seed))
        update_fig4(results_path, protocol=protocol)
        log(f"fig4: references evaluated on {len(episodes)} episodes (world {protocol['world']})")
    device = default_device()
    data_cache, enc_cache, feat_cache, changed = {}, {}, {}, []
    for i, spec in enumerate(specs):
        if spec.data not in data_cache:
            data_cache.clear()  # keep one data set in memory at a time
            data_cache[spec.data] = load_data(spec.data)
        data = data_cache[spec.data]
        weights = policies_dir / f"{spec.name}.pt"
        cfg = _train_config(spec, b, data, seed)
        enc_file = encoder_path(spec.encoder, encoders_dir) if spec.encoder is not None else None
        if enc_file is not None and not enc_file.is_file():
            log(f"fig4 [{i + 1}/{len(specs)}] {spec.name}: skipped, encoder {enc_file} is missing "
                "(build it with python -m ptzlab table1)")
            continue
        prov = policy_provenance(spec, cfg, b, data, enc_file, seed)
        rec = records.get(spec.name)
        why = "forced" if force else ("no result" if rec is None else stale_reason(rec.get("provenance"), prov))
        if why is None and rec.get("episodes_sha") != ep_sha:
            why = "episodes changed"
        if why is None:
            continue
        log(f"fig4 [{i + 1}/{len(specs)}] {spec.name} ({why})")
        changed.append(spec.name)
        t0 = time.perf_counter()
        if spec.encoder is not None:
            if spec.encoder not in enc_cache:
                enc_cache.clear()
                enc_cache[spec.encoder] = load_encoder(enc_file, device=device)
            encoder = enc_cache[spec.encoder]
            enc_cfg = getattr(encoder, "config", {}) or {}
            encoder_info = {k: enc_cfg.get(k) for k in ("width", "crop_size", "steps", "train_seconds", "seed")}
        else:
            encoder, encoder_info = None, None
        policy = None
        if weights.is_file() and not force:
            try:
                policy = load_policy(weights, encoder=encoder, device=device)
            except CheckpointError as err:
                log(f"  retraining: {err}")
            else:
                reason = stale_reason(policy.meta.get("provenance"), prov)
                if reason is None:
                    log(f"  loaded trained weights {weights}")
                else:
                    log(f"  retraining: the weights' {reason}")
                    policy = None
        if policy is None:
            torch.manual_seed(seed)
            if encoder is not None:
                policy = PTZPolicy(encoder, encoder_name=spec.encoder, encoder_path=_relative(enc_file),
                                   stateless=spec.max_len == 1)
                key = (spec.encoder, spec.data)
                need = max(s.max_len for s in specs if (s.encoder, s.data) == key)
                if key not in feat_cache:
                    feat_cache.clear()
                    tf = time.perf_counter()
                    feat_cache[key] = {
                        split: precompute_ptz_features(encoder, data[split]["frames"], need, device=device,
                                                       progress=progress)
                        for split in ("train", "val")}
                    log(f"  PTZ features of {spec.encoder} on {spec.data} (offsets 1..{need}) in "
                        f"{time.perf_counter() - tf:.0f} s")
                feats = feat_cache[key]
            else:
                policy = EndToEndPolicy(width=b.e2e_width, crop_size=data["train"]["frames"].shape[2],
                                        stateless=spec.max_len == 1)
                feats = None
            # the state resumes only the same recipe on the same encoder and data
            cfg.extra = {"encoder_sha256": prov["encoder_sha256"], "data_fingerprint": prov["data_fingerprint"]}
            state_file = work_dir / f"{spec.name}.state.pt"
            if force and state_file.is_file():
                state_file.unlink()  # --force: start this policy's training afresh
            try:
                info = train_policy(policy, data, cfg, checkpoint=state_file, device=device, progress=progress,
                                    ptz_features=feats)
            except CheckpointError as err:
                log(f"  discarding the training state of another recipe or data ({err})"[:200])
                state_file.unlink(missing_ok=True)
                info = train_policy(policy, data, cfg, checkpoint=state_file, device=device, progress=progress,
                                    ptz_features=feats)
            train_info = {"seconds": info["train_seconds"], "steps": info["steps"], "epochs": info["epochs_done"],
                          "best_epoch": info["best_epoch"], "best_step": info["best_step"],
                          "best_val_loss": info["best_val_loss"], "val_acc": info["best_val_acc"],
                          "stopped": info["stopped"], "evaluations": len(info["history"]),
                          "config": cfg.recipe()}
            save_policy(policy, weights, train=train_info, name=spec.name, data=spec.data, max_len=spec.max_len,
                        provenance=prov)
            # evaluate exactly what is shipped (compact float16 weights), so results reproduce from the file
            policy = load_policy(weights, encoder=encoder, device=device)
            log(f"  trained in {info['train_seconds']:.0f} s ({info['steps']} steps, {info['epochs_done']} epochs, "
                f"stopped: {info['stopped']}), best val loss {info['best_val_loss']:.3f} (epoch {info['best_epoch']})")
        train_info = dict(policy.meta.get("train", {}))
        selection = policy.meta.get("selection")
        if not (isinstance(selection, dict) and selection.get("chosen") == policy.action_selection
                and selection.get("seed") == policy.sampling_seed):
            selection = choose_action_selection(policy, val_episodes, seed, progress=progress)
            save_policy(policy, weights, **{**policy.meta, "selection": selection})  # float16 round trip: exact
            policy = load_policy(weights, encoder=encoder, device=device)
            log(f"  action selection: {selection['chosen']} (validation success argmax "
                f"{selection['validation']['argmax']['success']:.2f}, sample "
                f"{selection['validation']['sample']['success']:.2f})")
        te = time.perf_counter()
        result = navigation.evaluate(policy, episodes, image_size=policy.crop_size, progress=progress)
        summ = result.summary()
        record = {"name": spec.name, "encoder": spec.encoder, "data": spec.data, "max_len": spec.max_len,
                  "panel": spec.panel, "success": summ["success"], "ci95": summ["ci95"], "spl": summ["spl"],
                  "mean_steps": summ["mean_steps"], "episodes": summ["episodes"], "per_room": summ["per_room"],
                  "paper_success": PAPER_FIG4.get(spec.name), "train_seconds": train_info.get("seconds"),
                  "train_steps": train_info.get("steps"), "train_epochs": train_info.get("epochs"),
                  "best_val_loss": train_info.get("best_val_loss"), "stopped": train_info.get("stopped"),
                  "action_selection": {**selection, "test": {selection["chosen"]: summ["success"]}},
                  "encoder_checkpoint": encoder_info, "provenance": prov, "episodes_sha": ep_sha,
                  "eval_seconds": time.perf_counter() - te, "train": train_info,
                  "weights": _relative(weights) if weights.is_file() else None,
                  "machine": machine_description(), "seed": seed, "preset": preset}
        merge_fig4(results_path, record, protocol)
        records[spec.name] = record
        log(f"  success {summ['success']:.3f} [{summ['ci95'][0]:.2f}, {summ['ci95'][1]:.2f}] "
            f"SPL {summ['spl']:.3f} steps {summ['mean_steps']:.1f} ({time.perf_counter() - t0:.0f} s)")
    if not changed:
        log(f"fig4: all {len(specs)} selected policies already in {results_path} and up to date")
    _test_both_modes(results_path, records, episodes, encoders_dir, device, progress, log)
    out = load_fig4(results_path)
    head_name = "2k_ptz_lstm_1"
    losses = out.get("losses") or {}
    head_rec = records.get(head_name)
    if head_rec is not None and (head_name in changed or losses.get("episodes_sha") != ep_sha
                                 or losses.get("policy_provenance") != head_rec.get("provenance")
                                 or any(k not in losses for k in LOSS_KEYS)):
        enc_file = encoder_path("all_noise", encoders_dir)
        encoder = load_encoder(enc_file, device=device)
        head = load_policy(policies_dir / f"{head_name}.pt", encoder=encoder, device=device)
        data = data_cache.get("2k") or load_data("2k")
        head_spec = next(spec for spec in all_specs() if spec.name == head_name)
        table = loss_anatomy(episodes, out.get("references", []), encoder=encoder, head=head,
                             policy_success=head_rec["success"], data=data,
                             train_config=_train_config(head_spec, b, data, seed), seed=seed, progress=progress)
        table["policy_provenance"] = head_rec.get("provenance")
        update_fig4(results_path, losses=table)
        log(f"fig4: losses: encoder IoU {table['encoder']['overlap_iou']:.2f}, head on perfect answers "
            f"{table['head_perfect_answers']['success']:.2f}, head trained on perfect answers "
            f"{table['head_trained_on_perfect_answers']['success']:.2f}")
    if changed:  # a call that trained or re-evaluated nothing keeps the record of the run that did
        update_fig4(results_path, run={"seconds": round(time.perf_counter() - started, 1),
                                       "trained_or_evaluated": changed, "machine": machine_description(),
                                       "preset": preset})
    out = load_fig4(results_path)
    if plots:  # the figures follow the results even when nothing was retrained (a new palette, say)
        plot_fig4(out, results_path.parent)
    return out


def best_end_to_end(results: dict) -> str | None:
    """The name of the end-to-end policy with the highest test success in ``results`` (None when none)."""
    rows = [r for r in results.get("policies", []) if r.get("encoder") is None and "success" in r]
    return max(rows, key=lambda r: r["success"])["name"] if rows else None


def _test_both_modes(results_path, records, episodes, encoders_dir, device, progress, log):
    """Test success of the mode not chosen, for PTZ 2k L=1 and the best end-to-end policy."""
    names = ["2k_ptz_lstm_1", best_end_to_end({"policies": list(records.values())})]
    for name in names:
        rec = records.get(name)
        sel = (rec or {}).get("action_selection")
        if not isinstance(sel, dict) or set(sel.get("test", {})) == set(ACTION_SELECTIONS) or not rec.get("weights"):
            continue
        path = Path(rec["weights"])
        path = path if path.is_absolute() else repo_root() / path
        encoder = None if rec.get("encoder") is None else load_encoder(encoder_path(rec["encoder"], encoders_dir),
                                                                       device=device)
        policy = load_policy(path, encoder=encoder, device=device)
        other = next(m for m in ACTION_SELECTIONS if m != sel["chosen"])
        policy.set_action_selection(other, sel["seed"])
        summ = navigation.evaluate(policy, episodes, image_size=policy.crop_size, progress=progress).summary()
        rec = {**rec, "action_selection": {**sel, "test": {**sel["test"], other: summ["success"]}}}
        merge_fig4(results_path, rec)
        records[name] = rec
        log(f"fig4: {name} on the test episodes by {other}: {summ['success']:.3f}")


def check_findings(results: dict) -> list[dict]:
    """The paper's Figure-4 claims, checked on our numbers.

    Returns a list of ``{'claim', 'holds' (bool or None when a policy is missing), 'detail'}``: PTZ 2k
    L=1 reaches 0.86; it beats every end-to-end 2k and 30k policy; where the best 60k policy lands; the
    paper's encoder ordering in (b) (all noises >= fractal >= shapes >= Perlin; all noises > rooms without
    non-overlap).
    """
    s = {r["name"]: r["success"] for r in results.get("policies", [])}
    ci = {r["name"]: r["ci95"] for r in results.get("policies", []) if "ci95" in r}
    out = []

    def add(claim, names, test, detail):
        missing = [n for n in names if n not in s]
        verdict = None if missing else test()
        out.append({"claim": claim, "holds": None if verdict is None else bool(verdict),
                    "detail": f"missing {missing}" if missing else detail()})

    ptz = "2k_ptz_lstm_1"
    add("PTZ 2k L=1 success >= 0.86 (paper)", [ptz], lambda: s[ptz] >= 0.86, lambda: f"{s[ptz]:.2f}")
    e2e = [f"{d}_lstm_{L}" for d in ("2k", "30k") for L in MAX_LENS]
    best = lambda names: max((n for n in names if n in s), key=s.get)
    add("PTZ 2k L=1 beats every end-to-end 2k/30k policy", [ptz] + e2e, lambda: all(s[ptz] > s[n] for n in e2e),
        lambda: f"{s[ptz]:.2f} vs best {best(e2e)} {s[best(e2e)]:.2f}")
    add("PTZ 2k L=1 success >= 0.80 (this project's target)", [ptz], lambda: s[ptz] >= 0.80, lambda: f"{s[ptz]:.2f}")
    add("PTZ 2k L=1's 95% interval lies above those of every end-to-end 2k/30k policy", [ptz] + e2e,
        lambda: all(ci[ptz][0] > ci[n][1] for n in e2e) if all(n in ci for n in [ptz] + e2e) else None,
        lambda: (f"lower {ci[ptz][0]:.2f} vs highest upper {max(ci[n][1] for n in e2e):.2f} "
                 f"({max(e2e, key=lambda n: ci[n][1])})") if all(n in ci for n in [ptz] + e2e) else "no intervals")
    lens = [f"2k_ptz_lstm_{L}" for L in MAX_LENS]
    add("PTZ at 2k: L=1 >= L=5 >= L=15 (paper)", lens, lambda: all(s[a] >= s[b] for a, b in zip(lens, lens[1:])),
        lambda: ", ".join(f"L={L} {s[n]:.2f}" for L, n in zip(MAX_LENS, lens)))
    for L in MAX_LENS:
        by_data = [f"{d}_lstm_{L}" for d in DATA_SETS]
        add(f"end-to-end L={L}: success rises with data, 2k < 30k < 60k (paper)", by_data,
            lambda by_data=by_data: all(s[a] < s[b] for a, b in zip(by_data, by_data[1:])),
            lambda by_data=by_data: ", ".join(f"{n.split('_')[0]} {s[n]:.2f}" for n in by_data))
    e60 = [f"60k_lstm_{L}" for L in MAX_LENS]
    add("PTZ 2k L=1 beats every end-to-end 60k policy (paper: 0.86 vs 0.79)", [ptz] + e60,
        lambda: all(s[ptz] > s[n] for n in e60), lambda: f"{s[ptz]:.2f} vs best {best(e60)} {s[best(e60)]:.2f}")
    order = ["2k_ptz_lstm_1", "2k_ptz_lstm_1_fractal", "2k_ptz_lstm_1_shapes", "2k_ptz_lstm_1_perlin"]
    add("encoders: all noises >= fractal >= shapes >= Perlin (paper)", order,
        lambda: all(s[a] >= s[b] for a, b in zip(order, order[1:])),
        lambda: ", ".join(f"{n.replace('2k_ptz_lstm_1', 'all_noise').replace('all_noise_', '')} {s[n]:.2f}"
                          for n in order))
    hab = "2k_ptz_lstm_1_rooms_no_nonoverlap"
    add("all noises beats rooms without non-overlap pairs (paper: 0.86 vs 0.63)", [ptz, hab],
        lambda: s[ptz] > s[hab], lambda: f"{s[ptz]:.2f} vs {s[hab]:.2f}")
    return out


def findings_text(results: dict) -> str:
    """``check_findings`` as markdown bullet lines."""
    mark = {True: "holds", False: "DOES NOT HOLD", None: "not measured"}
    return "\n".join(f"- {f['claim']}: **{mark[f['holds']]}** ({f['detail']})" for f in check_findings(results))


def losses_table(results: dict) -> str:
    """fig4.json's ``losses`` (:func:`loss_anatomy`) as a markdown table: where PTZ 2k L=1's success is lost."""
    losses = results.get("losses")
    if not losses:
        return "(no loss anatomy recorded: run python -m ptzlab fig4)"
    rows = [f"| (a) geometry cap: {name} | {value:.2f} |" for name, value in losses["geometry_cap"].items()]
    enc = losses.get("encoder")
    if enc:
        rows.append(f"| (b) shipped encoder on start-facing goal pairs: Overlap-IoU against the geometry | "
                    f"{enc['overlap_iou']:.2f} |")
        rows.append(f"| (b) ... says \"no overlap\" for a visible goal ({enc['visible']} of {enc['pairs']} pairs) | "
                    f"{enc['says_no_overlap']:.2f} |")
    head = losses.get("head_perfect_answers")
    if head:
        rows.append(f"| (c) the learnt PTZ 2k L=1 head fed perfect answers: success | {head['success']:.2f} "
                    f"[{head['ci95'][0]:.2f}, {head['ci95'][1]:.2f}] |")
    trained = losses.get("head_trained_on_perfect_answers")
    if trained:
        rows.append(f"| (d) a head trained by the same recipe on the same 2k transitions with perfect answers: "
                    f"success | {trained['success']:.2f} [{trained['ci95'][0]:.2f}, {trained['ci95'][1]:.2f}] |")
    if losses.get("policy_success") is not None:
        rows.append(f"| PTZ 2k L=1 as trained (its own encoder): success | {losses['policy_success']:.2f} |")
    split = losses.get("goal_in_view_at_start") or {}
    names = (("policy", "PTZ 2k L=1"), ("head_perfect_answers", "(c)"), ("head_trained_on_perfect_answers", "(d)"))
    for key, label in names:
        if key in split:
            parts = [f"{split[key][k]['success']:.2f}" if split[key][k]["success"] is not None else "-"
                     for k in ("in_view", "out_of_view")]
            rows.append(f"| (e) {label}, goal in view at the start ({split['episodes']} of {split['of']}) / "
                        f"not: success | {parts[0]} / {parts[1]} |")
    return "\n".join(["| where | value |", "|---|---|", *rows])


def _training_cell(r: dict) -> str:
    seconds = r.get("train_seconds")
    if seconds is None:
        return "-"
    text = f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.0f} s"
    if r.get("train_epochs") is not None:
        epochs = r["train_epochs"]
        text += f", {epochs:.0f} ep" if float(epochs).is_integer() else f", {epochs:.1f} ep"
    return text + (f", {r['stopped']}" if r.get("stopped") else "")


def results_table(results: dict) -> str:
    """Markdown table: name, success [95% CI], training time (epochs, why it stopped), action selection,
    SPL, mean steps, paper success; the references last."""
    lines = ["| policy | success [95% CI] | training | action | SPL | steps | paper |",
             "|---|---|---|---|---|---|---|"]
    for r in results.get("policies", []) + [{**r, "name": f"reference: {r['name']}"}
                                             for r in results.get("references", [])]:
        paper = r.get("paper_success", PAPER_FIG4.get(r["name"]))
        sel = r.get("action_selection")
        lines.append(f"| {r['name']} | {r['success']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | "
                     f"{_training_cell(r)} | {sel.get('chosen', '-') if isinstance(sel, dict) else '-'} | "
                     f"{r['spl']:.2f} | {r.get('mean_steps', float('nan')):.1f} | "
                     f"{'' if paper is None else f'{paper:.2f}'} |")
    return "\n".join(lines)


def cli(argv: list[str]) -> int:
    """``python -m ptzlab fig4`` (see the module docstring).

    Every argument and the ``--results`` path are checked before any policy is trained; a bad one is an
    argparse error (exit status 2) naming it.
    """
    ap = argparse.ArgumentParser(prog="python -m ptzlab fig4", description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="classroom", choices=["classroom", "paper"])
    ap.add_argument("--only", default=None, help="comma-separated policy names, e.g. 2k_ptz_lstm_1,60k_lstm_15")
    ap.add_argument("--episodes-per-room", type=positive_int, default=None)
    ap.add_argument("--e2e-samples", type=positive_int, default=None, help="training pairs per end-to-end policy")
    ap.add_argument("--ptz-epochs", type=positive_int, default=None)
    ap.add_argument("--seed", type=non_negative_int, default=0)
    ap.add_argument("--force", action="store_true", help="retrain and re-evaluate existing results")
    ap.add_argument("--results", default=None, help="fig4.json path (default assets/results/fig4.json)")
    ap.add_argument("--make-dirs", action="store_true", help="create the folder of --results")
    ap.add_argument("--threads", type=positive_int, default=None,
                    help="torch intra-op threads (1 is much faster when other jobs share the cores)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--plot-only", action="store_true",
                    help="redraw the figures and print the table from the results file; train nothing")
    args = ap.parse_args(argv)
    if args.plot_only:
        results_path = Path(args.results or assets_dir() / "results" / "fig4.json")
        out = load_fig4(results_path)
        for png in plot_fig4(out, results_path.parent):
            print(f"wrote {png}")
        print(results_table(out))
        print(findings_text(out))
        return 0
    if args.only is not None:
        try:
            select_specs(args.only)
        except ValueError as err:
            ap.error(f"--only: {err}")
    if args.results is not None:
        check_output_file(args.results, "--results", args.make_dirs)
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    b = Fig4Budget.for_preset(args.preset)
    if args.episodes_per_room is not None:
        b.episodes_per_room = args.episodes_per_room
    if args.e2e_samples is not None:
        b.e2e_samples = args.e2e_samples
    if args.ptz_epochs is not None:
        b.ptz_epochs = args.ptz_epochs
    t0 = time.perf_counter()
    out = run_fig4(args.preset, only=args.only, results_path=args.results, seed=args.seed, force=args.force,
                   budget_override=b, progress=not args.no_progress)
    print(results_table(out))
    print(findings_text(out))
    print(f"fig4 finished in {time.perf_counter() - t0:.0f} s on {machine_description()}")
    return 0
