"""The paper's default task (SPEC 13): box-reaching in the remote robot's y-z plane [m].

These constants describe the scene of the paper's experiments: the goal, the default
start, the waypoints of the initial demonstration (over the box's left wall), the walls
and the target object, and the workspace used for plots and convergence grids.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ATTRACTOR",
    "BOXES",
    "DEFAULT_START",
    "DEMO_WAYPOINTS",
    "FAR_START",
    "GOAL_TOLERANCE",
    "WORKSPACE",
]

ATTRACTOR = np.array([0.40, 0.10])
"""Goal ``x*`` on top of the target object [m]."""
GOAL_TOLERANCE = 0.01
"""The goal is reached within this distance [m]."""
DEFAULT_START = np.array([-0.047, 0.151])
"""Start of the initial demonstration and of normal execution [m]."""
FAR_START = np.array([0.10, 0.05])
"""Refinement case 1: a start where the linear DS heads into the left wall [m]."""
DEMO_WAYPOINTS = np.array(
    [
        [-0.047, 0.151],
        [-0.006, 0.250],
        [0.035, 0.310],
        [0.094, 0.363],
        [0.171, 0.399],
        [0.247, 0.405],
        [0.297, 0.389],
        [0.325, 0.362],
        [0.341, 0.326],
        [0.364, 0.287],
        [0.40, 0.10],
    ]
)
"""The initial demonstration passes roughly through these points and ends at the goal [m]."""
BOXES = {
    "ground": ((-0.15, 0.65), (-0.02, 0.0)),
    "left wall": ((0.295, 0.305), (0.0, 0.235)),
    "right wall": ((0.505, 0.515), (0.0, 0.235)),
    "target": ((0.37, 0.43), (0.0, 0.09)),
}
"""Axis-aligned boxes ``((ymin, ymax), (zmin, zmax))`` of the scene [m]."""
WORKSPACE = (-0.10, 0.60, 0.0, 0.50)
"""Plot and convergence-grid extent ``(ymin, ymax, zmin, zmax)`` [m]."""
