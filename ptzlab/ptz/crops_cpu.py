"""Fused CPU kernel for :mod:`ptzlab.ptz.crops`: gather, normalise and resample a batch of pairs in one pass.

On a CPU the crop-pair batch is memory-bound: at C = 128 a pair is 393 KB of float32 output, and a
pipeline of torch operations (gather uint8 crops, cast while moving channels first, scale, resample the
zoomed goals, scatter them back) walks over that memory four to six times. This kernel, compiled with
Numba, writes every output value once, straight from the uint8 source image:

* integer crops (every current view, every goal of zoom 1 or of a no-overlap pair): each source row of
  ``3 C`` bytes is converted to ``v * scale - 1`` in a contiguous (vectorised) loop, then split into the
  three channel planes;
* resampled goals (in-view pairs, side ``s = z C <= C``): output pixel ``(r, c)`` samples the continuous
  point ``(x0 + (c + 0.5) s / C, y0 + (r + 0.5) s / C)``; in pixel-index coordinates (pixel centres at
  integers) that is ``u = x - 0.5``, clamped to ``[0, W - 1]`` (replicated border), and the value is the
  bilinear blend of the four neighbouring pixels: the ``align_corners=False`` convention of
  ``torch.nn.functional.grid_sample`` that the torch path of :mod:`ptzlab.ptz.crops` uses, so both paths agree
  to float32 rounding (about 2e-5). Separable: each source row the box touches is interpolated along x
  once, then every output row blends two of those rows in a contiguous loop.

The helpers are separate compiled functions on purpose: Numba-level inlining (``inline='always'``) made
the contiguous loops scalar and the kernel 4x slower (measured). The kernel releases the GIL (``nogil``): :mod:`ptzlab.ptz.crops` splits a batch into chunks over a few Python
threads, which uses both cores without an OpenMP thread pool (whose spinning threads slow a busy shared
machine down). Compiled code is cached on disk (``cache=True``), so only the very first call on a machine
pays the compilation (a few seconds).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _copy_view(flat, row0, x0, out, b, channel0, size, scale, scratch):
    """out[b, channel0:channel0 + 3] = normalised crop of ``size`` rows from flat row ``row0``, column x0."""
    start = 3 * x0
    width = 3 * size
    for r in range(size):
        src = flat[row0 + r, start : start + width]
        for k in range(width):  # contiguous: vectorised
            scratch[k] = np.float32(src[k]) * scale - np.float32(1.0)
        red = out[b, channel0, r]
        green = out[b, channel0 + 1, r]
        blue = out[b, channel0 + 2, r]
        for c in range(size):
            red[c] = scratch[3 * c]
            green[c] = scratch[3 * c + 1]
            blue[c] = scratch[3 * c + 2]


@njit(cache=True, nogil=True)
def _resample_view(
    flat, image_row0, height, width, box, out, b, size, scale, col, wcol, planes, rows
):
    """out[b, 3:6] = bilinear size x size resampling of the continuous box (x0, y0, x1, y1).

    Separable: every source row the box touches is interpolated along x once (into ``rows``), then each
    output row blends two of those (a contiguous loop). Scratch: ``col`` int64 (size,), ``wcol`` float32
    (size,), ``planes`` float32 (3, width + 1), ``rows`` float32 (size + 2, 3, size).
    """
    x0 = box[0]
    y0 = box[1]
    step_x = (box[2] - x0) / size
    step_y = (box[3] - y0) / size
    for c in range(size):
        u = x0 + (c + 0.5) * step_x - 0.5
        u = min(max(u, 0.0), width - 1.0)
        f = int(np.floor(u))
        col[c] = f
        wcol[c] = np.float32(u - f)  # 0 where u is clamped to the last column
    lo = col[0]
    hi = min(col[size - 1] + 2, width)  # source columns lo .. hi - 1 are read
    n = hi - lo
    v_first = min(max(y0 + 0.5 * step_y - 0.5, 0.0), height - 1.0)
    v_last = min(max(y0 + (size - 0.5) * step_y - 0.5, 0.0), height - 1.0)
    row_lo = int(np.floor(v_first))
    row_hi = min(int(np.floor(v_last)) + 1, height - 1)  # source rows row_lo .. row_hi are read
    red, green, blue = planes[0], planes[1], planes[2]
    for j in range(row_lo, row_hi + 1):
        src = flat[image_row0 + j, 3 * lo : 3 * hi]
        for k in range(n):  # split the channels of the source row
            red[k] = np.float32(src[3 * k])
            green[k] = np.float32(src[3 * k + 1])
            blue[k] = np.float32(src[3 * k + 2])
        red[n] = red[n - 1]  # the right neighbour of a column clamped to the border (weight 0)
        green[n] = green[n - 1]
        blue[n] = blue[n - 1]
        for ch in range(3):
            plane = planes[ch]
            dst = rows[j - row_lo, ch]
            for c in range(size):
                k = col[c] - lo
                a = plane[k]
                dst[c] = a + wcol[c] * (plane[k + 1] - a)
    for r in range(size):
        v = y0 + (r + 0.5) * step_y - 0.5
        v = min(max(v, 0.0), height - 1.0)
        f = int(np.floor(v))
        top = f - row_lo
        bottom = min(f + 1, height - 1) - row_lo
        w = np.float32(v - f)
        for ch in range(3):
            upper = rows[top, ch]
            lower = rows[bottom, ch]
            dst = out[b, 3 + ch, r]
            for c in range(size):  # contiguous: vectorised
                a = upper[c]
                value = (a + w * (lower[c] - a)) * scale - np.float32(1.0)
                dst[c] = min(max(value, np.float32(-1.0)), np.float32(1.0))


@njit(cache=True, nogil=True)
def fill_pairs(images, index, current, goal, resampled, scale, out, start, stop):
    """Write pairs ``start .. stop - 1`` of a batch into ``out``. Lesson 2 §1.

    Parameters
    ----------
    images : uint8 (N, H, W, 3), C-contiguous
    index : int64 (B,), source image of each pair
    current : int64 (B, 2), current view's top-left pixel (x0, y0)
    goal : float64 (B, 4), goal box (x0, y0, x1, y1) in continuous pixel coordinates; integer corners
        and side C unless ``resampled``
    resampled : bool (B,), the goal needs bilinear resampling (side <= C)
    scale : float32, the normalisation factor (v * scale - 1)
    out : float32 (B, 6, C, C), C-contiguous; channels 0-2 current, 3-5 goal, in [-1, 1]
    start, stop : int, the range of pairs to fill
    """
    n, height, width, _ = images.shape
    size = out.shape[2]
    flat = images.reshape(n * height, width * 3)
    scratch = np.empty(3 * size, np.float32)
    planes = np.empty((3, width + 1), np.float32)
    rows = np.empty((size + 2, 3, size), np.float32)
    col = np.empty(size, np.int64)
    wcol = np.empty(size, np.float32)
    for b in range(start, stop):
        image_row0 = index[b] * height
        _copy_view(flat, image_row0 + current[b, 1], current[b, 0], out, b, 0, size, scale, scratch)
        if resampled[b]:
            _resample_view(
                flat,
                image_row0,
                height,
                width,
                goal[b],
                out,
                b,
                size,
                scale,
                col,
                wcol,
                planes,
                rows,
            )
        else:
            _copy_view(
                flat, image_row0 + int(goal[b, 1]), int(goal[b, 0]), out, b, 3, size, scale, scratch
            )
