"""Workspace mapping between the remote robot and the master device (eq. 6)."""

from __future__ import annotations

import math

import numpy as np

from .. import defaults
from ..errors import UserError

__all__ = ["FRAME_BETA_RTOL", "FRAME_START_ATOL", "WorkspaceMapping"]

FRAME_BETA_RTOL = 1e-12
"""Two mappings' ``beta`` agree within this relative difference."""
FRAME_START_ATOL = 1e-9
"""Two mappings' robot starts agree within this distance per axis [m]."""


class WorkspaceMapping:
    """``x_m = beta (x_r - x_r0) + x_m0`` and ``xdot_m = beta xdot_r`` (eq. 6).

    Parameters
    ----------
    beta : float
        Scale from remote to master displacements (default 1/3: the master's workspace
        is smaller; master motions are scaled up by ``1 / beta`` on the robot).
    x_r0, x_m0 : array_like, shape (n,)
        Remote and master positions at the start of teleoperation [m].

    Examples
    --------
    >>> m = WorkspaceMapping(1 / 3, x_r0=[0.3, 0.3], x_m0=[0.0, 0.0])
    >>> m.to_master([0.6, 0.0]).round(6).tolist()
    [0.1, -0.1]
    """

    beta: float
    x_r0: np.ndarray
    x_m0: np.ndarray
    dim: int

    def __init__(self, beta: float = defaults.MAPPING_SCALE, x_r0=None, x_m0=None):
        beta = float(beta)
        if not (beta > 0 and math.isfinite(beta)):
            raise UserError(f"WorkspaceMapping: beta must be positive and finite, got {beta!r}")
        if x_r0 is None:
            raise UserError("WorkspaceMapping: x_r0 (the remote start) is required")
        x_r0 = np.asarray(x_r0, dtype=float)
        x_m0 = np.zeros_like(x_r0) if x_m0 is None else np.asarray(x_m0, dtype=float)
        if x_r0.ndim != 1 or x_r0.shape != x_m0.shape or not (np.isfinite(x_r0).all() and np.isfinite(x_m0).all()):
            raise UserError(f"WorkspaceMapping: x_r0 and x_m0 must be finite vectors of one shape, got {x_r0!r} and {x_m0!r}")
        x_r0, x_m0 = x_r0.copy(), x_m0.copy()  # its own, read-only: a controller's tick copies the frame
        x_r0.flags.writeable = x_m0.flags.writeable = False
        set_ = object.__setattr__
        set_(self, "beta", beta)
        set_(self, "x_r0", x_r0)
        set_(self, "x_m0", x_m0)
        set_(self, "dim", x_r0.size)

    def __setattr__(self, name, value) -> None:
        raise AttributeError(f"a WorkspaceMapping cannot change (its {name} was copied by the controllers built on it); "
                             "make another, e.g. mapping.anchored(x_m0=...) or WorkspaceMapping(beta, x_r0, x_m0)")  # fmt: skip

    def __delattr__(self, name) -> None:
        self.__setattr__(name, None)

    def __reduce__(self):
        return WorkspaceMapping, (self.beta, self.x_r0, self.x_m0)

    @classmethod
    def identity(cls, x0) -> WorkspaceMapping:
        """The identity (``beta = 1``, same origin): master and remote coincide."""
        return cls(1.0, x0, x0)

    def anchored(self, x_m0=None, x_r0=None) -> WorkspaceMapping:
        """The same scale with new start positions."""
        return WorkspaceMapping(self.beta, self.x_r0 if x_r0 is None else x_r0, self.x_m0 if x_m0 is None else x_m0)

    def frame_mismatch(self, other: WorkspaceMapping) -> str | None:
        """``"beta"`` or ``"start"`` when ``other`` maps another frame, else None.

        Two mappings share a frame when their scale and robot start agree (``beta`` to 1e-12
        relative, ``x_r0`` to 1e-9 m); the master anchor ``x_m0`` may differ (a trial moves it).

        Parameters
        ----------
        other : WorkspaceMapping
        """
        if abs(self.beta - other.beta) > FRAME_BETA_RTOL * max(1.0, self.beta):
            return "beta"
        if self.x_r0.shape != other.x_r0.shape or not np.allclose(self.x_r0, other.x_r0, rtol=0, atol=FRAME_START_ATOL):
            return "start"
        return None

    def to_master(self, x_r) -> np.ndarray:
        """Remote positions ``(n,)`` or ``(k, n)`` to master positions."""
        return self.beta * (np.asarray(x_r, dtype=float) - self.x_r0) + self.x_m0

    def to_remote(self, x_m) -> np.ndarray:
        """Master positions to remote positions (inverse of :meth:`to_master`)."""
        return (np.asarray(x_m, dtype=float) - self.x_m0) / self.beta + self.x_r0

    def velocity_to_master(self, v_r) -> np.ndarray:
        """Remote velocities (or lengths) to the master side: times ``beta``."""
        return self.beta * np.asarray(v_r, dtype=float)

    def velocity_to_remote(self, v_m) -> np.ndarray:
        """Master velocities (or lengths) to the remote side: divided by ``beta``."""
        return np.asarray(v_m, dtype=float) / self.beta

    def __repr__(self) -> str:
        return f"WorkspaceMapping(beta={self.beta:g}, x_r0={self.x_r0.tolist()}, x_m0={self.x_m0.tolist()})"
