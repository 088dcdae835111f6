"""A simulated master (eq. 7) behind the device interface, optionally held by a simulated operator."""

from __future__ import annotations

import numpy as np

from ..scene import Scene
from ..teleop.device import MasterDevice
from .base import Device

__all__ = ["SimulatedDevice"]


class SimulatedDevice(Device):
    """:class:`~dsguide.teleop.MasterDevice` as a :class:`Device`: each ``write_force`` advances one period.

    The device is in lock-step with its controller: ``write_force(f)`` applies ``f`` (and the
    attached operator's hand force) for one control period ``1 / rate_hz`` and steps the physics;
    ``read()`` returns the state and the simulated clock. Attach an operator with :meth:`attach`
    (a :class:`~dsguide.teleop.Operator` reset for the trial) to have a simulated person hold it.

    Parameters
    ----------
    scene : Scene, optional
        Takes the device's mass, friction, force limit, rate and workspace from ``[device]``
        (default: the paper's task).
    x0 : array_like, optional
        Initial handle position [m] (default: the workspace centre).
    """

    name = "simulated master"

    def __init__(self, scene: Scene | None = None, x0=None, *, dim: int | None = None):
        from ..scene import default_scene

        scene = scene or default_scene()
        d = scene.device
        n = dim or scene.dim
        self.master = MasterDevice.for_scene(scene, dim=n)
        super().__init__(n, (self.master.lower, self.master.upper), d["max_force"], d["rate"])
        self._x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
        self.operator = None
        self._u_prev = np.zeros(n)
        self.hand_force = np.zeros(n)

    def attach(self, operator) -> SimulatedDevice:
        """Let ``operator`` (reset for this trial) push the handle every period (``None``: nobody holds it)."""
        self.operator = operator
        return self

    def _open(self) -> None:
        self.master.reset(self._x0)
        self._u_prev = np.zeros(self.dim)

    def _read(self):
        return self.master.read()

    def _write(self, f):
        t, x, v = self.master.read()
        self.hand_force = (
            self.operator.force(t, x, v, self._u_prev) if self.operator is not None and self.is_open else np.zeros(self.dim)
        )
        self.master.step(f, self.hand_force)
        self._u_prev = np.asarray(f, dtype=float).copy()
