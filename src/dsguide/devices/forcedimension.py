"""Force Dimension haptic devices (Omega.3, Omega.6/7, Sigma.7, ...) through the vendor's SDK.

Uses the Python bindings ``forcedimension-core`` (``pip install "dsguide[forcedimension]"``), which
load the SDK's ``libdrd`` when imported: the import happens in :meth:`ForceDimensionDevice.open`,
never before, so dsguide works without the SDK. The SDK is found through ``FDSDK`` (the SDK's
folder: ``$FDSDK/lib/release/lin-<machine>-gcc/libdrd.so.*``), ``~/.local/lib`` or ``/usr/local/lib``
(``docs/hardware.md``). Translation only: on a 7-DoF device (Omega.7, Sigma.7) the wrist is left
free and the gripper is read (``gripper_gap``) but not actuated.
"""

from __future__ import annotations

import ctypes
import math
import time

import numpy as np

from .base import Device, DeviceError

__all__ = ["INSTALL_HINT", "OMEGA3_WORKSPACE", "ForceDimensionDevice"]

INSTALL_HINT = (
    "install the Force Dimension SDK (https://www.forcedimension.com/software/sdk; it needs libusb-1.0) and its "
    'Python bindings (pip install "dsguide[forcedimension]"), then point FDSDK at the SDK folder; see docs/hardware.md'
)
OMEGA3_WORKSPACE = ((-0.05, -0.08, -0.06), (0.05, 0.08, 0.06))
"""A safe box inside the Omega.3's translational workspace (about 16 cm across, 12 cm high) [m], device frame."""


class ForceDimensionDevice(Device):
    """A Force Dimension device as a :class:`Device` (translation; forces on, gravity compensated).

    Parameters
    ----------
    axes : sequence of int
        Device axes (0 = x toward the user, 1 = y right, 2 = z up) that carry the task's
        dimensions, in order: ``(1, 2)`` for the paper's y-z task on an Omega.3. The other axes are
        held by a spring to their position at ``open()`` (``hold_stiffness``), so a 2-D task feels
        like a plane.
    max_force : float
        Force limit the adapter enforces [N] (below the device's own, 12 N on an Omega.3).
    workspace : (array_like, array_like), optional
        Allowed box of the task axes [m] (default: :data:`OMEGA3_WORKSPACE` on those axes); the
        guard removes forces that push farther out.
    rate_hz : float
        The control rate the loop runs at.
    ramp_s : float
        After ``open()`` forces are ramped in linearly over this time [s] (no jolt when a
        controller starts far from its reference).
    hold_stiffness, hold_damping : float
        The spring and damper on the axes the task does not use [N/m, N s/m].
    watchdog_s : float
        The device firmware's watchdog (``dhdSetWatchdog``, multiples of 125 us, at most 31.9 ms):
        without a new force command for this long the device disables its forces by itself — the
        guard against a stalled loop that software cannot give. 0 disables it. Devices without
        the feature are used without it (``watchdog_active`` says which).
    device_id : int, optional
        Open this device (``dhdOpenID``) instead of the first one found.
    """

    name = "Force Dimension device"

    def __init__(
        self,
        axes=(1, 2),
        *,
        max_force: float = 10.0,
        workspace=None,
        rate_hz: float = 1000.0,
        ramp_s: float = 1.0,
        hold_stiffness: float = 500.0,
        hold_damping: float = 5.0,
        watchdog_s: float = 0.01,
        device_id: int | None = None,
    ):
        axes = tuple(int(a) for a in axes)
        if not axes or len(set(axes)) != len(axes) or not all(0 <= a <= 2 for a in axes):
            raise ValueError(f"ForceDimensionDevice: axes must be distinct device axes among 0, 1, 2, got {axes}")
        if workspace is None:
            lo, hi = (np.array(c)[list(axes)] for c in OMEGA3_WORKSPACE)
            workspace = (lo, hi)
        super().__init__(len(axes), workspace, max_force, rate_hz)
        if not (ramp_s >= 0 and hold_stiffness >= 0 and hold_damping >= 0):
            raise ValueError("ForceDimensionDevice: ramp_s, hold_stiffness and hold_damping must be non-negative")
        self.axes = axes
        self.ramp_s = float(ramp_s)
        self.hold_stiffness, self.hold_damping = float(hold_stiffness), float(hold_damping)
        if not (0.0 <= watchdog_s <= 255 * 125e-6):
            raise ValueError(f"ForceDimensionDevice: watchdog_s must lie in [0, {255 * 125e-6:g}] s, got {watchdog_s!r}")
        self.watchdog_s = float(watchdog_s)
        self.watchdog_active = False
        self.device_id = device_id
        self.system = ""
        self.has_gripper = False
        self.gripper_gap = math.nan
        self._dhd = None
        self._id = -1
        self._t0 = 0.0
        self._hold = np.zeros(3)
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]

    # ------------------------------------------------------------------ lifecycle
    def _fail(self, what: str) -> DeviceError:
        detail = self._dhd.errorGetLastStr() if self._dhd is not None else ""
        return DeviceError(f"{self.name}: {what} failed ({detail or 'no error text'})")

    def _open(self) -> None:
        try:
            import forcedimension_core.dhd as dhd
        except ImportError as exc:
            raise DeviceError(f"{self.name}: the Force Dimension SDK is not available ({exc}); {INSTALL_HINT}") from exc
        self._dhd = dhd
        ident = dhd.openID(self.device_id) if self.device_id is not None else dhd.open()
        if ident < 0:
            raise self._fail("opening the device (is it connected, powered and not in use?)")
        self._id = ident
        try:
            self.system = dhd.getSystemName(ident) or str(dhd.getSystemType(ident))
            self.has_gripper = bool(dhd.hasGripper(ident))
            if dhd.setGravityCompensation(True, ident) < 0:
                raise self._fail("enabling gravity compensation")
            if dhd.setForce([0.0, 0.0, 0.0], ident) < 0:
                raise self._fail("writing zero force")
            if self.watchdog_s > 0:
                self.watchdog_active = dhd.expert.setWatchdog(max(1, round(self.watchdog_s / 125e-6)), ident) >= 0
            if dhd.enableForce(True, ident) < 0:
                raise self._fail("enabling forces")
            p = [0.0, 0.0, 0.0]
            if dhd.getPosition(p, ident) < 0:
                raise self._fail("reading the position")
        except BaseException:
            dhd.close(ident)
            self._id = -1
            raise
        self._hold = np.array(p)
        self._t0 = time.perf_counter()

    def _close(self) -> None:
        dhd, ident = self._dhd, self._id
        if dhd is None or ident < 0:
            return
        try:
            dhd.enableForce(False, ident)
        finally:
            dhd.close(ident)
            self._id = -1

    # ------------------------------------------------------------------ I/O
    def _read(self):
        dhd, ident = self._dhd, self._id
        if dhd.getPosition(self._p, ident) < 0:
            self._emergency()
            raise self._fail("reading the position")
        if dhd.getLinearVelocity(self._v, ident) < 0:
            self._emergency()
            raise self._fail("reading the velocity")
        if self.has_gripper:
            gap = ctypes.c_double()
            self.gripper_gap = gap.value if dhd.getGripperGap(gap, ident) >= 0 else math.nan
        p, v = np.array(self._p), np.array(self._v)
        self._p3, self._v3 = p, v
        return time.perf_counter() - self._t0, p[list(self.axes)], v[list(self.axes)]

    def _write(self, f):
        dhd, ident = self._dhd, self._id
        p, v = getattr(self, "_p3", self._hold), getattr(self, "_v3", np.zeros(3))
        full = -self.hold_stiffness * (p - self._hold) - self.hold_damping * v  # the held axes: a spring
        full[list(self.axes)] = f
        if self.ramp_s > 0:
            full *= min(1.0, (time.perf_counter() - self._t0) / self.ramp_s)
        n = float(np.linalg.norm(full))
        if n > self.max_force:
            full *= self.max_force / n
        if dhd.setForce(full.tolist(), ident) < 0:
            self._emergency()
            raise self._fail("writing the force")

    def _zero(self) -> None:
        if self._dhd.setForce([0.0, 0.0, 0.0], self._id) < 0:
            self._emergency()
            raise self._fail("writing zero force on close")

    def _emergency(self) -> None:
        """After a failed call: try to leave zero force and forces disabled (best effort)."""
        try:
            self._dhd.setForce([0.0, 0.0, 0.0], self._id)
            self._dhd.enableForce(False, self._id)
        except Exception:  # the original error is the one to report
            pass
