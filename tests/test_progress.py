"""Progress bars: plain text, one final line in a stream, silent when disabled; no widget bars in the package."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from tqdm.std import tqdm

from ptzlab.base import progress
from ptzlab.base.progress import final_text, progress_bar

PACKAGE = Path(progress.__file__).resolve().parent


def test_bar_is_plain_text_and_ends_on_one_clean_line():
    stream = io.StringIO()
    bar = progress_bar(range(400), desc="building noise", unit="img", file=stream)
    assert type(bar) is tqdm  # the text bar, never tqdm.notebook's widget
    for _ in bar:
        pass
    text = stream.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    assert text.count("\r") <= 4  # a few redraws, not one per step
    (line,) = final_text(text).splitlines()
    assert line.startswith("building noise: 100%") and "400/400" in line and "img/s" in line
    assert len(line) <= progress.WIDTH


def test_manual_bar_with_update_and_initial():
    stream = io.StringIO()
    with progress_bar(total=10, desc="policy", initial=4, file=stream) as bar:
        bar.update(6)
    assert "10/10" in final_text(stream.getvalue())


def test_disabled_bar_prints_nothing_and_still_iterates():
    stream = io.StringIO()
    assert list(progress_bar(range(5), desc="x", disable=True, file=stream)) == [0, 1, 2, 3, 4]
    with progress_bar(total=3, disable=True, file=stream) as bar:
        bar.update(3)
    assert stream.getvalue() == ""


def test_leave_false_erases_the_line():
    stream = io.StringIO()
    for _ in progress_bar(range(50), desc="navigate", leave=False, file=stream):
        pass
    assert stream.getvalue() and final_text(stream.getvalue()) == ""


def test_default_stream_is_stderr_outside_a_kernel(capsys):
    assert not progress.in_kernel()
    for _ in progress_bar(range(3), desc="quiet stdout"):
        pass
    captured = capsys.readouterr()
    assert captured.out == "" and "quiet stdout: 100%" in final_text(captured.err)


def test_non_tty_streams_redraw_rarely():
    bar = progress_bar(range(3), file=io.StringIO())
    assert bar.mininterval == progress.LOG_INTERVAL and bar.ncols == progress.WIDTH
    bar.close()


@pytest.mark.parametrize(
    "text, shown",
    [
        ("a: 10%\ra: 50%\ra: 100%\n", "a: 100%\n"),
        ("long line\rshort\n", "shortline\n"),  # a terminal overwrites, it does not clear
        ("\rx: 0%\r" + " " * 20 + "\rnext\n", "next\n"),
        ("no carriage return\n", "no carriage return\n"),
        ("done\n\rx: 5%\r     \r", "done\n"),  # an erased bar after a finished line
        ("one\ntwo\r2\n", "one\n2wo\n"),
    ],
)
def test_final_text_is_what_a_terminal_shows(text, shown):
    assert final_text(text) == shown


def test_no_widget_progress_bars_in_the_package():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        source = path.read_text(encoding="utf-8")
        if re.search(
            r"from tqdm(\.auto|\.notebook)? import|import tqdm\b", source
        ) and path != Path(progress.__file__):
            offenders.append(path.relative_to(PACKAGE).as_posix())
    assert offenders == []


def test_the_notebooks_long_calls_show_a_bar_in_a_kernel_and_stay_quiet_elsewhere(
    monkeypatch, capsys
):
    """navigation.evaluate (notebook 05's evaluations, rules and search policy), fig4.choose_action_selection,
    metrics.evaluate_encoder and TemplateMatcher.calibrate (notebook 02) draw a bar by default in a notebook
    kernel, the bar ``bench notebooks`` looks for, and print nothing in a script or a test."""
    import numpy as np
    import torch

    from ptzlab.base import progress
    from ptzlab.bench.notebooks import PROGRESS_BAR
    from ptzlab.navigation import episodes as navigation
    from ptzlab.navigation.policy import RandomPolicy
    from ptzlab.paper.fig4 import driver as fig4
    from ptzlab.ptz.matcher import TemplateMatcher
    from ptzlab.ptz.metrics import evaluate_encoder

    class Zeros(torch.nn.Module):
        crop_size = 16

        def forward(self, x):
            return torch.zeros(len(x), 3)

    class Selectable(RandomPolicy):
        crop_size = 16

        def set_action_selection(self, mode, seed=0):
            return self

    episodes = navigation.make_episodes(rooms=["train-0"], per_room=2, seed=0)
    images = np.random.default_rng(0).integers(0, 256, (4, 32, 32, 3), dtype=np.uint8)
    calls = {
        "evaluate": lambda: navigation.evaluate(navigation.OraclePolicy(), episodes),
        "choose_action_selection": lambda: fig4.choose_action_selection(
            Selectable(seed=0, actions=(1, 2, 3)), episodes
        ),
        "evaluate_encoder": lambda: evaluate_encoder(
            Zeros(), images, passes=1, pairs_per_pass=40, batch_size=16
        ),
        "calibrate": lambda: TemplateMatcher(16).calibrate(images, pairs=20),
    }
    for name, call in calls.items():
        monkeypatch.setattr(progress, "in_kernel", lambda: False)
        call()
        quiet = capsys.readouterr()
        assert quiet.out == quiet.err == "", (name, quiet)
        monkeypatch.setattr(progress, "in_kernel", lambda: True)
        call()
        shown = capsys.readouterr()
        assert PROGRESS_BAR.search(shown.out) and shown.err == "", (
            name,
            shown,
        )  # a kernel's bar: stdout
