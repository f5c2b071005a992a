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

Budget choice (classroom preset, 2 CPU cores): every end-to-end policy sees the same number of training
samples (``e2e_samples`` (frame, goal) pairs), so the three data sets compete at equal compute; the
PTZ policies train a small LSTM on precomputed PTZ vectors for a fixed number of epochs. The values
actually used are recorded per policy in fig4.json (``train``).
"""
from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from ptzlab.paper import PAPER_FIG4
from ptzlab.plots import plot_fig4
from ptzlab.results import MAX_LENS, PolicySpec, all_specs, load_fig4, merge_fig4, store_fig4_references
from ptzlab.runtime import (assets_dir, budget, cache_dir, check_output_file, default_device, machine_description,
                            non_negative_int, positive_int)

# Greedy argmax makes an imperfect deterministic policy loop (turn left, turn right, left, ...) forever;
# drawing from the softmax (seeded: the same draws for every run) breaks such loops, for every policy alike.
ACTION_SELECTION = "sampled from the softmax of the logits (torch generator seeded with the run's seed)"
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
    """Training budgets of one preset (see the module docstring)."""

    ptz_epochs: int = 40
    ptz_batch: int = 64
    e2e_width: int = 16
    e2e_samples: int = 60_000  # (frame, goal) pairs seen by each end-to-end policy
    e2e_pairs_per_batch: int = 128
    e2e_epochs: int = 6
    episodes_per_room: int = 30
    val_samples: int = 256

    @classmethod
    def for_preset(cls, preset: str) -> "Fig4Budget":
        if preset == "classroom":
            return budget(cls(), cls(ptz_epochs=2, e2e_width=4, e2e_samples=256, e2e_epochs=1,
                                     e2e_pairs_per_batch=32, episodes_per_room=2, val_samples=32))
        if preset == "paper":
            return cls(ptz_epochs=100, e2e_width=64, e2e_samples=2_000_000, e2e_epochs=20,
                       e2e_pairs_per_batch=256)
        raise ValueError(f"unknown preset {preset!r}; choose 'classroom' or 'paper'")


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
    from ptzlab import navigation
    from ptzlab.policy import RandomPolicy
    from ptzlab.ptz_geometry import OraclePTZPolicy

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
    from ptzlab.policy import PolicyTrainConfig

    if spec.encoder is not None:
        return PolicyTrainConfig(max_len=spec.max_len, epochs=b.ptz_epochs, batch_size=b.ptz_batch,
                                 val_samples=b.val_samples, seed=seed)
    mean_len = (spec.max_len + 1) / 2
    batch = max(1, int(round(b.e2e_pairs_per_batch / mean_len)))
    per_epoch = max(batch, int(b.e2e_samples / mean_len / b.e2e_epochs))
    return PolicyTrainConfig(max_len=spec.max_len, epochs=b.e2e_epochs, batch_size=batch,
                             samples_per_epoch=per_epoch, val_samples=b.val_samples, seed=seed)


def encoder_path(row: str, weights_dir=None) -> Path:
    """``assets/weights/ptz_<row>.pt`` (the shipped Table-1 encoders)."""
    return Path(weights_dir or assets_dir() / "weights") / f"ptz_{row}.pt"


def _relative(path: Path) -> str:
    from ptzlab.runtime import repo_root

    try:
        return str(Path(path).resolve().relative_to(repo_root()))
    except ValueError:
        return str(Path(path).resolve())


def run_fig4(preset: str = "classroom", only=None, results_path=None, policies_dir=None, encoders_dir=None,
             work_dir=None, seed: int = 0, force: bool = False, budget_override: Fig4Budget | None = None,
             load_data=None, progress: bool = True, log=print, plots: bool = True) -> dict:
    """Train what is missing and evaluate the Figure 4 policies; returns the fig4.json dict.

    Parameters
    ----------
    preset : 'classroom' or 'paper' (training budgets; the test flag shrinks the classroom one).
    only : names (list or comma-separated) to restrict to; default all of Figure 4.
    results_path, policies_dir, encoders_dir, work_dir : default assets/results/fig4.json,
        assets/weights/policies/, assets/weights/, cache/fig4/.
    force : retrain and re-evaluate even when a result exists.
    budget_override : a ``Fig4Budget`` instead of the preset's.
    load_data : callable(name) -> {'train': split, 'val': split} (default
        ``ptzlab.world.explore.load_exploration``), for tests with tiny data.

    A missing encoder is reported and its policies skipped (build it with ``python -m ptzlab table1``);
    a missing exploration data set raises the loader's error naming ``python -m ptzlab collect``.
    """
    import torch

    from ptzlab import navigation
    from ptzlab.models import load_encoder
    from ptzlab.policy import EndToEndPolicy, PTZPolicy, load_policy, precompute_ptz_features, save_policy, \
        train_policy

    b = budget_override or Fig4Budget.for_preset(preset)
    results_path = Path(results_path or assets_dir() / "results" / "fig4.json")
    policies_dir = Path(policies_dir or assets_dir() / "weights" / "policies")
    work_dir = Path(work_dir or cache_dir() / "fig4")
    if load_data is None:
        from ptzlab.world.explore import load_exploration as load_data
    specs = select_specs(only)
    existing = load_fig4(results_path)
    done = {r["name"] for r in existing["policies"]}
    todo = [s for s in specs if force or s.name not in done]
    episodes = navigation.make_episodes(per_room=b.episodes_per_room, seed=seed)
    if results_path.is_file() and (force or "references" not in existing):
        store_fig4_references(results_path, evaluate_references(episodes, seed))
    if not todo:
        log(f"fig4: all {len(specs)} selected policies already in {results_path}")
        out = load_fig4(results_path)
        if plots:  # the figures follow the results even when nothing was retrained (a new palette, say)
            plot_fig4(out, results_path.parent)
        return out
    device = default_device()
    protocol = {"rooms": list(navigation.TEST_ROOMS), "episodes_per_room": b.episodes_per_room,
                "max_steps": navigation.MAX_STEPS, "success_radius_m": navigation.SUCCESS_RADIUS,
                "success_angle_deg": 30.0, "start_forward_steps": navigation.FORWARD_STEPS,
                "spl_shortest_path_m": navigation.FORWARD_STEPS * navigation.STEP_LENGTH, "seed": seed,
                "budget": asdict(b), "preset": preset,
                "action_selection": ACTION_SELECTION}
    data_cache, enc_cache, feat_cache = {}, {}, {}
    for i, spec in enumerate(todo):
        log(f"fig4 [{i + 1}/{len(todo)}] {spec.name}")
        if spec.data not in data_cache:
            data_cache.clear()  # keep one data set in memory at a time
            data_cache[spec.data] = load_data(spec.data)
        data = data_cache[spec.data]
        weights = policies_dir / f"{spec.name}.pt"
        cfg = _train_config(spec, b, data, seed)
        t0 = time.perf_counter()
        if spec.encoder is not None:
            enc_file = encoder_path(spec.encoder, encoders_dir)
            if not enc_file.is_file():
                log(f"  skipped: encoder {enc_file} is missing (build it with python -m ptzlab table1)")
                continue
            if spec.encoder not in enc_cache:
                enc_cache[spec.encoder] = load_encoder(enc_file, device=device)
            encoder = enc_cache[spec.encoder]
            policy = PTZPolicy(encoder, encoder_name=spec.encoder, encoder_path=_relative(enc_file),
                               stateless=spec.max_len == 1)
            enc_cfg = getattr(encoder, "config", {}) or {}
            encoder_info = {k: enc_cfg.get(k) for k in ("width", "crop_size", "steps", "train_seconds", "seed")}
        else:
            encoder_info = None
            policy = EndToEndPolicy(width=b.e2e_width, crop_size=data["train"]["frames"].shape[2],
                                    stateless=spec.max_len == 1)
        torch.manual_seed(seed)
        if weights.is_file() and not force:
            policy = load_policy(weights, encoder=enc_cache.get(spec.encoder), device=device)
            train_info = dict(policy.meta.get("train", {}))
            log(f"  loaded trained weights {weights}")
        else:
            if spec.encoder is not None:
                torch.manual_seed(seed)
                policy = PTZPolicy(encoder, encoder_name=spec.encoder, encoder_path=_relative(enc_file),
                                   stateless=spec.max_len == 1)
                key = (spec.encoder, spec.data)
                need = max(s.max_len for s in todo if (s.encoder, s.data) == key)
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
                feats = None
            state_file = work_dir / f"{spec.name}.state.pt"
            if force and state_file.is_file():
                state_file.unlink()  # --force: start this policy's training afresh
            info = train_policy(policy, data, cfg, checkpoint=state_file, device=device, progress=progress,
                                ptz_features=feats)
            train_info = {"seconds": info["train_seconds"], "epochs": info["epochs_done"],
                          "best_epoch": info["best_epoch"], "best_val_loss": info["best_val_loss"],
                          "val_acc": info["history"][info["best_epoch"] - 1]["val_acc"]
                          if info["best_epoch"] > 0 else None,
                          "config": asdict(cfg)}
            save_policy(policy, weights, train=train_info, name=spec.name, data=spec.data,
                        max_len=spec.max_len)
            # evaluate exactly what is shipped (compact float16 weights), so results reproduce from the file
            policy = load_policy(weights, encoder=enc_cache.get(spec.encoder), device=device)
            log(f"  trained in {info['train_seconds']:.0f} s, best val loss {info['best_val_loss']:.3f} "
                f"(epoch {info['best_epoch']})")
        te = time.perf_counter()
        policy.sampling, policy.sampling_seed = True, seed  # see ACTION_SELECTION
        result = navigation.evaluate(policy, episodes, image_size=policy.crop_size, progress=progress)
        summ = result.summary()
        record = {"name": spec.name, "encoder": spec.encoder, "data": spec.data, "max_len": spec.max_len,
                  "panel": spec.panel, "success": summ["success"], "ci95": summ["ci95"], "spl": summ["spl"],
                  "mean_steps": summ["mean_steps"], "episodes": summ["episodes"], "per_room": summ["per_room"],
                  "paper_success": PAPER_FIG4.get(spec.name), "train_seconds": train_info.get("seconds"),
                  "encoder_checkpoint": encoder_info,
                  "eval_seconds": time.perf_counter() - te, "train": train_info,
                  "weights": _relative(weights) if weights.is_file() else None,
                  "machine": machine_description(), "seed": seed, "preset": preset}
        merge_fig4(results_path, record, protocol)
        if "references" not in load_fig4(results_path):
            store_fig4_references(results_path, evaluate_references(episodes, seed))
        log(f"  success {summ['success']:.3f} [{summ['ci95'][0]:.2f}, {summ['ci95'][1]:.2f}] "
            f"SPL {summ['spl']:.3f} steps {summ['mean_steps']:.1f} ({time.perf_counter() - t0:.0f} s)")
    out = load_fig4(results_path)
    if plots:
        plot_fig4(out, results_path.parent)
    return out


def check_findings(results: dict) -> list[dict]:
    """The paper's Figure-4 claims, checked on our numbers.

    Returns a list of ``{'claim', 'holds' (bool or None when a policy is missing), 'detail'}``: PTZ 2k
    L=1 reaches 0.86; it beats every end-to-end 2k and 30k policy; where the best 60k policy lands; the
    paper's encoder ordering in (b) (all noises >= fractal >= shapes >= Perlin; all noises > rooms without
    non-overlap).
    """
    s = {r["name"]: r["success"] for r in results.get("policies", [])}
    out = []

    def add(claim, names, test, detail):
        missing = [n for n in names if n not in s]
        out.append({"claim": claim, "holds": None if missing else bool(test()),
                    "detail": f"missing {missing}" if missing else detail()})

    ptz = "2k_ptz_lstm_1"
    add("PTZ 2k L=1 success >= 0.86 (paper)", [ptz], lambda: s[ptz] >= 0.86, lambda: f"{s[ptz]:.2f}")
    e2e = [f"{d}_lstm_{L}" for d in ("2k", "30k") for L in MAX_LENS]
    best = lambda names: max((n for n in names if n in s), key=s.get)
    add("PTZ 2k L=1 beats every end-to-end 2k/30k policy", [ptz] + e2e, lambda: all(s[ptz] > s[n] for n in e2e),
        lambda: f"{s[ptz]:.2f} vs best {best(e2e)} {s[best(e2e)]:.2f}")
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


def results_table(results: dict) -> str:
    """Markdown table: name, success [95% CI], SPL, mean steps, paper success; the references last."""
    lines = ["| policy | success [95% CI] | SPL | steps | paper |", "|---|---|---|---|---|"]
    for r in results.get("policies", []) + [{**r, "name": f"reference: {r['name']}"}
                                             for r in results.get("references", [])]:
        paper = r.get("paper_success", PAPER_FIG4.get(r["name"]))
        lines.append(f"| {r['name']} | {r['success']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | "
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
    args = ap.parse_args(argv)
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
