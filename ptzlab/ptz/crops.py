"""PTZ crop pairs: a current view, a goal view, and the (pan, tilt, zoom) label that relates them.

This is the exact protocol of docs/protocol.md ("Crop pairs"), batched in torch. From a source image of at
least 2C x 2C pixels (RGB, uint8) every pair is drawn as follows.

* **Current view** - a C x C crop at a uniformly random *integer* position inside the image.
* **Overlap pair** (probability ``overlap_prob``, default 2/3). With probability 1/2 it is *in view*: the
  zoom ``z ~ U(0.5, 1)``, the goal crop has side ``s = z * C`` and lies wholly inside the current view,
  its top-left corner uniform (continuous) over the positions that keep it there; the goal crop is
  resampled to C x C bilinearly. Otherwise ``z = 1`` and only the goal crop's *centre* lies inside the
  current view (the goal crop stays inside the image): the goal is a C x C crop at a uniformly random
  integer position among those, copied pixel for pixel.
* **No-overlap pair** (probability ``1 - overlap_prob``): a 2C x 2C window at a uniformly random integer
  position (the whole image when it is exactly 2C x 2C) is split into its four C x C quadrants; the
  current and goal views are two different quadrants (one of the 12 ordered pairs, uniformly).
  They share no pixel. Label ``(0, 0, 0)``.

Label
    ``p`` = goal-centre x minus the current view's left edge, divided by C; ``t`` = the same for y from
    the top edge; ``z`` = goal side / C. Order pan = x, tilt = y, zoom (the paper's public code stores
    (y, x, z); we do not).

Pixel convention (what makes the label exact)
    Continuous image coordinates put pixel ``(row i, column j)`` on the unit square ``[j, j+1] x [i, i+1]``,
    so its centre is at ``(j + 0.5, i + 0.5)``. A box ``(x0, y0, x1, y1)`` is a region in these
    coordinates. Resampling a goal box of side ``s`` to C x C puts output pixel ``j`` at continuous
    ``x0 + (j + 0.5) * s / C``; its value is the bilinear interpolation of the four nearest pixel centres
    (the ``align_corners=False`` convention of ``torch.nn.functional.grid_sample``, OpenCV's
    ``INTER_LINEAR`` and PIL's bilinear upscaling), with coordinates clamped to the image's outermost
    pixel centres (replicated border). Integer boxes of side C are plain pixel copies. Resampling is
    done in float and never re-quantised to uint8.

Model input
    6 channels, current view (0-2) then goal view (3-5), each ``(v / 255 - 0.5) / 0.5`` in [-1, 1].

Use :func:`sample_pairs` for one batch, or :class:`PairSampler` to hold the images as a torch tensor (on
any device) and draw many batches without converting them again.

Two ways to build a batch, same pairs for the same generator: on CPU a fused Numba kernel
(:mod:`ptzlab.ptz.crops_cpu`) writes each output value once straight from the uint8 images; on a GPU (or with
``PairSampler(..., backend='torch')``) torch operations do it: gather the integer crops, cast them
channels-first, scale, and resample the in-view goals with one ``grid_sample`` call. The geometry
(:meth:`PairSampler.draw_boxes`) is shared, so labels are identical and pixels agree to float32 rounding.
"""

from __future__ import annotations

import numbers
import os
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
import torch.nn.functional as F

__all__ = [
    "PairSampler",
    "sample_pairs",
    "normalize_views",
    "pair_input",
    "views_to_input",
    "pairs_to_input",
    "views_to_uint8",
    "DEFAULT_OVERLAP_PROB",
    "MIN_GOAL_PIXELS",
    "check_min_zoom",
]

DEFAULT_OVERLAP_PROB = 2.0 / 3.0
DEFAULT_MIN_ZOOM = (
    0.5  # the protocol's in-view zoom z ~ U(0.5, 1); lower only for the wide-zoom variant
)
MIN_GOAL_PIXELS = 4  # in-view goal crops are at least this many pixels wide: min_zoom * C >= 4
DEFAULT_IN_VIEW_PROB = (
    0.5  # the protocol's share of in-view pairs among the overlap pairs (the rest: z = 1)
)

# The 12 ordered pairs (current quadrant, goal quadrant) of distinct quadrants; quadrant q sits at
# column offset (q % 2) * C and row offset (q // 2) * C inside the 2C x 2C window.
_QUADRANT_PAIRS_NP = np.array(
    [(a, b) for a in range(4) for b in range(4) if a != b], dtype=np.int64
)

# Number of uniform draws per pair; fixed so that the generator advances by the same amount whatever
# the outcomes (same seed -> same pairs, and batches drawn in sequence stay reproducible).
_DRAWS_PER_PAIR = 8

# float32 just below 1 / 127.5 (see _scale_to_unit_range_)
_UNIT_SCALE = float(np.nextafter(np.float32(1 / 127.5), np.float32(0)))


# --------------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------------
def _as_image_tensor(images, device=None) -> torch.Tensor:
    """Validate ``images`` (uint8 (N, H, W, 3), numpy or torch) and return it as a torch tensor."""
    if isinstance(images, np.ndarray):
        if images.dtype != np.uint8:
            raise ValueError(f"images must have dtype uint8, got {images.dtype}")
        array = np.ascontiguousarray(images)
        if not array.flags.writeable:  # e.g. a read-only memory map; ptzlab never writes to images
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                tensor = torch.from_numpy(array)
        else:
            tensor = torch.from_numpy(array)
    elif isinstance(images, torch.Tensor):
        if images.dtype != torch.uint8:
            raise ValueError(f"images must have dtype uint8, got {images.dtype}")
        tensor = images
    else:
        raise ValueError(
            f"images must be a uint8 numpy array or torch tensor, got {type(images).__name__}"
        )
    if tensor.ndim != 4 or tensor.shape[-1] != 3:
        raise ValueError(f"images must have shape (N, H, W, 3) (RGB), got {tuple(tensor.shape)}")
    if tensor.shape[0] < 1:
        raise ValueError("images must hold at least one image, got N = 0")
    if device is not None:
        tensor = tensor.to(device)
    return tensor.contiguous()


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_crop_floor(crop_size: int) -> None:
    """ValueError unless the crop side C is at least ``MIN_GOAL_PIXELS`` (4 px, the smallest goal crop;
    images are then at least 2C = 8 px). Lesson 2 §1."""
    if crop_size < MIN_GOAL_PIXELS:
        raise ValueError(
            f"crop_size {crop_size} is too small: crops must be at least {MIN_GOAL_PIXELS} px wide "
            f"(the smallest goal crop; {2 * MIN_GOAL_PIXELS} px at the protocol's min_zoom 0.5), "
            f"from images of at least {2 * MIN_GOAL_PIXELS} px"
        )


def check_min_zoom(min_zoom, crop_size: int | None = None) -> float:
    """``min_zoom`` as a float, or ValueError unless it is a number with ``0 < min_zoom <= 1`` and, when
    ``crop_size`` C is given, ``min_zoom * C >= MIN_GOAL_PIXELS`` (the smallest goal crop, 4 px: a goal
    box smaller than that, stretched to C x C, shows next to nothing of the scene). Lesson 2 §1."""
    if (
        isinstance(min_zoom, bool)
        or not isinstance(min_zoom, numbers.Real)
        or not 0.0 < float(min_zoom) <= 1.0
    ):
        raise ValueError(f"min_zoom must be a number in (0, 1], got {min_zoom!r}")
    if crop_size is not None:
        check_crop_floor(crop_size)
    if crop_size is not None and float(min_zoom) * crop_size < MIN_GOAL_PIXELS:
        raise ValueError(
            f"min_zoom={min_zoom!r} at crop size {crop_size} gives goal crops of "
            f"{float(min_zoom) * crop_size:.3g} px; min_zoom * crop_size must be >= {MIN_GOAL_PIXELS} px, "
            f"i.e. min_zoom in [{MIN_GOAL_PIXELS / crop_size:.4g}, 1]"
        )
    return float(min_zoom)


def check_prob(name: str, value) -> float:
    """``value`` as a float, or ValueError naming ``name`` unless it is a number in [0, 1] (NaN rejected).

    Lesson 2 §1.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    value = float(value)
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must lie in [0, 1], got {value}")
    return value


# --------------------------------------------------------------------------------------------------
# views <-> model input
# --------------------------------------------------------------------------------------------------
def _scale_to_unit_range_(values: torch.Tensor) -> torch.Tensor:
    """In place: float pixel values v in 0..255 -> v / 127.5 - 1 = (v / 255 - 0.5) / 0.5, in [-1, 1].

    One pass over memory (``-1 + alpha * v``), about twice as fast as ``mul_`` then ``sub_``. ``alpha`` is
    the float32 just below 1/127.5, so that a fused multiply-add never leaves [-1, 1]; the error against
    the exact value is at most 1.2e-7 (0 maps to -1 exactly, 255 to 1 - 1.2e-7).
    """
    minus_one = torch.full((), -1.0, dtype=values.dtype, device=values.device)
    return torch.add(minus_one, values, alpha=_UNIT_SCALE, out=values)


def normalize_views(views) -> torch.Tensor:
    """uint8 RGB views to the model's input scale. Lesson 2 §1.

    Parameters
    ----------
    views : uint8 array or tensor, shape (N, H, W, 3)
        numpy or torch (a tensor stays on its device).

    Returns
    -------
    torch.Tensor, float32, shape (N, 3, H, W), values ``(v / 255 - 0.5) / 0.5`` in [-1, 1].
    """
    tensor = _as_image_tensor(views)
    out = torch.empty(tensor.shape[0], 3, tensor.shape[1], tensor.shape[2], device=tensor.device)
    out.copy_(tensor.permute(0, 3, 1, 2))
    return _scale_to_unit_range_(out)


def views_to_input(views, crop_size: int, device=None) -> torch.Tensor:
    """uint8 RGB views (N, C, C, 3) -> float32 (N, 3, C, C) in [-1, 1], i.e. ``v / 127.5 - 1``: the input
    scaling of the navigation policies and of the encoder on rendered or recorded frames.

    The arithmetic is ``div_(127.5)`` then ``sub_(1.0)``, the one every shipped policy was trained and
    evaluated with; it differs from :func:`normalize_views` (one fused ``-1 + alpha * v``, the crop
    sampler's) by one float32 ulp for 192 of the 256 byte values, so the two stay separate to keep every
    result bit for bit. The views move to ``device`` (torch) first, so that training batches are
    converted where the network runs.

    Raises
    ------
    ValueError
        for a non-uint8 array, a shape other than (N, C, C, 3) or a side other than ``crop_size``.

    Lesson 5 §2.
    """
    t = torch.as_tensor(np.ascontiguousarray(views) if isinstance(views, np.ndarray) else views)
    if t.dtype != torch.uint8:
        raise ValueError(f"views must be uint8 RGB, got dtype {t.dtype}")
    if t.ndim != 4 or t.shape[-1] != 3 or t.shape[1] != t.shape[2]:
        raise ValueError(f"views must have shape (N, S, S, 3), got {tuple(t.shape)}")
    if t.shape[1] != crop_size:
        raise ValueError(
            f"views are {t.shape[1]}x{t.shape[2]} but the policy expects {crop_size}x{crop_size} "
            "(render the env at the encoder's crop size)"
        )
    if device is not None:
        t = t.to(device, non_blocking=True)
    return t.permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)


def pairs_to_input(current, goal, crop_size: int, device=None) -> torch.Tensor:
    """The encoder's 6-channel input float32 (N, 6, C, C) in [-1, 1] for uint8 views ``current`` and
    ``goal`` (N, C, C, 3): channels 0-2 current, 3-5 goal, each scaled by :func:`views_to_input`.

    Lesson 5 §7.
    """
    return torch.cat(
        [views_to_input(current, crop_size, device), views_to_input(goal, crop_size, device)], 1
    )


def views_to_uint8(views) -> np.ndarray:
    """Inverse of :func:`normalize_views`, for plotting. Lesson 2 §1.

    Parameters
    ----------
    views : float array or tensor, shape (N, 3, H, W) or (3, H, W), values in [-1, 1]

    Returns
    -------
    numpy uint8, shape (N, H, W, 3) or (H, W, 3) (rounded, clipped to 0..255).
    """
    tensor = torch.as_tensor(views).detach().to("cpu", torch.float32)
    if tensor.ndim not in (3, 4) or tensor.shape[-3] != 3:
        raise ValueError(
            f"views must have shape (N, 3, H, W) or (3, H, W), got {tuple(tensor.shape)}"
        )
    pixels = ((tensor + 1.0) * 127.5).round_().clamp_(0, 255).to(torch.uint8)
    return pixels.movedim(-3, -1).numpy()


def _as_normalized(views, name: str) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> normalize_views; float (N, 3, H, W) in [-1, 1] -> float32 as is."""
    if isinstance(views, np.ndarray):
        views = torch.from_numpy(views)
    if not isinstance(views, torch.Tensor):
        raise ValueError(
            f"{name} must be a numpy array or torch tensor, got {type(views).__name__}"
        )
    if views.dtype == torch.uint8:
        return normalize_views(views)
    if not views.is_floating_point():
        raise ValueError(
            f"{name} must be uint8 (N, H, W, 3) or float (N, 3, H, W), got dtype {views.dtype}"
        )
    if views.ndim != 4 or views.shape[1] != 3:
        raise ValueError(f"float {name} must have shape (N, 3, H, W), got {tuple(views.shape)}")
    return views.to(torch.float32)


def pair_input(current, goal) -> torch.Tensor:
    """Stack a current view and a goal view into the 6-channel model input. Lesson 2 §5.

    Parameters
    ----------
    current, goal : uint8 (N, C, C, 3) or float (N, 3, C, C) in [-1, 1], numpy or torch
        Views made elsewhere (room renders, navigation frames). uint8 views are normalised with
        :func:`normalize_views`; float views are taken as already normalised.

    Returns
    -------
    torch.Tensor, float32, shape (N, 6, C, C): channels 0-2 current, 3-5 goal, on ``current``'s device.
    """
    cur = _as_normalized(current, "current")
    tgt = _as_normalized(goal, "goal").to(cur.device)
    if cur.shape != tgt.shape:
        raise ValueError(
            f"current and goal views must have the same shape, got {tuple(cur.shape)} and {tuple(tgt.shape)}"
        )
    return torch.cat([cur, tgt], dim=1)


# --------------------------------------------------------------------------------------------------
# the sampler
# --------------------------------------------------------------------------------------------------
def gather_crops(
    images: torch.Tensor, out: torch.Tensor, index, y0, x0, rows=None, method: str = "auto"
) -> None:
    """Copy integer-position crops of ``images`` into ``out`` (in place). Lesson 2 §1.

    Parameters
    ----------
    images : uint8 tensor (N, H, W, 3)
    out : uint8 tensor (M, h, w, 3) on ``images``' device; crop k is written to ``out[rows[k]]``
    index, y0, x0 : int64 CPU tensors (K,)
        Source image and top-left pixel (row, column) of each h x w crop; must lie inside the image.
    rows : int64 CPU tensor (K,), optional
        Destination rows (default 0 .. K - 1).
    method : {'auto', 'numpy', 'index'}
        'numpy': a loop of NumPy slice copies (CPU only; on 2 cores ~3x faster than an indexing kernel,
        and unlike many small torch ops it does not stall when other processes keep the cores busy,
        because it opens no OpenMP parallel region). 'index': one advanced-indexing gather over a
        strided view of all windows (any device; what GPUs use). 'auto' picks 'numpy' on CPU.
    """
    if len(index) == 0:
        return
    if rows is None:
        rows = torch.arange(len(index))
    _, h, w, _ = out.shape
    if method == "auto":
        method = "numpy" if images.device.type == "cpu" else "index"
    if method == "numpy":
        src = images.numpy()
        dst = out.numpy()
        for r, i, y, x in zip(rows.tolist(), index.tolist(), y0.tolist(), x0.tolist()):
            dst[r] = src[i, y : y + h, x : x + w]
    elif method == "index":
        n, ih, iw, _ = images.shape
        s0, s1, s2, s3 = images.stride()
        windows = images.as_strided((n, ih - h + 1, iw - w + 1, h, w, 3), (s0, s1, s2, s1, s2, s3))
        dev = images.device
        out[rows.to(dev)] = windows[index.to(dev), y0.to(dev), x0.to(dev)]
    else:
        raise ValueError(f"method must be 'auto', 'numpy' or 'index', got {method!r}")


def _uniform_int_np(u: np.ndarray, count) -> np.ndarray:
    """Map float64 uniforms in [0, 1) to integers uniform on 0 .. count - 1 (count >= 1), int64."""
    return np.minimum(np.floor(u * count).astype(np.int64), np.asarray(count) - 1)


BACKENDS = ("auto", "numba", "torch")
_KERNEL = None
_POOL = None
_POOL_PID = None
_POOL_WORKERS = 0
_POOL_LOCK = threading.Lock()


def _cpu_kernel():
    """The fused Numba kernel (:func:`ptzlab.ptz.crops_cpu.fill_pairs`), or None when Numba is missing."""
    global _KERNEL
    if _KERNEL is None:
        try:
            # lazy: heavy optional import (numba, through ptzlab.ptz.crops_cpu)
            from ptzlab.ptz.crops_cpu import fill_pairs
        except ImportError as err:  # pragma: no cover - numba is in environment.txt
            warnings.warn(
                f"numba is not importable ({err}); ptzlab.ptz.crops falls back to its slower torch path",
                stacklevel=2,
            )
            _KERNEL = False
        else:
            _KERNEL = fill_pairs
    return _KERNEL or None


def thread_pool(workers: int) -> ThreadPoolExecutor:
    """A process-wide pool for the GIL-free kernel, rebuilt after a fork (its threads do not survive one).

    Lesson 2.
    """
    global _POOL, _POOL_PID, _POOL_WORKERS
    with _POOL_LOCK:
        if _POOL is None or _POOL_PID != os.getpid() or _POOL_WORKERS < workers:
            _POOL = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="ptzlab-crops")
            _POOL_PID, _POOL_WORKERS = os.getpid(), workers
        return _POOL


def _fill_pairs_cpu(images: torch.Tensor, geo: dict, out: torch.Tensor) -> None:
    """Run the fused kernel over the batch described by ``geo`` (see ``PairSampler.draw_boxes``).

    The batch is split into contiguous chunks over ``torch.get_num_threads()`` threads (at most one per
    8 pairs and per core), so ``torch.set_num_threads`` governs both paths.
    """
    kernel = _cpu_kernel()
    batch = out.shape[0]
    args = (
        images.numpy(),
        geo["index"].numpy(),
        geo["current"][:, :2].to(torch.int64).contiguous().numpy(),
        geo["goal"].contiguous().numpy(),
        geo["resampled"].numpy(),
        np.float32(_UNIT_SCALE),
        out.numpy(),
    )
    workers = max(1, min(torch.get_num_threads(), os.cpu_count() or 1, batch // 8))
    if workers == 1:
        kernel(*args, 0, batch)
        return
    bounds = np.linspace(0, batch, workers + 1).astype(np.int64)
    pool = thread_pool(workers)
    futures = [
        pool.submit(kernel, *args, int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])
    ]
    for future in futures:
        future.result()


class PairSampler:
    """Draw PTZ crop pairs from a fixed set of images held as a torch tensor. Lesson 2 §1.

    Parameters
    ----------
    images : uint8 array or tensor, shape (N, H, W, 3), H and W >= 2 * crop_size
        Numpy arrays are wrapped without a copy when contiguous; a tensor stays where it is (e.g. on the
        GPU) unless ``device`` is given.
    crop_size : int, optional
        C, the side of both views. Default ``min(H, W) // 2``.
    device : torch.device or str, optional
        Move the images there once; pairs are built and returned on the images' device.
    backend : {'auto', 'numba', 'torch'}
        How CPU batches are built. 'numba': one fused pass per pair (:mod:`ptzlab.ptz.crops_cpu`, about 5x
        faster on CPU). 'torch': torch operations only (what GPUs always use). 'auto': 'numba' for CPU
        images when Numba is importable, else 'torch'. Both give the same pairs (to ~2e-5 in resampled
        goals) for the same generator.

    Examples
    --------
    >>> sampler = PairSampler(images, crop_size=64)
    >>> x, y = sampler.sample(128, generator=torch.Generator().manual_seed(0))
    """

    def __init__(self, images, crop_size: int | None = None, device=None, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.images = _as_image_tensor(images, device)
        n, h, w, _ = self.images.shape
        if crop_size is None:
            crop_size = min(h, w) // 2
        self.crop_size = _check_int("crop_size", crop_size, 1)
        c = self.crop_size
        check_crop_floor(c)
        if h < 2 * c or w < 2 * c:
            raise ValueError(
                f"images of {h}x{w} pixels are smaller than 2C x 2C = {2 * c}x{2 * c} for crop_size C = {c}"
            )
        self.device = self.images.device
        on_cpu = self.device.type == "cpu"
        if backend == "numba" and not on_cpu:
            raise ValueError(f"backend 'numba' needs CPU images, these are on {self.device}")
        if backend in ("auto", "numba") and on_cpu and _cpu_kernel() is not None:
            self.backend = "numba"
        elif backend == "numba":
            raise ValueError(
                "backend 'numba' needs the numba package (pip install -r environment.txt)"
            )
        else:
            self.backend = "torch"

    def __len__(self) -> int:
        return int(self.images.shape[0])

    # ---------------------------------------------------------------------------------------------
    def draw_boxes(
        self,
        batch_size: int,
        overlap_prob: float = DEFAULT_OVERLAP_PROB,
        generator=None,
        min_zoom: float = DEFAULT_MIN_ZOOM,
        in_view_prob: float = DEFAULT_IN_VIEW_PROB,
    ) -> dict:
        """Draw the geometry of ``batch_size`` pairs (no pixels); in-view pairs have ``z ~ U(min_zoom, 1)``
        and make up ``in_view_prob`` of the overlap pairs (the protocol's 1/2; the rest are partial, z = 1).

        Returns
        -------
        dict of CPU tensors
            ``'index'`` int64 (B,) source image; ``'current'`` and ``'goal'`` float64 (B, 4) boxes
            ``(x0, y0, x1, y1)`` in source-image pixels (continuous coordinates, see module doc);
            ``'overlap'`` bool (B,); ``'resampled'`` bool (B,) (goal needs bilinear resampling);
            ``'label'`` float64 (B, 3) ``(p, t, z)``.
        """
        batch_size = _check_int("batch_size", batch_size, 1)
        overlap_prob = check_prob("overlap_prob", overlap_prob)
        min_zoom = check_min_zoom(min_zoom, self.crop_size)
        in_view_prob = check_prob("in_view_prob", in_view_prob)
        if generator is not None and not isinstance(generator, torch.Generator):
            raise ValueError(
                f"generator must be a torch.Generator or None, got {type(generator).__name__}"
            )
        gen_device = generator.device if generator is not None else torch.device("cpu")
        u = torch.rand(
            batch_size, _DRAWS_PER_PAIR, generator=generator, dtype=torch.float64, device=gen_device
        )
        u = (
            u.cpu().numpy().T
        )  # (8, B); NumPy from here: the same float64 arithmetic, less per-op overhead
        n, h, w, _ = self.images.shape
        c = self.crop_size

        overlap = u[0] < overlap_prob
        in_view = overlap & (u[1] < in_view_prob)
        full_zoom = overlap & ~in_view
        index = _uniform_int_np(u[2], n)

        # current view: integer top-left corner, uniform over the image
        cx0 = _uniform_int_np(u[3], w - c + 1).astype(np.float64)
        cy0 = _uniform_int_np(u[4], h - c + 1).astype(np.float64)

        # in view: z ~ U(min_zoom, 1) (protocol: 0.5), goal wholly inside the current view, continuous position
        s_in = (min_zoom + (1.0 - min_zoom) * u[5]) * c
        side = np.where(in_view, s_in, float(c))
        gx0 = np.where(in_view, cx0 + u[6] * (c - s_in), 0.0)
        gy0 = np.where(in_view, cy0 + u[7] * (c - s_in), 0.0)

        # z = 1: goal centre inside the current view, goal inside the image, integer position
        half = c // 2
        lo_x = np.maximum(cx0 - half, 0)
        hi_x = np.minimum(cx0 + half, w - c)
        lo_y = np.maximum(cy0 - half, 0)
        hi_y = np.minimum(cy0 + half, h - c)
        gx0 = np.where(
            full_zoom, lo_x + _uniform_int_np(u[6], (hi_x - lo_x + 1).astype(np.int64)), gx0
        )
        gy0 = np.where(
            full_zoom, lo_y + _uniform_int_np(u[7], (hi_y - lo_y + 1).astype(np.int64)), gy0
        )

        # no overlap: two different quadrants of a 2C x 2C window
        wx0 = _uniform_int_np(u[3], w - 2 * c + 1).astype(np.float64)
        wy0 = _uniform_int_np(u[4], h - 2 * c + 1).astype(np.float64)
        quads = _QUADRANT_PAIRS_NP[_uniform_int_np(u[5], len(_QUADRANT_PAIRS_NP))]
        cx0 = np.where(overlap, cx0, wx0 + (quads[:, 0] % 2) * c)
        cy0 = np.where(overlap, cy0, wy0 + (quads[:, 0] // 2) * c)
        gx0 = np.where(overlap, gx0, wx0 + (quads[:, 1] % 2) * c)
        gy0 = np.where(overlap, gy0, wy0 + (quads[:, 1] // 2) * c)

        label = np.stack([(gx0 + side / 2 - cx0) / c, (gy0 + side / 2 - cy0) / c, side / c], axis=1)
        label[~overlap] = 0.0
        current = np.stack([cx0, cy0, cx0 + c, cy0 + c], axis=1)
        goal = np.stack([gx0, gy0, gx0 + side, gy0 + side], axis=1)
        return {
            "index": torch.from_numpy(index),
            "current": torch.from_numpy(current),
            "goal": torch.from_numpy(goal),
            "overlap": torch.from_numpy(overlap),
            "resampled": torch.from_numpy(in_view),
            "label": torch.from_numpy(label),
        }

    # ---------------------------------------------------------------------------------------------
    def _gather(self, out: torch.Tensor, index, y0, x0, rows=None) -> None:
        """Copy integer-position crops into ``out`` uint8 (M, h, w, 3): see :func:`gather_crops`."""
        gather_crops(self.images, out, index, y0, x0, rows)

    def resample_boxes(self, index, boxes) -> torch.Tensor:
        """Bilinear C x C views of boxes no larger than C x C (the goal views of in-view pairs).

        Parameters
        ----------
        index : int64 tensor (K,), source images
        boxes : float tensor (K, 4), ``(x0, y0, x1, y1)`` in source-image pixels (continuous
            coordinates, see the module doc), inside the image, sides in (0, C]

        Returns
        -------
        float32 tensor (K, 3, C, C) in [-1, 1] on the images' device.
        """
        c = self.crop_size
        _, h, w, _ = self.images.shape
        index = torch.as_tensor(index, dtype=torch.int64).cpu().reshape(-1)
        box = torch.as_tensor(boxes).detach().to("cpu", torch.float64).reshape(-1, 4)
        k = len(index)
        if len(box) != k:
            raise ValueError(f"index and boxes must have the same length, got {k} and {len(box)}")
        side_x, side_y = box[:, 2] - box[:, 0], box[:, 3] - box[:, 1]
        if k and not (
            bool((side_x > 0).all())
            and bool((side_y > 0).all())
            and float(side_x.max()) <= c + 1e-6
            and float(side_y.max()) <= c + 1e-6
        ):
            raise ValueError(
                f"box sides must lie in (0, C = {c}], got x sides {side_x.tolist()} and y sides {side_y.tolist()}"
            )
        dev = self.device
        if k == 0:
            return torch.empty(0, 3, c, c, device=dev)
        # A window of C + 3 pixels per axis holds every pixel the bilinear taps of a side <= C box
        # touch; it is shifted to stay inside the image, where the coordinate clamp takes over.
        win_w, win_h = min(c + 3, w), min(c + 3, h)
        wx0 = torch.clamp(box[:, 0].floor().to(torch.int64) - 1, 0, w - win_w)
        wy0 = torch.clamp(box[:, 1].floor().to(torch.int64) - 1, 0, h - win_h)
        patch = torch.empty(k, win_h, win_w, 3, dtype=torch.uint8, device=dev)
        self._gather(patch, index, wy0, wx0)
        patch = normalize_views(patch)  # (K, 3, win_h, win_w) in [-1, 1]
        # Output pixel j samples continuous x = x0 + (j + 0.5) * side / C, i.e. index coordinate
        # u = x - 0.5 (pixel centres at integers), taken relative to the window. grid_sample with
        # align_corners=False maps a normalised g to u = ((g + 1) * size - 1) / 2, so g = (2u + 1) / size - 1.
        frac = (torch.arange(c, dtype=torch.float64) + 0.5) / c
        ux = box[:, 0:1] + frac[None, :] * side_x[:, None] - 0.5 - wx0[:, None]
        uy = box[:, 1:2] + frac[None, :] * side_y[:, None] - 0.5 - wy0[:, None]
        gx = ((2 * ux + 1) / win_w - 1).to(dev, torch.float32)
        gy = ((2 * uy + 1) / win_h - 1).to(dev, torch.float32)
        grid = torch.empty(k, c, c, 2, dtype=torch.float32, device=dev)
        grid[..., 0] = gx[:, None, :]
        grid[..., 1] = gy[:, :, None]
        out = F.grid_sample(
            patch, grid, mode="bilinear", padding_mode="border", align_corners=False
        )
        return out.clamp_(-1.0, 1.0)  # bilinear weights can overshoot by one float32 ulp

    # ---------------------------------------------------------------------------------------------
    def sample(
        self,
        batch_size: int,
        overlap_prob: float = DEFAULT_OVERLAP_PROB,
        generator: torch.Generator | None = None,
        return_boxes: bool = False,
        min_zoom: float = DEFAULT_MIN_ZOOM,
        in_view_prob: float = DEFAULT_IN_VIEW_PROB,
    ):
        """Draw ``batch_size`` pairs; see :func:`sample_pairs` for the outputs."""
        geo = self.draw_boxes(batch_size, overlap_prob, generator, min_zoom, in_view_prob)
        c = self.crop_size
        dev = self.device
        index, cur, goal = geo["index"], geo["current"], geo["goal"]
        if self.backend == "numba":
            x = torch.empty(batch_size, 6, c, c, dtype=torch.float32)
            _fill_pairs_cpu(self.images, geo, x)
        else:
            x = self._build_with_torch(geo, batch_size)

        y = geo["label"].to(dev, torch.float32)
        if not return_boxes:
            return x, y
        boxes = {
            "current": cur.to(dev, torch.float32),
            "goal": goal.to(dev, torch.float32),
            "overlap": geo["overlap"].to(dev),
            "index": index.to(dev),
        }
        return x, y, boxes

    def _build_with_torch(self, geo: dict, batch_size: int) -> torch.Tensor:
        """The pairs' (B, 6, C, C) input from torch operations only (any device)."""
        c = self.crop_size
        dev = self.device
        index = geo["index"]
        cur, goal, resampled = geo["current"], geo["goal"], geo["resampled"]
        # integer crops (all current views, goals that are plain copies) into one uint8 buffer
        buf = torch.empty(batch_size, 2, c, c, 3, dtype=torch.uint8, device=dev)
        self._gather(buf[:, 0], index, cur[:, 1].to(torch.int64), cur[:, 0].to(torch.int64))
        copy_rows = (~resampled).nonzero().squeeze(1)
        goal_y0 = goal[copy_rows, 1].to(torch.int64)
        goal_x0 = goal[copy_rows, 0].to(torch.int64)
        self._gather(buf[:, 1], index[copy_rows], goal_y0, goal_x0, rows=copy_rows)

        x = torch.empty(batch_size, 6, c, c, dtype=torch.float32, device=dev)
        x.view(batch_size, 2, 3, c, c).copy_(buf.permute(0, 1, 4, 2, 3))
        _scale_to_unit_range_(x)
        zoom_rows = resampled.nonzero().squeeze(1)
        if len(zoom_rows):
            x[zoom_rows.to(dev), 3:] = self.resample_boxes(index[zoom_rows], goal[zoom_rows])
        return x

    __call__ = sample


def sample_pairs(
    images,
    batch_size: int,
    crop_size: int | None = None,
    overlap_prob: float = DEFAULT_OVERLAP_PROB,
    generator: torch.Generator | None = None,
    return_boxes: bool = False,
    min_zoom: float = DEFAULT_MIN_ZOOM,
    in_view_prob: float = DEFAULT_IN_VIEW_PROB,
):
    """Draw a batch of PTZ crop pairs (the protocol in this module's docstring). Lesson 2 §1.

    Parameters
    ----------
    images : uint8 array or tensor, shape (N, H, W, 3), H and W >= 2 * crop_size (normally 2C x 2C)
        numpy or torch; a tensor may already sit on the target device (outputs go to its device).
    batch_size : int > 0
    crop_size : int, optional
        C. Default ``min(H, W) // 2``.
    overlap_prob : float in [0, 1]
        Probability of an overlap pair (1 = curriculum stage 1, 2/3 = the default mix).
    generator : torch.Generator, optional
        Source of randomness (the global torch RNG when None); the same seed gives the same pairs on
        any device.
    return_boxes : bool
        Also return the boxes.
    min_zoom : float in (0, 1]
        Smallest zoom of in-view pairs, ``z ~ U(min_zoom, 1)``. The protocol (and Table 1) uses 0.5; a
        lower value trains an encoder that also finds goals further ahead. The goal crop side
        ``min_zoom * C`` must be at least ``MIN_GOAL_PIXELS`` = 4 px.
    in_view_prob : float in [0, 1]
        Share of the overlap pairs that are in view; the rest are partial (z = 1, only the goal's centre in
        view). The protocol (and every evaluation) uses 1/2; a training recipe may weight the partial goals.

    Returns
    -------
    x : float32 tensor (B, 6, C, C) in [-1, 1]
        current view (channels 0-2) then goal view (3-5).
    y : float32 tensor (B, 3)
        ``(p, t, z)``; p, t in [0, 1] (in-view pairs: in [z/2, 1 - z/2]); z in [min_zoom, 1]; (0, 0, 0) for
        no-overlap pairs.
    boxes : dict, only when ``return_boxes``
        ``'current'``, ``'goal'``: float32 (B, 4) ``(x0, y0, x1, y1)`` in source-image pixels;
        ``'overlap'``: bool (B,); ``'index'``: int64 (B,) source image.

    Raises
    ------
    ValueError
        images not uint8 (N, H, W, 3), H or W < 2C, overlap_prob or in_view_prob outside [0, 1],
        batch_size <= 0, min_zoom outside (0, 1] or ``min_zoom * C < 4``.

    For many batches from the same images, build a :class:`PairSampler` once.
    """
    return PairSampler(images, crop_size).sample(
        batch_size, overlap_prob, generator, return_boxes, min_zoom, in_view_prob
    )
