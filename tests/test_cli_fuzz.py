"""Every subcommand, driven with values it must refuse: each is one line ``python -m ptzlab <cmd>: error: ...``
with exit status 2, before any work starts; no value ends in a traceback.

The values are the ones that broke commands before: zero, negative, NaN, infinite, 1e308 and huge counts,
text where a number belongs, bad ``--images`` files. The commands' work (training, collecting, writing
images, benchmarks) is replaced by a function that fails the test, so a value that is let through is
caught at once and the test stays fast. :func:`test_numbers_drawn_by_hypothesis` draws further values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ptzlab import cli

NOT_INT = ["nan", "inf", "1e308", "1.5", "abc", "", "0x10"]
BAD_COUNT = ["0", "-1", "1000000000000", "99999999999999999999", *NOT_INT]
BAD_SEED = ["-1", "99999999999999999999", *NOT_INT]
BAD_FLOAT = ["0", "-1", "nan", "inf", "-inf", "1e308", "abc", ""]

# subcommand -> (the rest of a valid command line, {option: bad values})
COMMANDS = {
    "noise": (
        ["--kind", "gaussian", "--count", "2", "--size", "16", "--out", "{tmp}/set"],
        {"--count": BAD_COUNT, "--size": [*BAD_COUNT, "100000"], "--seed": BAD_SEED},
    ),
    "train": (
        [
            "--images",
            "{images}",
            "--steps",
            "2",
            "--crop-size",
            "16",
            "--width",
            "4",
            "--batch-size",
            "8",
            "--out",
            "{tmp}/e.pt",
            "--no-progress",
        ],
        {
            "--steps": BAD_COUNT,
            "--minutes": BAD_FLOAT,
            "--width": [*BAD_COUNT, "1000000"],
            "--batch-size": [*BAD_COUNT, "1000000000"],
            "--crop-size": [*BAD_COUNT, "100000"],
            "--num-images": BAD_COUNT,
            "--lr": [*BAD_FLOAT, "1e30"],
            "--seed": BAD_SEED,
            "--threads": [*BAD_COUNT, "1000000"],
            "--checkpoint-minutes": BAD_FLOAT,
            "--min-zoom": [*BAD_FLOAT, "2"],
        },
    ),
    "table1": (
        ["--rows", "fractal", "--out-dir", "{tmp}", "--weights-dir", "{tmp}"],
        {
            "--minutes-per-row": BAD_FLOAT,
            "--minutes-all-noise": BAD_FLOAT,
            "--seed": BAD_SEED,
            "--num-images": BAD_COUNT,
            "--eval-images": BAD_COUNT,
            "--threads": [*BAD_COUNT, "1000000"],
            "--set": [
                "width=0",
                "width=-1",
                "width=abc",
                "batch_size=0",
                "lr=nan",
                "lr=inf",
                "lr=1e30",
                "crop_size=5",
                "nonsense=1",
                "width",
            ],
            "--tta-views": ["3", "-1", "nan"],
        },
    ),
    "collect": (["--dataset", "2k"], {"--size": ["0", "-1", "7", "100000", *NOT_INT]}),
    "fig4": (
        ["--only", "2k_ptz_lstm_1", "--out-dir", "{tmp}"],
        {
            "--episodes-per-room": BAD_COUNT,
            "--e2e-samples": BAD_COUNT,
            "--ptz-epochs": BAD_COUNT,
            "--seed": BAD_SEED,
            "--threads": [*BAD_COUNT, "1000000"],
            "--only": ["nonsense", "2k_ptz_lstm_1,x"],
        },
    ),
    "reproduce": (
        ["--stages", "noise"],
        {"--seed": BAD_SEED, "--threads": [*BAD_COUNT, "1000000"]},
    ),
    "bench": (
        ["crops"],
        {
            "--seconds": [*BAD_FLOAT, "1e9"],
            "--crop-size": BAD_COUNT,
            "--batch-size": BAD_COUNT,
            "--images": BAD_COUNT,
            "--threads": BAD_COUNT,
        },
    ),
    "notebooks": (
        ["--html", "{tmp}/site"],
        {"--timeout": [*BAD_FLOAT, "1e9"], "--only": ["no_such_notebook"]},
    ),
    "exercises": (
        ["grade", "{tmp}", "--out", "{tmp}/scores.csv"],
        {
            "--timeout": [*BAD_FLOAT, "1e9"],
            "--check-timeout": [*BAD_FLOAT, "1e9"],
            "--jobs": [*BAD_COUNT, "1000"],
        },
    ),
}
CASES = [
    (command, option, value)
    for command, (_, options) in COMMANDS.items()
    for option, values in options.items()
    for value in values
]


def fail_on_work(name):
    def work(*_args, **_kwargs):
        raise AssertionError(f"{name} started: the bad value was let through")

    return work


@pytest.fixture
def no_work(monkeypatch):
    """Replace every command's work by a failure (what must never be reached with a bad value)."""
    from ptzlab.bench import crops
    from ptzlab.course import notebook_html
    from ptzlab.data import sets as datasets
    from ptzlab.exercises import cli as exercises_cli
    from ptzlab.paper import reproduce, table1
    from ptzlab.paper.fig4 import driver as fig4
    from ptzlab.training import train
    from ptzlab.world import explore

    for module, name in (
        (train, "train_ptz"),
        (table1, "run_table1"),
        (fig4, "run_fig4"),
        (explore, "collect_exploration"),
        (reproduce, "reproduce"),
        (datasets, "build_chunk"),
        (crops, "sample_pairs"),
        (crops, "PairSampler"),
        (notebook_html, "build_html"),
        (exercises_cli, "grade"),
    ):
        monkeypatch.setattr(module, name, fail_on_work(f"{module.__name__}.{name}"))


def command_line(command: str, option: str, value: str, tmp_path) -> list[str]:
    base, _ = COMMANDS[command]
    images = tmp_path / "images.npy"
    if not images.exists():
        np.save(images, np.zeros((4, 32, 32, 3), np.uint8))
    argv = [a.format(tmp=tmp_path, images=images) for a in base]
    if option in argv:  # replace the valid value
        argv[argv.index(option) + 1] = value
    else:
        argv += [option, value]
    return [command, *argv]


def assert_one_line_error(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse's own exit (the parser's one-line error)
        code = exit_.code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, (argv, code, captured.err[-2000:])
    assert len(lines) == 1 and "Traceback" not in captured.err, (argv, captured.err[-2000:])
    assert lines[0].startswith(f"python -m ptzlab {argv[0]}") and "error" in lines[0], (argv, lines)
    return lines[0]


@pytest.mark.parametrize(
    "command, option, value", CASES, ids=[f"{c} {o} {v!r}" for c, o, v in CASES]
)
def test_a_bad_value_is_one_line_before_any_work(command, option, value, tmp_path, capsys, no_work):
    assert_one_line_error(command_line(command, option, value, tmp_path), capsys)


def test_every_subcommand_is_fuzzed():
    assert set(COMMANDS) | {"lab"} == set(cli.COMMANDS)  # lab takes no numbers


# ------------------------------------------------------------------------------------------- --images files
def _images(tmp_path, kind: str):
    path = tmp_path / f"{kind}.npy"
    if kind == "text":
        path.write_text("these are not images\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "wrong_shape":
        np.save(path, np.zeros((4, 32, 32), np.uint8))
    elif kind == "not_square":
        np.save(path, np.zeros((4, 32, 40, 3), np.uint8))
    elif kind == "too_small":
        np.save(path, np.zeros((4, 16, 16, 3), np.uint8))
    elif kind == "no_images":
        np.save(path, np.zeros((0, 32, 32, 3), np.uint8))
    elif kind == "float32":
        np.save(path, np.zeros((4, 32, 32, 3), np.float32))
    elif kind == "objects":
        np.save(path, np.array([None, 1], dtype=object), allow_pickle=True)
    elif kind == "truncated":
        np.save(path, np.zeros((4, 32, 32, 3), np.uint8))
        path.write_bytes(path.read_bytes()[:500])
    elif kind == "folder":
        path.mkdir()
    elif kind == "missing":
        pass
    elif kind == "proc":
        return "/proc/self/mem"
    return str(path)


IMAGE_KINDS = [
    "text",
    "empty",
    "wrong_shape",
    "not_square",
    "too_small",
    "no_images",
    "float32",
    "objects",
    "truncated",
    "folder",
    "missing",
    "proc",
]


@pytest.mark.parametrize("kind", IMAGE_KINDS)
def test_a_bad_images_file_is_one_line_naming_it(kind, tmp_path, capsys, no_work):
    images = _images(tmp_path, kind)
    argv = [
        "train",
        "--images",
        images,
        "--steps",
        "1",
        "--crop-size",
        "16",
        "--width",
        "4",
        "--batch-size",
        "8",
        "--out",
        str(tmp_path / "e.pt"),
        "--no-progress",
    ]
    assert "--images" in assert_one_line_error(argv, capsys)
    assert not (tmp_path / "e.pt.lock").exists()  # refused before the outputs were claimed


# ------------------------------------------------------------------------------------------- drawn values
NUMERIC = [(c, o) for c, o, v in CASES if v == "nan" and o != "--tta-views"]  # a choice: 0 is one


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    case=st.sampled_from(NUMERIC),
    number=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).filter(
            lambda x: not math.isfinite(x) or x <= 0 or abs(x) > 1e12
        ),
        st.integers(max_value=0),
        st.integers(min_value=10**13),
    ),
)
def test_numbers_drawn_by_hypothesis(case, number, tmp_path, capsys, no_work):
    command, option = case
    if option == "--seed" and isinstance(number, int) and number == 0:
        return  # seed 0 is a fine seed
    assert_one_line_error(
        command_line(
            command, option, repr(number) if isinstance(number, float) else str(number), tmp_path
        ),
        capsys,
    )
