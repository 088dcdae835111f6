"""A collision-free path for a simulated operator who knows the scene (grid shortest path + smoothing)."""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..errors import UserError
from ..scene import PATH_SAMPLE, Scene, dense_curve

__all__ = ["PLAN_CLEARANCE", "PLAN_RESOLUTION", "plan_path", "smooth_path"]

PLAN_CLEARANCE = 0.03
"""Margin an operator keeps between the end-effector sphere and any box [m]."""
PLAN_RESOLUTION = 0.005
"""Grid spacing of the planner [m] (2-D; 3-D uses twice it)."""


def _grid(scene: Scene, start, goal, resolution):
    pts = np.vstack([start, goal, scene.waypoints])
    lo = np.minimum(pts.min(0), np.array(scene.plot_bounds[0::2])[: scene.dim] if scene.dim == 2 else pts.min(0)) - 0.05
    hi = np.maximum(pts.max(0), np.array(scene.plot_bounds[1::2])[: scene.dim] if scene.dim == 2 else pts.max(0)) + 0.05
    axes = [np.arange(lo[j], hi[j] + resolution / 2, resolution) for j in range(scene.dim)]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    return axes, mesh


def plan_path(
    scene: Scene, start, goal=None, *, clearance: float = PLAN_CLEARANCE, resolution: float | None = None
) -> np.ndarray:
    """The shortest path on a grid keeping ``clearance`` from every collider, then smoothed.

    Dijkstra (:func:`scipy.sparse.csgraph.dijkstra`) on the free cells of a regular grid with
    8- (26-) connectivity, short-cut to the fewest straight pieces that keep the clearance,
    and rounded by a shape-preserving spline whose clearance is checked again.

    Parameters
    ----------
    scene : Scene
    start, goal : array_like, shape (n,)
        Remote positions [m]; default goal: the scene's.
    clearance : float
        Margin beyond the end-effector radius [m]; near the start and the goal (which may
        lie close to boxes) the path may come closer.

    Returns
    -------
    ndarray, shape (k, n)
        From ``start`` to ``goal``.

    Raises
    ------
    ValueError
        If no path exists.
    """
    start = np.asarray(start, dtype=float)
    goal = scene.goal if goal is None else np.asarray(goal, dtype=float)
    res = resolution or (PLAN_RESOLUTION if scene.dim == 2 else 2 * PLAN_RESOLUTION)
    _, mesh = _grid(scene, start, goal, res)
    shape = mesh.shape[:-1]
    flat = mesh.reshape(-1, scene.dim)
    clear = scene.clearance(flat)
    # cells near the start and the goal may be closer to boxes than the clearance
    near = np.minimum(np.linalg.norm(flat - start, axis=1), np.linalg.norm(flat - goal, axis=1))
    free = ((clear > clearance) | ((clear > 0.0) & (near < 2 * clearance))).reshape(shape)
    idx = np.arange(flat.shape[0]).reshape(shape)
    rows, cols, wts = [], [], []
    offsets = [o for o in np.ndindex(*([3] * scene.dim)) if any(v != 1 for v in o)]
    for off in offsets:
        d = np.array(off) - 1
        src = tuple(slice(max(0, -k), s - max(0, k)) for k, s in zip(d, shape, strict=True))
        dst = tuple(slice(max(0, k), s - max(0, -k)) for k, s in zip(d, shape, strict=True))
        ok = free[src] & free[dst]
        rows.append(idx[src][ok])
        cols.append(idx[dst][ok])
        wts.append(np.full(int(ok.sum()), res * math.sqrt(float(d @ d))))
    graph = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(flat.shape[0],) * 2).tocsr()
    s_idx = int(np.argmin(np.where(free.ravel(), np.linalg.norm(flat - start, axis=1), np.inf)))
    g_idx = int(np.argmin(np.where(free.ravel(), np.linalg.norm(flat - goal, axis=1), np.inf)))
    dist, pred = dijkstra(graph, indices=s_idx, return_predecessors=True)
    if not math.isfinite(dist[g_idx]):
        raise UserError(
            f"plan_path: no path from {start.tolist()} to {goal.tolist()} keeping {clearance} m clearance in {scene.name!r}"
        )
    chain = [g_idx]
    while chain[-1] != s_idx:
        chain.append(int(pred[chain[-1]]))
    raw = np.vstack([start, flat[chain[::-1]], goal])
    return smooth_path(scene, raw, clearance)


def _segment_clear(scene: Scene, a, b, margin: float) -> bool:
    k = max(2, math.ceil(np.linalg.norm(b - a) / 0.004))
    pts = a + np.linspace(0.0, 1.0, k)[:, None] * (b - a)
    return bool((scene.clearance(pts[1:-1]) > margin).all()) if k > 2 else True


def smooth_path(scene: Scene, raw: np.ndarray, clearance: float) -> np.ndarray:
    """Greedy line-of-sight short-cutting, then a PCHIP curve through the corners (dense, 2 mm)."""
    corners = [raw[0]]
    i = 0
    while i < len(raw) - 1:
        j = len(raw) - 1
        while j > i + 1 and not _segment_clear(scene, raw[i], raw[j], 0.8 * clearance):
            j -= 1
        corners.append(raw[j])
        i = j
    corners = np.array(corners)
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(corners, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(chord) > 1e-9])
    corners, chord = corners[keep], chord[keep]
    if len(corners) < 3:
        dense = corners[0] + np.linspace(0, 1, max(2, math.ceil(chord[-1] / PATH_SAMPLE)))[:, None] * (corners[-1] - corners[0])
        return dense
    dense = dense_curve(corners, PATH_SAMPLE)
    if (scene.clearance(dense[5:-5]) <= 0.0).any():  # the rounding cut a corner: keep the polyline
        seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
        parts = [
            corners[k] + np.linspace(0, 1, max(2, math.ceil(s / PATH_SAMPLE)))[:-1, None] * (corners[k + 1] - corners[k])
            for k, s in enumerate(seg)
        ]
        dense = np.vstack([*parts, corners[-1]])
    return dense
