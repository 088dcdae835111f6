"""The motion-generation job: learn an LMDS from demonstrations and summarise it.

Used by ``dsguide learn`` and ``dsguide demo``; kept apart from the CLI so that it can
be called and tested from Python.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

from . import task
from .data import default_demonstration
from .demos import Demonstration
from .ds import LinearDS, ModulatedDS, converges, integrate
from .gp import GaussianProcess

__all__ = ["DEFAULT_N_POINTS", "GRID_POINTS", "LearnResult", "learn", "motion_summary"]

DEFAULT_N_POINTS = 200
"""Samples per demonstration after preprocessing (reference implementation: 200)."""
GRID_POINTS = 20
"""Starts per axis of the convergence grid over the workspace."""


@dataclass
class LearnResult:
    """What :func:`learn` produced."""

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
    raw = [default_demonstration()] if demos is None else list(demos)
    if attractor is None:
        attractor = task.ATTRACTOR if demos is None else np.mean([d.positions[-1] for d in raw], axis=0)
    t0 = time.perf_counter()
    processed = [d.preprocess(n_points=n_points) for d in raw]
    t1 = time.perf_counter()
    model = ModulatedDS.fit(processed, LinearDS(attractor), gp=gp, optimize=optimize)
    t2 = time.perf_counter()
    return LearnResult(model, processed, raw, t2 - t1, {"preprocess_s": t1 - t0, "fit_s": t2 - t1})


def motion_summary(model: ModulatedDS, demos: list[Demonstration], bounds=task.WORKSPACE, grid: int = GRID_POINTS) -> dict:
    """Numbers that say how good a learned DS is on its demonstrations.

    Returns a JSON-ready dict: training-set size and hyperparameters; per demonstration
    the largest distance of the reproduced integral curve from the demonstration (and
    back), and the median velocity error on the demonstration points outside the goal
    region; the share of starts on a ``grid x grid`` grid over ``bounds`` (2-D only)
    whose integral curves reach the attractor.
    """
    out = {
        "dimension": model.dim,
        "n_training_points": model.n_points,
        "gp": {"sf": model.gp.sf, "l": model.gp.l, "sn2": model.gp.sn2},
        "straight_radius_m": model.straight_radius,
        "demonstrations": [],
    }
    for d in demos:
        curve = integrate(model, d.positions[0], method="rk4", dt=0.01)
        D = cdist(curve, d.positions)
        outside = np.linalg.norm(d.positions - model.attractor, axis=1) >= model.r_goal
        err = np.linalg.norm(model(d.positions[outside]) - d.velocities[outside], axis=1)
        out["demonstrations"].append(
            {
                "name": d.name,
                "curve_to_demo_max_m": float(D.min(axis=1).max()),
                "demo_to_curve_max_m": float(D.min(axis=0).max()),
                "velocity_error_median_m_s": float(np.median(err)) if err.size else 0.0,
            }
        )
    if model.dim == 2:
        xs = np.linspace(bounds[0], bounds[1], grid)
        ys = np.linspace(bounds[2], bounds[3], grid)
        starts = np.array([[x, y] for x in xs for y in ys])
        ok = converges(model, starts)
        out["grid_convergence"] = float(ok.mean())
        out["grid_starts"] = int(ok.size)
    return out
