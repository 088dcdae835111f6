"""The linear (original) dynamics of SPEC 1 (eq. 1 of the paper)."""

from __future__ import annotations

import math

import numpy as np

from .. import defaults
from ..errors import UserError

__all__ = ["LinearDS", "as_points"]


def as_points(x, dim: int, who: str) -> tuple[np.ndarray, bool]:
    """Validate positions of shape ``(n,)`` or ``(k, n)``.

    Returns the positions as a float array of shape ``(k, n)`` and whether the input
    was a single point.
    """
    x = np.asarray(x, dtype=float)
    single = x.ndim == 1
    X = x[None, :] if single else x
    if X.ndim != 2 or X.shape[1] != dim:
        raise UserError(f"{who}: positions must have shape ({dim},) or (k, {dim}), got {x.shape}")
    return X, single


class LinearDS:
    """Globally asymptotically stable linear DS ``f_o(x) = -A (x - x*)`` (eq. 1, SPEC 1).

    Parameters
    ----------
    attractor : array_like, shape (n,)
        The global attractor ``x*`` [m].
    gain : float or array_like, shape (n, n)
        ``A`` [1/s]: a positive scalar (``A = gain * I``) or a matrix whose eigenvalues
        all have positive real parts (``-A`` Hurwitz).
    max_speed : float or None
        Speed cap ``v_max`` [m/s]: the velocity is scaled down to this norm when larger.
        ``None`` or ``inf`` disables the cap. A capped field has the same integral
        curves as the uncapped one (only the speed changes).

    Examples
    --------
    >>> ds = LinearDS([0.4, 0.1])
    >>> ds([0.4, 0.2])
    array([ 0.  , -0.04])
    """

    def __init__(self, attractor, gain=defaults.LINEAR_GAIN, max_speed: float | None = defaults.MAX_SPEED):
        attractor = np.asarray(attractor, dtype=float)
        if attractor.ndim != 1 or attractor.size < 1 or not np.isfinite(attractor).all():
            raise UserError(f"LinearDS: attractor must be a finite vector of shape (n,), got {attractor!r}")
        n = attractor.size
        gain_arr = np.asarray(gain, dtype=float)
        if gain_arr.ndim == 0:
            if not (math.isfinite(float(gain_arr)) and float(gain_arr) > 0):
                raise UserError(f"LinearDS: a scalar gain must be positive and finite, got {float(gain_arr)!r}")
            A = float(gain_arr) * np.eye(n)
        elif gain_arr.shape == (n, n):
            if not np.isfinite(gain_arr).all():
                raise UserError("LinearDS: the gain matrix must be finite")
            eig = np.linalg.eigvals(gain_arr)
            if not (eig.real > 0).all():
                raise UserError(
                    "LinearDS: the gain matrix A must have eigenvalues with positive real parts "
                    f"(f_o = -A (x - x*) is then stable); its eigenvalues are {np.round(eig, 6).tolist()}"
                )
            A = gain_arr.copy()
        else:
            raise UserError(f"LinearDS: gain must be a scalar or a ({n}, {n}) matrix, got shape {gain_arr.shape}")
        if max_speed is None:
            max_speed = math.inf
        max_speed = float(max_speed)
        if not max_speed > 0:
            raise UserError(f"LinearDS: max_speed must be positive (or None for no cap), got {max_speed!r}")
        self.attractor = attractor
        self.A = A
        self.max_speed = max_speed
        self.dim = n
        self.isotropic = bool(np.allclose(A, A[0, 0] * np.eye(n), rtol=0, atol=1e-12 * abs(A[0, 0])))
        # an isotropic linear field has straight integral curves: the whole space qualifies
        self.straight_radius = math.inf if self.isotropic else 0.0
        self._negAT = np.ascontiguousarray(-A.T)

    def __call__(self, x) -> np.ndarray:
        """Velocity ``f_o(x)`` [m/s]; ``x`` of shape ``(n,)`` or ``(k, n)``, same shape out."""
        X, single = as_points(x, self.dim, "LinearDS")
        if single:
            return self._one(X[0])
        return self._batch(X)

    def _one(self, x: np.ndarray) -> np.ndarray:
        """Single validated point, no checks (used in integration and control loops)."""
        v = (x - self.attractor) @ self._negAT
        s = math.sqrt(v @ v)
        if s > self.max_speed:
            v *= self.max_speed / s
        return v

    def _batch(self, X: np.ndarray) -> np.ndarray:
        V = (X - self.attractor) @ self._negAT
        if math.isfinite(self.max_speed):
            s = np.sqrt(np.einsum("ij,ij->i", V, V))
            over = s > self.max_speed
            V[over] *= (self.max_speed / s[over])[:, None]
        return V

    def __repr__(self) -> str:
        gain = f"{self.A[0, 0]:g}" if self.isotropic else np.array2string(self.A, precision=4)
        return f"LinearDS(attractor={self.attractor.tolist()}, gain={gain}, max_speed={self.max_speed:g})"
