"""A simulated haptic device on a ROS 2 graph: publishes the handle's pose and twist, applies the wrench it gets.

It speaks what ``forcedimension_ros2`` speaks (``PoseStamped`` pose, a wrench or a ``Float64MultiArray``
command back), with a twist topic as well, so :class:`~dsguide.ros2.GuidanceNode` can be tried, tested
and measured without hardware. Two ways to run it:

* :meth:`SimulatedDeviceNode.step` -- lock-step: publish the state, wait for the wrench stamped with that
  state's stamp, apply it for one period. Deterministic on a loaded machine (simulated time only
  advances when the node answered): what the tests use to drive a trial to the goal. A pose with no
  answer after :data:`RESEND_S` is published again (``resends`` counts them): best-effort DDS may
  lose a sample or deliver it seconds late on a loaded machine, and a streaming driver would have
  sent the next pose a millisecond later anyway.
* :meth:`SimulatedDeviceNode.run_timed` -- real time: publish at a rate by the wall clock, apply the newest
  wrench each period, and measure how many poses were answered and how late (the benchmark).
"""

from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..devices.base import Device
from .node import DEVICE_QOS, default_axes, split_stamp

__all__ = ["RESEND_S", "SimulatedDeviceNode"]

RESEND_S = 0.25
"""In lock-step, a pose that got no answer in this long is published again [s]."""

_ANSWER_QOS = QoSProfile(depth=16, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)


def _stamp_key(msg) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


class SimulatedDeviceNode(Node):
    """A :class:`~dsguide.devices.Device` (e.g. a :class:`~dsguide.devices.SimulatedDevice` held by a
    simulated person) as a device driver node.

    Parameters
    ----------
    device : Device
        Opened here; its axes are the first ``device.dim`` of the pose.
    pose_topic, twist_topic, wrench_topic : str
        Where the state goes and the wrench comes from (``twist_topic=""``: no twist).
    rate_hz : float, optional
        Period of a lock-step step and of the stamps (default the device's rate).
    axes : sequence of int, optional
        The pose axes that carry the device's axes (default :func:`~dsguide.ros2.node.default_axes`, as the node).
    """

    def __init__(
        self,
        device: Device,
        *,
        node_name: str = "dsguide_device_sim",
        pose_topic: str = "/fd/ee_pose",
        twist_topic: str = "/fd/ee_twist",
        wrench_topic: str = "/dsguide/wrench",
        frame_id: str = "fd_base",
        rate_hz: float | None = None,
        axes=None,
        **node_options,
    ):
        super().__init__(node_name, **node_options)
        self.device = device.open()
        self.axes = list(default_axes(device.dim) if axes is None else axes)
        self.period = 1.0 / float(rate_hz or device.rate_hz)
        self._pose_pub = self.create_publisher(PoseStamped, pose_topic, DEVICE_QOS)
        self._twist_pub = self.create_publisher(TwistStamped, twist_topic, DEVICE_QOS) if twist_topic else None
        # depth 16: an answer must not be pushed out by a zero the node sent for staleness (matched by stamp)
        self._wrench_sub = self.create_subscription(WrenchStamped, wrench_topic, lambda m: None, _ANSWER_QOS)
        self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self.context.handle)
        self._pose, self._twist = PoseStamped(), TwistStamped()
        self._pose.header.frame_id = self._twist.header.frame_id = frame_id
        self._pose.pose.orientation.w = 1.0
        self.offset = 0.0  # stamp = offset + device time (a hold advances the stamps, not the device)
        self.timeouts = 0
        self.resends = 0
        """Poses published again in lock-step because no answer came in :data:`RESEND_S` (see :meth:`step`)."""
        self.sent: list[tuple[float, np.ndarray, np.ndarray]] = []
        """Every state published by :meth:`step`: (stamp, position, velocity)."""
        self.received: list[tuple[float, np.ndarray]] = []
        """Every wrench applied by :meth:`step`: (stamp, force on the device's axes)."""

    def destroy_node(self):
        """Zero force on the device, then the node."""
        self.device.close()
        return super().destroy_node()

    def wait_for_peer(self, timeout: float = 10.0) -> bool:
        """Whether a node subscribes to the pose and publishes the wrench within ``timeout`` [s]."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._pose_pub.get_subscription_count() and self._wrench_sub.handle.get_publisher_count():
                return True
            time.sleep(0.01)
        return False

    # ------------------------------------------------------------------ publishing
    def _publish(self, stamp: float, x: np.ndarray, v: np.ndarray) -> tuple[int, int]:
        key = split_stamp(stamp)
        p3 = np.zeros(3)
        p3[self.axes] = x
        v3 = np.zeros(3)
        v3[self.axes] = v
        if self._twist_pub is not None:  # the twist first: the node pairs them by stamp
            tw = self._twist
            tw.header.stamp.sec, tw.header.stamp.nanosec = key
            tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z = (float(c) for c in v3)
            self._twist_pub.publish(tw)
        ps = self._pose
        ps.header.stamp.sec, ps.header.stamp.nanosec = key
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(c) for c in p3)
        self._pose_pub.publish(ps)
        return key

    def _force(self, msg) -> np.ndarray:
        """A wrench message's force on the device's axes."""
        fo = msg.wrench.force
        return np.array((fo.x, fo.y, fo.z))[self.axes]

    def _take(self, timeout_ns: int):
        ws = self._ws
        ws.clear_entities()
        ws.add_subscription(self._wrench_sub.handle)
        ws.wait(max(0, int(timeout_ns)))
        out = []
        while (got := self._wrench_sub.handle.take_message(WrenchStamped, False)) is not None:
            out.append(got[0])
        return out

    def hold(self, steps: int = 1, timeout: float = 1.0) -> None:
        """Publish the handle where it is, ``steps`` times, with stamps advancing by one period; the device does not
        move and the wrench is not applied (a device waiting for a trial to start). Recorded in :attr:`sent`
        and :attr:`received` as :meth:`step`'s are."""
        for _ in range(steps):
            t, x, _v = self.device.read()
            self._exchange(self.offset + t, x, np.zeros_like(x), timeout)
            self.offset += self.period

    def _exchange(self, stamp: float, x: np.ndarray, v: np.ndarray, timeout: float) -> np.ndarray | None:
        key = self._publish(stamp, x, v)
        self.sent.append((stamp, x.copy(), v.copy()))
        now = time.monotonic()
        end, again = now + timeout, now + RESEND_S
        force = None
        while force is None and (left := end - time.monotonic()) > 0:
            for m in self._take(int(min(left, max(0.0, again - time.monotonic())) * 1e9)):
                if _stamp_key(m) == key:
                    force = self._force(m)
            if force is None and time.monotonic() >= again:  # lost or held up on the way: publish it again
                self._publish(stamp, x, v)
                self.resends += 1
                again += RESEND_S
        if force is None:
            self.timeouts += 1
        self.received.append((stamp, force if force is not None else np.full(self.device.dim, np.nan)))
        return force

    def step(self, timeout: float = 2.0) -> bool:
        """One lock-step period: publish the state, apply the wrench of that stamp. False if none came in time
        (the device then steps with zero force, as a driver whose command stopped would)."""
        t, x, v = self.device.read()
        force = self._exchange(self.offset + t, x, v, timeout)
        self.device.write_force(force if force is not None else np.zeros(self.device.dim))
        return force is not None

    def run_timed(self, seconds: float, rate_hz: float = 1000.0) -> dict:
        """Publish the state at ``rate_hz`` by the wall clock for ``seconds``, apply the newest wrench each period,
        and measure the answers: share of poses answered, pose-to-wrench latency (median, p99, max) [ms].

        The device steps once per period whatever came back (a real device does not wait).
        """
        period = 1.0 / rate_hz
        n = round(seconds * rate_hz)
        sent: dict[tuple[int, int], float] = {}
        latency: list[float] = []
        force = np.zeros(self.device.dim)
        late = 0
        deadline = time.perf_counter()
        for _ in range(n):
            t, x, v = self.device.read()
            key = self._publish(self.offset + t, x, v)
            sent[key] = time.perf_counter()
            deadline += period
            while (left := deadline - time.perf_counter()) > 0:
                for m in self._take(int(left * 1e9)):
                    k = _stamp_key(m)
                    if k in sent:
                        latency.append(time.perf_counter() - sent.pop(k))
                        force = self._force(m)
            if -left > period:
                late += 1
            self.device.write_force(force)
        end = time.perf_counter() + 0.05  # the last answers
        while sent and (left := end - time.perf_counter()) > 0:
            for m in self._take(int(left * 1e9)):
                if (k := _stamp_key(m)) in sent:
                    latency.append(time.perf_counter() - sent.pop(k))
        lat = np.asarray(latency) * 1e3
        return {
            "poses": n,
            "answered": len(lat) / n if n else math.nan,
            "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else math.nan,
            "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else math.nan,
            "latency_max_ms": float(lat.max()) if lat.size else math.nan,
            "late_periods": late,
        }
