"""Figures of the paper: DS and VSDS streamlines (Fig. 2), stiffness (Fig. 3), the tunnel (Fig. 4), trajectories.

All functions draw on a given Matplotlib ``Axes`` (or a new figure) and return the
``Axes``; they never call ``show``. Importing this module is cheap: Matplotlib loads on
first use.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from .control.stiffness import VarianceStiffness
from .demos import Demonstration
from .ds.integrate import integrate, velocity_grid
from .errors import UserError
from .io import atomic_write_bytes

__all__ = [
    "draw_boxes",
    "plot_escape",
    "plot_escape_trajectory",
    "plot_execution",
    "plot_execution_3d",
    "plot_stiffness_ellipses",
    "plot_stiffness_profile",
    "plot_streamlines",
    "plot_tunnel",
    "plot_variance",
    "plot_vsds_streamlines",
    "save_figure",
]

DEMO_COLOR = "tab:blue"
CURVE_COLOR = "tab:red"
BOX_COLOR = "0.55"
STREAM_COLOR = "0.35"


def _axes(ax):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=(6.0, 4.5), constrained_layout=True)
    return ax


def _require_2d(ds, who: str) -> None:
    if getattr(ds, "dim", 2) != 2:
        raise UserError(f"{who}: this figure is drawn for 2-D systems; got dimension {ds.dim}")


def draw_boxes(ax, boxes: Mapping[str, tuple] | None, color: str = BOX_COLOR):
    """Draw axis-aligned boxes ``{name: ((xmin, xmax), (ymin, ymax))}`` as filled rectangles."""
    from matplotlib.patches import Rectangle

    for (x0, x1), (y0, y1) in (boxes or {}).values():
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=color, edgecolor="none", alpha=0.6, zorder=1))
    return ax


def _legend(ax, fontsize: int = 8) -> None:
    """The legend below the axes, where it hides no data (curve starts, the tunnel-exit mark)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ncol = min(3, len(handles))
        ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=ncol, fontsize=fontsize, frameon=False)


def _finish(ax, bounds, attractor, labels=("$x_y$ [m]", "$x_z$ [m]")):
    if attractor is not None:
        ax.scatter(
            [attractor[0]],
            [attractor[1]],
            marker="D",
            s=70,
            facecolor="white",
            edgecolor="black",
            linewidth=1.5,
            zorder=6,
            label="attractor $x^*$",
        )
    ax.set_xlim(bounds[0], bounds[1])
    ax.set_ylim(bounds[2], bounds[3])
    ax.set_aspect("equal")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])


def plot_streamlines(
    ds,
    bounds,
    demos: Iterable[Demonstration] | Demonstration | None = None,
    *,
    starts=None,
    boxes: Mapping[str, tuple] | None = None,
    resolution: int = 80,
    ax=None,
    title: str | None = "Reshaped DS $f_r$",
):
    """Streamlines of a 2-D DS with the demonstrations and the attractor (paper Fig. 2, left).

    Parameters
    ----------
    ds : callable
        Batch-capable 2-D DS (e.g. :class:`~dsguide.ModulatedDS`).
    bounds : (xmin, xmax, ymin, ymax)
        Plot extent [m].
    demos : Demonstration or iterable, optional
        Drawn as blue points.
    starts : array_like, shape (k, 2), optional
        Integral curves from these starts are drawn in red.
    boxes : mapping, optional
        Scene boxes to draw (e.g. :data:`dsguide.task.BOXES`).
    resolution : int
        Grid points per axis for the streamlines.
    """
    _require_2d(ds, "plot_streamlines")
    ax = _axes(ax)
    draw_boxes(ax, boxes)
    xs, ys, U, V = velocity_grid(ds, bounds, resolution)
    ax.streamplot(xs, ys, U, V, color=STREAM_COLOR, density=1.4, linewidth=0.7, arrowsize=0.8, zorder=2)
    if demos is not None:
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        for i, d in enumerate(demos):
            ax.plot(
                d.positions[:, 0],
                d.positions[:, 1],
                ".",
                color=DEMO_COLOR,
                ms=3,
                zorder=4,
                label="demonstration" if i == 0 else None,
            )
    if starts is not None:
        for i, x0 in enumerate(np.atleast_2d(starts)):
            curve = integrate(ds, x0, method="rk4", dt=0.01)
            ax.plot(curve[:, 0], curve[:, 1], "-", color=CURVE_COLOR, lw=2, zorder=5, label="integral curve" if i == 0 else None)
    _finish(ax, bounds, getattr(ds, "attractor", None))
    if title:
        ax.set_title(title)
    _legend(ax)
    return ax


def plot_variance(
    ds,
    bounds,
    demos: Iterable[Demonstration] | Demonstration | None = None,
    *,
    boxes: Mapping[str, tuple] | None = None,
    resolution: int = 150,
    ax=None,
    title: str | None = r"GP predictive variance $\sigma^2$",
):
    """The GP predictive variance of a :class:`~dsguide.ModulatedDS` as a colour map (SPEC 4).

    Low variance (dark) marks where the model is confident: near the demonstrations.
    """
    _require_2d(ds, "plot_variance")
    ax = _axes(ax)
    xs = np.linspace(bounds[0], bounds[1], resolution)
    ys = np.linspace(bounds[2], bounds[3], resolution)
    gx, gy = np.meshgrid(xs, ys)
    var = np.asarray(ds.variance(np.column_stack([gx.ravel(), gy.ravel()]))).reshape(gx.shape)
    sf = getattr(getattr(ds, "gp", None), "sf", float(var.max()) or 1.0)
    mesh = ax.pcolormesh(xs, ys, var, cmap="viridis", vmin=0.0, vmax=sf, shading="auto", zorder=0)
    ax.figure.colorbar(mesh, ax=ax, label=r"$\sigma^2$", shrink=0.85)
    if boxes:
        from matplotlib.patches import Rectangle

        for (x0, x1), (y0, y1) in boxes.values():
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="none", edgecolor="white", lw=1.0, zorder=3))
    if demos is not None:
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        for d in demos:
            ax.plot(d.positions[:, 0], d.positions[:, 1], "-", color="white", lw=1.0, zorder=4)
    _finish(ax, bounds, getattr(ds, "attractor", None))
    if title:
        ax.set_title(title)
    return ax


def save_figure(obj, path, dpi: int = 150):
    """Save a figure (or the figure of an Axes) to ``path`` as PNG, atomically, and close it.

    Parameters
    ----------
    obj : matplotlib Figure or Axes
    path : str or Path
    dpi : int

    Returns
    -------
    Path
    """
    import io

    import matplotlib.pyplot as plt

    fig = obj if isinstance(obj, plt.Figure) else obj.figure
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------- guidance figures
ATTRACTOR_COLOR = "tab:red"
PATH_COLORS = ("tab:green", "tab:blue", "tab:red", "tab:purple", "tab:orange")


def _remote_grid(bounds, resolution):
    xs = np.linspace(bounds[0], bounds[1], resolution)
    ys = np.linspace(bounds[2], bounds[3], resolution)
    gx, gy = np.meshgrid(xs, ys)
    return xs, ys, np.column_stack([gx.ravel(), gy.ravel()]), gx.shape


def plot_vsds_streamlines(vsds, bounds, *, boxes=None, resolution=80, ax=None, title="VSDS force field"):
    """Streamlines of the VSDS stiffness force around its reference path (paper Fig. 2, right).

    Drawn in the remote frame: the field is evaluated at the mapped master positions
    (the mapping is a uniform scaling, so directions carry over). The reference path is
    blue, the local attractors red.
    """
    _require_2d(vsds, "plot_vsds_streamlines")
    ax = _axes(ax)
    draw_boxes(ax, boxes)
    xs, ys, G, shape = _remote_grid(bounds, resolution)
    F = vsds.spring_force(vsds.mapping.to_master(G))
    ax.streamplot(
        xs,
        ys,
        F[:, 0].reshape(shape),
        F[:, 1].reshape(shape),
        color=STREAM_COLOR,
        density=1.4,
        linewidth=0.7,
        arrowsize=0.8,
        zorder=2,
    )
    ax.plot(vsds.curve_remote[:, 0], vsds.curve_remote[:, 1], "-", color=DEMO_COLOR, lw=2, zorder=4, label="reference path")
    ax.plot(
        vsds.path_remote[1:, 0],
        vsds.path_remote[1:, 1],
        "o",
        color=ATTRACTOR_COLOR,
        ms=4,
        zorder=5,
        label=f"local attractors (N = {vsds.n_attractors})",
    )
    _finish(ax, bounds, vsds.ds.attractor)
    if title:
        ax.set_title(title)
    _legend(ax, fontsize=8)
    return ax


def plot_stiffness_profile(profile=None, *, s2_max: float = 1.0, ax=None, title="Stiffness from variance (eq. 12)"):
    """Perpendicular stiffness against GP variance (paper Fig. 3, left)."""
    profile = profile or VarianceStiffness()
    ax = _axes(ax)
    s2 = np.linspace(0.0, s2_max, 400)
    ax.plot(s2, profile(s2), color="tab:blue", lw=2)
    for s in (getattr(profile, "s2_low", None), getattr(profile, "s2_high", None)):
        if s is not None:
            ax.axvline(s, color="0.6", ls="--", lw=1)
    ax.set_xlabel(r"GP variance $\sigma^2$")
    ax.set_ylabel(r"$k_{\perp}$ [N/m]")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    return ax


def plot_stiffness_ellipses(
    controllers, bounds, demos=None, *, boxes=None, labels=None, ax=None, title="Stiffness along the paths"
):
    """Stiffness ellipses at the attractors of several VSDS paths (paper Fig. 3, right).

    Each ellipse has half-axes proportional to ``k_along`` (along the path) and
    ``k_perp`` (across it): a wide ellipse is a stiff attractor.
    """
    from matplotlib.patches import Ellipse

    ax = _axes(ax)
    draw_boxes(ax, boxes)
    if demos is not None:
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        for d in demos:
            ax.plot(d.positions[:, 0], d.positions[:, 1], ".", color="0.6", ms=2, zorder=2)
    kmax = max(float(np.max(c.k_perp)) for c in controllers)
    for j, c in enumerate(controllers):
        color = PATH_COLORS[j % len(PATH_COLORS)]
        ax.plot(
            c.curve_remote[:, 0], c.curve_remote[:, 1], "-", color=color, lw=1.2, zorder=3, label=(labels[j] if labels else None)
        )
        scale = 0.45 * c.spacing / kmax
        for p, d, kp in zip(c.path_remote[1:], c.directions, c.k_perp, strict=True):
            angle = np.degrees(np.arctan2(d[1], d[0]))
            ax.add_patch(
                Ellipse(
                    p, 2 * scale * c.k_along, 2 * scale * kp, angle=angle, facecolor=color, edgecolor=color, alpha=0.35, zorder=4
                )
            )
    _finish(ax, bounds, controllers[0].ds.attractor)
    if title:
        ax.set_title(title)
    if labels:
        _legend(ax, fontsize=8)
    return ax


def plot_tunnel(vsds, bounds, threshold=None, *, boxes=None, resolution=160, ax=None, title=None):
    """The tunnel: where VSDS attraction is active, ``omega_max >= omega_th`` (paper Fig. 4).

    The highlighted band is the tunnel; outside it the streamlines are those of the DS
    ``f_r`` (the operator moves freely there and may demonstrate a new path).
    """
    _require_2d(vsds, "plot_tunnel")
    th = vsds.threshold if threshold is None else float(threshold)
    ax = _axes(ax)
    xs, ys, G, shape = _remote_grid(bounds, resolution)
    inside = (vsds.closeness(vsds.mapping.to_master(G)) >= th).reshape(shape)
    ax.contourf(xs, ys, inside.astype(float), levels=[-0.5, 0.5, 1.5], colors=["#d9d2e9", "#ffe599"], zorder=0)
    draw_boxes(ax, boxes)
    gx, gy, U, V = velocity_grid(vsds.ds, bounds, 60)
    ax.streamplot(gx, gy, U, V, color=STREAM_COLOR, density=1.2, linewidth=0.6, arrowsize=0.7, zorder=2)
    ax.plot(vsds.curve_remote[:, 0], vsds.curve_remote[:, 1], "-", color=DEMO_COLOR, lw=2, zorder=4)
    _finish(ax, bounds, vsds.ds.attractor)
    ax.set_title(title or rf"Tunnel, $\omega_{{th}} = {th:.2f}$")
    return ax


def plot_execution(trial, vsds, scene, *, ax=None, title=None, bounds=None):
    """A trial's robot motion with the VSDS reference path and the tunnel borders (paper Figs. 5, 6a-d)."""
    ax = _axes(ax)
    bounds = bounds or scene.plot_bounds
    draw_boxes(ax, scene.box_extents())
    if vsds is not None:
        pad = 0.05 * max(bounds[1] - bounds[0], bounds[3] - bounds[2])  # beyond the axes: the border is not cut short
        wide = (bounds[0] - pad, bounds[1] + pad, bounds[2] - pad, bounds[3] + pad)
        xs, ys, G, shape = _remote_grid(wide, 180)
        close = vsds.closeness(vsds.mapping.to_master(G)).reshape(shape)
        if vsds.tunnel_enabled:
            ax.contour(xs, ys, close, levels=[vsds.threshold], colors=["tab:pink"], linestyles=":", linewidths=1.5, zorder=3)
            ax.plot([], [], ":", color="tab:pink", lw=1.5, label="tunnel border")
        ax.plot(vsds.curve_remote[:, 0], vsds.curve_remote[:, 1], ":", color="tab:red", lw=2, zorder=4, label="reference")
    xr = trial.log.xr
    ax.plot(xr[:, 0], xr[:, 1], "-", color=DEMO_COLOR, lw=2, zorder=5, label=f"robot motion ({trial.outcome})")
    if trial.escaped_at is not None:
        k = round(trial.escaped_at * trial.log.meta.get("rate_hz", 1000.0))
        ax.plot(*xr[min(k, len(xr) - 1)], "x", color="black", ms=8, mew=2, zorder=6, label="left the tunnel")
    _finish(ax, bounds, scene.goal)
    if title:
        ax.set_title(title)
    _legend(ax, fontsize=7)
    return ax


def plot_escape(trials: dict, *, ax=None, title="Escaping force"):
    """Human force magnitude until the tunnel exit, for several trials (paper Fig. 6f)."""
    ax = _axes(ax)
    for (label, trial), color in zip(trials.items(), ("tab:red", "tab:blue", "tab:green"), strict=False):
        log = trial.log
        end = (
            len(log)
            if trial.escaped_at is None
            else min(len(log), round(trial.escaped_at * log.meta.get("rate_hz", 1000.0)) + 200)
        )
        ax.plot(
            log.t[:end],
            np.linalg.norm(log.uh[:end], axis=1),
            color=color,
            lw=1.5,
            label=f"{label} (peak {trial.escape_force_peak:.1f} N)",
        )
        if trial.escaped_at is not None:
            ax.axvline(trial.escaped_at, color=color, ls="--", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$|u_h|$ [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return ax


def plot_escape_trajectory(trial, vsds, *, ax=None, title="Escaping the tunnel"):
    """Robot coordinates against time with the reference, until the tunnel exit (paper Fig. 6e)."""
    ax = _axes(ax)
    log = trial.log
    rate = log.meta.get("rate_hz", 1000.0)
    end = len(log) if trial.escaped_at is None else min(len(log), round(trial.escaped_at * rate) + 1)
    ref = vsds.curve_remote
    # the reference at each instant: the point of the reference path nearest to the robot
    xr = log.xr[:end]
    nearest = ref[np.argmin(((xr[:, None, :] - ref[None, :, :]) ** 2).sum(-1), axis=1)]
    for j, (name, color) in enumerate(zip(("y", "z"), ("tab:blue", "tab:green"), strict=True)):
        ax.plot(log.t[:end], xr[:, j], color=color, lw=2, label=f"{name} (robot)")
        ax.plot(log.t[:end], nearest[:, j], ":", color="tab:red", lw=1.5, label="nearest reference point" if j == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return ax


_VIEWS_3D = ((1, 0), (1, 2))
"""The two projections beside the perspective view: from above (axes 1, 0) and from the side (axes 1, 2)."""


def _box_edges(lo, hi):
    """The 12 edges of an axis-aligned box as pairs of corners."""
    corners = np.array(
        [[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1], lo[2] if i & 4 == 0 else hi[2]] for i in range(8)]
    )
    return [(corners[a], corners[b]) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def plot_execution_3d(scene, curves, *, fig=None, axes=None, title=None):
    """A 3-D scene and robot-frame curves in three views: perspective, from above and from the side.

    Parameters
    ----------
    scene : Scene
        A 3-D scene (its boxes are drawn as edges and shaded projections).
    curves : sequence of (ndarray (k, 3), str, dict)
        Points, legend label and Matplotlib line keywords of each curve (robot motion, reference, ...).
    fig : Figure, optional
        Drawn into (three new axes in a row) unless ``axes`` is given.
    axes : sequence of three Axes, optional
        A 3-D axes and two 2-D axes to draw on.
    title : str, optional

    Returns
    -------
    list of Axes
    """
    import matplotlib.pyplot as plt

    if scene.dim != 3:
        raise UserError(f"plot_execution_3d: the scene is {scene.dim}-D; use plot_execution")
    if axes is None:
        fig = fig or plt.figure(figsize=(15, 4.6), constrained_layout=True)
        axes = [fig.add_subplot(1, 3, 1, projection="3d"), fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)]
    ax3, *flat = axes
    names = [f"${a}$ [m]" for a in scene.axes]
    for box in scene.boxes:
        color = "tab:pink" if box.kind == "target" else ("tab:red" if box.kind == "obstacle" else BOX_COLOR)
        for a, b in _box_edges(box.lo, box.hi):
            ax3.plot(*np.column_stack([a, b]), color=color, lw=0.8, alpha=0.8)
    for (i, j), ax in zip(_VIEWS_3D, flat, strict=True):
        from matplotlib.patches import Rectangle

        for box in scene.boxes:
            color = "tab:pink" if box.kind == "target" else ("tab:red" if box.kind == "obstacle" else BOX_COLOR)
            alpha = 0.12 if box.kind == "ground" else 0.4
            ax.add_patch(
                Rectangle(
                    (box.lo[i], box.lo[j]),
                    box.hi[i] - box.lo[i],
                    box.hi[j] - box.lo[j],
                    facecolor=color,
                    alpha=alpha,
                    edgecolor="none",
                )
            )
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.set_aspect("equal")
    pts = [scene.goal[None]]
    for points, label, style in curves:
        points = np.asarray(points, dtype=float)
        pts.append(points)
        ax3.plot(points[:, 0], points[:, 1], points[:, 2], label=label, **style)
        for (i, j), ax in zip(_VIEWS_3D, flat, strict=True):
            ax.plot(points[:, i], points[:, j], **style)
    ax3.scatter(*scene.goal, marker="D", s=40, color="black", label="goal")
    for (i, j), ax in zip(_VIEWS_3D, flat, strict=True):
        ax.scatter([scene.goal[i]], [scene.goal[j]], marker="D", s=40, facecolor="white", edgecolor="black", zorder=6)
    P = np.vstack(pts)
    lo, hi = P.min(0) - 0.05, P.max(0) + 0.05
    for (i, j), ax in zip(_VIEWS_3D, flat, strict=True):
        ax.set_xlim(lo[i], hi[i])
        ax.set_ylim(min(lo[j], 0.0) if j == 2 else lo[j], hi[j])
    for ax in flat:
        ax.set_anchor("N")
    ax3.set_xlabel(names[0])
    ax3.set_ylabel(names[1])
    ax3.set_zlabel(names[2])
    ax3.set_box_aspect(np.maximum(hi - lo, 0.05))
    ax3.view_init(elev=20, azim=-150)  # from behind the robot's base, a little to the side
    from matplotlib.ticker import MaxNLocator

    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(3))
    flat[0].set_title("from above")
    flat[1].set_title("from the side")
    if title:
        ax3.set_title(title)
    handles, labels = ax3.get_legend_handles_labels()
    if handles:
        flat[1].legend(
            handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=min(4, len(handles)), fontsize=7, frameon=False
        )
    return list(axes)
