"""Figure 4 in words: the paper's claims checked on fig4.json, and its tables as markdown.

:func:`check_findings` / :func:`findings_text` test the paper's Figure-4 claims on our numbers;
:func:`search_table` / :func:`search_findings_text` do the same for panel (c) (policies with search pairs);
:func:`results_table` lists every policy and reference row; :func:`losses_table` shows the loss anatomy
(``ptzlab.paper.fig4.losses.loss_anatomy``: where PTZ 2k L=1's success is lost). All read the dict that
``ptzlab.paper.results.load_fig4`` returns and print nothing, except :func:`print_panel_c`, which prints panel (c)'s
report (``python -m ptzlab fig4 --plot-only``: :func:`ptzlab.paper.fig4.command.plot_only`).
"""

from __future__ import annotations

from ptzlab.paper.fig4 import long as fig4_long
from ptzlab.paper.fig4.search import panel_c_records, paper_recipe_row
from ptzlab.paper.numbers import PAPER_FIG4
from ptzlab.paper.results import DATA_SETS, MAX_LENS


def _claims(success: dict):
    """An empty list of claims and ``add(claim, names, test, detail)``, which appends ``{'claim', 'holds',
    'detail'}``: ``holds`` None (and the detail names them) when a policy of ``names`` has no ``success``."""
    out = []

    def add(claim, names, test, detail):
        missing = [n for n in names if n not in success]
        verdict = None if missing else test()
        out.append(
            {
                "claim": claim,
                "holds": None if verdict is None else bool(verdict),
                "detail": f"missing {missing}" if missing else detail(),
            }
        )

    return out, add


def check_findings(results: dict) -> list[dict]:
    """The paper's Figure-4 claims, checked on our numbers.

    Returns a list of ``{'claim', 'holds' (bool or None when a policy is missing), 'detail'}``: PTZ 2k
    L=1 reaches 0.86; it beats every end-to-end 2k and 30k policy; where the best 60k policy lands; the
    paper's encoder ordering in (b) (all noises >= fractal >= shapes >= Perlin; all noises > rooms without
    non-overlap).
    """
    s = {r["name"]: r["success"] for r in results.get("policies", [])}
    ci = {r["name"]: r["ci95"] for r in results.get("policies", []) if "ci95" in r}
    out, add = _claims(s)
    ptz = "2k_ptz_lstm_1"
    add(
        "PTZ 2k L=1 success >= 0.86 (paper)", [ptz], lambda: s[ptz] >= 0.86, lambda: f"{s[ptz]:.2f}"
    )
    e2e = [f"{d}_lstm_{L}" for d in ("2k", "30k") for L in MAX_LENS]
    best = lambda names: max((n for n in names if n in s), key=s.get)
    add(
        "PTZ 2k L=1 beats every end-to-end 2k/30k policy",
        [ptz] + e2e,
        lambda: all(s[ptz] > s[n] for n in e2e),
        lambda: f"{s[ptz]:.2f} vs best {best(e2e)} {s[best(e2e)]:.2f}",
    )
    add(
        f"PTZ 2k L=1 success >= {TARGET_SUCCESS:.2f} (this project's target)",
        [ptz],
        lambda: s[ptz] >= TARGET_SUCCESS,
        lambda: f"{s[ptz]:.2f}",
    )
    add(
        "PTZ 2k L=1's 95% interval lies above those of every end-to-end 2k/30k policy",
        [ptz] + e2e,
        lambda: (
            all(ci[ptz][0] > ci[n][1] for n in e2e) if all(n in ci for n in [ptz] + e2e) else None
        ),
        lambda: (
            (
                f"lower {ci[ptz][0]:.2f} vs highest upper {max(ci[n][1] for n in e2e):.2f} "
                f"({max(e2e, key=lambda n: ci[n][1])})"
            )
            if all(n in ci for n in [ptz] + e2e)
            else "no intervals"
        ),
    )
    lens = [f"2k_ptz_lstm_{L}" for L in MAX_LENS]
    add(
        "PTZ at 2k: L=1 >= L=5 >= L=15 (paper)",
        lens,
        lambda: all(s[a] >= s[b] for a, b in zip(lens, lens[1:])),
        lambda: ", ".join(f"L={L} {s[n]:.2f}" for L, n in zip(MAX_LENS, lens)),
    )
    for L in MAX_LENS:
        by_data = [f"{d}_lstm_{L}" for d in DATA_SETS]
        add(
            f"end-to-end L={L}: success rises with data, 2k < 30k < 60k (paper)",
            by_data,
            lambda by_data=by_data: all(s[a] < s[b] for a, b in zip(by_data, by_data[1:])),
            lambda by_data=by_data: ", ".join(f"{n.split('_')[0]} {s[n]:.2f}" for n in by_data),
        )
    e60 = [f"60k_lstm_{L}" for L in MAX_LENS]
    add(
        "PTZ 2k L=1 beats every end-to-end 60k policy (paper: 0.86 vs 0.79)",
        [ptz] + e60,
        lambda: all(s[ptz] > s[n] for n in e60),
        lambda: f"{s[ptz]:.2f} vs best {best(e60)} {s[best(e60)]:.2f}",
    )
    order = [
        "2k_ptz_lstm_1",
        "2k_ptz_lstm_1_fractal",
        "2k_ptz_lstm_1_shapes",
        "2k_ptz_lstm_1_perlin",
    ]
    add(
        "encoders: all noises >= fractal >= shapes >= Perlin (paper)",
        order,
        lambda: all(s[a] >= s[b] for a, b in zip(order, order[1:])),
        lambda: ", ".join(
            f"{n.replace('2k_ptz_lstm_1', 'all_noise').replace('all_noise_', '')} {s[n]:.2f}"
            for n in order
        ),
    )
    hab = "2k_ptz_lstm_1_rooms_no_nonoverlap"
    add(
        "all noises beats rooms without non-overlap pairs (paper: 0.86 vs 0.63)",
        [ptz, hab],
        lambda: s[ptz] > s[hab],
        lambda: f"{s[ptz]:.2f} vs {s[hab]:.2f}",
    )
    return out


def findings_text(results: dict) -> str:
    """``check_findings`` as markdown bullet lines."""
    return _bullets(check_findings(results))


def _bullets(findings: list[dict]) -> str:
    mark = {True: "holds", False: "DOES NOT HOLD", None: "not measured"}
    return "\n".join(f"- {f['claim']}: **{mark[f['holds']]}** ({f['detail']})" for f in findings)


def losses_table(results: dict) -> str:
    """fig4.json's ``losses`` (:func:`loss_anatomy`) as a markdown table: where PTZ 2k L=1's success is lost,
    and (e)'s split for panel (c)'s rows."""
    losses = results.get("losses")
    if not losses:
        return "(no loss anatomy recorded: run python -m ptzlab fig4)"
    rows = [
        f"| (a) geometry cap: {name} | {value:.2f} |"
        for name, value in losses["geometry_cap"].items()
    ]
    enc = losses.get("encoder")
    if enc:
        rows.append(
            f"| (b) shipped encoder on start-facing goal pairs: Overlap-IoU against the geometry | "
            f"{enc['overlap_iou']:.2f} |"
        )
        rows.append(
            f'| (b) ... says "no overlap" for a visible goal ({enc["visible"]} of {enc["pairs"]} pairs) | '
            f"{enc['says_no_overlap']:.2f} |"
        )
    head = losses.get("head_perfect_answers")
    if head:
        rows.append(
            f"| (c) the learnt PTZ 2k L=1 head fed perfect answers: success | {head['success']:.2f} "
            f"[{head['ci95'][0]:.2f}, {head['ci95'][1]:.2f}] |"
        )
    trained = losses.get("head_trained_on_perfect_answers")
    if trained:
        rows.append(
            f"| (d) a head trained by the same recipe on the same 2k transitions with perfect answers: "
            f"success | {trained['success']:.2f} [{trained['ci95'][0]:.2f}, {trained['ci95'][1]:.2f}] |"
        )
    if losses.get("policy_success") is not None:
        rows.append(
            f"| PTZ 2k L=1 as trained (its own encoder): success | {losses['policy_success']:.2f} |"
        )
    split = losses.get("goal_in_view_at_start") or {}
    names = (
        ("policy", "PTZ 2k L=1"),
        ("head_perfect_answers", "(c)"),
        ("head_trained_on_perfect_answers", "(d)"),
    )
    for key, label in names:
        if key in split:
            parts = [
                f"{split[key][k]['success']:.2f}" if split[key][k]["success"] is not None else "-"
                for k in ("in_view", "out_of_view")
            ]
            rows.append(
                f"| (e) {label}, goal in view at the start ({split['episodes']} of {split['of']}) / "
                f"not: success | {parts[0]} / {parts[1]} |"
            )
    rows += [
        f"| (e) {r['name']} (panel c), goal in view at the start / not: success | {_split_cell(r)} |"
        for r in panel_c_records(results)
        if r.get("start_view")
    ]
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
    SPL, mean steps, paper success; the references last. Panels (a) and (b) only: panel (c) is
    :func:`search_table`."""
    lines = [
        "| policy | success [95% CI] | training | action | SPL | steps | paper |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = [r for r in results.get("policies", []) if r.get("panel") != "c"]
    for r in rows + [
        {**r, "name": f"reference: {r['name']}"} for r in results.get("references", [])
    ]:
        paper = r.get("paper_success", PAPER_FIG4.get(r["name"]))
        sel = r.get("action_selection")
        lines.append(
            f"| {r['name']} | {r['success']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | "
            f"{_training_cell(r)} | {sel.get('chosen', '-') if isinstance(sel, dict) else '-'} | "
            f"{r['spl']:.2f} | {r.get('mean_steps', float('nan')):.1f} | "
            f"{'' if paper is None else f'{paper:.2f}'} |"
        )
    return "\n".join(lines)


PTZ_SEARCH = "2k_ptz_lstm_1_search"
RULE_FLOOR = 0.63  # the explicit search rule's test success: the floor a head trained with search pairs should reach
NOISE_ROOMS_SEARCH = (
    "2k_ptz_lstm_1_search_noise_rooms"  # ptzlab's recipe: search pairs on the noise-rooms encoder
)
TARGET_SUCCESS = 0.80  # this project's target for PTZ 2k L=1


def _split_cell(r: dict) -> str:
    split = r.get("start_view") or {}
    parts = [
        f"{split[k]['success']:.2f}" if (split.get(k) or {}).get("success") is not None else "-"
        for k in ("in_view", "out_of_view")
    ]
    return " / ".join(parts)


def _search_choice(r: dict) -> str:
    search = r.get("search") or {}
    if "rule_px" in search:
        return f"rule {search['rule_px']:g} px"
    chosen = (
        search.get("chosen") or ((r.get("train") or {}).get("config") or {}).get("search") or {}
    )  # *_long: given
    start = f", from {search['init']}" if search.get("init") else ""
    return f"{chosen.get('label', '-')}, {chosen.get('share', '-')}{start}" if chosen else "-"


def search_table(results: dict) -> str:
    """Markdown table of panel (c): success [95% CI], goal in view at the start / not, the search choice made
    on validation (label and share, or the rule's radius; the policy training started from, if any), its
    validation success, training time, and the same family's row without search pairs (its paper-recipe row;
    a ``*_search_long`` row's ``*_long`` row)."""
    by_name = {r["name"]: r for r in results.get("policies", [])}
    lines = [
        "| policy | success [95% CI] | in view / out of view at the start | search (chosen on validation) | "
        "validation | training | without search pairs (paper recipe; *_long: the *_long row) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in panel_c_records(results):
        sel = r.get("action_selection") or {}
        val = (sel.get("validation") or {}).get(sel.get("chosen"), {}).get("success")
        base = by_name.get(paper_recipe_row(r["name"]))
        base_cell = "-" if base is None else f"{base['success']:.2f}"
        lines.append(
            f"| {r['name']} | {r['success']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | "
            f"{_split_cell(r)} | {_search_choice(r)} | {'-' if val is None else f'{val:.2f}'} | "
            f"{_training_cell(r)} | {base_cell} |"
        )
    return "\n".join(lines)


def check_search_findings(results: dict) -> list[dict]:
    """Panel (c)'s claims on our numbers: PTZ 2k L=1 with search pairs reaches the explicit rule's floor
    (0.63) and its test success; its out-of-view success rises over the paper recipe's; and PTZ 2k L=1 with
    search beats end-to-end with search at 2k, 30k and 60k (the best of each data set's L present, fine-tuned
    ``*_search`` or from scratch ``*_search_long``).
    ``{'claim', 'holds' (None when a row is missing), 'detail'}``."""
    rows = {r["name"]: r for r in results.get("policies", [])}
    s = {n: r["success"] for n, r in rows.items()}
    out, add = _claims(s)
    ptz, rule = PTZ_SEARCH, "2k_ptz_lstm_1_search_rule"
    add(
        f"PTZ 2k L=1 with search pairs >= {RULE_FLOOR} (the explicit rule's floor)",
        [ptz],
        lambda: s[ptz] >= RULE_FLOOR,
        lambda: f"{s[ptz]:.2f}",
    )
    add(
        "PTZ 2k L=1 with search pairs >= the explicit rule on the same episodes",
        [ptz, rule],
        lambda: s[ptz] >= s[rule],
        lambda: f"{s[ptz]:.2f} vs {s[rule]:.2f}",
    )
    out_view = lambda n: ((rows[n].get("start_view") or {}).get("out_of_view") or {}).get("success")
    paper_out = (
        (((results.get("losses") or {}).get("goal_in_view_at_start") or {}).get("policy") or {})
        .get("out_of_view", {})
        .get("success")
    )
    add(
        "search pairs raise PTZ 2k L=1's success with the goal out of view at the start",
        [ptz],
        lambda: None if out_view(ptz) is None or paper_out is None else out_view(ptz) > paper_out,
        lambda: (
            f"{out_view(ptz) if out_view(ptz) is not None else float('nan'):.2f} vs the paper recipe's "
            f"{paper_out if paper_out is not None else float('nan'):.2f}"
        ),
    )
    for d in DATA_SETS:
        e2e = [
            name
            for L in MAX_LENS
            for name in (f"{d}_lstm_{L}_search", f"{d}_lstm_{L}_search_long")
            if name in s
        ] or [f"{d}_lstm_5_search"]
        best = max(e2e, key=lambda n: s.get(n, -1))
        add(
            f"PTZ 2k L=1 with search beats end-to-end {d} with search",
            [ptz, best],
            lambda best=best: s[ptz] > s[best],
            lambda best=best: (
                f"{s[ptz]:.2f} vs {best} {s[best]:.2f}, stopped: {rows[best].get('stopped')}"
            ),
        )
    _noise_rooms_headline(rows, add)
    return out


def _noise_rooms_headline(rows: dict, add) -> None:
    """The paper's headline asked of ptzlab's recipe (search pairs on the noise-rooms encoder): success >=
    0.80, its 95 % interval above every end-to-end 2k/30k policy's (with and without search pairs), its
    success above every end-to-end 60k policy's."""
    head = NOISE_ROOMS_SEARCH
    s = {n: r["success"] for n, r in rows.items()}
    e2e = sorted(
        n for n, r in rows.items() if r.get("encoder") is None and r.get("data") in DATA_SETS
    )
    small = [n for n in e2e if rows[n]["data"] in ("2k", "30k")]
    large = [n for n in e2e if rows[n]["data"] == "60k"]
    add(
        f"PTZ 2k L=1 with search pairs on the noise-rooms encoder >= {TARGET_SUCCESS:.2f}",
        [head],
        lambda: s[head] >= TARGET_SUCCESS,
        lambda: f"{s[head]:.2f}",
    )
    top = lambda names: max(names, key=lambda n: rows[n]["ci95"][1])
    add(
        "its 95% interval lies above those of every end-to-end 2k/30k policy, with and without search pairs",
        [head, *small],
        lambda: rows[head]["ci95"][0] > rows[top(small)]["ci95"][1],
        lambda: (
            f"lower {rows[head]['ci95'][0]:.2f} vs highest upper {rows[top(small)]['ci95'][1]:.2f} "
            f"({top(small)})"
        ),
    )
    best = lambda names: max(names, key=lambda n: s[n])
    add(
        "its success is above every end-to-end 60k policy's, with and without search pairs",
        [head, *large],
        lambda: s[head] > s[best(large)],
        lambda: f"{s[head]:.2f} vs {best(large)} {s[best(large)]:.2f}",
    )


def search_findings_text(results: dict) -> str:
    """``check_search_findings`` as markdown bullet lines."""
    return _bullets(check_search_findings(results))


def print_panel_c(results: dict) -> None:
    """Print panel (c)'s table and findings (after panels (a) and (b), which stay as they were)."""
    print("\nFigure 4 (c), ours: policies that learn to search\n")
    print(search_table(results), search_findings_text(results), sep="\n")
    print(fig4_long.long_text(results))
