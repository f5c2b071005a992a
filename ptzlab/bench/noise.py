"""``python -m ptzlab bench noise``: batched Perlin/fractal generation against a per-image reference.

Both sides make the paper's images, 256×256 RGB: Perlin with periods drawn from {2, 4, 8}, fractal with
periods {2, 4, 8} and 1-5 octaves, each image clipped or min-max normalised 50/50. The reference is the
straightforward generator the paper used (perlin-numpy's ``generate_perlin_noise_2d`` /
``generate_fractal_noise_2d``), one image and one channel at a time, run in the same process and so
under the same machine load. Records: ``noise/fractal`` and ``noise/perlin`` in images/s, with the
reference's figure as ``baseline`` and ``ratio = value / baseline``.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ptzlab.base.runtime import machine_description
from ptzlab.noise import fields as noise

SIZE = 256
BATCH = 64
DEFAULT_SECONDS = 5.0


def reference_image(kind: str, size: int, rng: np.random.Generator) -> np.ndarray:
    """One paper-style image made the straightforward way: uint8 (size, size, 3).

    Parameters
    ----------
    kind : 'perlin' or 'fractal'
    size : int, divisible by 128 (periods up to 8 at 5 octaves)
    rng : numpy Generator (draws the settings and the gradients)
    """
    from perlin_numpy import generate_fractal_noise_2d, generate_perlin_noise_2d

    period = int(rng.choice([2, 4, 8]))
    clip = bool(rng.integers(2))
    if kind == "perlin":
        channels = [
            generate_perlin_noise_2d((size, size), (period, period), rng=rng) for _ in range(3)
        ]
    elif kind == "fractal":
        octaves = int(rng.integers(1, 6))
        channels = [
            generate_fractal_noise_2d((size, size), (period, period), octaves, rng=rng)
            for _ in range(3)
        ]
    else:
        raise ValueError(f"reference kind must be 'perlin' or 'fractal', got {kind!r}")
    field = np.stack(channels, axis=2)
    if clip:
        field = field.clip(0, 1)
    else:
        field = (field - field.min()) / max(np.ptp(field), 1e-12)
    return (field * 255).astype(np.uint8)


def _rate(
    make_batch, batch: int, seconds: float, minimum_calls: int = 1
) -> tuple[float, float, int]:
    """Call ``make_batch`` until ``seconds`` have passed (at least ``minimum_calls``).

    Returns (images per wall second, images per CPU second of this process, images). On a shared machine
    the CPU-second figure shows what the code does when it has the cores to itself.
    """
    calls, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while calls < minimum_calls or time.perf_counter() - start < seconds:
        make_batch(calls)
        calls += 1
    wall, cpu = time.perf_counter() - start, max(time.process_time() - cpu_start, 1e-9)
    return calls * batch / wall, calls * batch / cpu, calls * batch


def measure(
    kind: str, seconds: float = DEFAULT_SECONDS, size: int = SIZE, batch: int = BATCH
) -> dict:
    """Time ``ptzlab.noise.fields.<kind>`` against the per-image reference; one benchmark record."""
    generator = getattr(noise, kind)
    generator(8, size, seed=12345)  # warm-up: caches, thread pools
    ours, ours_cpu, ours_images = _rate(lambda i: generator(batch, size, seed=i), batch, seconds)
    rng = np.random.default_rng(0)
    reference, reference_cpu, reference_images = _rate(
        lambda i: reference_image(kind, size, rng), 1, seconds / 2, minimum_calls=2
    )
    return {
        "name": f"noise/{kind}",
        "value": round(ours, 2),
        "unit": "images/s",
        "baseline": round(reference, 3),
        "ratio": round(ours / reference, 1),
        "size": size,
        "images": ours_images,
        "baseline_images": reference_images,
        "images_per_cpu_second": round(ours_cpu, 2),
        "baseline_images_per_cpu_second": round(reference_cpu, 3),
        "machine": machine_description(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def run(args) -> list[dict]:
    """Benchmark records for fractal and Perlin noise; ``args.seconds`` bounds each measurement."""
    seconds = DEFAULT_SECONDS if getattr(args, "seconds", None) is None else float(args.seconds)
    if not seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {seconds}")
    return [measure("fractal", seconds), measure("perlin", seconds)]
