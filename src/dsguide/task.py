"""The paper's default task (SPEC 13): box-reaching in the remote robot's y-z plane [m].

These constants describe the scene of the paper's experiments: the goal, the default
start, the waypoints of the initial demonstration (over the box's left wall), the walls
and the target object, and the workspace used for plots and convergence grids. They are
read from the embedded scene file (``dsguide/data/default_scene.toml``), which is the one
place the numbers are written.
"""

from __future__ import annotations

from .scene import default_scene

__all__ = ["ATTRACTOR", "BOXES", "DEFAULT_START", "DEMO_WAYPOINTS", "FAR_START", "GOAL_TOLERANCE", "WORKSPACE"]

_SCENE = default_scene()

ATTRACTOR = _SCENE.goal
"""Goal ``x*`` on top of the target object [m]."""
GOAL_TOLERANCE = _SCENE.goal_tolerance
"""The goal is reached within this distance [m]."""
DEFAULT_START = _SCENE.starts["default"]
"""Start of the initial demonstration and of normal execution [m]."""
FAR_START = _SCENE.starts["far"]
"""Refinement case 1: a start where the linear DS heads into the left wall [m]."""
DEMO_WAYPOINTS = _SCENE.waypoints
"""The initial demonstration passes roughly through these points and ends at the goal [m]."""
BOXES = _SCENE.box_extents()
"""Axis-aligned boxes ``{name: ((ymin, ymax), (zmin, zmax))}`` of the scene [m]."""
WORKSPACE = _SCENE.plot_bounds
"""Plot and convergence-grid extent ``(ymin, ymax, zmin, zmax)`` [m]."""
