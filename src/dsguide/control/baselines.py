"""The user study's baseline controllers (SPEC 10): flow controller and open-loop impedance."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import defaults
from ..ds.integrate import point_function
from ..ds.linear import LinearDS
from ..ds.modulated import ModulatedDS
from ..errors import UserError
from ..native import native_core, select_core
from .base import Command, Controller, check_mapping
from .mapping import WorkspaceMapping
from .params import Damping
from .path import open_loop_reference
from .stiffness import ConstantStiffness

__all__ = ["FlowController", "ImpedanceController"]


def _native_ds(ds):
    """The native LMDS evaluator of a ModulatedDS (linear base) or of a LinearDS, or None (no core, or another DS)."""
    core = native_core()
    if core is None or getattr(ds, "dim", 0) > core.MAX_DIM:
        return None
    if isinstance(ds, LinearDS) and ds.dim >= 2:
        ds = ModulatedDS(ds)  # untrained: exactly the linear DS with its speed cap
    if isinstance(ds, ModulatedDS) and isinstance(ds.base, LinearDS):
        return ds.native_twin()
    return None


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
    damping : Damping
        Feedback gains on the velocity error along / perpendicular to ``v_d`` [N s/m]
        (paper: limited to 45 and 20).
    max_force : float
        Saturation [N].
    native : bool, optional
        Tick in the native core (default: when the native backend is active and the DS is a
        :class:`~dsguide.ModulatedDS` or :class:`~dsguide.LinearDS`); ``False``: the Python reference.

    Attributes
    ----------
    desired_velocity : ndarray, shape (n,)
        ``v_d`` of the last tick, master frame [m/s].
    """

    mapping: WorkspaceMapping
    _lmds = None  # the native LMDS the native tick runs on
    NATIVE_COPIES = Controller.NATIVE_COPIES | {"ds", "damping", "_f", "_lmds"}

    def __init__(
        self,
        ds: Callable,
        mapping: WorkspaceMapping,
        *,
        damping: Damping = Damping(*defaults.FLOW_GAINS),
        max_force: float = defaults.MAX_FORCE,
        native: bool | None = None,
    ):
        check_mapping("FlowController", mapping)
        super().__init__(mapping.dim, max_force)
        if not isinstance(damping, Damping):
            raise TypeError(f"FlowController: damping must be a Damping, got {damping!r}")
        self.ds = ds
        self.mapping = mapping
        self.damping = damping
        self._f = point_function(ds)
        self._u = np.eye(self.dim)[0]
        self.desired_velocity = np.zeros(self.dim)
        self._native_outputs = (self.desired_velocity,)
        self._lmds = _native_ds(ds) if select_core(native, mapping.dim, "FlowController") is not None else None
        if native and self._lmds is None:
            who = type(ds).__name__
            raise ImportError(f"FlowController(native=True): the native core needs a ModulatedDS or LinearDS, got {who}")
        self._build_native()

    def _build_native(self) -> None:
        core = native_core()
        if self._lmds is not None and core is not None:
            m = self.mapping
            self._native = core.FlowCore(
                self._lmds,
                m.beta,
                np.ascontiguousarray(m.x_r0, dtype=float),
                np.ascontiguousarray(m.x_m0, dtype=float),
                self.damping.along,
                self.damping.perp,
                self.max_force,
            )

    def _reset(self, x_m0, t0) -> None:
        self.mapping = self.mapping.anchored(x_m0=x_m0)
        self._u = np.eye(self.dim)[0]
        self._build_native()

    def _restore_native(self) -> None:
        self._lmds = _native_ds(self.ds)
        self._build_native()

    def _compute(self, t, x, v, cmd: Command) -> None:
        m = self.mapping
        vd = self._f((x - m.x_m0) / m.beta + m.x_r0)
        vd *= m.beta
        self.desired_velocity[:] = vd
        speed = math.sqrt(float(vd @ vd))
        if speed > 1e-9:
            self._u = vd / speed
        err = v - vd
        g_along, g_perp = self.damping.along, self.damping.perp
        u = self._u
        f = cmd.force
        np.multiply(err, -g_perp, out=f)
        f -= ((g_along - g_perp) * float(u @ err)) * u
        cmd.active, cmd.closeness, cmd.k_perp = True, 0.0, 0.0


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
    mapping : WorkspaceMapping
        Remote-to-master mapping; ``mapping.x_r0`` is the robot's start, its ``x_m0`` is
        replaced at :meth:`reset`.
    profile : ConstantStiffness
        ``k_along`` / ``k_perp`` along / perpendicular to the reference velocity [N/m]
        (the user study shares one object with the VS condition).
    damping : Damping
        Along / perpendicular to the reference velocity [N s/m] (critically damped for 0.3 kg).
    rate : float
        Rate of the reference samples [Hz] (the control rate).
    tolerance : float
        The reference stops (and is held) within this distance of the attractor [m].
    max_duration : float
        Longest reference [s].
    max_force : float
        Saturation [N].
    native : bool, optional
        Tick in the native core (default: when the native backend is active); ``False``: the Python reference.
    """

    mapping: WorkspaceMapping
    NATIVE_COPIES = Controller.NATIVE_COPIES | {"ds", "rate", "profile", "damping", "reference_remote", "reference", "_dirs"}

    def __init__(
        self,
        ds: Callable,
        mapping: WorkspaceMapping,
        *,
        profile: ConstantStiffness | None = None,
        damping: Damping = Damping(*defaults.IMPEDANCE_DAMPING),
        rate: float = defaults.CONTROL_RATE,
        tolerance: float = defaults.IMPEDANCE_TOLERANCE,
        max_duration: float = defaults.IMPEDANCE_MAX_DURATION,
        max_force: float = defaults.MAX_FORCE,
        native: bool | None = None,
    ):
        check_mapping("ImpedanceController", mapping)
        self._core = select_core(native, mapping.dim, "ImpedanceController")
        super().__init__(mapping.dim, max_force)
        for name, value in (("rate", rate), ("tolerance", tolerance), ("max_duration", max_duration)):
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise UserError(f"ImpedanceController: {name} must be positive, got {value!r}")
        profile = profile if profile is not None else ConstantStiffness()
        if not isinstance(profile, ConstantStiffness):
            raise TypeError(f"ImpedanceController: profile must be a ConstantStiffness, got {profile!r}")
        if not isinstance(damping, Damping):
            raise TypeError(f"ImpedanceController: damping must be a Damping, got {damping!r}")
        self.ds = ds
        self.rate = float(rate)
        self.profile = profile
        self.damping = damping
        self.mapping = mapping
        x_r0 = mapping.x_r0
        self.reference_remote = open_loop_reference(
            ds, x_r0, rate=rate, max_duration=max_duration, tol=tolerance, native=self._core is not None
        )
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
        if self._core is not None:
            p, d = self.profile, self.damping
            self._native = self._core.ImpedanceCore(
                np.ascontiguousarray(self.reference),
                np.ascontiguousarray(self._dirs),
                self.rate,
                self._t0,
                p.k_along,
                p.k_perp,
                d.along,
                d.perp,
                self.max_force,
            )

    def _reset(self, x_m0, t0) -> None:
        self.mapping = self.mapping.anchored(x_m0=x_m0)
        self._map()

    def _restore_native(self) -> None:
        self._core = native_core()
        self._map()

    def desired_position(self, t: float) -> np.ndarray:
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
        e = self.desired_position(t) - x
        ka, kp = self.profile.k_along, self.profile.k_perp
        da, dp = self.damping.along, self.damping.perp
        f = cmd.force
        np.multiply(e, kp, out=f)
        f += ((ka - kp) * float(u @ e)) * u
        f -= dp * v
        f -= ((da - dp) * float(u @ v)) * u
        cmd.active, cmd.closeness, cmd.k_perp = True, 0.0, kp
