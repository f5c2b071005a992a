"""Figure 4 (c), ptzlab's addition: policies trained with search pairs, and an explicit search rule.

Rows (panel ``'c'``, :func:`search_specs`):

* ``2k_ptz_lstm_{1,5,15}_search``: PTZ 2k (all-noise encoder) trained with search pairs
  (:mod:`ptzlab.navigation.search_pairs`); the label and share are chosen on the validation episodes
  (``ptzlab.paper.fig4.provenance.validation_rooms``) from :data:`PTZ_SEARCH_GRID` (L = 1: the share only, the
  labels coincide without a previous action);
* ``{2k,30k,60k}_lstm_{1,5,15}_search``: end-to-end with search pairs, the share chosen per row on the
  validation episodes from :data:`END_TO_END_SEARCH_GRID`, each candidate trained from the paper recipe's
  policy of the same row (:func:`warm_start`) to a new validation plateau;
* ``2k_ptz_lstm_1_search_noise_rooms``: as ``2k_ptz_lstm_1_search`` on the noise-rooms encoder;
* ``2k_ptz_lstm_1_search_rule``: the shipped ``2k_ptz_lstm_1`` head with one explicit rule on top — turn
  left when the encoder's (p, t) lies within N px of (0, 0), else the head's action
  (``PTZPolicy.set_search_rule``); N from :data:`RULE_PX_GRID`, chosen on the validation episodes.

Each candidate is trained (resumably, by ``ptzlab.paper.fig4.driver.train_row``) into the cache, its action selection
chosen on the validation episodes; the best validation success wins and is written to the row's policy
file with the whole grid's validation results (``meta['search']``, and the record's ``search``).
"""

from __future__ import annotations

import dataclasses
import json

from ptzlab.base.checkpoints import CheckpointError
from ptzlab.base.output_files import file_sha256
from ptzlab.paper.fig4.provenance import policy_provenance, validation_rooms
from ptzlab.paper.results import DATA_SETS, MAX_LENS, PolicySpec

RULE_ROW = "2k_ptz_lstm_1_search_rule"
RULE_HEAD = "2k_ptz_lstm_1"
RULE_PX_GRID = (5.0, 10.0, 15.0, 20.0)
SEARCH_POOL = 2048
PTZ_SEARCH_GRID = {
    1: [{"label": "turn_left", "share": s, "pool": SEARCH_POOL} for s in (0.15, 0.3, 0.5)],
    **{
        L: [
            {"label": lab, "share": s, "pool": SEARCH_POOL}
            for lab in ("turn_left", "continue_turn")
            for s in (0.15, 0.3)
        ]
        for L in (5, 15)
    },
}
# End to end, every row chooses its own share on the validation episodes, the label being turn left (the
# PTZ families' choice at every L; continue_turn never won there: docs/results.md, Figure 4 (c)). Each
# candidate starts from the paper recipe's trained policy of its row (``warm_start``): from scratch an
# end-to-end policy on one thread of 2 cores reaches about half its paper-recipe steps within
# Fig4Budget.max_seconds, so it would stop at the time cap, not at a plateau
END_TO_END_SEARCH_GRID = {
    L: [{"label": "turn_left", "share": s, "pool": SEARCH_POOL} for s in (0.15, 0.3)]
    for L in MAX_LENS
}


def search_specs() -> list[PolicySpec]:
    """Panel (c)'s rows in bar order: the rule, PTZ 2k with search, end-to-end with search, noise rooms."""
    specs = [PolicySpec(RULE_ROW, "all_noise", "2k", 1, "c")]
    specs += [PolicySpec(f"2k_ptz_lstm_{L}_search", "all_noise", "2k", L, "c") for L in MAX_LENS]
    specs += [
        PolicySpec(f"{d}_lstm_{L}_search", None, d, L, "c") for d in DATA_SETS for L in MAX_LENS
    ]
    specs.append(PolicySpec("2k_ptz_lstm_1_search_noise_rooms", "noise_rooms", "2k", 1, "c"))
    return specs


def search_grid(spec: PolicySpec) -> list[dict]:
    """The candidate search settings of a panel (c) row (none for the rule row)."""
    if spec.name == RULE_ROW:
        return []
    if spec.encoder is None:
        return END_TO_END_SEARCH_GRID[spec.max_len]
    return PTZ_SEARCH_GRID[spec.max_len]


def is_search_spec(spec: PolicySpec) -> bool:
    return spec.panel == "c"


def panel_c_records(results: dict) -> list[dict]:
    """fig4.json's panel (c) records in :func:`search_specs` order (unknown names last)."""
    order = {s.name: i for i, s in enumerate(search_specs())}
    rows = [r for r in results.get("policies", []) if r.get("panel") == "c"]
    return sorted(rows, key=lambda r: order.get(r["name"], len(order)))


def paper_recipe_row(name: str) -> str:
    """The paper-recipe row a panel (c) row extends: ``'2k_lstm_5'`` for ``'2k_lstm_5_search'``,
    ``'2k_ptz_lstm_1_noise_rooms'`` for ``'2k_ptz_lstm_1_search_noise_rooms'``, the head for the rule row."""
    return name.replace("_search_rule", "").replace("_search", "")


def warm_start(spec: PolicySpec, policies_dir):
    """The policy file an end-to-end panel (c) row's training starts from (its paper-recipe row's), else None."""
    if spec.encoder is not None or spec.name == RULE_ROW:
        return None
    return policies_dir / f"{paper_recipe_row(spec.name)}.pt"


def search_provenance(
    spec: PolicySpec, cfg, budgets, data: dict, encoder_file, seed: int, policies_dir
) -> dict:
    """A panel (c) row's provenance: :func:`ptzlab.paper.fig4.provenance.policy_provenance` plus its search grid,
    or for the rule row its head file's SHA-256 and the radius grid."""
    out = policy_provenance(spec, cfg, budgets, data, encoder_file, seed)
    if spec.name == RULE_ROW:
        head = policies_dir / f"{RULE_HEAD}.pt"
        extra = {
            "rule": {
                "head": RULE_HEAD,
                "head_sha256": file_sha256(head) if head.is_file() else None,
                "px_grid": list(RULE_PX_GRID),
                "action": "turn_left",
            }
        }
    else:
        extra = {"search_grid": search_grid(spec)}
        start = warm_start(spec, policies_dir)
        if start is not None:
            extra["init"] = {
                "from": start.stem,
                "sha256": file_sha256(start) if start.is_file() else None,
            }
    out["recipe"] = {**out["recipe"], **json.loads(json.dumps(extra))}
    return out


def _validation_success(selection: dict) -> float:
    return selection["validation"][selection["chosen"]]["success"]


def train_search_row(
    run, row, train_row, choose_action_selection, load_policy, save_policy
) -> dict:
    """Train every candidate of the row's grid (cached, resumable), choose each one's action selection on
    the validation episodes and write the best to ``row.weights``; the grid's record (``meta['search']``)."""
    grid, results, best = search_grid(row.spec), [], None
    for cand in grid:
        tag = f"{cand['label']}-{cand['share']:g}"
        cfg = dataclasses.replace(row.config, search=dict(cand))
        prov = {**row.provenance, "recipe": {**row.provenance["recipe"], "candidate": cand}}
        spec = dataclasses.replace(row.spec, name=f"{row.spec.name}.{tag}")
        cand_row = dataclasses.replace(
            row,
            spec=spec,
            config=cfg,
            provenance=prov,
            weights=run.work_dir / f"{spec.name}.pt",
            init=warm_start(row.spec, run.policies_dir),
        )
        if cand_row.init is not None and not cand_row.init.is_file():
            raise FileNotFoundError(
                f"{row.spec.name} starts from {cand_row.init}; run python -m ptzlab fig4 "
                f"--only {cand_row.init.stem}"
            )
        policy = _cached(run, cand_row, load_policy)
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


def _cached(run, row, load_policy):
    """A candidate's cached policy file when it records the candidate's provenance (else None)."""
    if run.force or not row.weights.is_file():
        return None
    try:
        policy = load_policy(row.weights, encoder=row.encoder, device=run.device)
    except CheckpointError:
        return None
    return policy if policy.meta.get("provenance") == row.provenance else None


def build_rule_row(run, row, choose_action_selection, load_policy, save_policy) -> dict:
    """The rule row: the shipped head with each radius of :data:`RULE_PX_GRID`, action selection and radius
    chosen on the validation episodes; written to ``row.weights``. Returns its ``meta['search']``."""
    head_file = run.policies_dir / f"{RULE_HEAD}.pt"
    if not head_file.is_file():
        raise FileNotFoundError(
            f"{RULE_ROW} needs the trained head {head_file}; run python -m ptzlab fig4 "
            f"--only {RULE_HEAD}"
        )
    results, best = [], None
    for px in RULE_PX_GRID:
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
    train = {"seconds": 0.0, "steps": 0, "stopped": f"not trained: the shipped {RULE_HEAD} head"}
    save_policy(
        policy,
        row.weights,
        **{
            **policy.meta,
            "name": row.spec.name,
            "provenance": row.provenance,
            "selection": selection,
            "search": record,
            "head": RULE_HEAD,
            "head_train": policy.meta.get("train"),
            "train": train,
        },
    )
    return record
