"""The whole paper in one resumable command: ``python -m ptzlab reproduce [--preset classroom]``.

Stages, in order (each one skips the work that is already done, so an interrupted run just starts again):

1. ``noise``   — the noise training sets of every Table-1 row (``ptzlab.data.sets.load``, cached);
2. ``table1``  — the Table-1 encoders, trained or reused, evaluated on photos and rooms
   (``ptzlab.paper.table1.run_table1``; rows already in ``assets/results/table1.json`` with their weights are skipped);
3. ``explore`` — the exploration data sets D_2k, D_30k, D_60k (``ptzlab.world.explore``);
4. ``fig4``    — the Figure-4 navigation policies (``ptzlab.paper.fig4.driver.run_fig4``; finished policies are skipped).

It ends with a summary that puts our numbers next to the paper's (their Table 1 and Figure 4).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ptzlab.base import data_paths
from ptzlab.base.inputs import seed_value, thread_count
from ptzlab.base.output_files import write_json_atomic
from ptzlab.base.runtime import budget, machine_description
from ptzlab.data import sets as datasets
from ptzlab.paper import table1
from ptzlab.paper.fig4.driver import results_table, run_fig4
from ptzlab.paper.numbers import METRICS, PAPER_TABLE1
from ptzlab.paper.results import (
    default_fig4_path,
    default_table1_path,
    load_fig4,
)
from ptzlab.ptz.presets import CLASSROOM, PRESETS, Preset, get_preset
from ptzlab.world import explore

STAGES = ("noise", "table1", "explore", "fig4")
EXPLORATION_SETS = ("2k", "30k", "60k")


def _say(msg: str) -> None:
    print(f"[reproduce] {msg}", flush=True)


def stage_noise(preset: Preset, seed: int = 0) -> str:
    """Build (or find cached) every noise training set that Table 1 trains on; returns a one-line report."""
    size = 2 * preset.crop_size
    count = budget(table1.NUM_IMAGES, 64)
    names = sorted(
        {spec.data for spec in table1.ROWS.values() if not spec.data.startswith("rooms")}
    )
    for name in names:
        datasets.load(name, count, size, seed=seed)
        datasets.load(name, max(16, count // 16), size, seed=seed + 10_000, progress=False)
    return f"{len(names)} noise sets of {count} images at {size} px: {', '.join(names)}"


def _table1_done(results_path: Path, weights_dir: Path) -> set[str]:
    """Rows with results on both domains and their weights on disk."""
    if not results_path.is_file():
        return set()
    rows = json.loads(results_path.read_text()).get("rows", [])
    domains = {}
    for r in rows:
        domains.setdefault(r.get("train"), set()).add(r.get("domain"))
    return {
        row
        for row, d in domains.items()
        if d >= set(table1.DOMAINS) and table1.weights_path(row, weights_dir).is_file()
    }


def stage_table1(preset: Preset, seed: int = 0) -> str:
    """Train/evaluate the Table-1 rows that are not finished yet."""
    results = data_paths.output_path("results/table1.json")
    weights = data_paths.output_path("weights")
    todo = [r for r in table1.ROWS if r not in _table1_done(results, weights)]
    if not todo:
        return f"all {len(table1.ROWS)} rows already in {results}"
    table1.run_table1(
        todo,
        preset,
        minutes_per_row=budget(4.0, 0.02),
        minutes_all_noise=budget(15.0, 0.02),
        seed=seed,
        num_images=budget(table1.NUM_IMAGES, 64),
        eval_images=budget(table1.EVAL_IMAGES, 32),
        pairs_per_pass=budget(None, 64),
    )
    return f"ran rows {', '.join(todo)}"


def stage_explore(preset: Preset, seed: int = 0) -> str:
    """Collect the exploration data sets that are missing."""
    made = []
    for name in EXPLORATION_SETS:
        try:
            explore.load_exploration(name)
        except explore.ExplorationDataMissing:
            explore.collect_exploration(name)
            made.append(name)
    return f"collected {', '.join(made)}" if made else "D_2k, D_30k, D_60k already collected"


def stage_fig4(preset: Preset, seed: int = 0) -> str:
    """Train/evaluate the Figure-4 policies that are missing from fig4.json (the preset's budgets)."""
    out = run_fig4(
        preset, seed=seed, replace_shipped=True
    )  # reproduce regenerates the shipped results
    return f"{len(out['policies'])} policies in assets/results/fig4.json"


STAGE_FUNCTIONS = {
    "noise": stage_noise,
    "table1": stage_table1,
    "explore": stage_explore,
    "fig4": stage_fig4,
}


def summary(table1_path=None, fig4_path=None) -> str:
    """Markdown tables: our Table 1 (photos, rooms) and Figure 4 next to the paper's numbers."""
    table1_path = Path(table1_path or default_table1_path())
    fig4_path = Path(fig4_path or default_fig4_path())
    lines = [
        "Table 1 (Overlap-IoU / Non-overlap success, %): ours on photos, ours on rooms, paper (Gibson)",
        "",
        "| trained on | photos | rooms | paper |",
        "|---|---|---|---|",
    ]
    cells = {}
    if table1_path.is_file():
        for r in json.loads(table1_path.read_text()).get("rows", []):
            cells[(r["train"], r["domain"])] = (
                f"{100 * r['overlap_iou'][0]:.1f} / {100 * r['nonoverlap_success'][0]:.1f}"
            )
    rows = list(
        dict.fromkeys([k[0] for k in cells] + [k for k, v in PAPER_TABLE1.items() if v is not None])
    )
    for row in rows:
        paper = PAPER_TABLE1.get(row)
        paper_cell = (
            "-" if paper is None else " / ".join(f"{100 * paper[m][0]:.1f}" for m in METRICS)
        )
        lines.append(
            f"| {row} | {cells.get((row, 'photos'), '-')} | {cells.get((row, 'rooms'), '-')} | "
            f"{paper_cell} |"
        )
    lines += ["", "Figure 4 (navigation success, 95% Wilson interval):", ""]
    lines.append(results_table(load_fig4(fig4_path)))
    return "\n".join(lines)


def reproduce(preset: Preset = CLASSROOM, stages=STAGES, seed: int = 0, times_path=None) -> dict:
    """Run ``stages`` in order, reporting each; returns {stage: (report, seconds)}.

    With ``times_path``, each stage's wall time is recorded there as it finishes (JSON: ``stages``
    {stage: seconds}, ``total_seconds``, ``machine``, ``preset``)."""
    unknown = [s for s in stages if s not in STAGE_FUNCTIONS]
    if unknown:
        raise ValueError(f"unknown stages {unknown}; choose from {list(STAGES)}")
    done = {}
    for i, stage in enumerate(stages, 1):
        _say(f"stage {i}/{len(stages)} {stage} ...")
        t0 = time.perf_counter()
        report = STAGE_FUNCTIONS[stage](preset, seed)
        done[stage] = (report, time.perf_counter() - t0)
        _say(f"stage {i}/{len(stages)} {stage}: {report} ({done[stage][1]:.0f} s)")
        if times_path is not None:
            times = {name: round(sec, 1) for name, (_, sec) in done.items()}
            write_json_atomic(
                times_path,
                {
                    "stages": times,
                    "total_seconds": round(sum(times.values()), 1),
                    "machine": machine_description(),
                    "preset": preset.name,
                },
            )
    return done


def cli(argv: list[str]) -> int:
    """``python -m ptzlab reproduce [--preset classroom] [--stages noise table1 explore fig4]``."""
    ap = argparse.ArgumentParser(
        prog="python -m ptzlab reproduce", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--preset", default="classroom", choices=sorted(PRESETS))
    ap.add_argument("--stages", nargs="+", default=list(STAGES), choices=list(STAGES))
    ap.add_argument("--seed", type=seed_value, default=0)
    ap.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch CPU threads (1 is fastest on shared cores)",
    )
    ap.add_argument(
        "--summary-only", action="store_true", help="print the comparison with the paper and exit"
    )
    args = ap.parse_args(argv)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    if not args.summary_only:
        t0 = time.perf_counter()
        done = reproduce(
            get_preset(args.preset),
            args.stages,
            args.seed,  # the one preset look-up
            times_path=data_paths.output_path("results/reproduce.json"),
        )
        _say(
            f"finished {len(done)} stages in {time.perf_counter() - t0:.0f} s on {machine_description()}"
        )
    print(summary())
    return 0
