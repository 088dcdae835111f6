"""Figures: streamlines of a DS with its demonstrations (paper Fig. 2, left) and the GP variance.

All functions draw on a given Matplotlib ``Axes`` (or a new figure) and return the
``Axes``; they never call ``show``. Importing this module is cheap: Matplotlib loads on
first use.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from .demos import Demonstration
from .ds.integrate import integrate, velocity_grid

__all__ = ["draw_boxes", "plot_streamlines", "plot_variance", "save_figure"]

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
        raise ValueError(f"{who}: this figure is drawn for 2-D systems; got dimension {ds.dim}")


def draw_boxes(ax, boxes: Mapping[str, tuple] | None, color: str = BOX_COLOR):
    """Draw axis-aligned boxes ``{name: ((xmin, xmax), (ymin, ymax))}`` as filled rectangles."""
    from matplotlib.patches import Rectangle

    for (x0, x1), (y0, y1) in (boxes or {}).values():
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=color, edgecolor="none", alpha=0.6, zorder=1))
    return ax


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
    ax.legend(loc="lower left", fontsize=8, framealpha=0.9)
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


def save_figure(ax, path) -> None:
    """Save the figure of ``ax`` to ``path`` (PNG at 150 dpi) and close it."""
    import matplotlib.pyplot as plt

    fig = ax.figure
    fig.savefig(path, dpi=150)
    plt.close(fig)
