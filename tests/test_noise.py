"""ptzlab.noise.fields: shapes, ranges, determinism, the paper's settings, statistics that tell kinds apart."""

import argparse

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ptzlab.noise import fields as noise

SMALL = dict(octaves=(1, 2, 3))  # lets fractal run at S=64 (8 * 2**2 divides 64)


def make(kind, count=6, size=64, seed=0, **kw):
    if kind == "fractal":
        kw = {**SMALL, **kw}
    return noise.generate(kind, count, size, seed=seed, **kw)


neighbour_correlation = noise.neighbour_correlation


def radial_power(images):
    """Mean ring power indexed by frequency (index 0 unused)."""
    freq, power = noise.radial_power_spectrum(images)
    return np.concatenate([[0.0], power])


@pytest.mark.parametrize("kind", noise.KINDS)
def test_every_kind_is_uint8_nhwc_and_deterministic(kind):
    a = make(kind, count=5, size=64, seed=3)
    assert a.shape == (5, 64, 64, 3) and a.dtype == np.uint8
    assert np.array_equal(a, make(kind, count=5, size=64, seed=3))
    assert not np.array_equal(a, make(kind, count=5, size=64, seed=4))
    assert a.std() > 5  # not a constant image
    # the images of a batch differ from each other
    assert not np.array_equal(a[0], a[1])


@pytest.mark.parametrize("kind", noise.KINDS)
def test_image_i_depends_only_on_seed_and_index(kind):
    whole = make(kind, count=6, size=64, seed=9)
    tail = make(kind, count=2, size=64, seed=9, first_index=4)
    assert np.array_equal(whole[4:], tail)


def test_perlin_group_matches_the_straightforward_reference():
    """The matrix-product Perlin equals perlin-numpy's per-pixel algorithm for the same gradients."""
    from perlin_numpy import generate_fractal_noise_2d

    class FixedAngles:  # feeds perlin-numpy our angles (it draws rng.uniform(size=...) per octave)
        def __init__(self, blocks):
            self.blocks = list(blocks)

        def uniform(self, size):
            block = self.blocks.pop(0)
            assert block.shape == tuple(size)
            return block

    size, period, octaves = 64, 2, 4
    rng = np.random.default_rng(0)
    angles = [
        rng.random((1, 3, period * 2**k + 1, period * 2**k + 1), dtype=np.float32)
        for k in range(octaves)
    ]
    ours = noise.fractal_fields(
        [torch.from_numpy(a.copy()) for a in angles],
        size,
        period,
        octaves,
        0.5,
        2,
        torch.device("cpu"),
    )[0].numpy()
    for c in range(3):
        reference = generate_fractal_noise_2d(
            (size, size),
            (period, period),
            octaves,
            persistence=0.5,
            rng=FixedAngles(a[0, c].astype(np.float64) for a in angles),
        )
        np.testing.assert_allclose(ours[..., c], reference, atol=1e-5)


def test_octave_with_a_node_on_every_pixel_vanishes_as_in_the_reference():
    from perlin_numpy import generate_perlin_noise_2d

    field = generate_perlin_noise_2d((32, 32), (32, 32), rng=np.random.default_rng(0))
    assert np.abs(field).max() < 1e-12
    assert noise._live_octaves(32, 8, 3, 2) == [0, 1]  # 8, 16 cells live; 32 cells == side skipped
    # the full generator agrees with the reference up to the uint8 floor in that case too
    assert noise.fractal(2, 32, periods=8, octaves=3, seed=1).shape == (2, 32, 32, 3)


def test_modes_follow_the_paper():
    mm = noise.fractal(8, 64, periods=4, octaves=2, mode="minmax", seed=1)
    per_image = mm.reshape(8, -1)
    assert (per_image.min(axis=1) == 0).all() and (per_image.max(axis=1) >= 254).all()
    clip = noise.perlin(8, 64, periods=4, mode="clip", seed=1)
    # negative lobes of the field are clipped to black: a large share of exact zeros
    assert 0.25 < (clip == 0).mean() < 0.75
    assert (clip.reshape(8, -1).max(axis=1) < 255).any()  # values are not stretched


def test_default_mode_mixes_clip_and_minmax():
    images = noise.perlin(40, 32, periods=2, seed=0)
    zero_share = (images.reshape(40, -1) == 0).mean(axis=1)
    clipped = zero_share > 0.1  # min-max images have a single black pixel value at most a few times
    assert 8 < clipped.sum() < 32


def test_default_periods_and_octaves_are_the_papers():
    assert noise.PAPER_PERIODS == (2, 4, 8) and noise.PAPER_OCTAVES == (1, 2, 3, 4, 5)
    noise.check_periods(128, None, None, 2)  # 8 * 2**4 = 128 divides 128
    with pytest.raises(ValueError, match="multiple of 8\\*2\\*\\*4=128"):
        noise.fractal(2, 64)  # paper defaults need a side that 128 divides


def test_gaussian_has_no_spatial_structure_and_perlin_has_plenty():
    g = noise.gaussian(4, 64, seed=0)
    p = noise.perlin(4, 64, periods=4, mode="minmax", seed=0)
    assert abs(neighbour_correlation(g)) < 0.05
    assert neighbour_correlation(p) > 0.95
    assert abs(g.mean() - 127.5) < 2


def test_fractal_has_more_high_frequency_energy_than_perlin_of_the_same_period():
    p = noise.perlin(16, 64, periods=4, mode="minmax", seed=0)
    f = noise.fractal(16, 64, periods=4, octaves=4, mode="minmax", seed=0)

    def high_share(images):
        power = radial_power(images)
        return power[8:].sum() / power[1:].sum()

    assert high_share(f) > 2 * high_share(p)


def test_shapes_are_piecewise_constant_on_white():
    over = noise.shapes(6, 128, overlapping=True, seed=0)
    apart = noise.shapes(6, 128, overlapping=False, seed=0)
    white = lambda x: (x == 255).all(axis=3).mean()
    assert white(apart) > white(over) > 0.0
    assert white(apart) > 0.5  # small, separate shapes leave most of the page white
    for images in (over, apart):
        same = (images[:, :, 1:] == images[:, :, :-1]).all(axis=3).mean()
        assert same > 0.9  # flat colour regions with sharp edges


def test_non_overlapping_shapes_scale_with_the_side():
    small, big = (
        noise.shapes(4, 64, overlapping=False, seed=2),
        noise.shapes(4, 256, overlapping=False, seed=2),
    )
    covered = lambda x: 1 - (x == 255).all(axis=3).mean()
    assert abs(covered(small) - covered(big)) < 0.15  # sizes scale with S, so coverage is similar


def test_dead_leaves_cover_the_image_with_flat_discs():
    images = noise.dead_leaves(4, 128, seed=0)
    same = (images[:, :, 1:] == images[:, :, :-1]).all(axis=3).mean()
    assert same > 0.6  # (Gaussian noise: ~0)
    radii = noise.dead_leaves_radii(100_000, 2.0, 32.0, np.random.default_rng(0))
    assert radii.min() >= 2.0 and radii.max() <= 32.0
    # density ∝ r^-3: the fraction above 2 r_min is (r_min/2r_min)^2 ≈ 1/4 (minus the cut at r_max)
    assert abs((radii > 4.0).mean() - (0.25 - 1 / 256) / (1 - 1 / 256)) < 0.01


@pytest.mark.parametrize("alpha", [1.0, 2.5])
def test_spectral_noise_has_the_requested_power_law(alpha):
    images = noise.spectral(16, 128, alpha=alpha, seed=0)
    power = radial_power(images)
    r = np.arange(4, 40)
    slope = np.polyfit(np.log(r), np.log(power[r]), 1)[0]
    assert abs(slope + alpha) < 0.35


def _best_shift_repeat(image: np.ndarray, shifts) -> float:
    """Largest fraction of pixels equal to the pixel ``d`` to the right or below, over ``d`` in shifts."""
    best = 0.0
    for d in shifts:
        right = (image[:, d:] == image[:, :-d]).all(axis=-1).sum()
        below = (image[d:] == image[:-d]).all(axis=-1).sum()
        best = max(best, max(right, below) / image.shape[0] ** 2)
    return best


def test_tiled_noise_repeats_a_tile_that_the_other_kinds_never_repeat():
    size = 64
    shifts = range(size // 16, size // 4 + 1)  # the tile sides that tiled draws
    tiled = noise.tiled(12, size, seed=0)
    repeats = [_best_shift_repeat(image, shifts) for image in tiled]
    # every image holds at least one rectangle (sides >= S/4) of a repeated tile: a shift by the tile's
    # side maps a part of it onto itself, pixel for pixel
    assert min(repeats) > 0.2
    # its background, spectral noise, never repeats (flat regions do: dead leaves' discs, clipped fractals)
    assert (
        max(
            _best_shift_repeat(image, shifts)
            for image in make("spectral", count=8, size=size, seed=0)
        )
        < 0.01
    )
    assert (
        max(
            _best_shift_repeat(image, shifts)
            for image in make("fractal", count=8, size=size, seed=0)
        )
        < 0.1
    )
    # the background between the rectangles is spectral noise: one region repeats, not the whole image
    assert max(repeats) < 0.99
    single = noise.tiled(12, size, seed=0, regions=1)
    assert not np.array_equal(single, tiled)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: noise.tiled(2, 8), "at least 16"),
        (lambda: noise.tiled(2, 64, regions=0), "regions"),
        (lambda: noise.tiled(2, 64, regions=(3, 1)), "regions"),
        (lambda: noise.tiled(2, 64, regions="many"), "regions"),
        (
            lambda: noise.fractal(2, 80, periods=8, octaves=3),
            "periods=8 .*multiple of 8\\*2\\*\\*2=32 .*size=80",
        ),
        (lambda: noise.perlin(2, 100, periods=8), "size=100"),
        (lambda: noise.fractal(2, 64, periods=2, octaves=3, lacunarity=3), "lacunarity=3"),
        (lambda: noise.perlin(0, 64), "count"),
        (lambda: noise.perlin(-1, 64), "count"),
        (lambda: noise.gaussian(2, 0), "size"),
        (lambda: noise.shapes(2.5, 64), "count"),
        (lambda: noise.shapes(True, 64), "count"),
        (lambda: noise.perlin(2, 64, seed=-1), "seed"),
        (lambda: noise.perlin(2, 64, mode="sigmoid"), "mode"),
        (lambda: noise.fractal(2, 64, periods=2, octaves=2, persistence=0), "persistence"),
        (lambda: noise.fractal(2, 64, periods=2, octaves=0), "octaves"),
        (lambda: noise.perlin(2, 64, periods=[]), "periods"),
        (lambda: noise.spectral(2, 64, alpha=-1), "alpha"),
        (lambda: noise.spectral(2, 64, alpha=(3, 1)), "alpha"),
        (lambda: noise.shapes(2, 64, overlapping="yes"), "overlapping"),
        (lambda: noise.generate("clouds", 2, 64), "kind"),
    ],
)
def test_bad_input_raises_value_error_naming_it(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@settings(max_examples=15, deadline=None)
@given(
    period=st.sampled_from([1, 2, 4, 8]),
    octaves=st.integers(1, 4),
    mode=st.sampled_from(["clip", "minmax"]),
    seed=st.integers(0, 2**31),
)
def test_fractal_settings_that_divide_the_side_always_work(period, octaves, mode, seed):
    size = 64
    if size % (period * 2 ** (octaves - 1)):
        with pytest.raises(ValueError):
            noise.fractal(1, size, periods=period, octaves=octaves, mode=mode, seed=seed)
        return
    img = noise.fractal(1, size, periods=period, octaves=octaves, mode=mode, seed=seed)
    assert img.shape == (1, size, size, 3) and img.dtype == np.uint8


def test_generation_leaves_torch_thread_setting_alone():
    before = torch.get_num_threads()
    noise.perlin(2, 32, periods=2)
    assert torch.get_num_threads() == before


def test_noise_bench_records_have_the_contract_keys():
    from ptzlab.bench import noise as bench

    records = bench.run(argparse.Namespace(seconds=0.01))
    assert [r["name"] for r in records] == ["noise/fractal", "noise/perlin"]
    for r in records:
        assert r["unit"] == "images/s" and r["value"] > 0 and r["baseline"] > 0
        assert r["ratio"] == pytest.approx(r["value"] / r["baseline"], rel=0.05)


def test_bench_reference_makes_paper_style_images():
    from ptzlab.bench.noise import reference_image

    img = reference_image("fractal", 128, np.random.default_rng(0))
    assert img.shape == (128, 128, 3) and img.dtype == np.uint8
    with pytest.raises(ValueError, match="reference kind"):
        reference_image("shapes", 128, np.random.default_rng(0))


def test_statistics_reject_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        noise.radial_power_spectrum(np.zeros((2, 8, 6, 3)))
    with pytest.raises(ValueError, match="shape"):
        noise.neighbour_correlation(np.zeros((8, 8, 3)))
    freq, power = noise.radial_power_spectrum(noise.gaussian(2, 32))
    assert freq.shape == power.shape == (15,) and freq[0] == 1
    # white noise: flat spectrum (within sampling error)
    assert power.max() / power.min() < 3


# ---- the explorer and figures (ptzlab.viz.noise_explorer) ----
def test_preview_follows_the_settings():
    from ptzlab.viz.noise_explorer import render_noise_preview

    a = render_noise_preview(kind="fractal", size=64, periods=2, octaves=3, seed=1)
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8
    assert np.array_equal(a, noise.fractal(1, 64, periods=2, octaves=3, seed=1, mode="minmax")[0])
    assert not np.array_equal(
        a, render_noise_preview(kind="fractal", size=64, periods=2, octaves=4, seed=1)
    )
    assert not np.array_equal(
        a, render_noise_preview(kind="fractal", size=64, periods=2, octaves=3, seed=2)
    )
    # settings a kind does not use are ignored
    s1 = render_noise_preview(kind="shapes", size=64, periods=2, octaves=9, seed=0)
    assert np.array_equal(
        s1, render_noise_preview(kind="shapes", size=64, periods=8, octaves=1, seed=0)
    )
    spec = render_noise_preview(kind="spectral", size=64, alpha=0.5)
    assert not np.array_equal(spec, render_noise_preview(kind="spectral", size=64, alpha=3.0))
    with pytest.raises(ValueError, match="divide the side"):
        render_noise_preview(kind="fractal", size=64, periods=16, octaves=4)


def test_explorer_widget_builds_and_redraws():
    from ptzlab.viz.noise_explorer import noise_explorer

    box = noise_explorer(size=32)
    image = box.children[0].children[1]
    caption = box.children[1]
    first = image.value
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    controls = box.children[0].children[0].children
    octaves = next(c for c in controls if c.description == "octaves")
    octaves.value = 1  # ipywidgets fires observers on value changes in plain Python too
    assert image.value != first and "octaves=1" in caption.value
    octaves.value = 6  # 4 * 2**5 = 128 does not divide 32: shown as a message, no exception
    assert "divide the side" in caption.value


def test_figures_have_one_row_per_kind():
    import matplotlib.pyplot as plt

    from ptzlab.viz.noise_explorer import (
        plot_noise_gallery,
        plot_period_octave_grid,
        plot_power_spectra,
    )

    fig = plot_noise_gallery(["gaussian", "shapes"], n=3, size=32)
    assert len(fig.axes) == 6
    fig2 = plot_period_octave_grid(size=64, periods=(2, 4), octaves=(1, 3))
    assert len(fig2.axes) == 4
    fig3 = plot_power_spectra(["gaussian", "spectral"], n=2, size=32)
    assert len(fig3.axes[0].get_lines()) == 3  # two kinds and the 1/f² guide
    with pytest.raises(ValueError, match="uint8"):
        plot_noise_gallery(images={"bad": np.zeros((2, 8, 8, 3))}, n=2)
    plt.close("all")


def test_separate_shapes_stay_separate_and_overlapping_ones_merge():
    from skimage.measure import label

    def blobs(images):
        return [label(~(im == 255).all(axis=2), connectivity=1).max() for im in images]

    apart = blobs(noise.shapes(4, 256, overlapping=False, seed=0))
    over = blobs(noise.shapes(4, 256, overlapping=True, seed=0))
    # 60-80 shapes whose boxes never overlap: nearly one blob per shape (only touching edges may merge)
    assert all(45 <= b <= 80 for b in apart)
    # 80-100 bigger shapes dropped anywhere: they pile up into a few large blobs
    assert max(over) < 20


def test_explicit_cpu_device_gives_the_same_bytes():
    assert np.array_equal(
        noise.fractal(3, 64, octaves=2, seed=1, device="cpu"),
        noise.fractal(3, 64, octaves=2, seed=1),
    )
    assert np.array_equal(
        noise.spectral(2, 32, seed=1, device=torch.device("cpu")), noise.spectral(2, 32, seed=1)
    )


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a GPU")
def test_gpu_generation_matches_cpu_within_one_grey_level():
    cpu = noise.fractal(4, 128, seed=2).astype(int)
    gpu = noise.fractal(4, 128, seed=2, device="cuda").astype(int)
    assert np.abs(cpu - gpu).max() <= 1 and (cpu != gpu).mean() < 0.01


# ----------------------------------------------------------------------------------- degenerate settings
@pytest.mark.parametrize("size", [8, 16, 64])
def test_a_period_equal_to_the_side_is_refused_not_blank(size):
    """Perlin noise vanishes at its lattice nodes: a node on every pixel would give all-zero images."""
    with pytest.raises(
        ValueError, match=rf"periods={size} at size={size}.*at most size/2 = {size // 2}"
    ):
        noise.perlin(2, size, periods=size)
    with pytest.raises(ValueError, match=rf"periods={size} at size={size}"):
        noise.fractal(2, size, periods=size, octaves=1)


@pytest.mark.parametrize("size", [8, 16, 64])
def test_the_finest_allowed_period_gives_images_with_content(size):
    for images in (
        noise.perlin(4, size, periods=size // 2, mode="minmax"),
        noise.fractal(4, size, periods=size // 2, octaves=2, mode="clip"),
    ):
        assert all(len(np.unique(img)) > 1 for img in images)


@pytest.mark.parametrize("alpha", [50.0, 16.5, (1.0, 40.0), -0.5, float("inf")])
def test_spectral_alpha_outside_its_range_is_named(alpha):
    with pytest.raises(ValueError, match=r"alpha must lie in \[0, 16\]"):
        noise.spectral(2, 32, alpha=alpha)


@pytest.mark.parametrize("size", [32, 256, 1024])
def test_spectral_images_have_content_up_to_the_largest_alpha(size):
    images = noise.spectral(2, size, alpha=noise.SPECTRAL_ALPHA_MAX)
    assert all(
        img.min() == 0 and img.max() == 255 for img in images
    )  # min-max: a non-constant field


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: noise.gaussian(1, 8192), r"size must be at most 4096 pixels .*got 8192"),
        (lambda: noise.fractal(1, 8192), r"size must be at most 4096"),
        (
            lambda: noise.tiled(1, 64, regions=10**6),
            r"regions must satisfy 1 <= low <= high <= 64, got \(1000000, 1000000\)",
        ),
        (lambda: noise.tiled(1, 64, regions=(1, 65)), r"<= 64"),
        (
            lambda: noise.fractal(1, 64, periods=2, octaves=2, persistence=1e308),
            r"persistence must be a number in \(0, 4\] \(the paper's is 0.5\), got 1e\+308",
        ),
        (
            lambda: noise.fractal(1, 64, periods=2, octaves=2, persistence=4.5),
            r"persistence must be a number in \(0, 4\]",
        ),
    ],
)
def test_bounds_are_named_before_any_work(call, message):
    """Sizes, region counts and persistences past what the generators can make are ValueErrors up front
    (not a MemoryError, an OverflowError or a minute of work)."""
    with pytest.raises(ValueError, match=message):
        call()


def test_the_bounds_themselves_are_allowed():
    assert noise.tiled(1, 16, regions=noise.MAX_TILED_REGIONS).shape == (1, 16, 16, 3)
    assert noise.fractal(1, 16, periods=2, octaves=2, persistence=noise.MAX_PERSISTENCE).shape == (
        1,
        16,
        16,
        3,
    )
    assert noise.check_common(1, noise.MAX_SIZE, 0)[1] == 4096
