"""``dsguide teleop``, ``dsguide serve`` and ``dsguide export``: a device, a person or a simulated one, in real time."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np

from .._names import APP_DEVICES, TELEOP_CONTROLLERS
from .._progress import Progress
from .._threads import single_blas_thread
from ..errors import LogLostError, UserError
from ..io import check_writable_dir, unique_path
from ..learning import learn
from ..scene import Scene
from ..teleop.operators import trial_rng
from ..teleop.scenarios import scene_demonstrations
from ..teleop.trial import TrialLog, centred_mapping, controller_path
from ._common import JobResult, _robot_factory, load_scene
from .environment import _scheduler


def _teleop_controller(name: str, model, scene: Scene):
    from ..teleop.conditions import TELEOP_CONDITIONS, condition_controller

    if name not in TELEOP_CONDITIONS:
        raise UserError(f"unknown controller {name!r}; expected one of {list(TELEOP_CONTROLLERS)}")
    return condition_controller(TELEOP_CONDITIONS[name], model, scene)


def _teleop_operator(name: str):
    """The simulated person holding the simulated master (``none``: nobody)."""
    from ..teleop.operators import Expert, Novice

    return {"novice": Novice, "expert": Expert}[name]() if name != "none" else None


def _teleop_device(spec: str, scene: Scene, controller, operator: str, seed: int, allow_no_watchdog: bool = False):
    from ..devices import ForceDimensionDevice, HaplyDevice, ReplayDevice, SimulatedDevice

    if spec == "sim":
        start = scene.starts["default"]
        op = _teleop_operator(operator)
        plan = op.preview_plan(scene, start, seed, controller) if op is not None else None
        mapping = centred_mapping(scene, start, plan, controller_path(controller))  # the trial centred on the device
        dev = SimulatedDevice(scene, x0=mapping.x_m0)
        if op is not None:
            ticks = int(scene.time_limit * scene.device["rate"]) + 2
            op.reset(scene, mapping, scene.device["rate"], ticks, controller, trial_rng(seed), start=start)
            dev.attach(op)
        return dev
    if spec == "forcedimension":
        return ForceDimensionDevice.for_scene(scene, allow_no_watchdog=allow_no_watchdog)
    if spec == "haply" or spec.startswith("haply:"):
        return HaplyDevice.for_scene(scene, **({"url": spec[len("haply:") :]} if spec != "haply" else {}))
    if spec.startswith("replay:"):
        return ReplayDevice(spec[len("replay:") :], max_force=scene.device["max_force"])
    raise UserError(f"unknown device {spec!r}; expected sim, forcedimension, haply[:URL] or replay:LOG")


def serve(
    *,
    scene_path=None,
    host: str = "127.0.0.1",
    port: int = 8765,
    out="dsguide-app",
    trials: int = 3,
    seed: int = 0,
    device: str = "sim",
    token: str | None = None,
    on_ready=None,
    progress: Progress | None = None,
) -> JobResult:
    """The browser app (``dsguide serve``): the live loop, guidance, teaching and study mode on a local page.

    Runs until Ctrl-C; the loop is stopped with zero force on the way out. Trial logs go to
    ``out/logs/``, a study's tables to ``out/study/`` (``docs/app.md``).

    Parameters
    ----------
    scene_path : str or Path, optional
        A 2-D scene TOML file (default: the paper's task).
    host : str
        Interface to bind (default 127.0.0.1: this machine only; another, e.g. ``0.0.0.0``, exposes
        the app to the network, and every request then needs the token of the URL ``on_ready`` gets).
    port : int
        TCP port (0: any free port).
    out : str or Path
        Output folder (checked writable first).
    trials : int
        Main trials per condition in study mode.
    seed : int
        The study's seed (the counterbalanced orders of the conditions).
    device : str
        Who the person holds: ``sim``, the simulated master through the mouse (default);
        ``forcedimension``, a Force Dimension device in the native real-time loop; ``haply`` (or
        ``haply:ws://HOST:PORT``), a Haply Inverse3 through the Inverse Service in a Python loop
        thread. On a device the page shows what the hand does.
    token : str, optional
        The access token required off loopback (default: a new random one; one given keeps the pages'
        URL valid across restarts). At least 16 characters of ``[A-Za-z0-9_-]``.
    on_ready : callable, optional
        Called with the page's URL once the server listens.
    progress : Progress, optional
        Stages on stderr (default: silent).
    """
    from ..app import require_app

    require_app()  # before the modules that need it: a missing extra says what to install
    from ..app.server import serve as run_server
    from ..app.session import AppSession

    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise UserError(f"port must be an integer in [0, 65535], got {port!r}")
    if token is not None and not re.fullmatch(r"[A-Za-z0-9_-]{16,128}", token):
        raise UserError("--token must be 16 to 128 letters, digits, '-' or '_' (a URL carries it as it is)")
    if not (isinstance(trials, int) and trials >= 1):
        raise UserError(f"trials must be a positive integer, got {trials!r}")
    if device not in APP_DEVICES and not device.startswith("haply:ws://"):
        raise UserError(f"unknown device {device!r}; expected sim, forcedimension, haply or haply:ws://HOST:PORT")
    if device.startswith("haply:"):
        from ..devices.haply import check_url

        check_url(device[len("haply:") :])
    scene = load_scene(scene_path)
    out = check_writable_dir(out)
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:  # a clear error before the long work
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will (a closed port in TIME_WAIT is free)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise UserError(f"cannot listen on {host}:{port}: {exc.strerror or exc}; choose another --port or --host") from exc
    progress = progress or Progress(0, quiet=True)
    progress.total = 1
    with progress.stage("learning the scene's demonstration"), single_blas_thread():
        session = AppSession(scene, out, study_trials=trials, seed=seed, device=device)
    run_server(session, host=host, port=port, token=token, on_ready=on_ready)
    return JobResult([out], [("trials logged in", str(out / "logs"))], {"out": str(out)})


def teleop(
    *,
    device: str = "sim",
    controller: str = "vsds",
    scene_path=None,
    log_dir="dsguide-teleop",
    seconds: float | None = None,
    operator: str = "novice",
    seed: int = 0,
    robot: str = "ideal",
    status=None,
    progress: Progress | None = None,
    allow_no_watchdog: bool = False,
) -> JobResult:
    """Run the live loop: a device (simulated, Force Dimension, Haply, a replayed log), a controller, the scene.

    The loop runs until the goal, a collision, ``seconds``, the end of a replay or Ctrl-C; every
    way out leaves zero force on the device. ``sim`` with the ideal robot runs in the real-time
    loop (:func:`dsguide.devices.run_live`: the native :class:`~dsguide.rt.HapticLoop` where
    available, in wall-clock time); the other devices and the MuJoCo arm run the Python loop
    (:func:`dsguide.devices.run_loop`). The trial is recorded in the trial-log format in
    ``log_dir`` (also when the device failed: the log up to the failure, and the error is raised
    after it is saved).

    Parameters
    ----------
    device : str
        ``sim`` (the simulated master, held by ``operator``), ``forcedimension``, ``haply`` (a Haply
        Inverse3 through the Inverse Service on this machine; ``haply:ws://HOST:PORT`` for another
        address) or ``replay:LOG``.
    controller : str
        One of :data:`TELEOP_CONTROLLERS`.
    scene_path : str or Path, optional
    log_dir : str or Path
    seconds : float, optional
    operator : {"novice", "expert", "none"}
        Who holds the simulated master.
    seed : int
        Seeds the simulated operator.
    robot : {"ideal", "mujoco"}
        The remote robot: the ideal follower, or the MuJoCo KUKA arm (extra ``mujoco``), whose
        physics engine reports the collisions.
    status : callable, optional
        Called with the loop's status dict a few times per second (the CLI's live line).
    progress : Progress, optional
        Stages on stderr (default: silent).
    allow_no_watchdog : bool
        Run a Force Dimension device whose firmware watchdog cannot be armed (refused by default).
    """
    if operator not in ("novice", "expert", "none"):
        raise UserError(f"unknown operator {operator!r}; expected novice, expert or none")
    if controller not in TELEOP_CONTROLLERS:
        raise UserError(f"unknown controller {controller!r}; expected one of {list(TELEOP_CONTROLLERS)}")
    scene = load_scene(scene_path)
    factory = _robot_factory(robot, scene)  # an unknown robot or an unreachable start fails here
    created = not Path(log_dir).exists()
    log_dir = check_writable_dir(log_dir)
    try:
        return _teleop_run(scene, factory, log_dir, controller, device, operator, seconds, seed, robot, status, progress,
                           allow_no_watchdog)  # fmt: skip
    except BaseException:
        if created and not any(log_dir.iterdir()):  # nothing was logged (the device never ran): leave no empty folder
            log_dir.rmdir()
        raise


def _teleop_run(scene, factory, log_dir, controller, device, operator, seconds, seed, robot, status, progress,
                allow_no_watchdog) -> JobResult:  # fmt: skip
    from ..devices import DeviceError, run_live, run_loop, run_native
    from ..rt import native_ready

    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    with progress.stage("model and controller"), single_blas_thread():
        demos = scene_demonstrations(scene)
        model = learn(demos, attractor=scene.goal).model
        ctrl = _teleop_controller(controller, model, scene)
        live = device == "sim" and robot == "ideal"  # the simulated master in the real-time loop
        dev = None if live else _teleop_device(device, scene, ctrl, operator, seed, allow_no_watchdog)
        follower = factory(scene) if factory is not None else None
    if live:
        op = _teleop_operator(operator)
        with progress.stage(f"{controller} on the simulated master in the real-time loop (Ctrl-C stops with zero force)"):
            result = run_live(ctrl, scene, operator=op, seed=seed, seconds=seconds, on_status=status)
        rate_hz, max_force = scene.device["rate"], scene.device["max_force"]
    elif device == "forcedimension" and follower is None and native_ready(ctrl):
        what = f"{controller} on the {dev.name} in the real-time loop at {dev.rate_hz:g} Hz"
        with progress.stage(f"{what} (Ctrl-C stops with zero force)"):
            result = run_native(ctrl, dev, scene=scene, seconds=seconds, on_status=status)
        rate_hz, max_force = dev.rate_hz, dev.max_force
    else:
        with progress.stage(f"{controller} on the {dev.name} at {dev.rate_hz:g} Hz (Ctrl-C stops with zero force)"):
            # paced to the device's rate: teleop is a live loop, also on the simulated master with a simulated arm
            result = run_loop(ctrl, dev, seconds=seconds, scene=scene, on_status=status, follower=follower,
                              realtime=not device.startswith("replay:"))  # fmt: skip
        rate_hz, max_force = dev.rate_hz, dev.max_force
    log = result.log
    log.meta.update(scene=scene.name, device_spec=device, robot_spec=robot)
    path = unique_path(log_dir, f"teleop-{controller}-{time.strftime('%Y%m%d-%H%M%S')}")  # never an earlier session's log
    if result.error and not len(log):  # the device never ran: no force was applied, no log is worth keeping
        raise DeviceError(result.error)
    path = log.save(path)
    if result.error:
        raise DeviceError(f"{result.error}; the force was zeroed and the log up to then is in {path}")
    if result.lost:
        raise LogLostError(f"{result.lost}; the rows kept are in {path}")
    t = result.timing
    force = np.linalg.norm(log.uc, axis=1)
    rows = [
        ("outcome", result.outcome),
        ("duration", f"{log.t[-1] - log.t[0]:.2f} s ({t['ticks']} ticks)" if len(log) else "0 s"),
        (
            ("loop rate", f"{t['rate_hz']:.0f} Hz (device {rate_hz:g} Hz)")
            if t.get("paced", True)
            else (
                "simulation speed",
                f"{t['rate_hz'] / rate_hz:.1f}x real time (not paced: {t['rate_hz']:.0f} ticks of the "
                f"{rate_hz:g} Hz device per second of wall time)",
            )
        ),
        (
            "lateness p50 / p99 / max",
            f"{1e6 * t.get('lateness_p50_s', 0):.0f} / {1e6 * t.get('lateness_p99_s', 0):.0f} / "
            f"{1e6 * t.get('lateness_max_s', 0):.0f} us, {t.get('overruns', 0)} overruns",
        ),
        ("largest guidance force", f"{force.max() if force.size else 0.0:.2f} N (limit {max_force:g} N)"),
    ]
    if "priority" in t:  # the native loop: which scheduler its thread ran on
        rows.append(("loop thread", _scheduler(t)))
    arm = log.meta.get("robot")
    if arm:
        rows.append(
            (
                "robot (MuJoCo iiwa 14)",
                f"tracking error rms {arm['tracking_error_rms_mm']:.2f} mm, max {arm['tracking_error_max_mm']:.2f} mm; "
                f"{arm['tick_cost_median_us']:.0f} us per tick"
                + (f"; {log.meta['collision']}" if "collision" in log.meta else ""),
            )
        )
    return JobResult([path], rows, {"outcome": result.outcome, "timing": t, "log": str(path)})


def export(log_path, out=None, *, fmt: str = "mcap", axes=None) -> JobResult:
    """A trial log as an MCAP file or a rosbag2 folder in standard ROS 2 messages (``dsguide.export``).

    Parameters
    ----------
    log_path : str or Path
        A trial log CSV.
    out : str or Path, optional
        Output path (default: beside the log, ``.mcap`` or ``_rosbag2``); never replaced.
    fmt : {"mcap", "rosbag2"}
    axes : str or sequence of str, optional
        The task axes of the log's columns (``"y,z"``; default y, z in 2-D).
    """
    from ..export import TOPICS, export_log

    log = TrialLog.load(log_path)
    log_path = Path(log_path)
    out = Path(out) if out else log_path.with_suffix(".mcap" if fmt == "mcap" else "")
    if fmt == "rosbag2" and out == log_path.with_suffix(""):
        out = log_path.with_name(log_path.stem + "_rosbag2")
    path = export_log(log, out, fmt, axes=axes.split(",") if isinstance(axes, str) else axes)
    rows = [("messages", f"{len(log)} rows x {len(TOPICS) - 1} topics + meta"), ("topics", ", ".join(TOPICS))]
    return JobResult([path], rows, {"rows": len(log), "format": fmt})
