"""Integral curves of first-order DS (SPEC 5) and grids for streamline plots."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import defaults
from ..errors import UserError

__all__ = ["ConvergenceError", "converges", "ds_attractor", "integrate", "point_function", "rk4_step", "velocity_grid"]

_METHODS = ("euler", "rk4")


class ConvergenceError(RuntimeError):
    """An integral curve did not reach the attractor within the step cap."""


def point_function(ds: Callable) -> Callable:
    """The cheapest one-point evaluator of a DS: its unchecked ``_one`` when it has one.

    dsguide's DS classes expose ``_one(x)`` for a validated ``(n,)`` point (no shape
    checks, used in integration and control loops); any other callable is wrapped.
    """
    one = getattr(ds, "_one", None)
    if one is not None:
        return one

    def one(x):
        return np.asarray(ds(x), dtype=float)

    return one


def rk4_step(f: Callable, x: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``xdot = f(x)``; ``x`` may be one point or a batch."""
    k1 = f(x)
    k2 = f(x + (0.5 * dt) * k1)
    k3 = f(x + (0.5 * dt) * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def ds_attractor(ds: Callable, attractor=None, who: str = "dsguide") -> np.ndarray:
    """The attractor of a DS: ``attractor`` when given, else ``ds.attractor``; a ``ValueError`` when neither exists.

    Parameters
    ----------
    ds : callable
        The DS.
    attractor : array_like, optional
        Overrides ``ds.attractor``.
    who : str
        Named in the error message.
    """
    if attractor is None:
        attractor = getattr(ds, "attractor", None)
        if attractor is None:
            raise UserError(f"{who}: the DS has no 'attractor' attribute; pass attractor=...")
    out = np.asarray(attractor, dtype=float)
    if out.ndim != 1 or not np.isfinite(out).all():
        raise UserError(f"{who}: the attractor must be a finite vector, got {attractor!r}")
    return out


def _resolve(ds: Callable, attractor, who: str) -> tuple[np.ndarray, Callable]:
    return ds_attractor(ds, attractor, who), point_function(ds)


def _check_common(dt: float, tol: float, max_steps: int, method: str, who: str) -> None:
    if not (dt > 0 and math.isfinite(dt)):
        raise UserError(f"{who}: dt must be a positive number of seconds, got {dt!r}")
    if not tol > 0:
        raise UserError(f"{who}: tol must be positive, got {tol!r}")
    if int(max_steps) < 1:
        raise UserError(f"{who}: max_steps must be at least 1, got {max_steps!r}")
    if method not in _METHODS:
        raise UserError(f"{who}: method must be one of {_METHODS}, got {method!r}")


def integrate(
    ds: Callable,
    x0,
    *,
    attractor=None,
    dt: float = defaults.INTEGRATION_DT,
    tol: float = defaults.INTEGRATION_TOL,
    max_steps: int = defaults.INTEGRATION_MAX_STEPS,
    method: str = "euler",
    shortcut: bool = True,
) -> np.ndarray:
    """Integral curve of ``xdot = ds(x)`` from ``x0`` to the attractor (SPEC 5).

    Parameters
    ----------
    ds : callable
        First-order DS ``(n,) -> (n,)``, e.g. :class:`LinearDS` or :class:`ModulatedDS`.
    x0 : array_like, shape (n,)
        Start [m].
    attractor : array_like, shape (n,), optional
        Default ``ds.attractor``.
    dt : float
        Step [s] (reference implementation: Euler, 0.002 s).
    tol : float
        Stop when ``|x - x*| <= tol`` [m]; the attractor is appended as the last point.
    max_steps : int
        Step cap: a curve that has not arrived by then raises :class:`ConvergenceError`.
    method : {"euler", "rk4"}
        Fixed-step scheme.
    shortcut : bool
        If the DS reports a ``straight_radius`` (the region around the attractor where
        its integral curves are straight segments), stop on entering it and append the
        attractor: this skips the exponential tail that is most of a naive
        integration's steps. The result is the same polyline geometry.

    Returns
    -------
    ndarray, shape (K, n)
        The curve, from ``x0`` to the attractor inclusive.

    Raises
    ------
    ConvergenceError
        When the step cap is reached or the state becomes non-finite.
    """
    who = "integrate"
    _check_common(dt, tol, max_steps, method, who)
    xstar, f = _resolve(ds, attractor, who)
    x = np.array(x0, dtype=float)
    if x.shape != xstar.shape:
        raise UserError(f"{who}: x0 must have shape {xstar.shape}, got {x.shape}")
    if not np.isfinite(x).all():
        raise UserError(f"{who}: x0 must be finite, got {x!r}")
    stop = max(tol, float(getattr(ds, "straight_radius", 0.0)) if shortcut else tol)
    stop2 = stop * stop
    cap = float(getattr(ds, "max_speed", math.inf) or math.inf)
    reach = float(np.linalg.norm(x - xstar)) - stop
    if reach > cap * dt * int(max_steps):  # fail fast: no curve under the speed cap can arrive in time
        raise ConvergenceError(
            f"{who}: the start {x.tolist()} is {reach + stop:.3g} m from the attractor; at the speed cap {cap:g} m/s "
            f"that takes at least {reach / cap:.3g} s, more than max_steps * dt = {int(max_steps) * dt:.3g} s"
        )
    path = [x.copy()]
    rk4 = method == "rk4"
    for step in range(int(max_steps)):
        e = x - xstar
        if e @ e <= stop2:
            if e @ e > 0.0:
                path.append(xstar.copy())
            return np.array(path)
        x = rk4_step(f, x, dt) if rk4 else x + dt * f(x)
        if not np.isfinite(x).all():
            raise ConvergenceError(f"{who}: the state became non-finite after {step + 1} steps from {path[0].tolist()}")
        path.append(x)
    dist = float(np.linalg.norm(x - xstar))
    speed = float(np.linalg.norm(f(x)))
    raise ConvergenceError(
        f"{who}: did not reach the attractor within {max_steps} steps of {dt} s from {path[0].tolist()}: "
        f"final distance {dist:.3g} m, final speed {speed:.3g} m/s"
        + (" (a spurious attractor?)" if speed < 1e-6 else " (raise max_steps or dt?)")
    )


def converges(
    ds: Callable,
    X0,
    *,
    attractor=None,
    dt: float = defaults.CONVERGENCE_DT,
    tol: float = defaults.CONVERGENCE_TOL,
    max_steps: int = defaults.CONVERGENCE_MAX_STEPS,
    method: str = "rk4",
) -> np.ndarray:
    """Whether the integral curves from many starts reach the attractor (vectorised).

    All starts are integrated together with the DS's batch call; none raises. No
    shortcut is taken: each curve must come within ``tol`` of the attractor.

    Parameters
    ----------
    ds : callable
        Batch-capable DS ``(k, n) -> (k, n)``.
    X0 : array_like, shape (k, n)
        Starts [m].
    attractor : array_like, shape (n,), optional
        Default ``ds.attractor``.
    dt, tol, max_steps, method
        As in :func:`integrate` (defaults are coarser: RK4, 0.02 s, 1 mm).

    Returns
    -------
    ndarray of bool, shape (k,)
    """
    who = "converges"
    _check_common(dt, tol, max_steps, method, who)
    xstar, _ = _resolve(ds, attractor, who)
    X = np.array(X0, dtype=float)
    if X.ndim != 2 or X.shape[1] != xstar.size:
        raise UserError(f"{who}: X0 must have shape (k, {xstar.size}), got {X.shape}")
    done = np.zeros(X.shape[0], dtype=bool)
    tol2 = tol * tol
    for _ in range(int(max_steps)):
        e = X - xstar
        done |= np.einsum("ij,ij->i", e, e) <= tol2
        live = ~done & np.isfinite(X).all(axis=1)
        if not live.any():
            break
        Z = X[live]
        X[live] = rk4_step(ds, Z, dt) if method == "rk4" else Z + dt * ds(Z)
    return done


def velocity_grid(ds: Callable, bounds, resolution: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Velocities on a regular 2-D grid, for :func:`matplotlib.pyplot.streamplot`.

    Parameters
    ----------
    ds : callable
        Batch-capable 2-D DS.
    bounds : (xmin, xmax, ymin, ymax)
        Grid extent [m].
    resolution : int
        Points per axis.

    Returns
    -------
    xs, ys : ndarray, shapes (resolution,)
    U, V : ndarray, shape (resolution, resolution)
        Velocity components, indexed ``[iy, ix]``.
    """
    xmin, xmax, ymin, ymax = map(float, bounds)
    if not (xmin < xmax and ymin < ymax):
        raise UserError(f"velocity_grid: bounds must be (xmin, xmax, ymin, ymax) with min < max, got {bounds}")
    xs, ys = np.linspace(xmin, xmax, resolution), np.linspace(ymin, ymax, resolution)
    gx, gy = np.meshgrid(xs, ys)
    V = np.asarray(ds(np.column_stack([gx.ravel(), gy.ravel()])))
    return xs, ys, V[:, 0].reshape(gx.shape), V[:, 1].reshape(gx.shape)
