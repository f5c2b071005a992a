"""Fingerprint what the package does, to prove a refactor changed no behaviour.

``python tools/behaviour_guard.py --out before.json`` (about 10-20 minutes on 2 cores), refactor, then
``python tools/behaviour_guard.py --out after.json --compare before.json``: exit 1 naming every entry that
differs. Fingerprinted (SHA-256 of the exact bytes):

* every shipped policy (``assets/weights/policies/*.pt``) rolled out on the 150 test episodes of Figure 4
  (success, steps, path length, true poses, actions, stops of every episode);
* a short seeded training: a PTZ encoder (``python -m ptzlab train`` under the test flag: its weights; the
  pinned first-50-losses test in ``tests/test_train.py`` and the seeded tests of ``tests/test_policy.py``
  hold the rest);
* ``fig4 --plot-only`` (its printed tables and every figure written), Table 1's markdown and plots;
* the exercise grades of the shipped notebooks (``exercises grade notebooks``: the score table).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def rollouts(out: dict, tmp: Path) -> None:
    import numpy as np
    import torch

    from ptzlab.navigation import episodes as navigation
    from ptzlab.navigation.policy import load_policy

    torch.set_num_threads(1)
    episodes = navigation.make_episodes(per_room=30, seed=0)
    for path in sorted((ROOT / "assets/weights/policies").glob("*.pt")):
        result = navigation.evaluate(load_policy(path, device="cpu"), episodes)
        parts = [
            np.ascontiguousarray(getattr(result, k)).tobytes()
            for k in ("success", "steps", "path_length", "poses", "actions", "stopped")
        ]
        out[f"rollout {path.name}"] = sha(b"".join(parts))
        print(f"rollout {path.name}: success {result.summary()['success']:.3f}", flush=True)


def run(cmd: list[str], cwd, env=None) -> subprocess.CompletedProcess:
    full = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.run(
        [sys.executable, *cmd], cwd=cwd, env=full, capture_output=True, text=True, check=True
    )


def trainings(out: dict, tmp: Path) -> None:
    import torch

    run(
        [
            "-m",
            "ptzlab",
            "train",
            "--data",
            "perlin",
            "--steps",
            "30",
            "--seed",
            "3",
            "--out",
            str(tmp / "enc.pt"),
            "--threads",
            "1",
            "--no-progress",
        ],
        tmp,
        {"PTZLAB_TEST": "1"},
    )
    state = torch.load(tmp / "enc.pt", weights_only=True)
    weights = state.get("state_dict", state.get("model", state))
    out["train encoder perlin 30 steps"] = sha(
        b"".join(
            v.cpu().contiguous().numpy().tobytes()
            for _, v in sorted(weights.items())
            if torch.is_tensor(v)
        )
    )


def plots(out: dict, tmp: Path) -> None:
    from ptzlab.paper.plots import plot_table1
    from ptzlab.paper.results import load_table1, table1_markdown

    (tmp / "fig4").mkdir()
    done = run(["-m", "ptzlab", "fig4", "--plot-only", "--plot-dir", str(tmp / "fig4")], ROOT)
    out["fig4 --plot-only stdout"] = sha(done.stdout.replace(str(tmp), "<tmp>").encode())
    for png in sorted((tmp / "fig4").glob("*")):
        out[f"fig4 --plot-only {png.name}"] = sha(png.read_bytes())
    table = load_table1()
    out["table1 markdown"] = sha(table1_markdown(table).encode())
    for domain in ("photos", "rooms"):
        plot_table1(table, domain).savefig(tmp / f"table1_{domain}.png", dpi=80)
        out[f"table1 plot {domain}"] = sha((tmp / f"table1_{domain}.png").read_bytes())


def grades(out: dict, tmp: Path) -> None:
    run(
        [
            "-m",
            "ptzlab",
            "exercises",
            "grade",
            str(ROOT / "notebooks"),
            "--out",
            str(tmp / "scores.csv"),
        ],
        tmp,
    )
    rows = (tmp / "scores.csv").read_text().splitlines()
    out["exercise grades"] = sha("\n".join(rows).encode())
    print("grades:", rows[:2], flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="where the fingerprints go (JSON)")
    ap.add_argument("--compare", help="fingerprints of an earlier run: exit 1 on any difference")
    ap.add_argument(
        "--skip",
        default="",
        help="comma-separated parts to leave out: rollouts,trainings,plots,grades",
    )
    args = ap.parse_args(argv)
    out: dict = {}
    skip = set(filter(None, args.skip.split(",")))
    with tempfile.TemporaryDirectory() as tmp:
        for name, part in (
            ("plots", plots),
            ("grades", grades),
            ("trainings", trainings),
            ("rollouts", rollouts),
        ):
            if name not in skip:
                folder = Path(tmp) / name
                folder.mkdir()
                part(out, folder)
    Path(args.out).write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    if args.compare:
        before = json.loads(Path(args.compare).read_text())
        differ = [
            k for k in sorted(set(before) | set(out)) if k in out and before.get(k) != out.get(k)
        ]
        missing = [k for k in before if k not in out]
        for k in differ:
            print(f"DIFFERS: {k}")
        print(
            f"{len(out) - len(differ)} of {len(out)} fingerprints identical ({len(missing)} not rerun)"
        )
        return 1 if differ else 0
    print(f"{len(out)} fingerprints in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
