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
RELEASE_SECONDS = 25.0
"""Simulated time of the release test in :func:`guidance_summary` [s]."""
RELEASE_OFFSET = 0.5
"""The release test starts this many kernel widths off the path."""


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


def release(controller, x0, seconds: float, *, device=None) -> tuple[np.ndarray, np.ndarray]:
    """Let the master go at ``x0`` with no human force; returns its positions and the injected energy over time.

    Parameters
    ----------
    controller : Controller
        Reset beforehand.
    x0 : array_like, shape (n,)
        Master start [m].
    seconds : float
        Simulated time [s].
    device : MasterDevice, optional
        Default: the SPEC 11 device with an unbounded workspace.

    Returns
    -------
    positions : ndarray, shape (T, n)
    injected : ndarray, shape (T,)
        ``sum u_c . dx`` up to each step [J].
    """
    from .teleop import MasterDevice

    x0 = np.asarray(x0, dtype=float)
    dev = device or MasterDevice(x0.size, workspace=[np.inf] * x0.size)
    dev.reset(x0)
    out = np.empty((int(seconds * dev.rate), x0.size))
    injected = np.empty(out.shape[0])
    total = 0.0
    for k in range(out.shape[0]):
        f = controller.tick(dev.t, dev.x, dev.v).force.copy()
        before = dev.x
        dev.step(f)
        total += float(f @ (dev.x - before))
        out[k], injected[k] = dev.x, total
    return out, injected


def guidance_summary(vsds, build_time_s: float) -> dict:
    """Numbers describing a VSDS controller: size, stiffness range, tunnel, and a release test.

    The release test lets the simulated master (SPEC 11) go half a spacing off the
    path's first quarter with no human force and reports where it comes to rest.
    """
    from .control import VSDS

    i = max(1, vsds.n_attractors // 4)
    t = vsds.directions[i]
    offset = np.zeros(vsds.dim)
    offset[:2] = [-t[1], t[0]] if vsds.dim == 2 else [0.0, 0.0]
    x0 = vsds.attractors[i] + RELEASE_OFFSET * vsds.widths[i] * offset
    vsds.reset(vsds.mapping.x_m0)
    free = VSDS(vsds.ds, vsds.x_r0, vsds.mapping, tunnel=False, variance=vsds.variance_fn)
    free.reset(vsds.mapping.x_m0)
    positions, injected = release(free, x0, RELEASE_SECONDS)
    rest = float(np.linalg.norm(positions[-1] - free.goal) / vsds.mapping.beta)
    return {
        "n_attractors": vsds.n_attractors,
        "path_length_m": vsds.length_remote,
        "k_perp_min_N_m": float(vsds.k_perp.min()),
        "k_perp_max_N_m": float(vsds.k_perp.max()),
        "mean_variance": vsds.mean_variance,
        "tunnel_threshold": vsds.threshold,
        "build_time_s": build_time_s,
        "release_rest_distance_to_goal_m": rest,
        "release_injected_energy_J": float(injected[-1]),
    }


def expert_demonstration(scene, seed: int = 0):
    """The expert demonstrates the scene's waypoints in free mode; returns the robot's recorded motion.

    For the embedded default scene :func:`learn` uses the built-in demonstration file
    instead (the same kind of data, fixed for reproducibility).
    """
    from .control import FreeMode
    from .demos import Demonstration
    from .teleop.operators import Expert
    from .teleop.trial import run_trial

    start = scene.waypoints[0]
    trial = run_trial(scene, FreeMode(scene.dim), Expert(), start=start, seed=seed, record=False)
    if not trial.success:
        raise ValueError(f"{scene.source}: the expert's demonstration through the waypoints ended in a {trial.outcome}")
    return Demonstration(trial.log.t, trial.log.xr, name="expert")


def run_scenarios(scene, model, progress=None, seed: int = 0) -> tuple[dict, dict]:
    """The paper's experiments on a scene (section 3.1-3.2).

    Returns
    -------
    metrics : dict
        ``{"normal": ..., "normal_second": ..., "refine_far_start": ..., "refine_obstacle": ...}``
        (the last two only when the scene has a ``far`` start / scenario obstacles).
    results : dict
        The :class:`~dsguide.teleop.scenarios.ScenarioResult` objects, same keys.
    """
    from contextlib import nullcontext

    from .teleop.scenarios import normal_execution, refinement

    stage = progress.stage if progress is not None else (lambda label: nullcontext())
    results = {}
    with stage("normal execution (paper Fig. 5)"):
        results["normal"] = normal_execution(scene, model, "default", seed)
        if "second" in scene.starts:
            results["normal_second"] = normal_execution(scene, model, "second", seed)
    if "far" in scene.starts:
        with stage("refinement case 1: far start (Fig. 6a-b)"):
            results["refine_far_start"] = refinement(scene, model, scene.starts["far"], seed=seed)
    if scene.scenario_obstacles:
        with stage("refinement case 2: new obstacle (Fig. 6c-e)"):
            results["refine_obstacle"] = refinement(
                scene, model, scene.starts["default"], obstacles=scene.scenario_obstacles, seed=seed
            )
    return {k: v.summary for k, v in results.items()}, results
