"""A recorded trial played back as a device: run a controller against real recorded motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UserError
from ..teleop.trial import TrialLog
from .base import Device

__all__ = ["ReplayDevice"]


class ReplayDevice(Device):
    """Plays a trial log's master positions and velocities, one row per ``write_force``.

    The motion is the recording's, whatever force is written (open loop): the controller's
    forces are what it *would* have rendered on that motion (``forces``, one per row). ``read()``
    returns the current row; ``write_force`` records the force and moves to the next row;
    :attr:`finished` tells when the log is used up.

    Parameters
    ----------
    log : TrialLog or path
        A trial log (``docs/scenes.md``), any rate.
    max_force : float
        Saturation of the recorded forces [N].
    """

    name = "replay"

    def __init__(self, log, max_force: float = 12.0):
        self.log = log if isinstance(log, TrialLog) else TrialLog.load(Path(log))
        if len(self.log) < 2:
            raise UserError("ReplayDevice: the log needs at least two samples")
        x = self.log.xm
        span = np.maximum(x.max(0) - x.min(0), 1e-3)
        rate = 1.0 / float(np.median(np.diff(self.log.t)))
        super().__init__(self.log.dim, (x.min(0) - span, x.max(0) + span), max_force, rate)
        self._k = 0
        self.forces = np.zeros_like(x)

    @property
    def finished(self) -> bool:
        return self._k >= len(self.log)

    def _open(self) -> None:
        self._k = 0
        self.forces[:] = 0.0

    def _read(self):
        k = min(self._k, len(self.log) - 1)
        return float(self.log.t[k]), self.log.xm[k].copy(), self.log.vm[k].copy()

    def _write(self, f):
        if self._k < len(self.log):
            self.forces[self._k] = f
            self._k += 1
