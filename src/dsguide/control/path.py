"""Reference paths for the guidance controllers (SPEC 5): integral curves resampled by arc length."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import defaults
from ..ds.integrate import ds_attractor, integrate, point_function
from ..native import twin

__all__ = ["open_loop_reference", "reference_path", "resample_by_arc_length"]


def resample_by_arc_length(curve: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a polyline into ``N = ceil(L / spacing)`` equal-length segments (SPEC 5).

    Parameters
    ----------
    curve : ndarray, shape (K, n)
        Dense polyline from the start to the attractor.
    spacing : float
        Target segment length ``dl`` [m].

    Returns
    -------
    ndarray, shape (N + 1, n)
        ``x_0 = curve[0], ..., x_N = curve[-1]``; ``N >= 1``.
    """
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(s[-1])
    N = max(1, math.ceil(L / spacing - 1e-9))
    if L == 0.0:
        return np.vstack([curve[0], curve[-1]])
    targets = np.linspace(0.0, L, N + 1)
    out = np.column_stack([np.interp(targets, s, curve[:, j]) for j in range(curve.shape[1])])
    out[0], out[-1] = curve[0], curve[-1]
    return out


def reference_path(
    ds: Callable,
    x0,
    *,
    spacing: float = defaults.PATH_SPACING,
    dt: float = defaults.PATH_DT,
    method: str = "rk4",
    attractor=None,
) -> tuple[np.ndarray, np.ndarray]:
    """The VSDS reference path: the integral curve of ``ds`` from ``x0``, resampled.

    Parameters
    ----------
    ds : callable
        First-order DS with an ``attractor`` (or pass ``attractor``).
    x0 : array_like, shape (n,)
        Start [m].
    spacing : float
        ``dl``: arc length between resampled points [m].
    dt : float
        Integration step [s].
    method : {"rk4", "euler"}
    attractor : array_like, shape (n,), optional
        Default ``ds.attractor``.

    Returns
    -------
    points : ndarray, shape (N + 1, n)
        Equidistant points ``x_0 = x0 ... x_N = x*``.
    curve : ndarray, shape (K, n)
        The dense integral curve.
    """
    curve = integrate(ds, x0, attractor=attractor, dt=dt, method=method)
    return resample_by_arc_length(curve, spacing), curve


def open_loop_reference(
    ds: Callable, x0, *, rate: float, max_duration: float, tol: float, attractor=None, native: bool = False
) -> np.ndarray:
    """A time-indexed reference integrated in open loop at ``rate`` (Euler, SPEC 10).

    Sample ``k`` is the state at ``t0 + k / rate``; the integration stops once the state
    is within ``tol`` of the attractor (the reference is then held) or after
    ``max_duration`` seconds.

    Parameters
    ----------
    ds : callable
        First-order DS.
    x0 : array_like, shape (n,)
        Start [m].
    rate : float
        Samples per second [Hz].
    max_duration : float
        Longest reference [s].
    tol : float
        Stop within this distance of the attractor [m].
    attractor : array_like, shape (n,), optional
        Default ``ds.attractor``.
    native : bool
        Integrate in the core with the DS's native twin where it has one (a learned model): the
        same Euler steps, equal to the Python loop within the twin's tolerance (1e-12 m/s per step).

    Returns
    -------
    ndarray, shape (K, n)
    """
    xstar = ds_attractor(ds, attractor, "open_loop_reference")
    if native:
        try:
            fast = twin(ds)
        except TypeError:  # a twin the core cannot build (a base DS it does not know)
            fast = None
        if fast is not None:  # the same Euler loop in the core
            return fast.open_loop(np.asarray(x0, dtype=float), 1.0 / rate, int(max_duration * rate), xstar, float(tol))
    f = point_function(ds)
    dt = 1.0 / rate
    x = np.array(x0, dtype=float)
    out = [x.copy()]
    tol2 = tol * tol
    for _ in range(int(max_duration * rate)):
        e = x - xstar
        if e @ e <= tol2:
            break
        x = x + dt * f(x)
        out.append(x)
    return np.array(out)
