"""Every input error of ``python -m ptzlab`` is one line on stderr with exit status 2; ``python -m ptzlab lab``."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ptzlab import cli
from ptzlab.base.inputs import one_line_parser_errors
from ptzlab.course import lab

REPO = Path(__file__).resolve().parent.parent


def run_main(argv, capsys) -> tuple[int, list[str]]:
    """``cli.main(argv)``: its exit status and stderr lines (``SystemExit`` from argparse counts as a return)."""
    try:
        code = cli.main(argv)
    except SystemExit as stop:
        code = stop.code
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["train", "--steps", "-3"],
            "python -m ptzlab train: error: argument --steps: expected an integer in "
            "[1, 1000000000], got '-3' (see python -m ptzlab train --help)",
        ),
        (
            ["train", "--minutes", "nan"],
            "python -m ptzlab train: error: argument --minutes: expected a number in (0, 10080]",
        ),
        (
            ["train", "--preset", "huge"],
            "python -m ptzlab train: error: argument --preset: invalid choice: 'huge'",
        ),
        (
            ["noise", "--kind", "fractal"],
            "python -m ptzlab noise: error: the following arguments are required: --count",
        ),
        (
            ["noise", "--kind", "fractal", "--count", "x", "--out", "o"],
            "argument --count: expected an integer in [1, ",
        ),
        (
            ["bench", "nosuch"],
            "python -m ptzlab bench: error: argument name: invalid choice: 'nosuch'",
        ),
        (
            ["nosuch"],
            "python -m ptzlab: error: unknown command 'nosuch' (one of noise, bench, train",
        ),
    ],
)
def test_argument_errors_are_one_line_with_exit_status_2(argv, message, capsys):
    code, err = run_main(argv, capsys)
    assert code == 2
    assert len(err) == 1, err  # no usage block before the reason
    assert err[0].startswith("python -m ptzlab") and message in err[0], err[0]


def test_one_line_parser_errors_restores_argparse():
    before = argparse.ArgumentParser.error
    with one_line_parser_errors():
        assert argparse.ArgumentParser.error is not before
    assert argparse.ArgumentParser.error is before


def test_an_output_folder_that_cannot_hold_files_is_named_not_writable(capsys):
    code, err = run_main(["train", "--out", "/proc/x", "--steps", "1"], capsys)
    assert code == 2 and len(err) == 1
    assert err[0] == (
        "python -m ptzlab train: error: --out '/proc/x': folder '/proc' is not writable "
        "(creating a file there fails: No such file or directory)"
    )


@pytest.mark.parametrize(
    "argv, option",
    [
        (["train", "--out", "", "--steps", "1"], "--out"),
        (["train", "--out", "x.pt", "--checkpoint", "", "--steps", "1"], "--checkpoint"),
        (["noise", "--kind", "fractal", "--count", "1", "--size", "32", "--out", ""], "--out"),
        (["noise", "--kind", "fractal", "--count", "1", "--size", "32", "--out", "  "], "--out"),
    ],
)
def test_an_empty_output_path_is_an_error_not_the_current_folder(
    argv, option, capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    code, err = run_main(argv, capsys)
    assert code == 2 and len(err) == 1
    assert f"error: {option} is empty; give a path" in err[0], err[0]
    assert list(tmp_path.iterdir()) == []  # nothing written into the current folder


def test_the_dispatcher_runs_as_a_module_with_one_line_errors():
    """The real entry point, ``python -m ptzlab``, in a subprocess: one stderr line, exit 2."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ptzlab",
            "noise",
            "--kind",
            "fractal",
            "--count",
            "0",
            "--out",
            "x",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "python -m ptzlab noise: error: argument --count: expected an integer in [1, 10000000], got '0' "
        "(see python -m ptzlab noise --help)"
    ]


# ------------------------------------------------------------------------------------------------- lab
def test_lab_adds_allow_root_only_for_root():
    folder = REPO / "notebooks"
    as_user = lab.lab_command(folder, ["--port", "8890"], as_root=False)
    assert as_user == [sys.executable, "-m", "jupyter", "lab", str(folder), "--port", "8890"]
    assert lab.lab_command(folder, [], as_root=True)[-1] == "--allow-root"
    assert lab.lab_command(folder, ["--allow-root"], as_root=True).count("--allow-root") == 1


def test_lab_command_line_names_the_notebooks_folder(capsys, monkeypatch):
    for euid in (0, 1000):
        monkeypatch.setattr(os, "geteuid", lambda e=euid: e)
        assert cli.main(["lab", "--print-command", "--no-browser"]) == 0
        out = capsys.readouterr().out.strip()
        assert out.startswith(f"{sys.executable} -m jupyter lab {REPO / 'notebooks'} --no-browser")
        assert out.endswith("--allow-root") == (euid == 0)


def test_lab_refuses_a_missing_folder_in_one_line(capsys, tmp_path):
    code, err = run_main(["lab", "--dir", str(tmp_path / "none"), "--print-command"], capsys)
    assert code == 2 and len(err) == 1
    assert "error: --dir" in err[0] and "does not exist" in err[0]
