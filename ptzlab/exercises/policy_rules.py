"""Notebook 05's exercises: the three-rule PTZ policy and the Wilson score interval of a success rate.

References (imported at call time): ``ptzlab.navigation.rules.PTZRule.actions`` (with ``search_forward=0``)
and ``ptzlab.navigation.episodes.wilson_interval``.
"""

from __future__ import annotations

import numpy as np

from ptzlab.exercises.checking import Exercise, Mismatch, as_array, compare_arrays, register
from ptzlab.navigation.episodes import wilson_interval

NOTEBOOK = "05_policy_data_efficiency"
FORWARD, TURN_LEFT, TURN_RIGHT = 1, 2, 3


# ------------------------------------------------------------------------------------------ rule_actions
def reference_rule_actions(ptz, band=0.09, no_overlap=5 / 64):
    """``PTZRule(band, no_overlap_px=no_overlap * 64, crop_size=64).actions(ptz)``: int64 (N,) in {1, 2, 3}."""
    # lazy: heavy import (torch, through ptzlab.navigation.rules); ptzlab.exercises stays torch-free to import
    from ptzlab.navigation.rules import PTZRule

    return PTZRule(band=band, no_overlap_px=no_overlap * 64, crop_size=64).actions(
        np.asarray(ptz, np.float64)
    )


def _rule_cases(rng):
    cases = []
    for band, tol in [(0.09, 5 / 64), (0.15, 5 / 64), (0.05, 0.1)]:
        n = 80
        ptz = np.c_[rng.uniform(0, 1, n), rng.uniform(0.3, 0.7, n), rng.uniform(0.2, 1, n)]
        near = rng.uniform(0, 2 * tol, (20, 2))
        ptz = np.r_[ptz, np.c_[near, rng.uniform(0, 1, 20)], np.zeros((3, 3))]
        edges = np.array(
            [
                [0.5 - band - 1e-6, 0.5, 0.8],
                [0.5 - band + 1e-6, 0.5, 0.8],
                [0.5 + band - 1e-6, 0.5, 0.8],
                [0.5 + band + 1e-6, 0.5, 0.8],
                [0.5, 0.5, 0.0],
            ]
        )
        ptz = np.r_[ptz, edges]
        cases.append(
            {
                "ptz": ptz,
                "band": band,
                "no_overlap": tol,
                "_label": f"{len(ptz)} answers, band {band}, no-overlap radius {tol:.3f}",
            }
        )
    return cases


def _rule_compare(got, want, case):
    arr = as_array(got, dtype=None)
    if arr.shape != want.shape:
        raise Mismatch(f"shape {arr.shape}, expected {want.shape} (one action per row)")
    if not np.issubdtype(arr.dtype, np.integer):
        raise Mismatch(f"dtype {arr.dtype}: actions are integers")
    compare_arrays(arr, want, what="action", index_names=("row",))


def _rule_diagnose(got, want, case):
    got = as_array(got, dtype=None).astype(np.int64)
    ptz = np.asarray(case["ptz"])
    swap = np.where(want == TURN_LEFT, TURN_RIGHT, np.where(want == TURN_RIGHT, TURN_LEFT, want))
    none = np.hypot(ptz[:, 0], ptz[:, 1]) <= case["no_overlap"]  # within, the circle included
    if np.array_equal(got[~none], swap[~none]):
        return "left and right are swapped: a goal left of the centre has a small p, and turning left brings it ahead."
    if set(np.unique(got)) <= {0, 1, 2}:
        return "the action numbers are 1 forward, 2 turn_left, 3 turn_right (0 is stop, which the rules never use)."
    if np.any(got[none] != TURN_LEFT):
        return 'an answer near (0, 0) means "no overlap": search by turning left, whatever p says.'
    zero_zoom = (ptz[:, 2] == 0) & ~none
    if (
        zero_zoom.any()
        and np.all(got[zero_zoom] == TURN_LEFT)
        and not np.all(want[zero_zoom] == TURN_LEFT)
    ):
        return '"no overlap" is read from the predicted centre (p, t), not from z.'
    return "check the edges of the band: p inside [0.5 - band, 0.5 + band] walks forward."


RULE_ACTIONS = Exercise(
    name="rule_actions",
    notebook=NOTEBOOK,
    points=2,
    title="the three-rule PTZ policy",
    reference=reference_rule_actions,
    cases=_rule_cases,
    compare=_rule_compare,
    diagnose=_rule_diagnose,
)


# ------------------------------------------------------------------------------------------ wilson_interval
def reference_wilson_interval(successes, trials, z=1.959963984540054):
    """``ptzlab.navigation.episodes.wilson_interval``: (lo, hi) of the Wilson score interval."""
    return wilson_interval(int(successes), int(trials), z)


def _wilson_cases(rng):
    fixed = [(0, 10), (10, 10), (5, 10), (1, 150), (75, 150), (149, 150), (0, 1), (0, 0), (3, 3)]
    cases = [{"successes": k, "trials": n, "_label": f"{k} of {n}"} for k, n in fixed]
    for _ in range(12):
        n = int(rng.integers(1, 400))
        k = int(rng.integers(0, n + 1))
        cases.append({"successes": k, "trials": n, "_label": f"{k} of {n}"})
    for z in (1.0, 2.5758293035489004):
        cases.append({"successes": 12, "trials": 40, "z": z, "_label": f"12 of 40, z = {z:.3f}"})
    return cases


def _wilson_compare(got, want, case):
    arr = as_array(got)
    if arr.shape != (2,):
        raise Mismatch(f"expected two numbers (lo, hi), got shape {arr.shape}")
    compare_arrays(arr, np.asarray(want), atol=1e-9, what="bound", index_names=("bound",))


def _wilson_diagnose(got, want, case):
    lo, hi = (float(v) for v in as_array(got))
    k, n = case["successes"], case["trials"]
    z = case.get("z", 1.959963984540054)
    if n == 0:
        return "with no trials nothing is known: the interval is all of [0, 1]."
    p = k / n
    wald = z * np.sqrt(p * (1 - p) / n)
    if (
        abs(lo - (p - wald)) < 1e-9
        or abs(hi - (p + wald)) < 1e-9
        or abs(lo - max(0, p - wald)) < 1e-9 < abs(lo)
    ):
        return (
            "that is the normal (Wald) interval, centred on k / n, with the standard error taken at k / n; "
            "the Wilson interval's ends are the two rates p at which k / n lies exactly z standard errors "
            "of p itself away: the roots of the quadratic in the text above."
        )
    if lo < 0 or hi > 1:
        return "a proportion's interval stays inside [0, 1]."
    if lo > hi:
        return "return (lo, hi), the lower bound first."
    if abs((lo + hi) / 2 - p) < 1e-9 and k not in (0, n):
        return "the Wilson interval is not centred on k / n: its centre is pulled towards 1/2."
    return ""


WILSON_INTERVAL = Exercise(
    name="wilson_interval",
    notebook=NOTEBOOK,
    points=2,
    title="the 95 % Wilson interval of a success rate",
    reference=reference_wilson_interval,
    cases=_wilson_cases,
    compare=_wilson_compare,
    diagnose=_wilson_diagnose,
)

# in the notebook's order
register(WILSON_INTERVAL)
register(RULE_ACTIONS)
