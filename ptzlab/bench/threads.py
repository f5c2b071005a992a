"""``python -m ptzlab bench threads``: the thread policy (:mod:`ptzlab.base.threads`) alone and on shared cores.

Each measurement runs in fresh Python processes, since OpenMP reads ``OMP_WAIT_POLICY`` when torch loads.
A worker trains the Table 1 recipe's encoder (classroom size, random pairs; fp32 as the notebooks' live
demos, or ``--precision``) for a fixed number of steps and reports its steps/s.

Records
-------
``threads/alone``
    One worker with the package's policy (``OMP_WAIT_POLICY=PASSIVE``); baseline: one worker with
    OpenMP's default wait policy (threads spin a while before they sleep; torch imported before ptzlab). ``ratio`` = policy / default (near 1: sleeping costs little
    when the cores are free).
``threads/shared``
    Two workers at once, as two notebooks on one machine (each with every CPU's thread); value and
    baseline are the slower worker's steps/s with the policy and with OpenMP's default.

Extra options after the name: ``--steps N`` per worker (default 60; 3 under the test flag), ``--precision
fp32|bf16|auto`` (default fp32), ``--threads N`` torch threads per worker (default every CPU the process
may use).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap

from ptzlab.base.inputs import positive_int, thread_count
from ptzlab.base.runtime import PRECISIONS, budget, machine_description, resolve_precision
from ptzlab.base.threads import WAIT_POLICY, available_cpus

WORKER = textwrap.dedent("""
    import importlib, json, sys, time
    first, second = ("ptzlab", "torch") if sys.argv[2] == "policy" else ("torch", "ptzlab")
    importlib.import_module(first)  # torch loaded first: OpenMP starts before the policy is set
    importlib.import_module(second)
    import torch
    from ptzlab.ptz.models import PTZEncoder
    from ptzlab.base.runtime import autocast, resolve_precision
    from ptzlab.paper.table1 import row_recipe
    steps, precision, threads = int(sys.argv[1]), sys.argv[3], int(sys.argv[4])
    if threads:
        torch.set_num_threads(threads)
    recipe = row_recipe("all_noise")
    torch.manual_seed(0)
    model = PTZEncoder(recipe["width"], 64, stem_pool=recipe.get("stem_pool", True))
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    x, y = torch.rand(recipe["batch_size"], 6, 64, 64) * 2 - 1, torch.rand(recipe["batch_size"], 3)
    precision = resolve_precision(precision, "cpu")
    def step():
        opt.zero_grad(set_to_none=True)
        with autocast(precision, "cpu"):
            pred = model(x)
        torch.nn.functional.l1_loss(pred.float(), y).backward()
        opt.step()
    step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    print(json.dumps({"steps_per_second": steps / (time.perf_counter() - t0), "threads": torch.get_num_threads()}))
""")


def _workers(count: int, steps: int, policy: bool, precision: str, threads: int) -> list[dict]:
    """Start ``count`` workers at once, with the package's policy or with OpenMP's defaults (torch first)."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                WORKER,
                str(steps),
                "policy" if policy else "default",
                precision,
                str(threads),
            ],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(count)
    ]
    out = []
    for proc in procs:
        stdout, _ = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"bench worker failed with exit code {proc.returncode}")
        out.append(json.loads(stdout.strip().splitlines()[-1]))
    return out


def run(args) -> list[dict]:
    """The records of this benchmark (see module docstring)."""
    p = argparse.ArgumentParser(prog="python -m ptzlab bench threads")
    p.add_argument("--steps", type=positive_int, default=budget(60, 3))
    p.add_argument("--precision", choices=PRECISIONS, default="fp32")
    p.add_argument("--threads", type=thread_count, default=None, help="torch threads per worker")
    extra = p.parse_args(getattr(args, "extra", []) or [])
    machine = machine_description()
    records = []
    for name, count in (("alone", 1), ("shared", 2)):
        run_args = (extra.precision, extra.threads or 0)
        ours = min(w["steps_per_second"] for w in _workers(count, extra.steps, True, *run_args))
        default = min(w["steps_per_second"] for w in _workers(count, extra.steps, False, *run_args))
        records.append(
            {
                "name": f"threads/{name}",
                "value": ours,
                "unit": "steps/s (slowest worker)",
                "baseline": default,
                "ratio": ours / default,
                "workers": count,
                "steps": extra.steps,
                "policy": f"OMP_WAIT_POLICY={WAIT_POLICY}",
                "baseline_policy": "OpenMP's default",
                "threads": extra.threads or available_cpus(),
                "precision": resolve_precision(extra.precision, "cpu"),
                "machine": machine,
            }
        )
    return records
