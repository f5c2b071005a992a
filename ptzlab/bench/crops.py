"""``python -m ptzlab bench crops``: batched PTZ crop pairs at C=128 against a per-sample PIL pipeline.

Both build the same kind of pairs from the same 256 x 256 images in this process. The batched side is
:func:`ptzlab.ptz.crops.sample_pairs` (on CPU its fused Numba kernel, :mod:`ptzlab.ptz.crops_cpu`), called afresh
for every batch of 64: at C=128 that is a 25 MB tensor, which glibc's allocator recycles, whereas batches
of 128 or more come as fresh pages from the kernel on every call, and faulting them in cost more than
writing the batch (measured here). The baseline is what a straightforward per-sample
``Dataset.__getitem__`` does for each pair (boxes drawn beforehand): ``PIL.Image.crop`` the current view,
``crop`` or ``resize(box=...)`` (bilinear) the goal view, convert each to a float32 array, normalise to
[-1, 1], transpose to CHW; then stack the samples into a batch (``np.stack``, then a tensor).

Extra options after the name: ``--crop-size C`` (default 128), ``--batch-size B`` (default 64),
``--images N`` (default 256), ``--threads T`` (torch intra-op threads, which also sets the kernel's
threads), ``--backend {auto,numba,torch}`` (``torch``: the torch-operation path that GPUs use).
The record also gives pairs per CPU second for both sides, and the 1-minute load average: on a shared
machine the wall-clock figures drop with the load, the CPU-second figures much less.

For the torch path on a machine whose cores are busy with other processes, set ``OMP_WAIT_POLICY=PASSIVE``
before torch is imported: torch's OpenMP threads otherwise spin after every parallel region and steal the
core that the main thread needs (here that made the torch path 5x slower with 2 threads than with 1).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from PIL import Image

from ptzlab.base.inputs import int_in, thread_count
from ptzlab.base.runtime import budget, machine_description
from ptzlab.ptz.crops import BACKENDS, PairSampler, sample_pairs


def pil_pairs(pil_images, sampler: PairSampler, batch_size: int, generator: torch.Generator):
    """Reference pipeline: one pair at a time with PIL, then ``torch.stack``.

    Parameters
    ----------
    pil_images : list of PIL.Image (RGB), the source images
    sampler : PairSampler over the same images (used only to draw the boxes)
    batch_size : int
    generator : torch.Generator

    Returns
    -------
    x float32 (B, 6, C, C) in [-1, 1], y float32 (B, 3), as :func:`ptzlab.ptz.crops.sample_pairs`.
    """
    c = sampler.crop_size
    # the geometry is drawn for the whole batch up front (cheap), so that only the per-sample pixel
    # work is timed against the batched sampler
    geo = sampler.draw_boxes(batch_size, generator=generator)
    index, current_boxes, goal_boxes = (
        geo["index"].tolist(),
        geo["current"].tolist(),
        geo["goal"].tolist(),
    )
    resampled, labels = geo["resampled"].tolist(), geo["label"].float()
    xs = []
    for k in range(batch_size):
        image = pil_images[index[k]]
        current = image.crop(tuple(int(v) for v in current_boxes[k]))
        if resampled[k]:
            goal = image.resize((c, c), Image.BILINEAR, box=tuple(goal_boxes[k]))
        else:
            goal = image.crop(tuple(int(v) for v in goal_boxes[k]))
        views = []
        for view in (current, goal):
            arr = np.asarray(view, dtype=np.float32) / 255.0
            views.append(((arr - 0.5) / 0.5).transpose(2, 0, 1))
        xs.append(np.concatenate(views, axis=0))
    # np.stack rather than torch.stack: a torch op here opens an OpenMP region whose spinning threads,
    # on a busy 2-core machine, slowed this single-threaded loop down several times (measured)
    return torch.from_numpy(np.stack(xs)), labels


def _rate(fn, pairs_per_call: int, seconds: float) -> tuple[float, float]:
    """``(pairs per wall second, pairs per CPU second of this process)`` of ``fn()``, which makes
    ``pairs_per_call`` pairs, repeated for at least ``seconds`` of wall time.

    The CPU-second figure is less sensitive to other processes sharing the cores (with two threads it
    counts both threads' time, so it is below the wall figure on an idle machine).
    """
    fn()  # warm up (allocator, caches)
    done, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while True:
        fn()
        done += pairs_per_call
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed, done / max(time.process_time() - cpu_start, 1e-9)


def run(args) -> list[dict]:
    """Time both pipelines; returns one record ``crops`` (pairs/s, baseline = PIL pairs/s)."""
    parser = argparse.ArgumentParser(prog="python -m ptzlab bench crops")
    parser.add_argument("--crop-size", type=int_in(8, 1024), default=128)
    parser.add_argument("--batch-size", type=int_in(1, 65536), default=64)
    parser.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        help="torch intra-op threads (default: torch's)",
    )
    parser.add_argument(
        "--backend", choices=BACKENDS, default="auto", help="how CPU batches are built"
    )
    parser.add_argument("--images", type=int_in(1, 100_000), default=budget(256, 16))
    opts = parser.parse_args(getattr(args, "extra", []) or [])
    seconds = args.seconds if getattr(args, "seconds", None) is not None else budget(3.0, 0.2)
    c, batch = opts.crop_size, opts.batch_size
    if opts.threads is not None:
        torch.set_num_threads(opts.threads)
    images = np.random.default_rng(0).integers(
        0, 256, (opts.images, 2 * c, 2 * c, 3), dtype=np.uint8
    )

    generator = torch.Generator().manual_seed(0)
    if opts.backend == "auto":

        def batched_call():
            return sample_pairs(images, batch, c, generator=generator)
    else:  # what sample_pairs does, with the backend named

        def batched_call():
            return PairSampler(images, c, backend=opts.backend).sample(batch, generator=generator)

    batched, batched_cpu = _rate(batched_call, batch, seconds)

    sampler = PairSampler(images, c)
    pil_images = [Image.fromarray(img) for img in images]
    pil_batch = min(batch, 64)
    baseline, baseline_cpu = _rate(
        lambda: pil_pairs(pil_images, sampler, pil_batch, generator), pil_batch, seconds
    )
    return [
        {
            "name": "crops",
            "value": batched,
            "unit": "pairs/s",
            "baseline": baseline,
            "ratio": batched / baseline,
            "value_per_cpu_second": batched_cpu,
            "baseline_per_cpu_second": baseline_cpu,
            "backend": PairSampler(images[:1], c, backend=opts.backend).backend,
            "crop_size": c,
            "batch_size": batch,
            "threads": torch.get_num_threads(),
            "load_average_1min": round(os.getloadavg()[0], 2),
            "machine": machine_description(),
        }
    ]
