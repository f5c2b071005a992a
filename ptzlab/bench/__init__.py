"""``python -m ptzlab bench <name> [--json]``: speed measured against a baseline run in the same process.

Each benchmark module ``ptzlab.bench.<name>`` exposes ``run(args)``, returning or yielding records, where every record has
keys ``name`` (e.g. ``noise/fractal``), ``value``, ``unit``, ``baseline`` (the reference's figure in the
same unit) and ``ratio`` (value / baseline, or None where there is no baseline), plus any extra keys.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time

from ptzlab.base.inputs import seconds_budget

BENCHES = (
    "noise",
    "crops",
    "augment",
    "render",
    "motion_pairs",
    "collect",
    "navigate",
    "train",
    "threads",
    "notebooks",
)


def rate(fn, items_per_call: int, seconds: float) -> float:
    """Items per wall-clock second of ``fn()`` (which makes ``items_per_call`` items), after one warm-up
    call, repeated for at least ``seconds``."""
    fn()  # warm caches and the allocator
    done, start = 0, time.perf_counter()
    while True:
        fn()
        done += items_per_call
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed


def best_times(fns, repeats: int = 3) -> tuple[list[float], list[float]]:
    """Best wall-clock seconds and best process CPU seconds of each function in ``fns`` over ``repeats``
    rounds, run interleaved (a, b, a, b, ...) so that a change in machine load hits all of them alike.

    On a shared machine the CPU seconds are the steadier comparison: other processes lengthen the wall
    clock, not this process's CPU time.
    """
    wall = [float("inf")] * len(fns)
    cpu = [float("inf")] * len(fns)
    for _ in range(max(1, repeats)):
        for i, fn in enumerate(fns):
            start, start_cpu = time.perf_counter(), time.process_time()
            fn()
            wall[i] = min(wall[i], time.perf_counter() - start)
            cpu[i] = min(cpu[i], time.process_time() - start_cpu)
    return wall, cpu


def format_record(rec: dict) -> str:
    """A human line: 'noise/fractal: 812.0 images/s (baseline 4.1, ratio 198x)'."""
    line = f"{rec['name']}: {rec['value']:.4g} {rec['unit']}"
    if rec.get("baseline") is not None:
        ratio = rec.get("ratio")
        line += f" (baseline {rec['baseline']:.4g}"
        line += (
            f", ratio {ratio:.2f}x"
            if ratio is not None and ratio < 10
            else f", ratio {ratio:.1f}x"
            if ratio is not None
            else ""
        )
        line += (
            f", CPU-time ratio {rec['cpu_ratio']:.2f}x)"
            if rec.get("cpu_ratio") is not None
            else ")"
        )
    if rec.get("note"):
        line += f"  [{rec['note']}]"
    return line


def cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ptzlab bench", description=__doc__.splitlines()[0]
    )
    parser.add_argument("name", choices=BENCHES)
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument(
        "--seconds", type=seconds_budget, default=None, help="time budget per measurement"
    )
    args, extra = parser.parse_known_args(argv)
    module = importlib.import_module(f"ptzlab.bench.{args.name}")
    args.extra = extra
    for rec in module.run(args):
        print(json.dumps(rec) if args.json else format_record(rec), flush=True)
    return 0
