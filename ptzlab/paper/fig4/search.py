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

Each candidate is trained (resumably, by ``ptzlab.paper.fig4.driver.train_search_row``) into the cache, its action selection
chosen on the validation episodes; the best validation success wins and is written to the row's policy
file with the whole grid's validation results (``meta['search']``, and the record's ``search``).
"""

from __future__ import annotations

import json

from ptzlab.base.output_files import file_sha256
from ptzlab.paper.fig4.long import LONG_SUFFIX
from ptzlab.paper.fig4.provenance import policy_provenance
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
    """fig4.json's panel (c) records in :func:`search_specs` order, each ``*_search_long`` row right after
    its ``*_search`` row (``ptzlab.paper.fig4.long``), unknown names last."""
    order = {s.name: i for i, s in enumerate(search_specs())}

    def place(name: str) -> tuple[int, int]:
        if name in order:
            return order[name], 0
        return order.get(name.removesuffix(LONG_SUFFIX), len(order)), 1

    rows = [r for r in results.get("policies", []) if r.get("panel") == "c"]
    return sorted(rows, key=lambda r: place(r["name"]))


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
