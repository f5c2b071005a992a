"""What each octave adds, made visible: notebook 01's explorer shows the last octave's layer stretched and a
zoomed patch without and with it, because the image itself barely changes (3 -> 5 octaves moves its pixels
by about 3.6 grey levels). Widget callbacks never fire under nbval, so the widget is driven here by setting
its controls, and the picture logic is tested as the plain function :func:`octave_contribution`."""
from __future__ import annotations

import re

import numpy as np
import pytest

from ptzlab import noise
from ptzlab.viz.noise_explorer import (LAYER_NOTHING_STD, noise_explorer, octave_contribution,
                                       render_noise_preview)


def grey(images) -> np.ndarray:
    return np.asarray(images, dtype=np.float64)


def test_the_image_barely_changes_but_the_layer_picture_does():
    """The complaint, measured: 3 -> 5 octaves changes the image by a few grey levels, the stretched layer
    by tens; every added octave's picture has a standard deviation of tens of grey levels."""
    image_change = np.abs(grey(render_noise_preview(octaves=3)) - grey(render_noise_preview(octaves=5))).mean()
    shown = {k: octave_contribution(size=128, periods=4, octaves=k) for k in range(1, 6)}
    picture_change = np.abs(grey(shown[3]["picture"]) - grey(shown[5]["picture"])).mean()
    assert image_change < 6 and picture_change > 5 * image_change, (image_change, picture_change)
    for k, added in shown.items():
        gain = added["gain"]
        assert gain >= 1 and gain & (gain - 1) == 0                                # a power of two
        assert 20 <= gain * added["std"] <= 80 and grey(added["picture"]).std() > 25, (k, added["std"], gain)
        assert np.array_equal(added["image"], noise.fractal(1, 128, periods=4, octaves=k, seed=0, mode="minmax")[0])
    stds = [shown[k]["std"] for k in range(2, 6)]
    assert all(0.4 < b / a < 0.6 for a, b in zip(stds, stds[1:])), stds          # persistence 0.5 per octave
    assert shown[5]["gain"] == 16 and "std 2.0 grey levels" in shown[5]["caption"]


@pytest.mark.parametrize("octaves", [2, 3, 5])
def test_the_layer_is_the_added_octave(octaves):
    """Clip mode maps the raw field to grey levels unscaled, so there the difference of the two images is
    255 x the added octave exactly (where unclipped); the min-max layer must be that field, rescaled."""
    added = octave_contribution(size=128, periods=4, octaves=octaves, seed=1)
    with_it, without = (grey(noise.fractal(1, 128, periods=4, octaves=k, seed=1, mode="clip")[0])
                        for k in (octaves, octaves - 1))
    inside = (without > 0) & (without < 255) & (with_it > 0) & (with_it < 255)
    assert inside.mean() > 0.3
    assert np.corrcoef(added["layer"][inside], (with_it - without)[inside])[0, 1] > 0.97


def test_each_octave_adds_finer_detail():
    def mean_frequency(layer):
        freq, power = noise.radial_power_spectrum(layer[None])
        return float((freq * power).sum() / power.sum())

    means = [mean_frequency(octave_contribution(size=128, periods=4, octaves=k)["layer"]) for k in range(2, 6)]
    assert all(b > 1.5 * a for a, b in zip(means, means[1:])), means


def test_a_skipped_octave_adds_nothing_and_the_zoom_shows_the_centre():
    added = octave_contribution(size=128, periods=4, octaves=6)                  # 4 * 2**5 = 128 cells
    assert added["std"] < LAYER_NOTHING_STD and added["gain"] == 1 and "adds nothing" in added["caption"]
    zoomed = octave_contribution(size=64, periods=2, octaves=3, zoom=4)
    assert zoomed["zoom"].shape == (64, 2 * 64 + 4, 3) and zoomed["cells"] == 8
    before, centre = (grey(x[24:40, 24:40]) for x in (zoomed["previous"], zoomed["image"]))
    lo, hi = min(before.min(), centre.min()), max(before.max(), centre.max())
    shown = grey(zoomed["zoom"][::4, 68::4])                                      # right half: with the octave
    left = grey(zoomed["zoom"][::4, :64:4])                                       # left half: without it
    assert np.abs(shown - (centre - lo) * 255 / (hi - lo)).max() <= 0.5
    assert np.abs(left - (before - lo) * 255 / (hi - lo)).max() <= 0.5
    assert min(left.min(), shown.min()) == 0 and max(left.max(), shown.max()) == 255   # one stretch, full range
    with pytest.raises(ValueError, match="divide the side"):
        octave_contribution(size=128, periods=16, octaves=5)


def test_the_explorer_shows_the_added_octave_and_follows_the_slider():
    box = noise_explorer(size=64)
    row, caption = box.children
    controls = {c.description: c for c in row.children[0].children}
    panel = row.children[2]
    layer = panel.children[1]
    first = layer.value
    assert (layer.width, layer.height) == ("128", "128")            # at the image's 2x and "octave 3 adds detail" in caption.value
    page = box._repr_mimebundle_()["text/html"]
    assert page.count("<img ") == 3 and "what the last octave adds" in page
    controls["octaves"].value = 4
    assert layer.value != first and "octave 4 adds detail" in caption.value
    (shown,) = re.findall(r"shown &times;(\d+)", caption.value)
    assert int(shown) == octave_contribution(size=64, periods=4, octaves=4)["gain"]
    controls["kind"].value = "perlin"                                             # no octaves: panel hidden
    assert panel.layout.display == "none" and box._repr_mimebundle_()["text/html"].count("<img ") == 1
    controls["kind"].value = "fractal"
    controls["periods"].value = 16                                                # 16 * 2**3 > 64: an error
    assert panel.layout.display == "none" and "divide the side" in caption.value
    controls["periods"].value = 2
    assert panel.layout.display is None and "octave 4 adds detail of 4 px cells" in caption.value
