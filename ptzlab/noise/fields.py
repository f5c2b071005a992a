"""Batched, seeded noise images: the synthetic training data of the paper, and a few more kinds.

Every generator returns ``uint8`` arrays of shape ``(N, S, S, 3)`` (RGB, channel last) and is
deterministic: image ``i`` of a call depends only on ``(seed, first_index + i)`` and the keyword
arguments, so ``fractal(10, 128, seed=3)[4:]`` equals ``fractal(6, 128, seed=3, first_index=4)``.
That lets data sets be built in chunks without the chunk size changing a single byte.

Kinds (``KINDS``):

- ``gaussian`` — i.i.d. per-pixel noise, the negative control the paper reports fails: no structure
  that two crops could share.
- ``perlin`` — gradient noise with ``periods`` lattice cells per side (paper: 2, 4 or 8).
- ``fractal`` — a sum of Perlin octaves, each ``lacunarity`` times finer and ``persistence`` times
  weaker (paper: periods 2/4/8, 1-5 octaves, persistence 1/2, lacunarity 2).
- ``shapes`` — rectangles, ellipses and triangles of random colour on white, overlapping (80-100
  shapes of 20-50 px at S=256) or not (60-80 shapes of 10-30 px); sizes scale with S/256.
- ``dead_leaves`` — occluding discs with power-law radii (scale-invariant, like natural images).
- ``spectral`` — Gaussian fields with power spectrum 1/f^alpha (alpha≈2 is the natural-image law).
- ``tiled`` — a spectral background with 1-3 rectangles that each repeat one small tile (cut from dead
  leaves or spectral noise) like a wallpaper: the same content at several places of one image, which
  real scenes (tiles, bricks, wallpaper) have and the other kinds almost never do.

The paper's random settings are the defaults: ``None`` means "draw per image as the paper did".
Perlin and fractal images apply, per image, one of two maps to [0, 255] (``mode``): ``'clip'``
(clip the raw field to [0, 1]; negative lobes turn black) or ``'minmax'`` (min-max over the whole
RGB image); ``None`` picks 50/50 per image, as the paper's generator did.

How Perlin noise is made fast here
----------------------------------
Inside a lattice cell, Perlin noise is a sum of products of a function of the row coordinate and a
function of the column coordinate (fade weights times offsets, times the corner gradients). So a whole
field is ``Wr1 @ Gx @ Wc0.T + Wr0 @ Gy @ Wc1.T``: two small matrix products with the
``(periods+1)²`` gradient components ``Gx, Gy``, where the ``W`` matrices (S × (periods+1)) depend only
on the side and the period. A fractal field stacks all its octaves along the inner dimension, and all
images and channels of one (period, octaves) group share the left matrix, so a whole group becomes a
single large matrix product (BLAS), with no per-pixel Python and no per-image loop.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from functools import lru_cache
from numbers import Integral, Real
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch loads lazily, inside the generators
    import torch

# the shared rules and the drawn kinds live in their own modules; their public names are ptzlab.noise.fields's too
from ptzlab.noise.checks import (
    KINDS,
    MAX_SIZE,  # noqa: F401 (public here too: ptzlab.noise.fields.MAX_SIZE)
    MODES,
    PAPER_OCTAVES,
    PAPER_PERIODS,
    STREAM,  # noqa: F401
    check_common,
    check_int,
    check_mode,
    check_periods,
    image_rng,
    int_choices,
)
from ptzlab.noise.drawn import SHAPE_SETTINGS, SHAPE_TYPES, dead_leaves, dead_leaves_radii, shapes  # noqa: F401

__all__ = [
    "KINDS",
    "PAPER_PERIODS",
    "PAPER_OCTAVES",
    "MODES",
    "gaussian",
    "perlin",
    "fractal",
    "shapes",
    "dead_leaves",
    "spectral",
    "generate",
    "check_periods",
    "SPECTRAL_ALPHA_MAX",
    "neighbour_correlation",
    "radial_power_spectrum",
    "dead_leaves_radii",
    "tiled",
]

DEFAULT_SPECTRAL_ALPHA = (1.0, 3.0)
# The largest spectral exponent: beyond ~16 a field is its few lowest frequencies alone (every image the
# same smooth ramp), and from alpha ~ 2 * 88 / ln(S) - 2 (about 24 at S = 1024, 30 at 256, 50 at 32) the
# amplitude S^(alpha/2) overflows float32 and every image comes out all zero.
SPECTRAL_ALPHA_MAX = 16.0

# largest fractal persistence (amplitude ratio of successive octaves; the paper's is 1/2): beyond it the
# finest octave outweighs the coarsest by more than 4**octaves and the picture is per-pixel noise
MAX_PERSISTENCE = 4.0
# most wallpaper rectangles per tiled image (the default draws 1-3; each one repaints up to the whole image)
MAX_TILED_REGIONS = 64
# images per matrix product; bounds the float32 temporaries to ~50 MB at S=256
_GROUP_CHUNK = 64
# torch CPU threads while generating. One thread: the matrix products here are mid-sized, and on a
# shared 2-core machine multi-threaded BLAS collapses under load (measured: 1 thread ≈ 250 images/s of
# fractal 256² at load 11, 2 threads ≈ 30); run several processes for more throughput.
CPU_THREADS = 1


# ----------------------------------------------------------------------------------------------
# Perlin / fractal
# ----------------------------------------------------------------------------------------------
def _fade(t):
    return t * t * t * (t * (t * 6 - 15) + 10)


@lru_cache(maxsize=64)
def _axis_weights(size: int, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Interpolation matrices of one axis.

    Returns
    -------
    w0, w1 : float64 (size, cells + 1)
        Pixel ``x`` in cell ``i`` at local offset ``u`` in [0, 1): ``w0[x, i] = 1 - f(u)``,
        ``w0[x, i+1] = f(u)`` (fade weights) and ``w1[x, i] = (1 - f(u)) u``, ``w1[x, i+1] = f(u) (u - 1)``
        (fade weights times the offset to that corner), zero elsewhere.
    """
    pos = np.arange(size) * (cells / size)
    cell = np.minimum(np.floor(pos).astype(np.int64), cells - 1)
    u = pos - cell
    f = _fade(u)
    rows = np.arange(size)
    w0 = np.zeros((size, cells + 1))
    w1 = np.zeros((size, cells + 1))
    w0[rows, cell], w0[rows, cell + 1] = 1 - f, f
    w1[rows, cell], w1[rows, cell + 1] = (1 - f) * u, f * (u - 1)
    return w0, w1


def _live_octaves(size: int, period: int, octaves: int, lacunarity: int) -> list[int]:
    """Octaves that contribute: one with a lattice node on every pixel (cells == size) is exactly zero
    (Perlin noise vanishes at lattice nodes), so it is skipped, as its values would be."""
    return [k for k in range(octaves) if period * lacunarity**k < size]


@lru_cache(maxsize=64)
def _octave_factors(size: int, period: int, octaves: int, persistence: float, lacunarity: int):
    """The factors one (period, octaves) group shares, as float32 torch tensors.

    Returns
    -------
    left : (S, K)
        Row factor: for each live octave k, ``[a_k w1_k, a_k w0_k]`` side by side (a_k = √2 · persistence^k;
        √2 scales Perlin noise to about [-1, 1]); K = Σ 2 (c_k + 1).
    columns : list of (w0_k, w1_k), each (S, c_k + 1)
        Column factors of each live octave.
    """
    import torch

    left, columns = [], []
    for k in _live_octaves(size, period, octaves, lacunarity):
        w0, w1 = _axis_weights(size, period * lacunarity**k)
        amp = math.sqrt(2.0) * persistence**k
        left += [amp * w1, amp * w0]
        columns.append(tuple(torch.from_numpy(w.astype(np.float32)) for w in (w0, w1)))
    return torch.from_numpy(np.concatenate(left, axis=1).astype(np.float32)), columns


def fractal_fields(
    angles: list[torch.Tensor],
    size: int,
    period: int,
    octaves: int,
    persistence: float,
    lacunarity: int,
    device,
) -> torch.Tensor:
    """Raw fractal fields of one (period, octaves) group: the kernel behind :func:`perlin` and :func:`fractal`.
    Lesson 1 §3.

    Parameters
    ----------
    angles : list of float32 tensors, one per live octave k, each (B, 3, c_k + 1, c_k + 1) in [0, 1)
        Gradient angles / 2π at the lattice nodes [channel, row node, column node]
        (c_k = period * lacunarity**k cells per side).
    size : int
        Image side S (``period * lacunarity**k`` must divide it for every octave k).
    period, octaves : int
        Lattice cells per side of the first octave; number of octaves (1 = plain Perlin).
    persistence : float
        Amplitude factor from one octave to the next (the paper's 0.5).
    lacunarity : int
        Cell-count factor from one octave to the next (the paper's 2).
    device : torch.device

    Returns
    -------
    torch.Tensor float32 (B, S, S, 3), roughly in [-1, 1] (unnormalised).
    """
    import torch

    left, columns = _octave_factors(size, period, octaves, persistence, lacunarity)
    left = left.to(device)
    batch = angles[0].shape[0]
    # the right factor, channel last: (B, K, S, 3); K/S times the output's size, so cheap to rearrange
    right = torch.empty((batch, left.shape[1], size, 3), device=device)
    row = 0
    for theta, (w0, w1) in zip(angles, columns):
        theta = theta.to(device).mul_(2 * math.pi)
        nodes = theta.shape[2]
        # (B, 3, c+1, c+1) @ (c+1, S) -> (B, 3, c+1 row nodes, S): the column sums of each octave
        for fn, w in (
            (torch.cos, w0),
            (torch.sin, w1),
        ):  # cos pairs with a_k w1 (row offsets), sin with a_k w0
            block = torch.matmul(fn(theta), w.to(device).T)
            right[:, row : row + nodes].copy_(block.permute(0, 2, 3, 1))
            row += nodes
    return torch.matmul(left, right.view(batch, -1, size * 3)).view(
        batch, size, size, 3
    )  # (S, K) @ (B, K, S*3)


def to_grey_levels(fields: torch.Tensor, clip: np.ndarray) -> np.ndarray:
    """Map raw fields (B, ...) to grey levels in [0, 255]: per image clip to [0, 1], or min-max over the
    whole image (all channels), times 255. Lesson 1 §2.

    ``clip`` is a bool array (B,). Returns a numpy array of the fields' shape: float32 on CPU (assign it
    into a uint8 array, which floors it in the same pass, as the paper's ``(v * 255).astype('uint8')``
    did), uint8 from a GPU. The fields are overwritten.
    """
    import torch

    batch = fields.shape[0]
    flat = fields.reshape(batch, -1)
    offset = torch.zeros((batch, 1), device=fields.device)
    scale = torch.full((batch, 1), 255.0, device=fields.device)
    for i in np.flatnonzero(~np.asarray(clip, dtype=bool)).tolist():
        lo, hi = torch.aminmax(flat[i])  # per row: much faster than aminmax(dim=1) on CPU
        offset[i] = lo
        scale[i] = 255.0 / torch.clamp(hi - lo, min=1e-12)
    flat.sub_(offset).mul_(scale).clamp_(0.0, 255.0)
    if flat.device.type == "cpu":
        return flat.numpy().reshape(fields.shape)  # float; the caller's uint8 assignment floors it
    return flat.to(torch.uint8).view(fields.shape).cpu().numpy()


def _resolve_device(device):
    import torch

    return torch.device("cpu") if device is None else torch.device(device)


@contextmanager
def _cpu_threads(device):
    """Run torch CPU work with ``CPU_THREADS`` threads, restoring the previous setting afterwards."""
    import torch

    if device.type != "cpu" or torch.get_num_threads() == CPU_THREADS:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(CPU_THREADS)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def fractal(
    count: int,
    size: int,
    periods=None,
    octaves=None,
    persistence: float = 0.5,
    lacunarity: int = 2,
    seed: int = 0,
    mode=None,
    *,
    first_index: int = 0,
    device=None,
) -> np.ndarray:
    """Fractal (multi-octave Perlin) noise, one independent field per RGB channel. Lesson 1 §3.

    Parameters
    ----------
    count, size : int > 0
        Number of images N and side S in pixels.
    periods : None, int or sequence of int
        Lattice cells per side at the first octave; None draws per image from {2, 4, 8} (paper).
    octaves : None, int or sequence of int
        Number of octaves; None draws per image from 1..5 (paper).
    persistence : float in (0, MAX_PERSISTENCE] (4)
        Amplitude factor between octaves (paper 0.5).
    lacunarity : int >= 1
        Frequency factor between octaves (paper 2).
    seed : int >= 0
    mode : None, 'clip' or 'minmax'
        Map to [0, 255]; None draws per image 50/50 (paper).
    first_index : int >= 0
        Index of the first image in the seed's stream (for building data sets in chunks).
    device : None or torch device
        Where to compute; None = CPU (bytes are reproducible across machines on CPU).

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)

    Raises
    ------
    ValueError
        Non-positive count/size, bad parameters, a period that does not divide the side at every
        octave (``period * lacunarity**k`` must divide S), or a period >= S (all-zero images).
    """
    return _perlin_family(
        count,
        size,
        periods,
        octaves,
        persistence,
        lacunarity,
        seed,
        mode,
        first_index,
        device,
        stream=STREAM["fractal"],
    )


def perlin(
    count: int,
    size: int,
    periods=None,
    seed: int = 0,
    mode=None,
    *,
    first_index: int = 0,
    device=None,
) -> np.ndarray:
    """Perlin gradient noise (a single octave), one independent field per RGB channel. Lesson 1 §2.

    Parameters
    ----------
    count, size : int > 0
    periods : None, int or sequence of int
        Lattice cells per side; None draws per image from {2, 4, 8} (paper). Must divide ``size`` and be
        at most ``size / 2`` (a period equal to the side gives all-zero images).
    seed : int >= 0
    mode : None, 'clip' or 'minmax'
        None draws per image 50/50 (paper).
    first_index, device
        As in :func:`fractal`.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    return _perlin_family(
        count, size, periods, 1, 0.5, 2, seed, mode, first_index, device, stream=STREAM["perlin"]
    )


def _perlin_family(
    count, size, periods, octaves, persistence, lacunarity, seed, mode, first_index, device, stream
):
    count, size, seed, first_index = check_common(count, size, seed, first_index)
    period_choices = int_choices(periods, "periods", PAPER_PERIODS)
    octave_choices = int_choices(octaves, "octaves", PAPER_OCTAVES)
    lacunarity = check_int(lacunarity, "lacunarity", 1)
    if (
        isinstance(persistence, bool)
        or not isinstance(persistence, Real)
        or not (math.isfinite(persistence) and 0 < persistence <= MAX_PERSISTENCE)
    ):
        raise ValueError(
            f"persistence must be a number in (0, {MAX_PERSISTENCE:g}] (the paper's is 0.5), "
            f"got {persistence!r}"
        )
    persistence = float(persistence)
    modes = check_mode(mode)
    check_periods(size, period_choices, octave_choices, lacunarity)
    device = _resolve_device(device)

    import torch

    # per image: its own stream; first its settings, then (below) its gradient angles
    rngs, settings = [], []
    for i in range(count):
        rng = image_rng(seed, first_index + i, stream)
        period = period_choices[rng.integers(len(period_choices))]
        octs = octave_choices[rng.integers(len(octave_choices))]
        clip = modes[rng.integers(len(modes))] == "clip"
        rngs.append(rng)
        settings.append((period, octs, clip))

    out = np.empty((count, size, size, 3), dtype=np.uint8)
    groups: dict[tuple[int, int], list[int]] = {}
    for i, (period, octs, _) in enumerate(settings):
        groups.setdefault((period, octs), []).append(i)
    clip_flags = np.array([s[2] for s in settings], dtype=bool)
    for (period, octs), members in groups.items():
        live = _live_octaves(size, period, octs, lacunarity)
        for start in range(0, len(members), _GROUP_CHUNK):
            idx = members[start : start + _GROUP_CHUNK]
            angles = []
            for k in live:
                nodes = period * lacunarity**k + 1
                block = np.empty((len(idx), 3, nodes, nodes), dtype=np.float32)
                for row, i in enumerate(idx):
                    rngs[i].random(out=block[row], dtype=np.float32)
                angles.append(torch.from_numpy(block))
            with _cpu_threads(device):
                if not live:  # every octave vanishes: the field is exactly zero
                    fields = torch.zeros((len(idx), size, size, 3), device=device)
                else:
                    fields = fractal_fields(
                        angles, size, period, octs, persistence, lacunarity, device
                    )
                out[idx] = to_grey_levels(fields, clip_flags[idx])
    return out


# ----------------------------------------------------------------------------------------------
# Gaussian (negative control)
# ----------------------------------------------------------------------------------------------
def gaussian(
    count: int, size: int, seed: int = 0, std: float = 64.0, *, first_index: int = 0
) -> np.ndarray:
    """I.i.d. per-pixel Gaussian noise around mid-grey: the paper's negative control. Lesson 1 §1.

    Each pixel and channel is ``round(127.5 + std * z)`` clipped to [0, 255], z ~ N(0, 1). Neighbouring
    pixels are uncorrelated, so two crops share no structure that could tell where one lies in the other.

    Parameters
    ----------
    count, size : int > 0
    seed : int >= 0
    std : float > 0
        Standard deviation in grey levels.
    first_index : int >= 0
        As in :func:`fractal`.

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    count, size, seed, first_index = check_common(count, size, seed, first_index)
    if isinstance(std, bool) or not isinstance(std, Real) or not (math.isfinite(std) and std > 0):
        raise ValueError(f"std must be a finite number > 0, got {std!r}")
    out = np.empty((count, size, size, 3), dtype=np.uint8)
    for i in range(count):
        rng = image_rng(seed, first_index + i, STREAM["gaussian"])
        z = rng.standard_normal((size, size, 3), dtype=np.float32)
        np.clip(np.rint(127.5 + std * z), 0, 255, out=z)
        out[i] = z
    return out


# ----------------------------------------------------------------------------------------------
# spectral 1/f^alpha
# ----------------------------------------------------------------------------------------------
def _alpha_range(alpha) -> tuple[float, float]:
    if alpha is None:
        return DEFAULT_SPECTRAL_ALPHA
    if isinstance(alpha, Real) and not isinstance(alpha, bool):
        values = (float(alpha), float(alpha))
    else:
        try:
            values = tuple(float(a) for a in alpha)
        except (TypeError, ValueError):
            raise ValueError(
                f"alpha must be None, a number or a (low, high) pair, got {alpha!r}"
            ) from None
        if len(values) != 2 or values[0] > values[1]:
            raise ValueError(f"alpha range must be (low, high) with low <= high, got {alpha!r}")
    if not all(math.isfinite(a) and 0 <= a <= SPECTRAL_ALPHA_MAX for a in values):
        raise ValueError(
            f"alpha must lie in [0, {SPECTRAL_ALPHA_MAX:g}] (larger exponents leave only the lowest "
            f"frequencies, then overflow float32 into blank images), got {alpha!r}"
        )
    return values


def spectral(
    count: int, size: int, alpha=None, seed: int = 0, *, first_index: int = 0, device=None
) -> np.ndarray:
    """Gaussian random fields with power spectrum ∝ 1/f^alpha, one per RGB channel, min-max to [0, 255].
    Lesson 1 §5.

    White noise is filtered in the Fourier domain by amplitude f^(-alpha/2) (the mean is removed).
    alpha = 0 is white noise; alpha ≈ 2 matches the spectra of natural photographs; larger is smoother.

    Parameters
    ----------
    count, size : int > 0
    alpha : None, float in [0, SPECTRAL_ALPHA_MAX] (16) or (low, high) within it
        None draws per image uniformly from [1, 3].
    seed, first_index : int >= 0
    device : None or torch device (None = CPU)

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    import torch

    count, size, seed, first_index = check_common(count, size, seed, first_index)
    lo, hi = _alpha_range(alpha)
    device = _resolve_device(device)
    fy = torch.fft.fftfreq(size, device=device).view(size, 1)
    fx = torch.fft.rfftfreq(size, device=device).view(1, size // 2 + 1)
    radius = torch.sqrt(fx * fx + fy * fy)
    radius[0, 0] = 1.0
    log_radius = torch.log(radius)
    out = np.empty((count, size, size, 3), dtype=np.uint8)
    for start in range(0, count, _GROUP_CHUNK):
        stop = min(count, start + _GROUP_CHUNK)
        white, alphas = [], []
        for i in range(start, stop):
            rng = image_rng(seed, first_index + i, STREAM["spectral"])
            alphas.append(lo + (hi - lo) * rng.random())
            white.append(rng.standard_normal((3, size, size), dtype=np.float32))
        with _cpu_threads(device):
            spectrum = torch.fft.rfft2(torch.from_numpy(np.stack(white)).to(device))
            a = torch.tensor(alphas, dtype=torch.float32, device=device).view(-1, 1, 1, 1)
            amplitude = torch.exp(-0.5 * a * log_radius)
            amplitude[..., 0, 0] = 0.0
            fields = torch.fft.irfft2(spectrum * amplitude, s=(size, size))  # (B, 3, S, S)
            if not bool(torch.isfinite(fields).all()):
                raise ValueError(
                    f"spectral noise overflowed float32 at size={size} with alpha up to {max(alphas):.3g}; "
                    "use a smaller alpha"
                )
            out[start:stop] = to_grey_levels(fields, np.zeros(stop - start, dtype=bool)).transpose(
                0, 2, 3, 1
            )
    return out


# ----------------------------------------------------------------------------------------------
# tiled: repeated content
# ----------------------------------------------------------------------------------------------
def _sub_seed(seed: int, part: int) -> int:
    """An independent seed for one ingredient of a composite kind."""
    return int(np.random.SeedSequence([seed, 104729, part]).generate_state(1, np.uint32)[0])


def tiled(
    count: int, size: int, seed: int = 0, *, first_index: int = 0, regions=(1, 3)
) -> np.ndarray:
    """Wallpaper noise: a spectral background with rectangles that each repeat one small tile.
    Lesson 1 §5.

    Per image: a ``spectral`` background; then ``regions`` (a number, or a (low, high) range drawn
    uniformly) axis-aligned rectangles with sides uniform in [S/4, S], drawn in turn, later on top. Each
    rectangle is filled with one tile repeated in both directions (tile sides uniform in [S/16, S/4],
    a random phase), the tile cut at a random place from that image's dead-leaves or its second spectral
    image (a coin flip per rectangle). So an image shows the same content at several offsets, as floors,
    bricks and wallpapers do; a crop pair that lands on one rectangle can look like a shifted overlap.

    Parameters
    ----------
    count, size : int > 0 (size >= 16)
    seed, first_index : int >= 0
    regions : int in [1, MAX_TILED_REGIONS] or (low, high) with 1 <= low <= high <= MAX_TILED_REGIONS (64)

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    count, size, seed, first_index = check_common(count, size, seed, first_index)
    if size < 16:
        raise ValueError(
            f"tiled noise needs a side of at least 16 pixels (tiles of S/16), got {size}"
        )
    if isinstance(regions, Integral) and not isinstance(regions, bool):
        regions = (int(regions), int(regions))
    try:
        low, high = (int(r) for r in regions)
    except (TypeError, ValueError):
        raise ValueError(f"regions must be an int or a (low, high) pair, got {regions!r}") from None
    if not 1 <= low <= high <= MAX_TILED_REGIONS:
        raise ValueError(
            f"regions must satisfy 1 <= low <= high <= {MAX_TILED_REGIONS}, got {regions!r}"
        )
    out = spectral(count, size, seed=_sub_seed(seed, 0), first_index=first_index)
    sources = (
        dead_leaves(count, size, seed=_sub_seed(seed, 1), first_index=first_index),
        spectral(count, size, seed=_sub_seed(seed, 2), first_index=first_index),
    )
    side_low, tile_low, tile_high = size // 4, size // 16, size // 4
    for i in range(count):
        rng = image_rng(seed, first_index + i, STREAM["tiled"])
        for _ in range(int(rng.integers(low, high + 1))):
            h, w = (int(v) for v in rng.integers(side_low, size + 1, size=2))
            y0, x0 = int(rng.integers(0, size - h + 1)), int(rng.integers(0, size - w + 1))
            th, tw = (int(v) for v in rng.integers(tile_low, tile_high + 1, size=2))
            source = sources[int(rng.integers(2))][i]
            sy, sx = int(rng.integers(0, size - th + 1)), int(rng.integers(0, size - tw + 1))
            tile = source[sy : sy + th, sx : sx + tw]
            py, px = int(rng.integers(th)), int(rng.integers(tw))
            reps = (-(-(h + py) // th), -(-(w + px) // tw), 1)
            out[i, y0 : y0 + h, x0 : x0 + w] = np.tile(tile, reps)[py : py + h, px : px + w]
    return out


# ----------------------------------------------------------------------------------------------
# one entry point
# ----------------------------------------------------------------------------------------------
_GENERATORS = {
    "gaussian": gaussian,
    "perlin": perlin,
    "fractal": fractal,
    "shapes": shapes,
    "dead_leaves": dead_leaves,
    "spectral": spectral,
    "tiled": tiled,
}


def generate(kind: str, count: int, size: int, seed: int = 0, **kw) -> np.ndarray:
    """``generate('fractal', 8, 128, seed=1, octaves=3)`` calls the generator named ``kind``.
    Lesson 1 §6.

    Parameters
    ----------
    kind : str, one of ``KINDS``
    count, size, seed
        As in every generator; ``**kw`` go to it (e.g. periods, octaves, mode, overlapping, alpha).

    Returns
    -------
    np.ndarray uint8 (N, S, S, 3)
    """
    if kind not in _GENERATORS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return _GENERATORS[kind](count, size, seed=seed, **kw)


# ----------------------------------------------------------------------------------------------
# statistics that tell the kinds apart
# ----------------------------------------------------------------------------------------------
def neighbour_correlation(images: np.ndarray) -> float:
    """Correlation between horizontally adjacent pixel values over a batch (all channels).
    Lesson 1 §1.

    Parameters
    ----------
    images : uint8 or float (N, S, S, 3)

    Returns
    -------
    float in [-1, 1]: ≈ 0 for per-pixel (Gaussian) noise, ≈ 1 for smooth noise and photographs.
    """
    x = np.asarray(images, dtype=np.float64)
    if x.ndim != 4 or x.shape[2] < 2:
        raise ValueError(f"images must be (N, S, S, C) with S >= 2, got shape {x.shape}")
    a, b = x[:, :, :-1].ravel(), x[:, :, 1:].ravel()
    if a.std() == 0 or b.std() == 0:
        return 1.0
    return float(np.corrcoef(a, b)[0, 1])


def radial_power_spectrum(images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean power spectrum of a batch, averaged over rings of equal spatial frequency. Lesson 1 §6.

    Parameters
    ----------
    images : uint8 or float (N, S, S, 3); channels are averaged, each image's mean removed.

    Returns
    -------
    frequency : float64 (S//2 - 1,), cycles per image side, 1 … S/2 - 1
    power : float64 (S//2 - 1,), mean |FFT|² per ring (arbitrary units)
    """
    x = np.asarray(images, dtype=np.float64)
    if x.ndim != 4 or x.shape[1] != x.shape[2] or x.shape[1] < 4:
        raise ValueError(f"images must be square (N, S, S, C) with S >= 4, got shape {x.shape}")
    grey = x.mean(axis=3)
    grey -= grey.mean(axis=(1, 2), keepdims=True)
    power = (np.abs(np.fft.fft2(grey)) ** 2).mean(axis=0)
    size = grey.shape[1]
    f = np.fft.fftfreq(size) * size
    ring = np.rint(np.hypot(*np.meshgrid(f, f, indexing="ij"))).astype(np.int64).ravel()
    sums = np.bincount(ring, power.ravel())
    counts = np.bincount(ring)
    rings = np.arange(1, size // 2)
    return rings.astype(np.float64), sums[rings] / counts[rings]
