"""The guidance node with the device in dsguide's own loop: ROS 2 gets the remote robot's target.

The other way to hold the device (:class:`~dsguide.ros2.GuidanceNode` takes the device's pose from a
ROS 2 driver): here the device stays in dsguide's real-time loop — the simulated master or a Force
Dimension device in the native :class:`~dsguide.rt.HapticLoop`, a Haply Inverse3 in a Python
:class:`~dsguide.devices.DeviceLoop` — and the node publishes what a robot needs: the remote robot's
target (eq. 6) at ``target_rate_hz``, the force the loop renders, the guidance state and the events,
and takes the robot's measured pose for the goal and the collisions. The force never crosses the
network: the loop that renders it holds the device; ROS 2 only carries the robot's side.

The same services, parameters and logs as the ROS-device node. One thread (the *watcher*) starts and
stops the trials' loops, reads their snapshots and publishes; the services hand it their requests.
Every way out — a stopped trial, the goal, a device failure, ``destroy_node()`` — stops the loop, which
leaves zero force on the device.
"""

from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ..errors import DeviceError, LogLostError, UserError
from ..native import twin
from ..teleop.conditions import TELEOP_CONDITIONS, condition_controller
from ..teleop.log import TrialLog
from .node import GuidanceNode
from .pump import _MAX_AXES, _Trial

__all__ = ["LOOP_DEVICES", "LoopGuidanceNode"]

LOOP_DEVICES = ("sim", "forcedimension", "haply")
"""The ``device`` parameter's values (``haply:ws://HOST:PORT`` too): the device in dsguide's loop."""


class LoopGuidanceNode(GuidanceNode):
    """The guidance with the device in dsguide's loop, on a ROS 2 graph (``dsguide ros2 --device ...``).

    Parameters are :data:`~dsguide.ros2.node.PARAMETERS`; ``device`` must name the device (``sim``,
    ``forcedimension``, ``haply`` or ``haply:ws://HOST:PORT``); ``operator`` holds the simulated master;
    the pose, twist and command topics are not used (the loop reads the device itself).
    """

    def _check_device(self, device: str) -> None:
        if not (device in LOOP_DEVICES or device.startswith("haply:ws://")):
            raise UserError(f"ros2: device must be sim, forcedimension, haply or haply:ws://HOST:PORT, got {device!r}")
        if device.startswith("haply:"):
            from ..devices.haply import check_url

            check_url(device[len("haply:") :])  # a malformed address: refused at start
        if self._p["operator"] not in ("novice", "expert", "none"):
            raise UserError(f"ros2: operator must be novice, expert or none, got {self._p['operator']!r}")
        rate = self._p["target_rate_hz"]
        if not (math.isfinite(rate) and 1.0 <= rate <= 4000.0):
            raise UserError(f"ros2: target_rate_hz must lie in [1, 4000] Hz, got {rate!r}")

    def _subscribe(self, sub) -> None:
        """Only the robot's measured pose: the loop reads the device."""
        self._pose_sub = self._twist_sub = None
        self._robot_sub = sub(PoseStamped, self._p["robot_pose_topic"])

    def _describe(self) -> str:
        return (f"guidance ({self.controller_name}) with the {self._p['device']} device in dsguide's loop -> "
                f"{self._target_pub.topic_name} at {self._p['target_rate_hz']:g} Hz; scene {self.scene.name!r}")  # fmt: skip

    # ------------------------------------------------------------------ the watcher thread
    def _pump(self) -> None:
        ws = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, self.context.handle)
        period = 1.0 / self._p["target_rate_hz"]
        next_pub = time.monotonic()
        try:
            while self._running and self.context.ok():
                ws.clear_entities()
                ws.add_subscription(self._robot_sub.handle)
                ws.add_guard_condition(self._wake.handle)
                ws.wait(max(0, int(1e9 * min(next_pub - time.monotonic(), 0.002))))
                now = time.monotonic()
                self._take_robot(now)  # ready or not (the pump's reason: a wait set can miss a sample)
                while self._requests:
                    self._serve(*self._requests.popleft())
                if now >= next_pub:
                    next_pub = max(next_pub + period, now)  # a late turn is not caught up
                    self._watch(now)
        except Exception as exc:  # the loop's end stops the force; say why the watcher failed
            self.get_logger().error(f"the guidance watcher failed ({type(exc).__name__}: {exc}); the loop is stopped")
            raise
        finally:
            self._end_trial("stopped", publish=False)
            while self._requests:
                _, done, answer = self._requests.popleft()
                answer.update(success=False, message="the node is shutting down")
                done.set()

    def _watch(self, now: float) -> None:
        tr = self._trial
        if tr is None:
            if now >= self._next_state:
                self._next_state = now + 1.0 / self._p["state_rate_hz"]
                self._publish_state(0.0)
            return
        loop = tr.loop
        snap = loop.snapshot()
        if not loop.running:  # ended by itself: a device failure (its force is zero)
            why = loop.error or "the loop stopped by itself"
            self.get_logger().error(f"{why}; the force is zero")
            self._event({"type": "error", "message": f"{why}; the force was zeroed"})
            self._end_trial("stopped")
            return
        t, x = float(snap["t"]), np.asarray(snap["x"], dtype=float)
        self._t_pose, self._wall_pose, self._have_pose = t, now, True
        self._poses = int(snap["ticks"])
        f = np.asarray(snap["force"], dtype=float)
        self._f3[:] = 0.0
        self._f3[self.axes] = f
        self._cmd = _Snap(snap)
        x_r = tr.mapping.to_remote(x).tolist()
        now_msg = self.get_clock().now().to_msg()
        self._publish_force(self._f3, now_msg.sec + 1e-9 * now_msg.nanosec)
        self._publish_target(x_r, now_msg)
        if now >= self._next_state:
            self._next_state = now + 1.0 / self._p["state_rate_hz"]
            self._publish_state(t + tr.t0)
        robot = self._robot_x if now - self._wall_robot <= self._p["robot_pose_timeout_s"] else x_r
        if (event := self._event_at(robot, t)) is not None:
            self._end_trial(event)

    # ------------------------------------------------------------------ trials (watcher thread)
    def _do_start(self, arg) -> dict:
        kind, controller, _ = arg
        if self._trial is not None:
            return {"success": False, "message": f"a {self._trial.kind} is running; stop it first"}
        if controller is None:  # a recording: the device in free mode
            controller = condition_controller(TELEOP_CONDITIONS["free"], self.model, self.scene, self.start)
        try:
            loop, mapping, x0 = self._open_loop(controller)
            loop.start()
        except DeviceError as exc:
            return {"success": False, "message": f"{exc} (no {kind} started)"}
        self._cmd = None
        tr = _Trial(kind, controller if kind == "trial" else None, mapping, (0.0, 0.0, 0.0), 0.0)
        tr.loop, tr.loop_controller = loop, controller
        self._trial = tr
        self._event({"type": f"{kind}_started", "controller": self.controller_name if kind == "trial" else None,
                     "start": self.start.tolist(), "master": x0.tolist(), "device": self._p["device"]})  # fmt: skip
        return {"success": True, "message": f"{kind} started on the {self._p['device']} device at the master's "
                                            f"{np.round(x0, 4).tolist()} m"}  # fmt: skip

    def _open_loop(self, controller):
        """The trial's loop on the device, opened, the controller reset where the handle is: ``(loop, mapping, x0)``."""
        from ..devices.device_loop import open_device_loop
        from ..devices.loop import open_native
        from ..rt import SHARED_SPIN_SECONDS, HapticLoop, PythonHapticLoop, make_loop

        device, scene = self._p["device"], self.scene
        if device == "sim":
            from ..teleop.operators import Expert, Novice
            from ..teleop.trial import prepare_trial

            op = {"novice": Novice, "expert": Expert}[self._p["operator"]]() if self._p["operator"] != "none" else None
            rate = float(scene.device["rate"])
            ticks = int(scene.time_limit * rate) + 2
            mapping, dev = prepare_trial(scene, controller, op, self.start, seed=self._seed(), rate=rate, n_ticks=ticks)
            loop = make_loop(controller, dev, rate, spin=SHARED_SPIN_SECONDS)
            if op is not None:
                if isinstance(loop, HapticLoop) and twin(op) is None:
                    loop = PythonHapticLoop(controller, dev, rate)
                loop.set_operator(op)
            return loop, mapping, mapping.x_m0.copy()
        if device == "forcedimension":
            from ..devices import ForceDimensionDevice

            loop, mapping = open_native(controller, ForceDimensionDevice.for_scene(scene), spin=SHARED_SPIN_SECONDS)
        else:
            from ..devices import HaplyDevice

            url = {"url": device[len("haply:") :]} if device.startswith("haply:") else {}
            loop, mapping = open_device_loop(controller, HaplyDevice.for_scene(scene, **url))
        return loop, mapping, mapping.x_m0.copy()

    _trials_run = 0  # trials started on the simulated master: each one's operator seed

    def _seed(self) -> int:
        self._trials_run += 1
        return self._trials_run

    def _end_trial(self, outcome: str, publish: bool = True) -> None:
        tr, self._trial = self._trial, None
        if tr is None:
            return
        tr.outcome = outcome
        tr.loop.stop()  # zero force on the device
        self._f3[:] = 0.0
        if publish:
            self._publish_zero()
        try:
            log = tr.loop.log()
        except LogLostError as exc:  # the rows kept are saved; the loss is said
            log = exc.log
            self._event({"type": "error", "message": str(exc)})
        log.xr, log.vr = tr.mapping.to_remote(log.xm), tr.mapping.velocity_to_remote(log.vm)
        tr.loop_log, tr.n = log, len(log)
        if tr.tunnel and log.active.any():
            on = int(np.argmax(log.active))
            off = np.flatnonzero(~log.active[on:])
            tr.escaped_at = float(log.t[on + off[0]]) if off.size else None
        if tr.n:
            self._worker.submit(self._finish, tr)

    def _publish_zero(self) -> None:
        self._publish_force(np.zeros(_MAX_AXES), self.get_clock().now().nanoseconds * 1e-9)

    def _log(self, tr: _Trial) -> TrialLog:
        log = tr.loop_log
        m = tr.mapping
        log.meta.update(source="ros2", kind=tr.kind, controller=self.controller_name if tr.kind == "trial" else "free",
                        scene=self.scene.name, start=self.start.tolist(), beta=m.beta, x_m0=m.x_m0.tolist(),
                        device_spec=self._p["device"], robot="the target of eq. 6")  # fmt: skip
        if self._p["device"] == "sim":
            log.meta["operator"] = self._p["operator"]
        return log


class _Snap:
    """A loop snapshot as the state topic reads a controller command (``active``, ``closeness``, ``k_perp``)."""

    __slots__ = ("active", "closeness", "fault", "k_perp")

    def __init__(self, snap: dict):
        self.active, self.closeness = bool(snap["active"]), float(snap["closeness"])
        self.k_perp, self.fault = float(snap["k_perp"]), int(snap["fault"])
