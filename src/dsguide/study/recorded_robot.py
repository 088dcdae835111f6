"""The recorded robot of a trial log: how far it trails its command (a first-order lag) and when it stopped
following it (a stall). ``dsguide calibrate`` measures both in the real logs: the lag becomes the simulated
robot's (``robot_lag``), the stalls are reported beside the simulated ones (``docs/study.md``, robot stalls).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, signal

from ..teleop.trial import LaggedFollower, TrialLog

__all__ = ["LAG_RANGE", "STALL_GAP", "STALL_HOLD", "STALL_SPEED", "commanded_path", "robot_lag", "robot_stall", "stall_counts",
           "stalled_samples"]  # fmt: skip

LAG_RANGE = (0.005, 3.0)
"""The robot lags :func:`robot_lag` searches [s]."""


def commanded_path(log: TrialLog, beta: float) -> np.ndarray:
    """Where the log's master commanded the robot: the master mapped to the robot frame (eq. 6), anchored at
    the first sample (the robot's first position)."""
    return log.xr[0] + (log.xm - log.xm[0]) / beta


def robot_lag(log: TrialLog, beta: float) -> float:
    """How far the recorded robot trails its command: the time constant [s] of the first-order lag
    (:class:`~dsguide.teleop.trial.LaggedFollower`) that best turns the command (the master mapped
    to the robot frame, eq. 6, from the first sample) into the recorded robot path, least squares
    after a constant offset; NaN for a log too short to tell.

    The real study's arm trailed the master by ~0.5-0.8 s: every robot-side feature of a recorded
    trial is seen through that lag, so the calibration simulates the same robot."""
    if len(log) < 20:
        return math.nan
    dt = float(np.median(np.diff(log.t)))
    cmd = commanded_path(log, beta)

    def misfit(tau: float) -> float:
        a = LaggedFollower(tau).step_share(dt)
        lagged = signal.lfilter([a], [1.0, a - 1.0], cmd - cmd[0], axis=0) + cmd[0]
        r = log.xr - lagged
        return float(np.mean(np.sum((r - r.mean(0)) ** 2, axis=1)))

    fit = optimize.minimize_scalar(misfit, bounds=LAG_RANGE, method="bounded", options={"xatol": 1e-3})
    return float(fit.x)


STALL_SPEED = 0.01
"""A robot slower than this [m/s] is still (:func:`robot_stall`)."""
STALL_GAP = 0.03
"""A still robot farther than this from its command [m] ... (:func:`robot_stall`)"""
STALL_HOLD = 0.5
"""... for at least this long [s] has stopped following it. A first-order lag as slow as the slowest of the
real logs (:func:`robot_lag`: 0.56-1.19 s) moves at ``STALL_GAP / 1.2`` = 25 mm/s at that distance: a lagging
follower never stalls; the real study's arm did, in most failed free-mode trials (``docs/study.md``)."""


def robot_stall(log: TrialLog, beta: float) -> float:
    """When the robot stopped following its command: the start [s, from the first sample] of the first
    stretch of :data:`STALL_HOLD` in which it moved slower than :data:`STALL_SPEED` with its command (the
    master mapped to the robot frame, eq. 6, from the first sample) farther than :data:`STALL_GAP`; NaN if
    it never did.

    A robot that follows (ideally or with a first-order lag) moves toward a command that far away; one
    that stays put has met something its command does not know about (a contact of the arm, a joint
    limit, its controller's limits). Speeds are backward differences of the logged positions, so a log at
    any rate gives the same answer to within a sample.
    """
    if len(log) < 3:
        return math.nan
    need = max(1, round(STALL_HOLD / float(np.median(np.diff(log.t)))))
    run = np.convolve(stalled_samples(log, beta).astype(np.int64), np.ones(need, dtype=np.int64), mode="valid")
    full = np.flatnonzero(run == need)  # windows of STALL_HOLD stalled throughout
    return round(float(log.t[full[0] + 1] - log.t[0]), 9) if full.size else math.nan  # no float noise in the files


def stalled_samples(log: TrialLog, beta: float) -> np.ndarray:
    """Per sample after the first, whether the robot is still (slower than :data:`STALL_SPEED`, a backward
    difference) with its command (:func:`commanded_path`) farther than :data:`STALL_GAP`; :func:`robot_stall`
    is the first :data:`STALL_HOLD` of them in a row."""
    speed = np.linalg.norm(np.diff(log.xr, axis=0), axis=1) / np.diff(log.t)
    return (speed < STALL_SPEED) & (np.linalg.norm(log.xr[1:] - commanded_path(log, beta)[1:], axis=1) > STALL_GAP)


def stall_counts(rows: list[dict]) -> dict:
    """How many failed and successful trials of ``rows`` (rows of :func:`load_free_trials` or the simulation's)
    have a :func:`robot_stall`: ``{"failed": [stalled, of], "successful": [stalled, of]}``."""
    out = {}
    for label, success in (("failed", False), ("successful", True)):
        group = [r for r in rows if bool(r["success"]) == success]
        out[label] = [sum(1 for r in group if math.isfinite(r.get("robot_stall_s", math.nan))), len(group)]
    return out
