"""The render, collect and navigate benchmarks return well-formed records (speed itself is not asserted here)."""

import types

from ptzlab import bench
from ptzlab.bench import collect as bench_collect
from ptzlab.bench import navigate as bench_navigate
from ptzlab.bench import render as bench_render

KEYS = {"name", "value", "unit", "baseline", "ratio"}


def test_render_bench_records():
    records = bench_render.run(types.SimpleNamespace(seconds=0.05, extra=[]))
    assert [r["name"] for r in records] == ["render", "render/128"]
    for r in records:
        assert KEYS <= set(r) and r["unit"] == "frames/s"
        assert r["value"] > 0 and r["baseline"] > 0 and r["ratio"] == r["value"] / r["baseline"]


def test_collect_bench_records_under_the_test_flag():
    records = bench_collect.run(types.SimpleNamespace(seconds=None, extra=[]))
    names = [r["name"] for r in records]
    assert names == [
        "collect/2k",
        "collect/2k-rate",
        "collect/2k-explore",
    ]  # the test flag: D_2k, not D_60k
    assert (
        records[0]["unit"] == "s" and records[0]["transitions"] == 1960 and records[0]["value"] > 0
    )
    assert records[1]["unit"] == "transitions/s" and records[1]["baseline"] > 0
    explore = records[2]
    assert explore["unit"] == "transitions/s" and explore["value"] > 0 and explore["baseline"] > 0
    assert explore["identical"] is True  # the env-stepped walk equals the direct-physics walk


def test_navigate_bench_records_and_the_env_matches_direct_physics():
    records = bench_navigate.run(
        types.SimpleNamespace(seconds=None, extra=["--per-room", "1", "--size", "8"])
    )
    assert [r["name"] for r in records] == ["navigate/oracle", "navigate/random"]
    for r in records:
        assert KEYS <= set(r) and r["unit"] == "episodes/s" and r["episodes"] == 5
        assert r["value"] > 0 and r["ratio"] == r["value"] / r["baseline"]
        assert r["identical"] is True and r["cpu_ratio"] > 0
    assert "CPU-time ratio" in bench.format_record(records[0]) and "navigate" in bench.BENCHES


def test_best_times_runs_every_function_each_round():
    calls = []
    wall, cpu = bench.best_times([lambda: calls.append("a"), lambda: calls.append("b")], repeats=3)
    assert calls == ["a", "b"] * 3 and len(wall) == len(cpu) == 2 and min(wall + cpu) >= 0
