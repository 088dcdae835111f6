"""dsguide's jobs: what each command does, callable and testable from Python.

The command line (:mod:`dsguide.cli`) only parses arguments, calls one of these and prints
what it returns. Each job checks its outputs can be written before any long work, writes
its files atomically, shows progress for every stage and returns a :class:`JobResult`.

==========================  ===========================================================
:func:`demo`                the paper's task (or a scene): learn, guide, scenarios, report
:func:`guidance`            the VSDS guidance figures of a scene
:func:`learn_files`         learn from demonstration files; figures and a summary
:func:`study`               the user study with simulated participants
:func:`metrics`             per-trial metrics from a folder of trial logs
:func:`analyze`             the paper's statistics on tidy tables
:func:`lasa`                the LASA handwriting benchmark
==========================  ===========================================================
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

from . import plot
from ._backend import ENV_VAR, backend, native_core
from ._names import TELEOP_CONTROLLERS
from ._progress import Progress
from ._threads import single_blas_thread
from ._version import __version__
from .bench.lasa import METHODS, SHAPES, lasa_directory, run_benchmark
from .control import VSDS, Tunnel
from .demos import Demonstration, load_demonstrations
from .ds import LinearDS, ModulatedDS, converges, integrate
from .errors import LogLostError
from .io import atomic_write_json, atomic_write_text, check_new_output, check_new_outputs, check_writable_dir
from .learning import DEFAULT_N_POINTS, LearnResult, learn
from .report import write_report
from .robots import ROBOTS, make_follower
from .scene import Scene, default_scene
from .study.figures import plot_study
from .study.paper import compare_with_paper
from .study.protocol import Population, n_trials, run_study
from .study.stats import analyze as analyze_tables
from .teleop.metrics import trial_metrics
from .teleop.scenarios import expert_demonstration, run_scenarios
from .teleop.trial import TrialLog, centred_mapping, controller_path, release

__all__ = [
    "CONTROLLER_CONDITIONS",
    "DASK_TIMEOUT_S",
    "GRID_POINTS",
    "METRICS_COLUMNS",
    "RELEASE_OFFSET",
    "RELEASE_SECONDS",
    "TELEOP_CONTROLLERS",
    "TUNNEL_THRESHOLDS",
    "JobResult",
    "analyze",
    "calibrate",
    "demo",
    "export",
    "guidance",
    "guidance_summary",
    "info",
    "lasa",
    "learn_files",
    "load_scene",
    "metrics",
    "motion_summary",
    "study",
    "sweep",
    "teleop",
]

GRID_POINTS = 20
"""Starts per axis of the convergence grid over the workspace."""
DASK_TIMEOUT_S = 30.0
"""How long ``--scheduler`` waits for the Dask scheduler to answer [s]."""
GRID_CHUNK = 40
"""Starts checked at once by the convergence stage (between two progress updates)."""
RELEASE_SECONDS = 25.0
"""Simulated time of the release test in :func:`guidance_summary` [s]."""
RELEASE_OFFSET = 0.5
"""The release test starts this many kernel widths off the path."""
TUNNEL_THRESHOLDS = (0.3, 0.7)
"""The wide and the narrow tunnel of the tunnel figure (the ends of eq. 13's range)."""
REPRODUCTION_DT = 0.01
"""RK4 step of the reproduction check of :func:`motion_summary` [s]."""
CONTROLLER_CONDITIONS = {"VSDS": "VS", "EnergyTank": "VS", "FlowController": "FL", "ImpedanceController": "OL", "FreeMode": "FR"}
"""Study condition of a log whose ``# meta:`` has no ``condition`` (by its controller)."""
METRICS_COLUMNS = (
    "subject",
    "condition",
    "trial",
    "success",
    "outcome",
    "onset_s",
    "time_s",
    "jerk",
    "log_dimensionless_jerk",
    "effort",
    "opposition",
    "file",
)
"""Columns of the table :func:`metrics` writes (the tidy trials format ``analyze`` reads)."""
DEFAULT_SUBJECT = "1"
"""Subject of a log whose ``# meta:`` names none (:func:`metrics` says how many it gave it)."""


@dataclass
class JobResult:
    """What a job wrote and the numbers it reports.

    Attributes
    ----------
    outputs : list of Path
        Files written (the report first, when there is one).
    rows : list of (label, value)
        The summary table the command prints.
    summary : dict
        JSON-ready numbers (what ``metrics.json`` / ``stats.json`` hold).
    notes : list of str
        What the user should know (defaults used, files skipped).
    """

    outputs: list[Path] = field(default_factory=list)
    rows: list[tuple] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _scheduler(timing: dict) -> str:
    """The loop thread's scheduler from a native loop's ``timing()``, in words."""
    if timing.get("priority"):
        pinned = f", pinned to CPU {timing['cpu']}" if timing.get("cpu", -1) >= 0 else ""
        return f"SCHED_FIFO priority {timing['priority']}{pinned}"
    why = timing.get("priority_error")
    return "normal scheduler" + (f" (real-time refused: {why}; see docs/native.md)" if why else "")


def info() -> dict:
    """Versions, the active backend and the machine (``dsguide info``).

    Returns
    -------
    dict
        ``dsguide, backend, native core, real-time loop, Force Dimension SDK, python, numpy, scipy,
        platform, cpus``.
    """
    import os
    import platform

    import scipy

    from .rt import realtime_available

    core = native_core()
    return {
        "dsguide": __version__,
        "backend": backend() + ("" if core else f" (the native core is not built, or {ENV_VAR}=python)"),
        "native core": core.__file__ if core else "-",
        "real-time loop": realtime_available()[1] if core else "- (the Python loop has no real-time promise)",
        "Force Dimension SDK": _sdk_found(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
    }


def _sdk_found() -> str:
    """Where the Force Dimension SDK's library is (what ``--device forcedimension`` loads), or that it is not found."""
    from .devices.base import DeviceError
    from .devices.forcedimension import sdk_library

    try:
        return str(sdk_library())
    except DeviceError:
        return "not found (set FDSDK to the SDK's folder; docs/hardware.md)"


def load_scene(path=None) -> Scene:
    """A scene file, or the paper's task when ``path`` is None.

    Parameters
    ----------
    path : str or Path, optional
    """
    return Scene.load(path) if path else default_scene()


def _use_agg() -> None:
    import matplotlib

    matplotlib.use("Agg")


def _save(figures: list, obj, path: Path, caption: str, dpi: int = 150) -> None:
    """Save a figure (:func:`dsguide.plot.save_figure`) and record ``(file name, caption)`` for the report."""
    plot.save_figure(obj, path, dpi)
    figures.append((path.name, caption))


# ---------------------------------------------------------------- summaries
def motion_summary(model: ModulatedDS, demos: list[Demonstration], bounds, grid: int = GRID_POINTS, progress=None) -> dict:
    """Numbers that say how good a learned DS is on its demonstrations.

    Returns a JSON-ready dict: training-set size and hyperparameters; per demonstration
    the largest distance of the reproduced integral curve from the demonstration (and
    back), and the median velocity error on the demonstration points outside the goal
    region; the share of starts on a ``grid x grid`` grid over ``bounds`` (2-D only)
    whose integral curves reach the attractor.

    Parameters
    ----------
    model : ModulatedDS
    demos : list of Demonstration
        Preprocessed (with velocities).
    bounds : tuple
        ``(xmin, xmax, ymin, ymax)`` of the grid [m].
    grid : int
        Starts per axis.
    progress : Progress, optional
    """
    out = {
        "dimension": model.dim,
        "n_training_points": model.n_points,
        "gp": {"sf": model.gp.sf, "l": model.gp.l, "sn2": model.gp.sn2},
        "straight_radius_m": model.straight_radius,
        "demonstrations": [],
    }
    for d in demos:
        curve = integrate(model, d.positions[0], method="rk4", dt=REPRODUCTION_DT)
        D = cdist(curve, d.positions)
        outside = np.linalg.norm(d.positions - model.attractor, axis=1) >= model.r_goal
        err = np.linalg.norm(model(d.positions[outside]) - d.velocities[outside], axis=1)
        out["demonstrations"].append(
            {
                "name": d.name,
                "curve_to_demo_max_m": float(D.min(axis=1).max()),
                "demo_to_curve_max_m": float(D.min(axis=0).max()),
                "velocity_error_median_m_s": float(np.median(err)) if err.size else 0.0,
            }
        )
    if model.dim == 2:
        xs = np.linspace(bounds[0], bounds[1], grid)
        ys = np.linspace(bounds[2], bounds[3], grid)
        starts = np.array([[x, y] for x in xs for y in ys])
        ok = np.zeros(len(starts), dtype=bool)
        for i in range(0, len(starts), GRID_CHUNK):
            ok[i : i + GRID_CHUNK] = converges(model, starts[i : i + GRID_CHUNK])
            if progress is not None:
                progress.update(min(i + GRID_CHUNK, len(starts)), len(starts), "starts")
        out["grid_convergence"] = float(ok.mean())
        out["grid_starts"] = int(ok.size)
    return out


def guidance_summary(vsds: VSDS, build_time_s: float) -> dict:
    """Numbers describing a VSDS controller: size, stiffness range, tunnel, and a release test.

    The release test lets the simulated master (SPEC 11) go half a kernel width off the
    path's first quarter with no human force (tunnel off) and reports where it comes to rest.

    Parameters
    ----------
    vsds : VSDS
    build_time_s : float
        Reported as measured [s].
    """
    i = max(1, vsds.n_attractors // 4)
    t = vsds.directions[i]
    if vsds.dim == 2:
        offset = np.array([-t[1], t[0]])
    else:  # a unit normal to the path: across it and the axis it is least aligned with
        offset = np.cross(t, np.eye(3)[int(np.argmin(np.abs(t)))])
        offset /= np.linalg.norm(offset)
    x0 = vsds.attractors[i] + RELEASE_OFFSET * vsds.widths[i] * offset
    free = VSDS(vsds.ds, vsds.mapping, profile=vsds.profile, tunnel=Tunnel(enabled=False), variance=vsds.variance_fn)
    free.reset(vsds.mapping.x_m0)
    positions, injected = release(free, x0, RELEASE_SECONDS)
    rest = float(np.linalg.norm(positions[-1] - free.goal) / vsds.mapping.beta)
    return {
        "n_attractors": vsds.n_attractors,
        "path_length_m": vsds.length_remote,
        "k_perp_min_N_m": float(vsds.k_perp.min()),
        "k_perp_max_N_m": float(vsds.k_perp.max()),
        "mean_variance": vsds.mean_variance,
        "tunnel_threshold": vsds.threshold,
        "beta": vsds.mapping.beta,
        "build_time_s": build_time_s,
        "release_rest_distance_to_goal_m": rest,
        "release_injected_energy_J": float(injected[-1]),
    }


def _motion_rows(summary: dict, fit_time: float) -> list[tuple[str, object]]:
    rows = [
        ("training points M", summary["n_training_points"]),
        ("GP sf, l [m^2], sn2", f"{summary['gp']['sf']:g}, {summary['gp']['l']:g}, {summary['gp']['sn2']:g}"),
        ("fit time [s]", fit_time),
    ]
    for d in summary["demonstrations"]:
        rows.append(
            (
                f"{d['name']}: reproduction vs demonstration, max distance [m]",
                max(d["curve_to_demo_max_m"], d["demo_to_curve_max_m"]),
            )
        )
        rows.append((f"{d['name']}: median velocity error [m/s]", d["velocity_error_median_m_s"]))
    if "grid_convergence" in summary:
        rows.append(
            (f"grid starts reaching the attractor ({summary['grid_starts']})", f"{100 * summary['grid_convergence']:.1f} %")
        )
    return rows


def _guidance_rows(g: dict) -> list[tuple[str, object]]:
    return [
        ("VSDS attractors N (path length [m])", f"{g['n_attractors']} ({g['path_length_m']:.3f})"),
        ("k_perp range [N/m]", f"{g['k_perp_min_N_m']:.0f} .. {g['k_perp_max_N_m']:.0f}"),
        ("tunnel threshold (mean variance)", f"{g['tunnel_threshold']:.3f} ({g['mean_variance']:.3f})"),
        ("VSDS build time [s]", g["build_time_s"]),
        ("released master: rest distance to goal [m]", g["release_rest_distance_to_goal_m"]),
    ]


def _scenario_rows(metrics: dict) -> list[tuple[str, object]]:
    rows = []
    for key in ("normal", "normal_second"):
        if key in metrics:
            m = metrics[key]
            rows.append((f"{key}: success (trial duration [s])", f"{m['success']} ({m['duration_s']:.2f})"))
    for key in ("refine_far_start", "refine_obstacle"):
        if key in metrics:
            m = metrics[key]
            rows.append(
                (
                    f"{key}: reference collides before / after",
                    f"{m['before']['reference_collides']} / {m['after']['reference_collides']}",
                )
            )
            rows.append((f"{key}: guided novice succeeds before / after", f"{m['before']['success']} / {m['after']['success']}"))
            rows.append((f"{key}: escape force peak [N]", m["escape_force_peak_N"]))
            rows.append(
                (
                    f"{key}: points removed / added (rounds)",
                    f"{m['points_removed']} / {m['points_added']} ({len(m.get('rounds', []))})",
                )
            )
    return rows


# ---------------------------------------------------------------- figures
def _motion_figures(result: LearnResult, out: Path, bounds, boxes, starts) -> list[tuple[str, str]]:
    model, demos = result.model, result.demos
    figures: list = []
    ax = plot.plot_streamlines(model, bounds, demos, starts=starts, boxes=boxes)
    _save(
        figures,
        ax,
        out / "streamlines.png",
        "Streamlines of the reshaped DS f_r with the demonstration (blue), integral curves (red) "
        "and the attractor (paper Fig. 2, left).",
    )
    ax = plot.plot_variance(model, bounds, demos, boxes=boxes)
    _save(
        figures,
        ax,
        out / "variance.png",
        "GP predictive variance: low (dark) near the demonstration, sf far from it; it sets the guidance stiffness.",
    )
    return figures


def _guidance_figures(model, demos, out: Path, scene: Scene):
    """Build the VSDS of the scene's default start, write the four guidance figures, return (figures, summary)."""
    import matplotlib.pyplot as plt

    bounds, boxes, start = scene.plot_bounds, scene.box_extents(), scene.starts["default"]
    t0 = time.perf_counter()
    vsds = VSDS(model, scene.mapping(start))
    summary = guidance_summary(vsds, time.perf_counter() - t0)
    p = vsds.profile
    figures: list = []
    ax = plot.plot_vsds_streamlines(vsds, bounds, boxes=boxes)
    _save(
        figures,
        ax,
        out / "vsds_streamlines.png",
        "VSDS stiffness-force streamlines: symmetric attraction to the reference path (blue) "
        "with its equidistant local attractors (red) (paper Fig. 2, right).",
    )
    ax = plot.plot_stiffness_profile(p)
    lo, hi = float(np.min(p([0.0, 10.0]))), float(p.maximum)
    _save(
        figures,
        ax,
        out / "stiffness_profile.png",
        f"Perpendicular stiffness against GP variance, eq. 12: {hi:.0f} N/m where the model is certain, "
        f"{lo:.0f} N/m where it is not (paper Fig. 3, left).",
    )
    others = {k: v for k, v in scene.starts.items() if k != "default"}
    paths = [vsds] + [VSDS(model, scene.mapping(s)) for s in others.values()]
    labels = ["default start"] + [f"start '{k}' ({s[0]:.2f}, {s[1]:.2f})" for k, s in others.items()]
    ax = plot.plot_stiffness_ellipses(paths, bounds, demos, boxes=boxes, labels=labels)
    _save(
        figures,
        ax,
        out / "stiffness_ellipses.png",
        "Stiffness ellipses along paths from several starts (wide = stiff): stiff on the demonstration, "
        "soft where a path runs far from it (paper Fig. 3, right).",
    )
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    for ax, th in zip(axs, TUNNEL_THRESHOLDS, strict=True):
        plot.plot_tunnel(
            vsds,
            bounds,
            th,
            boxes=boxes,
            ax=ax,
            title=rf"tunnel $\omega_{{th}} = {th}$" + (" (wide)" if th < 0.5 else " (narrow)"),
        )
    _save(
        figures,
        fig,
        out / "tunnel.png",
        "The tunnel (yellow) where VSDS attracts, for a wide and a narrow threshold; outside it the "
        "operator moves freely along f_r (paper Fig. 4).",
    )
    return figures, summary


def _scenario_figures(results: dict, scene: Scene, out: Path) -> list[tuple[str, str]]:
    import matplotlib.pyplot as plt

    figures: list = []
    normal = [k for k in ("normal", "normal_second") if k in results]
    if normal:
        fig, axs = plt.subplots(1, len(normal), figsize=(5.6 * len(normal), 4.3), constrained_layout=True, squeeze=False)
        for ax, key in zip(axs[0], normal, strict=True):
            r = results[key]
            start = ", ".join(f"{v:.3f}" for v in r.summary["start"])
            plot.plot_execution(
                r.trials["trial"], r.controllers["vsds"], scene, ax=ax, title=f"{key.replace('_', ' ')}: start ({start})"
            )
        _save(
            figures,
            fig,
            out / "executions.png",
            "Normal execution: a simulated novice guided by VSDS (blue), the reference (red dotted) and the "
            "tunnel borders (pink dotted), from the default and a second start (paper Fig. 5).",
            dpi=130,
        )
    for key, label in (("refine_far_start", "case 1 (far start)"), ("refine_obstacle", "case 2 (new obstacle)")):
        if key not in results:
            continue
        r = results[key]
        sc = scene.with_obstacles(scene.scenario_obstacles) if key == "refine_obstacle" else scene
        fig, axs = plt.subplots(1, 3, figsize=(16, 4.6), constrained_layout=True)
        plot.plot_execution(r.trials["before"], r.controllers["before"], sc, ax=axs[0], title=f"{label}: before refinement")
        plot.plot_execution(r.trials["escape"], r.controllers["before"], sc, ax=axs[1], title=f"{label}: escaping and teaching")
        if "after" in r.trials:
            plot.plot_execution(r.trials["after"], r.controllers["after"], sc, ax=axs[2], title=f"{label}: after refinement")
        else:
            axs[2].set_axis_off()
            axs[2].text(0.5, 0.5, "no new demonstration was recorded:\nnothing to refine", ha="center", va="center")
        _save(
            figures,
            fig,
            out / f"{key}.png",
            f"Refinement {label}: the guided novice before, the operator who escapes the tunnel and "
            "demonstrates (x: tunnel exit), the guided novice after Algorithm 1 (paper Fig. 6a-d).",
            dpi=130,
        )
    escapes = {
        label: results[k].trials["escape"]
        for k, label in (("refine_far_start", "case 1"), ("refine_obstacle", "case 2"))
        if k in results
    }
    if escapes:
        fig, axs = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
        key = "refine_obstacle" if "refine_obstacle" in results else "refine_far_start"
        plot.plot_escape_trajectory(results[key].trials["escape"], results[key].controllers["before"], ax=axs[0])
        plot.plot_escape(escapes, ax=axs[1])
        _save(
            figures,
            fig,
            out / "escape.png",
            "Left: robot coordinates against time while escaping the tunnel, with the reference (paper Fig. 6e). "
            "Right: the operator's force until the exit (dashed) in both cases (paper Fig. 6f).",
            dpi=130,
        )
    return figures


# ---------------------------------------------------------------- jobs
def _learn_stage(demos, attractor, n_points, optimize, progress: Progress, bounds):
    with progress.stage("learning the reshaped DS (SPEC 2-4)"):
        result = learn(demos, attractor=attractor, n_points=n_points, optimize=optimize)
    with progress.stage("checking reproduction and convergence"):
        summary = motion_summary(result.model, result.demos, bounds, progress=progress)
        summary["fit_time_s"] = result.fit_time_s
    return result, summary


def _start_figures(command: str, scene_path, out, progress: Progress | None, stages: int, *, dims=(2,), outputs=(),
                   overwrite: bool = False):  # fmt: skip
    """Read the scene (of a dimension the job draws), check the output folder (no earlier ``outputs`` in it
    unless ``overwrite``), count the stages."""
    _use_agg()
    scene = load_scene(scene_path)
    if scene.dim not in dims:
        raise ValueError(f"{scene.source}: dsguide {command} draws 2-D figures; this scene is {scene.dim}-D")
    out = check_new_outputs(check_writable_dir(out), outputs, overwrite)
    progress = progress or Progress(0, quiet=True)
    progress.total = stages + (1 if scene_path else 0)
    return scene, out, progress


def _expert_demonstrations(scene: Scene, scene_path, progress: Progress, robot=None) -> list[Demonstration] | None:
    """The expert's demonstration of a scene file's waypoints; None (the built-in one) for the default task."""
    if not scene_path:
        return None
    with progress.stage("the simulated expert demonstrates the scene's waypoints"):
        return [expert_demonstration(scene, robot=robot)]


def _robot_factory(robot: str, scene: Scene):
    """``None`` for the ideal follower, else a builder of the named robot (built once here: a missing
    package or an unreachable start fails before the long work)."""
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; expected one of {list(ROBOTS)}")
    if robot == "ideal":
        return None
    arm = make_follower(robot, scene)
    arm.reset(scene.starts["default"])
    if hasattr(arm, "check_reach"):  # every place a trial starts or must get to
        points = {f"start {name!r}": p for name, p in scene.starts.items()}
        points.update({"goal": scene.goal, **{f"waypoint {k + 1}": w for k, w in enumerate(scene.waypoints)}})
        arm.check_reach(points)
    return lambda sc: make_follower(robot, sc)


def _robot_summary(results: dict) -> dict | None:
    """Tracking error and cost per tick of a simulated robot over the scenarios' trials (None: ideal)."""
    stats = [tr.log.meta["robot"] for r in results.values() for tr in r.trials.values() if "robot" in tr.log.meta]
    if not stats:
        return None
    return {
        "follower": stats[0]["follower"],
        "trials": len(stats),
        "ticks": int(sum(s["ticks"] for s in stats)),
        "tracking_error_rms_mm": float(np.sqrt(np.mean([s["tracking_error_rms_mm"] ** 2 for s in stats]))),
        "tracking_error_max_mm": float(max(s["tracking_error_max_mm"] for s in stats)),
        "tick_cost_median_us": float(np.median([s["tick_cost_median_us"] for s in stats])),
        "collisions": sorted(
            {tr.log.meta["collision"] for r in results.values() for tr in r.trials.values() if "collision" in tr.log.meta}
        ),
    }


def _figures_3d(scene: Scene, result: LearnResult, vsds: VSDS, scen_results: dict, out: Path) -> list[tuple[str, str]]:
    """The 3-D demo's figures: the learned motion and each scenario in three views."""
    import matplotlib.pyplot as plt

    figures: list = []
    curves = [(d.positions, f"demonstration ({d.name})", {"color": plot.DEMO_COLOR, "lw": 2}) for d in result.demos]
    for name, start in scene.starts.items():
        curves.append(
            (
                integrate(result.model, start, method="rk4", dt=REPRODUCTION_DT),
                f"integral curve from '{name}'",
                {"color": "tab:red", "lw": 1.2},
            )
        )
    fig = plt.figure(figsize=(15, 4.8), constrained_layout=True)
    plot.plot_execution_3d(scene, curves, fig=fig, title="learned motion")
    _save(
        figures,
        fig,
        out / "motion_3d.png",
        "The demonstration (blue) and integral curves of the reshaped DS from every start (red), in 3-D, "
        "from above and from the side.",
        dpi=120,
    )
    for key, rows in (
        ("normal", ("trial",)),
        ("refine_far_start", ("before", "escape", "after")),
        ("refine_obstacle", ("before", "escape", "after")),
    ):
        if key not in scen_results:
            continue
        r = scen_results[key]
        rows = [k for k in rows if k in r.trials]
        sc = scene.with_obstacles(scene.scenario_obstacles) if key == "refine_obstacle" else scene
        fig = plt.figure(figsize=(15, 4.6 * len(rows)), constrained_layout=True)
        for row, name in enumerate(rows):
            ctrl = r.controllers.get("after" if name == "after" else ("vsds" if key == "normal" else "before"))
            trial = r.trials[name]
            curves = [(trial.log.xr, f"robot motion ({trial.outcome})", {"color": plot.DEMO_COLOR, "lw": 2})]
            if ctrl is not None:
                curves.append((ctrl.curve_remote, "reference", {"color": "tab:red", "ls": ":", "lw": 2}))
            axes = [
                fig.add_subplot(len(rows), 3, 3 * row + 1, projection="3d"),
                fig.add_subplot(len(rows), 3, 3 * row + 2),
                fig.add_subplot(len(rows), 3, 3 * row + 3),
            ]
            plot.plot_execution_3d(sc, curves, axes=axes, title=f"{key.replace('_', ' ')}: {name}")
        _save(
            figures,
            fig,
            out / f"{key}_3d.png",
            f"{key.replace('_', ' ').capitalize()} in 3-D: the robot's motion (blue) and the VSDS reference (red dotted)"
            + (", before refinement, while escaping and teaching, and after Algorithm 1." if key != "normal" else "."),
            dpi=110,
        )
    return figures


def demo(
    out,
    *,
    scene_path=None,
    n_points: int = DEFAULT_N_POINTS,
    robot: str = "ideal",
    progress: Progress | None = None,
    overwrite: bool = False,
) -> JobResult:
    """The main job: learn the reshaped DS, build the VSDS guidance, run the paper's scenarios, write the report.

    Writes into ``out``: ``report.html``, ``metrics.json``, the figures and ``logs/`` (one
    trial log per trial). Everything that depends on the task (numbers in the report's
    text, starts, the mapping, the device) comes from the scene. A 3-D scene gets its figures
    in three views (perspective, from above, from the side).

    Parameters
    ----------
    out : str or Path
        Output folder (checked writable first).
    scene_path : str or Path, optional
        A scene TOML file, 2-D or 3-D (default: the paper's task).
    n_points : int
        Samples per demonstration after preprocessing.
    robot : {"ideal", "mujoco"}
        The remote robot of every trial: the ideal follower, or the MuJoCo KUKA iiwa 14 (extra
        ``mujoco``), whose physics engine reports the collisions.
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    """
    scene, out, progress = _start_figures("demo", scene_path, out, progress, stages=0, dims=(2, 3),
                                          outputs=("report.html", "metrics.json"), overwrite=overwrite)  # fmt: skip
    progress.total += (
        5 + (scene.dim == 2) + ("far" in scene.starts) + bool(scene.scenario_obstacles)
    )  # learn, check, guidance, normal, write
    factory = _robot_factory(robot, scene)
    with single_blas_thread():
        demos = _expert_demonstrations(scene, scene_path, progress, factory)
        result, summary = _learn_stage(demos, scene.goal, n_points, False, progress, scene.plot_bounds)
        if scene.dim == 2:
            with progress.stage("drawing the motion figures"):
                starts = np.array(list(scene.starts.values()))
                figures = _motion_figures(result, out, scene.plot_bounds, scene.box_extents(), starts)
            with progress.stage("building VSDS guidance and its figures (SPEC 5-8)"):
                g_figures, g_summary = _guidance_figures(result.model, result.demos, out, scene)
        else:
            with progress.stage("building VSDS guidance (SPEC 5-8)"):
                t0 = time.perf_counter()
                vsds = VSDS(result.model, scene.mapping(scene.starts["default"]))
                g_summary, figures, g_figures = guidance_summary(vsds, time.perf_counter() - t0), [], []
        scen_metrics, scen_results = run_scenarios(scene, result.model, progress.stage, robot=factory)
        with progress.stage("writing logs, figures, metrics and report"):
            logs = out / "logs"
            logs.mkdir(exist_ok=True)
            for key, res in scen_results.items():
                for name, trial in res.trials.items():
                    trial.log.save(logs / f"{key}_{name}.csv")
            if scene.dim == 2:
                s_figures = _scenario_figures(scen_results, scene, out)
            else:
                s_figures = _figures_3d(scene, result, vsds, scen_results, out)
    metrics_doc = {
        "dsguide_version": __version__,
        "scene": scene.name,
        "motion": summary,
        "guidance": g_summary,
        "scenarios": scen_metrics,
    }
    arm = _robot_summary(scen_results)
    if arm is not None:
        metrics_doc["robot"] = arm
    atomic_write_json(out / "metrics.json", metrics_doc)
    rows, g_rows, s_rows = _motion_rows(summary, result.fit_time_s), _guidance_rows(g_summary), _scenario_rows(scen_metrics)
    if arm is not None:
        s_rows.append(
            (
                "remote robot: MuJoCo KUKA iiwa 14",
                f"tracking error rms {arm['tracking_error_rms_mm']:.2f} mm (max {arm['tracking_error_max_mm']:.2f} mm), "
                f"{arm['tick_cost_median_us']:.0f} us per tick over {arm['trials']} trials",
            )
        )
    follows = (
        "the robot follows ideally"
        if arm is None
        else "the remote robot is a MuJoCo KUKA LBR iiwa 14 (joint impedance and IK at the control rate; its physics "
        "engine reports the collisions)"
    )
    base = result.model.base
    gain = f"{base.A[0, 0]:g}" if isinstance(base, LinearDS) and base.isotropic else "A"
    dev = scene.device
    report = write_report(
        out / "report.html",
        f"dsguide demo: {scene.name}",
        [
            {
                "heading": "Motion generation (SPEC 1-5)",
                "text": f"A linear DS f_o = -{gain} (x - x*) reshaped by GP regression of rotation angle and speed "
                f"scaling, learned from the expert's demonstration ({result.model.n_points} training points).",
                "table": rows,
                "figures": figures,
            },
            {
                "heading": "Haptic guidance: VSDS (SPEC 5-8)",
                "text": "Springs toward equidistant attractors along the integral curve from the default start, "
                f"blended by Gaussian kernels, mapped to the master with beta = {scene.beta:.4g}; the perpendicular "
                "stiffness follows the GP variance and the tunnel threshold the mean variance along the path.",
                "table": g_rows,
                "figures": g_figures,
            },
            {
                "heading": "Teleoperation scenarios (SPEC 9, 11, 13; paper section 3.1-3.2)",
                "text": f"Simulated operators on a simulated {dev['mass']:g} kg master at {dev['rate']:g} Hz (at most "
                f"{dev['max_force']:g} N); {follows}. Outcomes emerge from the simulation. Trial logs are "
                "in logs/ (CSV, columns in docs/scenes.md).",
                "table": s_rows,
                "figures": s_figures,
            },
        ],
    )
    return JobResult([report, out / "metrics.json"], rows + g_rows + s_rows, metrics_doc)


def guidance(out, *, scene_path=None, progress: Progress | None = None, overwrite: bool = False) -> JobResult:
    """The VSDS guidance figures of a scene (paper Figs. 2 right, 3, 4) and ``guidance.json``.

    Parameters
    ----------
    out : str or Path
        Output folder.
    scene_path : str or Path, optional
        A scene TOML file (default: the paper's task).
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    """
    scene, out, progress = _start_figures("guidance", scene_path, out, progress, stages=2, outputs=("guidance.json",),
                                          overwrite=overwrite)  # fmt: skip
    with single_blas_thread():
        demos = _expert_demonstrations(scene, scene_path, progress)
        with progress.stage("learning the reshaped DS"):
            result = learn(demos, attractor=scene.goal)
        with progress.stage("building VSDS guidance and its figures"):
            _, summary = _guidance_figures(result.model, result.demos, out, scene)
    path = atomic_write_json(out / "guidance.json", summary)
    return JobResult([path], _guidance_rows(summary), summary)


def learn_files(
    paths,
    out,
    *,
    attractor=None,
    n_points: int = DEFAULT_N_POINTS,
    optimize: bool = False,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> JobResult:
    """Learn from demonstration files (CSV/NPZ, ``docs/formats.md``); writes ``learn.json`` and, in 2-D, figures.

    Parameters
    ----------
    paths : str, Path or list of them
        Files or folders of demonstrations.
    out : str or Path
        Output folder.
    attractor : array_like, optional
        Default: the mean of the demonstrations' last positions.
    n_points : int
        Samples per demonstration after preprocessing.
    optimize : bool
        Fit the GP hyperparameters by marginal likelihood.
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    """
    _use_agg()
    demos = load_demonstrations(paths)
    dims = {d.dim for d in demos}
    if len(dims) != 1:
        raise ValueError(f"all demonstrations must have the same dimension, got {sorted(dims)}")
    if attractor is not None:
        attractor = np.asarray(attractor, dtype=float)
        if attractor.size != demos[0].dim:
            raise ValueError(f"the attractor has {attractor.size} values, the demonstrations have dimension {demos[0].dim}")
    out = check_new_outputs(check_writable_dir(out), ("learn.json",), overwrite)
    allpos = np.concatenate([d.positions for d in demos])
    lo, hi = allpos.min(axis=0), allpos.max(axis=0)
    pad = 0.15 * (hi - lo).max()
    bounds = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad) if demos[0].dim == 2 else None
    progress = progress or Progress(0, quiet=True)
    progress.total = 3 if bounds else 2
    with single_blas_thread():
        result, summary = _learn_stage(demos, attractor, n_points, optimize, progress, bounds)
        outputs = []
        if bounds is not None:
            with progress.stage("drawing figures"):
                starts = np.array([d.positions[0] for d in result.demos])
                figures = _motion_figures(result, out, bounds, None, starts)
                outputs = [out / name for name, _ in figures]
    outputs.insert(0, atomic_write_json(out / "learn.json", summary))
    return JobResult(outputs, _motion_rows(summary, result.fit_time_s), summary)


def _stats_report(stats: dict, out: Path, title: str, intro: str, paper: list | None = None) -> tuple[Path, list]:
    plot_study(stats, out / "study.png")
    conds = stats["conditions"]
    header = ("measure", *conds, "test")
    rows = [
        (
            "success rate [%] (share of trials)",
            *(f"{100 * stats['success_rate'][c]['share_of_trials']:.0f}" for c in conds),
            "",
        )
    ]
    groups = list(stats["metrics"].items()) + list(stats.get("questionnaires", {}).items())
    for name, r in groups:
        cells = [f"{r['means'][c]:.3g} ({r['sds'][c]:.2g})" if c in r["conditions"] else "" for c in conds]
        test = f"{r['test']} p={r['p']:.3g}{r.get('mark', '')}" if r.get("test") else r.get("reason", "")
        rows.append((f"{name}: mean (SD)", *cells, test))
    if "preferences" in stats:
        rows.append(("preferred [%]", *(f"{100 * stats['preferences'].get(c, 0.0):.0f}" for c in conds), ""))
    sections = []
    if paper:
        agree = sum(r["agrees"] for r in paper)
        sections.append(
            {
                "heading": "Against the paper (Xue, Michel & Lee, section 3.4 and Fig. 7)",
                "text": f"The simulation agrees with {agree} of the paper's {len(paper)} statements (success within 15 points; "
                "the same significant pairs, in the same direction, at p < 0.05). The paper gives no means for time and jerk.",
                "columns": ("statement", "paper", "simulation", "agrees"),
                "table": [(r["measure"], r["paper"], r["simulation"], "yes" if r["agrees"] else "no") for r in paper],
            }
        )
    report = write_report(
        out / "report.html",
        title,
        [
            {
                "heading": "Results (paper Fig. 7)",
                "text": intro,
                "columns": header,
                "table": rows,
                "figures": [
                    (
                        "study.png",
                        "Means with standard deviations (success: 95 % Wilson interval of the share of trials); "
                        "brackets: Bonferroni post hoc after an omnibus effect, ** p<0.01, * p<0.05, + p<0.1.",
                    )
                ],
            },
            *sections,
        ],
    )
    printed = [
        (r[0], "  ".join(f"{c} {v}" for c, v in zip(conds, r[1:-1], strict=True)) + (f"  [{r[-1]}]" if r[-1] else ""))
        for r in rows
    ]
    if paper:
        printed.append(("agrees with the paper", f"{sum(r['agrees'] for r in paper)} of {len(paper)} statements (report.html)"))
    return report, printed


def study(
    out,
    *,
    subjects: int = 12,
    trials: int = 3,
    seed: int = 0,
    scene_path=None,
    population_path=None,
    jobs: int = 1,
    resume: bool = False,
    failed_time: str = "longest",
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> JobResult:
    """The paper's user study with simulated participants: ``trials.csv``, ``stats.json``, ``report.html``.

    Parameters
    ----------
    out : str or Path
        Output folder (``trials.csv`` grows there as trials finish).
    subjects, trials, seed : int
        Participants, trials per condition after the familiarisation trial, seed.
    scene_path : str or Path, optional
    population_path : str or Path, optional
        A population TOML file (default: the built-in population).
    jobs : int
        Worker processes.
    resume : bool
        Continue an interrupted study with the same parameters.
    failed_time : {"longest", "successful"}
        The failed-trial time rule (SPEC 14).
    scheduler : str, optional
        Address of a Dask scheduler: the blocks of trials run on its workers (extra ``cluster``).
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    """
    _use_agg()
    out = check_writable_dir(out)
    population = Population.resolve(population_path)
    total = n_trials(subjects, trials)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    t0 = time.perf_counter()
    client, executor, workers = _dask(scheduler)
    where = f"the Dask cluster at {scheduler}" if scheduler else f"{jobs} process(es)"
    try:
        with progress.stage(f"{total} trials ({subjects} subjects x 4 conditions x (1 + {trials}) trials, {where})"):
            path = run_study(
                out,
                subjects=subjects,
                trials=trials,
                seed=seed,
                scene_path=scene_path,
                population=population,
                jobs=workers or jobs,
                resume=resume,
                progress=lambda done, n: progress.update(done, n, "trials"),
                executor=executor,
            )
    finally:
        if client is not None:
            client.close()
    with progress.stage("statistics and report"):
        stats = analyze_tables(path, failed_time_rule=failed_time)
        stats["protocol"] = {
            "subjects": subjects,
            "trials_per_condition": trials,
            "seed": seed,
            "total_trials": total,
            "familiarisation_per_condition": 1,
            "wall_time_s": time.perf_counter() - t0,
        }
        stats["population"] = str(population_path or "textbook")
        paper = compare_with_paper(stats) if scene_path is None else None
        if paper:
            stats["paper_comparison"] = paper
        atomic_write_json(out / "stats.json", stats)
        report, rows = _stats_report(
            stats,
            out,
            "dsguide study: simulated participants",
            f"{subjects} simulated novices ({stats['population']} population), {trials} trials per condition after one "
            "familiarisation trial each; VS with the tunnel off and the same constant stiffness as OL. Failed trials' times: "
            f"{failed_time} rule.",
            paper,
        )
    return JobResult([path, out / "stats.json", report], rows, stats)


def calibrate(
    logdir,
    out,
    *,
    scene_path=None,
    budget: int = 120,
    subjects: int = 40,
    seed: int = 0,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> JobResult:
    """Fit the simulated novices to recorded free-mode trials: ``population.toml``, ``calibration.json``, a figure.

    Parameters
    ----------
    logdir : str or Path
        Folder of free-mode trial logs with outcomes (e.g. the real study's ``real_study_free/logs``).
    out : str or Path
        Output folder.
    scene_path : str or Path, optional
        The task the logs were recorded on (default: the paper's).
    budget : int
        Evaluations of the fit's objective.
    subjects : int
        Simulated participants per evaluation (3 trials each).
    seed : int
    progress : Progress, optional
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    """
    from .study.calibration import FEATURES, FITTED, fitted_values, load_free_trials, population_toml
    from .study.calibration import calibrate as fit
    from .study.figures import plot_calibration

    _use_agg()
    scene = load_scene(scene_path)
    out = check_new_outputs(check_writable_dir(out), ("population.toml", "calibration.json"), overwrite)
    progress = progress or Progress(0, quiet=True)
    progress.total = 3
    with progress.stage(f"features of the recorded trials in {logdir}"):
        real = load_free_trials(logdir, scene)
    with progress.stage(f"fit ({budget} evaluations x {subjects} simulated participants x 3 trials)"):
        with single_blas_thread():
            result = fit(real, scene, budget=budget, subjects=subjects, seed=seed,
                         progress=lambda d, n: progress.update(d, n, "evaluations"))  # fmt: skip
    with progress.stage("population file, figure"):
        pop_path = atomic_write_text(out / "population.toml", population_toml(result, str(logdir)))
        summary = {
            "source": str(logdir),
            "scene": scene.name,
            "fitted": fitted_values(result.population),
            "objective": result.objective,
            "terms": result.terms,
            "fit": result.fit,
            "settings": result.settings,
            "history": result.history,
            "real": result.real,
        }
        json_path = atomic_write_json(out / "calibration.json", summary)
        fig_path = out / "calibration.png"
        plot.save_figure(plot_calibration(result), fig_path, 130)
    rows = [("recorded trials", f"{len(real)} ({100 * result.fit['success']['real']:.0f} % successful)")]
    rows += [(f"fitted {k}", f"{v:.4g}") for k, v in fitted_values(result.population).items()]
    rows.append(("objective D", f"{result.objective:.4g} ({result.settings['evaluations']} evaluations)"))
    for f in FEATURES:
        g = result.fit[f]
        if "ks_p" in g:
            rows.append((f"{f}: median recorded / simulated", f"{g['real_quartiles'][1]:.3g} / {g['sim_quartiles'][1]:.3g}  "
                         f"(KS D {g['ks_statistic']:.2f}, p {g['ks_p']:.2g})"))  # fmt: skip
    rows.append(
        (
            "success recorded / simulated",
            f"{100 * result.fit['success']['real']:.0f} % / {100 * result.fit['success']['sim']:.0f} %",
        )
    )
    notes = [
        f"use it: dsguide study --population {pop_path}",
        f"fitted: {', '.join(FITTED)}; the response to guidance keeps its literature values",
    ]
    return JobResult([pop_path, json_path, fig_path], rows, summary, notes)


def sweep(
    config_path,
    out,
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Progress | None = None,
) -> JobResult:
    """A parameter sweep of the simulated study (``dsguide.study.sweep``): ``sweep.csv``, ``summary.csv``, ``sweep.png``.

    Parameters
    ----------
    config_path : str or Path
        The sweep's TOML file.
    out : str or Path
        Output folder.
    jobs : int
        Local worker processes (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``): the tasks run on its workers (extra ``cluster``).
    resume : bool
        Continue an interrupted sweep with the same parameters.
    progress : Progress, optional
    """
    from .study.figures import plot_sweep
    from .study.sweep import SweepConfig, run_sweep, summarize

    _use_agg()
    config = SweepConfig.load(config_path)
    out = check_writable_dir(out)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    n_tasks = len(config.tasks())
    client, executor, workers = _dask(scheduler)
    where = f"the Dask cluster at {scheduler} ({workers} worker threads)" if scheduler else f"{jobs} process(es)"
    t0 = time.perf_counter()
    try:
        with progress.stage(f"{n_tasks} tasks x {config.trials} trials ({len(config.points())} grid points x "
                            f"{config.subjects} subjects x {len(config.conditions)} conditions) on {where}"):  # fmt: skip
            path = run_sweep(config, out, jobs=jobs, executor=executor, workers=workers, resume=resume,
                             progress=lambda d, n: progress.update(d, n, "tasks"))  # fmt: skip
    finally:
        if client is not None:
            client.close()
    wall = time.perf_counter() - t0
    with progress.stage("summary and figures"):
        with path.open(newline="") as fh:
            table = [
                {k: (v if k in ("condition", "outcome") else float(v)) for k, v in row.items()} for row in csv.DictReader(fh)
            ]
        by_point = summarize(table, config.grid)
        summary_path = _write_dicts(out / "summary.csv", by_point)
        marginals = {p: summarize(table, config.grid, by=[p]) for p in config.grid}
        fig_path = out / "sweep.png"
        plot.save_figure(plot_sweep(marginals, config.conditions), fig_path, 130)
        n_trials = len(table)
        summary = {
            "name": config.name,
            "trials": n_trials,
            "tasks": n_tasks,
            "wall_time_s": wall,
            "trials_per_second": n_trials / wall if wall > 0 else math.nan,
            "workers": workers or jobs,
            "marginals": marginals,
        }
        atomic_write_json(out / "sweep_summary.json", summary)
    rows = [
        ("trials", f"{n_trials} in {wall:.1f} s ({summary['trials_per_second']:.1f} per second on {workers or jobs} workers)")
    ]
    for p, entries in marginals.items():
        for c in config.conditions:
            cells = [f"{e[p]:g}: {100 * e['success']:.0f} %" for e in entries if e["condition"] == c]
            rows.append((f"success by {p} ({c})", "  ".join(cells)))
    return JobResult([path, summary_path, fig_path, out / "sweep_summary.json"], rows, summary)


def _dask(scheduler: str | None):
    """``(client, executor, worker threads)`` of the Dask scheduler at ``scheduler`` (the executor is the client),
    or ``(None, None, None)``."""
    if not scheduler:
        return None, None, None
    try:
        from distributed import Client
    except ImportError as exc:
        raise ImportError('--scheduler needs Dask\'s distributed scheduler: pip install "dsguide[cluster]"') from exc
    try:
        client = Client(scheduler, timeout=DASK_TIMEOUT_S)
    except OSError as exc:
        raise OSError(f"no Dask scheduler reachable at {scheduler} ({exc})") from exc
    return client, client, max(1, sum(client.nthreads().values()))  # run_study/run_sweep drive the client's own futures


def _write_dicts(path: Path, rows: list[dict]) -> Path:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [])
    w.writeheader()
    w.writerows(rows)
    return atomic_write_text(path, buf.getvalue())


def _teleop_controller(name: str, model, scene: Scene):
    from .control import FlowController, FreeMode, ImpedanceController

    mapping = scene.mapping(scene.starts["default"])
    if name == "vsds":
        return VSDS(model, mapping)
    if name == "flow":
        return FlowController(model, mapping)
    if name == "impedance":
        return ImpedanceController(model, mapping, rate=scene.device["rate"])
    if name == "free":
        return FreeMode(scene.dim)
    raise ValueError(f"unknown controller {name!r}; expected one of {list(TELEOP_CONTROLLERS)}")


def _teleop_operator(name: str):
    """The simulated person holding the simulated master (``none``: nobody)."""
    from .teleop.operators import Expert, Novice

    return {"novice": Novice, "expert": Expert}[name]() if name != "none" else None


def _teleop_device(spec: str, scene: Scene, controller, operator: str, seed: int, allow_no_watchdog: bool = False):
    from .devices import ForceDimensionDevice, ReplayDevice, SimulatedDevice

    if spec == "sim":
        start = scene.starts["default"]
        op = _teleop_operator(operator)
        plan = op.preview_plan(scene, start, seed, controller) if op is not None else None
        mapping = centred_mapping(scene, start, plan, controller_path(controller))  # the trial centred on the device
        dev = SimulatedDevice(scene, x0=mapping.x_m0)
        if op is not None:
            ticks = int(scene.time_limit * scene.device["rate"]) + 2
            op.reset(scene, mapping, scene.device["rate"], ticks, controller, np.random.default_rng(seed), start=start)
            dev.attach(op)
        return dev
    if spec == "forcedimension":
        return ForceDimensionDevice.for_scene(scene, allow_no_watchdog=allow_no_watchdog)
    if spec.startswith("replay:"):
        return ReplayDevice(spec[len("replay:") :], max_force=scene.device["max_force"])
    raise ValueError(f"unknown device {spec!r}; expected sim, forcedimension or replay:LOG")


def serve(
    *,
    scene_path=None,
    host: str = "127.0.0.1",
    port: int = 8765,
    out="dsguide-app",
    trials: int = 3,
    seed: int = 0,
    device: str = "sim",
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
        Interface to bind (default 127.0.0.1: this machine only; ``0.0.0.0`` exposes the app
        to the network, without authentication).
    port : int
        TCP port (0: any free port).
    out : str or Path
        Output folder (checked writable first).
    trials : int
        Main trials per condition in study mode.
    seed : int
        The study's seed (the counterbalanced orders of the conditions).
    device : {"sim", "forcedimension"}
        Who the person holds: the simulated master through the mouse (default), or a Force
        Dimension device, in the native real-time loop (the page shows what the hand does).
    on_ready : callable, optional
        Called with the page's URL once the server listens.
    progress : Progress, optional
        Stages on stderr (default: silent).
    """
    from .app import require_app

    require_app()  # before the modules that need it: a missing extra says what to install
    from .app.server import serve as run_server
    from .app.session import AppSession

    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise ValueError(f"port must be an integer in [0, 65535], got {port!r}")
    if not (isinstance(trials, int) and trials >= 1):
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    scene = load_scene(scene_path)
    out = check_writable_dir(out)
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:  # a clear error before the long work
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will (a closed port in TIME_WAIT is free)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror or exc}; choose another --port or --host") from exc
    progress = progress or Progress(0, quiet=True)
    progress.total = 1
    with progress.stage("learning the scene's demonstration"), single_blas_thread():
        session = AppSession(scene, out, scene_path=scene_path, study_trials=trials, seed=seed, device=device)
    run_server(session, host=host, port=port, on_ready=on_ready)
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
    """Run the live loop: a device (simulated, Force Dimension, a replayed log), a controller, the scene.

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
        ``sim`` (the simulated master, held by ``operator``), ``forcedimension`` or ``replay:LOG``.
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
    from .devices import DeviceError, run_live, run_loop, run_native
    from .rt import native_ready

    if operator not in ("novice", "expert", "none"):
        raise ValueError(f"unknown operator {operator!r}; expected novice, expert or none")
    if controller not in TELEOP_CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; expected one of {list(TELEOP_CONTROLLERS)}")
    scene = load_scene(scene_path)
    factory = _robot_factory(robot, scene)  # an unknown robot or an unreachable start fails here
    log_dir = check_writable_dir(log_dir)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    with progress.stage("model and controller"), single_blas_thread():
        demos = [expert_demonstration(scene)] if scene_path else None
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
            result = run_loop(ctrl, dev, seconds=seconds, scene=scene, on_status=status, follower=follower)
        rate_hz, max_force = dev.rate_hz, dev.max_force
    log = result.log
    log.meta.update(scene=scene.name, device_spec=device, robot_spec=robot)
    stem = f"teleop-{controller}-{time.strftime('%Y%m%d-%H%M%S')}"
    path = log_dir / f"{stem}.csv"
    k = 1
    while path.exists():  # never replace an earlier session's log
        k += 1
        path = log_dir / f"{stem}-{k}.csv"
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
    from .export import TOPICS, export_log

    log = TrialLog.load(log_path)
    log_path = Path(log_path)
    out = Path(out) if out else log_path.with_suffix(".mcap" if fmt == "mcap" else "")
    if fmt == "rosbag2" and out == log_path.with_suffix(""):
        out = log_path.with_name(log_path.stem + "_rosbag2")
    path = export_log(log, out, fmt, axes=axes.split(",") if isinstance(axes, str) else axes)
    rows = [("messages", f"{len(log)} rows x {len(TOPICS) - 1} topics + meta"), ("topics", ", ".join(TOPICS))]
    return JobResult([path], rows, {"rows": len(log), "format": fmt})


def metrics(
    logdir,
    out,
    *,
    scene_path=None,
    condition: str | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> JobResult:
    """Per-trial metrics (SPEC 14) of every ``*.csv`` trial log in ``logdir``, written to ``out`` atomically.

    The subject, condition and trial come from each log's ``# meta:`` line; a log without
    a condition takes it from its controller, or from ``condition``; a log without a
    subject gets :data:`DEFAULT_SUBJECT`, and one without a trial number its position in
    the folder (the notes say how many). With ``scene_path`` every log is scored against
    that scene's boxes, goal and time limit; otherwise the log's own outcome is used.
    Every log is read before anything is written: a bad log leaves no partial table.

    Parameters
    ----------
    logdir : str or Path
        Folder of trial logs.
    out : str or Path
        Output CSV; never replaced unless ``overwrite``.
    scene_path : str or Path, optional
    condition : str, optional
        For logs that name none.
    overwrite : bool
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    """
    logdir = Path(logdir)
    if not logdir.is_dir():
        raise ValueError(f"{logdir}: not a folder of trial logs")
    files = sorted(logdir.glob("*.csv"))
    if not files:
        raise ValueError(f"{logdir}: no trial logs (*.csv)")
    out = Path(out)
    if out.resolve().parent == logdir.resolve() and out.suffix == ".csv":
        raise ValueError(f"{out}: the output would be read as a trial log next time; write it outside {logdir}")
    check_new_output(out, overwrite)
    scene = Scene.load(scene_path) if scene_path else None
    progress = progress or Progress(0, quiet=True)
    progress.total = 1
    defaults_used = {"subject": 0, "trial": 0, "condition": 0}
    rows = []
    with progress.stage(f"scoring {len(files)} trial logs" + (f" against {scene_path}" if scene_path else "")):
        for i, f in enumerate(files, start=1):
            log = TrialLog.load(f)
            try:
                m = trial_metrics(log, scene=scene)
            except ValueError as exc:
                raise ValueError(f"{f}: {exc}") from exc
            meta = log.meta
            cond = meta.get("condition") or CONTROLLER_CONDITIONS.get(meta.get("controller", "")) or condition
            if cond is None:
                raise ValueError(f"{f}: no condition in the '# meta:' line and no known controller; pass --condition")
            if "condition" not in meta:
                defaults_used["condition"] += 1
            for key in ("subject", "trial"):
                if key not in meta:
                    defaults_used[key] += 1
            rows.append(
                {
                    "subject": meta.get("subject", DEFAULT_SUBJECT),
                    "condition": cond,
                    "trial": meta.get("trial", i),
                    "file": f.name,
                    **m,
                    "success": int(m["success"]),
                }
            )
            progress.update(i, len(files), "logs")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(METRICS_COLUMNS)
    for row in rows:
        w.writerow(["" if isinstance(row[c], float) and not math.isfinite(row[c]) else row[c] for c in METRICS_COLUMNS])
    atomic_write_text(out, buf.getvalue())
    notes = []
    if defaults_used["subject"]:
        notes.append(f"{defaults_used['subject']} log(s) name no subject: given subject {DEFAULT_SUBJECT!r}")
    if defaults_used["trial"]:
        notes.append(f"{defaults_used['trial']} log(s) have no trial number: numbered by their position in the folder")
    if defaults_used["condition"]:
        notes.append(f"{defaults_used['condition']} log(s) name no condition: taken from the controller or --condition")
    n_ok = sum(r["success"] for r in rows)
    summary = {"n_logs": len(rows), "n_success": n_ok, "scored_against": scene.source if scene else "the logs' outcomes"}
    return JobResult([out], [("trial logs", len(rows)), ("successful", n_ok)], summary, notes)


def analyze(
    trials_path,
    out,
    *,
    questionnaires=None,
    preferences=None,
    failed_time: str = "longest",
    progress: Progress | None = None,
    overwrite: bool = False,
) -> JobResult:
    """The paper's statistics (SPEC 14) on tidy CSV tables: ``stats.json``, ``study.png``, ``report.html``.

    Parameters
    ----------
    trials_path : str or Path
        The trials table.
    out : str or Path
        Output folder.
    questionnaires, preferences : str or Path, optional
        The questionnaire and preference tables.
    failed_time : {"longest", "successful"}
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    """
    _use_agg()
    out = check_new_outputs(check_writable_dir(out), ("stats.json", "report.html"), overwrite)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    with progress.stage("reading the tables and testing (normality, omnibus, post hoc)"):
        stats = analyze_tables(trials_path, questionnaires, preferences, failed_time_rule=failed_time)
    with progress.stage("writing stats.json, the figure and the report"):
        atomic_write_json(out / "stats.json", stats)
        report, rows = _stats_report(
            stats, out, "dsguide analyze", f"{stats['n_subjects']} subjects, {stats['n_trials']} trials from {trials_path}."
        )
    return JobResult([out / "stats.json", report], rows, stats)


def lasa(out, *, shapes=None, methods=None, resume: bool = False, progress: Progress | None = None) -> JobResult:
    """The LASA handwriting benchmark (``docs/lasa.md``); results per shape are kept, so a run can resume.

    Parameters
    ----------
    out : str or Path
        Output folder.
    shapes, methods : list of str, optional
        Default: every single-pattern shape and every method.
    resume : bool
        Keep the shapes already finished in ``out``.
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    """
    _use_agg()
    lasa_directory()  # a clear message when the extra is missing
    shapes = list(shapes) if shapes else list(SHAPES)
    methods = list(methods) if methods else list(METHODS)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; expected some of {list(METHODS)}")
    bad = [s for s in shapes if s not in SHAPES]
    if bad:
        raise ValueError(f"unknown shape(s) {bad}; expected some of {list(SHAPES)}")
    out = check_writable_dir(out)
    progress = progress or Progress(0, quiet=True)
    progress.total = 1
    with progress.stage(f"{len(shapes)} shapes x {len(methods)} methods"), single_blas_thread():
        results = run_benchmark(
            shapes, methods, out, resume=resume, progress=lambda k, n, shape: progress.update(k, n, f"shapes ({shape})")
        )
    table = (out / "results.md").read_text()
    return JobResult([out / "results.md", out / "results.json"], [], {"results": results, "table": table})
