"""Figure 4 of the paper: data efficiency of PTZ-enabled vs end-to-end navigation policies.

``python -m ptzlab fig4 [--preset classroom] [--only NAMES] [--episodes-per-room N] [--force]``

(a) end-to-end policies trained on D_2k / D_30k / D_60k with maximum sub-trajectory length
    L ∈ {1, 5, 15} (``2k_lstm_1`` … ``60k_lstm_15``) against PTZ-enabled policies (frozen all-noise
    encoder) trained on D_2k (``2k_ptz_lstm_1`` … ``2k_ptz_lstm_15``);
(b) PTZ-enabled, D_2k, L = 1, with the encoder of each Table-1 row (``2k_ptz_lstm_1_fractal``, ...).
(c) ours, beside them: the same families trained with search pairs (``*_search``) and the shipped PTZ
    2k L = 1 head with an explicit search rule (``2k_ptz_lstm_1_search_rule``); :mod:`ptzlab.paper.fig4.search`.

Each policy is trained when missing (weights in ``assets/weights/policies/NAME.pt``, resumable training
state in the cache), evaluated on the seeded navigation episodes of ``ptzlab.navigation.episodes`` and merged into
``assets/results/fig4.json`` (list ``policies``) right away, so an interrupted run resumes where it
stopped. The bar charts ``fig4a_data_efficiency.png`` and ``fig4b_noise_ablation.png``
(``ptzlab.paper.plots.plot_fig4``) follow the paper's layout, with the paper's bar heights
(``ptzlab.paper.numbers.PAPER_FIG4``) marked for comparison; the policies, their order and the file's schema are
``ptzlab.paper.results`` (``all_specs``, ``load_fig4``, ``merge_fig4``). The same episodes also score four
reference rows that learn nothing (``REFERENCES``, list ``references``): the true-pose oracle, three
rules on a *perfect* encoder's (p, t, z) with goals of any size and with the protocol's zoom range
(``ptzlab.world.ptz_geometry``), and a random policy.

Training (every policy, end-to-end and PTZ alike) runs to a validation plateau: the validation loss on
the data set's 'val' split (a held-out training room) is measured every epoch (PTZ) or every quarter of
an epoch (end-to-end), and training stops after ``patience`` = 6 evaluations without a 1 % relative
improvement, keeping the best weights, or after ``max_seconds`` = 20 minutes on the 2 cores, whichever
comes first (``Fig4Budget``; ``ptzlab.training.loop.Plateau``). Each record holds its training seconds,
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
references follow the episodes. ``ptzlab.paper.fig4.losses.loss_anatomy`` (key ``losses``) says where the rest
is lost, and ``run`` records the last run's wall time; ``ptzlab.paper.fig4.report`` prints the tables and checks
the paper's claims.

:func:`run_fig4` is a sequence of named steps over one :class:`PolicyRow` per policy: is it stale
(:func:`row_to_update`), its encoder (:func:`attach_encoder`), its weights, loaded or trained
(:func:`trained_policy`), its action selection (:func:`select_actions`), its test evaluation
(:func:`evaluate_row`); then both modes' test success (:func:`score_the_other_mode`), the loss anatomy
(:func:`refresh_losses`) and the plots.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch

from ptzlab.base import data_paths
from ptzlab.base.checkpoints import CheckpointError
from ptzlab.base.output_files import write_json_atomic
from ptzlab.base.runtime import budget, cache_dir, default_device, machine_description
from ptzlab.navigation import episodes as navigation
from ptzlab.navigation.policy import (
    ACTION_SELECTIONS,
    EndToEndPolicy,
    PTZPolicy,
    RandomPolicy,
    load_policy,
    save_policy,
)
from ptzlab.navigation.rules import OraclePTZPolicy
from ptzlab.navigation.training import PolicyTrainConfig, precompute_ptz_features, train_policy
from ptzlab.paper.fig4 import long as fig4_long
from ptzlab.paper.fig4 import search as fig4_search
from ptzlab.paper.fig4.command import check_shipped_targets, output_paths, shipped_policies_dir  # noqa: F401
from ptzlab.paper.fig4.command import cli as command_cli
from ptzlab.paper.fig4.losses import (  # noqa: F401 (the loss anatomy's names are the driver's too)
    LOSS_KEYS,
    PerfectAnswerPolicy,
    encoder_answers,
    loss_anatomy,
    split_by_start_view,
    stale_encoder_rows,
    train_head_on_perfect_answers,
)
from ptzlab.paper.fig4.provenance import (
    episodes_fingerprint,
    policy_provenance,
    stale_reason,
    validation_rooms,
)
from ptzlab.paper.fig4.report import (  # noqa: F401 (the report's tables are the driver's too)
    check_findings,
    findings_text,
    losses_table,
    print_panel_c,
    results_table,
    search_findings_text,
    search_table,
)
from ptzlab.paper.fig4.search import is_search_spec, search_provenance, search_specs
from ptzlab.paper.numbers import PAPER_FIG4
from ptzlab.paper.plots import plot_fig4
from ptzlab.paper.results import (
    PolicySpec,
    all_specs,
    load_fig4,
    locked,
    merge_fig4,
    store_fig4_references,
    update_fig4,
)
from ptzlab.ptz.models import load_encoder
from ptzlab.ptz.presets import CLASSROOM, PAPER, Preset
from ptzlab.world import (
    rooms as world_rooms,
)  # world_rooms.world_fingerprint() is looked up at each call
from ptzlab.world.explore import load_exploration
from ptzlab.world.ptz_geometry import goal_in_view_at_start

ACTION_SELECTION = (
    "chosen per policy on validation episodes in training rooms: argmax, or a draw from the "
    "softmax of the logits (torch generator seeded with the run's seed); stored in the checkpoint"
)
# Reference rows (no learning) that bracket the bars, evaluated on the same episodes.
REFERENCES = {
    "oracle_pose": "scripted oracle reading the true pose (ptzlab.navigation.episodes.OraclePolicy)",
    "oracle_ptz_rule": "three rules on the geometric (p, t, z) of a perfect encoder, goals of any size "
    "(ptzlab.world.ptz_geometry, min_zoom 0)",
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
    def for_preset(cls, preset: Preset) -> Fig4Budget:
        """The budgets of ``preset`` (:data:`ptzlab.ptz.presets.CLASSROOM`, shrunk under the test flag, or
        :data:`ptzlab.ptz.presets.PAPER`); ValueError for any other."""
        if preset == CLASSROOM:
            return budget(
                cls(),
                cls(
                    ptz_epochs=2,
                    e2e_width=4,
                    e2e_samples=256,
                    e2e_epochs=1,
                    e2e_pairs_per_batch=32,
                    episodes_per_room=2,
                    val_samples=32,
                    val_episodes_per_room=1,
                    patience=2,
                    max_seconds=60.0,
                ),
            )
        if preset == PAPER:
            return cls(
                ptz_epochs=1000,
                e2e_width=64,
                e2e_samples=40_000_000,
                e2e_epochs=400,
                e2e_pairs_per_batch=256,
                max_seconds=4 * 3600.0,
            )
        raise ValueError(
            f"no Figure 4 budget for preset {preset!r}; use ptzlab.ptz.presets.CLASSROOM or PAPER"
        )


def select_specs(only=None) -> list[PolicySpec]:
    """Specs filtered by name (a list, or a comma-separated string); unknown names are a ValueError. Panels
    (a) and (b) (``results.all_specs``), (c) (``fig4_search.search_specs``), then ``fig4_long.long_specs``:
    the ``*_long`` rows (hours each) only when named, never in a run of the whole figure."""
    specs = all_specs() + search_specs() + fig4_long.long_specs()
    if not only:
        return [s for s in specs if not fig4_long.is_long_spec(s)]
    names = [n.strip() for n in (only.split(",") if isinstance(only, str) else only) if n.strip()]
    known = {s.name for s in specs}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown Figure 4 policies {bad}; known: {sorted(known)}")
    return [s for s in specs if s.name in names]


def evaluate_references(episodes, seed: int = 0) -> list[dict]:
    """Success, 95% interval, SPL and mean steps of every ``REFERENCES`` row on ``episodes``."""
    policies = {
        "oracle_pose": navigation.OraclePolicy(),
        "oracle_ptz_rule": OraclePTZPolicy(episodes, min_zoom=0.0),
        "oracle_ptz_rule_protocol_zoom": OraclePTZPolicy(episodes, min_zoom=0.5),
        "random": RandomPolicy(seed=seed, actions=(1, 2, 3)),
    }
    rows = []
    for name, policy in policies.items():
        summary = navigation.evaluate(policy, episodes).summary()
        rows.append(
            {
                "name": name,
                "description": REFERENCES[name],
                "success": summary["success"],
                "ci95": summary["ci95"],
                "spl": summary["spl"],
                "mean_steps": summary["mean_steps"],
                "episodes": summary["episodes"],
            }
        )
    return rows


# ---------------------------------------------------------------------------------------- training
def train_config(spec: PolicySpec, budgets: Fig4Budget, seed: int) -> PolicyTrainConfig:
    """The training recipe of ``spec`` under ``budgets``: a PTZ policy by epochs of its data, an end-to-end
    one by an equal number of (frame, goal) pairs whatever the data set (``Fig4Budget``)."""
    stop = dict(
        patience=budgets.patience, min_delta=budgets.min_delta, max_seconds=budgets.max_seconds
    )
    if spec.encoder is not None:
        return PolicyTrainConfig(
            max_len=spec.max_len,
            epochs=budgets.ptz_epochs,
            batch_size=budgets.ptz_batch,
            val_samples=budgets.val_samples,
            seed=seed,
            **stop,
        )
    mean_len = (spec.max_len + 1) / 2
    batch = max(1, int(round(budgets.e2e_pairs_per_batch / mean_len)))
    per_epoch = max(batch, int(budgets.e2e_samples / mean_len / budgets.e2e_epochs))
    return PolicyTrainConfig(
        max_len=spec.max_len,
        epochs=budgets.e2e_epochs,
        batch_size=batch,
        samples_per_epoch=per_epoch,
        val_samples=budgets.val_samples,
        seed=seed,
        val_every=min(budgets.e2e_val_every, float(budgets.e2e_epochs)),
        **stop,
    )


def choose_action_selection(policy, episodes, seed: int = 0, progress: bool | None = None) -> dict:
    """Run ``policy`` on (validation) ``episodes`` by argmax and by seeded softmax draws; keep the better.

    The policy ends acting by the chosen mode (ties go to argmax). ``progress``: a bar per run (None: in a
    notebook kernel only, ``ptzlab.base.progress.wanted``).

    Returns
    -------
    dict ``{'chosen': 'argmax' | 'sample', 'seed': seed, 'validation': {mode: {success, ci95, spl,
    episodes}}}``.
    """
    out = {}
    for mode in ACTION_SELECTIONS:
        policy.set_action_selection(mode, seed)
        summary = navigation.evaluate(
            policy, episodes, image_size=policy.crop_size, progress=progress
        ).summary()
        out[mode] = {k: summary[k] for k in ("success", "ci95", "spl", "episodes")}
    chosen = "sample" if out["sample"]["success"] > out["argmax"]["success"] else "argmax"
    policy.set_action_selection(chosen, seed)
    return {"chosen": chosen, "seed": seed, "validation": out}


def encoder_path(row: str, weights_dir=None) -> Path:
    """``ptz_<row>.pt`` in ``weights_dir``, by default ``weights/ptz_<row>.pt`` where :mod:`ptzlab.base.data_paths`
    finds it (the shipped Table-1 encoders)."""
    if weights_dir is None:
        return data_paths.path_for(f"weights/ptz_{row}.pt")
    return Path(weights_dir) / f"ptz_{row}.pt"


def _relative(path: Path) -> str:
    return data_paths.record_name(path)


@dataclass
class Fig4Run:
    """What every step of :func:`run_fig4` shares: settings, paths, episodes, caches and the records so far.

    ``records`` maps a policy's name to its fig4.json record (as read at the start, updated as rows are
    done); ``changed`` lists the policies trained or re-evaluated by this call. The caches keep one data set,
    one encoder and one set of PTZ features in memory at a time.
    """

    preset: Preset
    budgets: Fig4Budget
    seed: int
    force: bool
    progress: bool
    log: Callable[[str], None]
    load_data: Callable[[str], dict]
    results_path: Path
    policies_dir: Path
    encoders_dir: Path | None
    work_dir: Path
    specs: list
    episodes: list
    episodes_sha: str
    val_episodes: list
    existing: dict
    records: dict
    device: torch.device | None = None
    changed: list = field(default_factory=list)
    data_cache: dict = field(default_factory=dict)
    encoder_cache: dict = field(default_factory=dict)
    feature_cache: dict = field(default_factory=dict)
    _protocol: dict = field(default_factory=dict)

    def data(self, name: str) -> dict:
        """The exploration data set ``name`` (one in memory at a time)."""
        if name not in self.data_cache:
            self.data_cache.clear()
            self.data_cache[name] = self.load_data(name)
        return self.data_cache[name]

    def protocol(self) -> dict:
        """fig4.json's ``protocol``: the episodes, the success rule, the budgets and the action selection
        (the world's fingerprint taken once per run)."""
        if not self._protocol:
            self._protocol.update(
                {
                    "rooms": list(navigation.TEST_ROOMS),
                    "episodes_per_room": self.budgets.episodes_per_room,
                    "max_steps": navigation.MAX_STEPS,
                    "success_radius_m": navigation.SUCCESS_RADIUS,
                    "success_angle_deg": 30.0,
                    "start_forward_steps": navigation.FORWARD_STEPS,
                    "spl_shortest_path_m": navigation.FORWARD_STEPS * navigation.STEP_LENGTH,
                    "seed": self.seed,
                    "budget": asdict(self.budgets),
                    "preset": self.preset.name,
                    "world": world_rooms.world_fingerprint(),
                    "episodes_sha": self.episodes_sha,
                    "action_selection": ACTION_SELECTION,
                    "validation_rooms": validation_rooms(),
                    "validation_episodes_per_room": self.budgets.val_episodes_per_room,
                }
            )
        return self._protocol


@dataclass
class PolicyRow:
    """One Figure 4 policy on its way through :func:`run_fig4`: why it is redone, its encoder, its trained
    and selected policy, and the record it ends with.

    ``stale`` is the reason it is trained or re-evaluated ('forced', 'no result', 'encoder_sha256 changed',
    'episodes changed', ...); ``train_info`` is what its checkpoint's ``meta['train']`` records;
    ``selection`` its action selection (:func:`choose_action_selection`'s dict); ``record`` its fig4.json row;
    ``init`` the policy file its training starts from (None: from scratch).
    """

    spec: PolicySpec
    data: dict
    config: PolicyTrainConfig
    weights: Path
    encoder_file: Path | None
    provenance: dict
    stale: str
    encoder: torch.nn.Module | None = None
    encoder_info: dict | None = None
    policy: object = None
    selection: dict | None = None
    record: dict | None = None
    init: Path | None = (
        None  # a policy file whose weights training starts from (panel (c) end to end)
    )


def start_run(
    preset: Preset,
    only,
    results_path,
    policies_dir,
    encoders_dir,
    work_dir,
    seed: int,
    force: bool,
    budget_override,
    load_data,
    progress: bool,
    log,
    replace_shipped: bool = False,
) -> Fig4Run:
    """The run's settings, paths, episodes and the records already in the results file."""
    if not isinstance(preset, Preset):
        raise ValueError(
            f"preset must be a ptzlab.ptz.presets.Preset (get_preset(name)), got {preset!r}"
        )
    budgets = budget_override or Fig4Budget.for_preset(preset)
    results_path, policies_dir = output_paths(results_path, policies_dir)
    check_shipped_targets(
        results_path,
        policies_dir,
        replace_shipped,
        settings=None
        if budgets == Fig4Budget.for_preset(preset)
        else "budgets other than the preset's",
    )
    existing = load_fig4(results_path)
    episodes = navigation.make_episodes(per_room=budgets.episodes_per_room, seed=seed)
    return Fig4Run(
        preset=preset,
        budgets=budgets,
        seed=seed,
        force=force,
        progress=progress,
        log=log,
        load_data=load_data or load_exploration,
        results_path=results_path,
        policies_dir=policies_dir,
        encoders_dir=encoders_dir,
        work_dir=Path(work_dir or cache_dir() / "fig4"),
        specs=select_specs(only),
        episodes=episodes,
        episodes_sha=episodes_fingerprint(episodes),
        val_episodes=navigation.make_episodes(
            rooms=validation_rooms(), per_room=budgets.val_episodes_per_room, seed=seed
        ),
        existing=existing,
        records={r["name"]: r for r in existing["policies"]},
    )


def drop_other_episodes(run: Fig4Run) -> None:
    """Remove the results of other episodes (another world or protocol): never shown beside today's."""
    others = [
        r["name"] for r in run.existing["policies"] if r.get("episodes_sha") != run.episodes_sha
    ]
    if not others:
        return
    with locked(run.results_path):
        data = load_fig4(run.results_path)
        data["policies"] = [
            r for r in data["policies"] if r.get("episodes_sha") == run.episodes_sha
        ]
        write_json_atomic(run.results_path, data)
    run.log(
        f"fig4: removed the results of other episodes for {others} (each is retrained or re-evaluated "
        "when selected)"
    )


def refresh_references(run: Fig4Run) -> None:
    """Evaluate the reference rows and store the protocol when forced, missing or of other episodes."""
    old_protocol = run.existing.get("protocol") or {}
    if (
        run.force
        or "references" not in run.existing
        or old_protocol.get("episodes_sha") != run.episodes_sha
    ):
        store_fig4_references(run.results_path, evaluate_references(run.episodes, run.seed))
        protocol = run.protocol()
        update_fig4(run.results_path, protocol=protocol)
        run.log(
            f"fig4: references evaluated on {len(run.episodes)} episodes (world {protocol['world']})"
        )


def row_to_update(run: Fig4Run, index: int, spec: PolicySpec) -> PolicyRow | None:
    """The row of ``spec`` when it must be trained or re-evaluated; None when up to date or its encoder is
    missing (reported)."""
    data = run.data(spec.data)
    cfg = fig4_long.row_config(run, spec, train_config(spec, run.budgets, run.seed))
    encoder_file = (
        encoder_path(spec.encoder, run.encoders_dir) if spec.encoder is not None else None
    )
    if encoder_file is not None and not encoder_file.is_file():
        run.log(
            f"fig4 [{index + 1}/{len(run.specs)}] {spec.name}: skipped, encoder {encoder_file} is missing "
            "(build it with python -m ptzlab table1)"
        )
        return None
    if is_search_spec(spec) and not fig4_long.is_long_spec(spec):
        provenance = search_provenance(
            spec, cfg, run.budgets, data, encoder_file, run.seed, run.policies_dir
        )
    else:
        provenance = policy_provenance(spec, cfg, run.budgets, data, encoder_file, run.seed)
    recorded = run.records.get(spec.name)
    if run.force:
        stale = "forced"
    elif recorded is None:
        stale = "no result"
    else:
        stale = stale_reason(recorded.get("provenance"), provenance)
        if stale is None and recorded.get("episodes_sha") != run.episodes_sha:
            stale = "episodes changed"
    if stale is None:
        return None
    run.log(f"fig4 [{index + 1}/{len(run.specs)}] {spec.name} ({stale})")
    return PolicyRow(
        spec=spec,
        data=data,
        config=cfg,
        weights=run.policies_dir / f"{spec.name}.pt",
        encoder_file=encoder_file,
        provenance=provenance,
        stale=stale,
    )


def attach_encoder(run: Fig4Run, row: PolicyRow) -> None:
    """The row's frozen PTZ encoder (one kept loaded) and the facts of it a record keeps; none end to end."""
    if row.spec.encoder is None:
        return
    if row.spec.encoder not in run.encoder_cache:
        run.encoder_cache.clear()
        run.encoder_cache[row.spec.encoder] = load_encoder(row.encoder_file, device=run.device)
    row.encoder = run.encoder_cache[row.spec.encoder]
    enc_cfg = getattr(row.encoder, "config", {}) or {}
    row.encoder_info = {
        k: enc_cfg.get(k) for k in ("width", "crop_size", "steps", "train_seconds", "seed")
    }


def shipped_weights(run: Fig4Run, row: PolicyRow):
    """The row's policy file when it loads and records today's provenance (else None, with the reason logged)."""
    if not row.weights.is_file() or run.force:
        return None
    try:
        policy = load_policy(row.weights, encoder=row.encoder, device=run.device)
    except CheckpointError as err:
        run.log(f"  retraining: {err}")
        return None
    reason = stale_reason(policy.meta.get("provenance"), row.provenance)
    if reason is not None:
        run.log(f"  retraining: the weights' {reason}")
        return None
    run.log(f"  loaded trained weights {row.weights}")
    return policy


def ptz_features(run: Fig4Run, row: PolicyRow) -> dict:
    """PTZ features of the row's encoder on its data, with offsets up to the longest L selected for that
    pair (one set kept in memory)."""
    key = (row.spec.encoder, row.spec.data)
    need = max(s.max_len for s in run.specs if (s.encoder, s.data) == key)
    if key not in run.feature_cache:
        run.feature_cache.clear()
        started = time.perf_counter()
        run.feature_cache[key] = {
            split: precompute_ptz_features(
                row.encoder,
                row.data[split]["frames"],
                need,
                device=run.device,
                progress=run.progress,
            )
            for split in ("train", "val")
        }
        run.log(
            f"  PTZ features of {row.spec.encoder} on {row.spec.data} (offsets 1..{need}) in "
            f"{time.perf_counter() - started:.0f} s"
        )
    return run.feature_cache[key]


def train_row(run: Fig4Run, row: PolicyRow, until_epoch: float | None = None) -> dict:
    """Train the row's policy afresh (resuming its training state, ``fig4_long.state_file`` for a ``*_long`` row;
    ``until_epoch`` pauses), write it to ``row.weights`` and return its training summary (``meta['train']``)."""
    torch.manual_seed(run.seed)
    spec, cfg = row.spec, row.config
    if row.encoder is not None:
        policy = PTZPolicy(
            row.encoder,
            encoder_name=spec.encoder,
            encoder_path=_relative(row.encoder_file),
            stateless=spec.max_len == 1,
        )
        features = ptz_features(run, row)
    else:
        policy = EndToEndPolicy(
            width=run.budgets.e2e_width,
            crop_size=row.data["train"]["frames"].shape[2],
            stateless=spec.max_len == 1,
        )
        features = None
    if (
        row.init is not None
    ):  # start from a trained policy's weights (its LSTM, head and, end to end, trunk)
        policy.load_state_dict(
            load_policy(row.init, encoder=row.encoder, device="cpu").trainable_state_dict(),
            strict=False,
        )
    # the state resumes only the same recipe on the same encoder and data
    cfg.extra = {
        "encoder_sha256": row.provenance["encoder_sha256"],
        "data_fingerprint": row.provenance["data_fingerprint"],
    }
    if row.init is not None:  # nor a state trained from another start
        cfg.extra["init"] = row.provenance["recipe"].get("init")
    state_file = fig4_long.state_file(run, spec.name) or run.work_dir / f"{spec.name}.state.pt"
    if run.force and state_file.is_file():
        state_file.unlink()  # --force: start this policy's training afresh

    def train():
        return train_policy(
            policy,
            row.data,
            cfg,
            checkpoint=state_file,
            device=run.device,
            progress=run.progress,
            ptz_features=features,
            until_epoch=until_epoch,
            **fig4_long.train_kwargs(run, row),
        )

    try:
        info = train()
    except CheckpointError as err:
        run.log(f"  discarding the training state of another recipe or data ({err})"[:200])
        state_file.unlink(missing_ok=True)
        info = train()
    train_info = {
        "seconds": info["train_seconds"],
        "steps": info["steps"],
        "epochs": info["epochs_done"],
        "best_epoch": info["best_epoch"],
        "best_step": info["best_step"],
        "val_acc": info["best_val_acc"],
        "best_val_loss": info["best_val_loss"],
        "stopped": info["stopped"],
        "evaluations": len(info["history"]),
        "config": cfg.recipe(),
        **fig4_long.success_record(cfg, info),
    }
    save_policy(
        policy,
        row.weights,
        train=train_info,
        name=spec.name,
        data=spec.data,
        max_len=spec.max_len,
        provenance=row.provenance,
    )
    run.log(
        f"  trained in {info['train_seconds']:.0f} s ({info['steps']} steps, {info['epochs_done']} epochs, "
        f"stopped: {info['stopped']}), best val loss {info['best_val_loss']:.3f} (epoch {info['best_epoch']})"
    )
    return train_info


def trained_policy(run: Fig4Run, row: PolicyRow) -> None:
    """``row.policy``: the shipped weights when they are today's, else trained; always loaded from the file,
    so what is evaluated is exactly what is shipped (compact float16 weights)."""
    row.policy = shipped_weights(run, row)
    if row.policy is None:
        if row.spec.name == fig4_search.RULE_ROW:
            build_rule_row(run, row)
        elif is_search_spec(row.spec) and not fig4_long.is_long_spec(row.spec):
            train_search_row(run, row)
        else:
            train_row(run, row)
        row.policy = load_policy(row.weights, encoder=row.encoder, device=run.device)


def select_actions(run: Fig4Run, row: PolicyRow) -> None:
    """``row.selection``: the recorded action selection when the policy acts by it, else chosen again on the
    validation episodes and stored in the checkpoint (:func:`choose_action_selection`)."""
    policy = row.policy
    selection = policy.meta.get("selection")
    if not (
        isinstance(selection, dict)
        and selection.get("chosen") == policy.action_selection
        and selection.get("seed") == policy.sampling_seed
    ):
        selection = choose_action_selection(
            policy, run.val_episodes, run.seed, progress=run.progress
        )
        save_policy(
            policy, row.weights, **{**policy.meta, "selection": selection}
        )  # float16 round trip: exact
        row.policy = load_policy(row.weights, encoder=row.encoder, device=run.device)
        run.log(
            f"  action selection: {selection['chosen']} (validation success argmax "
            f"{selection['validation']['argmax']['success']:.2f}, sample "
            f"{selection['validation']['sample']['success']:.2f})"
        )
    row.selection = selection


def evaluate_row(run: Fig4Run, row: PolicyRow, started: float) -> None:
    """Evaluate ``row.policy`` on the test episodes; its record goes into fig4.json and ``run.records``."""
    spec, policy, selection = row.spec, row.policy, row.selection
    eval_started = time.perf_counter()
    result = navigation.evaluate(
        policy, run.episodes, image_size=policy.crop_size, progress=run.progress
    )
    summary = result.summary()
    train_info = dict(policy.meta.get("train", {}))
    row.record = {
        "name": spec.name,
        "encoder": spec.encoder,
        "data": spec.data,
        "max_len": spec.max_len,
        "panel": spec.panel,
        "success": summary["success"],
        "ci95": summary["ci95"],
        "spl": summary["spl"],
        "mean_steps": summary["mean_steps"],
        "episodes": summary["episodes"],
        "per_room": summary["per_room"],
        "paper_success": PAPER_FIG4.get(spec.name),
        "train_seconds": train_info.get("seconds"),
        "train_steps": train_info.get("steps"),
        "train_epochs": train_info.get("epochs"),
        "best_val_loss": train_info.get("best_val_loss"),
        "stopped": train_info.get("stopped"),
        "action_selection": {**selection, "test": {selection["chosen"]: summary["success"]}},
        "encoder_checkpoint": row.encoder_info,
        "provenance": row.provenance,
        "episodes_sha": run.episodes_sha,
        "eval_seconds": time.perf_counter() - eval_started,
        "train": train_info,
        "weights": _relative(row.weights) if row.weights.is_file() else None,
        "machine": machine_description(),
        "seed": run.seed,
        "preset": run.preset.name,
    }
    if is_search_spec(
        spec
    ):  # panel (c): the search choice and the goal-in-view split of the loss table
        row.record["search"] = policy.meta.get("search")
        row.record["start_view"] = split_by_start_view(result, goal_in_view_at_start(run.episodes))
    merge_fig4(run.results_path, row.record, run.protocol())
    run.records[spec.name] = row.record
    run.log(
        f"  success {summary['success']:.3f} [{summary['ci95'][0]:.2f}, {summary['ci95'][1]:.2f}] "
        f"SPL {summary['spl']:.3f} steps {summary['mean_steps']:.1f} ({time.perf_counter() - started:.0f} s)"
    )


def update_row(run: Fig4Run, row: PolicyRow) -> None:
    """One stale row's steps: encoder, weights (loaded or trained), action selection, test evaluation."""
    started = time.perf_counter()
    run.changed.append(row.spec.name)
    attach_encoder(run, row)
    trained_policy(run, row)
    select_actions(run, row)
    evaluate_row(run, row, started)


def best_end_to_end(results: dict) -> str | None:
    """The name of the paper-recipe end-to-end policy with the highest test success in ``results`` (None when
    none; panel (c)'s rows with search pairs are not the paper's)."""
    rows = [
        r
        for r in results.get("policies", [])
        if r.get("encoder") is None and "success" in r and r.get("panel") != "c"
    ]
    return max(rows, key=lambda r: r["success"])["name"] if rows else None


def score_the_other_mode(run: Fig4Run) -> None:
    """Test success of the mode not chosen, for PTZ 2k L=1 and the best end-to-end policy."""
    for name in ["2k_ptz_lstm_1", best_end_to_end({"policies": list(run.records.values())})]:
        record = run.records.get(name)
        selection = (record or {}).get("action_selection")
        if (
            not isinstance(selection, dict)
            or set(selection.get("test", {})) == set(ACTION_SELECTIONS)
            or not record.get("weights")
        ):
            continue
        path = Path(record["weights"])
        path = data_paths.resolve_record(path)
        encoder = (
            None
            if record.get("encoder") is None
            else load_encoder(encoder_path(record["encoder"], run.encoders_dir), device=run.device)
        )
        policy = load_policy(path, encoder=encoder, device=run.device)
        other = next(m for m in ACTION_SELECTIONS if m != selection["chosen"])
        policy.set_action_selection(other, selection["seed"])
        success = navigation.evaluate(
            policy, run.episodes, image_size=policy.crop_size, progress=run.progress
        ).summary()["success"]
        record = {
            **record,
            "action_selection": {**selection, "test": {**selection["test"], other: success}},
        }
        merge_fig4(run.results_path, record)
        run.records[name] = record
        run.log(f"fig4: {name} on the test episodes by {other}: {success:.3f}")


LOSS_POLICY = "2k_ptz_lstm_1"  # the policy whose lost success the loss anatomy explains


def refresh_losses(run: Fig4Run) -> None:
    """Recompute fig4.json's ``losses`` when PTZ 2k L=1 was redone, or the episodes, its provenance or the
    table's keys differ from the stored table's (:func:`ptzlab.paper.fig4.losses.loss_anatomy`)."""
    out = load_fig4(run.results_path)
    losses = out.get("losses") or {}
    head_record = run.records.get(LOSS_POLICY)
    if head_record is None or not (
        LOSS_POLICY in run.changed
        or losses.get("episodes_sha") != run.episodes_sha
        or losses.get("policy_provenance") != head_record.get("provenance")
        or any(k not in losses for k in LOSS_KEYS)
    ):  # else only new encoder rows
        rows = stale_encoder_rows(losses, run.episodes, run.encoders_dir)
        return None if rows is None else update_fig4(run.results_path, losses={**losses, **rows})
    encoder = load_encoder(encoder_path("all_noise", run.encoders_dir), device=run.device)
    head = load_policy(run.policies_dir / f"{LOSS_POLICY}.pt", encoder=encoder, device=run.device)
    data = run.data_cache.get("2k") or run.load_data("2k")
    head_spec = next(spec for spec in all_specs() if spec.name == LOSS_POLICY)
    table = loss_anatomy(
        run.episodes,
        out.get("references", []),
        encoder=encoder,
        head=head,
        policy_success=head_record["success"],
        data=data,
        train_config=train_config(head_spec, run.budgets, run.seed),
        seed=run.seed,
        progress=run.progress,
        weights_dir=run.encoders_dir,
    )
    table["policy_provenance"] = head_record.get("provenance")
    update_fig4(run.results_path, losses=table)
    run.log(
        f"fig4: losses: encoder IoU {table['encoder']['overlap_iou']:.2f}, head on perfect answers "
        f"{table['head_perfect_answers']['success']:.2f}, head trained on perfect answers "
        f"{table['head_trained_on_perfect_answers']['success']:.2f}"
    )


def run_fig4(
    preset: Preset = CLASSROOM,
    only=None,
    results_path=None,
    policies_dir=None,
    encoders_dir=None,
    work_dir=None,
    seed: int = 0,
    force: bool = False,
    budget_override: Fig4Budget | None = None,
    load_data=None,
    progress: bool = True,
    log=print,
    plots: bool = True,
    replace_shipped: bool = False,
) -> dict:
    """Train what is missing or stale and evaluate the Figure 4 policies; returns the fig4.json dict.

    Parameters
    ----------
    preset : ptzlab.ptz.presets.Preset
        Training budgets (``Fig4Budget.for_preset``; the test flag shrinks the classroom one).
    only : names (list or comma-separated) to restrict to; default all of Figure 4.
    results_path, policies_dir, encoders_dir, work_dir : default ``results/fig4.json`` and
        ``weights/policies/`` of :func:`ptzlab.base.data_paths.output_root` (the checkout's ``assets/``;
        ``<results folder>/policies`` for another results file, :func:`output_paths`), the encoders where
        :mod:`ptzlab.base.data_paths` finds them, and ``<cache>/fig4/``.
    replace_shipped : allow writing the shipped results file or policies (:func:`check_shipped_targets`:
        never under the test flag or with a ``budget_override`` other than the preset's); an InputError
        before any work otherwise.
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
    run = start_run(
        preset,
        only,
        results_path,
        policies_dir,
        encoders_dir,
        work_dir,
        seed,
        force,
        budget_override,
        load_data,
        progress,
        log,
        replace_shipped,
    )
    drop_other_episodes(run)
    refresh_references(run)
    run.device = default_device()
    fig4_long.ensure_lr_choice(run)  # the *_long rows' learning rate, when one is selected
    for index, spec in enumerate(run.specs):
        row = row_to_update(run, index, spec)
        if row is not None:
            update_row(run, row)
    if not run.changed:
        log(
            f"fig4: all {len(run.specs)} selected policies already in {run.results_path} and up to date"
        )
    score_the_other_mode(run)
    refresh_losses(run)
    if (
        run.changed
    ):  # a call that trained or re-evaluated nothing keeps the record of the run that did
        update_fig4(
            run.results_path,
            run={
                "seconds": round(time.perf_counter() - started, 1),
                "trained_or_evaluated": run.changed,
                "machine": machine_description(),
                "preset": run.preset.name,
            },
        )
    out = load_fig4(run.results_path)
    if plots:  # the figures follow the results even when nothing was retrained (a new palette, say)
        plot_fig4(out, run.results_path.parent)
    return out


def cli(argv: list[str]) -> int:
    """``python -m ptzlab fig4`` (see the module docstring; the command line is :mod:`ptzlab.paper.fig4.command`)."""
    return command_cli(argv)


# ----------------------------------------------------------------------------- panel (c): search rows
def _validation_success(selection: dict) -> float:
    return selection["validation"][selection["chosen"]]["success"]


def train_search_row(run: Fig4Run, row: PolicyRow) -> dict:
    """A Figure 4 (c) search row: train every candidate of the row's grid (:func:`ptzlab.paper.fig4.search.search_grid`) (cached, resumable), choose each one's action selection on
    the validation episodes and write the best to ``row.weights``; the grid's record (``meta['search']``)."""
    grid, results, best = fig4_search.search_grid(row.spec), [], None
    for cand in grid:
        tag = f"{cand['label']}-{cand['share']:g}"
        cfg = replace(row.config, search=dict(cand))
        prov = {**row.provenance, "recipe": {**row.provenance["recipe"], "candidate": cand}}
        spec = replace(row.spec, name=f"{row.spec.name}.{tag}")
        cand_row = replace(
            row,
            spec=spec,
            config=cfg,
            provenance=prov,
            weights=run.work_dir / f"{spec.name}.pt",
            init=fig4_search.warm_start(row.spec, run.policies_dir),
        )
        if cand_row.init is not None and not cand_row.init.is_file():
            raise FileNotFoundError(
                f"{row.spec.name} starts from {cand_row.init}; run python -m ptzlab fig4 "
                f"--only {cand_row.init.stem}"
            )
        policy = _cached_candidate(run, cand_row)
        if policy is None:
            run.log(f"  search candidate {tag}")
            train_row(run, cand_row)
            policy = load_policy(cand_row.weights, encoder=row.encoder, device=run.device)
        selection = policy.meta.get("selection")
        if not isinstance(selection, dict):
            selection = choose_action_selection(
                policy, run.val_episodes, run.seed, progress=run.progress
            )
            save_policy(policy, cand_row.weights, **{**policy.meta, "selection": selection})
        results.append(
            {
                "settings": cand,
                "selection": selection,
                "train_seconds": policy.meta.get("train", {}).get("seconds"),
            }
        )
        run.log(
            f"  search candidate {tag}: validation success {_validation_success(selection):.3f}"
        )
        if best is None or _validation_success(selection) > _validation_success(best[1]):
            best = (cand_row, selection)
    chosen_row, selection = best
    record = {
        "chosen": chosen_row.config.search,
        "grid": results,
        "init": None if chosen_row.init is None else chosen_row.init.stem,
        "chosen_on": {"rooms": validation_rooms(), "episodes": len(run.val_episodes)},
    }
    policy = load_policy(chosen_row.weights, encoder=row.encoder, device=run.device)
    save_policy(
        policy,
        row.weights,
        **{**policy.meta, "name": row.spec.name, "provenance": row.provenance, "search": record},
    )
    return record


def _cached_candidate(run: Fig4Run, row: PolicyRow):
    """A candidate's cached policy file when it records the candidate's provenance (else None)."""
    if run.force or not row.weights.is_file():
        return None
    try:
        policy = load_policy(row.weights, encoder=row.encoder, device=run.device)
    except CheckpointError:
        return None
    return policy if policy.meta.get("provenance") == row.provenance else None


def build_rule_row(run: Fig4Run, row: PolicyRow) -> dict:
    """Figure 4 (c)'s rule row: the shipped head with each radius of :data:`ptzlab.paper.fig4.search.RULE_PX_GRID`, action selection and radius
    chosen on the validation episodes; written to ``row.weights``. Returns its ``meta['search']``."""
    head_file = run.policies_dir / f"{fig4_search.RULE_HEAD}.pt"
    if not head_file.is_file():
        raise FileNotFoundError(
            f"{fig4_search.RULE_ROW} needs the trained head {head_file}; run python -m ptzlab fig4 "
            f"--only {fig4_search.RULE_HEAD}"
        )
    results, best = [], None
    for px in fig4_search.RULE_PX_GRID:
        policy = load_policy(head_file, encoder=row.encoder, device=run.device).set_search_rule(px)
        selection = choose_action_selection(
            policy, run.val_episodes, run.seed, progress=run.progress
        )
        results.append({"no_overlap_px": px, "selection": selection})
        run.log(
            f"  rule radius {px:g} px: validation success {_validation_success(selection):.3f} "
            f"({selection['chosen']})"
        )
        if best is None or _validation_success(selection) > _validation_success(best[1]):
            best = (px, selection)
    px, selection = best
    policy = load_policy(head_file, encoder=row.encoder, device=run.device).set_search_rule(px)
    policy.set_action_selection(selection["chosen"], selection["seed"])
    record = {
        "rule_px": px,
        "grid": results,
        "chosen_on": {"rooms": validation_rooms(), "episodes": len(run.val_episodes)},
    }
    train = {
        "seconds": 0.0,
        "steps": 0,
        "stopped": f"not trained: the shipped {fig4_search.RULE_HEAD} head",
    }
    save_policy(
        policy,
        row.weights,
        **{
            **policy.meta,
            "name": row.spec.name,
            "provenance": row.provenance,
            "selection": selection,
            "search": record,
            "head": fig4_search.RULE_HEAD,
            "head_train": policy.meta.get("train"),
            "train": train,
        },
    )
    return record
