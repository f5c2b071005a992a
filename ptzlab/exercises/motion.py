"""Notebook 04's exercises: the PTZ label of a turn or a step (forward = zoom, turn = pan), and a ray cast.

References (imported at call time): ``ptzlab.viz.ptz_motion.expected_ptz`` (the label of two poses that
differ by one turn or one straight step, with the depth ahead from ``ptzlab.viz.topdown.ray_distances``)
and ``ptzlab.world.render.cast_rays`` (the renderer's ray caster; its one-column image is the ray
straight ahead), plus ``ray_distances`` for a ray that hits nothing.
"""

from __future__ import annotations

import numpy as np

from ptzlab.exercises.checking import Exercise, Mismatch, as_array, close, compare_arrays, register
from ptzlab.viz.ptz_motion import expected_ptz, forward_ptz, turn_ptz
from ptzlab.viz.topdown import ray_distances
from ptzlab.world import get_layout
from ptzlab.world.render import cast_rays

NOTEBOOK = "04_room_navigator"
_ROOMS = ("train-0", "train-3", "train-7", "test-1")


class _Walls:
    """A stand-in layout with only ``walls`` (all ``expected_ptz`` reads)."""

    def __init__(self, walls):
        self.walls = np.asarray(walls, np.float64)


# ------------------------------------------------------------------------------------------ motion_ptz
def reference_motion_ptz(before, after, depth):
    """The label of a turn or a straight step from ``ptzlab.viz.ptz_motion``'s ``turn_ptz`` / ``forward_ptz``,
    the depth ahead given (``expected_ptz`` measures it; the checks compare with ``expected_ptz`` itself)."""
    before, after = np.asarray(before, np.float64), np.asarray(after, np.float64)
    turn = float(np.angle(np.exp(1j * (after[2] - before[2]))))
    ahead = float((after[:2] - before[:2]) @ [np.cos(before[2]), np.sin(before[2])])
    if abs(turn) > 1e-6:
        return turn_ptz(turn)
    if abs(ahead) > 1e-6:
        return forward_ptz(float(depth), ahead)
    return np.array([0.5, 0.5, 1.0])


def _expected_motion(case):
    return expected_ptz(_Walls(case["_walls"]), case["before"], case["after"])


def _motion_cases(rng):
    cases = []
    for room in _ROOMS:
        layout = get_layout(room)
        poses = layout.sample_free_poses(6, rng)
        poses[0, 2] = np.pi - 0.05  # a turn across the +-pi seam
        for k, pose in enumerate(poses):
            depth = float(ray_distances(layout.walls, pose[:2], [pose[2]])[0])
            kind = ["turn", "turn", "step", "step", "turn", "none"][k]
            if kind == "turn":
                angle = float(rng.choice([-1, 1]) * rng.uniform(0.05, np.radians(40)))
                if k == 0:
                    angle = abs(angle)
                heading = (pose[2] + angle + np.pi) % (
                    2 * np.pi
                ) - np.pi  # poses keep headings in [-pi, pi)
                after = np.array([pose[0], pose[1], heading])
                label = f"{room}: turn by {np.degrees(angle):+.1f} deg"
            elif kind == "step":
                d = float(rng.uniform(0.05, max(0.06, min(0.6, depth - 0.05))))
                after = np.array(
                    [pose[0] + d * np.cos(pose[2]), pose[1] + d * np.sin(pose[2]), pose[2]]
                )
                label = f"{room}: step {d:.2f} m towards a wall {depth:.2f} m ahead"
            else:
                after = pose.copy()
                label = f"{room}: no motion (a blocked step)"
            cases.append(
                {
                    "before": pose,
                    "after": after,
                    "depth": depth,
                    "_walls": layout.walls,
                    "_label": label,
                }
            )
    return cases


def _motion_diagnose(got, want, case):
    got = as_array(got)
    if got.shape != (3,):
        return "return the three numbers (p, t, z)."
    before, after, depth = case["before"], case["after"], case["depth"]
    turn = after[2] - before[2]
    if "turn" in case["_label"]:
        if close(got, [1 - want[0], want[1], want[2]]):
            return (
                "a left turn (a positive angle) brings into view what was on the left: a small p."
            )
        if close(got[0], 0.5 - turn / 2) or close(got[0], 0.5 + turn / 2):
            return "the shift of a pinhole image grows as the tangent of the angle, not the angle."
        if abs(got[2] - 1) > 1e-6:
            return "a turn does not change the size of what is seen: z = 1."
        return "for a turn, p follows from the turn angle, the difference of the two headings (radians)."
    if "step" in case["_label"]:
        d = float(np.hypot(*(after[:2] - before[:2])))
        if close(got[2], depth / (depth - d)):
            return "z is the side of the goal view inside the current one: it is at most 1."
        if close(got[2], d / depth):
            return "z is what is left of the view after the step, relative to the whole view."
        if not close(got[:2], [0.5, 0.5]):
            return "a straight step zooms about the image centre."
    if "no motion" in case["_label"]:
        return "two equal poses see the same view: the whole view, centred."
    return ""


MOTION_PTZ = Exercise(
    name="motion_ptz",
    notebook=NOTEBOOK,
    points=3,
    title="the PTZ label of one turn or one step",
    reference=reference_motion_ptz,
    cases=_motion_cases,
    compare=lambda got, want, case: compare_arrays(
        got, want, atol=1e-6, what="label value", index_names=("entry",)
    ),
    diagnose=_motion_diagnose,
    expected=_expected_motion,
)


# ------------------------------------------------------------------------------------------ ray_distance
def reference_ray_distance(origin, heading, walls):
    """``ptzlab.viz.topdown.ray_distances`` of one ray: metres to the nearest wall ahead, inf if none."""
    return float(ray_distances(walls, origin, [heading], far=np.inf)[0])


def _expected_ray(case):
    """In a room, the renderer's own ray caster (``cast_rays``, one centre column); else ``ray_distances``."""
    if case["_room"] is None:
        return reference_ray_distance(case["origin"], case["heading"], case["walls"])
    pose = np.array([[case["origin"][0], case["origin"][1], case["heading"]]], np.float64)
    return float(cast_rays(get_layout(case["_room"]), pose, 1)[0][0, 0])


def _ray_cases(rng):
    cases = []
    for room in _ROOMS:
        layout = get_layout(room)
        for pose in layout.sample_free_poses(8, rng):
            cases.append(
                {
                    "origin": pose[:2].copy(),
                    "heading": float(pose[2]),
                    "walls": layout.walls,
                    "_room": room,
                    "_label": f"{room}, from ({pose[0]:.2f}, {pose[1]:.2f}) heading "
                    f"{np.degrees(pose[2]):.0f} deg",
                }
            )
    one_wall = np.array([[2.0, -1.0, 2.0, 1.0]])
    cases.append(
        {
            "origin": np.zeros(2),
            "heading": np.pi,
            "walls": one_wall,
            "_room": None,
            "_label": "one wall behind the agent: nothing ahead",
        }
    )
    cases.append(
        {
            "origin": np.zeros(2),
            "heading": 0.0,
            "walls": one_wall,
            "_room": None,
            "_label": "one wall 2 m ahead",
        }
    )
    cases.append(
        {
            "origin": np.zeros(2),
            "heading": np.pi / 2,
            "walls": one_wall,
            "_room": None,
            "_label": "a ray parallel to the wall",
        }
    )
    return cases


def _ray_compare(got, want, case):
    got = as_array(got)
    if got.size != 1:
        raise Mismatch(f"expected one distance, got shape {got.shape}")
    got = got.reshape(())
    if np.isinf(want) or np.isinf(got):
        if not (np.isinf(want) and np.isinf(got) and got > 0):
            raise Mismatch(
                f"you gave {float(got):.4g} m where the ray hits nothing (expected inf)"
                if np.isinf(want)
                else f"you gave {float(got)} where a wall is {want:.3f} m away"
            )
        return
    compare_arrays(got, want, atol=2e-3, rtol=1e-4, what="distance")


def _ray_diagnose(got, want, case):
    got = float(as_array(got).reshape(-1)[0])
    walls, o, h = np.asarray(case["walls"]), np.asarray(case["origin"]), case["heading"]
    if not np.isfinite(want):
        return "a wall is hit only in front of the agent (a positive distance along the ray)."
    behind = reference_ray_distance(o, h + np.pi, walls)
    if got < 0 or (abs(got - behind) < 2e-3 and abs(behind - want) > 2e-3):
        return "you found a wall behind the agent: keep only hits at a positive distance along the ray."
    if got < want - 2e-3:
        return (
            "you hit a wall nearer than the nearest one: a ray hits a segment only between its two ends "
            "(check the position along the segment is in [0, 1]), not the whole line through it."
        )
    if got > want + 2e-3:
        return "a nearer wall is in the way: take the minimum over all walls that are hit."
    return ""


RAY_DISTANCE = Exercise(
    name="ray_distance",
    notebook=NOTEBOOK,
    points=3,
    title="a ray-wall intersection (the ray caster's core)",
    reference=reference_ray_distance,
    cases=_ray_cases,
    compare=_ray_compare,
    diagnose=_ray_diagnose,
    expected=_expected_ray,
)

# in the notebook's order
register(RAY_DISTANCE)
register(MOTION_PTZ)
