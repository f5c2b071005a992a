"""Notebook 03's exercises: the best constant guess under L1, the curriculum's overlap share, its switch rule.

References (imported at call time, public names only): ``ptzlab.training.baselines.constant_guess_loss`` (each case
keeps the draw that made its labels with ``ptzlab.ptz.crops.PairSampler.draw_boxes``), ``ptzlab.training.train.overlap_prob``
on a ``ptzlab.training.train.TrainConfig``, and the switch rule ``ptzlab.training.train.stage1_over``: a plateau
(``plateau_patience`` validations without improvement), or ``ptzlab.training.train.budget_share`` reaching
``stage1_fraction``.
"""

from __future__ import annotations

import numpy as np

from ptzlab.exercises.checking import Exercise, Mismatch, as_array, compare_arrays, register

NOTEBOOK = "03_curriculum"


# ------------------------------------------------------------------------------------------ constant_guess_loss
def _labels(overlap_prob: float, crop_size: int, count: int, seed: int) -> np.ndarray:
    """The labels ``constant_guess_loss(overlap_prob, crop_size, count, seed)`` draws, float64 (count, 3)."""
    import torch

    # lazy: heavy import (torch, through ptzlab.ptz.crops); ptzlab.exercises stays torch-free to import
    from ptzlab.ptz.crops import PairSampler

    sampler = PairSampler(
        torch.zeros(1, 2 * crop_size, 2 * crop_size, 3, dtype=torch.uint8), crop_size
    )
    return sampler.draw_boxes(count, overlap_prob, torch.Generator().manual_seed(int(seed)))[
        "label"
    ].numpy()


def reference_constant_guess_loss(labels):
    """The best constant guess's L1 loss on ``labels`` (N, 3): the per-coordinate median's mean error.

    The rule of ``ptzlab.training.baselines.constant_guess_loss``; the checker compares with that function itself,
    on the draw that made each case's labels.
    """
    labels = np.asarray(labels, np.float64)
    return float(np.abs(labels - np.median(labels, axis=0)).mean())


def _expected_constant(case) -> float:
    """``ptzlab.training.baselines.constant_guess_loss`` of the draw (share, crop, count, seed) that made the case's labels."""
    # lazy: heavy import (torch, through ptzlab.training.baselines); ptzlab.exercises stays torch-free to import
    from ptzlab.training.baselines import constant_guess_loss

    return float(constant_guess_loss(*case["_draw"]))


def _constant_cases(rng):
    cases = []
    for overlap_prob, crop, count in [
        (1.0, 64, 2000),
        (2 / 3, 64, 2000),
        (0.5, 32, 1501),
        (0.9, 16, 800),
    ]:
        seed = int(rng.integers(1 << 20))
        cases.append(
            {
                "labels": _labels(overlap_prob, crop, count, seed),
                "_draw": (overlap_prob, crop, count, seed),
                "_label": f"{count} labels, overlap share {overlap_prob:.2f}, crop {crop}",
            }
        )
    return cases


def _constant_compare(got, want, case):
    got = as_array(got)
    if got.size != 1:
        raise Mismatch(f"expected one number (the loss), got shape {got.shape}")
    compare_arrays(got.reshape(()), want, atol=2e-5, what="loss")


def _constant_diagnose(got, want, case):
    got = float(as_array(got).reshape(-1)[0])
    labels = np.asarray(case["labels"])
    if abs(got - np.abs(labels - labels.mean(axis=0)).mean()) < 1e-6:
        return (
            "the constant you chose is not the one that minimises the L1 loss (it would be the best one "
            "for a squared loss)."
        )
    if abs(got - np.abs(labels - np.median(labels)).mean()) < 1e-6:
        return "each of p, t and z gets its own constant."
    if abs(got - np.abs(labels - np.median(labels, axis=0)).sum(axis=1).mean()) < 1e-6:
        return "the loss is the mean over the three coordinates too, as ptzlab.training.train.ptz_loss averages it."
    if got < want:
        return "a loss below the best constant's is impossible for a constant: is yours constant over all pairs?"
    return ""


register(
    Exercise(
        name="constant_guess_loss",
        notebook=NOTEBOOK,
        points=2,
        title="the L1 loss of the best constant guess",
        reference=reference_constant_guess_loss,
        cases=_constant_cases,
        compare=_constant_compare,
        diagnose=_constant_diagnose,
        expected=_expected_constant,
    )
)


# ------------------------------------------------------------------------------------------ overlap_probability
def _config(**fields):
    # lazy: heavy import (torch, through ptzlab.training.train); ptzlab.exercises stays torch-free to import
    from ptzlab.training.train import TrainConfig

    return TrainConfig(**fields)


def reference_overlap_probability(stage, curriculum, nonoverlap):
    """``ptzlab.training.train.overlap_prob``: the share of overlap pairs in a training batch of ``stage`` (1 or 2)."""
    # lazy: heavy import (torch, through ptzlab.training.train); ptzlab.exercises stays torch-free to import
    from ptzlab.training.train import overlap_prob

    return float(
        overlap_prob(
            _config(curriculum=bool(curriculum), nonoverlap=bool(nonoverlap), max_steps=1),
            int(stage),
        )
    )


def _overlap_cases(rng):
    return [
        {
            "stage": s,
            "curriculum": c,
            "nonoverlap": n,
            "_label": f"stage {s}, curriculum={c}, nonoverlap={n}",
        }
        for c in (True, False)
        for n in (True, False)
        for s in (1, 2)
    ]


def _overlap_diagnose(got, want, case):
    got = float(as_array(got).reshape(-1)[0])
    if not case["nonoverlap"] and got != 1.0:
        return "a run with nonoverlap=False never shows a no-overlap pair, in either stage."
    if case["curriculum"] and case["stage"] == 1 and got != 1.0:
        return "stage 1 of the curriculum trains on overlap pairs only."
    if abs(got - 1 / 3) < 1e-9:
        return "the function returns the share of *overlap* pairs, not of no-overlap pairs."
    if not case["curriculum"] and got == 1.0:
        return "without the curriculum the no-overlap pairs are there from the first step."
    return ""


register(
    Exercise(
        name="overlap_probability",
        notebook=NOTEBOOK,
        points=1,
        title="the share of overlap pairs per stage",
        reference=reference_overlap_probability,
        cases=_overlap_cases,
        compare=lambda got, want, case: compare_arrays(
            as_array(got).reshape(()), want, atol=1e-9, what="share"
        ),
        diagnose=_overlap_diagnose,
    )
)


# ------------------------------------------------------------------------------------------ should_switch
def reference_should_switch(
    step, seconds, max_steps, max_seconds, stage1_fraction=0.6, bad_evals=0, patience=0
):
    """The curriculum's switch from stage 1 to stage 2 after a step, ``ptzlab.training.train.stage1_over``.

    A plateau (``patience`` > 0 validations without improvement) or ``ptzlab.training.train.budget_share`` of the
    run's budget reaching ``stage1_fraction``.
    """
    # lazy: heavy import (torch, through ptzlab.training.train); ptzlab.exercises stays torch-free to import
    from ptzlab.training.train import stage1_over

    config = _config(
        max_steps=max_steps,
        max_seconds=max_seconds,
        stage1_fraction=stage1_fraction,
        plateau_patience=patience,
    )
    return stage1_over(config, step, seconds, bad_evals)


def _switch_cases(rng):
    cases = []
    for _ in range(40):
        budget = rng.integers(3)
        max_steps = int(rng.integers(10, 1000)) if budget != 1 else None
        max_seconds = float(rng.uniform(10, 600)) if budget != 0 else None
        fraction = float(rng.choice([0.6, 0.5, 0.3, 0.8]))
        step = int(rng.integers(0, (max_steps or 1000) + 1))
        seconds = float(rng.uniform(0, max_seconds or 600))
        patience = int(rng.choice([0, 0, 3, 5]))
        bad = int(rng.integers(0, 7))
        cases.append(
            {
                "step": step,
                "seconds": seconds,
                "max_steps": max_steps,
                "max_seconds": max_seconds,
                "stage1_fraction": fraction,
                "bad_evals": bad,
                "patience": patience,
            }
        )
    # the edges: exactly at the share, the time budget spent first, a plateau with the budget left
    cases += [
        {
            "step": 6,
            "seconds": 1.0,
            "max_steps": 10,
            "max_seconds": None,
            "stage1_fraction": 0.6,
            "bad_evals": 0,
            "patience": 0,
        },
        {
            "step": 10,
            "seconds": 70.0,
            "max_steps": 100,
            "max_seconds": 100.0,
            "stage1_fraction": 0.6,
            "bad_evals": 0,
            "patience": 0,
        },
        {
            "step": 70,
            "seconds": 10.0,
            "max_steps": 100,
            "max_seconds": 100.0,
            "stage1_fraction": 0.6,
            "bad_evals": 0,
            "patience": 0,
        },
        {
            "step": 1,
            "seconds": 1.0,
            "max_steps": 100,
            "max_seconds": None,
            "stage1_fraction": 0.6,
            "bad_evals": 4,
            "patience": 4,
        },
        {
            "step": 1,
            "seconds": 1.0,
            "max_steps": 100,
            "max_seconds": None,
            "stage1_fraction": 0.6,
            "bad_evals": 4,
            "patience": 0,
        },
    ]
    for case in cases:
        case["_label"] = (
            f"step {case['step']} of {case['max_steps']}, {case['seconds']:.1f} s of "
            f"{case['max_seconds'] if case['max_seconds'] is None else round(case['max_seconds'], 1)}"
            f", fraction {case['stage1_fraction']}, {case['bad_evals']} bad evaluations, "
            f"patience {case['patience']}"
        )
    return cases


def _switch_compare(got, want, case):
    if not isinstance(got, (bool, np.bool_)):
        raise Mismatch(f"expected True or False, got {type(got).__name__} {got!r}")
    if bool(got) != want:
        raise Mismatch(f"you answered {bool(got)}")


def _switch_diagnose(got, want, case):
    s, t, ms, mt = case["step"], case["seconds"], case["max_steps"], case["max_seconds"]
    f, bad, pat = case["stage1_fraction"], case["bad_evals"], case["patience"]
    if pat == 0 and bad > 0 and got:
        return "patience 0 turns the plateau test off."
    if pat > 0 and bad >= pat and not got:
        return "stage 1 also ends when the validation loss has stopped improving for `patience` evaluations."
    if ms is not None and mt is not None:
        return "with two budgets the run has spent the larger of the two shares."
    if (ms is not None and s / ms == f) or (mt is not None and t / mt == f):
        return "exactly at the share, stage 1 is over."
    if ms is None or mt is None:
        return "a budget that is None does not count."
    return ""


register(
    Exercise(
        name="should_switch",
        notebook=NOTEBOOK,
        points=2,
        title="the curriculum's switch to stage 2",
        reference=reference_should_switch,
        cases=_switch_cases,
        compare=_switch_compare,
        diagnose=_switch_diagnose,
    )
)
