"""Per-trial metrics of the user study (SPEC 14), computed from a trial log.

Definitions (``docs/algorithms.md``, section 14):

* **motion onset**: the first sample at which the robot is farther than
  :data:`ONSET_DISTANCE` from where the trial started (:class:`OnsetRule`). A speed
  threshold on one-sample differences fires on sensor noise in real logs (within the
  first 20 ms) while the device moves its first millimetre after ~0.3 s; a distance
  is robust to noise below it.
* **execution time** ``time_s``: the trial's start (its first sample: the go signal) to the goal
  (successful trials; NaN otherwise), as the reference implementation times a trial: its loop's
  clock starts at "Starting the movement" and stops at the goal. On the real study's 16 successful
  free-mode logs this gives the authors' recorded times within 18 ms on average (largest 36 ms); from
  the motion onset it would be 0.85 s shorter. Sensor noise before the motion cannot move it.
* **movement time** ``movement_time_s``: onset to the goal (the reaction and start-up excluded).
  Scenario summaries report the whole trial as ``duration_s`` instead.
* **jerk**: zero-phase filter of the robot positions (SPEC 2, MATLAB padding),
  differentiate, filter again, up to the third derivative; RMS of the magnitude from
  onset to the end (for a failed trial, to :data:`FAILED_TRIAL_SHARE` of the log).
* **effort** ``int |u_h|^2 dt`` and **opposition** ``int max(0, -u_h . u_c) dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from ..filtering import zero_phase_lowpass
from ..scene import Scene
from .trial import OUTCOMES, TrialLog

__all__ = [
    "FAILED_TRIAL_SHARE",
    "MIN_JERK_SAMPLES",
    "ONSET_DISTANCE",
    "OnsetRule",
    "cut_at_outcome",
    "jerk_rms",
    "jerk_span",
    "live_event",
    "scene_outcome",
    "trial_metrics",
]

FAILED_TRIAL_SHARE = 0.8
"""A failed trial's jerk is computed over its first 80 % (reference implementation)."""
ONSET_DISTANCE = 0.002
"""Motion onset: the robot is this far from its starting position [m] (robot side; 0.67 mm on the
master with beta = 1/3, above the 0.02-0.66 mm jitter of the real study's logs at rest)."""
MIN_JERK_SAMPLES = 8
"""Fewer samples than this give no jerk (NaN): three filtered derivatives need a few points."""


@dataclass(frozen=True)
class OnsetRule:
    """Motion onset by distance from the start (robust to sensor noise below ``distance``).

    Parameters
    ----------
    distance : float
        [m], robot side.
    """

    distance: float = ONSET_DISTANCE

    def __post_init__(self) -> None:
        if not (math.isfinite(self.distance) and self.distance > 0):
            raise UserError(f"OnsetRule: distance must be a positive number of metres, got {self.distance!r}")

    def index(self, positions: np.ndarray) -> int:
        """Index of the first sample farther than ``distance`` from the first one (0 if it never moves that far)."""
        if positions.shape[0] == 0:
            return 0
        d = np.linalg.norm(positions - positions[0], axis=1)
        moved = np.flatnonzero(d > self.distance)
        return int(moved[0]) if moved.size else 0


def jerk_rms(t: np.ndarray, positions: np.ndarray) -> tuple[float, float]:
    """RMS jerk magnitude [m/s^3] and the log dimensionless jerk of a motion (SPEC 14).

    As the reference implementation: filter the positions (zero-phase Butterworth,
    SPEC 2, MATLAB's padding), differentiate, filter again, up to the third derivative.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Times [s], uniformly sampled.
    positions : ndarray, shape (T, n)
        [m].

    Returns
    -------
    rms : float
        NaN for fewer than :data:`MIN_JERK_SAMPLES` samples.
    log_dimensionless : float
        ``-log(T^5 / L^2 * int |jerk|^2 dt)`` with duration ``T`` and path length ``L``.
    """
    if len(t) < MIN_JERK_SAMPLES:
        return math.nan, math.nan
    fs = 1.0 / float(np.median(np.diff(t)))
    d = zero_phase_lowpass(positions, fs, who="jerk")
    for _ in range(3):
        d = zero_phase_lowpass(np.gradient(d, t, axis=0), fs, who="jerk")
    mag2 = np.einsum("ij,ij->i", d, d)
    T = float(t[-1] - t[0])
    L = float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))
    integral = float(np.trapezoid(mag2, t))
    ldj = -math.log(T**5 / L**2 * integral) if L > 0 and integral > 0 else math.nan
    return math.sqrt(float(mag2.mean())), ldj


def event_check(scene: Scene, time_limit: float | None = None):
    """The test :func:`live_event` makes, built once for a loop that asks it every tick: ``event(x_r, t)``
    with ``x_r`` a list of floats (no numpy call per tick; the collision test is :meth:`Scene.collision_check`).

    Parameters
    ----------
    scene : Scene
    time_limit : float, optional
        [s] (default the scene's).
    """
    goal, tol2, n = scene.goal.tolist(), scene.goal_tolerance**2, scene.dim
    touches = scene.collision_check()
    limit = scene.time_limit if time_limit is None else time_limit

    def event(x_r, t: float) -> str | None:
        if sum((x_r[i] - goal[i]) ** 2 for i in range(n)) <= tol2:
            return "goal"
        if touches(x_r):
            return "collision"
        if t >= limit:
            return "timeout"
        return None

    return event


def live_event(scene: Scene, x_r, t: float, time_limit: float | None = None) -> str | None:
    """What ends a live trial now: ``goal``, ``collision``, ``timeout`` or None.

    A watcher of a running loop calls it at display rate with the robot position ``x_r`` [m] and
    the loop time ``t`` [s] (the time limit defaults to the scene's); :func:`cut_at_outcome` then
    scores the whole log. A loop that asks every tick builds :func:`event_check` once instead.
    """
    return event_check(scene, time_limit)(np.asarray(x_r, dtype=float).tolist(), t)


def cut_at_outcome(log: TrialLog, scene: Scene, reason: str) -> tuple[TrialLog, str]:
    """A live trial's log cut at its first event (:func:`scene_outcome`) and its outcome.

    The log decides: a watcher notices an event a few milliseconds after the tick it happened
    in. Where the log holds no event, ``reason`` (why the watcher stopped the loop) is the outcome.
    """
    if not len(log):
        return log, reason
    outcome, last = scene_outcome(log, scene)
    return log.head(last + 1), reason if outcome == "stopped" else outcome


def scene_outcome(log: TrialLog, scene: Scene) -> tuple[str, int]:
    """Score a log against a scene: ``(outcome, last index)``.

    The first sample at which the end-effector touches a collider gives ``"collision"``,
    the first within the goal tolerance ``"goal"``; after the scene's time limit the
    trial is a ``"timeout"``; a log that ends before any of these was ``"stopped"``.
    """
    if log.dim != scene.dim:
        raise UserError(f"the log is {log.dim}-D, the scene {scene.source} is {scene.dim}-D")
    touches = scene.collision_check()
    tol2 = scene.goal_tolerance**2
    t0 = float(log.t[0]) if len(log) else 0.0
    for k, x in enumerate(log.xr.tolist()):
        if log.t[k] - t0 > scene.time_limit:
            return "timeout", k
        if touches(x):
            return "collision", k
        if sum((a - b) ** 2 for a, b in zip(x, scene.goal.tolist(), strict=True)) <= tol2:
            return "goal", k
    return "stopped", len(log) - 1


def jerk_span(positions: np.ndarray, success: bool, onset: OnsetRule = OnsetRule()) -> tuple[int, int]:
    """The samples ``[start, end)`` a trial's jerk is computed over (SPEC 14): from the motion onset to the end,
    a failed trial's first :data:`FAILED_TRIAL_SHARE` (at least :data:`MIN_JERK_SAMPLES`)."""
    T = len(positions)
    return onset.index(positions), T if success else max(MIN_JERK_SAMPLES, int(FAILED_TRIAL_SHARE * T))


def trial_metrics(log: TrialLog, *, scene: Scene | None = None, onset: OnsetRule = OnsetRule()) -> dict:
    """The SPEC 14 metrics of one trial.

    Parameters
    ----------
    log : TrialLog
    scene : Scene, optional
        Score the log against this scene's boxes, goal and time limit
        (:func:`scene_outcome`); the log is cut at the event. Without it the outcome is
        the log's ``meta["outcome"]``, which must then be present.
    onset : OnsetRule

    Returns
    -------
    dict
        ``success`` (bool), ``outcome`` (one of :data:`~dsguide.teleop.trial.OUTCOMES`),
        ``onset_s`` (onset time from the log's start [s]), ``time_s`` (the log's start to the
        goal [s]; NaN for a failed trial), ``movement_time_s`` (onset to the goal [s]; NaN for a
        failed trial), ``jerk`` (RMS jerk of the robot [m/s^3]; first 80 %
        of a failed trial), ``log_dimensionless_jerk``, ``effort`` (``int |u_h|^2 dt``
        [N^2 s]) and ``opposition`` (``int max(0, -u_h . u_c) dt`` [N^2 s]).

    Raises
    ------
    ValueError
        If the log has no outcome and no scene is given, or is empty.
    """
    if len(log) == 0:
        raise UserError("the trial log has no samples")
    if log.meta.get("outcome") == "void":
        raise UserError(f"a void trial ({log.meta.get('void', 'no reason given')}) is no trial: it is not scored")
    if scene is not None:
        outcome, last = scene_outcome(log, scene)
        T = last + 1
    else:
        outcome = log.meta.get("outcome")
        if outcome is None:
            raise UserError(
                "the trial log has no outcome (its '# meta:' line is missing or has no 'outcome'); "
                "score it against a scene instead (dsguide metrics --scene FILE)"
            )
        if outcome not in OUTCOMES:
            raise UserError(f"unknown outcome {outcome!r}; expected one of {list(OUTCOMES)}")
        T = len(log)
    success = outcome == "goal"
    t, xr = log.t[:T], log.xr[:T]
    i0, end = jerk_span(xr, success, onset)
    jerk, ldj = jerk_rms(t[i0:end], xr[i0:end])
    dt = float(np.median(np.diff(t))) if T > 1 else 0.0
    uh, uc = log.uh[:T], log.uc[:T]
    effort = float(np.sum(np.einsum("ij,ij->i", uh, uh)) * dt)
    opposition = float(np.sum(np.maximum(0.0, -np.einsum("ij,ij->i", uh, uc))) * dt)
    return {
        "success": success,
        "outcome": outcome,
        "onset_s": float(t[i0] - t[0]),
        "time_s": float(t[-1] - t[0]) if success else math.nan,
        "movement_time_s": float(t[-1] - t[i0]) if success else math.nan,
        "jerk": jerk,
        "log_dimensionless_jerk": ldj,
        "effort": effort,
        "opposition": opposition,
    }
