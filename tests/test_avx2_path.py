"""The AVX2 path (most laptops): a torch/oneDNN crash under channels-last, and that ptzlab never takes it.

On an AVX2-only x86 CPU, torch 2.13's oneDNN aborts (or corrupts memory) in the backward pass of a strided
1x1 convolution in the channels-last memory format (kernel ``brgconv_strided:avx2``). Any x86 machine with
AVX-512 can be made to take that path with ``ONEDNN_MAX_CPU_ISA=AVX2`` and ``ATEN_CPU_CAPABILITY=avx2``.
Each check runs in a subprocess, so a crash is a finding, not the end of the suite.
"""

from __future__ import annotations

import os
import platform
import signal
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(
    platform.machine().lower() not in ("x86_64", "amd64"),
    reason="the oneDNN/ATen ISA caps exist on x86 only",
)

AVX2_CAP = {"ONEDNN_MAX_CPU_ISA": "AVX2", "ATEN_CPU_CAPABILITY": "avx2"}

# the cut-down reproduction: torch alone, no ptzlab
RAW_REPRO = textwrap.dedent("""
    import torch, torch.nn as nn
    torch.set_num_threads(1)
    torch.manual_seed(0)
    conv = nn.Conv2d(4, 8, 1, stride=2, bias=False).to(memory_format=torch.channels_last)
    for _ in range(20):
        x = torch.randn(8, 4, 32, 32).contiguous(memory_format=torch.channels_last).requires_grad_()
        conv(x).sum().backward()
    print("completed")
""")

POLICY = "from ptzlab.base.runtime import cpu_vector_isa, use_channels_last; print(cpu_vector_isa(), use_channels_last('cpu'))"


def _run(code: str, cap: dict | None, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in AVX2_CAP}
    env.update(cap or {})
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout
    )


def _outcome(proc: subprocess.CompletedProcess) -> str:
    if proc.returncode == 0 and "completed" in proc.stdout:
        return "completed"
    if proc.returncode < 0:
        return f"killed by {signal.Signals(-proc.returncode).name}"
    return f"exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:] or ''}"


def finding_line(isa: str, outcome: str, channels_last: bool) -> str:
    """What the check prints, worded so that a crash of the probe subprocess does not read as the suite's."""
    if outcome == "completed":
        probe = (
            "a probe subprocess ran torch's channels-last strided 1x1 conv backward to completion"
        )
    else:
        probe = (
            f"a probe subprocess running torch's channels-last strided 1x1 conv backward was {outcome}"
            if outcome.startswith("killed")
            else f"a probe subprocess running torch's channels-last "
            f"strided 1x1 conv backward ended with {outcome}"
        )
        probe += " (the known torch/oneDNN bug this test looks for)"
    verdict = (
        "ptzlab uses channels-last here"
        if channels_last
        else "ptzlab avoids channels-last here, so its own runs never take that path"
    )
    return f"ISA {isa}: {probe}; {verdict}"


def test_finding_line_says_a_killed_probe_is_expected():
    line = finding_line("avx2", "killed by SIGSEGV", False)
    assert (
        "a probe subprocess" in line
        and "was killed by SIGSEGV" in line
        and "known torch/oneDNN bug" in line
    )
    assert "ptzlab avoids channels-last here" in line


def _policy(cap: dict | None) -> tuple[str, bool]:
    proc = _run(POLICY, cap)
    assert proc.returncode == 0, proc.stderr
    isa, channels_last = proc.stdout.split()
    return isa, channels_last == "True"


@pytest.mark.parametrize("cap", [AVX2_CAP, None], ids=["avx2-cap", "native"])
def test_channels_last_only_where_the_raw_kernel_survives(cap, record_property, capsys):
    """Run the raw reproduction; ptzlab may use channels-last on this ISA only if it completed."""
    isa, channels_last = _policy(cap)
    outcome = _outcome(_run(RAW_REPRO, cap))
    finding = f"ISA {isa}: torch's channels-last strided 1x1 conv backward {outcome}; ptzlab channels_last={channels_last}"
    record_property("finding", finding)
    with capsys.disabled():
        print(
            f"\n[avx2 path, a finding, not a failure] {finding_line(isa, outcome, channels_last)}"
        )
    if cap is not None:
        assert isa == "avx2" and not channels_last, finding
    if channels_last:
        assert outcome == "completed", finding


TRAIN_SCRIPT = textwrap.dedent("""
    import numpy as np, torch
    from ptzlab.noise import fields as noise
    from ptzlab.training.train import train_ptz
    torch.set_num_threads(1)
    for crop in (16, 32):
        images = noise.generate("perlin", 12, 2 * crop, seed=0)
        result = train_ptz(images, crop_size=crop, width=4, batch_size=8, max_steps=20, eval_every=10,
                           val_pairs=16, progress=False, precision="auto")
        assert result.steps == 20 and result.config.precision == "fp32", result.config
    print("completed")
""")


def test_package_training_survives_the_avx2_cap():
    """ptzlab's own training loop, one thread, the crop sizes that crashed: it completes under the cap."""
    proc = _run(TRAIN_SCRIPT, AVX2_CAP)
    assert _outcome(proc) == "completed", proc.stderr[-2000:]
