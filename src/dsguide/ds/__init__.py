"""First-order dynamical systems: linear DS, locally modulated DS, integral curves."""

from .integrate import ConvergenceError, converges, integrate, velocity_grid
from .linear import LinearDS
from .modulated import ModulatedDS, truncate_weights

__all__ = ["ConvergenceError", "LinearDS", "ModulatedDS", "converges", "integrate", "truncate_weights", "velocity_grid"]
