"""Force Dimension haptic devices (Omega.3, Omega.6/7, Sigma.7, ...) through the vendor's SDK.

Uses the Python bindings ``forcedimension-core`` (``pip install "dsguide[forcedimension]"``), which
load the SDK's ``libdrd`` when imported: the import happens in :meth:`ForceDimensionDevice.open`,
never before, so dsguide works without the SDK. The SDK is found through ``FDSDK`` (the SDK's
folder: ``$FDSDK/lib/release/lin-<machine>-gcc/libdrd.so.*``), ``~/.local/lib`` or ``/usr/local/lib``
(``docs/hardware.md``). Translation only: on a 7-DoF device (Omega.7, Sigma.7) the wrist is left
free and the gripper is read (``gripper_gap``) but not actuated.

The same device also runs in the native real-time loop (``dsguide.rt.HapticLoop(controller,
ForceDimensionDevice(...))``): the loop loads the SDK's C library itself (:meth:`sdk_library`,
the same search as the bindings') and calls ``dhdGetPosition``/``dhdSetForce`` from its own thread,
with the same force law (:meth:`native_twin`), so no tick waits for Python.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from .. import defaults
from ..errors import UserError
from ..native import Twinned
from .base import Device, DeviceError, device_axes, held_axes_force

__all__ = ["DEFAULT_MAX_FORCE", "INSTALL_HINT", "OMEGA3_WORKSPACE", "ForceDimensionDevice", "sdk_library"]

INSTALL_HINT = (
    "install the Force Dimension SDK (https://www.forcedimension.com/software/sdk; it needs libusb-1.0) and point FDSDK "
    "at its folder (the native loop loads its C library); the Python loop (the Python backend, --robot mujoco) also "
    'needs its Python bindings (pip install "dsguide[forcedimension]"); see docs/hardware.md'
)
OMEGA3_WORKSPACE = ((-0.05, -0.08, -0.06), (0.05, 0.08, 0.06))
"""A safe box inside the Omega.3's translational workspace (about 16 cm across, 12 cm high) [m], device frame."""
DEFAULT_MAX_FORCE = 10.0
"""The force limit the adapter enforces by default [N]: below the Omega.3's own 12 N."""


WATCHDOG_UNIT_S = 125e-6
"""The firmware watchdog's unit (``dhdSetWatchdog`` takes a count of these, 1 to 255)."""
NO_WATCHDOG = (
    "the device's firmware watchdog is not armed (watchdog_s is 0, the SDK has no dhdSetWatchdog, or the call failed): "
    "a loop that hangs would leave its last force on the hand; arm it, or pass allow_no_watchdog=True "
    "(dsguide teleop --allow-no-watchdog) to run without it"
)


def watchdog_units(seconds: float) -> int:
    """The ``dhdSetWatchdog`` count for ``seconds``: at least one unit (125 us), at most 255."""
    return min(255, max(1, round(seconds / WATCHDOG_UNIT_S)))


def sdk_library(library: str | os.PathLike | None = None) -> Path:
    """The SDK's shared library the native loop loads: ``library`` if given, else the newest
    ``libdrd.so.*`` under ``$FDSDK/lib/release/lin-<machine>-gcc`` (then ``$FORCEDIM_SDK``), else
    ``~/.local/lib`` or ``/usr/local/lib`` — where the Python bindings look.

    Raises
    ------
    DeviceError
        When no library is found (the message says where it looked and how to install the SDK).
    """
    if library is not None:
        path = Path(library).expanduser()
        if not path.is_file():
            raise DeviceError(f"Force Dimension device: the SDK library {path} does not exist; {INSTALL_HINT}")
        return path
    mac = sys.platform == "darwin"
    pattern = "libdrd.*dylib" if mac else "libdrd.so*"
    folder = f"{'mac' if mac else 'lin'}-{platform.machine()}-{'clang' if mac else 'gcc'}"
    places = [Path(os.environ[v]) / "lib" / "release" / folder for v in ("FDSDK", "FORCEDIM_SDK") if os.environ.get(v)]
    places += [Path.home() / ".local" / "lib", Path("/usr/local/lib")]
    for place in places:
        found = sorted(glob.glob(str(place / pattern)))
        if found:
            return Path(found[-1])
    where = ", ".join(str(p) for p in places)
    raise DeviceError(f"Force Dimension device: no SDK library ({pattern}) in {where}; {INSTALL_HINT}")


class ForceDimensionDevice(Twinned, Device):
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
        guard against a stalled loop that software cannot give (a tick that hangs never reaches the
        loop's own watchdog). 0 disables it. A device whose watchdog is not armed (0 here, an SDK
        without ``dhdSetWatchdog``, or a failed call) is refused at ``open()`` and by the native loop's
        ``start()`` unless ``allow_no_watchdog``.
    allow_no_watchdog : bool
        Run without an armed firmware watchdog (at your own risk: a hung loop would leave its last
        force on the hand until the device is switched off). ``watchdog_active`` says what you got.
    device_id : int, optional
        Open this device (``dhdOpenID``) instead of the first one found.
    library : path, optional
        The SDK library the native loop loads (default: found by :func:`sdk_library`).
    """

    name = "Force Dimension device"

    def __init__(
        self,
        axes=(1, 2),
        *,
        max_force: float = DEFAULT_MAX_FORCE,
        workspace=None,
        rate_hz: float = 1000.0,
        ramp_s: float = 1.0,
        hold_stiffness: float = defaults.HOLD_STIFFNESS,
        hold_damping: float = defaults.HOLD_DAMPING,
        watchdog_s: float = 0.01,
        device_id: int | None = None,
        library: str | os.PathLike | None = None,
        allow_no_watchdog: bool = False,
    ):
        axes = device_axes("ForceDimensionDevice", axes)
        if workspace is None:
            lo, hi = (np.array(c)[list(axes)] for c in OMEGA3_WORKSPACE)
            workspace = (lo, hi)
        super().__init__(len(axes), workspace, max_force, rate_hz)
        if not (ramp_s >= 0 and hold_stiffness >= 0 and hold_damping >= 0):
            raise UserError("ForceDimensionDevice: ramp_s, hold_stiffness and hold_damping must be non-negative")
        self.axes = axes
        self.ramp_s = float(ramp_s)
        self.hold_stiffness, self.hold_damping = float(hold_stiffness), float(hold_damping)
        if not (0.0 <= watchdog_s <= 255 * 125e-6):
            raise UserError(f"ForceDimensionDevice: watchdog_s must lie in [0, {255 * 125e-6:g}] s, got {watchdog_s!r}")
        self.watchdog_s = float(watchdog_s)
        self.watchdog_active = False
        self.allow_no_watchdog = bool(allow_no_watchdog)
        if device_id is not None and not (isinstance(device_id, int) and 0 <= device_id <= 127):
            raise UserError(f"ForceDimensionDevice: device_id must be an integer in [0, 127], got {device_id!r}")
        self.device_id = device_id
        self.library = library
        self.system = ""
        self.has_gripper = False
        self.gripper_gap = math.nan
        self._dhd = None
        self._id = -1
        self._t0 = 0.0
        self._hold = np.zeros(3)
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]

    NATIVE_COPIES = frozenset({"axes", "workspace", "guard_margin", "ramp_s", "hold_stiffness", "hold_damping", "watchdog_s",
                               "rate_hz", "device_id", "library", "allow_no_watchdog", "max_force"})  # fmt: skip
    """What :meth:`native_twin` copies into the native loop: fixed once constructed (:data:`~dsguide.native.FROZEN`)."""

    @classmethod
    def for_scene(cls, scene, **options) -> ForceDimensionDevice:
        """The device for a scene's task: a 2-D task on the device's y and z axes (the paper's plane,
        x held by the spring), a 3-D task on x, y, z; the scene's rate; the force limit the smaller of
        :data:`DEFAULT_MAX_FORCE` and the scene's. ``options`` go to the constructor."""
        options.setdefault("max_force", min(DEFAULT_MAX_FORCE, float(scene.device["max_force"])))
        options.setdefault("rate_hz", float(scene.device["rate"]))
        return cls(axes=(1, 2) if scene.dim == 2 else (0, 1, 2), **options)

    def native_twin(self):
        """This device for the native loop (``dsguide._core.DhdConfig``): the SDK's library and the
        parameters of the force law :meth:`write_force` applies (saturation, workspace guard, the
        held axes' spring, the ramp, the limit). Raises ``ImportError`` without the native core and
        :class:`DeviceError` when the SDK is not found."""
        from ..native import native_core

        core = native_core()
        if core is None:
            raise ImportError("the native Force Dimension loop needs dsguide's native core; see `dsguide info`")
        lo, hi = self.workspace
        return core.DhdConfig(
            str(sdk_library(self.library)),
            -1 if self.device_id is None else int(self.device_id),
            list(self.axes),
            self.max_force,
            np.ascontiguousarray(lo, dtype=float),
            np.ascontiguousarray(hi, dtype=float),
            self.guard_margin,
            self.ramp_s,
            self.hold_stiffness,
            self.hold_damping,
            self.watchdog_s,
        )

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
            self.watchdog_active = False
            if self.watchdog_s > 0:
                self.watchdog_active = dhd.expert.setWatchdog(watchdog_units(self.watchdog_s), ident) >= 0
            if not self.watchdog_active and not self.allow_no_watchdog:
                raise DeviceError(f"{self.name}: {NO_WATCHDOG}")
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

    def device_force(self, f, p, v, hold, ramp: float) -> np.ndarray:
        """The 3-D force sent to the device for the (guarded) task force ``f``, at the device's 3-D
        position ``p`` and velocity ``v``: ``f`` on the task axes, a spring-damper to ``hold`` on
        the others, times ``min(1, ramp)`` (``ramp``: time since the forces started over ``ramp_s``),
        limited to :attr:`max_force`. The native loop applies the same law (tested equal)."""
        return held_axes_force(f, self.axes, p, v, hold, self.hold_stiffness, self.hold_damping,
                               ramp if self.ramp_s > 0 else 1.0, self.max_force)  # fmt: skip

    def _write(self, f):
        dhd, ident = self._dhd, self._id
        p, v = getattr(self, "_p3", self._hold), getattr(self, "_v3", np.zeros(3))
        ramp = (time.perf_counter() - self._t0) / self.ramp_s if self.ramp_s > 0 else 1.0
        full = self.device_force(f, p, v, self._hold, ramp)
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
