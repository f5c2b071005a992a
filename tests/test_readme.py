"""What the README tells a newcomer is what works: its rollout example runs, its commands use the
environment's Python and ``python -m ptzlab lab``, and ``import ptzlab`` registers the gym ids it names."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from ptzlab.ptz.presets import CLASSROOM

REPO = Path(__file__).resolve().parent.parent
README = (REPO / "README.md").read_text()
PACKAGE_DOC = (REPO / "docs" / "package.md").read_text()  # the README's "The package" points there


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.S | re.M)


def _run_python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PTZLAB_TEST": "1", "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=env, timeout=600
    )


def test_the_rollout_example_runs_and_reports_the_episode():
    (block,) = [b for b in _python_blocks(PACKAGE_DOC) if "load_policy" in b]
    assert (
        'gym.make("ptzlab/GoalRoom-v0"' in block
        and "policy.act(" in block
        and len(block.splitlines()) <= 16
    )
    proc = _run_python(block)
    assert proc.returncode == 0, proc.stderr
    assert re.fullmatch(r"(reached|missed) the goal after \d+ actions", proc.stdout.strip()), (
        proc.stdout
    )
    assert "Warning" not in proc.stderr, (
        proc.stderr
    )  # e.g. gymnasium's env checker or a re-registration


def test_import_ptzlab_registers_the_gym_ids_without_torch():
    proc = _run_python(
        "import sys, gymnasium, ptzlab\n"
        "print(sorted(i for i in gymnasium.registry if i.startswith('ptzlab/')))\n"
        "print('torch' in sys.modules, 'pymunk' in sys.modules)"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["['ptzlab/GoalRoom-v0', 'ptzlab/Room-v0']", "False False"]


def test_the_registered_ids_make_the_envs_they_name():
    proc = _run_python(
        "import gymnasium, ptzlab\n"
        "room = gymnasium.make('ptzlab/Room-v0')\n"
        "goal = gymnasium.make('ptzlab/GoalRoom-v0', room='test-2')\n"
        "print(type(room.unwrapped).__name__, room.spec.kwargs['room'])\n"
        "print(type(goal.unwrapped).__name__, goal.spec.kwargs['room'])"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["RoomEnv train-0", "GoalRoomEnv test-2"]


def test_commands_use_the_environments_python_and_the_lab_command():
    quickstart = README.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    assert (
        ".venv/bin/python -m ptzlab lab" in quickstart
        and "jupyter lab notebooks/" not in quickstart
    )
    for text, section in ((README, "## Command line"), (PACKAGE_DOC, "## From Python")):
        body = text.split(section, 1)[1].split("\n## ", 1)[0]
        assert ".venv/bin/python" in body, section
    assert "module(x)" not in README + PACKAGE_DOC and "`enc(x)`" in PACKAGE_DOC


def test_the_stated_cache_size_is_what_the_first_training_builds():
    """docs/install.md (the README's "what to expect"): about 0.5 GB, 10,000 + 625 images of 128 x 128
    (train's default count, 1/16 held out)."""
    words = " ".join((REPO / "docs" / "install.md").read_text().split())
    side = 2 * CLASSROOM.crop_size
    count = 10_000
    held_out = max(8, count // 16)
    assert f"{count:,} + {held_out} noise images of {side} × {side} pixels" in words
    total = (count + held_out) * side * side * 3
    assert round(total / 1e9, 1) == 0.5 and "builds about 0.5 GB there" in words


# ------------------------------------------------------------------------------------------ every command
class Parsed(Exception):
    """Raised by the patched parser once a command's arguments are parsed: nothing of the command runs."""

    def __init__(self, prog, namespace, extra):
        super().__init__(prog)
        self.prog, self.namespace, self.extra = prog, namespace, extra


def readme_commands(text: str = README) -> list[str]:
    """Every ``python -m ptzlab …`` of the README (code blocks, with their continuation lines, and inline
    code), as written after ``-m ptzlab``: a synopsis with ``[optional]`` parts and ``a|b`` choices."""
    lines, merged = text.splitlines(), []
    for line in lines:
        if line.startswith("        [") and merged:  # a continuation line of the command above
            merged[-1] += " " + line.split("#", 1)[0]
        elif line.startswith("    "):
            merged.append(line.split("  #", 1)[0])
    spans = merged + re.findall(r"`([^`\n]*python -m ptzlab[^`\n]*)`", text)
    found = []
    for span in spans:
        for match in re.finditer(r"python -m ptzlab ([^`#&]*)", span):
            command = match.group(1).strip()
            if (
                command
                and not command.endswith("…")
                and not command.startswith("<")
                and command not in found
            ):
                found.append(command)
    return found


def variants(synopsis: str) -> list[list[str]]:
    """The argument lists a synopsis names: every optional part given, each ``a|b|c`` choice once
    (the i-th variant takes the i-th choice), placeholders ``…`` left out with the option they belong to."""
    tokens = []
    for token in shlex.split(synopsis.replace("[", " ").replace("]", " ")):
        if token in ("…", "..."):
            if tokens and tokens[-1].startswith("--"):
                tokens.pop()
            continue
        tokens.append(token)
    count = max([len(t.split("|")) for t in tokens] or [1])
    return [[t.split("|")[i % len(t.split("|"))] for t in tokens] for i in range(count)]


def parse_only(argv: list[str], monkeypatch) -> Parsed:
    """Parse ``argv`` with the command's own parser (through ``python -m ptzlab``'s entry point), run nothing."""
    import argparse

    from ptzlab import cli

    original = argparse.ArgumentParser.parse_known_args

    def parsed(self, args=None, namespace=None):
        namespace, extra = original(self, args, namespace)
        raise Parsed(self.prog, namespace, extra)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_known_args", parsed)
    try:
        code = cli.main(argv)
    except Parsed as done:
        return done
    finally:
        monkeypatch.undo()
    raise AssertionError(
        f"python -m ptzlab {' '.join(argv)} ended ({code}) without parsing its arguments"
    )


def test_the_readme_names_the_commands_it_should():
    commands = readme_commands()
    assert len(commands) >= 15, commands
    for first in (
        "lab",
        "noise",
        "train",
        "table1",
        "collect",
        "fig4",
        "reproduce",
        "bench",
        "notebooks",
        "exercises",
    ):
        assert any(c.split()[0] == first for c in commands), first
    assert "exercises gradescope --out autograder.zip [--lessons 01,05]" in commands
    assert "notebooks --screenshot docs/images/notebook_04_drive.png" in commands


def test_every_readme_command_parses_with_its_commands_own_parser(monkeypatch, capsys):
    """Each ``python -m ptzlab …`` of the README, every option and choice it shows, is accepted as written
    (``lab`` prints the jupyter command it would run: ``--print-command``)."""
    from ptzlab import cli

    checked = 0
    for synopsis in readme_commands():
        for argv in variants(synopsis):
            if argv[0] == "lab":
                assert cli.main([*argv, "--print-command"]) == 0, argv
                printed = capsys.readouterr().out
                assert " -m jupyter lab " in printed and all(
                    a in printed.split() for a in argv[1:]
                ), printed
            else:
                try:
                    done = parse_only(argv, monkeypatch)
                except SystemExit as stop:
                    raise AssertionError(
                        f"README: python -m ptzlab {' '.join(argv)}: {capsys.readouterr().err}"
                    ) from stop
                assert done.extra == [], (argv, done.extra)
            checked += 1
    assert checked >= 30


def test_the_bench_list_is_every_benchmark():
    from ptzlab.bench import BENCHES
    from ptzlab.cli import COMMANDS

    (line,) = [c for c in readme_commands() if c.startswith("bench ") and "|" in c]
    assert line.split()[1].split("|") == list(BENCHES)
    assert COMMANDS["bench"][1] == "benchmarks: " + " | ".join(BENCHES)


def test_the_table1_plot_command_reproduces_the_pictures_without_touching_them(tmp_path):
    """The README's command writes both plots into the current folder; they are the committed ones."""
    import numpy as np
    from PIL import Image

    (command,) = re.findall(
        r'^    (python -c "from ptzlab.paper.plots import plot_table1.*")$', README, flags=re.M
    )
    assert "docs/images" not in command
    code = shlex.split(command)[2]
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    for domain in ("photos", "rooms"):
        made = np.asarray(Image.open(tmp_path / f"table1_{domain}.png").convert("RGB")).astype(int)
        shown = np.asarray(
            Image.open(REPO / "docs" / "images" / f"table1_{domain}.png").convert("RGB")
        ).astype(int)
        assert made.shape == shown.shape, domain
        assert (np.abs(made - shown).max(axis=2) > 32).mean() < 0.002, domain
        assert f"docs/images/table1_{domain}.png" in README or domain == "rooms"


def test_plain_table1_trains_for_the_budgets_the_shipped_rows_used(monkeypatch):
    """``python -m ptzlab table1`` (full budgets) gives every row the minutes its shipped checkpoint records."""
    import torch

    from ptzlab import cli
    from ptzlab.paper import table1

    seen = {}
    monkeypatch.delenv("PTZLAB_TEST", raising=False)
    monkeypatch.setattr(table1, "run_table1", lambda rows, preset, **kw: seen.update(kw, rows=rows))
    assert cli.main(["table1"]) == 0
    checked = 0
    for row in seen["rows"]:
        path = table1.weights_path(row, None)
        if not path.exists():
            continue
        budget = torch.load(path, weights_only=True, map_location="cpu")["config"]["budget_minutes"]
        given = (
            table1.motion_minutes()
            if row in table1.MOTION_ROWS
            else seen["minutes_all_noise"]
            if row in table1.ALL_NOISE_ROWS
            else seen["minutes_per_row"]
        )
        assert given == budget, (row, given, budget)
        checked += 1
    assert checked >= 10
    said = (
        f"{seen['minutes_per_row']:g} minutes per row, {seen['minutes_all_noise']:g} for the all-noise rows, "
        f"{table1.motion_minutes():g} for the motion-pair rows"
    )
    assert said in " ".join(README.split())


# ------------------------------------------------------------------------------------------ the first screen
def test_the_first_screen_has_the_picture_the_five_minute_path_and_troubleshooting():
    head = README.split("## The notebooks", 1)[0]
    assert "![Notebook 04" in head and "(docs/images/notebook_04_drive.png)" in head
    assert "## Five minutes with the notebooks" in head and "## Troubleshooting" in head
    trouble = head.split("## Troubleshooting", 1)[1]
    for words in (
        "CUDA",
        "token",
        "--port",
        "bubblewrap",
        "[avx2 path",
        "Namespace ptzlab not found",
        "cannot import name 'load_encoder' from 'ptzlab' (unknown location)",
    ):
        assert words in trouble, words


def test_the_five_minute_times_are_the_teaching_guides():
    """Each notebook's time in the five-minute path is its "alone" time in docs/teaching.md's table."""
    guide = (REPO / "docs" / "teaching.md").read_text()
    path = README.split("## Five minutes with the notebooks", 1)[1].split("\n## ", 1)[0]
    path = " ".join(path.split())
    names = re.findall(r"^\| `(\d\d_\w+)` \|", guide, flags=re.M)
    assert len(names) == 5
    for name in names:
        alone = (
            re.search(rf"^\| `{name}` \|.*\| ([^|/]+) / [^|]+\|$", guide, flags=re.M)
            .group(1)
            .strip()
        )
        assert f"`{name}` ({alone})" in path or f"`{name}` first ({alone})" in path, (name, alone)


def test_python_m_ptzlab_from_the_clones_parent_folder_says_so(tmp_path):
    """The folder above a clone: ``ptzlab/`` (the clone) is an empty namespace package holding a folder
    ``datasets/``; the package's own folder is a second portion of it (as an editable install makes it)."""
    clone = tmp_path / "ptzlab"
    (clone / "datasets").mkdir(parents=True)
    (clone / "pyproject.toml").write_text("[project]\nname = 'ptzlab'\n")
    code = (
        "import runpy, sys\nimport ptzlab\n"
        f"ptzlab.__path__.append({str(REPO / 'ptzlab')!r})\n"
        "sys.argv = ['ptzlab', 'noise', '--help']\nrunpy.run_module('ptzlab', run_name='__main__')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(
        "python -m ptzlab: error: 'ptzlab' was imported as an empty namespace package from "
        f"{clone},"
    ) and line.endswith(f"cd {clone} and run it from there")
