"""The user study's baseline controllers (SPEC 10): flow controller and open-loop impedance."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import defaults
from ..ds.integrate import point_function
from .base import Command, Controller
from .mapping import WorkspaceMapping
from .path import open_loop_reference

__all__ = ["FlowController", "ImpedanceController"]


class FlowController(Controller):
    """Flow controller (Kronander & Billard): ``u_c = -Q diag(g_along, g_perp) Q^T (xdot_m - v_d)``.

    ``v_d = beta f_r(x_r)`` is the DS velocity at the remote position, mapped to the
    master (eq. 6); ``Q`` is aligned with ``v_d`` (the previous basis is kept while
    ``|v_d|`` is ~0). The force vanishes when the master moves at the desired velocity,
    and nothing pulls the operator back to any particular path.

    Parameters
    ----------
    ds : callable
        First-order DS in the remote frame.
    mapping : WorkspaceMapping
        Remote-to-master mapping; its ``x_m0`` is replaced at :meth:`reset`.
    gains : (float, float)
        Feedback gains along / perpendicular to ``v_d`` [N s/m] (paper: limited to 45 and 20).
    max_force : float
        Saturation [N].
    """

    def __init__(
        self, ds: Callable, mapping: WorkspaceMapping, *, gains=defaults.FLOW_GAINS, max_force: float = defaults.MAX_FORCE
    ):
        super().__init__(mapping.dim, max_force)
        if len(gains) != 2 or min(gains) < 0:
            raise ValueError(f"FlowController: gains must be two non-negative values, got {gains!r}")
        self.ds = ds
        self.mapping = mapping
        self.gains = (float(gains[0]), float(gains[1]))
        self._f = point_function(ds)
        self._u = np.eye(self.dim)[0]
        self.desired = np.zeros(self.dim)  # v_d of the last tick [m/s], master frame

    def _reset(self, x_m0, t0) -> None:
        self.mapping = self.mapping.anchored(x_m0=x_m0)
        self._u = np.eye(self.dim)[0]

    def _compute(self, t, x, v, cmd: Command) -> None:
        m = self.mapping
        vd = self._f((x - m.x_m0) / m.beta + m.x_r0)
        vd *= m.beta
        self.desired[:] = vd
        speed = math.sqrt(float(vd @ vd))
        if speed > 1e-9:
            self._u = vd / speed
        err = v - vd
        g_along, g_perp = self.gains
        u = self._u
        f = cmd.force
        np.multiply(err, -g_perp, out=f)
        f -= ((g_along - g_perp) * float(u @ err)) * u
        cmd.active, cmd.closeness, cmd.stiffness = True, 0.0, 0.0


class ImpedanceController(Controller):
    """Open-loop impedance control along a time-indexed reference (SPEC 10).

    The reference ``x_d(t)`` is integrated in open loop from the DS at the control rate,
    starting at the robot's initial position, mapped to the master and replayed in time
    from :meth:`reset` (held at its end)::

        u_c = K_o (x_d(t) - x_m) - D_o xdot_m

    with ``K_o``, ``D_o`` aligned with the reference velocity.

    Parameters
    ----------
    ds : callable
        First-order DS in the remote frame.
    x_r0 : array_like, shape (n,)
        Robot start [m].
    mapping : WorkspaceMapping
        Remote-to-master mapping; its ``x_m0`` is replaced at :meth:`reset`.
    rate : float
        Rate of the reference samples [Hz] (the control rate).
    stiffness, damping : (float, float)
        Along / perpendicular to the reference velocity [N/m], [N s/m].
    tol : float
        The reference stops (and is held) within this distance of the attractor [m].
    max_duration : float
        Longest reference [s].
    max_force : float
        Saturation [N].
    """

    def __init__(
        self,
        ds: Callable,
        x_r0,
        mapping: WorkspaceMapping,
        *,
        rate: float = defaults.CONTROL_RATE,
        stiffness=defaults.IMPEDANCE_STIFFNESS,
        damping=defaults.IMPEDANCE_DAMPING,
        tol: float = 1e-4,
        max_duration: float = 120.0,
        max_force: float = defaults.MAX_FORCE,
    ):
        super().__init__(mapping.dim, max_force)
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"ImpedanceController: rate must be positive, got {rate!r}")
        self.ds = ds
        self.rate = float(rate)
        self.stiffness_gains = (float(stiffness[0]), float(stiffness[1]))
        self.damping_gains = (float(damping[0]), float(damping[1]))
        self.mapping = mapping.anchored(x_r0=np.asarray(x_r0, dtype=float))
        self.reference_remote = open_loop_reference(ds, x_r0, rate=rate, max_duration=max_duration, tol=tol)
        vel = np.diff(self.reference_remote, axis=0)
        speed = np.linalg.norm(vel, axis=1)
        dirs = np.zeros_like(self.reference_remote)
        last = np.eye(self.dim)[0]
        for i, (dv, s) in enumerate(zip(vel, speed, strict=True)):  # keep the previous basis where the reference stops
            if s > 1e-12:
                last = dv / s
            dirs[i] = last
        dirs[-1] = last
        self._dirs = dirs
        self._map()

    @property
    def duration(self) -> float:
        """Length of the reference before it is held [s]."""
        return (len(self.reference_remote) - 1) / self.rate

    def _map(self) -> None:
        self.reference = self.mapping.to_master(self.reference_remote)

    def _reset(self, x_m0, t0) -> None:
        self.mapping = self.mapping.anchored(x_m0=x_m0)
        self._map()

    def desired(self, t: float) -> np.ndarray:
        """Reference master position ``x_d(t)`` [m] (linear between samples, held at the end)."""
        k = (t - self._t0) * self.rate
        last = len(self.reference) - 1
        if not k > 0:  # also NaN
            return self.reference[0]
        if k >= last:
            return self.reference[last]
        i = int(k)
        a = k - i
        return (1.0 - a) * self.reference[i] + a * self.reference[i + 1]

    def _compute(self, t, x, v, cmd: Command) -> None:
        k = int(min(max((t - self._t0) * self.rate, 0.0), len(self._dirs) - 1.0))
        u = self._dirs[k]
        e = self.desired(t) - x
        (ka, kp), (da, dp) = self.stiffness_gains, self.damping_gains
        f = cmd.force
        np.multiply(e, kp, out=f)
        f += ((ka - kp) * float(u @ e)) * u
        f -= dp * v
        f -= ((da - dp) * float(u @ v)) * u
        cmd.active, cmd.closeness, cmd.stiffness = True, 0.0, kp
