"""Trajectory-comparison metrics of the LASA benchmark (definitions and sources in ``docs/lasa.md``)."""

from __future__ import annotations

import numpy as np

from ..errors import UserError

__all__ = ["cosine_error", "dtw_distance", "frechet_distance", "swept_error_area", "velocity_rmse"]


def velocity_rmse(pred: np.ndarray, vel: np.ndarray) -> float:
    """``sqrt(mean_i |f(x_i) - v_i|^2)`` over demonstration states (Figueroa & Billard 2018)."""
    d = np.asarray(pred) - np.asarray(vel)
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", d, d))))


def cosine_error(pred: np.ndarray, vel: np.ndarray, eps: float = 1e-12) -> float:
    """Mean ``1 - cos`` of the angle between predicted and demonstrated velocities (Figueroa & Billard 2018)."""
    pred, vel = np.asarray(pred), np.asarray(vel)
    num = np.einsum("ij,ij->i", pred, vel)
    den = np.linalg.norm(pred, axis=1) * np.linalg.norm(vel, axis=1)
    ok = den > eps
    return float(np.mean(1.0 - num[ok] / den[ok])) if ok.any() else float("nan")


def _shoelace(poly: np.ndarray) -> float:
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1))


def swept_error_area(demo: np.ndarray, repro: np.ndarray) -> float:
    """Swept error area between two 2-D curves paired point by point (Khansari-Zadeh & Billard 2014).

    ``demo`` and ``repro`` have the same number of points, paired by index (the
    reproduction sampled at the demonstration's time stamps). The area is the sum over
    consecutive pairs of the quadrilaterals ``(d_k, d_k+1, r_k+1, r_k)`` (shoelace formula).
    """
    demo, repro = np.asarray(demo, dtype=float), np.asarray(repro, dtype=float)
    if demo.shape != repro.shape or demo.shape[1] != 2:
        raise UserError(f"swept_error_area: need two (T, 2) curves of equal length, got {demo.shape} and {repro.shape}")
    quads = np.stack([demo[:-1], demo[1:], repro[1:], repro[:-1]], axis=1)
    return float(np.sum(_shoelace(quads)))


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping with the symmetric step pattern (1,0), (0,1), (1,1) and Euclidean costs.

    Returns the cost of the optimal warping path divided by ``len(a) + len(b)`` (a per-point
    distance, comparable between curves of different lengths). O(n m) memory and time.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cost = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    n, m = cost.shape
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):  # row by row; the inner minimum over the row is a running scan
        prev, row, c = D[i - 1], D[i], cost[i - 1]
        diag_up = np.minimum(prev[:-1], prev[1:]) + c  # from (i-1, j-1) or (i-1, j)
        acc = np.inf
        for j in range(1, m + 1):
            acc = min(diag_up[j - 1], acc + c[j - 1])
            row[j] = acc
    return float(D[n, m] / (n + m))


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Discrete Fréchet distance (Eiter & Mannila 1994) between two polylines."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    n, m = d.shape
    ca = np.empty((n, m))
    ca[0, 0] = d[0, 0]
    ca[0, 1:] = np.maximum.accumulate(d[0, 1:].clip(min=d[0, 0]))
    ca[1:, 0] = np.maximum.accumulate(d[1:, 0].clip(min=d[0, 0]))
    for i in range(1, n):
        for j in range(1, m):
            ca[i, j] = max(min(ca[i - 1, j], ca[i - 1, j - 1], ca[i, j - 1]), d[i, j])
    return float(ca[n - 1, m - 1])
