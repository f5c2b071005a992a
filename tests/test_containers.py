"""The Dockerfile: linted here (base image, what it copies, what it installs, the user, the command), and its
pip step run as a script in a fresh virtual environment (resolved with pip's --dry-run: the lock installs
with the CPU torch and no CUDA libraries)."""

from __future__ import annotations

import fnmatch
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CPU_INDEX = "https://download.pytorch.org/whl/cpu"


def _instructions() -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` of the Dockerfile, continuation lines joined, comments dropped."""
    lines, current = [], ""
    for raw in (REPO / "Dockerfile").read_text().splitlines():
        stripped = raw.strip()
        if not current and (not stripped or stripped.startswith("#")):
            continue
        if stripped.startswith("#"):
            continue
        current += " " + stripped.rstrip("\\").strip() if current else stripped.rstrip("\\").strip()
        if not stripped.endswith("\\"):
            lines.append(current)
            current = ""
    assert not current, "the Dockerfile ends inside a continued line"
    return [(line.split(None, 1)[0].upper(), line.split(None, 1)[1]) for line in lines]


def _pip_installs() -> list[list[str]]:
    """The argument lists of every ``pip install`` in the Dockerfile's RUN steps."""
    out = []
    for kind, args in _instructions():
        if kind != "RUN":
            continue
        lexer = shlex.shlex(args, posix=True, punctuation_chars=True)
        lexer.whitespace_split = True
        steps, words = [], []
        for token in lexer:
            if token in ("&&", ";", "||", "|"):
                steps.append(words)
                words = []
            else:
                words.append(token)
        for step in [*steps, words]:
            if step[:2] == ["pip", "install"] or step[:4] == ["python", "-m", "pip", "install"]:
                out.append(step[step.index("install") + 1 :])
    return out


def test_the_image_is_the_locks_python_and_copies_what_exists():
    steps = _instructions()
    (base,) = [args for kind, args in steps if kind == "FROM"]
    lock_python = re.search(
        r"--python-version (\d+\.\d+)", (REPO / "tools" / "lock-environment.sh").read_text()
    )[1]
    assert re.fullmatch(rf"python:{re.escape(lock_python)}-slim-\w+", base), base
    for kind, args in steps:
        if kind == "COPY":
            sources = [w for w in shlex.split(args) if not w.startswith("--")][:-1]
            assert all((REPO / s).exists() for s in sources), args


def test_the_build_context_keeps_what_the_install_needs():
    ignored = [
        line.strip()
        for line in (REPO / ".dockerignore").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    needed = [
        "pyproject.toml",
        "environment.txt",
        "README.md",
        "LICENSE",
        "MANIFEST.in",
        "ptzlab/__init__.py",
        "assets/textures/brick.png",
        "assets/weights/ptz_all_noise.pt",
        "notebooks/01_noise.ipynb",
    ]
    for path in needed:
        assert (REPO / path).exists(), path
        assert not any(
            fnmatch.fnmatch(path, pattern) or path.startswith(pattern.rstrip("/") + "/")
            for pattern in ignored
        ), path
    assert ".venv" in ignored and "datasets/cache" in ignored


def test_pip_installs_only_the_lock_with_the_cpu_index():
    (install,) = _pip_installs()
    assert install == ["-r", "environment.txt", "--extra-index-url", CPU_INDEX]


def test_it_runs_as_an_unprivileged_user_and_starts_jupyterlab_for_the_network():
    steps = _instructions()
    users = [args for kind, args in steps if kind == "USER"]
    assert users and users[-1] not in ("root", "0")
    assert "ARG NB_UID=1000" in (REPO / "Dockerfile").read_text()
    (cmd,) = [args for kind, args in steps if kind == "CMD"]
    command = json.loads(cmd)  # exec form: signals reach jupyter
    assert command[:4] == ["python", "-m", "ptzlab", "lab"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, *command[1:], "--print-command"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.split()
    assert printed[1:4] == ["-m", "jupyter", "lab"] and Path(printed[4]) == REPO / "notebooks"
    assert " ".join(command[4:]) in proc.stdout  # the options go on to jupyter lab unchanged


@pytest.mark.slow
def test_the_pip_step_resolves_the_lock_to_the_cpu_torch_in_a_fresh_venv(tmp_path):
    """The RUN step's pip install, as a script in a fresh venv (--dry-run --report: resolved, not
    installed). Where the CPU index cannot be reached, pip's other configured indexes must serve
    torch 2.13.0 (this machine's serve the +cpu wheel)."""
    (install,) = _pip_installs()
    context = (
        tmp_path / "context"
    )  # a copy of the build context: the metadata build of -e . writes beside it
    context.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE", "MANIFEST.in", "environment.txt"):
        shutil.copy(REPO / name, context)
    for name in ("ptzlab", "assets", "notebooks"):
        shutil.copytree(
            REPO / name, context / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
        )
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    report = tmp_path / "report.json"
    script = tmp_path / "install.sh"
    script.write_text(
        "set -eu\ncd "
        + shlex.quote(str(context))
        + "\n"
        + shlex.join(
            [
                sys.executable,
                "-m",
                "pip",
                "--python",
                str(venv / "bin" / "python"),
                "--retries",
                "0",
                "--timeout",
                "5",
                "install",
                "--dry-run",
                "--ignore-installed",
                "--quiet",
                "--report",
                str(report),
                *install,
            ]
        )
        + "\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PIP_REQUIRE_VIRTUALENV")}
    proc = subprocess.run(["sh", str(script)], capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    resolved = {
        item["metadata"]["name"].lower(): item["metadata"]["version"]
        for item in json.loads(report.read_text())["install"]
    }
    assert resolved["torch"] == "2.13.0+cpu"
    assert not [name for name in resolved if name.startswith(("nvidia-", "triton"))]
    pins = dict(
        line.split("==")
        for line in (REPO / "environment.txt").read_text().splitlines()
        if "==" in line and not line.startswith(" ")
    )
    pins = {re.sub(r"[-_.]+", "-", k).lower(): v for k, v in pins.items()}
    for name, version in resolved.items():
        key = re.sub(r"[-_.]+", "-", name)
        if key != "ptzlab":
            assert key in pins and version.split("+")[0] == pins[key], (name, version)
