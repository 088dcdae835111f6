"""The ``dsguide`` command line: it parses arguments, calls a job of :mod:`dsguide.jobs` and prints what it returns.

``dsguide demo``
    The main job on the paper's task (or ``--scene``): learn the reshaped DS, build the VSDS
    guidance, run the paper's scenarios; write the figures, trial logs, ``metrics.json``
    and ``report.html``.
``dsguide guidance``
    The VSDS guidance figures of the default task (or ``--scene``): streamlines, stiffness, tunnel.
``dsguide learn``
    Learn from your own demonstration files (CSV/NPZ, ``docs/formats.md``) and write the
    figures and a JSON summary.
``dsguide study`` / ``dsguide metrics`` / ``dsguide analyze``
    The user study with simulated participants; metrics from trial logs; the paper's
    statistics on tidy CSVs (``docs/study.md``).
``dsguide lasa``
    The LASA handwriting benchmark (``docs/lasa.md``).

A user error (a bad file, a bad argument) prints one line ``dsguide <command>: error: ...``
and exits with status 2; Ctrl-C stops within a second or two, keeps finished work and
says how to resume (status 130).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

from ._memory import keep_freed_memory
from ._names import LASA_METHODS, MIN_TEST_SUBJECTS, ROBOTS, TELEOP_CONTROLLERS
from ._progress import Progress
from ._threads import usable_cpus
from ._version import __version__
from .errors import LogLostError, UserError
from .native import backend

if TYPE_CHECKING:
    from . import jobs

__all__ = ["build_parser", "main"]

DEFAULT_OUT = "dsguide-out"
EXIT_USER_ERROR = 2
EXIT_INTERNAL_ERROR = 1
EXIT_INTERRUPTED = 130


def _option(text: str, cast, ok, wanted: str):
    """``cast(text)`` if ``ok`` of it, else an ``ArgumentTypeError`` saying what the option wants."""
    try:
        value = cast(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"must be {wanted}, got {text}")
    return value


JOBS_HELP = "local worker processes (default: every CPU this process may use; the results do not depend on it)"


def _positive_int(text: str) -> int:
    return _option(text, int, lambda v: v >= 1, "a positive integer (1 or more)")


def _counts(text: str) -> tuple[int, ...]:
    """Comma-separated participant counts, each at least :data:`~dsguide._names.MIN_TEST_SUBJECTS`
    (the tests need that many; ``6,12,24``)."""
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if not values or min(values) < MIN_TEST_SUBJECTS:
        raise argparse.ArgumentTypeError(f"{text!r}: expected participant counts of at least {MIN_TEST_SUBJECTS} (the "
                                         "tests need them), comma-separated (e.g. 6,12,24)")  # fmt: skip
    return values


def _seconds(text: str) -> float:
    """A positive, finite number of seconds."""
    return _option(text, float, lambda v: 0 < v < float("inf"), "a positive, finite number of seconds")


def _seed(text: str) -> int:
    """A seed: an integer in [0, 2**32)."""
    return _option(text, int, lambda v: 0 <= v < 2**32, "an integer in [0, 2**32)")


def _at_least_two(text: str) -> int:
    value = _positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2, got {value}")
    return value


def _print_rows(rows) -> None:
    if not rows:
        return
    width = max(len(str(r[0])) for r in rows)
    for label, *values in rows:
        text = "  ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in values)
        print(f"  {label:<{width}}  {text}")


def _done(command: str, result: jobs.JobResult) -> int:
    try:
        for note in result.notes:
            print(f"dsguide {command}: note: {note}", file=sys.stderr)
        print(f"dsguide {command}: wrote " + ", ".join(str(p) for p in result.outputs))
        _print_rows(result.rows)
        sys.stdout.flush()
    except BrokenPipeError:  # the summary's reader (| head) closed it: every result is written, so no message
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so the exit's flush does not fail again
    return 0


def cmd_info(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    for label, value in jobs.info().items():
        print(f"{label:<16} {value}")
    return 0


def cmd_demo(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.demo(
        args.out,
        scene_path=args.scene,
        n_points=args.n_points,
        robot=args.robot,
        progress=Progress(0, quiet=args.quiet),
        overwrite=args.force,
    )
    return _done("demo", result)


def cmd_guidance(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    job = jobs.guidance(args.out, scene_path=args.scene, progress=Progress(0, quiet=args.quiet), overwrite=args.force)
    return _done("guidance", job)


def cmd_learn(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.learn_files(
        args.demos,
        args.out,
        attractor=args.attractor,
        n_points=args.n_points,
        optimize=args.optimize,
        progress=Progress(0, quiet=args.quiet),
        overwrite=args.force,
    )
    return _done("learn", result)


def cmd_study(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.study(
        args.out,
        subjects=args.subjects,
        trials=args.trials,
        seed=args.seed,
        scene_path=args.scene,
        population_path=args.population,
        jobs=args.jobs or usable_cpus(),
        resume=args.resume,
        failed_time=args.failed_time,
        scheduler=args.scheduler,
        progress=Progress(0, quiet=args.quiet),
        replicates=args.replicates,
    )
    return _done("study", result)


def cmd_power(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.power(
        args.out,
        subjects=args.subjects,
        replicates=args.replicates,
        trials=args.trials,
        seed=args.seed,
        population_path=args.population,
        jobs=args.jobs or usable_cpus(),
        resume=args.resume,
        progress=Progress(0, quiet=args.quiet),
    )
    return _done("power", result)


def cmd_calibrate(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.calibrate(
        args.logdir,
        args.out,
        scene_path=args.scene,
        budget=args.budget,
        subjects=args.subjects,
        seed=args.seed,
        progress=Progress(0, quiet=args.quiet),
        overwrite=args.force,
        jobs=args.jobs or usable_cpus(),
        start_path=args.start,
    )
    return _done("calibrate", result)


def cmd_sweep(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.sweep(
        args.config,
        args.out,
        jobs=args.jobs or usable_cpus(),
        scheduler=args.scheduler,
        resume=args.resume,
        progress=Progress(0, quiet=args.quiet),
        overrides=args.overrides,
    )
    return _done("sweep", result)


def cmd_tune(args) -> int:
    from . import jobs

    result = jobs.tune(
        args.config,
        args.out,
        n_trials=args.trials,
        jobs=args.jobs or usable_cpus(),
        scheduler=args.scheduler,
        progress=Progress(0, quiet=args.quiet),
        overrides=args.overrides,
    )
    return _done("tune", result)


def cmd_ros2(args) -> int:
    from .ros2.run import run

    return run(scene=args.scene, controller=args.controller, log_dir=args.log, model=args.model, device=args.device,
               realtime=args.realtime, ros_args=args.ros_args)  # fmt: skip


def cmd_teleop(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    tty = sys.stderr.isatty()
    last = [0.0]

    def status(s: dict) -> None:
        if args.quiet:
            return
        mode = "guidance on " if s["active"] else "guidance off"
        line = (f"t {s['t']:7.2f} s  {s['rate_hz']:6.0f} Hz  lateness p99 {1e6 * s['lateness_p99_s']:6.0f} us  "
                f"|F| {s['force_n']:5.2f} N  {mode}")  # fmt: skip
        if tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif s["t"] - last[0] >= 1.0:
            last[0] = s["t"]
            print(line, file=sys.stderr, flush=True)

    result = jobs.teleop(
        device=args.device,
        controller=args.controller,
        scene_path=args.scene,
        log_dir=args.log,
        seconds=args.seconds,
        operator=args.operator or "novice",
        seed=args.seed,
        robot=args.robot,
        status=status,
        progress=Progress(0, quiet=args.quiet),
        allow_no_watchdog=args.allow_no_watchdog,
    )
    if tty and not args.quiet:
        print(file=sys.stderr)
    return _done("teleop", result)


def cmd_serve(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    def ready(url: str) -> None:
        print(f"dsguide serve: open {url} (Ctrl-C stops)", file=sys.stderr, flush=True)

    if args.host not in ("127.0.0.1", "localhost", "::1"):
        everywhere = args.host in ("0.0.0.0", "::", "")
        print(
            f"dsguide serve: warning: listening on {'every interface' if everywhere else args.host}: anyone who can reach "
            "this machine and has the URL below (its token) can open the app and start trials (with forces, on a device); "
            "share it only with the people at the study, or bind 127.0.0.1",
            file=sys.stderr,
            flush=True,
        )

    result = jobs.serve(
        scene_path=args.scene,
        host=args.host,
        port=args.port,
        out=args.out,
        trials=args.trials,
        seed=args.seed,
        device=args.device,
        token=args.token,
        on_ready=ready,
        progress=Progress(0, quiet=args.quiet),
    )
    return _done("serve", result)


def cmd_export(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    return _done("export", jobs.export(args.log, args.out, fmt=args.format, axes=args.axes))


def cmd_metrics(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.metrics(
        args.logdir,
        args.out,
        scene_path=args.scene,
        condition=args.condition,
        overwrite=args.force,
        progress=Progress(0, quiet=args.quiet),
    )
    return _done("metrics", result)


def cmd_analyze(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.analyze(
        args.trials,
        args.out,
        questionnaires=args.questionnaires,
        preferences=args.preferences,
        failed_time=args.failed_time,
        paper=args.paper,
        bootstrap=args.bootstrap,
        subjects=args.subjects,
        seed=args.seed,
        progress=Progress(0, quiet=args.quiet),
        overwrite=args.force,
    )
    return _done("analyze", result)


def cmd_lasa(args) -> int:
    from . import jobs  # imported when a command runs: --help and --version stay fast

    result = jobs.lasa(
        args.out,
        shapes=args.shapes.split(",") if args.shapes else None,
        methods=args.methods.split(",") if args.methods else None,
        resume=args.resume,
        progress=Progress(0, quiet=args.quiet),
    )
    print(result.summary["table"])
    return _done("lasa", result)


RESUME_HINTS = {
    "study": "finished trials are in {out}/trials.csv{replicates}; run the same command with --resume to continue",
    "sweep": "finished tasks are in {out}/rows.csv; run the same command with --resume to continue",
    "tune": "finished candidates are in {out}/tune.journal; run the same command to continue (a cut-off one runs again)",
    "lasa": "finished shapes are in {out}/shapes/; run the same command with --resume to continue",
    "demo": "nothing is half-written; run the command again to redo the demo",
    "guidance": "nothing is half-written; run the command again",
    "learn": "nothing is half-written; run the command again",
    "metrics": "no table was written; run the command again",
    "analyze": "nothing is half-written; run the command again",
    "export": "no partial export was left behind; run the command again",
    "calibrate": "nothing is half-written; run the command again",
    "power": "the studies finished so far are kept in {out}/n<count>/seed_<seed>/; run the same command with --resume "
    "to continue",
    "teleop": "the loop stopped with zero force",
    "serve": "the server stopped; every recorded trial and answer is on disk",
    "ros2": "the node published a zero wrench and stopped; every finished trial is logged",
}
"""What Ctrl-C leaves behind, per command."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dsguide", description="Haptic shared control with learned dynamical systems.")
    parser.add_argument("--version", action="version", version=f"dsguide {__version__} ({backend()} backend)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="versions, the active backend (native core or Python) and the machine")
    p.set_defaults(func=cmd_info)

    def quiet(p):
        p.add_argument("--quiet", action="store_true", help="no progress output")

    def robot(p):
        p.add_argument(
            "--robot",
            choices=list(ROBOTS),
            default="ideal",
            help="the remote robot: ideal (default) or mujoco (a simulated KUKA iiwa 14; needs dsguide[mujoco])",
        )

    p = sub.add_parser("demo", help="run the main job on the paper's default task and write a report")
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task; format in docs/scenes.md)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    p.add_argument("--n-points", type=_at_least_two, default=200, help="samples per demonstration after preprocessing")
    robot(p)
    quiet(p)
    p.add_argument("--force", action="store_true", help="replace the results of an earlier run in the output folder")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("guidance", help="the VSDS guidance figures (paper Figs. 2 right, 3, 4)")
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    quiet(p)
    p.add_argument("--force", action="store_true", help="replace the results of an earlier run in the output folder")
    p.set_defaults(func=cmd_guidance)

    p = sub.add_parser("study", help="the paper's user study with simulated participants (trials.csv, stats.json, report)")
    p.add_argument("--subjects", type=_positive_int, default=12, help="participants (default 12)")
    p.add_argument(
        "--trials", type=_positive_int, default=3, help="trials per condition after the familiarisation trial (default 3)"
    )
    p.add_argument("--seed", type=_seed, default=0, help="seed of the population, the orders and the trials")
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task)")
    p.add_argument(
        "--population",
        "--operators",
        dest="population",
        help="the participant population: 'textbook' (default), 'calibrated' (fitted to the real study's free-mode "
        "trials) or a TOML file ([population] name = {mean, cv}; e.g. from dsguide calibrate)",
    )
    p.add_argument("--jobs", type=_positive_int, default=None, help=JOBS_HELP)
    p.add_argument(
        "--scheduler", help="address of a Dask scheduler (tcp://host:port) to run the trials on; needs dsguide[cluster]"
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted study in --out (same parameters)")
    p.add_argument("--failed-time", choices=["longest", "successful"], default="longest", help="time of failed trials (SPEC 14)")
    p.add_argument("--replicates", type=_positive_int, default=1,
                   help="run the study this many times (seeds SEED, SEED+1, ...) and report how often each of the "
                        "paper's statements holds, with a 95%% interval (default 1)")  # fmt: skip
    p.add_argument("--out", default="dsguide-study", help="output folder (default: dsguide-study/)")
    quiet(p)
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("power", help="how many participants a real study needs: simulated studies of several sizes")
    p.add_argument("--subjects", type=_counts, default=(6, 12, 24), help="participant counts, comma-separated (default 6,12,24)")
    p.add_argument("--replicates", type=_at_least_two, default=20, help="simulated studies per count (at least 2; default 20)")
    p.add_argument("--trials", type=_positive_int, default=3, help="trials per condition (default 3)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the first study (the others: SEED+1, ...)")
    p.add_argument("--population", default="calibrated", help="'calibrated' (default), 'textbook' or a population TOML file")
    p.add_argument("--jobs", type=_positive_int, default=None, help=JOBS_HELP)
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--out", default="dsguide-power", help="output folder (default: dsguide-power/)")
    quiet(p)
    p.set_defaults(func=cmd_power)

    p = sub.add_parser("teleop", help="the live loop: a device, a controller and the scene; records the trial log")
    p.add_argument("--device", default="sim",
                   help="sim (the simulated master), forcedimension, haply (an Inverse3 through the Inverse Service; "
                        "haply:ws://HOST:PORT elsewhere), or replay:LOG (default sim)")  # fmt: skip
    p.add_argument("--controller", choices=list(TELEOP_CONTROLLERS), default="vsds", help="guidance (default vsds)")
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task)")
    p.add_argument("--operator", choices=["novice", "expert", "none"], default=None,
                   help="who holds the simulated master, --device sim only (default novice)")  # fmt: skip
    p.add_argument("--seconds", type=_seconds, help="stop after this long (default: the goal, a collision, the end of a replay)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the simulated operator")
    p.add_argument("--log", default="dsguide-teleop", help="folder for the trial log (default: dsguide-teleop/)")
    p.add_argument("--allow-no-watchdog", action="store_true",
                   help="run a Force Dimension device whose firmware watchdog cannot be armed (refused by default: a hung "
                        "loop would leave its last force on the hand)")  # fmt: skip
    robot(p)
    quiet(p)
    p.set_defaults(func=cmd_teleop)

    p = sub.add_parser("ros2", help="the guidance as a ROS 2 node: device pose in, wrench out (needs rclpy: dsguide[ros2])",
                       description="The guidance controller as an rclpy node: the haptic device's pose in, the guidance "
                                   "force out (forcedimension_ros2's topics by default), the remote robot's target out, "
                                   "services to run trials, record demonstrations and refine the model.",
                       epilog="ROS arguments follow --ros-args: dsguide ros2 --ros-args -p controller:=flow -r __ns:=/lab "
                              "(every parameter, topic and service: docs/ros2.md)")  # fmt: skip
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task); the node's `scene` parameter")
    p.add_argument("--controller", choices=list(TELEOP_CONTROLLERS), help="guidance (default vsds); the `controller` parameter")
    p.add_argument("--log", help="folder for the trial logs (default: dsguide-ros2/); the `log_dir` parameter")
    p.add_argument("--model", help="a model file saved by dsguide (.npz; default: learned from the scene); the `model` parameter")
    p.add_argument("--device", help="keep the device in dsguide's own loop and give ROS 2 the robot's target: sim, "
                                    "forcedimension, haply or haply:ws://HOST:PORT (default: the device is on ROS 2, "
                                    "its pose on pose_topic); the `device` parameter")  # fmt: skip
    p.add_argument("--realtime", choices=["auto", "on", "off"], default="auto",
                   help="the device side and DDS threads at SCHED_FIFO (default auto: when the machine grants it)")  # fmt: skip
    p.set_defaults(func=cmd_ros2)

    p = sub.add_parser(
        "serve", help="the browser app: feel, overrule and re-teach the guidance; run a study (extra: dsguide[app])"
    )
    p.add_argument("--scene", help="a 2-D scene TOML file (default: the paper's task)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 picks a free one)")
    p.add_argument(
        "--token",
        default=None,
        help="the access token off 127.0.0.1 (default: a new random one each start; give one, at least 16 letters, "
        "digits, - or _, to keep the pages' URL across restarts)",
    )
    p.add_argument("--out", default="dsguide-app", help="folder for trial logs and study tables (default: dsguide-app/)")
    p.add_argument("--trials", type=_positive_int, default=3, help="main trials per condition in study mode (default 3)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the study's counterbalanced orders")
    p.add_argument(
        "--device",
        default="sim",
        help="sim: the simulated master, moved with the mouse (default); forcedimension: a Force Dimension device in the "
        "hand; haply: a Haply Inverse3 through the Inverse Service (haply:ws://HOST:PORT for another address)",
    )
    quiet(p)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("export", help="a trial log as MCAP or rosbag2 in standard ROS 2 messages (extra: dsguide[ros])")
    p.add_argument("log", help="a trial log CSV")
    p.add_argument("--format", choices=["mcap", "rosbag2"], default="mcap", help="mcap (a file) or rosbag2 (a folder)")
    p.add_argument("--axes", help="task axes of the log's columns, e.g. y,z (default: y,z in 2-D, x,y,z in 3-D)")
    p.add_argument("--out", help="output path (default: beside the log); never replaced")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("sweep", help="the simulated study over a grid of parameters (a process pool or a Dask cluster)")
    p.add_argument("config", help="the sweep's TOML file ([sweep] settings, [grid] parameter = [values]; docs/study.md)")
    p.add_argument("overrides", nargs="*", metavar="table.key=value",
                   help="settings over the file's: sweep.subjects=4 grid.beta=[0.5,1] grid.population.speed=[0.8,1.2] "
                        "(TOML values; a grid value that is not a list is a one-value grid)")  # fmt: skip
    p.add_argument("--jobs", type=_positive_int, default=None, help=JOBS_HELP)
    p.add_argument("--scheduler", help="address of a Dask scheduler (tcp://host:port); needs dsguide[cluster]")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out (same parameters)")
    p.add_argument("--out", default="dsguide-sweep", help="output folder (default: dsguide-sweep/)")
    quiet(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("tune", help="search the sweep's parameters with Optuna for the best success (or time, jerk, ...)")
    p.add_argument("config", help="the tune's TOML file ([sweep] settings, [search] parameter = [low, high]; docs/study.md)")
    p.add_argument("overrides", nargs="*", metavar="table.key=value",
                   help="settings over the file's: search.k_perp=[600,2000] tune.objective='jerk' sweep.subjects=6")  # fmt: skip
    p.add_argument("--trials", type=_positive_int, default=40, help="finished candidates to reach (default 40)")
    p.add_argument("--jobs", type=_positive_int, default=None, help=JOBS_HELP)
    p.add_argument("--scheduler", help="address of a Dask scheduler (tcp://host:port); needs dsguide[cluster]")
    p.add_argument("--out", default="dsguide-tune", help="output folder, also the study's storage (default: dsguide-tune/)")
    quiet(p)
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("calibrate", help="fit the simulated novices to recorded free-mode trials (population.toml)")
    p.add_argument("logdir", help="folder of free-mode trial logs with outcomes (docs/study.md)")
    p.add_argument("--scene", help="the task the logs were recorded on (default: the paper's)")
    p.add_argument("--budget", type=_at_least_two, default=120, help="evaluations of the objective (at least 2; default 120)")
    p.add_argument("--subjects", type=_positive_int, default=40, help="simulated participants per evaluation (default 40)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the simulated participants")
    p.add_argument("--start", help="a population to start from (name or TOML file): its values are the first candidate")
    p.add_argument("--jobs", type=_positive_int, default=None, help=JOBS_HELP)
    p.add_argument("--out", default="dsguide-calibration", help="output folder (default: dsguide-calibration/)")
    quiet(p)
    p.add_argument("--force", action="store_true", help="replace the results of an earlier run in the output folder")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("metrics", help="per-trial metrics (SPEC 14) from a folder of trial logs")
    p.add_argument("logdir", help="folder of trial log CSVs (docs/scenes.md)")
    p.add_argument("--out", default="metrics.csv", help="output CSV (default metrics.csv; never replaced without --force)")
    p.add_argument("--scene", help="score the logs against this scene's boxes, goal and time limit (default: the logs' outcomes)")
    p.add_argument("--condition", help="condition of logs whose '# meta:' line names none (VS, FL, OL, FR)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    quiet(p)
    p.set_defaults(func=cmd_metrics)

    p = sub.add_parser("analyze", help="the paper's statistics on tidy trials / questionnaires / preferences CSVs")
    p.add_argument("trials", help="trials CSV: subject, condition, trial, success, metric columns")
    p.add_argument("--questionnaires", help="CSV: subject, condition, tlx (or sub-scales), q1, q2, q3")
    p.add_argument("--preferences", help="CSV: subject, preferred")
    p.add_argument("--failed-time", choices=["longest", "successful"], default="longest", help="time of failed trials (SPEC 14)")
    p.add_argument("--paper", action="store_true", help="the table is of the paper's task: compare with its statements")
    p.add_argument("--bootstrap", type=int, default=0, metavar="B", help="participant bootstrap: B draws (default 0: none)")
    p.add_argument("--subjects", type=int, help="participants per bootstrap draw (default: the table's)")
    p.add_argument("--seed", type=int, help="seed of the bootstrap draws (default 0)")
    p.add_argument("--out", default="dsguide-analysis", help="output folder (default: dsguide-analysis/)")
    quiet(p)
    p.add_argument("--force", action="store_true", help="replace the results of an earlier run in the output folder")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser(
        "lasa",
        help=f"benchmark the motion generator on the LASA handwriting data ({len(LASA_METHODS)} methods; extra: dsguide[lasa])",
    )
    p.add_argument("--shapes", help="comma-separated shapes (default: the 26 single-pattern shapes)")
    p.add_argument(
        "--methods", help=f"comma-separated methods among {', '.join(LASA_METHODS)} (default: all {len(LASA_METHODS)})"
    )
    p.add_argument("--resume", action="store_true", help="keep the shapes already finished in --out")
    p.add_argument("--out", default="dsguide-lasa", help="output folder (default: dsguide-lasa/)")
    quiet(p)
    p.set_defaults(func=cmd_lasa)

    p = sub.add_parser("learn", help="learn a reshaped DS from demonstration files (CSV/NPZ)")
    p.add_argument("demos", nargs="+", help="demonstration files or folders of them")
    p.add_argument("--attractor", nargs="+", type=float, help="global attractor (default: mean of the demonstrations' ends)")
    p.add_argument("--n-points", type=_at_least_two, default=200, help="samples per demonstration after preprocessing")
    p.add_argument("--optimize", action="store_true", help="fit the GP hyperparameters by marginal likelihood")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    quiet(p)
    p.add_argument("--force", action="store_true", help="replace the results of an earlier run in the output folder")
    p.set_defaults(func=cmd_learn)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``dsguide`` console script; returns the exit code."""
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:  # ROS's own arguments, passed to rclpy as they are
        k = argv.index("--ros-args")
        argv, ros_args = argv[:k], argv[k:]
    args = parser.parse_args(argv)
    if ros_args and args.command != "ros2":
        parser.error(f"--ros-args is for `dsguide ros2`, not `dsguide {args.command}`")
    if args.command == "teleop" and args.operator is not None and args.device != "sim":
        parser.error(f"--operator chooses who holds the simulated master (--device sim); with --device {args.device} "
                     "a person or the replayed log moves the handle")  # fmt: skip
    args.ros_args = ros_args
    previous = _terminate_as_interrupt()
    keep_freed_memory()  # this process is dsguide's: freed trial arrays stay on the heap (dsguide._memory)
    out = getattr(args, "out", None)
    new_out = Path(out) if isinstance(out, str | Path) and not os.path.lexists(out) else None
    try:
        return args.func(args)
    except KeyboardInterrupt:
        dropped = _drop_if_empty(new_out)
        replicates = f" and the replicates' in {out}/replicates/seed_<seed>/" if getattr(args, "replicates", 1) > 1 else ""
        hint = RESUME_HINTS.get(args.command, "nothing is half-written").format(out=out or "", replicates=replicates)
        if dropped:  # it stopped before anything was written in the folder it made
            hint = "nothing was written; run the command again"
        print(f"\ndsguide {args.command}: interrupted; {hint}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (UserError, OSError, ImportError, LogLostError) as exc:  # what was given, the machine, an extra: one line
        _drop_if_empty(new_out)
        print(f"dsguide {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except ValueError as exc:  # not a UserError: dsguide's own failure, shown whole
        traceback.print_exc()
        print(f"dsguide {args.command}: internal error: {exc}\nThis is a bug in dsguide, not in what you gave it: please "
              "report it with the traceback above.", file=sys.stderr)  # fmt: skip
        return EXIT_INTERNAL_ERROR
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _drop_if_empty(folder: Path | None) -> bool:
    """Remove the output folder this run created if it is still empty: a refused or interrupted command that
    wrote nothing leaves nothing behind (a folder with anything in it, finished work, is kept). True if it went."""
    if folder is None:
        return False
    try:
        folder.rmdir()  # only an empty folder goes
    except OSError:
        return False
    return True


def _terminate_as_interrupt():
    """SIGTERM (a job scheduler, ``kill``) is handled as Ctrl-C: every command cleans up the same way
    (partial files removed, the loop at zero force). Returns the previous handler (None off the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    owner = os.getpid()

    def interrupt(signum, frame):
        if os.getpid() != owner:  # a forked worker (a pool shutting down terminates them): die as SIGTERM does
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, interrupt)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
