"""A Python device's loop in its own thread, with the real-time loop's interface (for the browser app).

:func:`dsguide.devices.run_loop` drives a device until the trial ends and returns; the browser app
needs a loop it starts, watches and stops from its server thread, as it does the native
:class:`dsguide.rt.HapticLoop`. :class:`DeviceLoop` is that for any :class:`Device` reached from
Python (the Haply Inverse3): the same tick as ``run_loop`` (read, controller, write; paced by
sleep-then-spin, lateness measured), the same ``open / set_reference / start / snapshot / stop /
log / timing``. One thread owns the device: the server reads only the snapshot, a copy taken under
a lock after each tick, never the device. Every way out — ``stop()``, a device failure, an exception
in the controller — closes the device with zero force. A Python thread shares the GIL with the
server: expect lateness of a millisecond or more under load; :meth:`timing` reports what happened.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..errors import UserError
from ..rt import wait_for
from .base import Device, DeviceError
from .loop import PACE_SPIN_S, _log, _row, _timing

__all__ = ["DeviceLoop", "open_device_loop"]


class DeviceLoop:
    """``HapticLoop``'s interface around a Python :class:`Device`, ticking in a thread of its own.

    Parameters
    ----------
    controller : Controller
        Reset where the handle is (after :meth:`open`) and given by :meth:`set_reference`.
    device : Device
        Opened by :meth:`open` (or :meth:`start`), closed with zero force on every way out.
    rate_hz : float, optional
        Default: the device's.
    """

    hardware = True

    def __init__(self, controller, device: Device, rate_hz: float | None = None):
        rate = float(rate_hz if rate_hz is not None else device.rate_hz)
        if not (math.isfinite(rate) and 1.0 <= rate <= 20_000.0):
            raise UserError(f"DeviceLoop: rate_hz must lie in [1, 20000] Hz, got {rate_hz!r}")
        if controller.dim != device.dim:
            raise UserError(f"DeviceLoop: the controller is {controller.dim}-D, the device {device.dim}-D")
        self.controller, self.device, self.rate_hz, self.dim = controller, device, rate, device.dim
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rows: list[list[float]] = []
        self._late: list[float] = []
        self._error: str | None = None
        self._wall0 = time.perf_counter()
        n = self.dim
        self._snap = {"t": 0.0, "x": np.zeros(n), "v": np.zeros(n), "force": np.zeros(n), "active": False, "closeness": 0.0,
                      "k_perp": 0.0, "fault": 0, "tank": math.nan, "lateness": 0.0, "ticks": 0}  # fmt: skip

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Open the device: ``(t, x, v)`` where the handle is (forces zero until :meth:`start`)."""
        self.device.open()
        try:
            t, x, v = self.device.read()
        except DeviceError:
            self.device.close()
            raise
        with self._lock:
            self._snap.update(t=float(t), x=np.array(x), v=np.array(v))
        return float(t), np.array(x), np.array(v)

    def set_reference(self, controller) -> None:
        """Use ``controller`` (already reset) from the next tick on."""
        with self._lock:
            self.controller = controller

    def start(self) -> DeviceLoop:
        """Start ticking (the device is opened first if :meth:`open` was not called)."""
        if self._thread is not None:
            return self
        if not self.device.is_open:
            t, x, _ = self.open()
            self.controller.reset(x, t)
        self._wall0 = time.perf_counter()
        self._thread = threading.Thread(target=self._run, name="dsguide-device-loop", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread; the device is closed with zero force (also when it never started)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
        if self.device.is_open and (self._thread is None or not self._thread.is_alive()):  # never beside the thread
            try:
                self.device.close()
            except DeviceError as exc:
                self._error = self._error or str(exc)

    @property
    def running(self) -> bool:
        """The loop is ticking (False after :meth:`stop`, or once a failure ended it)."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def error(self) -> str | None:
        """Why the loop ended by itself (the device's or the controller's error), else None."""
        return self._error

    # ------------------------------------------------------------------ the tick
    def _run(self) -> None:
        period, dev = 1.0 / self.rate_hz, self.device
        no_hand = np.zeros(self.dim)  # a person holds the device: the hand's force is not measured
        deadline = time.perf_counter()
        try:
            while not self._stop.is_set():
                deadline += period
                lateness = wait_for(deadline, PACE_SPIN_S) - deadline
                if lateness > 5 * period:
                    deadline += lateness  # a long stall is not caught up
                t, x, v = dev.read()
                with self._lock:
                    ctrl = self.controller
                cmd = ctrl.tick(t, x, v)
                f = dev.write_force(cmd.force)
                mapping = getattr(ctrl, "mapping", None)
                x_r = mapping.to_remote(x) if mapping is not None else x
                v_r = mapping.velocity_to_remote(v) if mapping is not None else v
                row = _row(t, x, v, x_r, v_r, f, no_hand, cmd, lateness)
                with self._lock:
                    self._rows.append(row)
                    self._late.append(lateness)
                    self._snap = {"t": float(t), "x": np.array(x), "v": np.array(v), "force": np.array(f),
                                  "active": bool(cmd.active), "closeness": float(cmd.closeness), "k_perp": float(cmd.k_perp),
                                  "fault": int(cmd.fault), "tank": math.nan, "lateness": lateness,
                                  "ticks": len(self._rows)}  # fmt: skip
        except DeviceError as exc:
            self._error = str(exc)
        except Exception as exc:  # a controller's failure ends the loop like a device's: zero force, said
            self._error = f"{type(exc).__name__} in the loop: {exc}"
        finally:
            try:
                dev.close()  # zero force, whatever happened
            except DeviceError as exc:
                self._error = f"{self._error}; {exc}" if self._error else str(exc)

    # ------------------------------------------------------------------ reading
    def snapshot(self) -> dict:
        """The latest state: ``t, x, v, force, active, closeness, k_perp, fault, tank, lateness, ticks``."""
        with self._lock:
            return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._snap.items()}

    def log(self):
        """Every tick so far as a :class:`~dsguide.teleop.TrialLog` (nothing is dropped: the rows are a list)."""
        with self._lock:
            rows, ctrl = list(self._rows), self.controller
        log = _log(rows, self.dim, ctrl, self.device, "stopped", self._error)
        log.meta["source"] = "dsguide.devices.DeviceLoop"
        return log

    def timing(self) -> dict:
        """Ticks, achieved rate, lateness p50/p99/max [s], overruns, and the device's ``faults``/``guarded``."""
        with self._lock:
            late, rows = list(self._late), self._rows
            out = _timing(late, rows, 1.0 / self.rate_hz, self._wall0)
        out["device"] = {"name": self.device.name, "faults": self.device.faults, "guarded": self.device.guarded}
        return out


def open_device_loop(controller, device: Device, *, rate_hz: float | None = None):
    """A :class:`DeviceLoop` on ``device``, opened, with ``controller`` reset where the handle is and set
    as its reference: ``(loop, mapping)``, as :func:`dsguide.devices.open_native` for the native loop.
    Raises :class:`DeviceError` when the device cannot be opened or read."""
    loop = DeviceLoop(controller, device, rate_hz)
    t, x, _ = loop.open()
    controller.reset(x, t)
    loop.set_reference(controller)
    return loop, getattr(controller, "mapping", None)
