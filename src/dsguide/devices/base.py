"""The device interface every haptic master adapter implements (simulated, replayed, Force Dimension, ...)."""

from __future__ import annotations

import math

import numpy as np

from ..errors import DeviceError, UserError

__all__ = ["Device", "DeviceError", "device_axes", "held_axes_force"]


class Device:
    """A haptic master: ``open()/close()`` (or ``with``), ``read() -> (t, x, v)``, ``write_force(f)``.

    Subclasses implement ``_open``, ``_read``, ``_write`` and ``_close``; this class owns the
    guarantees every adapter gives, tested on each:

    * **saturation**: ``write_force`` never commands more than :attr:`max_force` (the direction is kept);
    * **finite**: a NaN/inf force is replaced by zero (and counted in :attr:`faults`);
    * **workspace guard**: while the handle is outside :attr:`workspace` (beyond ``guard_margin``)
      any force pushing it farther out is removed, so a controller can never drive the handle
      out of its safe box;
    * **zero force on close**: ``close()`` — also on an exception inside ``with`` — writes zero
      force before releasing the device, and says so if even that failed.

    Attributes
    ----------
    dim : int
        Task dimensions the adapter exposes.
    workspace : (ndarray, ndarray)
        Lower and upper corner of the allowed handle positions [m], device frame.
    max_force : float
        [N].
    rate_hz : float
        The control rate the adapter is meant for.
    """

    name = "device"

    def __init__(self, dim: int, workspace, max_force: float, rate_hz: float, guard_margin: float = 0.0):
        lo, hi = (np.asarray(w, dtype=float) for w in workspace)
        if lo.shape != (dim,) or hi.shape != (dim,) or not (hi > lo).all():
            raise UserError(f"{type(self).__name__}: workspace must be two corners of shape ({dim},) with upper > lower")
        if not (max_force > 0 and math.isfinite(max_force)):
            raise UserError(f"{type(self).__name__}: max_force must be a positive number of newtons, got {max_force!r}")
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise UserError(f"{type(self).__name__}: rate_hz must be positive, got {rate_hz!r}")
        self.dim = int(dim)
        lo.flags.writeable = hi.flags.writeable = False
        self.workspace = (lo, hi)
        self._max_force = float(max_force)
        self.rate_hz = float(rate_hz)
        self.guard_margin = float(guard_margin)
        self.faults = 0
        self.guarded = 0
        """Writes whose force the workspace guard changed."""
        self.is_open = False
        self._last_x = (lo + hi) / 2
        self._applied = np.zeros(dim)

    @property
    def max_force(self) -> float:
        """The force limit [N], fixed at construction (the native loop copies it; make a new device to change it)."""
        return self._max_force

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> Device:
        if not self.is_open:
            self._open()
            self.is_open = True
        return self

    def close(self) -> None:
        """Write zero force, then release the device (idempotent)."""
        if not self.is_open:
            return
        try:
            self._zero()
            self._applied = np.zeros(self.dim)
        finally:
            self.is_open = False
            self._close()

    def __enter__(self) -> Device:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ I/O
    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t, x, v)``: time [s], handle position [m] and velocity [m/s]."""
        if not self.is_open:
            raise DeviceError(f"{self.name}: read() on a closed device; open() it first (or use 'with')")
        t, x, v = self._read()
        self._last_x = x
        return t, x, v

    def guard(self, f) -> np.ndarray:
        """The force this adapter would apply for ``f`` at the last read position (saturated, guarded)."""
        f = np.array(f, dtype=float)
        if f.size != self.dim:
            raise UserError(f"{self.name}: a force of shape {f.shape} for a {self.dim}-D device (one component per task axis)")
        f = f.reshape(self.dim)
        with np.errstate(over="ignore"):
            n2 = float(f @ f)
        if not math.isfinite(n2):
            if not np.isfinite(f).all():
                self.faults += 1
                return np.zeros(self.dim)
            f /= np.abs(f).max()  # finite, but |f|^2 overflows: saturate it in its own direction
            f *= self.max_force / math.sqrt(float(f @ f))
        elif n2 > self.max_force**2:
            f *= self.max_force / math.sqrt(n2)
        lo, hi = self.workspace
        x, m = self._last_x, self.guard_margin
        out_low, out_high = x < lo - m, x > hi + m
        if (out_low & (f < 0)).any() or (out_high & (f > 0)).any():
            f = np.where((out_low & (f < 0)) | (out_high & (f > 0)), 0.0, f)
            self.guarded += 1
        return f

    def write_force(self, f) -> np.ndarray:
        """Command the force ``f`` [N]; returns the force actually commanded (saturated, guarded)."""
        if not self.is_open:
            raise DeviceError(f"{self.name}: write_force() on a closed device")
        g = self.guard(f)
        self._write(g)
        self._applied = g
        return g

    @property
    def applied(self) -> np.ndarray:
        """The force last commanded [N] (zero after close)."""
        return self._applied.copy()

    # ------------------------------------------------------------------ subclass hooks
    def _open(self) -> None:
        """Acquire the device."""

    def _close(self) -> None:
        """Release the device (zero force was written already)."""

    def _zero(self) -> None:
        """Write exactly zero force on every axis the device has (``close`` calls it first)."""
        self._write(np.zeros(self.dim))

    def _read(self) -> tuple[float, np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError

    def _write(self, f: np.ndarray) -> None:  # pragma: no cover - interface
        raise NotImplementedError


def device_axes(who: str, axes) -> tuple[int, ...]:
    """``axes`` as the distinct device axes (0, 1, 2) a 3-axis device's task uses, or a one-line ``UserError``."""
    axes = tuple(int(a) for a in axes)
    if not axes or len(set(axes)) != len(axes) or not all(0 <= a <= 2 for a in axes):
        raise UserError(f"{who}: axes must be distinct device axes among 0, 1, 2, got {axes}")
    return axes


def held_axes_force(f, axes, p, v, hold, stiffness: float, damping: float, ramp: float, max_force: float) -> np.ndarray:
    """The 3-D force a 3-axis device is sent for the (guarded) task force ``f`` on its ``axes``.

    ``f`` goes on the task axes; the others get a spring-damper to ``hold`` (their position when the
    device was opened: a 2-D task feels like a plane); the whole is scaled by ``min(1, ramp)`` (the
    ramp-in after ``open()``, ``ramp >= 1`` when there is none) and limited to ``max_force`` in norm.
    ``p``, ``v``: the device's 3-D position [m] and velocity [m/s]. The Force Dimension and Haply
    adapters apply this law (and the native Force Dimension loop the same, tested equal).
    """
    p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
    full = -stiffness * (p - np.asarray(hold, dtype=float)) - damping * v
    full[list(axes)] = f
    full *= min(1.0, ramp)
    n = float(np.linalg.norm(full))
    if n > max_force:
        full *= max_force / n
    return full
