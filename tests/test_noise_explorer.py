"""What each octave adds, made visible: the image itself barely changes (3 -> 5 octaves moves its pixels by
about 3.6 grey levels), so notebook 01's explorer shows every octave added or removed since the slider's last
value as its own tile at its own contrast, and the image's whole change at its own. Widget callbacks never
fire under nbval, so the widget is driven here by setting its controls, and the picture logic is tested as
the plain functions :func:`octave_contribution` and :func:`octave_steps`."""

from __future__ import annotations

import re

import numpy as np
import pytest

from ptzlab.noise import fields as noise
from ptzlab.viz.noise_explorer import (
    LAYER_NOTHING_STD,
    noise_explorer,
    octave_contribution,
    octave_steps,
    render_noise_preview,
)


def grey(images) -> np.ndarray:
    return np.asarray(images, dtype=np.float64)


def test_the_image_barely_changes_but_the_layer_picture_does():
    """The complaint, measured: 3 -> 5 octaves changes the image by a few grey levels, the stretched layer
    by tens; every added octave's picture has a standard deviation of tens of grey levels."""
    image_change = np.abs(
        grey(render_noise_preview(octaves=3)) - grey(render_noise_preview(octaves=5))
    ).mean()
    shown = {k: octave_contribution(size=128, periods=4, octaves=k) for k in range(1, 6)}
    picture_change = np.abs(grey(shown[3]["picture"]) - grey(shown[5]["picture"])).mean()
    assert image_change < 6 and picture_change > 5 * image_change, (image_change, picture_change)
    for k, added in shown.items():
        gain = added["gain"]
        assert gain >= 1 and gain & (gain - 1) == 0  # a power of two
        assert 20 <= gain * added["std"] <= 80 and grey(added["picture"]).std() > 25, (
            k,
            added["std"],
            gain,
        )
        assert np.array_equal(
            added["image"], noise.fractal(1, 128, periods=4, octaves=k, seed=0, mode="minmax")[0]
        )
    stds = [shown[k]["std"] for k in range(2, 6)]
    assert all(0.4 < b / a < 0.6 for a, b in zip(stds, stds[1:])), (
        stds
    )  # persistence 0.5 per octave
    assert shown[5]["gain"] == 16 and "std 2.0 grey levels" in shown[5]["caption"]


@pytest.mark.parametrize("octaves", [2, 3, 5])
def test_the_layer_is_the_added_octave(octaves):
    """Clip mode maps the raw field to grey levels unscaled, so there the difference of the two images is
    255 x the added octave exactly (where unclipped); the min-max layer must be that field, rescaled."""
    added = octave_contribution(size=128, periods=4, octaves=octaves, seed=1)
    with_it, without = (
        grey(noise.fractal(1, 128, periods=4, octaves=k, seed=1, mode="clip")[0])
        for k in (octaves, octaves - 1)
    )
    inside = (without > 0) & (without < 255) & (with_it > 0) & (with_it < 255)
    assert inside.mean() > 0.3
    assert np.corrcoef(added["layer"][inside], (with_it - without)[inside])[0, 1] > 0.97


def test_each_octave_adds_finer_detail():
    def mean_frequency(layer):
        freq, power = noise.radial_power_spectrum(layer[None])
        return float((freq * power).sum() / power.sum())

    means = [
        mean_frequency(octave_contribution(size=128, periods=4, octaves=k)["layer"])
        for k in range(2, 6)
    ]
    assert all(b > 1.5 * a for a, b in zip(means, means[1:])), means


def test_a_skipped_octave_adds_nothing_and_the_zoom_shows_the_centre():
    added = octave_contribution(size=128, periods=4, octaves=6)  # 4 * 2**5 = 128 cells
    assert (
        added["std"] < LAYER_NOTHING_STD
        and added["gain"] == 1
        and "adds nothing" in added["caption"]
    )
    zoomed = octave_contribution(size=64, periods=2, octaves=3, zoom=4)
    assert zoomed["zoom"].shape == (64, 2 * 64 + 4, 3) and zoomed["cells"] == 8
    before, centre = (grey(x[24:40, 24:40]) for x in (zoomed["previous"], zoomed["image"]))
    lo, hi = min(before.min(), centre.min()), max(before.max(), centre.max())
    shown = grey(zoomed["zoom"][::4, 68::4])  # right half: with the octave
    left = grey(zoomed["zoom"][::4, :64:4])  # left half: without it
    assert np.abs(shown - (centre - lo) * 255 / (hi - lo)).max() <= 0.5
    assert np.abs(left - (before - lo) * 255 / (hi - lo)).max() <= 0.5
    assert (
        min(left.min(), shown.min()) == 0 and max(left.max(), shown.max()) == 255
    )  # one stretch, full range
    with pytest.raises(ValueError, match="divide the side"):
        octave_contribution(size=128, periods=16, octaves=5)


def test_a_jump_of_the_slider_shows_every_octave_it_adds_and_the_whole_change():
    """3 -> 5 octaves: octaves 4 and 5 each visible at its own gain (not only octave 5), and the image's change,
    which is their sum, stretched to be seen although it moves the image by a few grey levels."""
    steps = octave_steps(size=128, periods=4, octaves=5, previous=3)
    assert steps["step"] == (3, 5) and steps["direction"] == "adds"
    assert [layer["octave"] for layer in steps["layers"]] == [4, 5]
    for layer in steps["layers"]:
        alone = octave_contribution(size=128, periods=4, octaves=layer["octave"])
        assert np.array_equal(layer["picture"], alone["picture"]) and layer["gain"] == alone["gain"]
        assert (
            grey(layer["picture"]).std() > 25
            and f"octave {layer['octave']} &times;{layer['gain']}" == layer["label"]
        )
    change = steps["change"]
    raw = np.abs(
        grey(render_noise_preview(octaves=5)) - grey(render_noise_preview(octaves=3))
    ).mean()
    assert raw < 6 and 2 <= change["std"] < 8 and change["gain"] >= 4, (
        raw,
        change["std"],
    )  # faint in the image
    assert grey(change["picture"]).std() > 25  # visible in the tile
    together = steps["layers"][0]["layer"] + steps["layers"][1]["layer"]
    assert np.corrcoef(change["layer"].ravel(), together.ravel())[0, 1] > 0.9
    assert (
        "3 &rarr; 5 octaves adds octave 4" in steps["caption"]
        and "and octave 5" in steps["caption"]
    )
    back = octave_steps(size=128, periods=4, octaves=3, previous=5)  # the way back
    assert back["direction"] == "removes" and [layer["octave"] for layer in back["layers"]] == [
        4,
        5,
    ]
    assert np.array_equal(back["change"]["picture"], change["picture"])
    same = octave_steps(size=128, periods=4, octaves=4, previous=4)  # another control moved
    assert same["step"] == (3, 4) and [layer["octave"] for layer in same["layers"]] == [4]
    first = octave_steps(size=128, periods=4, octaves=1)
    assert first["step"] == (0, 1) and first["layers"][0]["octave"] == 1
    with pytest.raises(ValueError, match="divide the side"):
        octave_steps(size=128, periods=16, octaves=5, previous=3)


def test_the_explorer_shows_each_step_of_the_slider():
    box = noise_explorer(size=64)
    row, caption = box.children
    controls = {c.description: c for c in row.children[0].children}
    panel = row.children[2]
    title, tiles = panel.children

    def labels():
        return [tile.children[0].value for tile in tiles.children]

    assert "what 2 &rarr; 3 octaves adds" in title.value and "octave 3 adds" not in caption.value
    assert labels() == [
        f"<small>octave 3 &times;{octave_steps(size=64, octaves=3)['layers'][0]['gain']}</small>"
    ]
    image = tiles.children[0].children[1]
    assert (image.width, image.height) == ("64", "64")
    page = box._repr_mimebundle_()["text/html"]
    assert page.count("<img ") == 2 and "what 2 &rarr; 3 octaves adds" in page
    controls["octaves"].value = 5  # a jump of two
    expected = octave_steps(size=64, octaves=5, previous=3)
    assert (
        "3 &rarr; 5" in title.value and len(tiles.children) == 3
    )  # octave 4, octave 5, the change
    assert [t.children[1].value for t in tiles.children][-1] != image.value
    assert labels()[-1] == f"<small>the image's change &times;{expected['change']['gain']}</small>"
    assert (
        "octave 4" in labels()[0]
        and "octave 5" in labels()[1]
        and expected["caption"] in caption.value
    )
    assert box._repr_mimebundle_()["text/html"].count("<img ") == 4
    controls["seed"].value = 1  # not the slider: its last octave
    assert "4 &rarr; 5" in title.value and len(tiles.children) == 1
    (shown,) = re.findall(r"octave 5 &times;(\d+)", labels()[0])
    assert int(shown) == octave_contribution(size=64, periods=4, octaves=5, seed=1)["gain"]
    controls["kind"].value = "perlin"  # no octaves: panel hidden
    assert (
        panel.layout.display == "none" and box._repr_mimebundle_()["text/html"].count("<img ") == 1
    )
    controls["kind"].value = "fractal"
    controls["periods"].value = 16  # 16 * 2**4 > 64: an error
    assert panel.layout.display == "none" and "divide the side" in caption.value
    controls["periods"].value = 2
    assert panel.layout.display is None and "octave 5 (2 px cells" in caption.value
