"""Shared by the experiment scripts: their arguments and the output folder that keeps what they print.

Every script takes positional arguments and ``key=value`` options; ``out=DIR`` (default
``out/<script name>``) is the folder where the script's log (``log.txt``, every printed line) and its
records (``results.jsonl``, one JSON object per line) are written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


class Run:
    """Parsed arguments of one experiment script and its output folder.

    Parameters
    ----------
    script : str, the script's ``__file__``.
    argv : list of str, default ``sys.argv[1:]``.

    Attributes
    ----------
    args : list of str, the positional arguments.
    opts : dict of str, the ``key=value`` options other than ``out``.
    out : Path, the output folder (created).
    """

    def __init__(self, script: str, argv: list[str] | None = None):
        argv = sys.argv[1:] if argv is None else argv
        self.args = [a for a in argv if "=" not in a]
        self.opts = dict(a.split("=", 1) for a in argv if "=" in a)
        self.out = Path(self.opts.pop("out", Path("out") / Path(script).stem))
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "log.txt").write_text("")

    def get(self, key: str, default, kind=str):
        """Option ``key`` converted by ``kind``, else ``default``."""
        return kind(self.opts[key]) if key in self.opts else default

    def say(self, *parts) -> None:
        """Print a line and append it to ``out/log.txt``."""
        line = " ".join(str(p) for p in parts)
        print(line, flush=True)
        with open(self.out / "log.txt", "a") as f:
            f.write(line + "\n")

    def record(self, obj: dict) -> None:
        """Append one JSON object to ``out/results.jsonl``."""
        with open(self.out / "results.jsonl", "a") as f:
            f.write(json.dumps(obj) + "\n")


def ptz_head_config(max_len: int = 1, seed: int = 0):
    """The training settings of Figure 4's PTZ heads at the classroom budget (as ``python -m ptzlab fig4``).

    Returns a ``ptzlab.navigation.training.PolicyTrainConfig``: ``Fig4Budget.for_preset(CLASSROOM)``'s epochs, batch
    and validation samples, with ``max_len`` and ``seed``.
    """
    from ptzlab.navigation import PolicyTrainConfig
    from ptzlab.paper.fig4 import Fig4Budget
    from ptzlab.ptz import CLASSROOM

    b = Fig4Budget.for_preset(CLASSROOM)
    return PolicyTrainConfig(
        max_len=max_len,
        epochs=b.ptz_epochs,
        batch_size=b.ptz_batch,
        val_samples=b.val_samples,
        seed=seed,
    )
