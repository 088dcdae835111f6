"""``dsguide ros2``: the guidance node in a process of its own, real-time where the machine allows it."""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading

from ..errors import UserError
from . import require_rclpy

__all__ = ["REALTIME_PRIORITY", "run"]

_SWITCH_INTERVAL_S = 2e-4
"""The interpreter's thread switch interval in the node's process (default 5 ms): the pump waits at most this long
for the interpreter lock when the executor thread holds it."""
REALTIME_PRIORITY = 50
"""SCHED_FIFO priority of the node's device side and its DDS threads (ros2_control's controller manager uses 50)."""


def _realtime(mode: str) -> str:
    """Make this thread (and every thread it starts from now on: DDS's, the pump) SCHED_FIFO; say what happened."""
    if mode == "off" or not hasattr(os, "sched_setscheduler"):
        return "off"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (PermissionError, OSError) as exc:
        if mode == "on":
            raise PermissionError(
                f"--realtime on: SCHED_FIFO priority {REALTIME_PRIORITY} was refused ({exc}); run as a user with an rtprio "
                "limit (/etc/security/limits.conf) or CAP_SYS_NICE, or use --realtime auto"
            ) from exc
        return f"refused ({exc.strerror or exc}): the node runs at normal priority"
    return f"SCHED_FIFO priority {REALTIME_PRIORITY}"


def local_discovery(env) -> str:
    """Keep DDS discovery on this machine unless the user chose otherwise (as a server binds to 127.0.0.1): sets
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (Jazzy and later; ``ROS_LOCALHOST_ONLY=1`` on Humble) in ``env``
    when neither variable is set. Returns what the node's graph reaches."""
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" in env or "ROS_LOCALHOST_ONLY" in env:
        return f"as set (ROS_AUTOMATIC_DISCOVERY_RANGE={env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')!s}, " \
               f"ROS_LOCALHOST_ONLY={env.get('ROS_LOCALHOST_ONLY', '')!s})"  # fmt: skip
    if env.get("ROS_DISTRO", "") in ("humble", "iron"):
        env["ROS_LOCALHOST_ONLY"] = "1"
    else:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return "this machine only (set ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to reach others)"


def _on_signals(stop: list) -> dict:
    """SIGINT and SIGTERM append to ``stop`` (main thread only); returns the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, lambda signum, frame: stop.append(signum))
    return previous


def _normal() -> None:
    if hasattr(os, "sched_setscheduler"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _device_in_args(ros_args) -> str:
    """The ``device`` parameter a ``--ros-args -p device:=X`` sets ('' when none does)."""
    args = list(ros_args or [])
    for i, a in enumerate(args[:-1]):
        if a in ("-p", "--param") and args[i + 1].startswith("device:="):
            return args[i + 1][len("device:=") :]
    return ""


def run(*, scene=None, controller=None, log_dir=None, model=None, device=None, realtime: str = "auto", ros_args=None) -> int:
    """Run a :class:`~dsguide.ros2.GuidanceNode` until Ctrl-C / SIGTERM / ROS shutdown; the wrench is zero after it.

    Parameters
    ----------
    scene, controller, log_dir, model, device : str, optional
        Set the node's parameters of those names (``--ros-args -p`` sets any). A ``device`` (``sim``,
        ``forcedimension``, ``haply[:URL]``) runs :class:`~dsguide.ros2.LoopGuidanceNode`: the device in
        dsguide's own loop, ROS 2 gets the robot's target.
    realtime : {"auto", "on", "off"}
        The device side and the DDS threads at SCHED_FIFO (``auto``: when granted). The executor
        thread (services, learning, saving logs) runs at normal priority.
    ros_args : list of str, optional
        ROS arguments (``--ros-args -p name:=value -r from:=to``).
    """
    if realtime not in ("auto", "on", "off"):
        raise UserError(f"realtime must be auto, on or off, got {realtime!r}")
    rclpy = require_rclpy()
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from .loop_node import LoopGuidanceNode
    from .node import GuidanceNode

    rt = _realtime(realtime)  # before rclpy.init: the DDS threads inherit it
    reach = local_discovery(os.environ)  # before rclpy.init: DDS reads it there
    from rclpy.signals import SignalHandlerOptions

    # Ctrl-C / SIGTERM reach Python, not rclpy: rclpy's handler would shut the context down before the node
    # could publish its zero wrench.
    try:
        rclpy.init(args=["dsguide-ros2", *(ros_args or [])], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's own parser: a malformed --ros-args, a missing --params-file
        raise UserError(f"the ROS arguments {' '.join(ros_args or [])!r} were refused: {exc}") from None
    node = executor = None
    stop: list[int] = []
    previous = _on_signals(stop)  # Ctrl-C / SIGTERM set a flag: no exception unwinds through rclpy's C++ frames
    interval = sys.getswitchinterval()
    sys.setswitchinterval(_SWITCH_INTERVAL_S)
    try:
        given = {"scene": scene, "controller": controller, "log_dir": log_dir, "model": model, "device": device}
        overrides = [Parameter(k, value=str(v)) for k, v in given.items() if v is not None]
        kind = LoopGuidanceNode if (device or _device_in_args(ros_args)) else GuidanceNode
        try:
            node = kind(parameter_overrides=overrides)
        except (ValueError, OSError, ImportError):
            raise
        except Exception as exc:  # rclpy's: a topic name it cannot resolve, a parameter of the wrong type
            raise UserError(f"{type(exc).__name__}: {exc}") from None
        gc.freeze()  # what exists now (the model, the scene, rclpy) is never walked by a collection during a trial
        node.get_logger().info(f"discovery: {reach}")
        if rt != "off":
            node.get_logger().info(f"real-time: {rt}")
        if rt.startswith("SCHED_FIFO"):
            _normal()  # the executor (services, learning) at normal priority; the pump keeps SCHED_FIFO
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)  # a bounded wait: the stop flag is seen within 0.1 s
    except ExternalShutdownException:
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()  # the pump's last message is a zero wrench
        if rclpy.ok():
            rclpy.shutdown()
        gc.unfreeze()
        sys.setswitchinterval(interval)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(run(ros_args=sys.argv[1:]))
