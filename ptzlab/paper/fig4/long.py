"""Figure 4's end-to-end rows trained until their validation *success* stops rising (``*_long``).

The paper-recipe end-to-end rows stop on their validation loss (:class:`ptzlab.paper.fig4.driver.Fig4Budget`: 6
evaluations at a quarter epoch without a 1 % gain) or at 20 minutes, and for behaviour cloning the loss and
the success part ways. The rows here give the strongest end-to-end families a fair chance, beside
the paper-recipe rows (which stay as they are):

* :func:`long_specs`: ``{30k,60k}_lstm_{5,15}_long`` and ``60k_lstm_1_long`` (panel ``'a'``) and the same
  families with search pairs, ``*_search_long`` (panel ``'c'``, with the share their ``*_search`` row chose
  on validation, :func:`long_search_settings`), all trained **from scratch**;
* the stop rule (:func:`long_config`, :class:`LongBudget`): validation every ``val_every`` epoch of the
  end-to-end budget's (frame, goal) pairs, where the loss on the validation split and the success on the
  validation episodes (``ptzlab.paper.fig4.provenance.validation_rooms``, the episodes that choose the action
  selection: :func:`validation_success`, the better of argmax and seeded sampling) are measured; training
  stops once ``patience`` validations in a row bring no rise of the *smoothed* success (the mean of the
  last ``window`` validations' successes) above its best so far, or at the cap of ``epochs``; the weights
  at the highest smoothed success are kept. Budgeted in epochs, not wall time;
* the learning rate, chosen once (:func:`ensure_lr_choice`) on ``30k_lstm_5_long``'s validation success:
  each of :data:`LR_GRID` trained from scratch by the same rule for ``lr_choice_epochs`` (paused there), the
  highest best smoothed validation success wins (ties: the fewer steps to reach it); the curves go to
  ``e2e_lr_choice.json`` beside ``fig4.json``. The winner's training state goes on as ``30k_lstm_5_long``
  (the same config from the same seed: what a fresh start would train step for step);
* the training states live in ``<policies>/training/NAME.state.pt`` (tracked, small), so a long run is
  resumable across machines: rerunning ``python -m ptzlab fig4 --only NAME --threads 1`` goes on from the
  last validation.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from ptzlab.base.inputs import InputError
from ptzlab.base.output_files import claim_outputs, output_lock, write_json_atomic
from ptzlab.base.runtime import budget
from ptzlab.paper.results import PolicySpec

LONG_SUFFIX = "_long"
#: (data set, L) of the families retrained from scratch, in training order
LONG_FAMILIES = (("30k", 5), ("60k", 5), ("30k", 15), ("60k", 15), ("60k", 1))
LR_ROW = "30k_lstm_5_long"  # the row the learning rate is chosen on
LR_GRID = (3e-4, 1e-3, 3e-3)  # the paper-recipe end-to-end rows use 1e-3
LR_CHOICE_FILE = "e2e_lr_choice.json"


@dataclass(frozen=True)
class LongBudget:
    """The stop rule of the ``*_long`` rows, in epochs of the end-to-end budget (40,000 (frame, goal) pairs
    at the classroom preset): validate every ``val_every`` epoch, stop after ``patience`` validations
    without a rise of the validation success averaged over the last ``window`` validations, or at
    ``epochs``; each learning-rate candidate trains ``lr_choice_epochs``. (On 60 episodes one validation's
    success varies by about ±0.06; a rule on single validations stops at the first lucky high.)"""

    epochs: int = 25
    val_every: float = 0.5
    patience: int = 8
    window: int = 3
    lr_choice_epochs: float = 6.0


def long_budget() -> LongBudget:
    """The classroom budget, or a tiny one under the test flag."""
    return budget(
        LongBudget(),
        LongBudget(epochs=2, val_every=0.5, patience=2, window=2, lr_choice_epochs=1.0),
    )


def is_long_spec(spec: PolicySpec) -> bool:
    return spec.name.endswith(LONG_SUFFIX)


def long_specs() -> list[PolicySpec]:
    """The ``*_long`` rows: panel (a) families, then the same with search pairs (panel (c))."""
    specs = [PolicySpec(f"{d}_lstm_{L}{LONG_SUFFIX}", None, d, L, "a") for d, L in LONG_FAMILIES]
    return specs + [
        PolicySpec(f"{d}_lstm_{L}_search{LONG_SUFFIX}", None, d, L, "c") for d, L in LONG_FAMILIES
    ]


def long_search_settings(spec: PolicySpec, policies_dir) -> dict | None:
    """A ``*_search_long`` row's search settings: those its ``*_search`` row chose on validation (read from
    that row's policy file); None for a panel (a) row. InputError when that file is missing or has none."""
    if spec.panel != "c":
        return None
    # lazy: ptzlab.navigation.policy loads torch; this module stays light for the plots and the report
    from ptzlab.navigation.policy import load_policy

    source = Path(policies_dir) / f"{spec.name.removesuffix(LONG_SUFFIX)}.pt"
    if not source.is_file():
        raise InputError(
            f"{spec.name} takes the search share {source.stem} chose; train it first: "
            f"python -m ptzlab fig4 --only {source.stem}"
        )
    chosen = (load_policy(source, device="cpu").meta.get("search") or {}).get("chosen")
    if not isinstance(chosen, dict):
        raise InputError(f"{source} records no search choice (meta['search']['chosen'])")
    return dict(chosen)


def long_config(cfg, lr: float, search: dict | None = None):
    """The ``*_long`` recipe from the paper-recipe row's config ``cfg`` (its batch and epoch size): learning
    rate ``lr``, the success stop rule of :func:`long_budget`, no loss rule, no wall-time cap."""
    b = long_budget()
    return dataclasses.replace(
        cfg,
        lr=float(lr),
        epochs=b.epochs,
        val_every=b.val_every,
        patience=None,
        max_seconds=None,
        success={"patience": b.patience, "window": b.window},
        search=search,
    )


def row_config(run, spec: PolicySpec, cfg):
    """The training config of ``spec`` in ``run``: ``cfg`` unchanged for every row but a ``*_long`` one."""
    if not is_long_spec(spec):
        return cfg
    return long_config(cfg, chosen_lr(run), long_search_settings(spec, run.policies_dir))


def state_file(run, name: str) -> Path | None:
    """Where a ``*_long`` row (or learning-rate candidate) keeps its training state; None for other rows.
    ``30k_lstm_5_long`` goes on in the chosen candidate's state."""
    if not name.endswith(LONG_SUFFIX) and f"{LONG_SUFFIX}.lr-" not in name:
        return None
    folder = run.policies_dir / "training"
    if name == LR_ROW:
        name = candidate_name(chosen_lr(run))
    return folder / f"{name}.state.pt"


def candidate_name(lr: float) -> str:
    return f"{LR_ROW}.lr-{lr:g}"


# ----------------------------------------------------------------------------- validation success
def validation_success(run):
    """A ``success_fn`` for :func:`ptzlab.navigation.training.train_policy`: the policy's success on the run's
    validation episodes by argmax and by seeded sampling; ``success`` is the one that action selection
    would choose (sampling only when strictly better, as ``ptzlab.paper.fig4.driver.choose_action_selection``)."""
    # lazy: the episodes load pymunk and the policy torch; this module stays light for the plots and the
    # report
    from ptzlab.navigation import episodes as navigation
    from ptzlab.navigation.policy import ACTION_SELECTIONS

    def measure(policy) -> dict:
        out = {}
        for mode in ACTION_SELECTIONS:
            policy.set_action_selection(mode, run.seed)
            out[mode] = navigation.evaluate(
                policy, run.val_episodes, image_size=policy.crop_size
            ).summary()["success"]
        chosen = "sample" if out["sample"] > out["argmax"] else "argmax"
        return {"success": out[chosen], "chosen": chosen, **out}

    return measure


def curve(history: list[dict]) -> list[dict]:
    """The learning curve of a training history: step, epoch, train and validation loss, validation success
    (each validation's and its smoothed mean, the stop rule's)."""
    keys = ("step", "epoch", "train_loss", "val_loss", "val_success", "val_success_mean")
    return [{k: h.get(k) for k in keys} for h in history]


def success_record(cfg, info: dict) -> dict:
    """What a policy's ``meta['train']`` adds with the success rule: the best validation success and the
    learning curve (:func:`curve`); nothing without it."""
    if cfg.success is None:
        return {}
    return {"best_val_success": info["best_val_success"], "curve": curve(info["history"])}


LR_PANEL = f"learning rate ({LR_ROW})"


def family(name: str) -> str:
    """The family of a row: ``'60k_lstm_5'`` for ``60k_lstm_5``, ``60k_lstm_5_search`` and their ``*_long``."""
    return name.removesuffix(LONG_SUFFIX).removesuffix("_search")


def learning_curves(results: dict, choice: dict) -> dict[str, dict[str, list]]:
    """Panel -> label -> curve, for ``ptzlab.paper.plots.plot_learning_curves``: the learning-rate candidates
    of ``choice`` (a choice file's content) in the panel :data:`LR_PANEL`, then a panel per family with
    ``*_long`` rows in ``results`` (its ``*_long`` and ``*_search_long`` rows, their ``train.curve``)."""
    out: dict[str, dict[str, list]] = {}
    for c in choice.get("candidates", []):
        out.setdefault(LR_PANEL, {})[f"lr {c['lr']:g}"] = c.get("curve") or []
    for r in results.get("policies", []):
        if r["name"].endswith(LONG_SUFFIX):
            label = f"{r['name']} (lr {r['train']['config']['lr']:g})"
            out.setdefault(family(r["name"]), {})[label] = (r.get("train") or {}).get("curve") or []
    return out


def reference_successes(results: dict) -> dict[str, dict[str, float]]:
    """Panel -> label -> validation success (of the chosen action selection) of the loss-stopped rows the
    curves of :func:`learning_curves` are compared with: ``30k_lstm_5`` in :data:`LR_PANEL`, and in each
    family's panel the paper-recipe row of each ``*_long`` row in ``results`` (``60k_lstm_5`` for
    ``60k_lstm_5_long``, ``60k_lstm_5_search`` for ``60k_lstm_5_search_long``)."""
    by_name = {r["name"]: r for r in results.get("policies", [])}
    wanted = [(LR_PANEL, LR_ROW.removesuffix(LONG_SUFFIX))] + [
        (family(n), n.removesuffix(LONG_SUFFIX)) for n in by_name if n.endswith(LONG_SUFFIX)
    ]
    out: dict[str, dict[str, float]] = {}
    for panel, name in wanted:
        sel = (by_name.get(name) or {}).get("action_selection") or {}
        value = ((sel.get("validation") or {}).get(sel.get("chosen")) or {}).get("success")
        if value is not None:
            out.setdefault(panel, {})[f"{name}, stopped on the loss"] = value
    return out


def train_kwargs(run, row) -> dict:
    """The extra arguments of ``train_policy`` for a row: with the success rule, the success function and the
    run's log (a line per validation: a long run is followed in its log). A ``*_long`` row's training state is
    claimed for the command (``ptzlab.base.output_files.claim_outputs``): a second process training the same row
    refuses at once (OutputBusy) instead of writing the same state."""
    if row.config.success is None:
        return {}
    state = state_file(run, row.spec.name)
    if state is not None:
        state.parent.mkdir(parents=True, exist_ok=True)
        claim_outputs([(state, f"the training state of {row.spec.name}")])
    return {"success_fn": validation_success(run), "log": run.log}


# ----------------------------------------------------------------------------- the learning rate
def lr_choice_path(run) -> Path:
    return run.results_path.parent / LR_CHOICE_FILE


def read_lr_choice(path) -> dict:
    """The learning-rate choice file (``{}`` when missing); InputError naming it when malformed."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path} is not a JSON file: {err}") from err
    if not isinstance(data, dict) or not isinstance(data.get("candidates", []), list):
        raise InputError(f"{path} is not a learning-rate choice (a dict with a 'candidates' list)")
    chosen = data.get("chosen")
    if chosen is not None and chosen not in LR_GRID:
        raise InputError(f"{path} chose lr {chosen!r}, not one of {list(LR_GRID)}")
    return data


def chosen_lr(run) -> float:
    """The learning rate of the ``*_long`` rows (InputError until :func:`ensure_lr_choice` has run)."""
    chosen = read_lr_choice(lr_choice_path(run)).get("chosen")
    if chosen is None:
        raise InputError(
            f"no end-to-end learning rate chosen yet in {lr_choice_path(run)}; run "
            f"python -m ptzlab fig4 --only {LR_ROW}"
        )
    return float(chosen)


def ensure_lr_choice(run) -> None:
    """Choose the ``*_long`` rows' learning rate when a selected row needs it and the choice is missing or
    stale (a candidate's recorded provenance is not today's): train each candidate of :data:`LR_GRID`
    (resumably) for ``lr_choice_epochs``, record its curve, keep the best smoothed validation success."""
    if not any(is_long_spec(s) for s in run.specs):
        return
    path = lr_choice_path(run)
    with output_lock(
        path, "the learning-rate choice"
    ):  # one process makes the choice; another refuses
        _choose_lr(run, path)


def scratch_row(run, spec: PolicySpec, cfg, weights, why: str):
    """A ``ptzlab.paper.fig4.driver.PolicyRow`` for an end-to-end policy trained from scratch on ``spec``'s
    data by ``cfg`` into ``weights`` (a learning-rate candidate, or an experiment's variant of a row)."""
    # lazy: the driver imports this module at its top (a cycle otherwise); the provenance loads the
    # world (pymunk)
    from ptzlab.paper.fig4.driver import PolicyRow
    from ptzlab.paper.fig4.provenance import policy_provenance

    data = run.data(spec.data)
    return PolicyRow(
        spec=spec,
        data=data,
        config=cfg,
        weights=Path(weights),
        encoder_file=None,
        provenance=policy_provenance(spec, cfg, run.budgets, data, None, run.seed),
        stale=why,
    )


def _choose_lr(run, path: Path) -> None:
    # lazy: the driver imports this module at its top (a cycle otherwise)
    from ptzlab.paper.fig4.driver import train_config, train_row

    b = long_budget()
    old = {
        c.get("lr"): c for c in read_lr_choice(path).get("candidates", []) if isinstance(c, dict)
    }
    paper_spec = PolicySpec(LR_ROW.removesuffix(LONG_SUFFIX), None, "30k", 5, "a")
    base = train_config(paper_spec, run.budgets, run.seed)
    candidates = []
    for lr in LR_GRID:
        spec, cfg = dataclasses.replace(paper_spec, name=candidate_name(lr)), long_config(base, lr)
        row = scratch_row(run, spec, cfg, run.work_dir / f"{spec.name}.pt", "learning-rate choice")
        if (old.get(lr) or {}).get("provenance") == row.provenance:
            candidates.append(old[lr])
            continue
        run.log(
            f"fig4: learning-rate candidate {lr:g} for the *_long rows ({b.lr_choice_epochs:g} epochs)"
        )
        info = train_row(run, row, until_epoch=b.lr_choice_epochs)
        candidates.append(
            json.loads(json.dumps(candidate_record(lr, row.provenance, info, b.lr_choice_epochs)))
        )
        _write_choice(path, run, candidates, None)
    best = max(candidates, key=lambda c: (c["best_val_success"], -c["best_step"]))
    _write_choice(path, run, candidates, best["lr"])
    run.log(
        f"fig4: end-to-end learning rate {best['lr']:g} (smoothed validation success "
        f"{best['best_val_success']:.3f})"
    )


def candidate_record(lr: float, provenance: dict, info: dict, until_epoch: float) -> dict:
    """A learning-rate candidate's entry of the choice file from its training summary (``meta['train']``):
    its curve up to the first validation at or past ``until_epoch`` (a winner's state that trained on as
    its ``*_long`` row is cut back to the choice's budget) and the best smoothed validation success in it
    (the first validation to reach it)."""
    curve = list(info["curve"])
    end = next((i + 1 for i, p in enumerate(curve) if p["epoch"] >= until_epoch), len(curve))
    curve = curve[:end]
    best = max(curve, key=lambda p: (p["val_success_mean"], -p["step"]))
    stopped = info["stopped"] if end == len(info["curve"]) else "paused"
    return {
        "lr": lr,
        "provenance": provenance,
        "steps": curve[-1]["step"],
        "epochs": curve[-1]["epoch"],
        "seconds": info["seconds"],
        "stopped": stopped,
        "best_step": best["step"],
        "best_val_loss": best["val_loss"],
        "best_val_success": best["val_success_mean"],
        "curve": curve,
    }


def _write_choice(path: Path, run, candidates: list, chosen) -> None:
    # lazy: the provenance loads the world (pymunk); this module stays light for the plots and the report
    from ptzlab.paper.fig4.provenance import validation_rooms

    write_json_atomic(
        path,
        {
            "row": LR_ROW,
            "grid": list(LR_GRID),
            "budget": dataclasses.asdict(long_budget()),
            "rule": "highest best smoothed validation success (the mean of the last `window` validations) within "
            "lr_choice_epochs (ties: fewer steps to reach it); validation success = the better of argmax "
            "and seeded sampling on the validation episodes",
            "chosen_on": {"rooms": validation_rooms(), "episodes": len(run.val_episodes)},
            "command": f"python -m ptzlab fig4 --only {LR_ROW} --threads 1",
            "chosen": chosen,
            "candidates": candidates,
        },
    )


# ----------------------------------------------------------------------------- reports
def _cell(r: dict | None) -> str:
    if r is None:
        return "-"
    lo, hi = r["ci95"]
    val = (r.get("action_selection") or {}).get("validation", {})
    chosen = (r.get("action_selection") or {}).get("chosen")
    v = (val.get(chosen) or {}).get("success")
    epochs = r.get("train_epochs")
    return (
        f"{r['success']:.2f} [{lo:.2f}, {hi:.2f}] | {'-' if v is None else f'{v:.2f}'} | "
        f"{'-' if epochs is None else f'{float(epochs):.1f}'} ep, {r.get('stopped') or '-'}"
    )


def long_table(results: dict) -> str:
    """Markdown table: each ``*_long`` row present in ``results`` beside the paper-recipe row of its family (test
    success [95 % CI], validation success of the chosen action selection, epochs and why it stopped)."""
    by_name = {r["name"]: r for r in results.get("policies", [])}
    lines = [
        "| family | loss-stopped row: success [95% CI] | validation | training | long row: success [95% CI] | "
        "validation | training |",
        "|---|---|---|---|---|---|---|",
    ]
    for spec in long_specs():
        if spec.name in by_name:
            base = spec.name.removesuffix(LONG_SUFFIX)
            lines.append(f"| {base} | {_cell(by_name.get(base))} | {_cell(by_name[spec.name])} |")
    return "\n".join(lines)


def long_text(results: dict) -> str:
    """The ``*_long`` rows beside the loss-stopped ones (:func:`long_table`), or a line saying none is trained yet."""
    if not any(r["name"].endswith(LONG_SUFFIX) for r in results.get("policies", [])):
        return (
            "\nEnd-to-end rows trained until validation success stops rising: none yet "
            f"(python -m ptzlab fig4 --only {LR_ROW} --threads 1)"
        )
    return (
        "\nEnd-to-end rows trained until validation success stops rising, beside the loss-stopped rows\n\n"
        + long_table(results)
    )


def lr_choice_table(choice: dict) -> str:
    """Markdown table of a learning-rate choice file: each candidate's best smoothed validation success (its
    step and epoch), validation loss there, epochs trained, why it stopped; the chosen rate marked."""
    lines = [
        "| lr | best smoothed validation success | at step (epoch) | validation loss there | trained | stopped |",
        "|---|---|---|---|---|---|",
    ]
    for c in choice.get("candidates", []):
        at = next((p for p in c["curve"] if p["step"] == c["best_step"]), {})
        mark = " (chosen)" if c["lr"] == choice.get("chosen") else ""
        lines.append(
            f"| {c['lr']:g}{mark} | {c['best_val_success']:.3f} | {c['best_step']} ({at.get('epoch', 0):.1f}) | "
            f"{c['best_val_loss']:.3f} | {c['epochs']:.1f} ep, {c['seconds'] / 60:.0f} min | {c['stopped']} |"
        )
    return "\n".join(lines)


def curve_table(results: dict, every: float = 1.0) -> str:
    """Markdown table of the learning curves of the ``*_long`` rows in ``results`` (their ``train.curve``):
    for each row, the validations at every ``every`` epochs (and the last), with the training and validation
    loss, the validation success and its smoothed mean (the stop rule's). Empty string without such rows."""
    rows = [r for r in results.get("policies", []) if r["name"].endswith(LONG_SUFFIX)]
    if not rows:
        return ""
    lines = [
        "| row | epoch | step | training loss | validation loss | validation success | smoothed |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        points = (r.get("train") or {}).get("curve") or []
        marks = {round(p["epoch"] / every) for p in points}  # the whole epochs the curve passes
        shown = [
            min(points, key=lambda p, k=k: abs(p["epoch"] - k * every)) for k in sorted(marks) if k
        ]
        shown = [p for i, p in enumerate(shown) if p not in shown[:i]]  # each validation once
        if points and points[-1] not in shown:
            shown.append(points[-1])
        for p in shown:
            lines.append(
                f"| {r['name']} | {p['epoch']:.1f} | {p['step']} | {p['train_loss']:.3f} | "
                f"{p['val_loss']:.3f} | {p['val_success']:.3f} | {p['val_success_mean']:.3f} |"
            )
    return "\n".join(lines)
