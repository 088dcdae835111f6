"""The guidance as a ROS 2 node: the device's pose in, the guidance wrench out, the robot's target out.

One thread owns the device side (the *pump*): it waits on the pose subscriptions itself (an rcl wait
set, not an executor: a Python executor builds its wait set anew on every spin and answered 73 % of
1 kHz poses in ``benchmarks/bench_ros2.py``), ticks the controller (the native core where built) on
each pose and publishes the wrench for that pose's stamp. Everything else -- services, parameters --
runs on the executor the node is added to; a service hands its request to the pump through a queue
and waits for the answer, so the controller, the trial and the log are touched by one thread only.

Safety over a network: a pose older than ``stale_timeout_s`` (no message), a non-finite one or one
whose stamp does not advance gives a zero wrench and a fault on the state topic; destroying the node,
stopping a trial and every error leave a zero wrench published.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from .. import defaults
from .._names import TELEOP_CONTROLLERS
from ..errors import UserError
from ..io import check_writable_dir, unique_path
from ..learning import learn
from ..scene import Scene, default_scene
from ..teleop.conditions import TELEOP_CONDITIONS, condition_controller
from ..teleop.log import TrialLog
from ..teleop.metrics import cut_at_outcome, event_check
from ..teleop.scenarios import scene_demonstrations
from ..teleop.teach import TeachError, demonstration_from_log, refine_from_log
from .pump import (
    _MAX_AXES,
    DEVICE_QOS,
    EVENT_QOS,
    FAULTS,
    PHASES,
    START_WAIT_S,
    STATE_FIELDS,
    DeviceSide,
    _Trial,
    _unused,
    default_axes,
    split_stamp,
)  # fmt: skip

__all__ = ["DEVICE_QOS", "EVENT_QOS", "FAULTS", "PARAMETERS", "PHASES", "START_WAIT_S", "STATE_FIELDS", "GuidanceNode",
           "default_axes", "split_stamp"]  # fmt: skip

PARAMETERS = {
    "scene": ("", "scene TOML file ('' or 'default': the paper's task)"),
    "model": ("", "a model file saved by dsguide (.npz; '' = learn from the scene's demonstrations)"),
    "controller": ("vsds", f"guidance controller: one of {', '.join(TELEOP_CONTROLLERS)} (settable while idle)"),
    "start": ("default", "the scene's named robot start the trials begin at"),
    "beta": (0.0, "master/remote scale of eq. 6 (0 = the scene's)"),
    "axes": (
        [-1],
        "device axes (0 x toward the user, 1 y right, 2 z up) of the task's axes, in order; [-1]: [1, 2] for a "
        "2-D task (the paper's y-z plane on an Omega.3), [0, 1, 2] in 3-D",
    ),
    "pose_topic": ("/fd/ee_pose", "the device's handle pose (geometry_msgs/PoseStamped)"),
    "twist_topic": ("", "the device's handle twist (geometry_msgs/TwistStamped; '' = differentiate the pose)"),
    "wrench_topic": ("~/wrench", "the guidance wrench (geometry_msgs/WrenchStamped, stamped with its pose's stamp)"),
    "command_topic": ("/fd/fd_controller/commands", "the force as std_msgs/Float64MultiArray [fx, fy, fz] ('' = off)"),
    "robot_target_topic": ("~/robot_target", "the remote robot's target pose, eq. 6 (geometry_msgs/PoseStamped)"),
    "robot_pose_topic": ("~/robot_pose", "the robot's measured pose (geometry_msgs/PoseStamped; goal and collisions use it)"),
    "state_topic": ("~/state", "guidance state (std_msgs/Float64MultiArray, fields in its layout label)"),
    "event_topic": ("~/events", "trial and teaching events (std_msgs/String, JSON)"),
    "command_size": (
        3,
        "entries of the command array: 3 for an Omega.3; 6 or 7 for the joint group of an Omega.6/7 "
        "(torques and gripper sent as zero)",
    ),
    "frame_id": ("fd_base", "frame of the wrench"),
    "robot_frame_id": ("world", "frame of the robot's target pose"),
    "robot_axes": ([-1], "axes of the robot's frame that carry the task's axes ([-1]: as `axes`' default)"),
    "robot_fixed": ([0.0, 0.0, 0.0], "robot target coordinates on the axes a 2-D task does not use [m]"),
    "robot_limits": (
        [0.0],
        "the box the robot's target is held in, [lower..., upper...] on the task's axes [m]; [0]: the scene's starts, goal, "
        "waypoints and boxes with robot_margin around them",
    ),
    "robot_margin": (0.1, "margin of the default robot_limits box [m]"),
    "stale_timeout_s": (0.02, "no pose for this long -> zero wrench and a stale_pose fault [s]"),
    "robot_pose_timeout_s": (0.1, "an older measured robot pose is not used; the mapped master is [s]"),
    "velocity_cutoff_hz": (100.0, "low-pass of the pose's finite difference when there is no twist topic [Hz]"),
    "hold_stiffness": (defaults.HOLD_STIFFNESS, "spring holding device axes the task does not use, during a trial [N/m]"),
    "hold_damping": (defaults.HOLD_DAMPING, "damping of that hold [N s/m]"),
    "state_rate_hz": (50.0, "state topic rate [Hz]"),
    "log_dir": ("dsguide-ros2", "folder of the trial logs"),
    "device": (
        "",
        "'' = the device is on ROS 2 (pose_topic in, the force out); sim, forcedimension, haply or haply:ws://HOST:PORT = "
        "the device in dsguide's own loop, ROS 2 gets the robot's target (LoopGuidanceNode, dsguide ros2 --device)",
    ),
    "operator": ("novice", "who holds the simulated master with device sim: novice, expert or none"),
    "target_rate_hz": (1000.0, "with the device in dsguide's loop: the robot target, wrench and state rate [Hz]"),
}
"""Every ROS parameter of :class:`GuidanceNode`: default and meaning (``docs/ros2.md``)."""
_FIXED_WHILE_RUNNING = frozenset(PARAMETERS) - {"controller"}
SWITCH_INTERVAL_WARN_S = 1e-3
"""A process whose thread switch interval is longer than this gets a warning from the node (``dsguide ros2`` sets 0.2 ms)."""


def _coerce(name: str, value, default):
    """``value`` as the kind of ``default`` (a float, a list of floats or of integers), or a clear ``ValueError``."""

    def one(v, kind):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UserError(f"ros2: parameter {name!r} must be {'an integer' if kind is int else 'a number'}, got {v!r}")
        if kind is int:
            if float(v) != int(v):
                raise UserError(f"ros2: parameter {name!r} must hold integers, got {v!r}")
            return int(v)
        return float(v)

    if isinstance(default, list):
        if not isinstance(value, (list, tuple)) and not hasattr(value, "tolist"):
            raise UserError(f"ros2: parameter {name!r} must be a list like {default}, got {value!r}")
        kind = int if isinstance(default[0], int) else float
        return [one(v, kind) for v in list(value)]
    return one(value, float)


def _axes(name: str, value, dim: int) -> list[int]:
    """The axes a parameter names (``[-1]``: :func:`default_axes`), checked: ``dim`` different ones of 0, 1, 2."""
    axes = default_axes(dim) if list(value) == [-1] else [int(a) for a in value]
    if len(axes) != dim or len(set(axes)) != dim or not all(0 <= a < _MAX_AXES for a in axes):
        raise UserError(f"ros2: {name} must name {dim} different axes out of 0, 1, 2; got {list(value)}")
    return axes


class GuidanceNode(Node, DeviceSide):
    """The guidance controller as an rclpy node (compose it into your executor, or run ``dsguide ros2``).

    Parameters
    ----------
    node_name : str
        Default ``dsguide``; its private topics (``~/wrench``, ...) are under ``/<node_name>/``.
    scene : Scene, optional
        Overrides the ``scene`` parameter (a Python user's own scene object).
    model : ModulatedDS, optional
        Overrides the ``model`` parameter.
    **node_options
        Passed to :class:`rclpy.node.Node` (``namespace``, ``parameter_overrides``, ``context``, ...).

    Services (``std_srvs/Trigger``, all under ``~/``): ``start_trial``, ``stop_trial``,
    ``start_recording``, ``stop_recording`` (learns the model anew from the recorded way), ``refine``
    (Algorithm 1 on the last guided trial that left the tunnel and reached the goal).
    """

    def __init__(self, node_name: str = "dsguide", *, scene: Scene | None = None, model=None, **node_options):
        super().__init__(node_name, **node_options)
        p = self._declare()
        self._p = p
        self.scene = (
            scene if scene is not None else (Scene.load(p["scene"]) if p["scene"] not in ("", "default") else default_scene())
        )
        if p["beta"]:
            if not (p["beta"] > 0 and math.isfinite(p["beta"])):
                raise UserError(f"ros2: beta must be positive and finite (0: the scene's), got {p['beta']!r}")
            self.scene = dataclasses.replace(self.scene, beta=float(p["beta"]))
        if p["start"] not in self.scene.starts:
            raise UserError(f"ros2: start {p['start']!r} is not a start of the scene (it has {sorted(self.scene.starts)})")
        self.start = np.asarray(self.scene.starts[p["start"]], dtype=float)
        self.dim = self.scene.dim
        self.axes = _axes("axes", p["axes"], self.dim)
        self.robot_axes = _axes("robot_axes", p["robot_axes"], self.dim)
        self._free_axes = [a for a in range(_MAX_AXES) if a not in self.axes]
        fixed = np.asarray(p["robot_fixed"], dtype=float)
        if fixed.shape != (_MAX_AXES,) or not np.isfinite(fixed).all():
            raise UserError(f"ros2: robot_fixed must be three finite numbers, got {list(p['robot_fixed'])}")
        self._robot_fixed = fixed
        self._robot_lo, self._robot_hi = self._robot_box(p["robot_limits"], p["robot_margin"])
        for key in ("stale_timeout_s", "robot_pose_timeout_s", "velocity_cutoff_hz", "state_rate_hz"):
            if not (p[key] > 0 and math.isfinite(p[key])):
                raise UserError(f"ros2: {key} must be positive, got {p[key]!r}")
        if p["hold_stiffness"] < 0 or p["hold_damping"] < 0:
            raise UserError("ros2: hold_stiffness and hold_damping must be non-negative")
        self.max_force = float(self.scene.device["max_force"])
        self._max_force2 = self.max_force**2
        self._event_at = event_check(self.scene)
        self._hold_gains = (p["hold_stiffness"], p["hold_damping"])
        self._zeros = [0.0] * self.dim
        self._tau = 1.0 / (2 * math.pi * p["velocity_cutoff_hz"])
        if not isinstance(p["command_size"], int) or p["command_size"] < 3:
            raise UserError(f"ros2: command_size must be an integer >= 3, got {p['command_size']!r}")
        self.log_dir = check_writable_dir(p["log_dir"])  # at start: a trial's log must have a place to go
        if model is None:
            if p["model"]:
                from ..ds.store import load_model

                model = load_model(p["model"])
            else:
                model = learn(scene_demonstrations(self.scene), attractor=self.scene.goal).model
        if model.dim != self.dim:
            raise UserError(f"ros2: the model has dimension {model.dim}, the scene {self.dim}")
        self.model = model
        self.controller_name = self._checked_controller(p["controller"])
        self._last_guided: _Trial | None = None
        self._check_device(p["device"])

        # device side: the pump takes these itself. They belong to a node of their own that no executor spins
        # (an executor spinning this node would take the poses first).
        self._pump_node = rclpy.create_node(  # not remapped by the process's --ros-args (a __node:= would name it as this one)
            f"{self.get_name()}_pump", namespace=self.get_namespace(), context=self.context, use_global_arguments=False
        )

        def sub(kind, name):
            return self._pump_node.create_subscription(kind, self.resolve_topic_name(name), _unused, DEVICE_QOS)

        self._subscribe(sub)
        self._wrench_pub = self.create_publisher(WrenchStamped, p["wrench_topic"], DEVICE_QOS)
        command = p["command_topic"] and not p["device"]  # a device in dsguide's loop takes no command from ROS
        self._command_pub = self.create_publisher(Float64MultiArray, p["command_topic"], DEVICE_QOS) if command else None
        self._target_pub = self.create_publisher(PoseStamped, p["robot_target_topic"], DEVICE_QOS)
        self._state_pub = self.create_publisher(Float64MultiArray, p["state_topic"], DEVICE_QOS)
        self._event_pub = self.create_publisher(String, p["event_topic"], EVENT_QOS)
        self._wrench = WrenchStamped()
        self._wrench.header.frame_id = p["frame_id"]
        self._command = Float64MultiArray()
        self._command_pad = [0.0] * (p["command_size"] - 3)
        self._target = PoseStamped()
        self._target.header.frame_id = p["robot_frame_id"]
        self._target.pose.orientation.w = 1.0
        self._state = Float64MultiArray()
        self._state.layout.dim = [
            MultiArrayDimension(label=",".join(STATE_FIELDS), size=len(STATE_FIELDS), stride=len(STATE_FIELDS))
        ]
        self._state.data = [0.0] * len(STATE_FIELDS)

        # pump state: touched by the pump thread only
        self._x = np.zeros(self.dim)
        self._v = np.zeros(self.dim)
        self._v3 = np.zeros(_MAX_AXES)
        self._f3 = np.zeros(_MAX_AXES)
        self._t_pose = -math.inf  # stamp of the last good pose
        self._wall_pose = -math.inf  # when it arrived (monotonic)
        self._have_pose = False
        self._x3_prev = (0.0, 0.0, 0.0)
        self._pending: tuple | None = None  # a pose waiting for its twist: (message, arrival)
        self._twists: collections.OrderedDict[float, np.ndarray] = collections.OrderedDict()
        self._wall_twist = -math.inf
        self._robot_x: list[float] | None = None
        self._wall_robot = -math.inf
        self._trial: _Trial | None = None
        self._fault = 0
        self._faults = 0
        self._poses = 0
        self._stale_sent = -math.inf
        self._next_state = 0.0
        self._cmd = None

        self._heard = [True, self._command_pub is not None, True]  # wrench, command, target: who listens (see _listen)
        self._next_listen = 0.0
        self._requests: collections.deque = collections.deque()
        self._deferred: list = []
        self._wake = GuardCondition(None, None, context=self.context)  # wakes the pump; no executor waits on it
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dsguide-ros2-finish")
        self._running = True
        for name, handler in (
            ("start_trial", self._srv_start_trial),
            ("stop_trial", self._srv_stop_trial),
            ("start_recording", self._srv_start_recording),
            ("stop_recording", self._srv_stop_recording),
            ("refine", self._srv_refine),
        ):
            self.create_service(Trigger, f"~/{name}", handler)
        self.add_on_set_parameters_callback(self._on_parameters)
        self._pump_thread = threading.Thread(target=self._pump, name="dsguide-ros2-pump", daemon=True)
        self._pump_thread.start()
        self.get_logger().info(self._describe())
        if sys.getswitchinterval() > SWITCH_INTERVAL_WARN_S:
            self.get_logger().warning(
                f"the interpreter's thread switch interval is {1e3 * sys.getswitchinterval():g} ms: the device side may wait "
                "that long for the interpreter lock behind the executor's callbacks (in lock-step tests a 5 ms interval made "
                "trials 5x slower and held poses for seconds); call sys.setswitchinterval(2e-4) as `dsguide ros2` does"
            )

    def _robot_box(self, limits, margin: float) -> tuple[list[float], list[float]]:
        """The box the robot's target is held in (``robot_limits``, or the scene's extent with ``robot_margin``)."""
        n = self.dim
        if list(limits) == [0.0]:
            if not (margin >= 0 and math.isfinite(margin)):
                raise UserError(f"ros2: robot_margin must be a non-negative number of metres, got {margin!r}")
            sc = self.scene
            pts = [np.asarray(sc.goal, dtype=float)[None], *(np.asarray(s, dtype=float)[None] for s in sc.starts.values())]
            if len(sc.waypoints):
                pts.append(np.asarray(sc.waypoints, dtype=float).reshape(-1, n))
            for b in sc.boxes:
                pts.append(np.vstack([np.asarray(b.lo, dtype=float), np.asarray(b.hi, dtype=float)]))
            allp = np.vstack(pts)
            return (allp.min(0) - margin).tolist(), (allp.max(0) + margin).tolist()
        lim = np.asarray(limits, dtype=float)
        if lim.shape != (2 * n,) or not np.isfinite(lim).all() or not (lim[n:] > lim[:n]).all():
            raise UserError(f"ros2: robot_limits must be {2 * n} finite numbers [lower..., upper...] with upper > lower, "
                             f"got {list(limits)}")  # fmt: skip
        return lim[:n].tolist(), lim[n:].tolist()

    def _check_device(self, device: str) -> None:
        if device:
            raise UserError(
                f"ros2: device {device!r} runs the device in dsguide's own loop: use dsguide.ros2.LoopGuidanceNode "
                f"(dsguide ros2 --device {device}); GuidanceNode takes the device's pose from ROS 2 (device '')"
            )

    def _subscribe(self, sub) -> None:
        """The device side's subscriptions (the pump takes them): the pose, the twist, the robot's measured pose."""
        p = self._p
        self._pose_sub = sub(PoseStamped, p["pose_topic"])
        self._twist_sub = sub(TwistStamped, p["twist_topic"]) if p["twist_topic"] else None
        self._robot_sub = sub(PoseStamped, p["robot_pose_topic"])

    def _describe(self) -> str:
        p = self._p
        command = f" and {p['command_topic']}" if p["command_topic"] else ""
        return (f"guidance ({self.controller_name}) on {p['pose_topic']} -> {self._wrench_pub.topic_name}{command}; "
                f"scene {self.scene.name!r}, axes {self.axes}")  # fmt: skip

    def _declare(self) -> dict:
        """Declare every parameter; numbers are taken as written (``3`` for a float parameter is 3.0). An unknown
        parameter (a typo such as ``stale_timout_s``) or a value of the wrong kind is a one-line ``ValueError``."""
        unknown = sorted(set(self._parameter_overrides) - set(PARAMETERS) - {"use_sim_time"})
        if unknown:
            raise UserError(f"ros2: unknown parameter(s) {unknown}; the node has {sorted(PARAMETERS)} (docs/ros2.md)")
        out = {}
        for name, (default, text) in PARAMETERS.items():
            numeric = isinstance(default, float) or (isinstance(default, list) and default)
            self.declare_parameter(name, default, ParameterDescriptor(description=text, dynamic_typing=bool(numeric)))
            value = self.get_parameter(name).value
            out[name] = _coerce(name, value, default) if numeric else value
        return out

    # ------------------------------------------------------------------ lifecycle
    def destroy_node(self):
        """Stop the pump (a zero wrench is the last thing it publishes), then the node."""
        if self._running:
            self._running = False
            self._wake.trigger()
            self._pump_thread.join(timeout=5.0)
            self._worker.shutdown(wait=True)
            self._pump_node.destroy_node()
            self._wake.destroy()
        return super().destroy_node()

    # ------------------------------------------------------------------ trials (pump thread)
    def _serve(self, action: str, done: threading.Event, answer: dict) -> None:
        try:
            result = getattr(self, f"_do_{action}")(answer["arg"])
        except Exception as exc:  # an answer, never a dead pump
            result = {"success": False, "message": f"{type(exc).__name__}: {exc}"}
        if result is None:  # not yet: asked again on the pump's next turn
            self._deferred.append((action, done, answer))
            return
        answer.update(result)
        done.set()

    def _fresh(self) -> str | None:
        if not self._have_pose:
            return f"no pose from the device yet on {self._pose_sub.topic_name}"
        if time.monotonic() - self._wall_pose > self._p["stale_timeout_s"]:
            return f"the device's pose on {self._pose_sub.topic_name} is stale (none for {self._p['stale_timeout_s']} s)"
        return None

    def _do_start(self, arg) -> dict | None:
        kind, controller, _ = arg
        if self._trial is not None:
            return {"success": False, "message": f"a {self._trial.kind} is running; stop it first"}
        if (why := self._fresh()) is not None:
            if self._have_pose and time.monotonic() < arg[-1]:  # a pause in the stream: wait for the next pose
                return None
            return {"success": False, "message": why}
        x0 = self._x.copy()
        hold = self._x3_prev
        if controller is not None:
            controller.reset(x0, 0.0)
            mapping = controller.mapping if controller.mapping is not None else self.scene.mapping(self.start, x_m0=x0)
        else:
            mapping = self.scene.mapping(self.start, x_m0=x0)
        self._cmd = None
        self._trial = _Trial(kind, controller, mapping, hold, self._t_pose)
        self._event({"type": f"{kind}_started", "controller": self.controller_name if kind == "trial" else None,
                     "start": self.start.tolist(), "master": x0.tolist()})  # fmt: skip
        return {"success": True, "message": f"{kind} started at the master's {np.round(x0, 4).tolist()} m"}

    def _do_stop(self, arg) -> dict:
        if self._trial is None:
            return {"success": False, "message": f"no {arg} is running (a trial or recording ends by itself at the goal)"}
        kind = self._trial.kind
        if kind != arg:
            return {"success": False, "message": f"a {kind} is running, not a {arg}: stop it with stop_{kind}"}
        self._end_trial("stopped")
        return {"success": True, "message": f"{kind} stopped"}

    def _end_trial(self, outcome: str, publish: bool = True) -> None:
        tr, self._trial = self._trial, None
        if tr is None:
            return
        tr.outcome = outcome
        self._f3[:] = 0.0
        if publish:
            self._publish_zero()
        if tr.n:
            self._worker.submit(self._finish, tr)

    def _finish(self, tr: _Trial) -> None:
        """Worker thread: the log of an ended trial, saved; a recording learned from. The end event is sent
        whatever happens to the log (with ``log: null`` and the error when it could not be saved)."""
        event: dict = {"type": f"{tr.kind}_ended", "outcome": tr.outcome, "log": None}
        try:
            log = self._log(tr)
            log, outcome = cut_at_outcome(log, self.scene, tr.outcome) if len(log) else (log, tr.outcome)
            log.meta["outcome"] = event["outcome"] = outcome
            event["duration_s"] = float(log.t[-1])
            if tr.kind == "trial":
                event["left_tunnel_at"] = tr.escaped_at
                tr.log = log
                self._last_guided = tr
            else:
                event.update(self._learn(log, outcome))
            self.log_dir.mkdir(parents=True, exist_ok=True)
            who = self.controller_name if tr.kind == "trial" else "free"
            path = log.save(unique_path(self.log_dir, f"{tr.kind}-{who}-{time.strftime('%Y%m%d-%H%M%S')}"))
            event["log"] = str(path)
        except Exception as exc:
            self.get_logger().error(f"the {tr.kind}'s log could not be saved: {type(exc).__name__}: {exc}")
            event["error"] = f"the log could not be saved: {exc}"
        self._event(event)

    def _log(self, tr: _Trial) -> TrialLog:
        n = self.dim
        a = tr.rows.copy()
        t, xm, vm, uc = a[:, 0], a[:, 1 : 1 + n], a[:, 1 + n : 1 + 2 * n], a[:, 1 + 2 * n : 1 + 3 * n]
        m = tr.mapping
        meta = {"source": "ros2", "kind": tr.kind, "controller": self.controller_name if tr.kind == "trial" else "free",
                "scene": self.scene.name, "start": self.start.tolist(), "beta": m.beta, "x_m0": m.x_m0.tolist(),
                "stamp0": tr.t0, "hand_force": "not measured (zero)", "robot": "the target of eq. 6"}  # fmt: skip
        return TrialLog(t=t, xm=xm, vm=vm, xr=m.to_remote(xm), vr=m.velocity_to_remote(vm), uc=uc, uh=np.zeros_like(uc),
                        active=a[:, 1 + 3 * n].astype(bool), closeness=a[:, 2 + 3 * n], k_perp=a[:, 3 + 3 * n],
                        fault=a[:, 4 + 3 * n].astype(int), meta=meta)  # fmt: skip

    def _learn(self, log: TrialLog, outcome: str) -> dict:
        try:
            demo = demonstration_from_log(log, outcome, name="ROS 2 demonstration")
        except TeachError as exc:
            return {"learned": False, "message": str(exc)}
        self.model = learn([demo], attractor=self.scene.goal).model
        return {"learned": True, "points": self.model.n_points}

    def _event(self, event: dict) -> None:
        self._event_pub.publish(String(data=json.dumps(event)))

    # ------------------------------------------------------------------ services (executor thread)
    def _ask(self, action: str, arg=None, timeout: float = 5.0) -> dict:
        done, answer = threading.Event(), {"arg": arg}
        self._requests.append((action, done, answer))
        self._wake.trigger()
        if not done.wait(timeout):
            return {"success": False, "message": f"the guidance pump did not answer within {timeout} s"}
        return answer

    @staticmethod
    def _reply(response, answer: dict):
        response.success, response.message = bool(answer["success"]), str(answer["message"])
        return response

    def _checked_controller(self, name: str) -> str:
        if name not in TELEOP_CONDITIONS:
            raise UserError(f"ros2: unknown controller {name!r}; expected one of {list(TELEOP_CONDITIONS)}")
        return name

    def build_controller(self):
        """A fresh controller of the ``controller`` parameter for a trial from ``start`` (the native core where built)."""
        return condition_controller(TELEOP_CONDITIONS[self.controller_name], self.model, self.scene, self.start)

    def _srv_start_trial(self, request, response):
        try:
            controller = self.build_controller()
        except Exception as exc:  # a service answers; it never takes the node down
            return self._reply(response, {"success": False, "message": f"the controller could not be built: {exc}"})
        return self._reply(response, self._ask("start", ("trial", controller, time.monotonic() + START_WAIT_S)))

    def _srv_start_recording(self, request, response):
        return self._reply(response, self._ask("start", ("recording", None, time.monotonic() + START_WAIT_S)))

    def _srv_stop_trial(self, request, response):
        return self._reply(response, self._ask("stop", "trial"))

    def _srv_stop_recording(self, request, response):
        return self._reply(response, self._ask("stop", "recording"))

    def _srv_refine(self, request, response):
        try:
            return self._refine(response)
        except Exception as exc:  # a service answers; it never takes the node down
            return self._reply(response, {"success": False, "message": f"{type(exc).__name__}: {exc}"})

    def _refine(self, response):
        self._worker.submit(lambda: None).result()  # the last trial's log is saved first
        tr = self._last_guided
        if tr is None:
            return self._reply(response, {"success": False, "message": "no guided trial to refine from yet"})
        if tr.escaped_at is None:
            return self._reply(response, {"success": False, "message": "the last trial never left the tunnel: nothing to teach"})
        try:
            reference = np.asarray(tr.controller.curve_remote)
            self.model, report = refine_from_log(
                self.model, tr.log, tr.log.meta["outcome"], tr.escaped_at, reference, name="ROS 2 refinement"
            )
        except TeachError as exc:
            return self._reply(response, {"success": False, "message": str(exc)})
        self._last_guided = None
        event = {"type": "model_refined", "removed": report.removed, "added": report.added, "points": self.model.n_points}
        self._event(event)
        return self._reply(response, {"success": True, "message": json.dumps(event)})

    def _on_parameters(self, params) -> SetParametersResult:
        """All or nothing: every parameter of the request is checked before any is applied."""
        chosen = None
        for prm in params:
            if prm.name in _FIXED_WHILE_RUNNING:
                return SetParametersResult(successful=False, reason=f"{prm.name} is read at start: restart the node to change it")
            if prm.name == "controller":
                if self._trial is not None:
                    return SetParametersResult(
                        successful=False, reason="a trial is running: stop it before switching the controller"
                    )
                try:
                    chosen = self._checked_controller(str(prm.value))
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        if chosen is not None:
            self.controller_name = chosen
        return SetParametersResult(successful=True)
