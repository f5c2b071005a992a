"""The render and collect benchmarks return well-formed records (speed itself is not asserted here)."""
import types

from ptzlab.bench import collect as bench_collect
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
    assert names == ["collect/2k", "collect/2k-rate"]  # the test flag shrinks D_60k to D_2k
    assert records[0]["unit"] == "s" and records[0]["transitions"] == 1960 and records[0]["value"] > 0
    assert records[1]["unit"] == "transitions/s" and records[1]["baseline"] > 0
