"""ptzlab.base.data_paths: one documented order for finding shipped data, one place commands write, a one-line
error naming the command that gets a missing file, and checks up front (before any training)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import nbformat
import pytest

from ptzlab.base import data_paths

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """ptzlab as an installed package sees it: no checkout, its own data folder, the user's cache."""
    package_data = tmp_path / "site-packages" / "ptzlab" / "_data"
    (package_data / "weights").mkdir(parents=True)
    shutil.copy(
        REPO / "assets" / "results" / "matcher_reference.json", package_data / "weights" / "x.json"
    )
    monkeypatch.setattr(data_paths, "checkout", lambda: None)
    monkeypatch.setattr(data_paths, "package_data_dir", lambda: package_data)
    monkeypatch.setenv("PTZLAB_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(data_paths.DATA_ENV, raising=False)
    return package_data


def test_in_a_checkout_the_checkout_is_searched_and_written(monkeypatch):
    monkeypatch.delenv(data_paths.DATA_ENV, raising=False)
    assert data_paths.search_roots() == [("the checkout", REPO / "assets")]
    assert data_paths.output_root() == REPO / "assets"
    assert (
        data_paths.find("weights/ptz_all_noise.pt")
        == REPO / "assets" / "weights" / "ptz_all_noise.pt"
    )
    assert data_paths.notebooks_dir() == REPO / "notebooks"


def test_the_environment_variable_comes_first_and_takes_the_writes(tmp_path, monkeypatch):
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "fig4.json").write_text('{"policies": []}')
    monkeypatch.setenv(data_paths.DATA_ENV, str(tmp_path))
    assert [label for label, _ in data_paths.search_roots()] == ["$PTZLAB_DATA", "the checkout"]
    assert data_paths.find("results/fig4.json") == tmp_path / "results" / "fig4.json"
    # a file the variable's folder lacks falls through to the checkout
    assert data_paths.find("results/table1.json") == REPO / "assets" / "results" / "table1.json"
    assert data_paths.output_root() == tmp_path
    assert data_paths.path_for("weights/ptz_new.pt") == tmp_path / "weights" / "ptz_new.pt"


def test_an_environment_variable_that_is_no_folder_is_an_error(tmp_path, monkeypatch):
    monkeypatch.setenv(data_paths.DATA_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(data_paths.DataMissing, match=r"PTZLAB_DATA=.*nowhere.* is not a folder"):
        data_paths.find("results/fig4.json")
    with pytest.raises(data_paths.DataMissing, match="is not a folder"):
        data_paths.output_root()


def test_an_installed_package_reads_its_own_data_and_writes_to_the_users_cache(installed, tmp_path):
    assert data_paths.search_roots() == [
        ("the user's data", tmp_path / "cache" / "assets"),
        ("the installed package", installed),
    ]
    assert data_paths.find("weights/x.json") == installed / "weights" / "x.json"
    assert data_paths.output_root() == tmp_path / "cache" / "assets"
    assert not data_paths.output_root().is_relative_to(installed.parent)
    # what a command wrote into the user's data wins over the package's copy
    (tmp_path / "cache" / "assets" / "weights").mkdir(parents=True)
    (tmp_path / "cache" / "assets" / "weights" / "x.json").write_text("{}")
    assert data_paths.find("weights/x.json") == tmp_path / "cache" / "assets" / "weights" / "x.json"
    assert data_paths.notebooks_dir() == installed / "notebooks"


@pytest.mark.parametrize(
    "name, command",
    [
        ("weights/ptz_fractal.pt", "python -m ptzlab table1 --rows fractal"),
        ("weights/policies/60k_lstm_15.pt", "python -m ptzlab fig4 --only 60k_lstm_15"),
        ("textures/brick.png", "python -m ptzlab.world.textures"),
        ("results/fig4.json", "python -m ptzlab fig4"),
        ("results/matcher_reference.json", "python experiments/matcher_reference.py"),
        ("paper/reference-fig4a-data-efficiency.png", "PTZLAB_DATA=<clone>/assets"),
    ],
)
def test_a_missing_file_is_one_line_naming_where_it_looked_and_the_command(
    installed, tmp_path, name, command
):
    with pytest.raises(data_paths.DataMissing) as info:
        data_paths.find(name)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{name} is missing from")
    assert str(tmp_path / "cache" / "assets") in message and str(installed) in message
    assert command in message and "PTZLAB_DATA=<clone>/assets" in message
    assert data_paths.locate(name) is None


def test_require_names_every_missing_file_at_once(installed):
    with pytest.raises(data_paths.DataMissing) as info:
        data_paths.require("weights/x.json", "weights/ptz_rooms.pt", "results/table1.json")
    message = str(info.value)
    assert "\n" not in message and message.startswith(
        "weights/ptz_rooms.pt, results/table1.json missing from"
    )
    assert "table1 --rows rooms" in message and "write it with 'python -m ptzlab table1'" in message
    assert data_paths.require("weights/x.json") == [installed / "weights" / "x.json"]


@pytest.mark.parametrize("bad", ["", "/etc/passwd", "../pyproject.toml", "weights/../../x"])
def test_data_names_stay_inside_the_data_folders(bad):
    with pytest.raises(ValueError, match="a data name is a relative path inside assets/"):
        data_paths.locate(bad)


def test_results_files_name_shipped_files_the_same_in_a_clone_and_an_installed_package(
    installed, tmp_path
):
    in_package = installed / "weights" / "x.json"
    assert data_paths.record_name(in_package) == "assets/weights/x.json"
    assert data_paths.resolve_record("assets/weights/x.json") == in_package
    assert data_paths.resolve_record(str(in_package)) == in_package
    elsewhere = tmp_path / "mine.pt"
    assert data_paths.record_name(elsewhere) == str(elsewhere)


def test_package_code_finds_data_only_through_data_paths():
    """No module but runtime and data_paths builds a path from the checkout (assets_dir, repo_root,
    ``Path(__file__)``) to find shipped data; html_site publishes a checkout's own files."""
    allowed = {"runtime.py", "data_paths.py", "html_site.py"}
    pattern = re.compile(r"\bassets_dir\(|\brepo_root\(|Path\(__file__\)|Path\(ptzlab\.__file__\)")
    offenders = []
    for path in sorted((REPO / "ptzlab").rglob("*.py")):
        if (
            path.name in allowed or path.parent.name == "exercises"
        ):  # the grader copies its own package
            continue
        offenders += [
            f"{path.relative_to(REPO)}:{n}"
            for n, line in enumerate(path.read_text().splitlines(), 1)
            if pattern.search(line)
        ]
    assert offenders == []


@pytest.mark.parametrize(
    "notebook, call, missing",
    [
        ("02_crop_prediction", "data_paths.find(", "results/matcher_reference.json"),
        ("05_policy_data_efficiency", "data_paths.require(", "weights/ptz_all_noise.pt"),
    ],
)
def test_notebooks_check_their_shipped_files_in_the_first_cells(
    notebook, call, missing, tmp_path, monkeypatch
):
    nb = nbformat.read(REPO / "notebooks" / f"{notebook}.ipynb", as_version=4)
    code = [c.source for c in nb.cells if c.cell_type == "code"]
    first = next(i for i, source in enumerate(code) if call in source)
    assert first <= 1, f"{notebook}: the data check is in code cell {first}, after work has started"
    assert not any(
        word in "\n".join(code[: first + 1]) for word in ("train_ptz(", "train_policy(", ".fit(")
    )
    monkeypatch.setattr(data_paths, "search_roots", lambda: [("an empty data folder", tmp_path)])
    with pytest.raises(data_paths.DataMissing, match=re.escape(missing)):
        exec(compile(code[first], f"{notebook} cell", "exec"), {})
