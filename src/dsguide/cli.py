"""The ``dsguide`` command line.

``dsguide demo``
    The main job on the paper's task (or ``--scene``): learn the reshaped DS, build the VSDS
    guidance, run the paper's scenarios; write the figures, trial logs, ``metrics.json``
    and ``report.html``.
``dsguide guidance``
    The VSDS guidance figures of the default task (streamlines, stiffness, tunnel).
``dsguide learn``
    Learn from your own demonstration files (CSV/NPZ, see :mod:`dsguide.demos`) and
    write the figures and a JSON summary.
``dsguide study`` / ``dsguide metrics`` / ``dsguide analyze``
    The user study with simulated participants; metrics from trial logs; the paper's
    statistics on tidy CSVs (``docs/study.md``).
``dsguide lasa``
    The LASA handwriting benchmark (``docs/lasa.md``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import __version__, task
from ._progress import Progress
from .demos import load_demonstrations

__all__ = ["main"]

DEFAULT_OUT = "dsguide-out"


def _use_agg() -> None:
    import matplotlib

    matplotlib.use("Agg")


def _save(figures: list, obj, path: Path, caption: str, dpi: int = 150) -> None:
    """Save a figure (or the figure of an Axes), close it, and record ``(file name, caption)`` for the report."""
    import matplotlib.pyplot as plt

    fig = obj if isinstance(obj, plt.Figure) else obj.figure
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    figures.append((path.name, caption))


def _write_motion_figures(result, out: Path, bounds, boxes, starts) -> list[tuple[str, str]]:
    from . import plot

    model, demos = result.model, result.demos
    figures = []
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


GUIDANCE_STARTS = ((0.0, 0.45), (0.15, 0.25))
"""Extra starts whose paths the stiffness-ellipse figure shows beside the demonstration's (remote, m)."""
TUNNEL_THRESHOLDS = (0.3, 0.7)
"""The wide and the narrow tunnel of the tunnel figure (the ends of eq. 13's range)."""


def _guidance(model, demos, out: Path, bounds, boxes, start):
    """Build the VSDS of the default start, write the four guidance figures, return (figures, summary)."""
    import time

    import matplotlib.pyplot as plt

    from . import plot
    from .control import VSDS, WorkspaceMapping
    from .workflow import guidance_summary

    mapping = WorkspaceMapping(x_r0=start, x_m0=np.zeros(model.dim))
    t0 = time.perf_counter()
    vsds = VSDS(model, start, mapping)
    build = time.perf_counter() - t0
    summary = guidance_summary(vsds, build)
    figures = []
    ax = plot.plot_vsds_streamlines(vsds, bounds, boxes=boxes)
    _save(
        figures,
        ax,
        out / "vsds_streamlines.png",
        "VSDS stiffness-force streamlines: symmetric attraction to the reference path (blue) "
        "with its equidistant local attractors (red) (paper Fig. 2, right).",
    )
    ax = plot.plot_stiffness_profile(vsds.profile)
    _save(
        figures,
        ax,
        out / "stiffness_profile.png",
        "Perpendicular stiffness against GP variance, eq. 12: 1800 N/m where the model is certain, "
        "400 N/m where it is not (paper Fig. 3, left).",
    )
    paths = [vsds] + [VSDS(model, np.array(s), mapping) for s in GUIDANCE_STARTS]
    labels = ["demonstration start"] + [f"start ({s[0]:.2f}, {s[1]:.2f})" for s in GUIDANCE_STARTS]
    ax = plot.plot_stiffness_ellipses(paths, bounds, demos, boxes=boxes, labels=labels)
    _save(
        figures,
        ax,
        out / "stiffness_ellipses.png",
        "Stiffness ellipses along paths from three starts (wide = stiff): stiff on the demonstration, "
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
        dpi=150,
    )
    return figures, summary


def _summary_rows(summary: dict, fit_time: float) -> list[tuple[str, object]]:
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


def _run_learning(args, demos, attractor, bounds, boxes, starts, progress: Progress):
    """Learn, check and (for 2-D, ``bounds`` given) draw; ``starts=None``: the demonstrations' starts."""
    from .workflow import learn, motion_summary

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with progress.stage("learning the reshaped DS (SPEC 2-4)"):
        result = learn(demos, attractor=attractor, n_points=args.n_points, optimize=getattr(args, "optimize", False))
    with progress.stage("checking reproduction and convergence"):
        summary = motion_summary(result.model, result.demos, bounds or task.WORKSPACE)
        summary["fit_time_s"] = result.fit_time_s
    figures = []
    if bounds is not None:
        with progress.stage("drawing figures"):
            if starts is None:
                starts = np.array([d.positions[0] for d in result.demos])
            figures = _write_motion_figures(result, out, bounds, boxes, starts)
    return out, result, summary, figures


def _print_table(rows) -> None:
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        v = f"{v:.4g}" if isinstance(v, float) else v
        print(f"  {k:<{width}}  {v}")


def _guidance_rows(g: dict) -> list[tuple[str, object]]:
    return [
        ("VSDS attractors N (path length [m])", f"{g['n_attractors']} ({g['path_length_m']:.3f})"),
        ("k_perp range [N/m]", f"{g['k_perp_min_N_m']:.0f} .. {g['k_perp_max_N_m']:.0f}"),
        ("tunnel threshold (mean variance)", f"{g['tunnel_threshold']:.3f} ({g['mean_variance']:.3f})"),
        ("VSDS build time [s]", g["build_time_s"]),
        ("released master: rest distance to goal [m]", g["release_rest_distance_to_goal_m"]),
    ]


def _scenario_figures(results: dict, scene, out: Path) -> list[tuple[str, str]]:
    import matplotlib.pyplot as plt

    from . import plot

    figures = []
    normal = [k for k in ("normal", "normal_second") if k in results]
    if normal:
        fig, axs = plt.subplots(1, len(normal), figsize=(5.6 * len(normal), 4.3), constrained_layout=True, squeeze=False)
        for ax, key in zip(axs[0], normal, strict=True):
            r = results[key]
            plot.plot_execution(
                r.trials["trial"],
                r.controllers["vsds"],
                scene,
                ax=ax,
                title=f"{key.replace('_', ' ')}: start {r.summary['start']}",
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
        fig, axs = plt.subplots(1, 3, figsize=(16, 4.3), constrained_layout=True)
        plot.plot_execution(r.trials["before"], r.controllers["before"], sc, ax=axs[0], title=f"{label}: before refinement")
        plot.plot_execution(r.trials["escape"], r.controllers["before"], sc, ax=axs[1], title=f"{label}: escaping and teaching")
        if "after" in r.trials:
            plot.plot_execution(r.trials["after"], r.controllers["after"], sc, ax=axs[2], title=f"{label}: after refinement")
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


def _scenario_rows(metrics: dict) -> list[tuple[str, object]]:
    rows = []
    for key in ("normal", "normal_second"):
        if key in metrics:
            m = metrics[key]
            rows.append((f"{key}: success (time [s])", f"{m['success']} ({m['time_s']:.2f})"))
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


def cmd_demo(args) -> int:
    _use_agg()
    from .report import write_report
    from .teleop.scene import Scene, default_scene
    from .workflow import expert_demonstration, run_scenarios

    scene = Scene.load(args.scene) if args.scene else default_scene()
    if scene.dim != 2:
        raise ValueError(f"{scene.source}: dsguide demo draws 2-D figures; this scene is {scene.dim}-D")
    progress = Progress(9 if args.scene else 8, quiet=args.quiet)
    boxes = scene.box_extents()
    demos = None
    if args.scene:
        with progress.stage("the simulated expert demonstrates the scene's waypoints"):
            demos = [expert_demonstration(scene)]
    starts = np.array(list(scene.starts.values()))
    out, result, summary, figures = _run_learning(args, demos, scene.goal, scene.plot_bounds, boxes, starts, progress)
    with progress.stage("building VSDS guidance and its figures (SPEC 5-8)"):
        g_figures, g_summary = _guidance(result.model, result.demos, out, scene.plot_bounds, boxes, scene.starts["default"])
    scen_metrics, scen_results = run_scenarios(scene, result.model, progress)
    with progress.stage("writing logs, figures, metrics and report"):
        logs = out / "logs"
        logs.mkdir(exist_ok=True)
        for key, res in scen_results.items():
            for name, trial in res.trials.items():
                trial.log.save(logs / f"{key}_{name}.csv")
        s_figures = _scenario_figures(scen_results, scene, out)
        metrics = {
            "dsguide_version": __version__,
            "scene": scene.name,
            "motion": summary,
            "guidance": g_summary,
            "scenarios": scen_metrics,
        }
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        rows, g_rows, s_rows = _summary_rows(summary, result.fit_time_s), _guidance_rows(g_summary), _scenario_rows(scen_metrics)
        write_report(
            out / "report.html",
            f"dsguide demo: {scene.name}",
            [
                {
                    "heading": "Motion generation (SPEC 1-5)",
                    "text": "A linear DS f_o = -0.4 (x - x*) reshaped by GP regression of rotation angle and speed "
                    "scaling, learned from the expert's demonstration.",
                    "table": rows,
                    "figures": figures,
                },
                {
                    "heading": "Haptic guidance: VSDS (SPEC 5-8)",
                    "text": "Springs toward equidistant attractors along the integral curve from the default start, "
                    "blended by Gaussian kernels, mapped to the master with beta = 1/3; the perpendicular stiffness "
                    "follows the GP variance and the tunnel threshold the mean variance along the path.",
                    "table": g_rows,
                    "figures": g_figures,
                },
                {
                    "heading": "Teleoperation scenarios (SPEC 9, 11, 13; paper section 3.1-3.2)",
                    "text": "Simulated operators on a simulated 0.3 kg master at 1 kHz; the robot follows ideally. Outcomes "
                    "emerge from the simulation. Trial logs are in logs/ (CSV, columns in docs/scenes.md).",
                    "table": s_rows,
                    "figures": s_figures,
                },
            ],
        )
    print(f"dsguide demo: wrote {out / 'report.html'} and {out / 'metrics.json'} in {progress.elapsed:.1f} s")
    _print_table(rows + g_rows + s_rows)
    return 0


def cmd_guidance(args) -> int:
    _use_agg()
    from .workflow import learn

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress(2, quiet=args.quiet)
    with progress.stage("learning the reshaped DS"):
        result = learn()
    with progress.stage("building VSDS guidance and its figures"):
        _, summary = _guidance(result.model, result.demos, out, task.WORKSPACE, task.BOXES, task.DEFAULT_START)
    (out / "guidance.json").write_text(json.dumps(summary, indent=2))
    print(f"dsguide guidance: wrote the figures and guidance.json to {out}")
    _print_table(_guidance_rows(summary))
    return 0


def cmd_learn(args) -> int:
    _use_agg()
    demos = load_demonstrations(args.demos)
    dims = {d.dim for d in demos}
    if len(dims) != 1:
        raise ValueError(f"all demonstrations must have the same dimension, got {sorted(dims)}")
    attractor = np.array(args.attractor, dtype=float) if args.attractor else None
    if attractor is not None and attractor.size != demos[0].dim:
        raise ValueError(f"--attractor has {attractor.size} values, the demonstrations have dimension {demos[0].dim}")
    allpos = np.concatenate([d.positions for d in demos])
    lo, hi = allpos.min(axis=0), allpos.max(axis=0)
    pad = 0.15 * (hi - lo).max()
    bounds = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad) if demos[0].dim == 2 else None
    progress = Progress(3 if bounds else 2, quiet=args.quiet)
    out, result, summary, _ = _run_learning(args, demos, attractor, bounds, None, None, progress)
    (out / "learn.json").write_text(json.dumps(summary, indent=2))
    print(f"dsguide learn: wrote {out}")
    _print_table(_summary_rows(summary, result.fit_time_s))
    return 0


def _stats_report(stats: dict, out: Path, title: str, intro: str) -> None:
    from .report import write_report
    from .study.figures import plot_study

    plot_study(stats, out / "study.png")
    conds = stats["conditions"]
    rows = [
        (
            "success rate [%] (share of trials)",
            "  ".join(f"{c} {100 * stats['success_rate'][c]['share_of_trials']:.0f}" for c in conds),
        )
    ]
    groups = list(stats["metrics"].items()) + list(stats.get("questionnaires", {}).items())
    for name, r in groups:
        cells = "  ".join(f"{c} {r['means'][c]:.3g} ({r['sds'][c]:.2g})" for c in r["conditions"])
        test = f"{r['test']} p={r['p']:.3g}{r.get('mark', '')}" if r.get("test") else r.get("reason", "")
        rows.append((f"{name}: mean (SD); {test}", cells))
    if "preferences" in stats:
        rows.append(("preferred", "  ".join(f"{c} {100 * v:.0f}%" for c, v in stats["preferences"].items())))
    write_report(
        out / "report.html",
        title,
        [
            {
                "heading": "Results (paper Fig. 7)",
                "text": intro,
                "table": rows,
                "figures": [
                    ("study.png", "Means with standard deviations; brackets: Bonferroni post hoc, ** p<0.01, * p<0.05, + p<0.1.")
                ],
            }
        ],
    )
    _print_table(rows)


def cmd_study(args) -> int:
    _use_agg()
    import time

    from .study.protocol import Population, eta, run_study, schedule
    from .study.stats import analyze

    out = Path(args.out)
    population = Population.load(args.operators) if args.operators else Population()
    total = len(schedule(args.subjects, args.trials, args.seed))
    t0 = time.perf_counter()
    first = [None]

    tty = sys.stderr.isatty()

    def progress(done, n):
        if first[0] is None:
            first[0] = done - 1
        if args.quiet:
            return
        if tty:
            print(f"\r[study] {eta(t0, done, n, first[0])}   ", end="", file=sys.stderr, flush=True)
        elif done == n or done % max(1, n // 10) == 0:  # a log file gets a line every 10 %
            print(f"[study] {eta(t0, done, n, first[0])}", file=sys.stderr, flush=True)

    path = run_study(
        out,
        subjects=args.subjects,
        trials=args.trials,
        seed=args.seed,
        scene_path=args.scene,
        population=population,
        jobs=args.jobs,
        resume=args.resume,
        progress=progress,
    )
    if not args.quiet and tty:
        print(file=sys.stderr)
    stats = analyze(path, failed_time_rule=args.failed_time)
    stats["protocol"] = {
        "subjects": args.subjects,
        "trials_per_condition": args.trials,
        "seed": args.seed,
        "total_trials": total,
        "familiarisation_per_condition": 1,
        "wall_time_s": time.perf_counter() - t0,
    }
    (out / "stats.json").write_text(json.dumps(stats, indent=2))
    _stats_report(
        stats,
        out,
        "dsguide study: simulated participants",
        f"{args.subjects} simulated novices, {args.trials} trials per condition after one familiarisation trial each; "
        "VS with the tunnel off and the same constant stiffness as OL. Failed trials' times: "
        f"{args.failed_time} rule.",
    )
    print(f"dsguide study: wrote {path}, {out / 'stats.json'} and {out / 'report.html'}")
    return 0


CONTROLLER_CONDITIONS = {"VSDS": "VS", "EnergyTank": "VS", "FlowController": "FL", "ImpedanceController": "OL", "FreeMode": "FR"}
"""Study condition of a log whose ``# meta:`` has no ``condition`` (by its controller)."""


def cmd_metrics(args) -> int:
    import csv

    from .teleop.metrics import trial_metrics
    from .teleop.trial import TrialLog

    logdir = Path(args.logdir)
    files = sorted(logdir.glob("*.csv"))
    if not files:
        raise ValueError(f"{logdir}: no trial logs (*.csv)")
    out = Path(args.out)
    cols = [
        "subject",
        "condition",
        "trial",
        "success",
        "time_s",
        "jerk",
        "log_dimensionless_jerk",
        "effort",
        "opposition",
        "file",
    ]
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i, f in enumerate(files, start=1):
            log = TrialLog.load(f)
            m = trial_metrics(log)
            meta = log.meta
            row = {
                "subject": meta.get("subject", "1"),
                "condition": meta.get(
                    "condition", CONTROLLER_CONDITIONS.get(meta.get("controller", ""), meta.get("controller", ""))
                ),
                "trial": meta.get("trial", i),
                "file": f.name,
                **m,
                "success": int(m["success"]),
            }
            w.writerow(["" if isinstance(row[c], float) and not np.isfinite(row[c]) else row[c] for c in cols])
    print(f"dsguide metrics: {len(files)} trials -> {out}")
    return 0


def cmd_analyze(args) -> int:
    _use_agg()
    from .study.stats import analyze

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stats = analyze(args.trials, args.questionnaires, args.preferences, failed_time_rule=args.failed_time)
    (out / "stats.json").write_text(json.dumps(stats, indent=2))
    _stats_report(
        stats, out, "dsguide analyze", f"{stats['n_subjects']} subjects, {stats['n_trials']} trials from {args.trials}."
    )
    print(f"dsguide analyze: wrote {out / 'stats.json'} and {out / 'report.html'}")
    return 0


def cmd_lasa(args) -> int:
    _use_agg()
    import time

    from .bench.lasa import METHODS, SHAPES, lasa_directory, run_benchmark

    lasa_directory()  # a clear message when the extra is missing
    shapes = args.shapes.split(",") if args.shapes else list(SHAPES)
    methods = args.methods.split(",") if args.methods else list(METHODS)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; expected some of {list(METHODS)}")
    t0 = time.perf_counter()

    def progress(k, n, shape):
        if not args.quiet:
            print(f"[lasa] {k}/{n} {shape} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    results = run_benchmark(shapes, methods, args.out, progress=progress)
    print((Path(args.out) / "results.md").read_text())
    print(f"dsguide lasa: {len(shapes)} shapes x {len(methods)} methods in {results['run_time_s']:.0f} s -> {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dsguide", description="Haptic shared control with learned dynamical systems.")
    parser.add_argument("--version", action="version", version=f"dsguide {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="run the main job on the paper's default task and write a report")
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task; format in docs/scenes.md)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    p.add_argument("--n-points", type=int, default=200, help="samples per demonstration after preprocessing")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("guidance", help="the VSDS guidance figures of the default task (paper Figs. 2 right, 3, 4)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_guidance)

    p = sub.add_parser("study", help="the paper's user study with simulated participants (trials.csv, stats.json, report)")
    p.add_argument("--subjects", type=int, default=12, help="participants (default 12)")
    p.add_argument("--trials", type=int, default=3, help="trials per condition after the familiarisation trial (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the population, the orders and the trials")
    p.add_argument("--scene", help="a scene TOML file (default: the paper's task)")
    p.add_argument("--operators", help="a TOML file with the participant population ([population] name = {mean, cv})")
    p.add_argument("--jobs", type=int, default=1, help="parallel processes")
    p.add_argument("--resume", action="store_true", help="continue an interrupted study in --out")
    p.add_argument("--failed-time", choices=["longest", "successful"], default="longest", help="time of failed trials (SPEC 14)")
    p.add_argument("--out", default="dsguide-study", help="output folder (default: dsguide-study/)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("metrics", help="per-trial metrics (SPEC 14) from a folder of trial logs")
    p.add_argument("logdir", help="folder of trial log CSVs (docs/scenes.md)")
    p.add_argument("--out", default="trials.csv", help="output CSV (default trials.csv)")
    p.set_defaults(func=cmd_metrics)

    p = sub.add_parser("analyze", help="the paper's statistics on tidy trials / questionnaires / preferences CSVs")
    p.add_argument("trials", help="trials CSV: subject, condition, trial, success, metric columns")
    p.add_argument("--questionnaires", help="CSV: subject, condition, tlx (or sub-scales), q1, q2, q3")
    p.add_argument("--preferences", help="CSV: subject, preferred")
    p.add_argument("--failed-time", choices=["longest", "successful"], default="longest", help="time of failed trials (SPEC 14)")
    p.add_argument("--out", default="dsguide-analysis", help="output folder (default: dsguide-analysis/)")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("lasa", help="benchmark the motion generator on the LASA handwriting data (extra: dsguide[lasa])")
    p.add_argument("--shapes", help="comma-separated shapes (default: the 26 single-pattern shapes)")
    p.add_argument("--methods", help="comma-separated methods among lmds, linear, gp, gmr (default: all)")
    p.add_argument("--out", default="dsguide-lasa", help="output folder (default: dsguide-lasa/)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_lasa)

    p = sub.add_parser("learn", help="learn a reshaped DS from demonstration files (CSV/NPZ)")
    p.add_argument("demos", nargs="+", help="demonstration files or folders of them")
    p.add_argument("--attractor", nargs="+", type=float, help="global attractor (default: mean of the demonstrations' ends)")
    p.add_argument("--n-points", type=int, default=200, help="samples per demonstration after preprocessing")
    p.add_argument("--optimize", action="store_true", help="fit the GP hyperparameters by marginal likelihood")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT}/)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_learn)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``dsguide`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError, ImportError) as exc:
        print(f"dsguide {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
