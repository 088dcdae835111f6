"""Haptic master devices behind one interface (:class:`Device`): simulated, replayed, Force Dimension, Haply.

Every adapter saturates the force to its ``max_force``, replaces non-finite forces by zero, keeps a
workspace guard and writes zero force when it is closed (also on an exception inside ``with``).
:func:`run_loop` drives any of them with any controller; :func:`run_live` runs the simulated master
in the real-time loop (:class:`dsguide.rt.HapticLoop`), :func:`run_native` a Force Dimension device
in it. See ``docs/hardware.md``.
"""

from .base import Device, DeviceError
from .forcedimension import ForceDimensionDevice
from .haply import HaplyDevice
from .loop import LoopResult, run_live, run_loop, run_native
from .replay import ReplayDevice
from .simulated import SimulatedDevice

__all__ = [
    "Device",
    "DeviceError",
    "ForceDimensionDevice",
    "HaplyDevice",
    "LoopResult",
    "ReplayDevice",
    "SimulatedDevice",
    "run_live",
    "run_loop",
    "run_native",
]
