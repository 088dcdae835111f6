"""Calibrate the simulated novices on recorded unguided (free-mode) trials (``dsguide calibrate``).

Method: **minimum-distance estimation on trial features** (simulated method of moments on whole
distributions). Each trial, recorded or simulated, is reduced to observable features of the
robot's motion (:data:`FEATURES`, computed at the same 100 Hz rate for both); the population's
parameters (:data:`FITTED`, a subset of :class:`~dsguide.study.protocol.Population`) are chosen to
minimise

    D(theta) = sum_f (W1(sim_f, real_f) / IQR(real_f))^2 + sum_r ((r_sim - r_real) / SUCCESS_SCALE)^2

where ``W1`` is the first Wasserstein distance between the empirical distributions of feature
``f`` (:func:`scipy.stats.wasserstein_distance`), scaled by the spread of the real values, and
``r`` the outcome rates (:data:`RATES`: success, and ending on a wall).
The simulated trials use common random numbers (the same seeds in every
evaluation), so ``D`` is a deterministic function of ``theta``; it is minimised by a Latin-hypercube
search over the bounds followed by Nelder-Mead from the best point. Goodness of fit per feature:
the two-sample Kolmogorov-Smirnov statistic and p-value, and quantile-quantile plots.

Free mode identifies the hand's *plan and timing* — preferred speed and its spread between people,
how much of the demonstrated detour they remember (corner cut, plan error), motor noise, the start
latency (from the onset times), where they believe the goal is (from how far short the failed trials
end), how long they wait at rest before they press stop (from the share of a failed trial spent at
rest), their pauses (from the share of a successful one) and the pace (weakly, the extent) of their homing
phase (from the time the robot spends descending onto the target) — but not how a person responds to
a guidance force (``yield_``, its growth with ``adapt_time``, the co-contraction, that the homing phase
gives way to none), which never acts in free mode: those keep their literature values (``docs/study.md``).
The recorded robot's lag behind its command is measured in the logs (:func:`robot_lag`) and simulated
(``robot_lag``), not searched.
:func:`identifiability` reports how sharply the objective pins each fitted parameter.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import optimize, stats
from scipy.spatial import cKDTree

from .. import __version__
from ..control import FreeMode
from ..errors import UserError
from ..filtering import zero_phase_lowpass
from ..scene import Scene, dense_curve
from ..teleop.metrics import OnsetRule, jerk_rms
from ..teleop.trial import TrialLog, run_trial
from .protocol import Population
from .recorded_robot import commanded_path, robot_lag, robot_stall, stall_counts, stalled_samples

__all__ = [
    "FEATURES",
    "FEATURE_RATE",
    "FITTED",
    "CalibrationResult",
    "calibrate",
    "commanded_path",
    "identifiability",
    "load_free_trials",
    "robot_lag",
    "robot_stall",
    "short_of_minimum",
    "simulate_free",
    "stall_counts",
    "stalled_samples",
    "start_clipped",
    "time_in_bands",
    "trial_features",
]

FEATURE_RATE = 100.0
"""Features are computed from the robot path resampled to this rate [Hz] (the real logs' rate)."""
SPEED_CUTOFF = 3.0
"""Low-pass cut-off [Hz] of the positions before the peak speed is taken (as the jerk filter)."""
SUCCESS_SCALE = 0.1
"""A 10-point difference in success rate weighs as much as one real IQR of a feature."""
REST_SPEED = 0.01
APPROACH_BAND = (0.05, 0.20)
"""``approach_s`` is the time the robot spends this far from the goal [m]: the descent onto the target, the
final approach before the goal's tolerance (where the homing phase's pace shows)."""
"""A robot slower than this [m/s] (after the :data:`SPEED_CUTOFF` filter) is at rest (the rest shares)."""
FEATURES = {
    "time_s": ("execution time [s]", "successful"),
    "path_length_m": ("robot path length [m]", "successful"),
    "deviation_m": ("mean distance from the demonstration [m]", "all"),
    "peak_speed_m_s": ("peak robot speed [m/s]", "all"),
    "log_dimensionless_jerk": ("log dimensionless jerk", "successful"),
    "onset_s": ("trial start to motion onset [s]", "all"),
    "rest_share": ("share of the movement at rest", "successful"),
    "approach_s": ("time with the robot 5-20 cm from the goal [s]", "successful"),
    "end_distance_m": ("distance from the goal at a failed trial's end [m]", "failed"),
    "rest_share_failed": ("share of a failed trial's movement at rest", "failed"),
}
"""Observable features: name -> (label, which trials have it)."""
FITTED = {
    # name: (field of Population, "mean" or "cv", lower, upper, log-scale search)
    "speed": ("speed", "mean", 0.02, 0.25, True),
    "speed_cv": ("speed", "cv", 0.05, 1.0, False),
    "corner_cut": ("corner_cut", "mean", -0.8, 0.95, False),
    "plan_error": ("plan_error", "mean", 0.0, 0.08, False),
    "noise": ("noise", "mean", 0.02, 2.0, True),
    "start_delay": ("start_delay", "mean", 0.05, 2.0, True),
    "goal_error": ("goal_error", "mean", 0.0, 0.08, False),
    "clearance": ("clearance", "mean", 0.0, 0.08, False),
    "stop_dwell": ("stop_dwell", "mean", 0.2, 20.0, True),
    "pause_rate": ("pause_rate", "mean", 0.0, 0.5, False),
    "noise_at_rest": ("noise_at_rest", "mean", 0.0, 1.0, False),
    "submovement_time": ("submovement_time", "mean", 0.0, 2.0, False),
    "lead": ("lead", "mean", 0.01, 0.4, True),
    "homing_distance": ("homing_distance", "mean", 0.0, 0.3, False),
    "homing_pace": ("homing_pace", "mean", 0.15, 2.0, True),
}
"""The fitted parameters and their search bounds."""
FREE_MODE_BEHAVIOUR = {"cocontraction": (0.3, 0.3), "carry": (1.0, 0.0)}
"""What a calibration starts from beyond the textbook population, the responses to a guidance force
that free mode (which has none) cannot show, at their literature values (mean, cv): the co-contraction,
a doubling of the hand's stiffness at ~3 N of felt force [1/N] (Gomi & Osu 1998; Franklin et al. 2003),
and being carried ahead along one's own path accepted, not corrected (the minimal intervention
principle, Todorov & Jordan 2002)."""


# ---------------------------------------------------------------------------- features
def _resampled(log: TrialLog, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Time and robot positions at ``rate`` (every k-th sample of a faster log)."""
    dt = float(np.median(np.diff(log.t))) if len(log) > 1 else 1.0 / rate
    step = max(1, round(1.0 / (rate * dt)))
    return log.t[::step], log.xr[::step]


def trial_features(log: TrialLog, demonstration: np.ndarray, *, success: bool | None = None, goal=None) -> dict:
    """The observable features of one trial (robot side, from motion onset, at :data:`FEATURE_RATE`).

    Parameters
    ----------
    log : TrialLog
    demonstration : ndarray, shape (K, n)
        The demonstrated path (dense), robot frame.
    success : bool, optional
        Default: ``log.meta["outcome"] == "goal"``.
    goal : array_like, shape (n,), optional
        The goal, robot frame (for ``end_distance_m``; NaN without it).

    Returns
    -------
    dict
        ``success`` and the :data:`FEATURES` (NaN where a feature needs a successful trial).
    """
    if success is None:
        success = log.meta.get("outcome") == "goal"
    t, x = _resampled(log, FEATURE_RATE)
    t_start = float(t[0]) if len(t) else 0.0
    i0 = OnsetRule().index(x)
    t, x = t[i0:], x[i0:]
    out = {"success": bool(success)}
    if len(t) < 8:
        return {**out, **{f: math.nan for f in FEATURES}}
    dist, _ = cKDTree(demonstration).query(x)
    smooth = zero_phase_lowpass(x, FEATURE_RATE, SPEED_CUTOFF)
    speed = np.linalg.norm(np.diff(smooth, axis=0), axis=1) * FEATURE_RATE
    rest = float(np.mean(speed < REST_SPEED))
    _, ldj = jerk_rms(t, x)
    nan = math.nan
    approach = float(time_in_bands(x, goal, APPROACH_BAND, FEATURE_RATE)[0]) if success and goal is not None else nan
    out.update(
        time_s=float(t[-1] - t_start) if success else nan,  # from the trial's start (metrics.trial_metrics)
        path_length_m=float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum()) if success else nan,
        deviation_m=float(dist.mean()),
        peak_speed_m_s=float(speed.max()),
        log_dimensionless_jerk=float(ldj) if success else nan,
        onset_s=float(t[0] - t_start),
        rest_share=rest if success else nan,
        approach_s=approach,
        end_distance_m=float(np.linalg.norm(x[-1] - goal)) if (not success and goal is not None) else nan,
        rest_share_failed=nan if success else rest,
    )
    return out


def time_in_bands(x: np.ndarray, goal, edges, rate: float) -> np.ndarray:
    """Time [s] a path sampled at ``rate`` [Hz] spends in each band ``[edges[i], edges[i + 1])`` of distance from
    ``goal`` (``edges`` ascending; samples outside them are not counted)."""
    band = np.digitize(np.linalg.norm(np.asarray(x) - np.asarray(goal, dtype=float), axis=1), edges) - 1
    n = len(edges) - 1
    return np.bincount(band[(band >= 0) & (band < n)], minlength=n) / rate


MIN_TRIALS = 5
"""Fewest free-mode trial logs ``dsguide calibrate`` fits (the fit matches distributions)."""
START_TOLERANCE_M = 0.01
"""A trial whose recorded start is farther than this from the scene's start is of another task [m]."""


def load_free_trials(logdir, scene: Scene) -> list[dict]:
    """Features of every trial log (``*.csv``) in ``logdir``; the logs' outcomes say which succeeded.

    Raises
    ------
    ValueError
        If the folder has fewer than :data:`MIN_TRIALS` logs, a log is malformed (the error names the
        file and line), has no outcome or no samples, is not 2-D/3-D like the scene, is a guided trial
        (its meta names another controller or condition), or of another task (another scene name, or
        a start farther than :data:`START_TOLERANCE_M` from the scene's).
    """
    logdir = Path(logdir)
    if not logdir.is_dir():
        raise UserError(f"{logdir}: not a folder of trial logs")
    paths = sorted(p for p in logdir.glob("*.csv") if p.name != "trials.csv")
    if not paths:
        raise UserError(f"{logdir}: no trial logs (*.csv) found")
    demo = dense_curve(scene.waypoints)
    start = scene.mapping().x_r0
    rows = []
    for path in paths:
        log = TrialLog.load(path)
        meta = log.meta
        if log.dim != scene.dim:
            raise UserError(f"{path}: a {log.dim}-D log, but the scene is {scene.dim}-D")
        if meta.get("outcome") is None:
            raise UserError(f"{path}: no outcome in its '# meta:' line; calibration needs to know which trials succeeded")
        if len(log) < 2:
            raise UserError(f"{path}: {len(log)} samples: not a trial (an empty log cannot be a success or a failure)")
        controller, condition = meta.get("controller"), meta.get("condition")
        guided = [f"{k} {v!r}" for k, v, free in (("controller", controller, "FreeMode"), ("condition", condition, "FR"))
                  if v is not None and v != free]  # fmt: skip
        if guided:
            raise UserError(
                f"{path}: a guided trial ({', '.join(guided)} in its meta line); calibration fits free-mode trials only "
                "(a guided trial would fit the guidance as if it were the person)"
            )
        if meta.get("scene") is not None and meta["scene"] != scene.name:
            raise UserError(f"{path}: a trial of the scene {meta['scene']!r}, not of {scene.name!r} (pass --scene)")
        if meta.get("start") is not None:
            gap = float(np.linalg.norm(np.asarray(meta["start"], dtype=float) - start))
            if not gap <= START_TOLERANCE_M:
                raise UserError(
                    f"{path}: the trial started at {meta['start']}, {gap * 1e3:.0f} mm from the scene's start "
                    f"{start.tolist()}: another task (pass its --scene)"
                )
        rows.append({"file": path.name, "outcome": meta["outcome"], "robot_lag_s": robot_lag(log, scene.beta),
                     "robot_stall_s": robot_stall(log, scene.beta), **trial_features(log, demo, goal=scene.goal)})  # fmt: skip
    if len(rows) < MIN_TRIALS:  # after reading them: a malformed log is reported first, with its line
        raise UserError(
            f"{logdir}: {len(rows)} trial log(s); calibration needs at least {MIN_TRIALS} free-mode trials "
            "(a distribution of times, paths and outcomes, not one trial)"
        )
    return rows


# ---------------------------------------------------------------------------- simulation
def simulate_free(population: Population, scene: Scene, *, subjects: int, trials: int, seed: int, executor=None) -> list[dict]:
    """Features of free-mode trials of ``subjects`` simulated novices, ``trials`` each (seeded: common random numbers).

    ``executor`` (a ``concurrent.futures`` executor) runs the participants in parallel; the rows are the
    same, in the same order, as without it.
    """
    tasks = [(population, scene, s, trials, seed) for s in range(subjects)]
    if executor is None:
        parts = [_simulate_subject(*t) for t in tasks]
    else:
        parts = list(executor.map(_simulate_subject, *zip(*tasks, strict=True)))
    return [row for part in parts for row in part]


def _simulate_subject(population: Population, scene: Scene, s: int, trials: int, seed: int) -> list[dict]:
    """One simulated participant's free-mode trials (:func:`simulate_free`)."""
    demo = dense_curve(scene.waypoints)
    start = scene.starts["default"]
    ctrl = FreeMode(scene.dim)
    params = population.draw(np.random.default_rng([seed, s, 7]))
    op = population.operator(params)
    robot = population.follower(params)  # reset by every trial
    rows = []
    for k in range(trials):
        res = run_trial(scene, ctrl, op, start=start, seed=int(np.random.default_rng([seed, s, k]).integers(2**31)), record=False,
                        follower=robot)  # fmt: skip
        rows.append({"subject": s, "trial": k + 1, "outcome": res.outcome, "robot_stall_s": robot_stall(res.log, scene.beta),
                     **trial_features(res.log, demo, success=res.success, goal=scene.goal)})  # fmt: skip
    return rows


def _values(rows: list[dict], feature: str) -> np.ndarray:
    v = np.array([r[feature] for r in rows], dtype=float)
    return v[np.isfinite(v)]


def distance(sim: list[dict], real: list[dict]) -> tuple[float, dict]:
    """The calibration objective ``D`` and its terms (module docstring)."""
    terms = {}
    for f in FEATURES:
        a, b = _values(sim, f), _values(real, f)
        if b.size == 0:
            continue
        scale = max(float(np.subtract(*np.percentile(b, [75, 25]))), 1e-9)
        terms[f] = (stats.wasserstein_distance(a, b) / scale) ** 2 if a.size else 100.0
    for name, rate in RATES.items():
        terms[name] = ((rate(sim) - rate(real)) / SUCCESS_SCALE) ** 2
    return float(sum(terms.values())), terms


def _rate(rows: list[dict], which) -> float:
    return float(np.mean([which(r) for r in rows])) if rows else 0.0


RATES = {
    "success": lambda rows: _rate(rows, lambda r: r["success"]),
    "collision": lambda rows: _rate(rows, lambda r: r.get("outcome") == "collision"),
}
"""The outcome rates the objective matches, each weighted as the success rate (:data:`SUCCESS_SCALE`):
how often trials succeed, and how often they end on a wall (a failure that stopped short is the rest)."""


def goodness_of_fit(sim: list[dict], real: list[dict]) -> dict:
    """Per feature: medians, quartiles, W1, the KS statistic and p-value; the success rates."""
    out = {}
    for f in FEATURES:
        a, b = _values(sim, f), _values(real, f)
        entry = {"n_real": int(b.size), "n_sim": int(a.size)}
        if a.size and b.size:
            ks = stats.ks_2samp(a, b)
            entry.update(
                real_quartiles=np.percentile(b, [25, 50, 75]).tolist(),
                sim_quartiles=np.percentile(a, [25, 50, 75]).tolist(),
                wasserstein=float(stats.wasserstein_distance(a, b)),
                ks_statistic=float(ks.statistic),
                ks_p=float(ks.pvalue),
            )
        out[f] = entry
    for name, rate in RATES.items():
        out[name] = {"real": rate(real), "sim": rate(sim) if sim else math.nan, "n_real": len(real), "n_sim": len(sim)}
    return out


# ---------------------------------------------------------------------------- fit
def _population(base: Population, u: np.ndarray, names=None) -> Population:
    """The population at normalised coordinates ``u`` in [0, 1]^k (:data:`FITTED` order); with ``names``,
    only those parameters move (the others keep ``base``'s values exactly, not their round trip)."""
    changes: dict = {}
    for name, ui, (field, part, lo, hi, log_scale) in zip(FITTED, np.clip(u, 0.0, 1.0), FITTED.values(), strict=True):
        if names is not None and name not in names:
            continue
        value = _unit_value(float(ui), lo, hi, log_scale)
        mean, cv = changes.get(field, getattr(base, field))
        changes[field] = (value, cv) if part == "mean" else (mean, value)
    return replace(base, **changes)


def _coordinates(population: Population) -> np.ndarray:
    """The normalised coordinates in [0, 1]^k of a population's :data:`FITTED` values (clipped to the bounds)."""
    values = fitted_values(population)
    return np.array([_unit_coordinate(values[name], lo, hi, log_scale) for name, (_f, _p, lo, hi, log_scale) in FITTED.items()])


def fitted_values(population: Population) -> dict:
    """The :data:`FITTED` parameters of a population, by name."""
    return {name: getattr(population, field)[0 if part == "mean" else 1] for name, (field, part, *_) in FITTED.items()}


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    population : Population
        The fitted population (the unfitted fields as in the starting population).
    objective : float
        ``D`` at the fit.
    terms : dict
        Its terms per feature.
    history : list of float
        ``D`` of every evaluation, in order.
    real, simulated : list of dict
        Per-trial features of the recorded trials and of the fitted population's simulated trials.
    fit : dict
        :func:`goodness_of_fit` at the fit.
    settings : dict
        Budget, subjects, trials per subject, seed, wall time.
    identifiability : dict
        :func:`identifiability` at the fit.
    """

    population: Population
    objective: float
    terms: dict
    history: list
    real: list
    simulated: list
    fit: dict
    settings: dict
    identifiability: dict


def calibrate(
    real: list[dict],
    scene: Scene,
    *,
    start: Population | None = None,
    budget: int = 120,
    subjects: int = 40,
    trials: int = 3,
    seed: int = 0,
    progress=None,
    executor=None,
    fit=None,
) -> CalibrationResult:
    """Fit the novice population to recorded free-mode trials (module docstring).

    Parameters
    ----------
    real : list of dict
        Features of the recorded trials (:func:`load_free_trials`).
    scene : Scene
        The task the trials were recorded on.
    start : Population, optional
        The population whose :data:`FITTED` fields are fitted, and the search's first candidate (default:
        the textbook one with :data:`FREE_MODE_BEHAVIOUR`).
    budget : int
        Evaluations of the objective (half Latin-hypercube search, half Nelder-Mead); >= 2.
    subjects, trials : int
        Simulated participants and trials each per evaluation.
    seed : int
        Seeds the simulated participants (the same in every evaluation).
    progress : callable, optional
        Called with ``(done, total)`` after each evaluation, ``total = budget + 2 k`` for ``k`` fitted
        parameters: the fit, then the identifiability profile.
    executor : concurrent.futures.Executor, optional
        Runs each evaluation's participants in parallel (the same result as without it).
    fit : sequence of str, optional
        The :data:`FITTED` parameters to fit (default: all); the others keep the ``start`` population's values.
    """
    if not (isinstance(budget, int) and budget >= 2):
        raise UserError(f"calibrate: budget must be an integer >= 2, got {budget!r}")
    for name, value in (("subjects", subjects), ("trials", trials)):
        if not (isinstance(value, int) and value >= 1):
            raise UserError(f"calibrate: {name} must be a positive integer, got {value!r}")
    if not real:
        raise UserError("calibrate: no recorded trials")
    base = start or replace(Population(), **FREE_MODE_BEHAVIOUR)
    lags = [r["robot_lag_s"] for r in real if math.isfinite(r.get("robot_lag_s", math.nan))]
    if lags:  # the recorded robot's lag, measured (not searched): the simulated people drive the same robot
        base = replace(base, robot_lag=(float(np.median(lags)), 0.0))
    names = list(FITTED) if fit is None else list(fit)
    unknown = [n for n in names if n not in FITTED]
    if unknown or not names:
        raise UserError(f"calibrate: fit must name some of {list(FITTED)}, got {list(names)!r}")
    free = [list(FITTED).index(n) for n in names]
    u_start = _coordinates(base)  # a value outside its search range starts at the nearer bound (start_clipped)

    def full(v) -> np.ndarray:
        u = u_start.copy()
        u[free] = v
        return u

    t0 = time.perf_counter()
    history: list[float] = []
    best: dict = {"D": math.inf}

    def evaluate(u: np.ndarray) -> tuple[float, dict, list]:
        sim = simulate_free(_population(base, u, names), scene, subjects=subjects, trials=trials, seed=seed, executor=executor)
        return (*distance(sim, real), sim)

    k = len(free)
    total = budget + 2 * k  # the fit, then the profile's two neighbours per fitted parameter

    def objective(u: np.ndarray) -> float:
        D, terms, sim = evaluate(u)
        history.append(D)
        if D < best["D"]:
            best.update(D=D, u=np.clip(u, 0, 1), terms=terms, sim=sim)
        if progress:
            progress(min(len(history), budget), total)
        return D

    profiled = 0

    def profile_point(u: np.ndarray) -> float:
        nonlocal profiled
        profiled += 1
        if progress:
            progress(min(budget + profiled, total), total)
        return evaluate(u)[0]

    n_search = max(1, budget // 2)
    objective(u_start)  # the starting population itself is a candidate (a warm start: --start)
    for v in stats.qmc.LatinHypercube(d=k, seed=seed).random(n_search - 1):
        objective(full(v))
    left = budget - n_search
    if left > 0:
        optimize.minimize(
            lambda v: objective(full(v)),
            best["u"][free],
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * k,
            options={"maxfev": left, "initial_simplex": _simplex(best["u"][free]), "xatol": 1e-3, "fatol": 1e-3},
        )
    population = _population(base, best["u"], names)
    profile = identifiability(best["u"], best["D"], profile_point, names=names)
    if progress:
        progress(total, total)  # a neighbour at a bound needs no evaluation
    return CalibrationResult(
        population=population,
        objective=best["D"],
        terms=best["terms"],
        history=history,
        real=real,
        simulated=best["sim"],
        fit=goodness_of_fit(best["sim"], real),
        settings={
            "budget": budget,
            "evaluations": len(history),
            "profile_evaluations": profiled,
            "subjects": subjects,
            "trials_per_subject": trials,
            "seed": seed,
            "wall_time_s": time.perf_counter() - t0,
            "robot_lag_s": base.robot_lag[0],
            "robot_lag_quartiles_s": np.percentile(lags, [25, 50, 75]).tolist() if lags else None,
            "start_clipped": {k: v for k, v in start_clipped(base).items() if k in names},
        },
        identifiability=profile,
    )


IDENTIFIABILITY_STEP = 0.1
"""The profile's step: a tenth of each fitted parameter's search range (normalised coordinates)."""
PINNED_RISE = 0.1
"""A parameter is *pinned* by the data when moving it one step either way raises D by more than 10 % (*one-sided*
when one way does)."""
DESCENT_FALL = 0.01
"""A profile step that lowers D by more than this share says the search stopped short of a minimum there."""


def identifiability(u0: np.ndarray, D0: float, objective, step: float = IDENTIFIABILITY_STEP, names=None) -> dict:
    """How sharply the objective pins each fitted parameter: a profile through the fit.

    For each parameter, ``D`` one ``step`` below and above the fit (the others held; clipped to the
    bounds) and the curvature ``(D- + D+ - 2 D0) / step^2``; only the parameters in ``names`` (default
    all of :data:`FITTED`). ``pinned`` is true when both neighbours
    raise ``D`` by more than :data:`PINNED_RISE`, ``shape`` is ``"pinned"``, ``"one-sided"`` (one neighbour
    does) or ``"flat"``; a flat profile means the free-mode data say little about that parameter (its value is
    then the search's, not the data's). ``descent`` is how much a neighbour lowers ``D`` (0 if none does):
    above :data:`DESCENT_FALL`, the search stopped short of a minimum along that parameter.

    Returns
    -------
    dict
        name -> ``{"value", "lower", "upper", "D_lower", "D_upper", "rise_lower", "rise_upper",
        "curvature", "pinned", "shape", "descent"}`` (``lower``/``upper`` in the parameter's units).
    """
    out = {}
    for i, (name, (_field, _part, lo, hi, log_scale)) in enumerate(FITTED.items()):
        if names is not None and name not in names:  # not fitted: nothing to profile
            continue
        D = []
        values = []
        for sign in (-1.0, 1.0):
            u = np.array(u0, dtype=float)
            u[i] = min(1.0, max(0.0, u[i] + sign * step))
            D.append(float(objective(u)) if u[i] != u0[i] else D0)
            values.append(_unit_value(u[i], lo, hi, log_scale))
        rise = [(d - D0) / max(abs(D0), 1e-12) for d in D]
        shape = "pinned" if min(rise) > PINNED_RISE else "one-sided" if max(rise) > PINNED_RISE else "flat"
        out[name] = {
            "value": _unit_value(float(u0[i]), lo, hi, log_scale),
            "lower": values[0],
            "upper": values[1],
            "D_lower": D[0],
            "D_upper": D[1],
            "rise_lower": rise[0],
            "rise_upper": rise[1],
            "curvature": (D[0] + D[1] - 2.0 * D0) / step**2,
            "pinned": shape == "pinned",
            "shape": shape,
            "descent": max(0.0, -min(rise)),
        }
    return out


def short_of_minimum(profile: dict) -> dict:
    """The parameters of an :func:`identifiability` profile along which a step lowers ``D`` by more than
    :data:`DESCENT_FALL`: name -> the share it falls."""
    return {k: v["descent"] for k, v in profile.items() if v["descent"] > DESCENT_FALL}


def start_clipped(population: Population) -> dict:
    """The :data:`FITTED` values of a start population outside their search ranges: name -> (value, where the
    search starts: the nearer bound)."""
    out = {}
    for name, value in fitted_values(population).items():
        _field, _part, lo, hi, _log = FITTED[name]
        if not lo <= value <= hi:
            out[name] = (value, min(max(value, lo), hi))
    return out


def _unit_value(ui: float, lo: float, hi: float, log_scale: bool) -> float:
    """A parameter's value at normalised coordinate ``ui`` of its search range."""
    return math.exp(math.log(lo) + ui * (math.log(hi) - math.log(lo))) if log_scale else lo + ui * (hi - lo)


def _unit_coordinate(value: float, lo: float, hi: float, log_scale: bool) -> float:
    """The inverse of :func:`_unit_value`: a value's normalised coordinate in its search range (clipped to it)."""
    v = min(max(value, lo), hi)
    return (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo)) if log_scale else (v - lo) / (hi - lo)


def _simplex(u0: np.ndarray, step: float = 0.15) -> np.ndarray:
    """A Nelder-Mead start simplex around ``u0`` inside [0, 1]^k."""
    pts = [u0]
    for i in range(u0.size):
        p = u0.copy()
        p[i] = p[i] + step if p[i] + step <= 1.0 else p[i] - step
        pts.append(p)
    return np.array(pts)


def _descent_lines(profile: dict) -> list[str]:
    """The population file's header lines on the directions that still lower ``D`` (none when the search converged)."""
    short = short_of_minimum(profile)
    if not short:
        return []
    where = ", ".join(f"{k} (D {-100 * v:.1f} % a step away)" for k, v in short.items())
    return [f"# Not at a minimum along: {where}.", "# That is the search's budget, not the data: a larger --budget, or this "
            "file as --start, continues it."]  # fmt: skip


def population_toml(result: CalibrationResult, source: str) -> str:
    """The fitted population as a ``[population]`` TOML file, with how it was fitted in its header."""
    pop = result.population
    lines = [
        "# A simulated-novice population calibrated by `dsguide calibrate` on recorded free-mode trials.",
        f"# Data: {source} ({len(result.real)} trials, success rate {result.fit['success']['real']:.2f}).",
        f"# Fitted: {', '.join(result.identifiability)} (minimum-distance fit of trial features: {', '.join(FEATURES)}, "
        "and the outcome rates).",
        f"# Objective D = {result.objective:.4g} after {result.settings['evaluations']} evaluations of "
        f"{result.settings['subjects']} x {result.settings['trials_per_subject']} simulated trials; dsguide {__version__}.",
        "# Literature values, not fitted: the response to guidance, which free mode cannot show (yield_, carry, cocontraction,",
        "# cocontraction_time; in the homing phase the hand gives way to no guidance), and what it shows too weakly (stiffness,",
        "# damping, delay, pause_time), and the cv of every parameter whose cv is not fitted.",
        f"# Measured, not searched: the recorded robot trails its command by a first-order lag, robot_lag = "
        f"{pop.robot_lag[0]:.3g} s (median over the trials).",
        "# Pinned by the data (profile):",
        "# "
        + "; ".join(
            f"{shape}: " + (", ".join(k for k, v in result.identifiability.items() if v["shape"] == shape) or "none")
            for shape in ("pinned", "one-sided", "flat")
        )
        + ".",
        *_descent_lines(result.identifiability),
        "",
        "[population]",
    ]
    for f in pop.__dataclass_fields__:
        mean, cv = getattr(pop, f)
        lines.append(f"{f} = {{mean = {mean:.6g}, cv = {cv:.6g}}}")
    return "\n".join(lines) + "\n"
