"""dsguide: haptic shared control with learned dynamical systems.

Motion generation (this release): a linear DS locally reshaped by Gaussian-process
regression (LMDS), learned from demonstrations, in 2-D and 3-D — after Xue, Michel &
Lee, "A shared control approach based on first-order dynamical systems and
closed-loop variable stiffness control". See ``SPEC.md`` for the algorithms.
"""

from . import defaults
from .demos import Demonstration, load_demonstrations
from .ds import ConvergenceError, LinearDS, ModulatedDS, converges, integrate, velocity_grid
from .gp import GaussianProcess

__version__ = "0.1.0"

__all__ = [
    "ConvergenceError",
    "Demonstration",
    "GaussianProcess",
    "LinearDS",
    "ModulatedDS",
    "converges",
    "defaults",
    "integrate",
    "load_demonstrations",
    "velocity_grid",
]
