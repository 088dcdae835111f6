"""Passivity for VSDS by an energy tank (SPEC 12; beyond the paper, after Kronander & Billard 2016)."""

from __future__ import annotations

import math

import numpy as np

from .. import defaults
from ..errors import UserError
from ..native import native_core
from .base import FAULT_INPUT, Command, Controller
from .vsds import VSDS

__all__ = ["EnergyTank"]


class EnergyTank(Controller):
    """A VSDS whose energy-injecting part is paid from a bounded tank (SPEC 12).

    The VSDS force splits into the stiffness term ``f_s = alpha sum_i w_i K_i (x_i - x)``
    (not conservative: the blended springs have no potential) and the damping
    ``f_d = -D xdot`` (dissipative). The command is ``u_c = gamma f_s + f_d``: the
    stiffness term is scaled by ``gamma`` in ``[0, 1]``, which is 1 while it absorbs
    energy (``f_s . xdot <= 0``) or the tank is above ``2 low``, fades smoothly to 0 as
    the tank drains to ``low``, and is capped so that one tick cannot overdraw it: the
    work planned for the next tick, ``f_s . xdot dt + |f_s|^2 dt^2 / (2 m)`` (the second
    term is what the force does by accelerating a device of mass ``m`` from rest), is
    kept below half of what the tank holds above ``low / 2``.

    Bookkeeping is exact in discrete time: at every tick the tank is debited by the
    work the previously applied command did over the measured displacement,
    ``s <- s - u_c,prev . (x - x_prev)``, then clipped to ``[0, s_max]`` (clipping at the
    top only throws energy away). Hence the energy the controller has injected,
    ``sum u_c . dx``, never exceeds the initial level, whatever the human does.

    Parameters
    ----------
    vsds : VSDS
        The wrapped controller (its tunnel, saturation and start activation apply).
    initial, maximum, low : float
        Tank levels [J].
    mass : float
        Effective mass of the device [kg], for the planned work of a tick.
    rate : float
        Control rate [Hz], the tick length before two ticks have been seen.
    """

    NATIVE_COPIES = Controller.NATIVE_COPIES | {
        "vsds", "initial", "maximum", "low", "_mass", "_rate", "_half_inv_mass", "_default_dt"
    }  # fmt: skip

    def __init__(
        self,
        vsds: VSDS,
        *,
        initial: float = defaults.TANK_INITIAL,
        maximum: float = defaults.TANK_MAX,
        low: float = defaults.TANK_LOW,
        mass: float = defaults.DEVICE_MASS,
        rate: float = defaults.CONTROL_RATE,
    ):
        if not isinstance(vsds, VSDS):
            raise TypeError("EnergyTank wraps a VSDS controller")
        if not (0 < low and 0 <= initial <= maximum and 2 * low <= maximum):
            raise UserError(
                f"EnergyTank: need 0 < low, 2 low <= maximum and 0 <= initial <= maximum; got {low}, {maximum}, {initial}"
            )
        for name, value in (("mass", mass), ("rate", rate)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UserError(f"EnergyTank: {name} must be positive, got {value!r}")
        super().__init__(vsds.dim, vsds.max_force)
        self._half_inv_mass = 0.5 / float(mass)
        self._default_dt = 1.0 / float(rate)
        self.vsds = vsds
        self.initial, self.maximum, self.low = float(initial), float(maximum), float(low)
        self._mass, self._rate = float(mass), float(rate)
        self._level = self.initial
        self._injected = 0.0  # sum of u_c . dx so far [J]
        self._prev_x = np.zeros(self.dim)
        self._prev_f = np.zeros(self.dim)
        self._prev_t = math.nan
        self._gamma = 1.0  # scale of the stiffness term in the last tick

    def _reset(self, x_m0, t0) -> None:
        self.vsds.reset(x_m0, t0)
        self._level = self.initial
        self._injected = 0.0
        self._prev_x[:] = x_m0
        self._prev_f[:] = 0.0
        self._prev_t = t0
        self._build_native(x_m0, t0)

    def _build_native(self, x_m0, t0) -> None:
        """The native tank around the VSDS's native tick (when the VSDS has one)."""
        inner = self.vsds.native_twin()
        core = native_core()
        self._native = None
        if inner is not None and core is not None:
            self._native = core.TankCore(
                inner,
                self.initial,
                self.maximum,
                self.low,
                self._mass,
                self._rate,
                self.max_force,
                np.ascontiguousarray(x_m0, dtype=float),
                float(t0),
            )

    def _restore_native(self) -> None:
        self._build_native(self._prev_x, self._prev_t if math.isfinite(self._prev_t) else 0.0)

    @property
    def level(self) -> float:
        """Tank energy [J]."""
        return self._native.level if self._native is not None else self._level

    @property
    def injected(self) -> float:
        """Energy the controller has injected so far, ``sum u_c . dx`` [J]."""
        return self._native.injected if self._native is not None else self._injected

    @property
    def gamma(self) -> float:
        """Scale of the stiffness term in the last tick, in [0, 1]."""
        return self._native.gamma if self._native is not None else self._gamma

    def tick(self, t: float, x_m: np.ndarray, xdot_m: np.ndarray) -> Command:
        """One control cycle (:meth:`Controller.tick`); ``Command.tank`` is the tank level [J]."""
        cmd = super().tick(t, x_m, xdot_m)
        if self._native is not None and cmd.fault != FAULT_INPUT:
            cmd.tank = self._native.level
        return cmd

    @property
    def threshold(self) -> float:
        return self.vsds.threshold

    @property
    def mapping(self):  # the wrapped VSDS owns the frame
        return self.vsds.mapping

    @property
    def tunnel_enabled(self) -> bool:
        return self.vsds.tunnel_enabled

    def _compute(self, t, x, v, cmd: Command) -> None:
        work = float(self._prev_f @ (x - self._prev_x))  # what the last command did
        self._injected += work
        self._level = min(max(self._level - work, 0.0), self.maximum)
        dt = t - self._prev_t if math.isfinite(self._prev_t) else 0.0
        if not dt > 0.0:
            dt = self._default_dt
        self._prev_x[:] = x
        self._prev_t = t
        inner = self.vsds.tick(t, x, v)
        cmd.active, cmd.closeness, cmd.k_perp, cmd.fault = inner.active, inner.closeness, inner.k_perp, inner.fault
        spring, damp = self.vsds.spring_term, self.vsds.damping_term
        power = float(spring @ v)
        gamma = 1.0
        if power > 0.0:
            ramp = min(max((self._level - self.low) / self.low, 0.0), 1.0)
            gamma = ramp * ramp * (3.0 - 2.0 * ramp)  # smoothstep: C1 switch-off
        planned = 2.0 * (max(power, 0.0) * dt + float(spring @ spring) * dt * dt * self._half_inv_mass)
        if planned > 0.0:  # never plan to spend more than half of what is above low/2 in one tick
            gamma = min(gamma, max(self._level - 0.5 * self.low, 0.0) / planned)
        f = cmd.force
        np.multiply(spring, gamma, out=f)
        f += damp
        n2 = float(f @ f)
        if n2 > self._max_force2:  # saturate here, so that the bookkeeping sees the applied force
            f *= self.max_force / math.sqrt(n2)
        self._prev_f[:] = f
        cmd.tank = self._level
        self._gamma = gamma
