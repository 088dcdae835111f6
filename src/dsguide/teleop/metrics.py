"""Per-trial metrics of the user study (SPEC 14), computed from a trial log."""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from .. import defaults
from .trial import TrialLog

__all__ = ["FAILED_TRIAL_SHARE", "jerk_rms", "trial_metrics"]

FAILED_TRIAL_SHARE = 0.8
"""A failed trial's jerk is computed over its first 80 % (reference implementation)."""


def _filtered(x: np.ndarray, fs: float) -> np.ndarray:
    b, a = signal.butter(defaults.FILTER_ORDER, min(defaults.FILTER_CUTOFF_HZ, 0.45 * fs), fs=fs)
    return signal.filtfilt(b, a, x, axis=0, padlen=min(3 * max(len(a), len(b)), x.shape[0] - 1))


def jerk_rms(t: np.ndarray, positions: np.ndarray) -> tuple[float, float]:
    """RMS jerk magnitude [m/s^3] and the log dimensionless jerk of a motion (SPEC 14).

    As the reference implementation: filter the positions (zero-phase Butterworth,
    SPEC 2), differentiate, filter again, up to the third derivative.

    Returns
    -------
    rms : float
    log_dimensionless : float
        ``-log(T^5 / L^2 * int |jerk|^2 dt)`` with duration ``T`` and path length ``L``.
    """
    if len(t) < 8:
        return math.nan, math.nan
    fs = 1.0 / float(np.median(np.diff(t)))
    d = _filtered(positions, fs)
    for _ in range(3):
        d = _filtered(np.gradient(d, t, axis=0), fs)
    mag2 = np.einsum("ij,ij->i", d, d)
    T = float(t[-1] - t[0])
    L = float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))
    integral = float(np.trapezoid(mag2, t))
    ldj = -math.log(T**5 / L**2 * integral) if L > 0 and integral > 0 else math.nan
    return math.sqrt(float(mag2.mean())), ldj


def trial_metrics(log: TrialLog, onset_speed: float = defaults.MOTION_ONSET_SPEED) -> dict:
    """The SPEC 14 metrics of one trial.

    Returns
    -------
    dict
        ``success`` (bool, from ``log.meta["outcome"]``), ``time_s`` (motion onset — the
        first robot speed above ``onset_speed`` — to the goal; NaN for a failed trial),
        ``jerk`` (RMS jerk of the robot [m/s^3]; first 80 % of a failed trial),
        ``log_dimensionless_jerk``, ``effort`` (``int |u_h|^2 dt`` [N^2 s]) and
        ``opposition`` (``int max(0, -u_h . u_c) dt`` [N^2 s]: fighting the guidance).
    """
    success = log.meta.get("outcome") == "goal"
    t = log.t
    speed = np.linalg.norm(log.vr, axis=1)
    moving = np.flatnonzero(speed > onset_speed)
    onset = float(t[moving[0]]) if moving.size else float(t[0])
    end = len(t) if success else max(8, int(FAILED_TRIAL_SHARE * len(t)))
    sl = slice(int(np.searchsorted(t, onset)), end)
    jerk, ldj = jerk_rms(t[sl], log.xr[sl])
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    effort = float(np.sum(np.einsum("ij,ij->i", log.uh, log.uh)) * dt)
    opposition = float(np.sum(np.maximum(0.0, -np.einsum("ij,ij->i", log.uh, log.uc))) * dt)
    return {
        "success": success,
        "time_s": float(t[-1] - onset) if success else math.nan,
        "jerk": jerk,
        "log_dimensionless_jerk": ldj,
        "effort": effort,
        "opposition": opposition,
    }
