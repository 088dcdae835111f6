"""The demo's and the guidance job's summaries, report rows and figures (2-D and 3-D)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

from .. import plot
from ..control import VSDS, Tunnel
from ..demos import Demonstration
from ..ds import ModulatedDS, converges, integrate
from ..learning import LearnResult
from ..scene import Scene
from ..teleop.trial import release
from ._common import GRID_CHUNK, GRID_POINTS, RELEASE_OFFSET, RELEASE_SECONDS, REPRODUCTION_DT, TUNNEL_THRESHOLDS, _save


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
