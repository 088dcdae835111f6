"""Benchmark: pose-to-wrench over loopback DDS at 1 kHz -- dsguide's ROS 2 node beside a plain rclpy echo node.

A device-simulating node (:class:`dsguide.ros2.SimulatedDeviceNode`, this process, SCHED_FIFO when the
machine grants it, as a ros2_control driver runs) publishes the simulated master's pose at 1 kHz by
the wall clock and takes back the wrench stamped with each pose's stamp. The peers, each a process of
its own, interleaved round by round:

* ``dsguide`` -- ``dsguide ros2`` (VSDS, force by the native core when built; device side and DDS
  threads at SCHED_FIFO where granted);
* ``echo`` -- the plain rclpy answer: a subscription callback that publishes a wrench, ``rclpy.spin``;
* ``echo-fifo`` -- the same echo with its whole process at SCHED_FIFO (what the real-time priority
  alone buys).

Reported per peer: share of poses answered, pose-to-wrench latency p50 / p99 / max [ms] (medians over
rounds and the spread). Run: ``python benchmarks/bench_ros2.py [--seconds S] [--rounds R] [--quick]``;
writes ``benchmarks/results/bench_ros2.json``. Needs rclpy (``pip install "dsguide[ros2]"``); without it
the benchmark says "not measured" and writes nothing.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _timing import machine_info, save

ECHO = """
import os, sys
if sys.argv[1] == "fifo":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
import rclpy
from rclpy.node import Node
from geometry_msgs.msg import PoseStamped, WrenchStamped
from dsguide.ros2 import DEVICE_QOS
rclpy.init()
node = Node("echo")
pub = node.create_publisher(WrenchStamped, "/dsguide/wrench", DEVICE_QOS)
out = WrenchStamped()
def answer(msg):
    out.header.stamp = msg.header.stamp
    out.wrench.force.x = -msg.pose.position.x
    pub.publish(out)
node.create_subscription(PoseStamped, "/fd/ee_pose", answer, DEVICE_QOS)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def _fifo() -> str:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
        return "SCHED_FIFO 60"
    except (PermissionError, OSError, AttributeError) as exc:
        return f"normal (SCHED_FIFO refused: {exc})"


class Hand:
    """A hand holding the handle on a 1 cm circle around ``x0`` at 0.5 Hz (stiff, damped): the guided trial neither
    ends at the goal nor stands still during the measurement."""

    def __init__(self, x0, radius: float = 0.01, hz: float = 0.5, stiffness: float = 3000.0, damping: float = 30.0):
        self.x0, self.radius, self.w, self.k, self.d = np.asarray(x0, dtype=float), radius, 2 * np.pi * hz, stiffness, damping

    def force(self, t, x, v, u_prev):
        target = self.x0 + self.radius * np.array([np.cos(self.w * t) - 1.0, np.sin(self.w * t)])
        return self.k * (target - x) - self.d * v


def _start_trial(sim, rate: float):
    from std_srvs.srv import Trigger

    client = sim.create_client(Trigger, "/dsguide/start_trial")
    if not client.wait_for_service(60):
        raise RuntimeError("dsguide: no start_trial service")
    import rclpy

    future = client.call_async(Trigger.Request())
    end = time.monotonic() + 30
    while not future.done() and time.monotonic() < end:
        sim.run_timed(0.05, rate)  # the device streams meanwhile (a trial starts on a fresh pose)
        rclpy.spin_once(sim, timeout_sec=0)
    if not future.done():
        raise RuntimeError("dsguide: start_trial did not answer in 30 s")
    return future.result()


def _peer(kind: str, script: Path, log: Path):
    if kind == "dsguide":
        cmd = [sys.executable, "-m", "dsguide", "ros2", "--log", str(log), "--realtime", "auto"]
    else:
        cmd = [sys.executable, str(script), "fifo" if kind == "echo-fifo" else "normal"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(log.parent / f"{kind}.err", "w"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of one measured run [s] (default 10)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds; each runs every peer once (default 3)")
    ap.add_argument("--rate", type=float, default=1000.0, help="pose rate [Hz] (default 1000)")
    ap.add_argument("--harness", choices=["fifo", "normal"], default="fifo",
                    help="the device side's priority: fifo (default, as a ros2_control driver runs) or normal")  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="1 round of 1 s (the smoke test)")
    args = ap.parse_args()
    if args.quick:
        args.seconds, args.rounds = 1.0, 1
    try:
        import rclpy
    except ImportError:
        print("bench_ros2: not measured (no rclpy: pip install 'dsguide[ros2]' or source a ROS 2 installation)")
        return 0
    from dsguide import backend
    from dsguide.devices import SimulatedDevice
    from dsguide.ros2 import SimulatedDeviceNode
    from dsguide.scene import default_scene

    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    harness = _fifo() if args.harness == "fifo" else "normal"  # before rclpy.init: the device's DDS threads inherit it
    rclpy.init()
    scene = default_scene()
    from dsguide.teleop.trial import centred_mapping

    mapping = centred_mapping(scene, scene.starts["default"])
    peers = ["dsguide", "echo", "echo-fifo"]
    runs: dict[str, list[dict]] = {p: [] for p in peers}
    with tempfile.TemporaryDirectory(dir=os.environ.get("DSGUIDE_BENCH_TMP")) as tmp:
        script = Path(tmp) / "echo.py"
        script.write_text(ECHO)
        for r in range(args.rounds):
            for kind in peers:
                proc = _peer(kind, script, Path(tmp) / "logs")
                device = SimulatedDevice(scene, x0=mapping.x_m0).attach(Hand(mapping.x_m0))
                name = f"bench_device_{r}_{kind.replace('-', '_')}"
                sim = SimulatedDeviceNode(device, node_name=name, twist_topic="")  # as forcedimension_ros2: a pose only
                try:
                    if not sim.wait_for_peer(60):
                        raise RuntimeError(f"{kind}: the peer did not come up in 60 s")
                    if kind == "dsguide":  # a guided trial: every answer is the VSDS force of that pose
                        started = _start_trial(sim, args.rate)
                        if not started.success:
                            raise RuntimeError(f"dsguide: start_trial refused: {started.message}")
                    sim.run_timed(0.3, args.rate)  # warm-up: discovery settles, the first samples are not measured
                    res = sim.run_timed(args.seconds, args.rate)
                    res["forces_nonzero"] = bool(np.abs(device.applied).max() > 0)
                finally:
                    sim.destroy_node()
                    proc.terminate()
                    proc.wait(timeout=30)
                runs[kind].append(res)
                print(f"round {r + 1} {kind:10s} answered {100 * res['answered']:6.2f} %  p50 {res['latency_p50_ms']:.3f} ms  "
                      f"p99 {res['latency_p99_ms']:.3f} ms  max {res['latency_max_ms']:.2f} ms", flush=True)  # fmt: skip
    rclpy.shutdown()
    summary = {}
    for kind, rs in runs.items():
        summary[kind] = {
            key: {"median": float(np.median([x[key] for x in rs])), "min": float(np.min([x[key] for x in rs])),
                  "max": float(np.max([x[key] for x in rs]))}
            for key in ("answered", "latency_p50_ms", "latency_p99_ms", "latency_max_ms")
        }  # fmt: skip
    print("\npeer        answered   p50 [ms]  p99 [ms]   (medians over rounds)")
    for kind, s in summary.items():
        p50, p99 = s["latency_p50_ms"]["median"], s["latency_p99_ms"]["median"]
        print(f"{kind:10s} {100 * s['answered']['median']:8.2f} %  {p50:8.3f}  {p99:8.3f}")
    ratio = summary["echo"]["latency_p99_ms"]["median"] / summary["dsguide"]["latency_p99_ms"]["median"]
    print(f"p99 latency: the plain echo's is {ratio:.1f}x dsguide's (same run)")
    goals = {"answered": ">= 0.999", "latency_p99_ms": "< 1.0"}
    held = {"answered": summary["dsguide"]["answered"]["median"] >= 0.999,
            "latency_p99_ms": summary["dsguide"]["latency_p99_ms"]["median"] < 1.0}  # fmt: skip
    print(f"goals (dsguide, medians): answered >= 99.9 % {'holds' if held['answered'] else 'MISSED'}; "
          f"p99 < 1 ms {'holds' if held['latency_p99_ms'] else 'MISSED'}")  # fmt: skip
    payload = {"machine": machine_info(), "goals": goals, "goals_held": held,
                "backend": backend(), "harness": harness, "rate_hz": args.rate, "seconds": args.seconds,
               "rounds": args.rounds, "load_avg": os.getloadavg(), "runs": runs, "summary": summary,
               "echo_p99_over_dsguide_p99": ratio, "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    name = "bench_ros2" if args.harness == "fifo" else "bench_ros2_normal_harness"
    # a quick run never replaces the recorded result; the smoke test names its own folder and reads name.json
    quick = args.quick and "DSGUIDE_BENCH_OUT" not in os.environ
    print(save(name + ("_quick" if quick else ""), payload))
    return 0


if __name__ == "__main__":
    sys.exit(main())
