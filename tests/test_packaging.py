"""The package as course servers install it: a wheel built from the repository, its declared dependencies,
and the wheel installed into a fresh virtual environment, run from outside the repository.

No network: the wheel is built without build isolation (this environment's setuptools), and the fresh
environment sees this one's packages (minus ptzlab itself) through a ``.pth`` file.
"""
from __future__ import annotations

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def _run(cmd, **kwargs) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, timeout=600, **kwargs)
    assert proc.returncode == 0, f"{cmd}: {proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """``pip wheel --no-deps`` of a copy of the repository's package files (no build/ in the checkout)."""
    source = tmp_path_factory.mktemp("source")
    shutil.copy(REPO / "pyproject.toml", source)
    shutil.copy(REPO / "README.md", source)
    shutil.copytree(REPO / "ptzlab", source / "ptzlab", ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", out, source])
    (found,) = out.glob("ptzlab-*.whl")
    return found


def _metadata(wheel: Path) -> list[str]:
    with zipfile.ZipFile(wheel) as archive:
        name = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        return archive.read(name).decode().splitlines()


def _requirement_name(line: str) -> str:
    return re.split(r"[<>=!~;\[ ]", line.split(":", 1)[1].strip(), maxsplit=1)[0]


def test_the_wheel_declares_what_the_package_imports(wheel):
    lines = _metadata(wheel)
    runtime = {_requirement_name(l) for l in lines if l.startswith("Requires-Dist:") and "extra ==" not in l}
    assert {"torch", "numpy", "gymnasium", "pymunk", "opencv-python-headless", "matplotlib", "ipywidgets",
            "meshcat", "nbformat", "tqdm", "pillow", "scikit-image", "numba"} <= runtime
    extras = {l.split(":", 1)[1].strip() for l in lines if l.startswith("Provides-Extra:")}
    assert {"lab", "test"} <= extras
    test_deps = {_requirement_name(l) for l in lines if l.startswith("Requires-Dist:") and 'extra == "test"' in l}
    assert {"pytest", "nbval", "hypothesis"} <= test_deps
    for name in runtime | test_deps:  # each resolves to an installed distribution of this environment
        assert importlib.metadata.version(name), name


def test_every_subpackage_is_in_the_wheel(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    packages = sorted(str(p.parent.relative_to(REPO)) for p in (REPO / "ptzlab").rglob("__init__.py"))
    assert all(f"{pkg}/__init__.py" in names for pkg in packages), packages


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory, wheel) -> Path:
    """A new venv that sees this environment's packages except ptzlab, with the wheel installed into it."""
    root = tmp_path_factory.mktemp("venv")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", venv])
    python = venv / "bin" / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    shared = root / "shared-site-packages"  # this environment's site-packages, minus ptzlab's editable install
    shared.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if "ptzlab" not in entry.name.lower():
            (shared / entry.name).symlink_to(entry)
    (site / "shared.pth").write_text(f"{shared}\n")
    _run([python, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel])
    return venv


def test_the_installed_wheel_runs_a_command_outside_the_repository(fresh_venv, tmp_path):
    python = fresh_venv / "bin" / "python"
    where = _run([python, "-c", "import ptzlab; print(ptzlab.__file__)"], cwd=tmp_path).stdout.strip()
    assert Path(where).is_relative_to(fresh_venv), where  # the wheel's copy, not the checkout
    _run([python, "-m", "ptzlab", "noise", "--kind", "fractal", "--count", "3", "--size", "64", "--out", "out",
          "--no-progress"], cwd=tmp_path)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["00000.png", "00001.png", "00002.png",
                                                                    "manifest.json"]
    listed = _run([python, "-m", "pip", "list", "--format", "freeze"], cwd=tmp_path).stdout
    assert "ptzlab==0.1.0" in listed.splitlines()


def test_the_installed_wheel_caches_data_outside_site_packages(fresh_venv, tmp_path):
    python = fresh_venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PTZLAB_CACHE", "XDG_CACHE_HOME")}
    env["HOME"] = str(tmp_path)
    proc = subprocess.run([str(python), "-c", "from ptzlab.runtime import cache_dir; print(cache_dir())"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert Path(proc.stdout.strip()) == tmp_path / ".cache" / "ptzlab"
