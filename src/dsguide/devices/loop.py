"""A control loop around any :class:`~dsguide.devices.Device`: read, tick, write, log, until told to stop.

This loop runs in Python (a device reached through Python bindings is read and written from
Python anyway); it paces itself to the device's rate on real hardware and reports every tick's
lateness, so what a Python loop can hold on a machine is measured, not assumed
(``docs/hardware.md``). The simulated master (:func:`run_live`) and a Force Dimension device
(:func:`run_native`) also run in the native real-time loop (:class:`dsguide.rt.HapticLoop`), where
no tick waits for Python. Every path out of :func:`run_loop` — the end, the goal, a
collision, Ctrl-C, a device failure, an exception in the controller — leaves zero force on the
device and closes it.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import LogLostError, UserError
from ..native import twin
from ..rt import wait_for
from ..teleop.trial import TrialLog
from .base import Device, DeviceError
from .replay import ReplayDevice
from .simulated import SimulatedDevice

__all__ = ["PACE_SPIN_S", "WATCH_PERIOD_S", "LoopResult", "open_native", "run_live", "run_loop", "run_native"]

PACE_SPIN_S = 1e-4
"""A paced :func:`run_loop` sleeps until this long before each deadline, then spins [s]."""
WATCH_PERIOD_S = 0.005
"""How often the thread watching a native loop (:func:`run_live`, :func:`run_native`) reads its snapshot [s]."""


@dataclass
class LoopResult:
    """What :func:`run_loop` returns.

    Attributes
    ----------
    log : TrialLog
        One row per tick (``lateness_s`` as an extra column); ``meta["outcome"]`` is ``goal``,
        ``collision``, ``timeout`` or ``stopped``.
    outcome : str
    error : str, optional
        The device failure that ended the run, if any (the force was zeroed).
    timing : dict
        Ticks, achieved rate, lateness p50/p99/max [s], overruns (ticks started over a period late),
        ``dropped_rows`` (log rows lost).
    lost : str, optional
        Why the log is incomplete (rows were lost: ``log`` holds the first ones), else None. Never
        silent: ``dsguide teleop`` fails with this message.
    """

    log: TrialLog
    outcome: str
    error: str | None = None
    timing: dict = field(default_factory=dict)
    lost: str | None = None


def run_loop(
    controller,
    device: Device,
    *,
    seconds: float | None = None,
    scene=None,
    realtime: bool | None = None,
    on_status=None,
    status_every: float = 0.25,
    reset: bool = True,
    follower=None,
) -> LoopResult:
    """Drive ``device`` with ``controller`` until ``seconds``, the scene's goal or a collision, Ctrl-C or a failure.

    Parameters
    ----------
    controller : Controller
        Any dsguide controller; with ``reset`` it is reset at the device's first position (its
        master anchor moves there, as on real hardware, where the handle starts where it is).
    device : Device
        Opened here if it is not open; always closed (zero force) at the end.
    seconds : float, optional
        Device time to run [s] (default: the scene's time limit, else until the end of a replay or Ctrl-C).
    scene : Scene, optional
        Score the robot's motion: stop at the goal or at a collision (the scene's geometric check,
        or the contacts a physics-simulated ``follower`` reports).
    realtime : bool, optional
        Pace the loop to ``device.rate_hz`` in wall-clock time (default: on devices other than the
        simulated and the replayed ones, which run as fast as they can).
    on_status : callable, optional
        Called with a dict (``t, rate_hz, lateness_p99_s, force_n, active, outcome``) every
        ``status_every`` seconds of wall time.
    follower : Follower, optional
        The remote robot, stepped once per tick toward the mapped master position (default: the
        ideal follower, where the robot is where it is commanded); e.g.
        :class:`dsguide.robots.mujoco_arm.MujocoArm`. Its ``stats()`` go into ``meta["robot"]``.
    """
    realtime = not isinstance(device, (SimulatedDevice, ReplayDevice)) if realtime is None else realtime
    _check_seconds("run_loop", seconds, allow_inf=True)
    if seconds is None and scene is not None:
        seconds = scene.time_limit
    period = 1.0 / device.rate_hz
    rows: list[list[float]] = []
    late: list[float] = []
    outcome, error, collision = "timeout" if seconds is not None else "stopped", None, None
    touches = scene.collision_check() if scene is not None else None
    n = device.dim
    t_first = None
    mapping = getattr(controller, "mapping", None)
    wall0 = time.perf_counter()
    next_status = wall0
    collecting = gc.isenabled()
    engine = follower is not None and follower.engine_collisions  # known before the device is opened (it may fail)
    if realtime:
        # Python's cyclic garbage collector is off while a paced loop runs (back on after): at 4 kHz on the
        # fake SDK one generation-2 pass over the rows logged so far took 40 ms (the run's largest lateness)
        # and generation-1 passes 1.4-2 ms. A tick makes no reference cycles: its garbage is freed anyway.
        gc.disable()
    try:
        device.open()
        t, x, v = device.read()
        if reset:
            controller.reset(x, t)
            mapping = getattr(controller, "mapping", mapping)
        if mapping is None and scene is not None:
            mapping = scene.mapping(x_m0=x)
        if follower is not None:
            follower.reset(mapping.to_remote(x) if mapping is not None else x)
        deadline = time.perf_counter()
        x_r_prev = None
        while True:
            if realtime:
                deadline += period
                lateness = wait_for(deadline, PACE_SPIN_S) - deadline
                if lateness > 5 * period:
                    deadline += lateness  # do not try to catch up a long stall
            else:
                lateness = 0.0
            t, x, v = device.read()
            t_first = t if t_first is None else t_first
            cmd = controller.tick(t, x, v)
            f = device.write_force(cmd.force)
            x_r = mapping.to_remote(x) if mapping is not None else x
            if follower is not None:
                x_r = np.asarray(follower.step(x_r, period), dtype=float)
            v_r = (x_r - x_r_prev) * device.rate_hz if x_r_prev is not None else np.zeros(n)
            x_r_prev = x_r
            u_h = getattr(device, "hand_force", None)
            u_h = np.zeros(n) if u_h is None else u_h
            rows.append(_row(t, x, v, x_r, v_r, f, u_h, cmd, lateness))
            late.append(lateness)
            if touches is not None:
                hit = follower.contact() if engine else ("geometry" if touches(x_r.tolist()) else None)
                if hit is not None:
                    outcome, collision = "collision", hit
                    break
                if float(np.sum((x_r - scene.goal) ** 2)) <= scene.goal_tolerance**2:
                    outcome = "goal"
                    break
            if seconds is not None and t - t_first >= seconds:
                break
            if isinstance(device, ReplayDevice) and device.finished:
                outcome = "stopped"
                break
            if on_status is not None and (now := time.perf_counter()) >= next_status:
                next_status = now + status_every
                on_status(_status(rows, late, f, cmd, outcome, wall0, period))
    except KeyboardInterrupt:
        outcome = "stopped"
    except DeviceError as exc:
        outcome, error = "stopped", str(exc)
    finally:
        if collecting:
            gc.enable()
        try:
            device.close()  # zero force, whatever happened
        except DeviceError as exc:
            error = f"{error}; {exc}" if error else str(exc)
    log = _log(rows, n, controller, device, outcome, error)
    if follower is not None:
        log.meta["robot"] = {"follower": type(follower).__name__, **follower.stats()}
    if engine and collision is not None:
        log.meta["collision"] = collision
    return LoopResult(log, outcome, error, {**_timing(late, rows, period, wall0), "paced": bool(realtime)})


def _check_seconds(who: str, seconds, allow_inf: bool = False) -> None:
    """``seconds`` is None or a positive number of seconds (``inf`` where a run may last until Ctrl-C)."""
    if seconds is None:
        return
    ok = isinstance(seconds, (int, float)) and not isinstance(seconds, bool) and seconds > 0
    ok = ok and (math.isfinite(seconds) or (allow_inf and seconds == math.inf))
    if not ok:
        bound = "a positive number of seconds (inf: until Ctrl-C)" if allow_inf else "a positive, finite number of seconds"
        raise UserError(f"{who}: seconds must be {bound}, got {seconds!r}")


def _status(rows, late, f, cmd, outcome, wall0, period) -> dict:
    recent = late[-1000:]
    elapsed = time.perf_counter() - wall0
    return {
        "t": rows[-1][0],
        "ticks": len(rows),
        "rate_hz": len(rows) / elapsed if elapsed > 0 else math.nan,
        "lateness_p99_s": float(np.percentile(recent, 99)) if recent else 0.0,
        "force_n": float(np.linalg.norm(f)),
        "active": bool(cmd.active),
        "fault": int(cmd.fault),
        "outcome": outcome,
    }


def _timing(late, rows, period, wall0) -> dict:
    elapsed = time.perf_counter() - wall0
    out = {"ticks": len(rows), "wall_s": elapsed, "rate_hz": len(rows) / elapsed if elapsed > 0 else math.nan}
    if late:
        a = np.asarray(late)
        out.update(
            lateness_p50_s=float(np.percentile(a, 50)),
            lateness_p99_s=float(np.percentile(a, 99)),
            lateness_max_s=float(a.max()),
            overruns=int((a > period).sum()),
        )
    return out


def _row(t, x, v, x_r, v_r, f, u_h, cmd, lateness: float) -> list[float]:
    """One tick of a Python loop's log, in the layout :func:`_log` reads."""
    return [t, *x, *v, *x_r, *v_r, *f, *u_h, float(cmd.active), cmd.closeness, cmd.k_perp, cmd.fault, lateness]


def _log(rows, n, controller, device, outcome, error) -> TrialLog:
    data = np.array(rows, dtype=float).reshape(-1, 1 + 6 * n + 5)
    cols = iter(range(1, 1 + 6 * n))
    xm, vm, xr, vr, uc, uh = (data[:, [next(cols) for _ in range(n)]] for _ in range(6))
    meta = {
        "controller": type(controller).__name__,
        "device": device.name,
        "outcome": outcome,
        "rate_hz": device.rate_hz,
        "source": "dsguide.devices.run_loop",
    }
    if error:
        meta["error"] = error
    t = data[:, 0]
    if t.size > 1 and (np.diff(t) <= 0).any():  # a device clock that did not advance: keep the log loadable
        t = t[0] + np.arange(t.size) / device.rate_hz
    return TrialLog(
        t,
        xm,
        vm,
        xr,
        vr,
        uc,
        uh,
        data[:, -5] != 0,
        data[:, -4].copy(),
        data[:, -3].copy(),
        data[:, -2].astype(int),
        meta=meta,
        extra={"lateness_s": data[:, -1].copy()},
    )


def run_live(
    controller,
    scene,
    *,
    operator=None,
    seed: int = 0,
    seconds: float | None = None,
    on_status=None,
    status_every: float = 0.25,
    budget: float | None = None,
) -> LoopResult:
    """The simulated master in the real-time loop, held by a simulated operator, in wall-clock time.

    The loop is :class:`dsguide.rt.HapticLoop` (native, its own thread without the GIL) where the
    native core and the parts' native twins exist, else :class:`dsguide.rt.PythonHapticLoop`; this
    thread watches its snapshot every :data:`WATCH_PERIOD_S` for the goal, a collision or the time, prints the status
    and stops it (zero force) at the end, on Ctrl-C or on an error. The log is cut at the first
    sample of the event, as :func:`~dsguide.teleop.run_trial` would end there.

    Parameters
    ----------
    controller : Controller
        Reset here at the trial's master start (the trial centred in the device workspace).
    scene : Scene
        The task: device, mapping, goal, boxes, time limit.
    operator : Operator, optional
        Who holds the master (default: nobody; the device moves only under the guidance).
    seed : int
        Seeds the operator.
    seconds : float, optional
        Stop after this long (default: the scene's time limit).
    on_status : callable, optional
        Called with the status dict (as :func:`run_loop`'s) every ``status_every`` seconds.
    status_every : float
        Seconds of wall time between two status calls.
    budget : float, optional
        The watchdog's budget for one tick's computation [s] (default: the loop's).
    """
    from ..rt import SHARED_SPIN_SECONDS, HapticLoop, PythonHapticLoop, make_loop  # layer 8 too; imported when used
    from ..teleop.trial import prepare_trial

    _check_seconds("run_live", seconds)  # finite: the simulated operator's motor noise is drawn for the whole run
    start = scene.starts["default"]
    rate = float(scene.device["rate"])
    limit = float(seconds if seconds is not None else scene.time_limit)
    mapping, dev = prepare_trial(scene, controller, operator, start, seed=seed, rate=rate, n_ticks=int(limit * rate))
    loop = make_loop(controller, dev, rate, spin=SHARED_SPIN_SECONDS, budget=budget)
    if operator is not None:
        if isinstance(loop, HapticLoop) and twin(operator) is None:
            loop = PythonHapticLoop(controller, dev, rate, budget=budget)
        loop.set_operator(operator)
    wall0 = time.perf_counter()
    outcome = _watch(loop, scene, mapping, limit, on_status, status_every)
    log, outcome, timing, lost = _finish(loop, scene, mapping, outcome, wall0)
    log.meta.update(
        outcome=outcome, device="simulated master", loop=type(loop).__name__, rate_hz=rate, source="dsguide.devices.run_live"
    )
    if operator is not None:
        log.meta["operator"] = operator.name
    return LoopResult(log, outcome, None, timing, lost)


def run_native(
    controller,
    device,
    *,
    scene=None,
    seconds: float | None = None,
    on_status=None,
    status_every: float = 0.25,
    reset: bool = True,
    cpu: int | None = None,
) -> LoopResult:
    """A Force Dimension device in the native real-time loop, until the goal, a collision, the time, Ctrl-C or a failure.

    :func:`run_loop`'s job on hardware without Python in the tick: :class:`dsguide.rt.HapticLoop`
    opens ``device`` (a :class:`~dsguide.devices.ForceDimensionDevice`, not opened), the controller
    is reset where the handle is, and the loop reads the handle, ticks the controller and writes the
    force from its own thread (``SCHED_FIFO`` where allowed), while this thread watches the snapshot
    every :data:`WATCH_PERIOD_S` for the scene's goal or a collision of the ideal follower. Every way
    out leaves zero force, forces disabled and the device released; a failed SDK call ends the run
    with ``outcome="stopped"`` and the SDK's message in ``error``.

    Parameters
    ----------
    controller : Controller
        One with a native tick (VSDS, FlowController, ImpedanceController, EnergyTank, FreeMode).
    device : ForceDimensionDevice
    scene : Scene, optional
        Score the motion (default: none; run for ``seconds`` or until Ctrl-C).
    seconds : float, optional
        Device time to run [s] (default: the scene's time limit, else until Ctrl-C).
    on_status, status_every
        As :func:`run_loop`'s.
    reset : bool
        Reset the controller at the handle's first position (its master anchor moves there).
    cpu : int, optional
        Pin the loop thread to this CPU.
    """
    _check_seconds("run_native", seconds, allow_inf=True)
    if seconds is None and scene is not None:
        seconds = scene.time_limit
    limit = math.inf if seconds is None else float(seconds)
    wall0 = time.perf_counter()
    try:
        loop, mapping = open_native(controller, device, scene=scene, reset=reset, cpu=cpu)
    except DeviceError as exc:
        log = _log([], device.dim, controller, device, "stopped", str(exc))
        log.meta["source"] = "dsguide.devices.run_native"
        return LoopResult(log, "stopped", str(exc), {"ticks": 0, "wall_s": time.perf_counter() - wall0})
    outcome = _watch(loop, scene, mapping, limit, on_status, status_every)
    log, outcome, timing, lost = _finish(loop, scene, mapping, outcome, wall0)
    error = loop.error
    meta = {"outcome": outcome, "device": device.name, "loop": "HapticLoop", "rate_hz": loop.rate_hz}
    log.meta.update(meta, source="dsguide.devices.run_native")
    if error:
        log.meta["error"] = error
    return LoopResult(log, outcome, error, timing, lost)


def open_native(controller, device, *, scene=None, reset: bool = True, **options):
    """A :class:`dsguide.rt.HapticLoop` on a hardware ``device``, opened, with ``controller`` reset where the
    handle is and set as its reference: ``(loop, mapping)``, ready to :meth:`~dsguide.rt.HapticLoop.start`.

    ``mapping`` is the controller's (anchored at the handle), else the scene's anchored there, else None.
    ``options`` go to the loop (``spin``, ``cpu``, ...). Raises :class:`DeviceError` when the device cannot
    be opened or read; the loop is then stopped and the device released.
    """
    from ..rt import HapticLoop

    loop = HapticLoop(controller, device, device.rate_hz, **options)
    try:
        t, x, _ = loop.open()
    except DeviceError:
        loop.stop()
        raise
    if reset:
        controller.reset(x, t)
    mapping = getattr(controller, "mapping", None)
    if mapping is None and scene is not None:
        mapping = scene.mapping(x_m0=x)
    loop.set_reference(controller)
    return loop, mapping


def _watch(loop, scene, mapping, limit: float, on_status, status_every: float) -> str:
    """Start ``loop``, read its snapshot every :data:`WATCH_PERIOD_S` until an event, its own end or Ctrl-C;
    stop it (zero force) whatever happened. Returns why it stopped."""
    from ..teleop.metrics import live_event

    outcome = "timeout"
    wall0 = time.perf_counter()
    next_status = wall0
    try:
        loop.start()
        while True:
            time.sleep(WATCH_PERIOD_S)
            snap = loop.snapshot()
            if not loop.running:  # ended by itself: a device call failed
                outcome = "stopped"
                break
            if scene is not None:  # with a scene there is always a mapping (the scene's, at the least)
                event = live_event(scene, mapping.to_remote(np.asarray(snap["x"], dtype=float)), snap["t"], limit)
            else:
                event = "timeout" if snap["t"] >= limit else None
            if event is not None:
                outcome = event
                break
            if on_status is not None and (now := time.perf_counter()) >= next_status:
                next_status = now + status_every
                elapsed = now - wall0
                p99 = loop.timing().get("lateness_p99_s", 0.0)  # over every tick so far (a few times a second)
                status = {"t": snap["t"], "ticks": int(snap["ticks"]), "lateness_p99_s": p99}
                status["rate_hz"] = snap["ticks"] / elapsed if elapsed > 0 else math.nan
                status.update(force_n=float(np.linalg.norm(snap["force"])), active=bool(snap["active"]), fault=int(snap["fault"]))
                on_status({**status, "outcome": outcome})
    except KeyboardInterrupt:
        outcome = "stopped"
    finally:
        loop.stop()  # zero force, whatever happened
    return outcome


def _finish(loop, scene, mapping, outcome: str, wall0: float):
    """The stopped loop's log (the robot as the mapped master, cut at its first event), its timing, and
    why the log is incomplete (None when every row was kept)."""
    from ..teleop.metrics import cut_at_outcome

    lost = None
    try:
        log = loop.log()
    except LogLostError as exc:  # keep the rows there are, and say so
        log, lost = exc.log, str(exc)
    if mapping is not None:
        log.xr, log.vr = mapping.to_remote(log.xm), mapping.velocity_to_remote(log.vm)
    if scene is not None:
        log, outcome = cut_at_outcome(log, scene, outcome)
    timing = loop.timing()
    elapsed = time.perf_counter() - wall0
    timing.update(wall_s=elapsed, rate_hz=timing.get("ticks", len(log)) / elapsed if elapsed > 0 else math.nan)
    return log, outcome, timing, lost
