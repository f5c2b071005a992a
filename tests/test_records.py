"""No record ever lost: every writer goes through one output layer (:mod:`ptzlab.base.output_files`).

Each writer - results JSON, Table 1's markdown, plots, static HTML, data caches, PNG sets, checkpoints - is
killed with SIGKILL in the middle of a write (at the ``fsync`` of its temporary file) and run into a full
disk (a simulated ENOSPC at the same point): the old file stays intact, the partial file is removed (or by
the next write, after a kill), a full disk is one line naming the folder. Devices and fifos are refused as
outputs and never renamed over; results files are merged row by row and a corrupt one is refused before
any training; the shipped Figure 4 results and weights are replaced only on purpose; SIGINT and SIGTERM
during training save the state and say so in one line.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ptzlab import cli
from ptzlab.base import output_files
from ptzlab.base.output_files import (
    OutOfSpace,
    atomic_output,
    check_output_file,
    write_atomic,
)

REPO = Path(__file__).resolve().parent.parent
TINY = ["--crop-size", "16", "--width", "4", "--batch-size", "8", "--no-progress"]


def run_main(argv, capsys) -> tuple[int, list[str]]:
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


def no_space(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def temporaries(folder: Path) -> list[str]:
    return sorted(
        p.name
        for p in Path(folder).rglob("*")
        if p.name.endswith((".tmp", ".lock", ".partial.npy"))
    )


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ------------------------------------------------------------------------------------------- the writers
# Each writer writes ``target`` (a file name) into a folder; the first call makes the "old" file, the second
# is the one interrupted. Run in this process (full disk) and in a child process (kill -9).
WRITERS = textwrap.dedent("""
    import json, sys
    from pathlib import Path

    import numpy as np

    def results_json(folder, version):
        from ptzlab.base.output_files import write_json_atomic
        write_json_atomic(folder / "fig4.json", {"policies": [], "version": version})
        return folder / "fig4.json"

    def fig4_merge(folder, version):
        from ptzlab.paper.results import merge_fig4
        merge_fig4(folder / "fig4.json", {"name": "2k_lstm_1", "success": 0.1 * version, "ci95": [0, 1], "spl": 0.1})
        return folder / "fig4.json"

    def table1_rows(folder, version):
        from ptzlab.paper.table1 import write_results
        row = {"train": "fractal", "domain": "photos", "overlap_iou": [0.1 * version, 0.0],
               "nonoverlap_success": [0.5, 0.0]}
        write_results([row], folder)
        return folder / "table1.json"

    def table1_markdown(folder, version):
        table1_rows(folder, version)
        return folder / "table1.md"

    def plots(folder, version):
        from ptzlab.paper.plots import plot_fig4
        from ptzlab.paper.results import all_specs
        rows = [{"name": s.name, "success": 0.1 * version, "ci95": [0.0, 0.5], "spl": 0.1} for s in all_specs()]
        plot_fig4({"policies": rows}, folder)
        return folder / "fig4a_data_efficiency.png"

    def html_page(folder, version):
        from ptzlab.course.html_site import LinkedFiles
        source = folder / "src"
        source.mkdir(exist_ok=True)
        (source / "page.md").write_text(f"# Page\\n\\nversion {version}\\n")
        (folder / "site").mkdir(exist_ok=True)
        return LinkedFiles(folder / "site", root=folder).publish(source / "page.md")

    def html_index(folder, version):
        from ptzlab.course.notebook_html import index_html
        from ptzlab.base.output_files import write_atomic
        return write_atomic(folder / "index.html", index_html([{"html": Path(f"p{version}.html"), "name": f"n{version}"}],
                                                              False))

    def checkpoint(folder, version):
        import torch
        from ptzlab.base.checkpoints import save_atomic
        return save_atomic({"format": "ptzlab", "kind": "x", "w": torch.full((64,), float(version))},
                           folder / "x.pt")

    def cache_manifest(folder, version):
        from ptzlab.data import sets as datasets
        datasets.load("gaussian", 2, 16, progress=False, rebuild=version > 1)
        return datasets.cache_path("gaussian", 2, 16) / "manifest.json"

    def png_set(folder, version):
        from ptzlab.data.image_folders import write_png_folder
        write_png_folder("gaussian", 3, 16, folder / "set", seed=version, progress=False)
        return folder / "set" / "00001.png"

    def pair_set(folder, version):
        from ptzlab.data import pair_sets as pair_datasets
        from ptzlab.data.motion_pairs import MotionPairs

        def render(layouts, count, crop, seed, away, check=None):  # stands in for the raycaster: tiny pairs
            views = np.random.default_rng(version).integers(0, 256, (count, crop, crop, 3), dtype=np.uint8)
            return MotionPairs(views, views[::-1].copy(), np.full((count, 3), 0.5, np.float32),
                               np.ones(count, np.int8), np.zeros(count, np.int8))

        pair_datasets.render_motion_pairs = render
        pair_datasets.pair_set_layouts = lambda name: ([], None)
        pair_datasets._manifest = lambda *args: {"name": "rooms_motion", "version": 1, "complete": False}
        pair_datasets.load_pairs("rooms_motion", 4, 8, rebuild=version > 1)
        return pair_datasets.pair_cache_path("rooms_motion", 4, 8, 0, 0.25) / "pairs.npz"

    WRITER_NAMES = ["results_json", "fig4_merge", "table1_rows", "table1_markdown", "plots", "html_page",
                    "html_index", "checkpoint", "png_set", "cache_manifest", "pair_set"]
""")
namespace: dict = {}
exec(compile(WRITERS, "writers", "exec"), namespace)  # noqa: S102 - the writers' code, shared with the child
WRITER_NAMES = namespace["WRITER_NAMES"]

KILLER = WRITERS + textwrap.dedent("""
    import os, signal
    from ptzlab.base import output_files

    name, folder, target = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
    real = os.fsync

    def fsync(fd):  # the temporary file is written: die before it is renamed into place
        if Path(os.readlink(f"/proc/self/fd/{fd}")).name.startswith(target + "."):
            os.kill(os.getpid(), signal.SIGKILL)
        return real(fd)

    output_files.os.fsync = fsync
    globals()[name](folder, 2)
""")


def rewritten(name: str, target: Path, before: str) -> bool:
    """Whether ``target`` was written anew (a rebuilt cache's manifest may equal the old one byte for byte:
    then its set must be whole)."""
    if name == "cache_manifest":
        from ptzlab.data import sets as datasets

        return datasets.read_manifest(target.parent) is not None
    if (
        name == "pair_set"
    ):  # the set vouched for by its manifest (the stand-in renders the same pairs)
        return json.loads((target.parent / "manifest.json").read_text())["complete"] is True
    return digest(target) != before


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PTZLAB_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.mark.parametrize("name", WRITER_NAMES)
def test_a_writer_killed_mid_write_leaves_the_old_file_and_the_next_write_cleans_up(
    name, tmp_path, cache
):
    out = tmp_path / "out"
    out.mkdir()
    target = namespace[name](out, 1)
    before = digest(target)
    proc = subprocess.run(
        [sys.executable, "-c", KILLER, name, str(out), target.name],
        cwd=REPO,
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PTZLAB_CACHE": str(cache)},
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert digest(target) == before  # the old file, whole
    left = [
        p
        for p in target.parent.iterdir()
        if p.name.startswith(target.name + ".") and p.name.endswith(".tmp")
    ]
    assert len(left) == 1  # the killed writer's partial file, named with its process id ...
    namespace[name](out, 3)
    assert not left[0].exists()  # ... removed by the next write, which writes the file anew
    assert rewritten(name, target, before) and temporaries(target.parent) == []


@pytest.mark.parametrize("name", WRITER_NAMES)
def test_a_writer_on_a_full_disk_stops_in_one_line_and_keeps_the_old_file(
    name, tmp_path, cache, monkeypatch
):
    out = tmp_path / "out"
    out.mkdir()
    target = namespace[name](out, 1)
    before = digest(target)
    real = os.fsync

    def fsync(fd):
        if Path(os.readlink(f"/proc/self/fd/{fd}")).name.startswith(target.name + "."):
            no_space()
        return real(fd)

    monkeypatch.setattr(output_files.os, "fsync", fsync)
    with pytest.raises(OutOfSpace) as err:
        namespace[name](out, 2)
    assert str(err.value).startswith(
        f"no space left in folder {str(target.parent)!r}: "
    ) and "\n" not in str(err.value)
    if name == "cache_manifest":  # no images file is left that its manifest does not vouch for
        assert not (target.parent / "images.npy").exists()
    assert digest(target) == before
    assert temporaries(out) == [] and temporaries(cache) == []
    monkeypatch.undo()
    monkeypatch.setenv("PTZLAB_CACHE", str(cache))
    namespace[name](out, 2)  # the rerun, once space is back, works
    assert rewritten(name, target, before)


def test_a_results_file_with_nan_is_refused_before_it_is_written(tmp_path):
    from ptzlab.base.output_files import write_json_atomic

    write_json_atomic(tmp_path / "r.json", {"rows": []})
    with pytest.raises(ValueError, match="NaN or infinity is not JSON"):
        write_json_atomic(tmp_path / "r.json", {"rows": [float("nan")]})
    assert json.loads((tmp_path / "r.json").read_text()) == {"rows": []}


# ----------------------------------------------------------------------------------------- regular files only
@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe"
    os.mkfifo(path)
    return path


@pytest.fixture
def device(tmp_path):
    """A character device of the test's own (the /dev/full kind, 1:7), so that a writer that renames over
    devices can never replace the machine's; skipped where device nodes cannot be made (not root)."""
    path = tmp_path / "full"
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 7))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here ({exc})")
    return path


def test_the_output_layer_refuses_a_device_or_fifo_and_never_renames_over_it(fifo, device):
    for path in (fifo, device):
        with pytest.raises(output_files.InputError, match="not a regular file"):
            check_output_file(path)
        with (
            pytest.raises(output_files.InputError, match="not a regular file"),
            atomic_output(path),
        ):
            pytest.fail("the block ran")
        with pytest.raises(output_files.InputError, match="not a regular file"):
            write_atomic(path, "x")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and stat.S_ISCHR(os.stat(device).st_mode)
    assert temporaries(fifo.parent) == []


def test_a_fifo_put_in_place_during_the_write_is_not_replaced(tmp_path):
    path = tmp_path / "r.json"
    with pytest.raises(output_files.InputError, match="is a fifo"), atomic_output(path) as tmp:
        tmp.write_text("{}")
        os.mkfifo(path)
    assert stat.S_ISFIFO(os.stat(path).st_mode) and temporaries(tmp_path) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--images", "{images}", "--steps", "1", *TINY, "--out", "{out}"],
        [
            "train",
            "--images",
            "{images}",
            "--steps",
            "1",
            *TINY,
            "--out",
            "{tmp}/e.pt",
            "--checkpoint",
            "{out}",
        ],
        ["fig4", "--results", "{out}"],
    ],
)
@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_device_or_fifo_as_out_is_one_line_and_stays_what_it_was(
    argv, kind, fifo, tmp_path, capsys, request
):
    images = tmp_path / "images.npy"
    np.save(images, np.zeros((4, 32, 32, 3), np.uint8))
    out = fifo if kind == "fifo" else request.getfixturevalue("device")
    mode = os.stat(out).st_mode
    code, err = run_main([a.format(images=images, out=out, tmp=tmp_path) for a in argv], capsys)
    assert code == 2 and len(err) == 1 and "not a regular file" in err[0], err
    assert os.stat(out).st_mode == mode  # not replaced, its mode unchanged


# ------------------------------------------------------------------------------------------- results files
def table1_row(train: str, domain: str = "photos", iou: float = 0.5) -> dict:
    return {
        "train": train,
        "domain": domain,
        "overlap_iou": [iou, 0.0],
        "nonoverlap_success": [0.5, 0.0],
    }


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "is not valid JSON"),
        (
            json.dumps(
                {
                    "rows": [
                        {
                            "train": "fractal",
                            "overlap_iou": [0.5, 0],
                            "nonoverlap_success": [0.5, 0],
                        }
                    ]
                }
            ),
            "lacks the keys ['domain']",
        ),
        (
            '{"rows": [{"train": "fractal", "domain": "photos", "overlap_iou": [NaN, 0], "nonoverlap_success": [0.5, 0]}]}',
            "overlap_iou",
        ),
        (json.dumps({"runs": []}), "list 'rows'"),
    ],
)
def test_a_corrupt_table1_file_is_refused_before_any_training(
    content, message, tmp_path, monkeypatch, capsys
):
    from ptzlab.paper import table1

    monkeypatch.setattr(
        table1, "train_row", lambda *a, **k: pytest.fail("trained before the check")
    )
    monkeypatch.setattr(
        table1, "load_encoder", lambda *a, **k: pytest.fail("evaluated before the check")
    )
    (tmp_path / "table1.json").write_text(content)
    code, err = run_main(
        ["table1", "--rows", "fractal", "--out-dir", tmp_path, "--weights-dir", tmp_path], capsys
    )
    assert (
        code == 2
        and len(err) == 1
        and str(tmp_path / "table1.json") in err[0]
        and message in err[0]
    ), err
    assert (tmp_path / "table1.json").read_text() == content  # nothing dropped


def test_table1_runs_with_different_caches_sharing_one_out_dir_keep_every_row(tmp_path):
    script = textwrap.dedent("""
        import sys
        from pathlib import Path
        from ptzlab.paper.table1 import write_results
        out, tag = Path(sys.argv[1]), sys.argv[2]
        for i in range(25):
            write_results([{"train": f"{tag}{i}", "domain": "photos", "overlap_iou": [0.5, 0.0],
                            "nonoverlap_success": [0.5, 0.0]}], out)
    """)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(tmp_path / "out"), tag],
            cwd=REPO,
            env={**os.environ, "PTZLAB_CACHE": str(tmp_path / f"cache_{tag}")},
        )
        for tag in ("a", "b")
    ]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    rows = json.loads((tmp_path / "out" / "table1.json").read_text())["rows"]
    assert sorted(r["train"] for r in rows) == sorted(f"{t}{i}" for t in "ab" for i in range(25))
    assert (
        not (tmp_path / "cache_a" / "table1.lock").exists() and temporaries(tmp_path / "out") == []
    )


def test_table1_merges_row_by_row(tmp_path):
    from ptzlab.paper.table1 import write_results

    write_results([table1_row("fractal"), table1_row("fractal", "rooms")], tmp_path)
    write_results([table1_row("perlin"), table1_row("fractal", iou=0.9)], tmp_path)
    rows = {
        (r["train"], r["domain"]): r
        for r in json.loads((tmp_path / "table1.json").read_text())["rows"]
    }
    assert set(rows) == {("fractal", "photos"), ("fractal", "rooms"), ("perlin", "photos")}
    assert rows[("fractal", "photos")]["overlap_iou"][0] == 0.9


@pytest.mark.parametrize(
    "record, key",
    [
        ({"name": "2k_lstm_1", "ci95": [0, 1], "spl": 0.1}, "'success'"),
        ({"name": "2k_lstm_1", "success": 0.5, "spl": 0.1}, "'ci95'"),
        ({"success": 0.5, "ci95": [0, 1], "spl": 0.1}, "'name'"),
        ({"name": "2k_lstm_1", "success": float("nan"), "ci95": [0, 1], "spl": 0.1}, "'success'"),
    ],
)
def test_fig4_results_with_a_missing_key_are_named_in_one_line(
    record, key, tmp_path, capsys, monkeypatch
):
    from ptzlab.paper.fig4 import driver as fig4

    monkeypatch.setattr(fig4, "run_fig4", lambda *a, **k: pytest.fail("ran before the check"))
    path = tmp_path / "fig4.json"
    path.write_text(json.dumps({"policies": [record]}))
    for argv in (["fig4", "--plot-only", "--results", path], ["fig4", "--results", path]):
        code, err = run_main(argv, capsys)
        assert code == 2 and len(err) == 1 and str(path) in err[0] and key in err[0], err
    assert not list(tmp_path.glob("*.png"))


def test_fig4_plot_only_of_a_missing_file_is_an_error(tmp_path, capsys):
    code, err = run_main(["fig4", "--plot-only", "--results", tmp_path / "missing.json"], capsys)
    assert code == 2 and len(err) == 1 and "missing.json" in err[0] and "does not exist" in err[0]


# ---------------------------------------------------------------------------------- shipped Figure 4 records
def tree_digest(folder: Path) -> dict:
    return {p.name: digest(p) for p in sorted(Path(folder).iterdir()) if p.is_file()}


@pytest.fixture
def shipped():
    from ptzlab.paper.fig4.driver import shipped_policies_dir
    from ptzlab.paper.results import default_fig4_path

    results, policies = default_fig4_path(), shipped_policies_dir()
    before = (digest(results), tree_digest(policies), tree_digest(results.parent))
    yield results, policies
    assert (digest(results), tree_digest(policies), tree_digest(results.parent)) == before


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--only", "2k_ptz_lstm_1", "--episodes-per-room", "1"],
            "--out-dir DIR and --policies-dir DIR",
        ),
        (
            ["--only", ""],
            "--out-dir DIR and --policies-dir DIR",
        ),  # the test flag (conftest): test budgets
        (
            [
                "--only",
                "2k_ptz_lstm_1",
                "--results",
                "{tmp}/fig4.json",
                "--policies-dir",
                "{shipped}",
            ],
            "--policies-dir",
        ),
    ],
)
def test_fig4_runs_at_other_settings_never_touch_the_shipped_records(
    argv, message, shipped, tmp_path, capsys, monkeypatch
):
    from ptzlab.paper.fig4 import driver as fig4

    monkeypatch.setattr(fig4, "train_row", lambda *a, **k: pytest.fail("trained"))
    argv = [a.format(tmp=tmp_path, shipped=shipped[1]) for a in argv]
    code, err = run_main(["fig4", *argv], capsys)
    assert code == 2 and len(err) == 1 and "shipped" in err[0] and message in err[0], err


def test_fig4_replaces_the_shipped_records_only_on_purpose(monkeypatch, shipped):
    from ptzlab.paper.fig4 import driver as fig4

    monkeypatch.delenv("PTZLAB_TEST")
    with pytest.raises(output_files.InputError, match="pass --replace-shipped"):
        fig4.check_shipped_targets(*fig4.output_paths(), replace_shipped=False)
    fig4.check_shipped_targets(*fig4.output_paths(), replace_shipped=True)  # on purpose: allowed
    with pytest.raises(
        output_files.InputError, match="--episodes-per-room 1 would write the shipped"
    ):
        fig4.check_shipped_targets(
            *fig4.output_paths(), replace_shipped=True, settings="--episodes-per-room 1"
        )


def test_a_small_fig4_run_beside_the_shipped_results_writes_its_own_folder(tmp_path, shipped):
    from test_fig4 import SIZE, tiny_exploration

    from ptzlab.paper.fig4 import driver as fig4
    from ptzlab.ptz.models import PTZEncoder, save_encoder

    save_encoder(PTZEncoder(width=4, crop_size=SIZE), tmp_path / "enc" / "ptz_all_noise.pt")
    data = tiny_exploration()
    budget = fig4.Fig4Budget(
        ptz_epochs=1,
        ptz_batch=8,
        e2e_width=2,
        e2e_samples=32,
        e2e_epochs=1,
        e2e_pairs_per_batch=16,
        episodes_per_room=1,
        val_samples=16,
    )
    out = fig4.run_fig4(
        only=["2k_ptz_lstm_1"],
        results_path=tmp_path / "mine" / "fig4.json",
        encoders_dir=tmp_path / "enc",
        work_dir=tmp_path / "work",
        budget_override=budget,
        load_data=lambda name: data,
        progress=False,
        log=lambda m: None,
    )
    assert [r["name"] for r in out["policies"]] == ["2k_ptz_lstm_1"]
    assert (
        tmp_path / "mine" / "policies" / "2k_ptz_lstm_1.pt"
    ).is_file()  # its own policies folder


# ------------------------------------------------------------------------------------------ data caches
def test_a_cached_array_of_another_shape_or_dtype_under_its_manifest_is_built_again(cache):
    from ptzlab.data import sets as datasets

    good = datasets.load("gaussian", 3, 16, progress=False)
    folder = datasets.cache_path("gaussian", 3, 16)
    for bad in (np.zeros((3, 8, 8, 3), np.uint8), np.zeros((3, 16, 16, 3), np.float32)):
        np.save(folder / "images.npy", bad)
        manifest = json.loads((folder / "manifest.json").read_text())
        manifest.update(
            bytes=(folder / "images.npy").stat().st_size,
            sha256=hashlib.sha256((folder / "images.npy").read_bytes()).hexdigest(),
        )
        (folder / "manifest.json").write_text(
            json.dumps(manifest)
        )  # a manifest that matches the wrong file
        again = datasets.load("gaussian", 3, 16, progress=False)
        assert again.dtype == np.uint8 and np.array_equal(again, good)


def test_a_truncated_exploration_set_is_one_line_naming_collect_force(tmp_path):
    from ptzlab.base.inputs import InputError
    from ptzlab.world import explore

    folder = explore.collect_exploration("2k", 8, root=tmp_path, progress=False)
    frames = folder / "train_frames.npy"
    with open(frames, "r+b") as fh:
        fh.truncate(frames.stat().st_size // 2)
    with pytest.raises(InputError, match="--force") as err:
        explore.load_exploration("2k", 8, root=tmp_path)
    assert "\n" not in str(err.value)


def test_a_full_disk_before_an_exploration_set_is_one_line_with_nothing_left(tmp_path, monkeypatch):
    import shutil

    from ptzlab.world import explore

    monkeypatch.setattr(
        output_files.shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(10**9, 10**9, 10**5)
    )
    with pytest.raises(OutOfSpace, match=r"collecting D_2k at 8 px needs about"):
        explore.collect_exploration("2k", 8, root=tmp_path, progress=False)
    assert [p for p in tmp_path.rglob("*") if not p.is_dir()] == []


# ------------------------------------------------------------------------------------------ interrupts
RUN_MAIN = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from ptzlab.cli import main; sys.exit(main(sys.argv[1:]))"
)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_training_saves_its_state_and_says_the_same_command_resumes(
    signum, tmp_path
):
    images = tmp_path / "images.npy"
    np.save(images, np.random.default_rng(0).integers(0, 256, (16, 32, 32, 3), dtype=np.uint8))
    out = tmp_path / "enc.pt"
    argv = [
        "train",
        "--images",
        str(images),
        "--steps",
        "100000000",
        *TINY,
        "--out",
        str(out),
        "--checkpoint-minutes",
        "0.001",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-c", RUN_MAIN, *argv],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    state = Path(str(out) + ".state")
    deadline = time.monotonic() + 240
    while not state.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)  # training has started once the first state is saved
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=240)
    lines = err.strip().splitlines()
    assert proc.returncode == 128 + signum, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(
        f"python -m ptzlab train: interrupted ({signal.Signals(signum).name}); the training "
        f"state at step "
    ) and lines[0].endswith("the same command resumes from it")
    from ptzlab.base.checkpoints import load_checkpoint

    step = int(lines[0].split("at step ")[1].split()[0])
    assert (
        load_checkpoint(state, kind="train_state")["step"] == step >= 1
    )  # the state of the moment it stopped
    assert not out.exists() and temporaries(tmp_path) == []


def test_an_interrupted_noise_set_is_never_marked_complete(tmp_path, monkeypatch, capsys):
    from ptzlab.data import image_folders

    real = image_folders._write_png
    written = []

    def write_png(file, image, left):
        if len(written) == 2:
            raise KeyboardInterrupt
        written.append(file)
        return real(file, image, left)

    monkeypatch.setattr(image_folders, "_write_png", write_png)
    code, err = run_main(
        [
            "noise",
            "--kind",
            "gaussian",
            "--count",
            "5",
            "--size",
            "16",
            "--out",
            tmp_path / "set",
            "--no-progress",
        ],
        capsys,
    )
    assert (
        code == 130 and len(err) == 1 and "marked incomplete" in err[0] and "same command" in err[0]
    ), err
    assert json.loads((tmp_path / "set" / "manifest.json").read_text())["complete"] is False


def test_help_into_a_closed_pipe_is_quiet():
    for argv in (["--help"], ["fig4", "--help"]):
        read, write = os.pipe()
        os.close(read)
        proc = subprocess.run(
            [sys.executable, "-m", "ptzlab", *argv],
            stdout=write,
            stderr=subprocess.PIPE,
            check=False,
            text=True,
            cwd=REPO,
            timeout=120,
        )
        os.close(write)
        assert "BrokenPipeError" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


# ------------------------------------------------------------------------------------------ a real tmpfs
@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB tmpfs (needs root and a mount-permitting container; skipped otherwise)."""
    import shutil

    disk = tmp_path / "disk"
    disk.mkdir()
    proc = (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)],
            capture_output=True,
            text=True,
            check=False,
        )
        if shutil.which("mount")
        else None
    )
    if proc is None or proc.returncode != 0:
        pytest.skip(
            f"cannot mount a tmpfs here ({proc.stderr.strip() if proc else 'no mount command'})"
        )
    yield disk
    subprocess.run(["umount", str(disk)], check=False)


def test_results_on_a_real_full_disk_keep_the_old_file_and_work_once_space_is_back(
    small_disk, capsys
):
    from ptzlab.paper.table1 import write_results

    write_results([table1_row("fractal")], small_disk)
    before = digest(small_disk / "table1.json")
    filler = small_disk / "filler"
    with open(filler, "wb", buffering=0) as fh:  # the disk full
        try:
            while True:
                fh.write(b"\0" * 4096)
        except OSError:
            pass
    rows = [table1_row(f"row{i}") for i in range(400)]  # about 60 kB of JSON: more than is left
    with pytest.raises(
        OutOfSpace, match=f"no space left in folder {str(small_disk)!r}: writing table1.json"
    ):
        write_results(rows, small_disk)
    assert digest(small_disk / "table1.json") == before and temporaries(small_disk) == []
    filler.unlink()
    write_results(rows, small_disk)
    assert len(json.loads((small_disk / "table1.json").read_text())["rows"]) == 401


def test_a_link_planted_at_a_lock_name_is_refused_and_its_target_untouched(tmp_path):
    from ptzlab.base.inputs import InputError
    from ptzlab.base.output_files import lock_path, output_lock

    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    os.chmod(target, 0o644)
    out = tmp_path / "results.json"
    os.symlink(target, lock_path(out))
    with pytest.raises(InputError, match="it is a link"):
        with output_lock(out):
            pass
    assert target.read_text() == "keep me" and target.stat().st_mode & 0o777 == 0o644
