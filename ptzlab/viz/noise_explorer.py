"""Look at noise: a live widget explorer and the notebook's figures.

* :func:`render_noise_preview` - one image for a set of explorer settings (the widget's redraw logic,
  a plain function so that it can be tested: widget callbacks never fire under nbval).
* :func:`octave_contribution` - what the last octave of a fractal adds: the layer, stretched to be seen, and
  a zoomed patch with and without it.
* :func:`octave_steps` - what a move of the octaves slider changes (3 -> 5: octaves 4 and 5 side by side,
  each at its own contrast, and the whole change of the image at its own): the explorer's second panel,
  a plain function too.
* :func:`noise_explorer` - ipywidgets controls (kind, periods, octaves, persistence, lacunarity, seed,
  clip / min-max, alpha, overlapping) that redraw the image live.
* :func:`plot_noise_gallery` - rows of example images, one row per kind (or per named batch).
* :func:`plot_period_octave_grid` - fractal noise over periods × octaves with everything else fixed.
* :func:`plot_power_spectra` - the radial power spectrum of each kind, log-log.
"""

from __future__ import annotations

import numpy as np

from ptzlab.noise import fields as noise

EXPLORER_PERIODS = (1, 2, 4, 8, 16)
EXPLORER_LACUNARITIES = (1, 2, 3, 4)
#: The stretched layer of :func:`octave_contribution` aims at this standard deviation (grey levels).
LAYER_TARGET_STD = 40.0
#: A layer whose standard deviation is below this (grey levels) adds nothing visible at any gain.
LAYER_NOTHING_STD = 0.25


def render_noise_preview(
    kind: str = "fractal",
    size: int = 128,
    periods: int = 4,
    octaves: int = 3,
    persistence: float = 0.5,
    lacunarity: int = 2,
    seed: int = 0,
    mode: str = "minmax",
    alpha: float = 2.0,
    overlapping: bool = True,
) -> np.ndarray:
    """One noise image for the explorer's settings; settings a kind does not use are ignored.

    Parameters
    ----------
    kind : one of ``ptzlab.noise.fields.KINDS``
    size : int > 0, image side S
    periods, octaves, persistence, lacunarity, mode
        Perlin / fractal settings (Perlin uses periods and mode only).
    seed : int >= 0
    alpha : float >= 0, spectral exponent (spectral only)
    overlapping : bool (shapes only)

    Returns
    -------
    np.ndarray uint8 (S, S, 3)

    Raises
    ------
    ValueError
        Bad settings, e.g. periods that do not divide the side at every octave.

    Lesson 1 §7.
    """
    if kind == "fractal":
        kw = dict(
            periods=periods,
            octaves=octaves,
            persistence=persistence,
            lacunarity=lacunarity,
            mode=mode,
        )
    elif kind == "perlin":
        kw = dict(periods=periods, mode=mode)
    elif kind == "spectral":
        kw = dict(alpha=alpha)
    elif kind == "shapes":
        kw = dict(overlapping=bool(overlapping))
    else:
        kw = {}
    return noise.generate(kind, 1, size, seed=seed, **kw)[0]


def _unexplained(image: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """``image`` minus the least-squares affine match ``a * previous + b``, float32 (S, S, 3) grey levels.

    Both pictures map one raw field to grey levels by an affine map (min-max over the image, or clip: the
    identity where unclipped), so the residual is the added octave in the grey levels of ``image``. Pixels
    clipped to 0 or 255 in either picture carry no information and are set to 0.
    """
    x, y = previous.astype(np.float64).ravel(), image.astype(np.float64).ravel()
    inside = (x > 0) & (x < 255) & (y > 0) & (y < 255)
    if inside.sum() < 2 or np.ptp(x[inside]) == 0:
        return np.zeros(image.shape, np.float32)
    a, b = np.polyfit(x[inside], y[inside], 1)
    residual = np.where(inside, y - (a * x + b), 0.0)
    return residual.reshape(image.shape).astype(np.float32)


def stretch_together(images) -> list[np.ndarray]:
    """uint8 images mapped by one affine map so that their joint range fills 0-255 (a flat set is kept).

    Lesson 1.
    """
    stack = np.stack([np.asarray(x, dtype=np.float64) for x in images])
    lo, hi = stack.min(), stack.max()
    if hi <= lo:
        return [np.asarray(x, dtype=np.uint8) for x in images]
    return list(np.rint((stack - lo) * (255.0 / (hi - lo))).astype(np.uint8))


def octave_contribution(
    size: int = 128,
    periods: int = 4,
    octaves: int = 3,
    persistence: float = 0.5,
    lacunarity: int = 2,
    seed: int = 0,
    mode: str = "minmax",
    zoom: int = 4,
) -> dict:
    """What the last of ``octaves`` adds to a fractal image, made visible.

    One more octave moves the pixels of a picture by only a few grey levels (octave k has persistence^(k-1)
    of the first one's amplitude), so the image alone looks unchanged. This shows the change itself: the
    image with ``octaves`` minus the one with ``octaves - 1`` (same seed: the same first octaves), the
    brightness and contrast of the two matched first (:func:`_unexplained`), stretched by a power-of-two gain.

    Parameters
    ----------
    size, periods, octaves, persistence, lacunarity, seed, mode
        As for ``ptzlab.noise.fields.fractal`` (one image).
    zoom : int >= 1
        Enlargement of the centre patch (side ``size // zoom``, at least 4 px).

    Returns
    -------
    dict
        ``image`` uint8 (S, S, 3), the fractal with ``octaves``; ``previous`` the same with one octave less
        (for one octave: flat at the image's mean); ``layer`` float32 (S, S, 3), what the last
        octave adds in grey levels (for one octave: the image minus its mean); ``std`` float, its standard
        deviation in grey levels; ``gain`` int, the stretch; ``picture`` uint8 (S, S, 3),
        ``clip(128 + gain * layer)``; ``zoom`` uint8 (P*zoom, 2*P*zoom + 4, 3), the centre patch of side P
        without (left) and with (right) the last octave, both contrast-stretched by one map
        (:func:`stretch_together`) and enlarged ``zoom`` times; ``cells`` int, the last
        octave's lattice cells per side; ``caption`` str, one line saying all that.

    Raises
    ------
    ValueError
        Settings ``ptzlab.noise.fields.fractal`` refuses (e.g. a period that does not divide the side at every
        octave).

    Lesson 1 §7.
    """
    zoom = noise.check_int(zoom, "zoom", 1)
    settings = dict(periods=periods, persistence=persistence, lacunarity=lacunarity, mode=mode)
    image = noise.fractal(1, size, octaves=octaves, seed=seed, **settings)[0]
    octaves = int(octaves)
    if octaves > 1:
        previous = noise.fractal(1, size, octaves=octaves - 1, seed=seed, **settings)[0]
        layer = _unexplained(image, previous)
    else:
        previous = np.full_like(image, int(round(float(image.mean()))))
        layer = image.astype(np.float32) - np.float32(image.mean())
    std = float(layer.std())
    gain = (
        1
        if std < LAYER_NOTHING_STD
        else int(2 ** np.clip(np.round(np.log2(LAYER_TARGET_STD / std)), 0, 8))
    )
    picture = np.clip(np.rint(128.0 + gain * layer), 0, 255).astype(np.uint8)
    patch = max(4, size // zoom)
    lo = (size - patch) // 2
    crops = stretch_together([x[lo : lo + patch, lo : lo + patch] for x in (previous, image)])
    crops = [np.repeat(np.repeat(x, zoom, 0), zoom, 1) for x in crops]
    gap = np.full((patch * zoom, 4, 3), 255, np.uint8)
    cells = int(periods) * int(lacunarity) ** (octaves - 1)
    if std < LAYER_NOTHING_STD:
        added = f"octave {octaves} adds nothing ({cells} cells: a lattice node on every pixel, where Perlin noise is 0)"
    else:
        added = (
            f"octave {octaves} adds detail of {size / cells:g} px cells ({cells} per side): std {std:.1f} grey "
            f"levels, shown &times;{gain}"
        )
    caption = (
        f"{added}; below, the centre {patch}&times;{patch} px &times;{zoom}, contrast stretched, with "
        f"{octaves - 1} | {octaves} octave{'s' if octaves > 1 else ''}"
    )
    return {
        "image": image,
        "previous": previous,
        "layer": layer,
        "std": std,
        "gain": gain,
        "picture": picture,
        "zoom": np.concatenate([crops[0], gap, crops[1]], axis=1),
        "cells": cells,
        "caption": caption,
    }


def _gain(std: float) -> int:
    """The power-of-two stretch that brings a layer of ``std`` grey levels to about :data:`LAYER_TARGET_STD`."""
    if std < LAYER_NOTHING_STD:
        return 1
    return int(2 ** np.clip(np.round(np.log2(LAYER_TARGET_STD / std)), 0, 8))


def octave_steps(
    size: int = 128,
    periods: int = 4,
    octaves: int = 3,
    previous: int | None = None,
    persistence: float = 0.5,
    lacunarity: int = 2,
    seed: int = 0,
    mode: str = "minmax",
) -> dict:
    """What moving the octaves slider from ``previous`` to ``octaves`` changes, each part made visible.

    The image itself moves by a few grey levels per octave, so two images side by side look the same. This
    shows each octave added (or removed) since ``previous`` as its own tile, stretched by its own gain
    (:func:`octave_contribution`'s layer), and the whole change of the image at its own contrast.

    Parameters
    ----------
    size, periods, persistence, lacunarity, seed, mode
        As for ``ptzlab.noise.fields.fractal`` (one image).
    octaves : int >= 1
        The slider's value now.
    previous : int >= 1 or None
        Its value before; None (or equal to ``octaves``: another control moved) shows the last octave,
        i.e. the step from ``octaves - 1`` (0 octaves: a flat image at the mean).

    Returns
    -------
    dict
        ``step`` ``(a, b)``: from a to b octaves; ``direction`` ``'adds'`` or ``'removes'``;
        ``layers``: one dict per octave between (``octave`` int, ``cells`` int per side, ``std`` float grey
        levels, ``gain`` int, ``layer`` float32 (S, S, 3), ``picture`` uint8 (S, S, 3)
        ``clip(128 + gain * layer)``, ``label`` str), in octave order; ``change``: the same keys less
        ``octave`` and ``cells``, for the image with the more octaves minus the one with fewer (brightness
        and contrast matched first, as in :func:`octave_contribution`); ``caption`` str, one line (HTML
        entities) saying it all.

    Raises
    ------
    ValueError
        Settings ``ptzlab.noise.fields.fractal`` refuses at either value (e.g. a period that does not divide the
        side at every octave).

    Lesson 1 §7.
    """
    octaves = noise.check_int(octaves, "octaves", 1)
    start = (
        octaves - 1
        if previous is None or int(previous) == octaves
        else noise.check_int(previous, "previous", 1)
    )
    low, high = sorted((start, octaves))
    settings = dict(
        size=size,
        periods=periods,
        persistence=persistence,
        lacunarity=lacunarity,
        seed=seed,
        mode=mode,
    )
    layers = []
    for k in range(low + 1, high + 1):
        added = octave_contribution(octaves=k, **settings)
        layers.append(
            {
                "octave": k,
                "cells": added["cells"],
                "std": added["std"],
                "gain": added["gain"],
                "layer": added["layer"],
                "picture": added["picture"],
                "label": f"octave {k} &times;{added['gain']}",
            }
        )
    fine = noise.fractal(
        1, size, octaves=high, **{k: v for k, v in settings.items() if k != "size"}
    )[0]
    if low == 0:
        change = fine.astype(np.float32) - np.float32(fine.mean())
    else:
        coarse = noise.fractal(
            1, size, octaves=low, **{k: v for k, v in settings.items() if k != "size"}
        )[0]
        change = _unexplained(fine, coarse)
    std = float(change.std())
    gain = _gain(std)
    direction = "adds" if octaves >= start else "removes"
    change_entry = {
        "std": std,
        "gain": gain,
        "layer": change,
        "picture": np.clip(np.rint(128.0 + gain * change), 0, 255).astype(np.uint8),
        "label": f"the image's change &times;{gain}",
    }
    parts = []
    for layer in layers:
        if layer["std"] < LAYER_NOTHING_STD:
            parts.append(f"octave {layer['octave']} (nothing: a lattice node on every pixel)")
        else:
            parts.append(
                f"octave {layer['octave']} ({size / layer['cells']:g} px cells, std {layer['std']:.1f}, "
                f"shown &times;{layer['gain']})"
            )
    caption = (
        f"{start} &rarr; {octaves} octave{'s' if octaves != 1 else ''} {direction} "
        + " and ".join(parts)
        + f"; the image changes by std {std:.1f} grey levels (shown &times;{gain})"
    )
    return {
        "step": (start, octaves),
        "direction": direction,
        "layers": layers,
        "change": change_entry,
        "caption": caption,
    }


def describe_settings(kind: str, **params) -> str:
    """A one-line caption for the explorer: the settings that matter for ``kind``. Lesson 1 §7."""
    used = {
        "fractal": ("periods", "octaves", "persistence", "lacunarity", "mode"),
        "perlin": ("periods", "mode"),
        "spectral": ("alpha",),
        "shapes": ("overlapping",),
    }.get(kind, ())
    parts = [f"{name}={params[name]}" for name in used if name in params]
    return (
        f"{kind}: "
        + (", ".join(parts) if parts else "no settings")
        + f", seed={params.get('seed', 0)}"
    )


def _png_bytes(image: np.ndarray, scale: int = 2) -> bytes:
    import cv2

    big = np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the preview as PNG")
    return buf.tobytes()


def noise_explorer(size: int = 128, kind: str = "fractal"):
    """Widget controls that redraw a noise image live as you move them.

    Parameters
    ----------
    size : int > 0, image side (128 = the classroom 2C)
    kind : the kind shown first

    Returns
    -------
    ptzlab.viz.static_widget.SnapshotBox
        An ``ipywidgets.VBox``: the controls beside the image and, for fractal noise, what the last move
        of the octaves slider changed (:func:`octave_steps`: each octave added or removed since its last
        value, and the whole change of the image, each tile labelled and at its own contrast; after any
        other control, the last octave), all wrapping in a narrow column; then a caption. Settings that
        break a rule (periods that do not divide the side at every octave) show the error message instead
        of an image. Its display carries a static picture of the current view.

    Lesson 1 §7.
    """
    import ipywidgets as widgets

    # lazy: heavy optional import (ipywidgets, through ptzlab.viz.static_widget)
    from ptzlab.viz.static_widget import SnapshotBox, fit_image, image_layout, wrap_row

    style = {"description_width": "90px"}
    controls = {
        "kind": widgets.Dropdown(
            options=list(noise.KINDS), value=kind, description="kind", style=style
        ),
        "periods": widgets.Dropdown(
            options=list(EXPLORER_PERIODS), value=4, description="periods", style=style
        ),
        "octaves": widgets.IntSlider(value=3, min=1, max=6, description="octaves", style=style),
        "persistence": widgets.FloatSlider(
            value=0.5, min=0.1, max=1.0, step=0.05, description="persistence", style=style
        ),
        "lacunarity": widgets.Dropdown(
            options=list(EXPLORER_LACUNARITIES), value=2, description="lacunarity", style=style
        ),
        "seed": widgets.IntSlider(value=0, min=0, max=99, description="seed", style=style),
        "mode": widgets.ToggleButtons(
            options=["clip", "minmax"], value="minmax", description="to [0,255]", style=style
        ),
        "alpha": widgets.FloatSlider(
            value=2.0, min=0.0, max=4.0, step=0.1, description="alpha (1/f^α)", style=style
        ),
        "overlapping": widgets.Checkbox(value=True, description="overlapping shapes"),
    }
    image = widgets.Image(format="png", layout=image_layout(2 * size, 2 * size))
    title = widgets.HTML()
    tiles = wrap_row([], gap="4px")
    octave_panel = widgets.VBox([title, tiles])
    caption = widgets.HTML()
    last_octaves = {"value": None}  # the slider's value at the last good redraw

    def tile(picture: np.ndarray, label: str):
        shown = widgets.Image(format="png")
        fit_image(shown, _png_bytes(picture, scale=1))
        return widgets.VBox([widgets.HTML(f"<small>{label}</small>"), shown])

    def redraw(_change=None):
        params = {name: control.value for name, control in controls.items()}
        fractal = params["kind"] == "fractal"
        try:
            fit_image(image, _png_bytes(render_noise_preview(size=size, **params)))
            text = f"<code>{describe_settings(**params)}</code>"
            if fractal:
                steps = octave_steps(
                    size=size,
                    seed=params["seed"],
                    previous=last_octaves["value"],
                    **{
                        name: params[name]
                        for name in ("periods", "octaves", "persistence", "lacunarity", "mode")
                    },
                )
                start, end = steps["step"]
                title.value = f"<b>what {start} &rarr; {end} octaves {steps['direction']}</b>"
                for old in tiles.children:
                    old.close()
                tiles.children = [
                    tile(layer["picture"], layer["label"]) for layer in steps["layers"]
                ] + (
                    [tile(steps["change"]["picture"], steps["change"]["label"])]
                    if len(steps["layers"]) > 1
                    else []
                )
                text += f"<br>{steps['caption']}"
                last_octaves["value"] = params["octaves"]
            octave_panel.layout.display = None if fractal else "none"
            caption.value = text
        except ValueError as err:
            octave_panel.layout.display = "none"
            caption.value = f"<b style='color:#b00'>{err}</b>"

    for control in controls.values():
        control.observe(redraw, names="value")
    redraw()
    left = widgets.VBox(list(controls.values()))
    return SnapshotBox([wrap_row([left, image, octave_panel]), caption])


def _image_rows(rows: dict, n: int, titles: bool, row_height: float = 1.6):
    import matplotlib.pyplot as plt

    if not rows:
        raise ValueError("nothing to plot: give at least one kind or one batch of images")
    fig, axes = plt.subplots(
        len(rows), n, figsize=(row_height * n + 1.2, row_height * len(rows)), squeeze=False
    )
    for r, (label, images) in enumerate(rows.items()):
        images = np.asarray(images)
        if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
            raise ValueError(
                f"images for {label!r} must be uint8 (N, S, S, 3), got {images.dtype} {images.shape}"
            )
        for c in range(n):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(images):
                ax.imshow(images[c], interpolation="nearest")
            else:
                ax.axis("off")
        if titles:
            axes[r, 0].set_ylabel(label, rotation=0, ha="right", va="center", fontsize=9)
    fig.tight_layout()
    return fig


def _named_batches(kinds, n: int, size: int, seed: int, images: dict | None) -> dict:
    """``images`` as a dict label -> uint8 (N, S, S, 3), or, when None, ``n`` seeded images of each kind
    (default all of ``noise.KINDS``) at side ``size``."""
    n = noise.check_int(n, "n", 1)
    if images is not None:
        return dict(images)
    kinds = noise.KINDS if kinds is None else tuple(kinds)
    return {kind: noise.generate(kind, n, size, seed=seed) for kind in kinds}


def plot_noise_gallery(
    kinds=None,
    n: int = 4,
    size: int = 128,
    seed: int = 0,
    images: dict | None = None,
    titles: bool = True,
):
    """A figure of example images: one row per kind (or per named batch), ``n`` columns.

    Parameters
    ----------
    kinds : sequence of kinds, default all of ``ptzlab.noise.fields.KINDS`` (paper defaults for each)
    n : int >= 1, images per row
    size : int, image side (the paper defaults for fractal need a multiple of 128)
    seed : int >= 0
    images : dict label -> uint8 (N, S, S, 3), optional
        Plot these batches instead of generating ``kinds``.
    titles : bool, label each row

    Returns
    -------
    matplotlib.figure.Figure

    Lesson 1 §1.
    """
    images = _named_batches(kinds, n, size, seed, images)
    return _image_rows(images, n, titles)


def plot_period_octave_grid(
    size: int = 128, periods=(2, 4, 8), octaves=(1, 2, 3, 5), seed: int = 0, mode: str = "minmax"
):
    """Fractal noise with the same seed over periods (rows) × octaves (columns).

    Octave 1 is plain Perlin noise; each further octave adds detail at twice the frequency and half the
    amplitude, so the big structure (set by the period) stays while edges get rough.

    Returns
    -------
    matplotlib.figure.Figure

    Lesson 1 §3.
    """
    import matplotlib.pyplot as plt

    periods, octaves = tuple(periods), tuple(octaves)
    fig, axes = plt.subplots(
        len(periods),
        len(octaves),
        figsize=(1.8 * len(octaves) + 0.8, 1.8 * len(periods)),
        squeeze=False,
    )
    for r, period in enumerate(periods):
        for c, octs in enumerate(octaves):
            ax = axes[r, c]
            ax.imshow(noise.fractal(1, size, periods=period, octaves=octs, seed=seed, mode=mode)[0])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"octaves={octs}", fontsize=9)
            if c == 0:
                ax.set_ylabel(f"periods={period}", fontsize=9)
    fig.tight_layout()
    return fig


#: the line colour of each kind (and of the ``photos`` batch, drawn thicker) in :func:`plot_power_spectra`:
#: named colours, so that text can say which line is which; other batch names take matplotlib's cycle
SPECTRUM_COLOURS = {
    "gaussian": "tab:blue",
    "perlin": "tab:orange",
    "fractal": "tab:green",
    "shapes": "tab:red",
    "dead_leaves": "tab:purple",
    "spectral": "tab:brown",
    "tiled": "tab:olive",
    "photos": "black",
}


def plot_power_spectra(
    kinds=None, n: int = 16, size: int = 128, seed: int = 0, images: dict | None = None
):
    """Radial power spectra, log-log, one line per kind (or per named batch), with a 1/f² guide.

    Each kind's line has its colour of :data:`SPECTRUM_COLOURS` (the photographs: black, thicker); the guide
    is a thin dashed black line.

    Natural photographs fall off roughly as 1/f²; Gaussian noise is flat (all frequencies equally
    strong); Perlin noise has a bump at its period and little above; fractal noise is closer to a power
    law.

    Returns
    -------
    matplotlib.figure.Figure

    Lesson 1 §6.
    """
    import matplotlib.pyplot as plt

    images = _named_batches(kinds, n, size, seed, images)
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, batch in images.items():
        freq, power = noise.radial_power_spectrum(batch)
        ax.loglog(
            freq,
            power / power[0],
            label=label,
            color=SPECTRUM_COLOURS.get(label),
            linewidth=2.5 if label == "photos" else 1.5,
        )
    ax.loglog(freq, (freq / freq[0]) ** -2.0, "k--", linewidth=1, label="1/f² (natural images)")
    ax.set_xlabel("spatial frequency (cycles per image)")
    ax.set_ylabel("power (relative to the lowest frequency)")
    ax.legend(fontsize=8)
    ax.set_ylim(bottom=1e-7)
    fig.tight_layout()
    return fig
