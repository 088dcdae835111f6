"""Rotation targets of the LMDS (SPEC 3): a signed angle in 2-D, a rotation vector in 3-D."""

from __future__ import annotations

import numpy as np

from .. import defaults
from ..errors import UserError

__all__ = ["rotate", "rotation_dim", "rotation_targets"]


def rotation_dim(n: int) -> int:
    """Number of rotation parameters for task dimension ``n`` (1 in 2-D, 3 in 3-D)."""
    if n == 2:
        return 1
    if n == 3:
        return 3
    raise UserError(f"the modulated DS supports 2-D and 3-D tasks, got dimension {n}")


def rotation_targets(F: np.ndarray, V: np.ndarray, min_angle: float = defaults.MIN_ROTATION_ANGLE) -> np.ndarray:
    """Rotation parameters taking each ``F[i]`` to the direction of ``V[i]`` (eq. 3).

    Parameters
    ----------
    F, V : ndarray, shape (k, n), n in {2, 3}
        Original and demonstrated velocities (non-zero).
    min_angle : float
        3-D only: rotations by less than this [rad] are returned as the identity.

    Returns
    -------
    ndarray, shape (k, 1) in 2-D (signed angle ``atan2(f x v, f . v)`` in ``(-pi, pi]``)
    or (k, 3) in 3-D (axis times angle of the smallest rotation).
    """
    n = F.shape[1]
    dot = np.einsum("ij,ij->i", F, V)
    if n == 2:
        cross = F[:, 0] * V[:, 1] - F[:, 1] * V[:, 0]
        return np.arctan2(cross, dot)[:, None]
    rotation_dim(n)
    C = np.cross(F, V)
    sin_norm = np.linalg.norm(C, axis=1)
    angle = np.arctan2(sin_norm, dot)
    out = np.zeros_like(F)
    ok = angle >= min_angle
    big = ok & (sin_norm > 0)
    out[big] = C[big] * (angle[big] / sin_norm[big])[:, None]
    # antiparallel vectors: any axis perpendicular to f works; take a deterministic one
    anti = ok & ~big
    for i in np.flatnonzero(anti):
        axis = np.cross(F[i], np.eye(3)[np.argmin(np.abs(F[i]))])
        out[i] = axis / np.linalg.norm(axis) * np.pi
    return out


def rotate(F: np.ndarray, P: np.ndarray, min_angle: float = defaults.MIN_ROTATION_ANGLE) -> np.ndarray:
    """Apply rotation parameters ``P`` (from :func:`rotation_targets`) to vectors ``F``.

    2-D: ``R(phi) f`` (eq. 3). 3-D: Rodrigues' formula for the rotation vector; vectors
    with an angle below ``min_angle`` are left unrotated.

    Parameters
    ----------
    F : ndarray, shape (k, n)
    P : ndarray, shape (k, 1) or (k, 3)

    Returns
    -------
    ndarray, shape (k, n)
    """
    if F.shape[1] == 2:
        c, s = np.cos(P[:, 0]), np.sin(P[:, 0])
        return np.stack([c * F[:, 0] - s * F[:, 1], s * F[:, 0] + c * F[:, 1]], axis=1)
    angle = np.linalg.norm(P, axis=1)
    out = F.copy()
    ok = angle >= min_angle
    if ok.any():
        k = P[ok] / angle[ok, None]
        f = F[ok]
        c, s = np.cos(angle[ok])[:, None], np.sin(angle[ok])[:, None]
        out[ok] = f * c + np.cross(k, f) * s + k * np.einsum("ij,ij->i", k, f)[:, None] * (1 - c)
    return out
