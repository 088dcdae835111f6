"""Teleoperation: the master device model (more to come: scenes, operators, trials)."""

from .device import MasterDevice

__all__ = ["MasterDevice"]
