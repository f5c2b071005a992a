"""What the README tells a newcomer is what works: its rollout example runs, its commands use the
environment's Python and ``python -m ptzlab lab``, and ``import ptzlab`` registers the gym ids it names."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from ptzlab.presets import CLASSROOM

REPO = Path(__file__).resolve().parent.parent
README = (REPO / "README.md").read_text()


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.S | re.M)


def _run_python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PTZLAB_TEST": "1", "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=env,
                          timeout=600)


def test_the_rollout_example_runs_and_reports_the_episode():
    (block,) = [b for b in _python_blocks(README) if "load_policy" in b]
    assert 'gym.make("ptzlab/GoalRoom-v0"' in block and "policy.act(" in block and len(block.splitlines()) <= 16
    proc = _run_python(block)
    assert proc.returncode == 0, proc.stderr
    assert re.fullmatch(r"(reached|missed) the goal after \d+ actions", proc.stdout.strip()), proc.stdout
    assert "Warning" not in proc.stderr, proc.stderr  # e.g. gymnasium's env checker or a re-registration


def test_import_ptzlab_registers_the_gym_ids_without_torch():
    proc = _run_python("import sys, gymnasium, ptzlab\n"
                       "print(sorted(i for i in gymnasium.registry if i.startswith('ptzlab/')))\n"
                       "print('torch' in sys.modules, 'pymunk' in sys.modules)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["['ptzlab/GoalRoom-v0', 'ptzlab/Room-v0']", "False False"]


def test_the_registered_ids_make_the_envs_they_name():
    proc = _run_python("import gymnasium, ptzlab\n"
                       "room = gymnasium.make('ptzlab/Room-v0')\n"
                       "goal = gymnasium.make('ptzlab/GoalRoom-v0', room='test-2')\n"
                       "print(type(room.unwrapped).__name__, room.spec.kwargs['room'])\n"
                       "print(type(goal.unwrapped).__name__, goal.spec.kwargs['room'])")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["RoomEnv train-0", "GoalRoomEnv test-2"]


def test_commands_use_the_environments_python_and_the_lab_command():
    quickstart = README.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    assert ".venv/bin/python -m ptzlab lab" in quickstart and "jupyter lab notebooks/" not in quickstart
    for section in ("## Command line", "### From Python"):
        body = README.split(section, 1)[1].split("\n## ", 1)[0]
        assert ".venv/bin/python" in body, section
    assert "module(x)" not in README and "`enc(x)`" in README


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
