"""dsguide: haptic shared control with learned dynamical systems.

Motion generation: a linear DS locally reshaped by Gaussian-process regression (LMDS),
learned from demonstrations, in 2-D and 3-D. Haptic guidance: the VSDS controller with
variance-based stiffness and a tunnel, the flow and open-loop impedance baselines, free
mode and an energy tank. After Xue, Michel & Lee, "A shared control approach based on first-order dynamical systems and
closed-loop variable stiffness control". See ``SPEC.md`` for the algorithms.
"""

from . import defaults
from .control import (
    VSDS,
    Command,
    ConstantStiffness,
    Controller,
    EnergyTank,
    FlowController,
    FreeMode,
    ImpedanceController,
    VarianceStiffness,
    WorkspaceMapping,
)
from .demos import Demonstration, load_demonstrations
from .ds import ConvergenceError, LinearDS, ModulatedDS, converges, integrate, velocity_grid
from .gp import GaussianProcess

__version__ = "0.1.0"

__all__ = [
    "VSDS",
    "Command",
    "ConstantStiffness",
    "Controller",
    "ConvergenceError",
    "Demonstration",
    "EnergyTank",
    "FlowController",
    "FreeMode",
    "GaussianProcess",
    "ImpedanceController",
    "LinearDS",
    "ModulatedDS",
    "VarianceStiffness",
    "WorkspaceMapping",
    "converges",
    "defaults",
    "integrate",
    "load_demonstrations",
    "velocity_grid",
]
