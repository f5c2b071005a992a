"""The paper's numbers: Table 1 and the bar heights of Figure 4, with where each comes from.

The paper is

    Yanwei Wang, Ching-Yun Ko and Pulkit Agrawal, "Visual Pre-training for Navigation: What Can We Learn
    from Noise?" (MIT; arXiv:2207.00052).

Table 1 is printed in the paper as mean ± std in percent over evaluation passes, measured on 2300 natural
home images rendered from Gibson scenes by Habitat-Sim, with a ResNet-18 at 128 x 128 px crops. Here it is
kept as fractions in [0, 1], keyed by the names of our Table 1 rows (``ptzlab.paper.table1.ROWS``). The paper's
"Habitat" rows (trained on Habitat renders of the training scenes) stand beside our "rooms" rows (trained
on views of our training rooms). The paper reports that Gaussian noise fails but gives no numbers for it,
and it has no dead-leaves, spectral or tiled rows: those are None.

Figure 4 is printed as bar charts without numbers; its bar heights here were read off the published panels
(``assets/paper/reference-fig4a-data-efficiency.png`` and ``reference-fig4b-noise-ablation.png``), to two
decimals, keyed by the names of our Figure 4 policies (``ptzlab.paper.results.all_specs``). They are for
comparison only.
"""

from __future__ import annotations

CITATION = (
    "Wang, Ko & Agrawal, 'Visual Pre-training for Navigation: What Can We Learn from Noise?' "
    "(arXiv:2207.00052)"
)

# The two columns of Table 1 (both fractions in [0, 1]).
METRICS = ("overlap_iou", "nonoverlap_success")

TABLE1_SOURCE = (
    "Wang, Ko & Agrawal, 'Visual Pre-training for Navigation: What Can We Learn from Noise?', "
    "Table 1 (2300 Gibson home images, ResNet-18, 128 px crops)"
)

# Table 1 of the paper, as fractions: (mean, std) over evaluation passes.
PAPER_TABLE1: dict[str, dict | None] = {
    "shapes": {"overlap_iou": (0.721, 0.004), "nonoverlap_success": (0.482, 0.011)},
    "perlin": {"overlap_iou": (0.616, 0.004), "nonoverlap_success": (0.653, 0.006)},
    "fractal": {"overlap_iou": (0.873, 0.005), "nonoverlap_success": (0.801, 0.006)},
    "all_noise": {"overlap_iou": (0.922, 0.001), "nonoverlap_success": (0.932, 0.005)},
    "rooms": {"overlap_iou": (0.971, 0.001), "nonoverlap_success": (0.988, 0.001)},
    "rooms_no_nonoverlap": {"overlap_iou": (0.964, 0.001), "nonoverlap_success": (0.015, 0.001)},
    "fractal_no_curriculum": {"overlap_iou": (0.780, 0.004), "nonoverlap_success": (0.027, 0.003)},
    "gaussian": None,
    "dead_leaves": None,
    "spectral": None,
    "all_noise_plus": None,
    "all_noise_tiled": None,
}

# The names Table 1 of the paper gives its rows ("Data" column), by our row names.
PAPER_TABLE1_NAMES = {
    "shapes": "Shape",
    "perlin": "Perlin",
    "fractal": "Fractal",
    "all_noise": "All noises combined",
    "rooms": "Habitat",
    "rooms_no_nonoverlap": "Habitat w/o non-overlap",
    "fractal_no_curriculum": "Fractal w/o curriculum",
}

FIG4_SOURCE = (
    "Wang, Ko & Agrawal, Figure 4 (bar heights read off the published panels; 5 Gibson test "
    "scenes x 30 episodes)"
)

# Navigation success of the paper's Figure 4 bars (fractions), by our policy names.
PAPER_FIG4: dict[str, float] = {
    "2k_ptz_lstm_1": 0.86,
    "2k_ptz_lstm_5": 0.82,
    "2k_ptz_lstm_15": 0.78,
    "2k_lstm_1": 0.12,
    "2k_lstm_5": 0.20,
    "2k_lstm_15": 0.33,
    "30k_lstm_1": 0.18,
    "30k_lstm_5": 0.31,
    "30k_lstm_15": 0.43,
    "60k_lstm_1": 0.12,
    "60k_lstm_5": 0.61,
    "60k_lstm_15": 0.79,
    "2k_ptz_lstm_1_fractal": 0.83,
    "2k_ptz_lstm_1_shapes": 0.71,
    "2k_ptz_lstm_1_perlin": 0.31,
    "2k_ptz_lstm_1_rooms_no_nonoverlap": 0.63,
}

# The paper's bar labels where they differ from our policy names.
PAPER_FIG4_NAMES = {"2k_ptz_lstm_1_rooms_no_nonoverlap": "2k_ptz_lstm_1_habitat"}


def paper_value(train: str, metric: str) -> tuple[float, float] | None:
    """The paper's Table 1 cell for one of our rows.

    Parameters
    ----------
    train : str
        Our row name, e.g. ``'fractal'`` or ``'rooms_no_nonoverlap'``.
    metric : str
        ``'overlap_iou'`` or ``'nonoverlap_success'``.

    Returns
    -------
    tuple of float or None
        ``(mean, std)`` as fractions, or None when the paper has no number for that row.
    """
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    entry = PAPER_TABLE1.get(train)
    return None if entry is None else entry[metric]
