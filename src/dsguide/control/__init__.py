"""Master-side guidance controllers: VSDS with variance-based stiffness and the tunnel, baselines, energy tank."""

from .base import FAULT_INPUT, FAULT_NONE, FAULT_OUTPUT, Command, Controller, FreeMode
from .baselines import FlowController, ImpedanceController
from .mapping import WorkspaceMapping
from .path import open_loop_reference, reference_path, resample_by_arc_length
from .stiffness import ConstantStiffness, VarianceStiffness, sine_step, tunnel_threshold
from .tank import EnergyTank
from .vsds import VSDS, stiffness_matrices

__all__ = [
    "FAULT_INPUT",
    "FAULT_NONE",
    "FAULT_OUTPUT",
    "VSDS",
    "Command",
    "ConstantStiffness",
    "Controller",
    "EnergyTank",
    "FlowController",
    "FreeMode",
    "ImpedanceController",
    "VarianceStiffness",
    "WorkspaceMapping",
    "open_loop_reference",
    "reference_path",
    "resample_by_arc_length",
    "sine_step",
    "stiffness_matrices",
    "tunnel_threshold",
]
