"""Learning from demonstrations: the batch fit (SPEC 2-4) and incremental learning (Algorithm 1, SPEC 9)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

from . import defaults
from .data import default_demonstration
from .demos import Demonstration
from .ds.linear import LinearDS
from .ds.modulated import ModulatedDS
from .errors import UserError
from .gp import GaussianProcess
from .task import ATTRACTOR

__all__ = ["DEFAULT_N_POINTS", "LearnResult", "LearningReport", "incremental_update", "learn"]

DEFAULT_N_POINTS = 200
"""Samples per demonstration after preprocessing (reference implementation: 200)."""


@dataclass
class LearnResult:
    """What :func:`learn` produced: the model, the preprocessed and raw demonstrations, timings [s]."""

    model: ModulatedDS
    demos: list[Demonstration]
    raw: list[Demonstration]
    fit_time_s: float
    timings: dict = field(default_factory=dict)


def learn(
    demos: list[Demonstration] | None = None,
    *,
    attractor=None,
    n_points: int = DEFAULT_N_POINTS,
    gp: GaussianProcess | None = None,
    optimize: bool = False,
) -> LearnResult:
    """Preprocess demonstrations (SPEC 2) and fit a :class:`ModulatedDS` (SPEC 3).

    Parameters
    ----------
    demos : list of Demonstration, optional
        Raw demonstrations; default: the built-in demonstration of the paper's task.
    attractor : array_like, optional
        Global attractor; default: the task's goal for the built-in demonstration,
        otherwise the mean of the demonstrations' last positions.
    n_points : int
        Samples per demonstration after resampling.
    gp, optimize
        Passed to :meth:`ModulatedDS.fit`.
    """
    if not (isinstance(n_points, int) and n_points >= 2):
        raise UserError(f"learn: n_points must be an integer of at least 2, got {n_points!r}")
    raw = [default_demonstration()] if demos is None else list(demos)
    if not raw:
        raise UserError("learn: no demonstrations given")
    if attractor is None:
        attractor = ATTRACTOR if demos is None else np.mean([d.positions[-1] for d in raw], axis=0)
    t0 = time.perf_counter()
    processed = [d.preprocess(n_points=n_points) for d in raw]
    t1 = time.perf_counter()
    model = ModulatedDS.fit(processed, LinearDS(attractor), gp=gp, optimize=optimize)
    t2 = time.perf_counter()
    return LearnResult(model, processed, raw, t2 - t1, {"preprocess_s": t1 - t0, "fit_s": t2 - t1})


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
    speed_threshold: float | None = None,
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
    speed_threshold : float, optional
        ``Delta1``: for ``speed_test="relative"`` (the reference implementation) a share of the
        demonstrated speed, ``| |v| - |v*| | / |v|`` (default
        :data:`~dsguide.defaults.SPEED_ERROR_THRESHOLD`); for ``"difference"`` (the paper's
        Algorithm 1) ``|v| - |v*|`` in m/s (default :data:`~dsguide.defaults.SPEED_DIFFERENCE_THRESHOLD`).
    angle_threshold : float
        ``Delta2`` [rad].
    speed_test : {"relative", "difference"}

    Returns
    -------
    LearningReport
    """
    if speed_test not in ("relative", "difference"):
        raise UserError(f"incremental_update: speed_test must be 'relative' or 'difference', got {speed_test!r}")
    if speed_threshold is None:
        speed_threshold = defaults.SPEED_ERROR_THRESHOLD if speed_test == "relative" else defaults.SPEED_DIFFERENCE_THRESHOLD
    if demo.dim != model.dim:
        raise UserError(f"demonstration {demo.name!r}: has dimension {demo.dim}, the model has {model.dim}")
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
