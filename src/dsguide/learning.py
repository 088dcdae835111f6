"""Incremental learning with a sparsity criterion (Algorithm 1, SPEC 9)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist

from . import defaults
from .demos import Demonstration
from .ds.modulated import ModulatedDS

__all__ = ["LearningReport", "incremental_update"]


@dataclass
class LearningReport:
    """What one incremental update did."""

    removed: int
    added: int
    considered: int
    n_points: int

    def as_dict(self) -> dict:
        return {
            "points_removed": self.removed,
            "points_added": self.added,
            "points_considered": self.considered,
            "n_points": self.n_points,
        }


def incremental_update(
    model: ModulatedDS,
    demo: Demonstration,
    *,
    knowledge_radius: float = defaults.KNOWLEDGE_RADIUS,
    speed_threshold: float = defaults.SPEED_ERROR_THRESHOLD,
    angle_threshold: float = defaults.ANGLE_ERROR_THRESHOLD,
    speed_test: str = "relative",
) -> LearningReport:
    """Refine a :class:`ModulatedDS` with a new demonstration (Algorithm 1).

    1. Remove every GP point within ``knowledge_radius`` of any new point (its
       knowledge is obsolete).
    2. For each new point in order (those within ``r_goal`` of the attractor are
       skipped), predict the velocity with the current model, including the points
       added so far; add the point if the speed error or the direction error exceeds
       its threshold.

    Parameters
    ----------
    model : ModulatedDS
        Updated in place (O(M^2) per point).
    demo : Demonstration
        Preprocessed (velocities are estimated when absent).
    knowledge_radius : float
        ``r_th`` [m].
    speed_threshold : float
        ``Delta1``: relative speed error ``| |v| - |v*| | / |v|`` (``speed_test="relative"``, the
        reference implementation) or the paper's ``|v| - |v*|`` in m/s (``"difference"``).
    angle_threshold : float
        ``Delta2`` [rad].
    speed_test : {"relative", "difference"}

    Returns
    -------
    LearningReport
    """
    if speed_test not in ("relative", "difference"):
        raise ValueError(f"incremental_update: speed_test must be 'relative' or 'difference', got {speed_test!r}")
    if demo.dim != model.dim:
        raise ValueError(f"demonstration {demo.name!r}: has dimension {demo.dim}, the model has {model.dim}")
    X = demo.positions
    V = demo.velocity_estimate()
    removed = 0
    if model.n_points:
        near = (cdist(model.X, X) <= knowledge_radius).any(axis=1)
        removed = int(near.sum())
        if removed:
            model.remove(np.flatnonzero(near))
    added = considered = 0
    for x, v in zip(X, V, strict=True):
        if np.linalg.norm(x - model.attractor) < model.r_goal:
            continue
        considered += 1
        pred = model(x)
        sv, sp = float(np.linalg.norm(v)), float(np.linalg.norm(pred))
        if sv < model.min_speed:
            continue
        if speed_test == "relative":
            speed_bad = abs(sv - sp) / sv > speed_threshold
        else:
            speed_bad = sv - sp >= speed_threshold
        cos = float(v @ pred) / (sv * sp) if sp > 0 else -1.0
        angle_bad = math.acos(min(1.0, max(-1.0, cos))) > angle_threshold
        if speed_bad or angle_bad:
            before = model.n_points
            model.add(x[None, :], v[None, :])
            added += model.n_points - before
    return LearningReport(removed, added, considered, model.n_points)
