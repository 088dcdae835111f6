"""``dsguide demo``, ``dsguide guidance`` and ``dsguide learn``: learn, guide, the scenarios, the report."""

from __future__ import annotations

import time

import numpy as np

from .._progress import Progress
from .._threads import single_blas_thread
from .._version import __version__
from ..control import VSDS
from ..demos import load_demonstrations
from ..ds import LinearDS
from ..errors import UserError
from ..io import atomic_write_json, check_new_outputs, check_writable_dir
from ..learning import DEFAULT_N_POINTS, learn
from ..report import write_report
from ..teleop.scenarios import run_scenarios
from ._common import JobResult, _expert_demonstrations, _robot_factory, _robot_summary, _start_figures, _use_agg
from .figures import (
    _figures_3d,
    _guidance_figures,
    _guidance_rows,
    _motion_figures,
    _motion_rows,
    _scenario_figures,
    _scenario_rows,
    guidance_summary,
    motion_summary,
)


def _learn_stage(demos, attractor, n_points, optimize, progress: Progress, bounds):
    with progress.stage("learning the reshaped DS (SPEC 2-4)"):
        result = learn(demos, attractor=attractor, n_points=n_points, optimize=optimize)
    with progress.stage("checking reproduction and convergence"):
        summary = motion_summary(result.model, result.demos, bounds, progress=progress)
        summary["fit_time_s"] = result.fit_time_s
    return result, summary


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
        demos = _expert_demonstrations(scene, progress, factory)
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
        demos = _expert_demonstrations(scene, progress)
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
        raise UserError(f"all demonstrations must have the same dimension, got {sorted(dims)}")
    if attractor is not None:
        attractor = np.asarray(attractor, dtype=float)
        if attractor.size != demos[0].dim:
            raise UserError(f"the attractor has {attractor.size} values, the demonstrations have dimension {demos[0].dim}")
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
