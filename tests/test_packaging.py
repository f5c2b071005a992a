"""The package as course servers install it: a source distribution and a wheel built from the repository
(as ``python -m build`` does), the wheel installed into a fresh virtual environment, and run from a folder
outside the repository: the gymnasium environments, ``fig4 --plot-only`` and every notebook at the test
budget, with the data the wheel ships, and nothing written into the installed package.

No network: the build uses this environment's setuptools (no build isolation), and the fresh environment
(made without pip) sees this one's packages, minus ptzlab itself, through a ``.pth`` file.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import nbformat
import pytest

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow

#: the files of the repository that the source distribution is built from (MANIFEST.in picks among them)
SOURCE_FILES = (
    "pyproject.toml",
    "README.md",
    "MANIFEST.in",
    "LICENSE",
    "CITATION.cff",
    "environment.txt",
)
SOURCE_FOLDERS = ("ptzlab", "assets", "notebooks")


def _env(**extra) -> dict:
    """The environment of a user outside the repository: no PYTHONPATH, no data or cache variables."""
    drop = (
        "PYTHONPATH",
        "PYTHONHOME",
        "PTZLAB_DATA",
        "PTZLAB_CACHE",
        "XDG_CACHE_HOME",
        "VIRTUAL_ENV",
    )
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _run(cmd, check=True, timeout=600, **kwargs) -> subprocess.CompletedProcess:
    kwargs.setdefault("env", _env())
    proc = subprocess.run(
        [str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kwargs
    )
    if check:
        assert proc.returncode == 0, f"{cmd}: {proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def dists(tmp_path_factory) -> tuple[Path, Path]:
    """``(sdist, wheel)``: the source distribution of a copy of the repository's files, and the wheel
    built from that source distribution (what ``python -m build`` and PyPI installs do)."""
    source = tmp_path_factory.mktemp("source")
    for name in SOURCE_FILES:
        shutil.copy(REPO / name, source)
    for name in SOURCE_FOLDERS:
        shutil.copytree(
            REPO / name,
            source / name,
            ignore=shutil.ignore_patterns("__pycache__", "*.lock", "*.tmp"),
        )
    out = tmp_path_factory.mktemp("dist")
    build = "import sys; from setuptools import build_meta as b; print(b.build_sdist(sys.argv[1]))"
    sdist = (
        out / _run([sys.executable, "-c", build, out], cwd=source).stdout.strip().splitlines()[-1]
    )
    unpacked = tmp_path_factory.mktemp("unpacked")
    with tarfile.open(sdist) as archive:
        archive.extractall(unpacked, filter="data")
    (tree,) = unpacked.iterdir()
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-q",
            "-w",
            out,
            tree,
        ]
    )
    (wheel,) = out.glob("ptzlab-*.whl")
    return sdist, wheel


@pytest.fixture(scope="module")
def wheel(dists) -> Path:
    return dists[1]


def _wheel_names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as archive:
        return set(archive.namelist())


def _metadata(wheel: Path) -> list[str]:
    with zipfile.ZipFile(wheel) as archive:
        name = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        return archive.read(name).decode().splitlines()


def _requirement_name(line: str) -> str:
    return re.split(r"[<>=!~;\[ ]", line.split(":", 1)[1].strip(), maxsplit=1)[0]


def test_the_wheel_declares_what_the_package_imports(wheel):
    lines = _metadata(wheel)
    runtime = {
        _requirement_name(line)
        for line in lines
        if line.startswith("Requires-Dist:") and "extra ==" not in line
    }
    assert {
        "torch",
        "numpy",
        "gymnasium",
        "pymunk",
        "opencv-python-headless",
        "matplotlib",
        "ipywidgets",
        "meshcat",
        "nbformat",
        "tqdm",
        "pillow",
        "scikit-image",
        "numba",
    } <= runtime
    extras = {line.split(":", 1)[1].strip() for line in lines if line.startswith("Provides-Extra:")}
    assert {"lab", "test"} <= extras
    test_deps = {
        _requirement_name(line)
        for line in lines
        if line.startswith("Requires-Dist:") and 'extra == "test"' in line
    }
    assert {"pytest", "nbval", "hypothesis"} <= test_deps
    for name in (
        runtime | test_deps
    ):  # each resolves to an installed distribution of this environment
        assert importlib.metadata.version(name), name


def test_every_subpackage_is_in_the_wheel(wheel):
    names = _wheel_names(wheel)
    packages = sorted(
        str(p.parent.relative_to(REPO)) for p in (REPO / "ptzlab").rglob("__init__.py")
    )
    assert all(f"{pkg}/__init__.py" in names for pkg in packages), packages
    modules = {str(p.relative_to(REPO)) for p in (REPO / "ptzlab").rglob("*.py")}
    assert modules <= names, sorted(modules - names)


def _notebook_data_names() -> set[str]:
    """Every data name the notebooks pass to data_paths (find / locate / require), as written in them."""
    names = set()
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        for cell in nbformat.read(path, as_version=4).cells:
            for call in re.findall(r"data_paths\.(?:find|locate|require)\(([^)]*)\)", cell.source):
                names |= set(re.findall(r'"([a-z0-9_/]+\.[a-z]+)"', call))
    return names


def test_the_wheel_ships_the_data_the_notebooks_the_world_and_the_figures_read(dists):
    sdist, wheel = dists
    names = _wheel_names(wheel)
    data = {n[len("ptzlab/_data/") :] for n in names if n.startswith("ptzlab/_data/")}
    from ptzlab.world.textures import PHOTO_SOURCES

    needed = (
        {f"textures/{t}.png" for t in PHOTO_SOURCES}
        | _notebook_data_names()
        | {
            "results/fig4.json",
            "results/table1.json",
            "weights/README.md",
            "textures/README.md",
            "paper/reference-fig4a-data-efficiency.png",
            "paper/reference-fig4b-noise-ablation.png",
        }
    )
    assert (
        "weights/policies/2k_ptz_lstm_1.pt" in needed and "results/matcher_reference.json" in needed
    )
    assert needed <= data, sorted(needed - data)
    notebooks = {p.name for p in (REPO / "notebooks").glob("*.ipynb")}
    assert {f"notebooks/{n}" for n in notebooks} <= data
    assert all((REPO / "assets" / n).is_file() for n in data if not n.startswith("notebooks/"))
    assert (
        wheel.stat().st_size < 15 * 2**20
    )  # the notebooks' weights only: most of assets' 90 MB stay out
    with tarfile.open(
        sdist
    ) as archive:  # the sdist holds what the wheel is built from, and the licence
        members = {m.split("/", 1)[1] for m in archive.getnames() if "/" in m}
    assert {"LICENSE", "CITATION.cff", "MANIFEST.in", "pyproject.toml"} <= members
    assert {f"assets/{n}" for n in data if not n.startswith("notebooks/")} <= members


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory, wheel) -> Path:
    """A new venv (no pip of its own) that sees this environment's packages except ptzlab, with the wheel
    installed into it by this environment's pip."""
    root = tmp_path_factory.mktemp("venv")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    site = Path(
        _run(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
        ).stdout.strip()
    )
    shared = (
        root / "shared-site-packages"
    )  # this environment's site-packages, minus any ptzlab install
    shared.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if "ptzlab" not in entry.name.lower():
            (shared / entry.name).symlink_to(entry)
    (site / "shared.pth").write_text(f"{shared}\n")
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            python,
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            wheel,
        ]
    )
    return venv


def _installed_package(venv: Path) -> Path:
    (found,) = venv.glob("lib/python*/site-packages/ptzlab")
    return found


def _snapshot(folder: Path) -> dict:
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if "__pycache__" not in p.parts
    }


@pytest.fixture
def user(fresh_venv, tmp_path):
    """``(python, env, cwd)`` of a user of the installed package: a home of their own, a folder outside the
    repository, no data or cache variables; asserts afterwards that nothing was written into the package."""
    home = tmp_path / "home"
    home.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    package = _installed_package(fresh_venv)
    before = _snapshot(package)
    yield fresh_venv / "bin" / "python", _env(HOME=home, PTZLAB_TEST=1, MPLBACKEND="Agg"), work
    assert _snapshot(package) == before, "something was written into the installed package"


def test_the_installed_package_is_the_wheel_and_finds_its_own_data(user, fresh_venv):
    python, env, cwd = user
    code = (
        "import ptzlab; from ptzlab.base import data_paths as d; print(ptzlab.__file__); "
        "print(d.checkout()); print(d.find('weights/ptz_all_noise.pt')); print(d.output_root())"
    )
    where, clone, weights, out = _run([python, "-c", code], cwd=cwd, env=env).stdout.split()
    assert Path(where).is_relative_to(fresh_venv), where  # the wheel's copy, not the checkout
    assert clone == "None"
    assert (
        Path(weights) == _installed_package(fresh_venv) / "_data" / "weights" / "ptz_all_noise.pt"
    )
    assert Path(out) == Path(env["HOME"]) / ".cache" / "ptzlab" / "assets"
    listed = _run(
        [sys.executable, "-m", "pip", "--python", python, "list", "--format", "freeze"]
    ).stdout
    assert "ptzlab==0.1.0" in listed.splitlines()


def test_both_gymnasium_environments_run_from_the_installed_package(user):
    python, env, cwd = user
    code = """
import gymnasium, numpy as np
import ptzlab
for env_id in ("ptzlab/Room-v0", "ptzlab/GoalRoom-v0"):
    env = gymnasium.make(env_id)
    obs, info = env.reset(seed=0)
    total = 0
    for step in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += 1
        if terminated or truncated:
            break
    first = next(iter(obs.values())) if isinstance(obs, dict) else obs  # GoalRoom: current view first
    print(env_id, total, np.asarray(first).shape, np.asarray(first).dtype, int(np.asarray(first).std() > 0))
    env.close()
"""
    lines = _run([python, "-c", code], cwd=cwd, env=env).stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["ptzlab/Room-v0", "ptzlab/GoalRoom-v0"]
    assert all(line.split()[1] != "0" and line.split()[-1] == "1" for line in lines), (
        lines
    )  # textured views


def test_fig4_plot_only_prints_the_shipped_numbers_and_writes_to_the_users_cache(user):
    python, env, cwd = user
    proc = _run([python, "-m", "ptzlab", "fig4", "--plot-only"], cwd=cwd, env=env)
    plots = Path(env["HOME"]) / ".cache" / "ptzlab" / "assets" / "results"
    import json

    shipped = json.loads((REPO / "assets" / "results" / "fig4.json").read_text())
    # the learning curves are drawn when the shipped file holds rows trained by the success rule
    curves = any(r["name"].endswith("_long") for r in shipped["policies"])
    assert sorted(p.name for p in plots.glob("*.png")) == sorted(
        ["fig4a_data_efficiency.png", "fig4b_noise_ablation.png", "fig4c_search.png"]
        + ["fig4_e2e_learning_curves.png"] * curves
    )
    assert f"wrote {plots / 'fig4a_data_efficiency.png'}" in proc.stdout
    ptz = next(r for r in shipped["policies"] if r["name"] == "2k_ptz_lstm_1")
    row = next(line for line in proc.stdout.splitlines() if "2k" in line and "PTZ" in line.upper())
    assert f"{100 * ptz['success']:.1f}" in row or f"{100 * ptz['success']:.0f}" in row, row


def test_a_file_the_wheel_does_not_ship_is_one_line_naming_the_command(user):
    python, env, cwd = user
    code = "from ptzlab.cli import main; raise SystemExit(main(['fig4', '--plot-only', '--results', 'none.json']))"
    proc = _run([python, "-c", code], check=False, cwd=cwd, env=env)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    code = "from ptzlab.base import data_paths; data_paths.find('weights/ptz_fractal.pt')"
    proc = _run([python, "-c", code], check=False, cwd=cwd, env=env)
    last = proc.stderr.strip().splitlines()[-1]
    assert "DataMissing: weights/ptz_fractal.pt is missing from the user's data" in last
    assert "the installed package" in last and "python -m ptzlab table1 --rows fractal" in last
    # a clone's assets/ through the variable: found there
    out = _run(
        [python, "-c", code.replace("data_paths.find", "print(data_paths.find") + ")"],
        cwd=cwd,
        env={**env, "PTZLAB_DATA": str(REPO / "assets")},
    ).stdout.strip()
    assert Path(out) == REPO / "assets" / "weights" / "ptz_fractal.pt"


def test_lab_copies_the_installed_notebooks_to_a_working_folder(user):
    python, env, cwd = user
    code = "from ptzlab.course.lab import working_copy; f, c = working_copy(); print(len(c)); print(working_copy()[1])"
    copied, again = _run([python, "-c", code], cwd=cwd, env=env).stdout.strip().splitlines()
    assert copied == "5" and again == "[]"  # the second call keeps what is there
    assert sorted(p.name for p in (cwd / "ptzlab-notebooks").iterdir()) == sorted(
        p.name for p in (REPO / "notebooks").glob("*.ipynb")
    )
    command = _run([python, "-m", "ptzlab", "lab", "--print-command"], cwd=cwd, env=env).stdout
    assert "jupyter lab ptzlab-notebooks" in command


def test_every_notebook_runs_at_the_test_budget_on_the_installed_package(user, fresh_venv):
    """nbval over the wheel's own copies of the notebooks, in a folder outside the repository, with
    kernels of the fresh environment's Python (which imports the installed package)."""
    python, env, cwd = user
    shipped = _installed_package(fresh_venv) / "_data" / "notebooks"
    for nb in sorted(shipped.glob("*.ipynb")):
        shutil.copy(nb, cwd / nb.name)
    assert len(list(cwd.glob("*.ipynb"))) == 5
    proc = _run(
        [
            python,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "--nbval-lax",
            "--nbval-current-env",
            "--rootdir",
            cwd,
            *sorted(p.name for p in cwd.glob("*.ipynb")),
        ],
        check=False,
        cwd=cwd,
        env={**env, "OMP_NUM_THREADS": "1"},
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert (
        re.search(r"\b\d+ passed\b", proc.stdout) and "failed" not in proc.stdout.splitlines()[-1]
    )
