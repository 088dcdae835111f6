"""The real-time haptic loop: reads the device, ticks the controller and writes the force in a native thread.

A Python loop cannot hold a steady 1-4 kHz (busy-waiting to 1 kHz deadlines missed 2-40 % of them
here, depending on load): :class:`HapticLoop` runs the whole tick — device, controller, human
coupling, log row, timing — in a C++ thread of the native core (``dsguide._core``) that never takes
the GIL. Python talks to it lock-free: :meth:`HapticLoop.snapshot` at display rate, :meth:`drain`
for the log, :meth:`set_reference` to swap in a regenerated VSDS between two ticks,
:meth:`set_hand` for the operator's virtual coupling (a spring-damper to a target, e.g. a mouse
handle). Every tick records its lateness; a watchdog zeroes the force of a tick that overran its
budget or read a non-finite device state, and flags it in the snapshot and the log. Stopping — by
:meth:`stop`, leaving the ``with`` block, or an exception — leaves zero force on the device.

The loop drives the simulated master (:class:`~dsguide.teleop.MasterDevice`'s model) or a Force
Dimension device (:class:`~dsguide.devices.ForceDimensionDevice`: the loop loads the vendor's C
library and calls it from its own thread) with a :class:`~dsguide.VSDS`,
:class:`~dsguide.FlowController`, :class:`~dsguide.ImpedanceController`,
:class:`~dsguide.EnergyTank` or :class:`~dsguide.FreeMode` controller. On hardware :meth:`open`
gives the handle's first position (reset the controller there), a failed SDK call ends the loop with
zero force and forces disabled (:attr:`HapticLoop.error` says which call), and :meth:`stop` writes
zero force, disables forces and releases the device.

Examples
--------
>>> from dsguide import FreeMode
>>> from dsguide.teleop import MasterDevice
>>> import time
>>> with HapticLoop(FreeMode(2), MasterDevice(2), rate_hz=1000) as loop:  # doctest: +SKIP
...     time.sleep(0.1)
...     state = loop.snapshot()
"""

from __future__ import annotations

import math
import os
import threading
import time
import weakref

import numpy as np

from .control import FreeMode
from .errors import DeviceError, LogLostError, UserError
from .native import backend, native_config, native_core, twin
from .teleop.device import MasterDevice
from .teleop.trial import TrialLog

__all__ = [
    "DEFAULT_LOG_SECONDS",
    "DRAIN_PERIOD_S",
    "SHARED_SPIN_SECONDS",
    "SPIN_SECONDS",
    "WATCHDOG_PERIODS",
    "HapticLoop",
    "PythonHapticLoop",
    "make_loop",
    "native_ready",
    "wait_for",
]

DEFAULT_LOG_SECONDS = 120.0
"""Capacity of the loop's log ring buffer, in seconds at the loop rate (drain it more often than this)."""
DRAIN_PERIOD_S = 0.1
"""How often a running loop's log is drained into Python [s] (by a thread of the loop's own), so that a
run of any length keeps every row; the ring holds ``log_seconds``, far more than this."""
MAX_LOG_ROWS = 1e8
"""The largest log ring a loop allocates (rows; 1e8 rows of a 2-D loop are 10 GB)."""
WATCHDOG_PERIODS = 0.5
"""A tick whose computation takes longer than this share of the period has its force zeroed."""
SPIN_SECONDS = None
"""How long before each deadline the loop stops sleeping and spins [s]; None: the whole period (the
loop owns a core, as haptic loops do). Measured here (a virtual machine): sleeping until 200 us before
the deadline gave a 1 kHz p99 lateness of 685 us and 42 overruns in 5 s; spinning the whole period
0.1 us and none."""
REALTIME_PRIORITY = 80
"""The SCHED_FIFO priority :class:`HapticLoop` asks for with ``realtime=True`` (1-99): above the
kernel's threaded interrupt handlers (50 on PREEMPT_RT kernels), below its own per-CPU threads (99)."""
REALTIME_SPIN_SECONDS = 1e-4
"""The spin of a loop on the real-time scheduler: it sleeps until this long before each deadline. A
SCHED_FIFO thread must not spin the whole period: Linux throttles real-time threads that use more than
``sched_rt_runtime_us`` (95 %) of a core, which would stall the loop for 50 ms every second. Measured
here (60 s runs, docs/performance.md): idle, 0-3 overruns at 1 kHz and 0 at 4 kHz (p99 0.1-4 us); with
the other core loaded 2 and 97, against 1,063 and 3,892 on the normal scheduler."""
SHARED_SPIN_SECONDS = 2e-4
"""The spin of a loop that shares the machine (the browser app's, ``dsguide teleop``'s, the Python
loop's): it sleeps until this long before each deadline, then spins, instead of owning a core. With a
browser on the same two cores, spinning the whole period made the lateness worse (docs/app.md)."""


def realtime_available() -> tuple[bool, str]:
    """Whether a loop thread here would get ``SCHED_FIFO`` at :data:`REALTIME_PRIORITY`, and what happens.

    Probed in a short-lived thread of its own (its scheduler dies with it), as :class:`HapticLoop`
    asks for it: granted to root, ``CAP_SYS_NICE`` or an ``rtprio`` limit of at least the priority.

    Returns
    -------
    (bool, str)
        Granted or not, and a sentence for ``dsguide info``.
    """
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        return False, "not on this platform: the loop runs on the normal scheduler"
    refused: list[OSError] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        except OSError as e:
            refused.append(e)

    t = threading.Thread(target=probe, name="dsguide-realtime-probe")
    t.start()
    t.join()
    if not refused:
        return True, f"SCHED_FIFO priority {REALTIME_PRIORITY} granted to the loop thread"
    why = refused[0].strerror
    return False, f"refused ({why}): the loop runs on the normal scheduler; an rtprio limit grants it (docs/native.md)"


def wait_for(deadline: float, spin: float) -> float:
    """Sleep until ``spin`` seconds before ``deadline`` (``time.perf_counter`` clock), then spin; returns the time reached."""
    while (now := time.perf_counter()) < deadline:
        if deadline - now > spin + 1e-4:
            time.sleep(deadline - now - spin)
    return now


def _hand_coupling(who: str, dim: int, mass: float, rate: float, target, stiffness: float, damping: float):
    """A checked virtual coupling: the target as a contiguous float vector, the gains as floats, and gains
    the simulated master can integrate stably (semi-implicit Euler: ``K dt^2 / m <= 1`` and ``B dt / m <= 1``)."""
    raw = np.asarray(target)
    if raw.dtype == bool:
        raise UserError(f"{who}.set_hand: target must be a position in metres, got booleans {raw.tolist()!r}")
    target = np.ascontiguousarray(raw, dtype=float)
    if target.shape != (dim,) or not np.isfinite(target).all():
        raise UserError(f"{who}.set_hand: target must be a finite vector of shape ({dim},), got {target!r}")
    for name, value in (("stiffness", stiffness), ("damping", damping)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < math.inf):
            raise UserError(f"{who}.set_hand: {name} must be a finite, non-negative number, got {value!r}")
    mass, dt = float(mass), 1.0 / float(rate)
    if stiffness * dt * dt / mass > 1.0 or damping * dt / mass > 1.0:
        raise UserError(
            f"{who}.set_hand: a coupling of {stiffness:g} N/m and {damping:g} N s/m is unstable on the simulated master "
            f"({mass:g} kg at {1 / dt:g} Hz): at most {mass / dt**2:g} N/m and {mass / dt:g} N s/m"
        )
    return target, float(stiffness), float(damping)


def _check_budget(who: str, budget: float | None, rate: float, default_periods: float) -> float:
    """The watchdog's budget for one tick [s]: a finite positive number of seconds (default ``default_periods`` periods)."""
    value = default_periods / rate if budget is None else budget
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < math.inf):
        raise UserError(
            f"{who}: budget must be a finite positive number of seconds, got {budget!r} (NaN would disable the "
            "watchdog, zero or a negative budget zero the force on every tick)"
        )
    return float(value)


class _Drainer:
    """Drains a running loop's log every :data:`DRAIN_PERIOD_S` from a thread of its own (daemon). It holds
    the loop weakly: a loop nobody references any more is still collected (its native side then stops
    with zero force), and the thread ends with it."""

    def __init__(self, drain, period: float = DRAIN_PERIOD_S):
        self._drain, self._period = weakref.WeakMethod(drain), period
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="dsguide-log-drain", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            drain = self._drain()
            if drain is None:  # the loop was collected
                return
            drain()
            del drain


def _log_capacity(who: str, log_seconds: float, rate: float) -> int:
    """Rows of a loop's log ring for ``log_seconds`` at ``rate`` (a positive, finite time of at most MAX_LOG_ROWS rows)."""
    if not (log_seconds > 0 and math.isfinite(log_seconds)) or log_seconds * rate > MAX_LOG_ROWS:
        raise UserError(
            f"{who}: log_seconds must be a positive, finite number of seconds of at most {MAX_LOG_ROWS:g} rows "
            f"({MAX_LOG_ROWS / rate:g} s at {rate:g} Hz), got {log_seconds!r}"
        )
    return max(16, int(log_seconds * rate))


def _complete(who: str, log: TrialLog, dropped: int, ticks: int, capacity: int) -> TrialLog:
    """``log`` when no row was lost; else :class:`~dsguide.errors.LogLostError` carrying it (``meta["dropped_rows"]``)."""
    if not dropped:
        return log
    log.meta["dropped_rows"] = int(dropped)
    rate = float(log.meta["rate_hz"])
    raise LogLostError(
        f"{who}: the log lost {dropped} of {ticks} rows (its ring holds {capacity} rows, {capacity / rate:g} s, and "
        "filled because nothing drained it in time); the rows kept are the run's first. Drain more often or raise log_seconds",
        log,
        dropped,
    )


class HapticLoop:
    """A native real-time loop around a controller and a device (the simulated master or a Force Dimension device).

    Parameters
    ----------
    controller : VSDS, FlowController, ImpedanceController, EnergyTank or FreeMode
        Reset beforehand (its master anchor is the device's start). The loop ticks a copy of its
        native core; call :meth:`set_reference` after :meth:`VSDS.regenerate`.
    device : MasterDevice or ForceDimensionDevice
        The simulated master (its current state is the loop's initial state, its rate the default
        rate), or a Force Dimension device, not opened (the loop opens it: :meth:`open`, or
        :meth:`start`; its ``rate_hz`` is the default rate).
    rate_hz : float, optional
        Loop rate [Hz]; default the device's.
    log_seconds : float
        Capacity of the log ring buffer [s].
    budget : float, optional
        Watchdog budget of one tick's computation [s]; default :data:`WATCHDOG_PERIODS` periods.
    spin : float, optional
        Busy-wait before each deadline on the normal scheduler [s] (default :data:`SPIN_SECONDS`:
        the whole period). On the real-time scheduler the loop spins the smaller of this and
        :data:`REALTIME_SPIN_SECONDS`.
    realtime : bool
        Ask for the real-time scheduler for the loop thread (``SCHED_FIFO`` at
        :data:`REALTIME_PRIORITY`, Linux), as haptic SDKs do for their servo thread. Granted to root,
        ``CAP_SYS_NICE`` or an ``rtprio`` limit (``/etc/security/limits.conf``); when refused the loop
        runs on the normal scheduler. :meth:`timing` says which (``priority``, ``priority_error``).
    cpu : int, optional
        Pin the loop thread to this CPU (one this process may run on), e.g. a core isolated from the
        rest of the system (``isolcpus=``, ``cset shield``); :meth:`timing` reports it as ``cpu``.

    On hardware, :meth:`start` refuses a device whose firmware watchdog could not be armed (the SDK
    lacks ``dhdSetWatchdog``, the call failed, or ``watchdog_s=0``) with a
    :class:`~dsguide.errors.DeviceError`, unless the device was made with ``allow_no_watchdog=True``:
    the loop's own watchdog zeroes the force of a tick that *returned* late, but only the firmware
    cuts the force of a tick that never returns.
    The log is drained into Python every :data:`DRAIN_PERIOD_S` while the loop runs, so a run of any
    length keeps every row; if rows are lost anyway (the process was starved for ``log_seconds``),
    :meth:`log` raises :class:`~dsguide.errors.LogLostError` with the rows that were kept.

    Raises
    ------
    ImportError
        When the native core is not available (the Python backend has no real-time loop).
    TypeError
        For controllers without a native tick.
    """

    def __init__(
        self,
        controller,
        device: MasterDevice,
        rate_hz: float | None = None,
        *,
        log_seconds: float = DEFAULT_LOG_SECONDS,
        budget: float | None = None,
        spin: float | None = SPIN_SECONDS,
        realtime: bool = True,
        cpu: int | None = None,
    ):
        core = native_core()
        if core is None:
            raise ImportError(f"HapticLoop needs dsguide's native core (the active backend is {backend()!r}); see `dsguide info`")
        self.hardware = not isinstance(device, MasterDevice)
        if self.hardware and getattr(device, "native_twin", None) is None:
            raise TypeError(
                "HapticLoop: device must be a MasterDevice (the simulated master) or a ForceDimensionDevice, "
                f"got {type(device).__name__} (other devices run in dsguide.devices.run_loop)"
            )
        if self.hardware and getattr(device, "is_open", False):
            raise UserError("HapticLoop: the ForceDimensionDevice is open in Python; close it, the loop opens it itself")
        if device.dim != controller.dim:
            raise UserError(f"HapticLoop: the controller is {controller.dim}-D, the device {device.dim}-D")
        rate = float(rate_hz if rate_hz is not None else (device.rate_hz if self.hardware else device.rate))
        if not (math.isfinite(rate) and 1.0 <= rate <= 20_000.0):
            raise UserError(f"HapticLoop: rate_hz must lie in [1, 20000] Hz, got {rate_hz!r}")
        self.dim = device.dim
        self.rate_hz = rate
        self.controller = controller
        self.device = device
        native_device = device.native_twin() if self.hardware else device.native_twin(rate)
        budget = _check_budget("HapticLoop", budget, rate, WATCHDOG_PERIODS)
        self._capacity = _log_capacity("HapticLoop", log_seconds, rate)
        spin = 1.0 / rate if spin is None else float(spin)
        if not (math.isfinite(spin) and spin >= 0):
            raise UserError(f"HapticLoop: spin must be a non-negative number of seconds, got {spin!r}")
        if cpu is not None:
            allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
            if isinstance(cpu, bool) or not isinstance(cpu, int) or cpu not in allowed:
                raise UserError(f"HapticLoop: cpu must be one of the CPUs this process may run on {allowed}, got {cpu!r}")
        self.realtime = bool(realtime)
        config = native_config(
            "LoopConfig",
            rate_hz=rate,
            log_capacity=float(self._capacity),
            budget_s=budget,
            spin_s=spin,
            rt_spin_s=min(spin, REALTIME_SPIN_SECONDS),
            priority=REALTIME_PRIORITY if realtime else 0,
            cpu=-1 if cpu is None else cpu,
            require_watchdog=self.hardware and not getattr(device, "allow_no_watchdog", False),
        )
        self._loop = core.HapticLoop(native_device, config)
        self._drainer = _Drainer(self.drain)
        self._rows_lock = threading.Lock()
        self._rows: list[np.ndarray] = []
        self.set_reference(controller)

    # ------------------------------------------------------------------ control
    def set_reference(self, controller) -> None:
        """Use ``controller`` from the next tick on (a copy; e.g. the VSDS after :meth:`VSDS.regenerate`).

        The loop resets its copy when it takes it over (a latched tunnel or a drained tank does not
        carry over); set while stopped, it is the one the next :meth:`start` ticks.
        """
        if isinstance(controller, FreeMode):
            self._loop.set_controller(None)
        else:
            tick = twin(controller)
            if tick is None:
                raise TypeError(
                    f"HapticLoop: the {type(controller).__name__} has no native tick: VSDS, FlowController, ImpedanceController "
                    "and EnergyTank have one on the native backend (not when built with native=False, or over a DS the core "
                    "does not know: a ModulatedDS or LinearDS is needed)"
                )
            self._loop.set_controller(tick)
        self.controller = controller

    def set_hand(self, target, stiffness: float, damping: float) -> None:
        """Couple the device to ``target`` [m] with a spring-damper ``u_h = K (target - x) - B xdot`` (the operator)."""
        self._simulated_only("set_hand")
        coupling = _hand_coupling("HapticLoop", self.dim, self.device.mass, self.rate_hz, target, stiffness, damping)
        self._loop.set_hand(*coupling)

    def release_hand(self) -> None:
        """No human force from the next tick on."""
        self._loop.release_hand()

    def set_operator(self, operator) -> None:
        """Let a simulated operator hold the device (before :meth:`start`): its native hand ticks in the loop.

        ``operator`` is a :class:`~dsguide.teleop.operators.Operator` reset for this trial (as
        :func:`~dsguide.teleop.run_trial` resets it); it takes precedence over :meth:`set_hand`.
        ``None`` removes it. Raises ``TypeError`` for an operator without a native hand (one that
        overrides the hand model: use :class:`PythonHapticLoop`).
        """
        if operator is None:
            self._loop.set_operator(None)
            return
        self._simulated_only("set_operator")
        hand = twin(operator)
        if hand is None:
            raise TypeError(f"HapticLoop: the {type(operator).__name__} has no native hand (it overrides the hand model)")
        self._loop.set_operator(hand)

    def _simulated_only(self, what: str) -> None:
        if self.hardware:
            raise TypeError(f"HapticLoop.{what} is for the simulated master: a person holds the {self.device.name}")

    def open(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Open the device without starting the loop: ``(t, x, v)``, the handle where it is now (on the
        simulated master: its state).

        Reset the controller there and :meth:`set_reference` it, then :meth:`start` (which arms the
        device's firmware watchdog and starts the force ramp). Forces are on and zero until then.
        Raises :class:`~dsguide.devices.DeviceError` when the device cannot be opened or read.
        """
        try:
            t, x, v = self._loop.open()
        except RuntimeError as exc:
            raise DeviceError(str(exc)) from None
        return float(t), np.array(x), np.array(v)

    def start(self) -> HapticLoop:
        """Start the native thread (no-op when running); a hardware device is opened first if :meth:`open` was not called.

        Raises :class:`~dsguide.devices.DeviceError` when the device cannot be opened, or when its
        firmware watchdog is not armed and ``allow_no_watchdog`` was not given (the device is then
        closed with zero force).
        """
        try:
            self._loop.start()
        except RuntimeError as exc:
            raise DeviceError(str(exc)) from None
        self._drainer.start()
        return self

    def stop(self) -> None:
        """Stop the thread; the last force written is zero (on hardware: then forces off, the device released)."""
        self._loop.stop()
        self._drainer.stop()
        self.drain()

    @property
    def running(self) -> bool:
        """The loop is ticking (False after :meth:`stop`, or once a device failure ended it)."""
        return self._loop.running and not self._loop.ended

    @property
    def error(self) -> str | None:
        """Why the loop ended by itself (a failed SDK call, with the SDK's text), else None."""
        return self._loop.error or None

    def __enter__(self) -> HapticLoop:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ reading
    def snapshot(self) -> dict:
        """The latest state: ``t, x, v, force, active, closeness, k_perp, fault, tank, lateness, ticks``."""
        return self._loop.snapshot()

    def drain(self) -> int:
        """Move the log rows written since the last call into this object (the loop's own thread does it
        every :data:`DRAIN_PERIOD_S` while running; calling it too is harmless)."""
        with self._rows_lock:
            rows = self._loop.drain(self._capacity)
            if len(rows):
                self._rows.append(np.array(rows))
        return len(rows)

    @property
    def dropped_rows(self) -> int:
        """Log rows lost so far (the ring was full); 0 unless the process was starved for ``log_seconds``."""
        return int(self._loop.stats()["dropped_rows"])

    def log(self) -> TrialLog:
        """The drained rows as a :class:`~dsguide.teleop.TrialLog` (ideal follower; ``lateness_s`` as an extra column).

        Raises :class:`~dsguide.errors.LogLostError` (its ``log`` holds the rows kept) when rows were lost.
        """
        self.drain()
        with self._rows_lock:
            chunks = list(self._rows)
        log = _rows_to_log(chunks, self.dim, self.controller, self.rate_hz, "dsguide.rt.HapticLoop")
        if self.hardware:
            log.meta["device"] = self.device.name
            if self.error:
                log.meta["error"] = self.error
        stats = self._loop.stats()
        return _complete("HapticLoop", log, stats["dropped_rows"], stats["ticks"], self._capacity)

    def timing(self) -> dict:
        """Ticks, overruns (ticks started more than a period late), watchdog trips, lateness p50/p99/max [s],
        and the scheduler: ``priority`` (the SCHED_FIFO priority granted, 0 for the normal scheduler),
        ``priority_error`` (why a ``realtime`` request was refused, else empty), ``cpu`` (the CPU the
        thread is pinned to, -1 if not) and ``cpu_error``; ``device``: ``hardware``, ``faults``
        (non-finite forces zeroed), ``guarded`` (forces the workspace guard changed) and, on a Force
        Dimension device, ``system``, ``has_gripper``, ``watchdog_active``, ``open``."""
        stats = dict(self._loop.stats())
        late = np.asarray(self._loop.lateness())
        if late.size:
            stats.update(
                lateness_p50_s=float(np.percentile(late, 50)),
                lateness_p99_s=float(np.percentile(late, 99)),
                lateness_max_s=float(late.max()),
            )
        stats["rate_hz"] = self.rate_hz
        stats["device"] = dict(self._loop.device_info())
        return stats


FAULT_OVERRUN = 4
"""The fault flag a watchdog trip leaves in the snapshot and the log (the native loop's ``kFaultOverrun``)."""


class PythonHapticLoop:
    """:class:`HapticLoop`'s interface in a Python thread, for the Python backend (no real-time promise).

    It ticks the Python controllers, the simulated master (eq. 7) and the hand's virtual coupling
    at ``rate_hz``, paced by ``time.sleep`` to each deadline, and measures what it achieves: a
    Python loop shares the GIL with everything else in the process, so expect lateness of a
    millisecond or more under load (``timing()`` reports it). The same watchdog: a tick whose
    computation exceeds ``budget`` writes zero force and flags ``fault``; stopping leaves zero force.

    Parameters
    ----------
    controller : Controller
        Any dsguide controller (reset beforehand).
    device : MasterDevice
    rate_hz, log_seconds, budget :
        As :class:`HapticLoop` (the default budget here is a whole period).
    """

    def __init__(
        self,
        controller,
        device: MasterDevice,
        rate_hz: float | None = None,
        *,
        log_seconds: float = DEFAULT_LOG_SECONDS,
        budget: float | None = None,
    ):
        if device.dim != controller.dim:
            raise UserError(f"PythonHapticLoop: the controller is {controller.dim}-D, the device {device.dim}-D")
        rate = float(rate_hz if rate_hz is not None else device.rate)
        if not (math.isfinite(rate) and 1.0 <= rate <= 20_000.0):
            raise UserError(f"PythonHapticLoop: rate_hz must lie in [1, 20000] Hz, got {rate_hz!r}")
        self.dim, self.rate_hz, self.controller = device.dim, rate, controller
        self._device = device
        self._budget = _check_budget("PythonHapticLoop", budget, rate, 1.0)
        self._capacity = _log_capacity("PythonHapticLoop", log_seconds, rate)
        self._lock = threading.Lock()
        self._hand: tuple | None = None
        self._operator = None
        self._rows: list[list[float]] = []
        self._drained: list[np.ndarray] = []
        self._late: list[float] = []
        self._stats = {"ticks": 0, "overruns": 0, "watchdog_trips": 0, "dropped_rows": 0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._drainer = _Drainer(self.drain)
        n = self.dim
        self._snap = {"t": 0.0, "x": device.x.copy(), "v": device.v.copy(), "force": np.zeros(n), "active": False,
                      "closeness": 0.0, "k_perp": 0.0, "fault": 0, "tank": math.nan, "lateness": 0.0, "ticks": 0}  # fmt: skip

    def set_reference(self, controller) -> None:
        """Use ``controller`` from the next tick on, restarted (:meth:`~dsguide.control.Controller.restart`:
        a left tunnel re-armed, a tank refilled), as :meth:`HapticLoop.set_reference` resets its copy."""
        with self._lock:
            controller.restart()
            self.controller = controller

    def set_hand(self, target, stiffness: float, damping: float) -> None:
        """Couple the device to ``target`` [m]: ``u_h = K (target - x) - B xdot``."""
        hand = _hand_coupling("PythonHapticLoop", self.dim, self._device.mass, self._device.rate, target, stiffness, damping)
        with self._lock:
            self._hand = (hand[0].copy(), hand[1], hand[2])

    def release_hand(self) -> None:
        with self._lock:
            self._hand = None

    def set_operator(self, operator) -> None:
        """Let a simulated operator (reset for this trial) hold the device; before :meth:`start`."""
        if self.running:
            raise RuntimeError("PythonHapticLoop: set the operator before start()")
        self._operator = operator

    def start(self) -> PythonHapticLoop:
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="dsguide-python-loop", daemon=True)
            self._thread.start()
            self._drainer.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()  # the thread's last step applied zero force
        self._drainer.stop()
        self._snap = {**self._snap, "force": np.zeros(self.dim)}
        self.drain()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> PythonHapticLoop:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        dev, n = self._device, self.dim
        period = 1.0 / self.rate_hz
        deadline = time.perf_counter()
        k = 0
        zero = np.zeros(n)
        u_prev = np.zeros(n)
        op = self._operator
        try:
            while not self._stop.is_set():
                deadline += period
                lateness = wait_for(deadline, SHARED_SPIN_SECONDS) - deadline
                if lateness > 5 * period:
                    deadline += lateness  # do not try to catch up a long stall
                with self._lock:
                    ctrl, hand = self.controller, self._hand
                t0 = time.perf_counter()
                t = dev.t  # the device's clock, as the native loop's
                x, v = dev.x, dev.v
                cmd = ctrl.tick(t, x, v)
                u_c = cmd.force
                if op is not None:
                    try:
                        u_h = op.force(t, x, v, u_prev)
                    except RuntimeError:  # past the ticks its reset() prepared: it lets go
                        op, u_h = None, zero
                else:
                    u_h = zero if hand is None else hand[1] * (hand[0] - x) - hand[2] * v
                fault = int(cmd.fault)
                if time.perf_counter() - t0 > self._budget:
                    u_c, fault = zero, fault | FAULT_OVERRUN
                    self._stats["watchdog_trips"] += 1
                dev.step(u_c, u_h)
                u_prev = np.array(u_c, dtype=float)
                if lateness > period:
                    self._stats["overruns"] += 1
                x1, v1 = dev.x, dev.v  # the row holds the state after the step, as the native loop's rows do
                row = [dev.t, *x1, *v1, *u_c, *u_h, float(cmd.active), cmd.closeness, cmd.k_perp, float(fault), lateness]
                with self._lock:
                    if len(self._rows) >= self._capacity:
                        self._stats["dropped_rows"] += 1
                    else:
                        self._rows.append(row)
                    self._late.append(lateness)
                k += 1
                self._stats["ticks"] = k
                self._snap = {"t": dev.t, "x": x1, "v": v1, "force": np.array(u_c, dtype=float), "active": bool(cmd.active),
                              "closeness": cmd.closeness, "k_perp": cmd.k_perp, "fault": fault, "tank": math.nan,
                              "lateness": lateness, "ticks": k}  # fmt: skip
        finally:
            dev.step(zero)  # every path out of the loop leaves zero force on the device

    def snapshot(self) -> dict:
        """The latest state (the keys of :meth:`HapticLoop.snapshot`)."""
        return dict(self._snap)

    def drain(self) -> int:
        """Move the rows logged since the last call into this object (done every :data:`DRAIN_PERIOD_S` while running)."""
        with self._lock:
            rows, self._rows = self._rows, []
            if rows:
                self._drained.append(np.array(rows))
        return len(rows)

    @property
    def dropped_rows(self) -> int:
        """Log rows lost so far (the buffer was full)."""
        return int(self._stats["dropped_rows"])

    def log(self) -> TrialLog:
        """The drained rows as a trial log (as :meth:`HapticLoop.log`)."""
        self.drain()
        log = _rows_to_log(self._drained, self.dim, self.controller, self.rate_hz, "dsguide.rt.PythonHapticLoop")
        return _complete("PythonHapticLoop", log, self._stats["dropped_rows"], self._stats["ticks"], self._capacity)

    def timing(self) -> dict:
        stats = dict(self._stats)
        late = np.asarray(self._late)
        if late.size:
            stats.update(
                lateness_p50_s=float(np.percentile(late, 50)),
                lateness_p99_s=float(np.percentile(late, 99)),
                lateness_max_s=float(late.max()),
            )
        stats["rate_hz"] = self.rate_hz
        return stats


def _rows_to_log(chunks, n, controller, rate_hz, source) -> TrialLog:
    data = np.vstack(chunks) if chunks else np.zeros((0, 1 + 4 * n + 5))
    cols = iter(range(1, 1 + 4 * n))
    xm, vm, uc, uh = (data[:, [next(cols) for _ in range(n)]] for _ in range(4))
    mapping = getattr(controller, "mapping", None)  # the ideal follower: the robot is the mapped master
    xr = mapping.to_remote(xm) if mapping is not None else xm.copy()
    vr = mapping.velocity_to_remote(vm) if mapping is not None else vm.copy()
    return TrialLog(
        data[:, 0].copy(), xm, vm, xr, vr, uc, uh, data[:, -5] != 0.0, data[:, -4].copy(), data[:, -3].copy(),
        data[:, -2].astype(int), meta={"controller": type(controller).__name__, "rate_hz": rate_hz, "source": source},
        extra={"lateness_s": data[:, -1].copy()},
    )  # fmt: skip


def native_ready(controller) -> bool:
    """:class:`HapticLoop` can tick ``controller``: the native core is active and the controller has a native tick."""
    if native_core() is None:
        return False
    return isinstance(controller, FreeMode) or twin(controller) is not None


def make_loop(controller, device: MasterDevice, rate_hz: float | None = None, **options):
    """The native :class:`HapticLoop` when the native core is active and the controller has a native tick,
    else a :class:`PythonHapticLoop` (same interface). ``options`` go to the loop (``spin`` only to the native one)."""
    if native_ready(controller):
        return HapticLoop(controller, device, rate_hz, **options)
    options.pop("spin", None)
    return PythonHapticLoop(controller, device, rate_hz, **options)
