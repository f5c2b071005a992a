"""Where the success PTZ 2k L=1 does not reach is lost: Figure 4's loss anatomy (fig4.json's ``losses``).

(a) the geometry's cap (the references); (b) the shipped encoder's answers on start-facing goal pairs
against the geometry (:func:`encoder_answers`), and for every encoder row of ``assets/weights`` its
Overlap-IoU on those pairs and its "no overlap" success on goals behind the start (:func:`encoder_rows`); (c) the learnt head fed a perfect encoder's answers
(:class:`PerfectAnswerPolicy`); (d) a head trained by the same recipe on perfect answers
(:func:`train_head_on_perfect_answers`); (e) each of those split by whether the goal is in view at the
start (:func:`split_by_start_view`). :func:`loss_anatomy` builds the table; ``ptzlab.paper.fig4.driver`` recomputes it
when its inputs change and ``ptzlab.paper.fig4.report.losses_table`` prints it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ptzlab.base import data_paths
from ptzlab.base.output_files import file_sha256
from ptzlab.base.progress import wanted
from ptzlab.data.motion_pairs import certainly_out_of_view
from ptzlab.navigation import episodes as navigation
from ptzlab.navigation.policy import PTZPolicy, views_to_input
from ptzlab.navigation.rules import OraclePTZPolicy
from ptzlab.navigation.training import PolicyTrainConfig, train_policy
from ptzlab.paper.fig4.provenance import episodes_fingerprint
from ptzlab.paper.table1 import ROWS
from ptzlab.ptz.metrics import box_iou, tolerance_px
from ptzlab.ptz.models import load_encoder
from ptzlab.training.motion import MOTION_ROWS
from ptzlab.world.physics import wrap_angle
from ptzlab.world.ptz_geometry import (
    episodes_ptz,
    exploration_ptz,
    goal_in_view_at_start,
    start_facing_poses,
)
from ptzlab.world.rooms import get_layout


class PerfectAnswerPolicy(OraclePTZPolicy):
    """A trained PTZ policy's LSTM head fed the geometric ``(p, t, z)`` of a perfect encoder
    (``ptzlab.world.ptz_geometry.true_ptz``), choosing actions by the head's own ``action_selection``.

    Parameters
    ----------
    episodes : the episodes it will be evaluated on.
    head : a ``ptzlab.navigation.policy.PTZPolicy`` (its encoder unused).
    min_zoom : goals seen smaller than this read as no overlap (0.5: what the protocol's encoder reports).
    """

    def __init__(self, episodes, head, min_zoom: float = 0.5):
        super().__init__(
            episodes,
            min_zoom=min_zoom,
            head=head,
            seed=int(head.sampling_seed),
            action_selection=head.action_selection,
        )


@torch.no_grad()
def encoder_answers(encoder, episodes, min_zoom: float = 0.5) -> dict:
    """A PTZ encoder's answers on start-facing goal pairs against the geometry.

    Each episode gives one pair: the current view at the start position facing the goal's heading (1.5 m
    behind the goal, so the goal view is a crop of it) and the goal view. The truth is
    ``ptzlab.world.ptz_geometry.true_ptz`` with ``min_zoom``.

    Returns
    -------
    dict with ``pairs``, ``visible`` (pairs whose goal is in view at zoom >= ``min_zoom``),
    ``overlap_iou`` (mean IoU of predicted and true boxes over visible pairs), ``says_no_overlap`` (how
    often the encoder answers "no overlap", i.e. a predicted centre within ``ptzlab.ptz.metrics.tolerance_px``
    of (0, 0), for a visible goal), ``true_zoom_mean`` and ``min_zoom``.
    """
    crop = int(encoder.crop_size)
    rooms = np.array([e.room for e in episodes])
    goals = np.array([e.goal for e in episodes], dtype=np.float64)
    facing = start_facing_poses(episodes)
    truth = episodes_ptz(episodes, facing, min_zoom)
    pred = _predict(encoder, rooms, facing, goals)
    visible = truth[:, 2] > 0
    centre = np.hypot(pred[:, 0] * crop, pred[:, 1] * crop) <= tolerance_px(crop)
    return {
        "pairs": len(episodes),
        "visible": int(visible.sum()),
        "min_zoom": float(min_zoom),
        "overlap_iou": float(box_iou(pred[visible], truth[visible]).mean())
        if visible.any()
        else None,
        "says_no_overlap": float(centre[visible].mean()) if visible.any() else None,
        "true_zoom_mean": float(truth[visible, 2].mean()) if visible.any() else None,
    }


@torch.no_grad()
def _predict(encoder, rooms, poses, goals) -> np.ndarray:
    crop = int(encoder.crop_size)
    device = next(encoder.parameters()).device
    cur = views_to_input(navigation.render_poses(rooms, poses, crop), crop, device)
    gol = views_to_input(navigation.render_poses(rooms, goals, crop), crop, device)
    return (
        torch.cat(
            [
                encoder(torch.cat([cur[i : i + 256], gol[i : i + 256]], 1)).float().cpu()
                for i in range(0, len(cur), 256)
            ]
        )
        .double()
        .numpy()
    )


def behind_poses(episodes) -> tuple[np.ndarray, np.ndarray]:
    """Each episode's start position facing away from the goal's heading (float64 (N, 3)), and bool (N,):
    whether its goal is then certainly out of view (``ptzlab.data.motion_pairs.certainly_out_of_view``)."""
    facing = start_facing_poses(episodes)
    away = np.c_[facing[:, :2], wrap_angle(facing[:, 2] + np.pi)]
    rooms = np.array([e.room for e in episodes])
    goals = np.array([e.goal for e in episodes], dtype=np.float64).reshape(-1, 3)
    out_of_view = np.zeros(len(episodes), bool)
    for room in dict.fromkeys(rooms.tolist()):
        idx = rooms == room
        out_of_view[idx] = certainly_out_of_view(get_layout(room), away[idx], goals[idx])
    return away, out_of_view


def behind_answers(encoder, episodes) -> dict:
    """ "No overlap" success on goals behind the agent: the current view at each episode's start facing away
    from the goal heading, the goal view at the goal; over the pairs whose goal is certainly out of view,
    the share of predicted centres within ``ptzlab.ptz.metrics.tolerance_px`` of (0, 0)."""
    away, out_of_view = behind_poses(episodes)
    rooms = np.array([e.room for e in episodes])
    goals = np.array([e.goal for e in episodes], dtype=np.float64).reshape(-1, 3)
    pred = _predict(encoder, rooms[out_of_view], away[out_of_view], goals[out_of_view])
    crop = int(encoder.crop_size)
    centre = np.hypot(pred[:, 0] * crop, pred[:, 1] * crop) <= tolerance_px(crop)
    return {
        "pairs": int(out_of_view.sum()),
        "nonoverlap_success": float(centre.mean()) if len(centre) else None,
    }


def encoder_row_paths(weights_dir=None) -> dict:
    """``{row: path}`` of the encoder files ``ptz_<row>.pt`` present in ``weights_dir`` (default: where
    :mod:`ptzlab.base.data_paths` finds ``weights/ptz_<row>.pt``), in Table 1's row order, then the motion-pair rows (``ptzlab.training.motion.MOTION_ROWS``)."""
    rows = list(ROWS) + [r for r in MOTION_ROWS if r not in ROWS]
    if weights_dir is None:  # each row's file where ptzlab.base.data_paths finds it
        found = {row: data_paths.locate(f"weights/ptz_{row}.pt") for row in rows}
        return {row: path for row, path in found.items() if path is not None}
    folder = Path(weights_dir)
    return {row: folder / f"ptz_{row}.pt" for row in rows if (folder / f"ptz_{row}.pt").is_file()}


def encoder_row_files(weights_dir=None) -> dict:
    """``{row: SHA-256}`` of the files of :func:`encoder_row_paths`."""
    return {row: file_sha256(path) for row, path in encoder_row_paths(weights_dir).items()}


def stale_encoder_rows(
    losses: dict, episodes, weights_dir=None, min_zoom: float = 0.5
) -> dict | None:
    """``{'encoder_rows', 'encoder_row_files'}`` recomputed when the encoder files of ``weights_dir`` differ
    from those ``losses`` (fig4.json's table) was measured with, else None (the table is up to date)."""
    files = encoder_row_files(weights_dir)
    if not losses or losses.get("encoder_rows") is None or losses.get("encoder_row_files") == files:
        return None
    return {
        "encoder_rows": encoder_rows(episodes, weights_dir, min_zoom),
        "encoder_row_files": files,
    }


def encoder_rows(episodes, weights_dir=None, min_zoom: float = 0.5, device=None) -> dict:
    """(b) for every encoder row: ``{row: {'overlap_iou', 'says_no_overlap', 'behind_nonoverlap_success',
    'behind_pairs'}}`` over the files of :func:`encoder_row_paths`, in its order."""
    out = {}
    for row, path in encoder_row_paths(weights_dir).items():
        encoder = load_encoder(path, device=device)
        start = encoder_answers(encoder, episodes, min_zoom)
        behind = behind_answers(encoder, episodes)
        out[row] = {
            "overlap_iou": start["overlap_iou"],
            "says_no_overlap": start["says_no_overlap"],
            "visible": start["visible"],
            "behind_nonoverlap_success": behind["nonoverlap_success"],
            "behind_pairs": behind["pairs"],
        }
    return out


def split_by_start_view(result, in_view: np.ndarray) -> dict:
    """Success of a ``NavigationResult`` on the episodes whose goal is in view at the start and on the others:
    ``{'in_view': {'success', 'ci95', 'episodes'}, 'out_of_view': {...}}``."""
    out = {}
    for name, mask in (("in_view", in_view), ("out_of_view", ~in_view)):
        k, n = int(result.success[mask].sum()), int(mask.sum())
        out[name] = {
            "success": k / n if n else None,
            "ci95": list(navigation.wilson_interval(k, n)),
            "episodes": n,
        }
    return out


def head_on_perfect_answers(episodes, head, min_zoom: float = 0.5, progress: bool | None = None):
    """``NavigationResult`` of a PTZ policy's head fed a perfect encoder's answers (:class:`PerfectAnswerPolicy`)."""
    return navigation.evaluate(
        PerfectAnswerPolicy(episodes, head, min_zoom), episodes, progress=progress
    )


def train_head_on_perfect_answers(
    encoder,
    data: dict,
    config: PolicyTrainConfig,
    action_selection: str,
    min_zoom: float = 0.5,
    seed: int = 0,
    progress: bool | None = None,
) -> PTZPolicy:
    """A fresh stateless L=1 PTZ head trained by ``config`` on a perfect encoder's answers for the exploration
    ``data`` (``ptzlab.world.ptz_geometry.exploration_ptz``), acting by ``action_selection``; ``encoder`` only sets
    the crop size and is never called. ``progress``: the training's bar (None: in a notebook kernel only,
    ``ptzlab.base.progress.wanted``)."""
    torch.manual_seed(seed)
    head = PTZPolicy(encoder, encoder_name="perfect", stateless=True)
    exact = {split: exploration_ptz(data[split], 1, min_zoom) for split in ("train", "val")}
    train_policy(head, data, config, progress=wanted(progress), ptz_features=exact)
    return head.set_action_selection(action_selection, seed=seed).eval()


#: The keys of fig4.json's ``losses``; a stored table without one of them is recomputed.
LOSS_KEYS = (
    "geometry_cap",
    "encoder",
    "encoder_rows",
    "head_perfect_answers",
    "head_trained_on_perfect_answers",
    "goal_in_view_at_start",
    "policy_success",
)


def loss_anatomy(
    episodes,
    references: list[dict],
    encoder=None,
    head=None,
    policy_success=None,
    min_zoom: float = 0.5,
    data: dict | None = None,
    train_config: PolicyTrainConfig | None = None,
    seed: int = 0,
    progress: bool = False,
    weights_dir=None,
) -> dict:
    """Where the success that PTZ 2k L=1 does not reach is lost, on the test ``episodes``.

    Parameters
    ----------
    episodes : the test episodes.
    references : fig4.json's ``references`` rows (``evaluate_references``) on those episodes.
    encoder : the shipped all-noise encoder (None: part (b) left out).
    head : the trained PTZ 2k L=1 policy, on ``encoder`` (None: parts (c) and (e) left out).
    policy_success : the policy's own test success, for the last row.
    min_zoom : the protocol's zoom, for (b), (c) and (d).
    data, train_config : D_2k and the 2k L=1 recipe (``ptzlab.paper.fig4.driver.train_config``), for (d) (None: left out).

    Returns
    -------
    dict with ``geometry_cap`` (a): success of each reference (the oracle and a perfect encoder with the
    rules at zoom >= ``min_zoom`` bound what any PTZ policy can reach); ``encoder`` (b):
    :func:`encoder_answers`; ``encoder_rows`` (b, every encoder row of ``weights_dir``): :func:`encoder_rows`
    (None without ``encoder``); ``head_perfect_answers`` (c): success, ci95, spl of the learnt head fed perfect
    answers; ``head_trained_on_perfect_answers`` (d): the same for a head trained by the same recipe on the
    same 2k transitions with a perfect encoder's answers (what the head and its data can do when the answers
    are exact); ``goal_in_view_at_start`` (e): the number of episodes whose goal is in view at the start and
    :func:`split_by_start_view` of the policy and of (c) and (d); ``policy_success``; ``episodes`` /
    ``episodes_sha``.
    """
    in_view = goal_in_view_at_start(episodes, min_zoom)
    out = {
        "episodes": len(episodes),
        "episodes_sha": episodes_fingerprint(episodes),
        "geometry_cap": {r["name"]: r["success"] for r in references},
        "encoder": None if encoder is None else encoder_answers(encoder, episodes, min_zoom),
        "encoder_rows": None if encoder is None else encoder_rows(episodes, weights_dir, min_zoom),
        "encoder_row_files": None if encoder is None else encoder_row_files(weights_dir),
        "head_perfect_answers": None,
        "head_trained_on_perfect_answers": None,
        "goal_in_view_at_start": {
            "episodes": int(in_view.sum()),
            "of": len(episodes),
            "min_zoom": float(min_zoom),
        },
        "policy_success": policy_success,
    }
    split = out["goal_in_view_at_start"]
    if head is not None:
        res = head_on_perfect_answers(episodes, head, min_zoom, progress)
        summ = res.summary()
        out["head_perfect_answers"] = {
            "success": summ["success"],
            "ci95": summ["ci95"],
            "spl": summ["spl"],
            "min_zoom": float(min_zoom),
            "action_selection": head.action_selection,
        }
        split["head_perfect_answers"] = split_by_start_view(res, in_view)
        if encoder is not None:
            split["policy"] = split_by_start_view(
                navigation.evaluate(head, episodes, progress=progress), in_view
            )
    if data is not None and train_config is not None and encoder is not None:
        mode = head.action_selection if head is not None else "sample"
        trained = train_head_on_perfect_answers(
            encoder, data, train_config, mode, min_zoom, seed, progress=progress
        )
        res = head_on_perfect_answers(episodes, trained, min_zoom, progress)
        summ = res.summary()
        out["head_trained_on_perfect_answers"] = {
            "success": summ["success"],
            "ci95": summ["ci95"],
            "spl": summ["spl"],
            "min_zoom": float(min_zoom),
            "action_selection": mode,
        }
        split["head_trained_on_perfect_answers"] = split_by_start_view(res, in_view)
    return out
