"""Shared fixtures: the learned model of the default task, in 2-D and lifted to 3-D."""

from __future__ import annotations

import numpy as np
import pytest

from dsguide import Demonstration, LinearDS, ModulatedDS, task
from dsguide.learning import learn

ATTRACTOR_3D = np.array([0.0, 0.40, 0.10])
BUMP_3D = 0.06
"""Out-of-plane excursion [m] of the lifted 3-D demonstration."""


def lift_to_3d(demo: Demonstration) -> Demonstration:
    """The 2-D (y, z) demonstration with an out-of-plane x(s) = BUMP sin(pi s) excursion."""
    p = demo.positions
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    s = arc / arc[-1]
    x = BUMP_3D * np.sin(np.pi * s)
    return Demonstration(demo.times, np.column_stack([x, p]), name=demo.name + "-3d")


@pytest.fixture(scope="session")
def learned():
    """LearnResult of the built-in demonstration (2-D, paper defaults)."""
    return learn()


@pytest.fixture(scope="session")
def learned_3d(learned):
    """(model, processed demonstration) for the lifted 3-D task."""
    raw = lift_to_3d(learned.raw[0])
    demo = raw.preprocess(n_points=200)
    model = ModulatedDS.fit(demo, LinearDS(ATTRACTOR_3D))
    return model, demo


@pytest.fixture(scope="session")
def workspace_grid():
    """20 x 20 starts over the task's workspace (SPEC 13), shape (400, 2)."""
    ys = np.linspace(task.WORKSPACE[0], task.WORKSPACE[1], 20)
    zs = np.linspace(task.WORKSPACE[2], task.WORKSPACE[3], 20)
    return np.array([[y, z] for y in ys for z in zs])
