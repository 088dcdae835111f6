"""Master-side guidance controllers: VSDS with variance-based stiffness and the tunnel, baselines, energy tank."""

from .base import FAULT_INPUT, FAULT_NONE, FAULT_OUTPUT, Command, Controller, FreeMode
from .baselines import FlowController, ImpedanceController
from .mapping import WorkspaceMapping
from .params import Damping, StartActivation, TerminalBlend, Tunnel
from .path import open_loop_reference, reference_path, resample_by_arc_length
from .stiffness import ConstantStiffness, StiffnessProfile, VarianceStiffness, sine_step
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
    "Damping",
    "EnergyTank",
    "FlowController",
    "FreeMode",
    "ImpedanceController",
    "StartActivation",
    "StiffnessProfile",
    "TerminalBlend",
    "Tunnel",
    "VarianceStiffness",
    "WorkspaceMapping",
    "open_loop_reference",
    "reference_path",
    "resample_by_arc_length",
    "sine_step",
    "stiffness_matrices",
]
