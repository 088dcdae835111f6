"""Where a simulated person's plan may go: a dense curve through their waypoints, inside the device's reach
(:data:`PLAN_MARGIN` from its end stops) and clear of the scene's boxes (:func:`keep_clear`).

The operators of :mod:`dsguide.teleop.operators` build their plans with these; the trial runner uses
:func:`device_reach` to centre the device.
"""

from __future__ import annotations

import numpy as np

from ..scene import PATH_SAMPLE, Scene, dense_curve

__all__ = ["PLAN_MARGIN", "device_reach", "keep_clear", "waypoint_path", "within_reach"]

PLAN_MARGIN = 0.005
"""How far inside the device's end stops [m, master side] an operator keeps their plan: a person who
knows the device does not plan a motion through its mechanical limit (where the handle would stop and
their intention with it), they follow along it."""


def device_reach(scene: Scene, dim: int) -> np.ndarray:
    """Half the extent per axis [m, master side] of the scene's device workspace (centred on the origin, as
    :class:`~dsguide.teleop.device.MasterDevice` has it) that a plan may use: :data:`PLAN_MARGIN` inside
    the end stops (at least half the workspace)."""
    half = 0.5 * np.asarray(scene.device["workspace"], dtype=float)[:dim]
    return np.maximum(half - PLAN_MARGIN, 0.5 * half)


def within_reach(plan: np.ndarray, scene: Scene, mapping) -> np.ndarray:
    """The master-side ``plan`` kept :data:`PLAN_MARGIN` inside the scene's device workspace (centred on
    the origin, as :class:`~dsguide.teleop.device.MasterDevice` has it), the box widened to hold the
    plan's start and the task's goal; repeated points after the clip dropped."""
    reach = device_reach(scene, plan.shape[1])
    goal = mapping.to_master(scene.goal)
    lo = np.minimum.reduce([-reach, plan[0], goal])
    hi = np.maximum.reduce([reach, plan[0], goal])
    clipped = np.clip(plan, lo, hi)
    if np.array_equal(clipped, plan):
        return plan
    keep = np.concatenate([[True], np.linalg.norm(np.diff(clipped, axis=0), axis=1) > 1e-12])
    keep[-1] = True
    return clipped[keep]


def waypoint_path(waypoints: np.ndarray, spacing: float = PATH_SAMPLE) -> np.ndarray:
    """A dense PCHIP curve through waypoints, chord-length parameterised (:func:`~dsguide.scene.dense_curve`)."""
    return dense_curve(waypoints, spacing)


def keep_clear(scene: Scene, path: np.ndarray, clearance: float) -> np.ndarray:
    """``path`` (robot frame) with every point closer than ``clearance`` to a collider (beyond the end-effector's
    radius) pushed straight away from the collider's nearest point to that distance, box by box; the push
    fades in linearly over ``3 clearance`` from both ends (the start and the goal stay put)."""
    out = np.array(path, dtype=float)
    ends = np.minimum(np.linalg.norm(out - out[0], axis=1), np.linalg.norm(out - out[-1], axis=1))
    weight = np.clip(ends / (3.0 * clearance), 0.0, 1.0)
    reach = clearance + scene.end_effector_radius
    for box in scene.colliders:
        nearest = np.clip(out, box.lo, box.hi)
        away = out - nearest
        d = np.linalg.norm(away, axis=1)
        inside = d < 1e-12
        if inside.any():  # through the nearest face
            depth = np.minimum(out[inside] - box.lo, box.hi - out[inside])
            axis = np.argmin(depth, axis=1)
            sign = np.where(np.take_along_axis(out[inside] - box.lo, axis[:, None], 1)[:, 0]
                            < np.take_along_axis(box.hi - out[inside], axis[:, None], 1)[:, 0], -1.0, 1.0)  # fmt: skip
            away[inside] = 0.0
            away[inside, axis] = sign
            nearest[inside, axis] = np.where(sign < 0, box.lo[axis], box.hi[axis])
            d[inside] = 1.0
        push = (d < reach) & (weight > 0)
        if push.any():
            unit = away[push] / d[push, None]
            target = nearest[push] + unit * reach
            out[push] += weight[push, None] * (target - out[push])
    return out
