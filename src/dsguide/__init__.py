"""dsguide: haptic shared control with learned dynamical systems.

Motion generation: a linear DS locally reshaped by Gaussian-process regression (LMDS),
learned from demonstrations, in 2-D and 3-D. Haptic guidance: the VSDS controller with
variance-based stiffness and a tunnel, the flow and open-loop impedance baselines, free
mode and an energy tank. After Xue, Michel & Lee, "A shared control approach based on first-order dynamical systems and
closed-loop variable stiffness control". The algorithms, with the paper's equation numbers
and every default, are described in ``docs/algorithms.md``.
"""

from importlib import import_module
from typing import TYPE_CHECKING

from . import defaults
from ._version import __version__
from .native import backend

_LAZY = {
    "VSDS": "control",
    "Command": "control",
    "ConstantStiffness": "control",
    "Controller": "control",
    "Damping": "control",
    "EnergyTank": "control",
    "FlowController": "control",
    "FreeMode": "control",
    "ImpedanceController": "control",
    "StartActivation": "control",
    "TerminalBlend": "control",
    "Tunnel": "control",
    "VarianceStiffness": "control",
    "WorkspaceMapping": "control",
    "Demonstration": "demos",
    "load_demonstrations": "demos",
    "ConvergenceError": "ds",
    "LinearDS": "ds",
    "ModulatedDS": "ds",
    "converges": "ds",
    "integrate": "ds",
    "velocity_grid": "ds",
    "GaussianProcess": "gp",
    "incremental_update": "learning",
    "learn": "learning",
    "Scene": "scene",
    "default_scene": "scene",
}
"""The public names and the submodule each comes from: imported on first use (PEP 562), so that
``import dsguide`` and ``dsguide --version`` do not load scipy."""


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'dsguide' has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


if TYPE_CHECKING:  # for type checkers and editors: the names as if imported here
    from .control import (
        VSDS,
        Command,
        ConstantStiffness,
        Controller,
        Damping,
        EnergyTank,
        FlowController,
        FreeMode,
        ImpedanceController,
        StartActivation,
        TerminalBlend,
        Tunnel,
        VarianceStiffness,
        WorkspaceMapping,
    )
    from .demos import Demonstration, load_demonstrations
    from .ds import ConvergenceError, LinearDS, ModulatedDS, converges, integrate, velocity_grid
    from .gp import GaussianProcess
    from .learning import incremental_update, learn
    from .scene import Scene, default_scene

__all__ = [
    "VSDS",
    "Command",
    "ConstantStiffness",
    "Controller",
    "ConvergenceError",
    "Damping",
    "Demonstration",
    "EnergyTank",
    "FlowController",
    "FreeMode",
    "GaussianProcess",
    "ImpedanceController",
    "LinearDS",
    "ModulatedDS",
    "Scene",
    "StartActivation",
    "TerminalBlend",
    "Tunnel",
    "VarianceStiffness",
    "WorkspaceMapping",
    "__version__",
    "backend",
    "converges",
    "default_scene",
    "defaults",
    "incremental_update",
    "integrate",
    "learn",
    "load_demonstrations",
    "velocity_grid",
]
