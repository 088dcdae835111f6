"""The device side of the ROS 2 node: one thread takes the poses, ticks the controller, publishes the wrench.

It waits on the pose subscriptions itself (an rcl wait set, not an executor: a Python executor builds its
wait set anew on every spin), ticks the controller (the native core where built) on each pose and
publishes the wrench for that pose's stamp. :class:`DeviceSide` is the half of
:class:`~dsguide.ros2.GuidanceNode` that only this thread runs; the node's services hand it their
requests through a queue.
"""

from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..teleop.log import TrialLog

__all__ = ["CLOCK_RESTART_S", "DEVICE_QOS", "EVENT_QOS", "FAULTS", "PHASES", "START_WAIT_S", "STATE_FIELDS", "DeviceSide",
           "default_axes", "split_stamp"]  # fmt: skip

DEVICE_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE
)
"""The QoS of every 1 kHz topic (pose, twist, wrench, command, robot target and pose, state): best effort,
depth 1. A late sample is worth nothing to a force loop: a reliable topic would resend it and queue the
next one behind it; the newest one is all that matters. A reliable publisher matches it too."""
EVENT_QOS = QoSProfile(
    depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE
)
"""The QoS of the event topic (trial started, ended, model learned): reliable, each event counts."""

STATE_FIELDS = ("t", "phase", "active", "closeness", "k_perp", "tunnel", "fault", "force_n", "poses", "faults")
"""The entries of the state topic's ``Float64MultiArray`` (its layout's label lists them, comma-separated)."""
PHASES = {"idle": 0, "trial": 1, "recording": 2}
"""``phase`` on the state topic."""
FAULTS = {"none": 0, "controller_input": 1, "controller_output": 2, "stale_pose": 8, "bad_pose": 16, "stale_twist": 32,
          "target_limited": 64}  # fmt: skip
"""``fault`` on the state topic (bits): the controller's own (input, output), no pose for ``stale_timeout_s``,
a pose that is not finite or whose stamp did not advance, a twist topic that stopped, a robot target held
at the edge of ``robot_limits``."""
CLOCK_RESTART_S = 1.0
"""A pose stamped this much before the last one is a device clock that restarted (a simulator reset), not a
stale message: a running trial ends, and the stamps are followed from the new one on [s]."""

_MAX_AXES = 3
_WAIT_NS = 2_000_000  # the pump checks staleness and requests at least every 2 ms
_LISTEN_PERIOD_S = 0.1
START_WAIT_S = 1.0
"""A start asked while the pose stream pauses waits this long for the next pose [s] before it is refused."""
_PAIR_WAIT_S = 0.0005  # a pose waits this long at most for the twist of its stamp [s]


def _unused(msg) -> None:  # pragma: no cover - the pump takes these messages; no executor calls it
    """The callback of the pump's subscriptions."""


def default_axes(dim: int) -> list[int]:
    """The device axes a ``dim``-dimensional task uses by default: y and z in 2-D (as the Force Dimension adapter), all in 3-D."""
    return [1, 2][:dim] if dim < 3 else [0, 1, 2]


def split_stamp(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a time [s] (nanoseconds rounded, never 1e9)."""
    sec = math.floor(t)
    return int(sec), min(round((t - sec) * 1e9), 999_999_999)


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class _Trial:
    """What the pump records of a trial or a demonstration recording: rows in a preallocated array that doubles
    when full (no Python object per row for the garbage collector to walk at 1 kHz)."""

    def __init__(self, kind: str, controller, mapping, hold, t0: float):
        self.kind, self.controller, self.mapping = kind, controller, mapping
        self.map = (mapping.x_m0.tolist(), mapping.x_r0.tolist(), mapping.beta)
        self.tunnel = controller is not None and controller.tunnel_enabled
        self.hold, self.t0 = hold, t0
        n = mapping.dim
        self._buf = np.empty((8192, 1 + 3 * n + 4))  # t, x_m, v_m, u_c, active, closeness, k_perp, fault
        self.n = 0
        self.escaped_at: float | None = None
        self.was_active = False
        self.outcome: str | None = None
        self.log: TrialLog | None = None

    def append(self, row: tuple) -> None:
        buf = self._buf
        if self.n == buf.shape[0]:
            grown = np.empty((2 * buf.shape[0], buf.shape[1]))
            grown[: self.n] = buf
            self._buf = buf = grown
        buf[self.n] = row
        self.n += 1

    @property
    def rows(self) -> np.ndarray:
        return self._buf[: self.n]


class DeviceSide:
    """The pump: everything here runs on the node's device-side thread (see the module's docstring)."""

    # ------------------------------------------------------------------ the pump (device side)
    def _pump(self) -> None:
        subs = [s for s in (self._pose_sub, self._twist_sub, self._robot_sub) if s is not None]
        ws = _rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, self.context.handle)
        try:
            while self._running and self.context.ok():
                ws.clear_entities()
                for s in subs:
                    ws.add_subscription(s.handle)
                ws.add_guard_condition(self._wake.handle)
                ws.wait(_WAIT_NS)
                now = time.monotonic()
                # every subscription is taken from after every wake, ready or not: the wait set can miss a sample that
                # arrives as it is being built (seen in lock-step: a pose and its twist sat untaken until the stream
                # went stale); an empty take costs a few microseconds
                if self._robot_sub is not None:
                    self._take_robot(now)
                if self._twist_sub is not None:
                    self._take_twists(now)
                self._take_poses(now)
                if self._pending is not None and now - self._pending[1] > _PAIR_WAIT_S:  # its twist never came
                    self._on_pose(*self._pending)
                while self._requests:
                    self._serve(*self._requests.popleft())
                if self._deferred:  # starts waiting for a fresh pose
                    waiting, self._deferred = self._deferred, []
                    for request in waiting:
                        self._serve(*request)
                now = time.monotonic()
                self._check_stale(now)
                self._listen(now)
        except Exception as exc:  # the pump must never leave a force behind
            self.get_logger().error(f"the guidance pump failed ({type(exc).__name__}: {exc}); the wrench is zero")
            raise
        finally:
            self._end_trial("stopped", publish=False)
            try:
                self._publish_zero()
            except Exception as exc:  # rclpy.shutdown() came first: nothing can be published any more
                self.get_logger().error(
                    f"no zero wrench could be published ({exc}): call destroy_node() before rclpy.shutdown(); "
                    "the device driver's own command timeout must stop the force"
                )
            self._requests.extend(self._deferred)
            while self._requests:  # nobody is left to serve them
                _, done, answer = self._requests.popleft()
                answer.update(success=False, message="the node is shutting down")
                done.set()

    def _take_robot(self, now: float) -> None:
        while (got := self._robot_sub.handle.take_message(PoseStamped, False)) is not None:
            p = got[0].pose.position
            p3 = (p.x, p.y, p.z)
            x = [p3[a] for a in self.robot_axes]
            if math.isfinite(sum(x)):
                self._robot_x, self._wall_robot = x, now

    def _take_twists(self, now: float) -> None:
        while (got := self._twist_sub.handle.take_message(TwistStamped, False)) is not None:
            lin = got[0].twist.linear
            v = np.array((lin.x, lin.y, lin.z))
            if np.isfinite(v).all():
                self._twists[_stamp(got[0])] = v
                self._wall_twist = now
                while len(self._twists) > 8:
                    self._twists.popitem(last=False)
        if self._pending is not None and _stamp(self._pending[0]) in self._twists:  # the pose was waiting for this twist
            self._on_pose(*self._pending)

    def _take_poses(self, now: float) -> None:
        while (got := self._pose_sub.handle.take_message(PoseStamped, False)) is not None:
            msg = got[0]
            if self._pending is not None:  # a newer pose came before the older one's twist: the older one first
                self._on_pose(*self._pending)
            if self._twist_sub is None or _stamp(msg) in self._twists:
                self._on_pose(msg, now)
            else:
                self._pending = (msg, now)  # its twist (same stamp) is on its way: tick when it is here

    def _on_pose(self, msg, now: float) -> None:
        """One pose: its velocity, the controller's force (a trial) or zero, the wrench for its stamp, the robot's target.

        Python floats and preallocated arrays: at 1 kHz every numpy call on a 3-vector costs a microsecond.
        """
        if self._pending is not None and self._pending[0] is msg:
            self._pending = None
        t = _stamp(msg)
        pos = msg.pose.position
        p3 = (pos.x, pos.y, pos.z)
        if math.isfinite(t) and t < self._t_pose - CLOCK_RESTART_S:  # the driver's clock restarted
            self.get_logger().warning(f"the device's clock went back from {self._t_pose:.3f} to {t:.3f} s: a restart")
            if self._trial is not None:
                self._end_trial("stopped")
            self._event({"type": "device_clock_restarted", "from": self._t_pose, "to": t})
            self._t_pose, self._have_pose = -math.inf, False
            self._twists.clear()
        if not math.isfinite(t + p3[0] + p3[1] + p3[2]) or t <= self._t_pose:
            why = "a stamp that did not advance" if math.isfinite(t + p3[0] + p3[1] + p3[2]) else "a value that is not finite"
            self._bad_pose(f"a pose with {why} (stamp {t!r}): zero wrench", t)
            return
        v3 = self._v3
        if self._twist_sub is not None:
            tw = self._twists.get(t)
            if tw is None:  # its own twist did not come in time: the newest one, if it is fresh
                fresh = self._twists and now - self._wall_twist <= self._p["stale_timeout_s"]
                tw = next(reversed(self._twists.values())) if fresh else None
            if tw is None:
                self._fault |= FAULTS["stale_twist"]
                self._faults += 1
                self._f3[:] = 0.0
                self._t_pose, self._wall_pose, self._have_pose = t, now, True  # the pose stream itself is alive
                self._answer(self._f3, t, now)  # the answer to this pose: zero
                where = self._twist_sub.topic_name
                message = f"no fresh twist on {where} for the pose at {t:.3f}: zero wrench"
                self.get_logger().warning(message, throttle_duration_sec=1.0)
                return
            self._fault &= ~FAULTS["stale_twist"]
            v3[0], v3[1], v3[2] = tw
        elif self._have_pose and now - self._wall_pose <= self._p["stale_timeout_s"]:
            dt = t - self._t_pose
            alpha = dt / (dt + self._tau)
            prev = self._x3_prev
            for j in range(3):
                v3[j] += alpha * ((p3[j] - prev[j]) / dt - v3[j])
        else:
            v3[0] = v3[1] = v3[2] = 0.0
        self._x3_prev = p3
        self._t_pose, self._wall_pose, self._have_pose = t, now, True
        self._poses += 1
        x, v = self._x, self._v
        for i, a in enumerate(self.axes):
            x[i] = p3[a]
            v[i] = v3[a]
        f3 = self._f3
        f3[0] = f3[1] = f3[2] = 0.0
        self._fault &= ~FAULTS["stale_pose"]  # the others stay until a state message has shown them
        tr = self._trial
        if tr is None:
            self._answer(f3, t, now)
            return
        tt = t - tr.t0
        xl, vl = x.tolist(), v.tolist()
        if tr.kind == "trial":
            cmd = tr.controller.tick(tt, x, v)
            self._cmd = cmd
            fl = cmd.force.tolist()
            for i, a in enumerate(self.axes):
                f3[a] = fl[i]
            if cmd.fault:
                self._fault |= cmd.fault
                self._faults += 1
            if tr.tunnel:
                if cmd.active:
                    tr.was_active = True
                elif tr.was_active and tr.escaped_at is None:
                    tr.escaped_at = tt
            tr.append((tt, *xl, *vl, *fl, cmd.active, cmd.closeness, cmd.k_perp, cmd.fault))
        else:
            tr.append((tt, *xl, *vl, *self._zeros, False, 0.0, 0.0, 0))
        k, d = self._hold_gains
        for a in self._free_axes:
            f3[a] = k * (tr.hold[a] - p3[a]) - d * v3[a]
        self._answer(f3, t, now)
        m = tr.map  # x_r = (x_m - x_m0) / beta + x_r0 (eq. 6), in floats
        x_r = [(xl[i] - m[0][i]) / m[2] + m[1][i] for i in range(self.dim)]
        self._publish_target(x_r, msg.header.stamp)
        robot = self._robot_x if now - self._wall_robot <= self._p["robot_pose_timeout_s"] else x_r
        if (event := self._event_at(robot, tt)) is not None:
            self._end_trial(event)

    def _answer(self, f3: np.ndarray, t: float, now: float) -> None:
        self._publish_force(self._guard(f3), t)
        if now >= self._next_state:
            self._next_state = now + 1.0 / self._p["state_rate_hz"]
            self._publish_state(t)

    def _guard(self, f3: np.ndarray) -> np.ndarray:
        """``f3`` finite and within the device's force limit (in place)."""
        n2 = f3[0] * f3[0] + f3[1] * f3[1] + f3[2] * f3[2]
        if not math.isfinite(n2):
            f3[0] = f3[1] = f3[2] = 0.0
            self._fault |= FAULTS["controller_output"]
        elif n2 > self._max_force2:
            f3 *= self.max_force / math.sqrt(n2)
        return f3

    def _bad_pose(self, message: str, t: float) -> None:
        self._f3[:] = 0.0
        self._fault |= FAULTS["bad_pose"]
        self._faults += 1
        self._publish_zero()
        self.get_logger().warning(message, throttle_duration_sec=1.0)

    def _listen(self, now: float) -> None:
        """Which 1 kHz topics anyone subscribes to, ten times a second: turning a message into its C form costs
        ~30 us in rclpy, so a topic nobody hears is not published (a new subscriber is heard within 0.1 s)."""
        if now < self._next_listen:
            return
        self._next_listen = now + _LISTEN_PERIOD_S
        pubs = (self._wrench_pub, self._command_pub, self._target_pub)
        self._heard = [p is not None and p.get_subscription_count() > 0 for p in pubs]

    def _check_stale(self, now: float) -> None:
        if not self._have_pose or now - self._wall_pose <= self._p["stale_timeout_s"]:
            return
        if not self._fault & FAULTS["stale_pose"]:
            self._fault |= FAULTS["stale_pose"]
            self._faults += 1
            self.get_logger().warning(f"no pose on {self._pose_sub.topic_name} for {self._p['stale_timeout_s']} s: zero wrench")
            self._v3[:] = 0.0
            self._f3[:] = 0.0
        if now - self._stale_sent >= 0.1:  # the zero again ten times a second, for a driver that joins late
            self._stale_sent = now
            self._publish_zero()
            self._publish_state(self._t_pose)

    def _publish_zero(self) -> None:
        """A zero wrench not in answer to a pose: stamped with the device's clock now (the last pose's stamp plus the
        time since it came, at least 1 ns later), never with a stamp a real answer carried."""
        if not math.isfinite(self._t_pose):
            self._publish_force(np.zeros(_MAX_AXES), 0.0)
            return
        elapsed = max(time.monotonic() - self._wall_pose, 1e-9)
        self._publish_force(np.zeros(_MAX_AXES), self._t_pose + elapsed)

    def _publish_force(self, f3: np.ndarray, t: float) -> None:
        w = self._wrench
        w.header.stamp.sec, w.header.stamp.nanosec = split_stamp(t)
        fo = w.wrench.force
        fo.x, fo.y, fo.z = float(f3[0]), float(f3[1]), float(f3[2])
        heard = self._heard
        if heard[0]:
            self._wrench_pub.publish(w)
        if heard[1]:
            self._command.data = [fo.x, fo.y, fo.z, *self._command_pad]
            self._command_pub.publish(self._command)

    def _publish_target(self, x_r, stamp) -> None:
        """The robot's target, held in ``robot_limits`` (the fault bit ``target_limited`` says when it was)."""
        q = self._robot_fixed.tolist()
        lo, hi = self._robot_lo, self._robot_hi
        for i, a in enumerate(self.robot_axes):
            x = x_r[i]
            if x < lo[i] or x > hi[i]:
                x = lo[i] if x < lo[i] else hi[i]
                self._fault |= FAULTS["target_limited"]
            q[a] = x
        tg = self._target
        tg.header.stamp = stamp
        pp = tg.pose.position
        pp.x, pp.y, pp.z = float(q[0]), float(q[1]), float(q[2])
        if self._heard[2]:
            self._target_pub.publish(tg)

    def _publish_state(self, t: float) -> None:
        tr, cmd = self._trial, self._cmd
        guided = tr is not None and tr.kind == "trial" and cmd is not None
        d = self._state.data
        d[0] = (t - tr.t0) if tr is not None else 0.0
        d[1] = float(PHASES[tr.kind if tr is not None else "idle"])
        d[2] = float(guided and cmd.active)
        d[3] = float(cmd.closeness) if guided else 0.0
        d[4] = float(cmd.k_perp) if guided else 0.0
        d[5] = float(guided and tr.tunnel)
        d[6] = float(self._fault)
        d[7] = float(np.linalg.norm(self._f3))
        d[8] = float(self._poses)
        d[9] = float(self._faults)
        self._state_pub.publish(self._state)
        self._fault &= FAULTS["stale_pose"] | FAULTS["stale_twist"]  # shown once; the conditions that last stay
