"""What the page draws, computed from the scene and the model: the scene in the robot frame, the learned
field, the VSDS reference and its tunnel border, and the device's reachable workspace per start.

**One workspace for every condition.** The master is placed so that the trial's region — the start,
the goal and the model's VSDS reference from that start — is centred in the device's workspace
(:func:`dsguide.teleop.trial.centred_mapping`), and that placement is used whatever the condition:
free mode, flow, open-loop impedance and VSDS reach exactly the same region, which the page draws.
(Centring on each controller's own path gave free mode and flow a ceiling 12 cm lower than VSDS and
open-loop impedance, invisible on the page; pushing on it counted as effort.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..control import VSDS
from ..control.mapping import WorkspaceMapping
from ..errors import UserError
from ..scene import BOX_KINDS, Box, Scene
from ..teleop.trial import centred_mapping

__all__ = ["FIELD_GRID", "TUNNEL_GRID", "edited_scene", "guidance_view", "robot_frame", "trial_mappings"]

FIELD_GRID = (26, 18)
"""Arrows of the DS field drawn on the page (columns, rows over the scene's plot bounds)."""
TUNNEL_GRID = (140, 100)
"""Resolution of the grid the tunnel border is traced on."""


def robot_frame(scene: Scene) -> dict:
    """The scene as the page draws it (robot frame, metres)."""
    return {
        "name": scene.name,
        "axes": scene.axes,
        "bounds": list(scene.plot_bounds),
        "goal": scene.goal.tolist(),
        "tolerance": scene.goal_tolerance,
        "radius": scene.end_effector_radius,
        "starts": {k: v.tolist() for k, v in scene.starts.items()},
        "boxes": [{"name": b.name, "kind": b.kind, "min": b.lo.tolist(), "max": b.hi.tolist()} for b in scene.boxes],
        "time_limit": scene.time_limit,
        "max_force": scene.device["max_force"],
    }


def trial_mappings(scene: Scene, model) -> dict[str, WorkspaceMapping]:
    """Per start, the mapping every condition's trial uses (see the module)."""
    out = {}
    for name, start in scene.starts.items():
        reference = VSDS(model, scene.mapping(start)).curve_remote
        out[name] = centred_mapping(scene, start, reference)
    return out


def reachable(scene: Scene, mapping: WorkspaceMapping) -> list[list[float]]:
    """The device's workspace in the robot frame under ``mapping``: ``[lo, hi]`` [m]."""
    extent = np.asarray(scene.device["workspace"], dtype=float)[: scene.dim]
    lo, hi = mapping.to_remote(-extent / 2), mapping.to_remote(extent / 2)
    return [np.round(np.minimum(lo, hi), 5).tolist(), np.round(np.maximum(lo, hi), 5).tolist()]


def guidance_view(scene: Scene, model, mappings: dict[str, WorkspaceMapping]) -> dict:
    """The ``guidance`` message: field, reference and tunnel of the default start, workspaces per start."""
    import contourpy

    x0, x1, y0, y1 = scene.plot_bounds
    xs, ys = np.linspace(x0, x1, FIELD_GRID[0]), np.linspace(y0, y1, FIELD_GRID[1])
    G = np.array([[x, y] for y in ys for x in xs])
    V = model(G)
    D = V / np.maximum(np.linalg.norm(V, axis=1, keepdims=True), 1e-12)
    vsds = VSDS(model, scene.mapping(scene.starts["default"]))
    pad = 0.1 * max(x1 - x0, y1 - y0)
    gx, gy = np.linspace(x0 - pad, x1 + pad, TUNNEL_GRID[0]), np.linspace(y0 - pad, y1 + pad, TUNNEL_GRID[1])
    GX, GY = np.meshgrid(gx, gy)
    close = vsds.closeness(vsds.mapping.to_master(np.column_stack([GX.ravel(), GY.ravel()]))).reshape(GX.shape)
    lines = contourpy.contour_generator(gx, gy, close).lines(vsds.threshold)
    return {
        "type": "guidance",
        "reference": np.round(vsds.curve_remote, 5).tolist(),
        "tunnel": [np.round(seg, 5).tolist() for seg in lines],
        "field": np.round(np.column_stack([G, D]), 4).tolist(),
        "points": model.n_points,
        "reference_collides": scene.path_collides(vsds.curve_remote),
        "k_perp_range": [float(vsds.k_perp.min()), float(vsds.k_perp.max())],
        "workspace": {name: reachable(scene, m) for name, m in mappings.items()},
    }


def edited_scene(scene: Scene, msg, max_boxes: int) -> Scene:
    """The scene after a validated ``box_add``, ``box_update`` or ``box_delete``; raises ValueError (the scene
    unchanged) for a box that would cover a start or the goal, one too many, or a corner pair out of order."""
    boxes = list(scene.boxes)
    if msg.type == "box_add" and len(boxes) >= max_boxes:
        raise UserError(f"the scene has {len(boxes)} boxes, the most it may have ({max_boxes}); delete one first")
    if msg.type == "box_delete":
        if msg.index >= len(boxes):
            raise UserError(f"no box {msg.index}; the scene has {len(boxes)}")
        del boxes[msg.index]
    else:
        lo, hi = np.asarray(msg.min, dtype=float), np.asarray(msg.max, dtype=float)
        if lo.shape != (scene.dim,) or hi.shape != (scene.dim,):
            raise UserError(f"a box needs {scene.dim} coordinates per corner")
        if not (lo < hi).all():
            raise UserError(f"a box's min must lie below its max on every axis, got {lo.tolist()} and {hi.tolist()}")
        if msg.type == "box_add":
            if msg.kind not in BOX_KINDS:  # pragma: no cover - the protocol checks it
                raise UserError(f"unknown kind {msg.kind!r}")
            boxes.append(Box(msg.name, msg.kind, lo, hi))
        else:
            if msg.index >= len(boxes):
                raise UserError(f"no box {msg.index}; the scene has {len(boxes)}")
            boxes[msg.index] = replace(boxes[msg.index], lo=lo, hi=hi)
    new = replace(scene, boxes=boxes)
    for name, p in {**new.starts, "goal": new.goal}.items():
        if new.collides(p):
            raise UserError(f"the box would cover the {'goal' if name == 'goal' else f'start {name!r}'}; the scene is unchanged")
    return new
