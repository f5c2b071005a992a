"""The thread policy: CPUs from affinity and cgroup quota, OMP_WAIT_POLICY set once, a user's choice wins."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from ptzlab.base.threads import WAIT_POLICY, available_cpus, cgroup_cpu_limit, configure


def _cgroup_v2(tmp_path, text):
    (tmp_path / "cpu.max").write_text(text)
    return tmp_path


def _cgroup_v1(tmp_path, quota, period=100000):
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text(f"{quota}\n")
    (tmp_path / "cpu" / "cpu.cfs_period_us").write_text(f"{period}\n")
    return tmp_path


@pytest.mark.parametrize(
    "text, limit", [("max 100000\n", None), ("150000 100000\n", 1.5), ("50000 100000", 0.5)]
)
def test_cgroup_v2_quota(tmp_path, text, limit):
    assert cgroup_cpu_limit(_cgroup_v2(tmp_path, text)) == limit


@pytest.mark.parametrize("quota, limit", [(-1, None), (200000, 2.0), (25000, 0.25)])
def test_cgroup_v1_quota(tmp_path, quota, limit):
    assert cgroup_cpu_limit(_cgroup_v1(tmp_path, quota)) == limit


def test_no_cgroup_files_means_no_limit(tmp_path):
    assert cgroup_cpu_limit(tmp_path) is None


def test_available_cpus_is_capped_by_the_quota_rounded_up(tmp_path):
    affinity = len(os.sched_getaffinity(0))
    assert available_cpus(tmp_path) == affinity
    assert (
        available_cpus(_cgroup_v2(tmp_path, "50000 100000")) == 1
    )  # half a CPU still runs one thread
    (tmp_path / "cpu.max").write_text(f"{(affinity + 3) * 100000} 100000")
    assert available_cpus(tmp_path) == affinity  # a quota above the affinity does not add CPUs


def test_configure_keeps_what_the_user_set():
    env = {"OMP_WAIT_POLICY": "ACTIVE", "OMP_NUM_THREADS": "1"}
    assert configure(env) == {"OMP_WAIT_POLICY": "ACTIVE", "threads": 1}
    env = {}
    assert configure(env)["OMP_WAIT_POLICY"] == WAIT_POLICY and env["OMP_NUM_THREADS"] == str(
        available_cpus()
    )


PROBE = textwrap.dedent("""
    import json, os, sys
    if len(sys.argv) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # as `taskset -c 0` would
    import ptzlab
    import torch
    print(json.dumps({"wait": os.environ.get("OMP_WAIT_POLICY"), "threads": torch.get_num_threads()}))
""")


@pytest.mark.parametrize("one_cpu", [False, True], ids=["all-cpus", "affinity-1"])
def test_importing_ptzlab_sets_the_policy_before_torch_starts(one_cpu):
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    argv = [sys.executable, "-c", PROBE] + (["1"] if one_cpu else [])
    out = json.loads(
        subprocess.run(argv, env=env, capture_output=True, text=True, check=True).stdout
    )
    assert out["wait"] == WAIT_POLICY
    assert out["threads"] == (1 if one_cpu else available_cpus())


def test_the_threads_bench_records_both_policies_at_the_asked_precision_and_threads():
    import types

    from ptzlab.bench import threads as bench_threads

    records = bench_threads.run(
        types.SimpleNamespace(extra=["--steps", "1", "--precision", "fp32", "--threads", "1"])
    )
    assert [r["name"] for r in records] == ["threads/alone", "threads/shared"]
    for rec, workers in zip(records, (1, 2)):
        assert rec["workers"] == workers and rec["precision"] == "fp32" and rec["threads"] == 1
        assert (
            rec["value"] > 0
            and rec["baseline"] > 0
            and rec["ratio"] == rec["value"] / rec["baseline"]
        )
