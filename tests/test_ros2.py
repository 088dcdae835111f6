"""The ROS 2 node on a real DDS graph, in this process: pose in, the controller's force out, services drive trials.

Each test module gets a ROS domain of its own (two pytest workers never hear each other) on loopback
only. The device is the simulated master in lock-step (:meth:`SimulatedDeviceNode.step`): simulated
time only advances when the node answered, so the trial is the same on a loaded machine. Skipped only
when rclpy cannot be imported; ``.ci/run`` installs the Jazzy wheels so they run there.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="no rclpy: source a ROS 2 installation or pip install 'dsguide[ros2]'")
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from conftest import as_from_a_shell, wait_until  # noqa: E402
from dsguide.devices import SimulatedDevice  # noqa: E402
from dsguide.jobs.live import _teleop_device  # noqa: E402
from dsguide.ros2 import DEVICE_QOS, GuidanceNode, SimulatedDeviceNode  # noqa: E402
from dsguide.ros2.node import FAULTS, STATE_FIELDS, split_stamp  # noqa: E402
from dsguide.scene import default_scene  # noqa: E402

FORCE_ATOL = 1e-9
"""The wrench published equals the controller's force for the same state to this [N] (both are doubles)."""


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """An rclpy context on a domain of this worker's own, loopback only."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    os.environ["ROS_DOMAIN_ID"] = str(100 + (int(worker[2:]) if worker[2:].isdigit() else 0) * 7 + os.getpid() % 7)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)  # as `dsguide ros2` runs: with the default 5 ms the pump waits behind the executor's threads
    yield ctx
    sys.setswitchinterval(interval)
    rclpy.shutdown(context=ctx)


class _Spun:
    """A guidance node and a test client spun by an executor thread; the client hears the node's topics."""

    def __init__(self, ctx, node, client_name: str):
        self.ctx, self.node = ctx, node
        self.client = rclpy.create_node(client_name, context=ctx)
        self.events: list[dict] = []
        self.states: list[list[float]] = []
        self.wrenches: list[WrenchStamped] = []
        self.targets: list[PoseStamped] = []
        ns = f"/{node.get_name()}"
        self.client.create_subscription(String, f"{ns}/events", lambda m: self.events.append(json.loads(m.data)), 50)
        self.client.create_subscription(Float64MultiArray, f"{ns}/state", lambda m: self.states.append(list(m.data)), DEVICE_QOS)
        self.client.create_subscription(WrenchStamped, f"{ns}/wrench", self.wrenches.append, DEVICE_QOS)
        self.client.create_subscription(PoseStamped, f"{ns}/robot_target", self.targets.append, DEVICE_QOS)
        self.executor = MultiThreadedExecutor(num_threads=2, context=ctx)
        self.executor.add_node(node)
        self.executor.add_node(self.client)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()

    def _waiting(self) -> None:
        """What happens while a service call is under way."""
        time.sleep(0.005)

    def call(self, service: str, timeout: float = 30.0) -> Trigger.Response:
        cli = self.client.create_client(Trigger, f"/{self.node.get_name()}/{service}")
        assert cli.wait_for_service(timeout), f"{service} is not offered"
        future = cli.call_async(Trigger.Request())
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            self._waiting()
        assert future.done(), f"{service} did not answer in {timeout} s"
        return future.result()

    def wait_event(self, kind: str, timeout: float = 30.0) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for e in self.events:
                if e["type"] == kind:
                    return e
            time.sleep(0.005)
        raise AssertionError(f"no {kind} event in {timeout} s; events: {self.events}")

    def _destroy_others(self) -> None:
        """Nodes of the graph other than the guidance node and the client (destroyed before them)."""

    def close(self):
        self.executor.shutdown()
        self.spinner.join(timeout=10)
        self._destroy_others()
        self.node.destroy_node()
        self.client.destroy_node()


class Graph(_Spun):
    """A GuidanceNode, the test client and a lock-step simulated device."""

    def __init__(self, ctx, tmp_path, *, device=None, name="dsguide", twist=True, **params):
        overrides = {
            "log_dir": str(tmp_path / "logs"),
            "twist_topic": "/fd/ee_twist" if twist else "",
            "stale_timeout_s": 0.5,
            **params,
        }  # fmt: skip  (lock-step: a loaded machine may pause the device; the stale test sets its own)
        node = GuidanceNode(name, context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        super().__init__(ctx, node, "test_client")
        self.robot_pub = self.client.create_publisher(PoseStamped, f"/{name}/robot_pose", DEVICE_QOS)
        scene = self.node.scene
        if device is None:
            device = _teleop_device("sim", scene, self.node.build_controller(), "novice", seed=3)
        self.device = SimulatedDeviceNode(
            device, context=ctx, twist_topic="/fd/ee_twist" if twist else "", wrench_topic=f"/{name}/wrench"
        )
        assert self.device.wait_for_peer(20.0), "the guidance node and the simulated device did not discover each other"
        assert wait_until(lambda: self.node._target_pub.get_subscription_count() > 0), "the client never heard the target"

    def _waiting(self) -> None:
        """The device keeps publishing where it is (a device streams whether a trial runs or not)."""
        self.device.hold(1)

    def run_trial(self, max_steps: int = 30000) -> dict:
        assert (r := self.call("start_trial")).success, r.message
        for _ in range(max_steps):
            assert self.device.step(), "a pose went unanswered in lock-step"
            if any(e["type"] == "trial_ended" for e in self.events):
                break
        return self.wait_event("trial_ended")

    def _destroy_others(self) -> None:
        self.device.destroy_node()


@pytest.fixture
def graph(ros, tmp_path):
    made = []

    def make(**kw):
        g = Graph(ros, tmp_path, **kw)
        made.append(g)
        return g

    yield make
    for g in made:
        g.close()


def _padded(f, n=3):
    out = np.zeros(n)
    out[: len(f)] = f
    return out


def test_services_drive_a_guided_trial_to_the_goal_and_every_wrench_is_the_controllers_force(graph):
    g = graph()
    end = g.run_trial()
    assert end["outcome"] == "goal", end
    from dsguide.teleop.log import TrialLog

    log = TrialLog.load(end["log"])
    assert log.meta["source"] == "ros2" and log.meta["controller"] == "vsds"
    # every wrench the device applied is the logged controller force of that pose, to the last bit
    sent = {round(s, 6): (x, v) for s, x, v in g.device.sent}
    got = {round(s, 6): f for s, f in g.device.received}
    for k, t in enumerate(log.t):
        stamp = round(log.meta["stamp0"] + t, 6)
        x, v = sent[stamp]
        np.testing.assert_allclose(log.xm[k], x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(log.vm[k], v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[stamp], log.uc[k], rtol=0, atol=FORCE_ATOL)
    # a fresh controller ticked over the same states gives the same forces
    ctrl = g.node.build_controller()
    ctrl.reset(np.asarray(log.meta["x_m0"]), 0.0)
    forces = np.array([ctrl.tick(t, x, v).force.copy() for t, x, v in zip(log.t, log.xm, log.vm, strict=True)])
    np.testing.assert_allclose(forces, log.uc, rtol=0, atol=FORCE_ATOL)
    assert np.abs(forces).max() > 0.5, "the trial was guided"
    # the robot's target is the mapping of the master (eq. 6)
    assert g.targets, "no robot target was published"
    last = g.targets[-1].pose.position
    beta = log.meta["beta"]
    expected = (log.xm[-1] - np.asarray(log.meta["x_m0"])) / beta + np.asarray(log.meta["start"])
    np.testing.assert_allclose([last.y, last.z], expected, atol=0.01)  # a target or two before the last logged one
    # after the trial the wrench is zero
    assert g.device.step()
    np.testing.assert_array_equal(g.device.received[-1][1], 0.0)


def _stamp(message) -> float:
    return message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec


def test_a_stale_pose_stream_gives_zero_wrench_and_a_fault(graph):
    g = graph(stale_timeout_s=0.2)
    g.device.hold(5)
    assert g.call("start_trial").success
    for _ in range(300):
        assert g.device.step()
    assert any(np.abs(f).max() > 0 for _, f in g.device.received[-100:]), "the trial is guided before the stream stops"
    n = len(g.wrenches)
    end = time.monotonic() + 20
    fault = FAULTS["stale_pose"]
    while time.monotonic() < end:  # the device is silent now
        if any(int(s[STATE_FIELDS.index("fault")]) & fault for s in g.states[-5:]) and len(g.wrenches) > n:
            break
        time.sleep(0.01)
    else:
        raise AssertionError("no stale fault on the state topic after the poses stopped")
    # topics are delivered independently: a guided answer to one of the last poses may arrive after the fault's
    # state or the first zero. What the node guarantees is in the stamps: the zero it repeats ten times a second
    # is stamped after every answer, so the latest-stamped wrench is the zero.
    k = len(g.wrenches)
    assert wait_until(lambda: len(g.wrenches) >= k + 2, 20), "the zero wrench is not repeated while the poses are stale"
    w = max(list(g.wrenches), key=_stamp).wrench.force
    assert (w.x, w.y, w.z) == (0.0, 0.0, 0.0)
    # a fresh pose resumes the guidance (the trial was not ended by the gap)
    assert g.device.step()
    assert g.call("stop_trial").success


@pytest.mark.parametrize("bad", ["nan", "repeated stamp"])
def test_a_malformed_pose_gives_zero_wrench_and_a_fault(graph, bad):
    g = graph(twist=False)
    g.device.hold(5)
    assert g.call("start_trial").success
    for _ in range(200):
        assert g.device.step()
    pub = g.client.create_publisher(PoseStamped, "/fd/ee_pose", DEVICE_QOS)
    msg = PoseStamped()
    last = g.device.sent[-1][0]
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_stamp(last)
    if bad == "nan":
        msg.header.stamp.nanosec += 1_000_000
        msg.pose.position.x = math.nan
    n = len(g.wrenches)
    end = time.monotonic() + 20
    while time.monotonic() < end and not (len(g.wrenches) > n and any(int(s[6]) & FAULTS["bad_pose"] for s in g.states[-3:])):
        pub.publish(msg)
        time.sleep(0.02)
    assert len(g.wrenches) > n, "no wrench after the bad pose"
    # the listener gets the topic on its own: an answer to an earlier pose may still come in after n
    assert any((m.wrench.force.x, m.wrench.force.y, m.wrench.force.z) == (0.0, 0.0, 0.0) for m in list(g.wrenches)[n:])
    assert any(int(s[STATE_FIELDS.index("fault")]) & FAULTS["bad_pose"] for s in g.states), "no bad_pose fault on the state"
    g.call("stop_trial")


def test_services_refuse_what_they_cannot_do_and_say_why(graph):
    g = graph()
    r = g.call("stop_trial")
    assert not r.success and "no trial" in r.message
    r = g.call("refine")
    assert not r.success and "no guided trial" in r.message
    g.device.hold(3)
    assert g.call("start_trial").success
    r = g.call("start_recording")
    assert not r.success and "running" in r.message
    params = g.client.create_client(SetParameters, "/dsguide/set_parameters")
    assert params.wait_for_service(10)

    def set_param(name, value):
        fut = params.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
        end = time.monotonic() + 10
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.005)
        return fut.result().results[0]

    res = set_param("controller", "flow")
    assert not res.successful and "trial is running" in res.reason
    assert g.call("stop_trial").success
    res = set_param("controller", "teleport")
    assert not res.successful and "unknown controller" in res.reason
    res = set_param("stale_timeout_s", 1.0)
    assert not res.successful and "restart" in res.reason
    assert set_param("controller", "flow").successful
    assert g.node.controller_name == "flow"


def test_a_start_without_a_device_is_refused(ros, tmp_path):
    node = GuidanceNode("lonely", context=ros, parameter_overrides=[Parameter("pose_topic", value="/nobody/pose")])
    client = rclpy.create_node("lonely_client", context=ros)
    ex = MultiThreadedExecutor(context=ros)
    ex.add_node(node)
    ex.add_node(client)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        cli = client.create_client(Trigger, "/lonely/start_trial")
        assert cli.wait_for_service(10)
        fut = cli.call_async(Trigger.Request())
        end = time.monotonic() + 10
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.005)
        r = fut.result()
        assert not r.success and "no pose from the device" in r.message and "/nobody/pose" in r.message
    finally:
        ex.shutdown()
        th.join(10)
        node.destroy_node()
        client.destroy_node()


def test_a_recorded_demonstration_teaches_a_new_model(graph):
    scene = default_scene()
    from dsguide.teleop.operators import Expert, trial_rng
    from dsguide.teleop.trial import centred_mapping

    start = scene.starts["default"]
    op = Expert()
    plan = op.preview_plan(scene, start, 1, None)
    mapping = centred_mapping(scene, start, plan)
    dev = SimulatedDevice(scene, x0=mapping.x_m0)
    op.reset(scene, mapping, scene.device["rate"], int(scene.time_limit * scene.device["rate"]) + 2, None,
             trial_rng(1), start=start)  # fmt: skip
    dev.attach(op)
    g = graph(device=dev, twist=True)
    before = g.node.model
    g.device.hold(3)
    assert g.call("start_recording").success
    for _ in range(30000):
        assert g.device.step()
        if any(e["type"] == "recording_ended" for e in g.events):
            break
    end = g.wait_event("recording_ended")
    assert end["outcome"] == "goal" and end["learned"], end
    assert g.node.model is not before and end["points"] == g.node.model.n_points, "the recorded way is the new model"
    answered = np.array([f for _, f in g.device.received if np.isfinite(f).all()])  # a hold before the match may go unanswered
    assert len(answered) > 100 and np.abs(answered).max() == 0.0, "a recording is free mode: no guidance force"
    assert g.device.resends <= 0.01 * len(g.device.sent), "more than 1 % of the poses had to be sent again"


def test_the_node_leaves_a_zero_wrench_when_destroyed_mid_trial(graph):
    g = graph()
    g.device.hold(3)
    assert g.call("start_trial").success
    for _ in range(400):
        assert g.device.step()
    assert np.abs(g.device.received[-1][1]).max() > 0, "guided before the node goes"
    n = len(g.wrenches)
    g.executor.remove_node(g.node)
    g.node.destroy_node()
    end = time.monotonic() + 10
    while time.monotonic() < end and len(g.wrenches) <= n:
        time.sleep(0.01)
    assert len(g.wrenches) > n, "no wrench after destroy_node"
    w = max(list(g.wrenches), key=_stamp).wrench.force  # the last one the node sent, whatever the order they came in
    assert (w.x, w.y, w.z) == (0.0, 0.0, 0.0)
    g.node = type("Gone", (), {"destroy_node": lambda self: None})()


@pytest.mark.slow
def test_dsguide_ros2_runs_as_a_process_and_stops_on_sigint_at_zero_force(ros, tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "RCUTILS_LOGGING_BUFFERED_STREAM": "0"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dsguide", "ros2", "--log", str(tmp_path / "logs"), "--realtime", "off",
         "--ros-args", "-r", "__node:=cli_guidance"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, preexec_fn=as_from_a_shell,
    )  # fmt: skip
    try:
        device = _teleop_device("sim", default_scene(), None, "none", seed=0)
        sim = SimulatedDeviceNode(device, context=ros, twist_topic="", wrench_topic="/cli_guidance/wrench", node_name="cli_sim")
        assert sim.wait_for_peer(60), "the dsguide ros2 process did not come up"
        sim.hold(20)
        assert sim.timeouts <= 10, f"the process answered {20 - sim.timeouts} of 20 poses"  # the first may precede the match
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        assert "guidance (vsds)" in out, out
        last = sim._take(int(2e8))  # what the process published last before it went
        assert last, "nothing was published after the device's last pose"
        f = last[-1].wrench.force
        assert (f.x, f.y, f.z) == (0.0, 0.0, 0.0)
        sim.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("launch", ["dsguide_forcedimension.launch.py", "dsguide_device_loop.launch.py"])
def test_the_launch_file_sets_only_parameters_the_node_has(launch):
    """The example launch files are Python that a ROS 2 install runs; here: they parse, and every `-p name:=` is a parameter."""
    import ast
    from pathlib import Path

    from dsguide.ros2.node import PARAMETERS

    path = Path(__file__).parent.parent / "examples" / "ros2" / launch
    tree = ast.parse(path.read_text())
    body = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description")
    names = set()
    for node in ast.walk(body):
        if isinstance(node, ast.List) and node.elts and isinstance(node.elts[0], ast.Constant):
            first = node.elts[0].value
            if isinstance(first, str) and first.endswith(":="):
                names.add(first[:-2])
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and ":=" in node.value and "/" not in node.value[:1]:
            names.add(node.value.split(":=")[0])
    assert names, "no parameter found in the launch file"
    assert names <= set(PARAMETERS), f"the launch file sets unknown parameters: {sorted(names - set(PARAMETERS))}"


def test_a_pose_without_a_fresh_twist_gets_zero_wrench_and_a_fault(graph):
    g = graph(stale_timeout_s=0.2)
    assert g.call("start_trial").success
    for _ in range(200):
        assert g.device.step()
    g.device._twist_pub = None  # the driver's twist stops; its poses go on, and its last twist ages past stale_timeout_s
    end = time.monotonic() + 20
    while time.monotonic() < end:
        assert g.device.step()
        if any(int(s[STATE_FIELDS.index("fault")]) & FAULTS["stale_twist"] for s in g.states[-5:]):
            break
    else:
        raise AssertionError("no stale_twist fault while the poses came without twists")
    np.testing.assert_array_equal(g.device.received[-1][1], 0.0)
    g.call("stop_trial")


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"stale_timout_s": 0.05}, "unknown parameter(s) ['stale_timout_s']"),
        ({"beta": -1.0}, "beta must be positive"),
        ({"stale_timeout_s": "abc"}, "must be a number"),
        ({"axes": [1.5, 2.0]}, "must hold integers"),
        ({"command_size": 2}, "command_size must be an integer >= 3"),
        ({"start": "nowhere"}, "is not a start of the scene"),
    ],
)
def test_bad_parameters_are_refused_at_start_with_a_message(ros, tmp_path, params, message):
    overrides = [Parameter(k, value=v) for k, v in {"log_dir": str(tmp_path), **params}.items()]
    with pytest.raises(ValueError) as exc:
        GuidanceNode("badparams", context=ros, parameter_overrides=overrides)
    assert message in str(exc.value)


def test_numbers_are_taken_as_written_and_a_refused_parameter_set_changes_nothing(graph):
    g = graph(beta=3, hold_stiffness=800, robot_fixed=[0, 0, 1])  # integers where floats are meant
    assert g.node.scene.beta == 3.0 and g.node._p["hold_stiffness"] == 800.0 and g.node._robot_fixed.tolist() == [0, 0, 1.0]
    params = g.client.create_client(SetParameters, "/dsguide/set_parameters_atomically".replace("_atomically", ""))
    from rcl_interfaces.srv import SetParametersAtomically

    atomic = g.client.create_client(SetParametersAtomically, "/dsguide/set_parameters_atomically")
    assert atomic.wait_for_service(10) and params.wait_for_service(10)
    req = SetParametersAtomically.Request(
        parameters=[
            Parameter("controller", value="impedance").to_parameter_msg(),
            Parameter("beta", value=1.0).to_parameter_msg(),
        ]
    )
    fut = atomic.call_async(req)
    end = time.monotonic() + 10
    while not fut.done() and time.monotonic() < end:
        time.sleep(0.005)
    assert not fut.result().result.successful
    assert g.node.controller_name == "vsds", "a refused set applied its controller"
    r = g.call("stop_recording")
    assert not r.success and "no recording" in r.message
    assert g.call("start_trial").success
    r = g.call("stop_recording")
    assert not r.success and "stop it with stop_trial" in r.message
    assert g.call("stop_trial").success


def test_dsguide_ros2_keeps_discovery_on_this_machine_unless_told_otherwise():
    from dsguide.ros2.run import local_discovery

    env: dict = {}
    assert "this machine only" in local_discovery(env) and env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env = {"ROS_DISTRO": "humble"}
    local_discovery(env)
    assert env["ROS_LOCALHOST_ONLY"] == "1" and "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert "as set" in local_discovery(env) and env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}


# ---------------------------------------------------------------- the device in dsguide's loop (LoopGuidanceNode)
class LoopGraph(_Spun):
    """A LoopGuidanceNode (the device in dsguide's own loop) and the test client."""

    def __init__(self, ctx, tmp_path, *, name="dsguide_loop", **params):
        from dsguide.ros2 import LoopGuidanceNode

        overrides = {"log_dir": str(tmp_path / "logs"), **params}
        node = LoopGuidanceNode(name, context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        super().__init__(ctx, node, "test_loop_client")

    def wait_event(self, kind: str, timeout: float = 60.0) -> dict:
        return super().wait_event(kind, timeout)


def test_the_simulated_master_in_dsguides_loop_gives_ros2_the_robots_target_to_the_goal(ros, tmp_path):
    from dsguide.teleop.log import TrialLog

    g = LoopGraph(ros, tmp_path, device="sim", operator="expert", target_rate_hz=500.0)
    try:
        assert (r := g.call("start_trial")).success, r.message
        end = g.wait_event("trial_ended")
        assert end["outcome"] == "goal", end
        log = TrialLog.load(end["log"])
        assert log.meta["source"] == "ros2" and log.meta["device_spec"] == "sim" and log.meta["operator"] == "expert"
        assert len(log) > 500 and np.abs(log.uc).max() > 0.5  # guided, at the loop's rate
        assert len(g.targets) > 100, "the robot's target was not streamed"
        scene = g.node.scene
        last = g.targets[-1].pose.position
        assert np.linalg.norm(np.array([last.y, last.z]) - scene.goal) < scene.goal_tolerance + 0.01  # at the goal
        stamps = [t.header.stamp.sec + 1e-9 * t.header.stamp.nanosec for t in g.targets]
        assert all(b > a for a, b in itertools.pairwise(stamps)), "target stamps must advance"
        assert wait_until(lambda: g.wrenches and g.wrenches[-1].wrench.force.y == g.wrenches[-1].wrench.force.z == 0.0)
    finally:
        g.close()


def test_a_haply_device_in_dsguides_loop_that_loses_its_service_ends_the_trial_with_zero_force(ros, tmp_path):
    pytest.importorskip("websockets")
    sys.path.insert(0, os.path.dirname(__file__))
    from mock_inverse_service import MockInverseService

    with MockInverseService() as svc:
        g = LoopGraph(ros, tmp_path, name="dsguide_haply", device=f"haply:{svc.url}")
        try:
            assert (r := g.call("start_trial")).success, r.message
            assert wait_until(lambda: len(g.targets) > 20), "no robot target while the Haply loop ran"
            svc.hang_up()
            err = g.wait_event("error")
            assert "Inverse Service" in err["message"] and "zeroed" in err["message"]
            end = g.wait_event("trial_ended")
            assert end["outcome"] == "stopped"
            assert not svc.force.any()
            r = g.call("start_trial")  # the service is gone: refused, with the reason
            assert not r.success and "nothing answers at" in r.message
        finally:
            g.close()


def test_the_two_ways_to_hold_the_device_refuse_each_others_device_parameter(ros, tmp_path):
    from dsguide.ros2 import LoopGuidanceNode

    with pytest.raises(ValueError, match="LoopGuidanceNode"):
        GuidanceNode("a", context=ros, parameter_overrides=[Parameter("device", value="sim")])
    with pytest.raises(ValueError, match="device must be sim, forcedimension, haply"):
        LoopGuidanceNode("b", context=ros, parameter_overrides=[Parameter("device", value="")])
    with pytest.raises(ValueError, match="target_rate_hz"):
        LoopGuidanceNode("c", context=ros, parameter_overrides=[Parameter("device", value="sim"),
                                                                 Parameter("target_rate_hz", value=0.0)])  # fmt: skip


def test_the_robots_target_is_held_in_its_limits_and_the_state_says_so(graph):
    scene = default_scene()
    start = scene.starts["default"]
    lo, hi = start - 0.002, start + 0.002  # a box the guided trial soon leaves
    g = graph(robot_limits=[*lo.tolist(), *hi.tolist()])
    g.device.hold(3)
    assert g.call("start_trial").success
    for _ in range(1500):
        assert g.device.step()
    g.call("stop_trial")
    assert wait_until(lambda: len(g.targets) > 100), (len(g.targets), g.events, g.node._heard)
    got = np.array([[t.pose.position.y, t.pose.position.z] for t in g.targets])
    assert (got >= lo - 1e-12).all() and (got <= hi + 1e-12).all(), "a target left robot_limits"
    edge = np.isclose(got, hi, rtol=0, atol=1e-12).any() or np.isclose(got, lo, rtol=0, atol=1e-12).any()
    assert edge, "the trial never reached the limits"
    assert any(int(s[STATE_FIELDS.index("fault")]) & FAULTS["target_limited"] for s in g.states)


def test_a_device_clock_that_restarts_ends_the_trial_and_is_followed_from_then_on(graph):
    g = graph(twist=False)
    g.device.hold(5)
    assert g.call("start_trial").success
    for _ in range(100):
        assert g.device.step()
    pub = g.client.create_publisher(PoseStamped, "/fd/ee_pose", DEVICE_QOS)
    msg = PoseStamped()
    x = g.device.sent[-1][1]
    msg.pose.position.y, msg.pose.position.z = float(x[0]), float(x[1])
    back = g.device.sent[-1][0] - 10.0  # a simulator reset: the stamps start over
    k = 0
    end = time.monotonic() + 20
    while time.monotonic() < end and not any(e["type"] == "device_clock_restarted" for e in g.events):
        k += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_stamp(back + 1e-3 * k)
        pub.publish(msg)
        time.sleep(0.01)
    restart = g.wait_event("device_clock_restarted")
    assert restart["to"] < restart["from"] - 5
    assert g.wait_event("trial_ended")["outcome"] == "stopped"
    assert wait_until(lambda: any(round(w.header.stamp.sec + 1e-9 * w.header.stamp.nanosec, 6) < back + 1
                                       for w in list(g.wrenches))), "the poses after the restart were not answered"  # fmt: skip
