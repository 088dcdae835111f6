"""Teaching from a live trial: a demonstration from a recorded log, a refinement (Algorithm 1) from a guided one.

The browser app and the ROS 2 node teach the same way; what a person did on the device becomes a
:class:`~dsguide.demos.Demonstration` here, with the same checks (it must reach the goal, it must move).
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.spatial.distance import cdist

from ..demos import Demonstration
from ..errors import UserError
from ..learning import LearningReport, incremental_update
from .log import TrialLog
from .scenarios import RECORDING_RATE

__all__ = ["DIVERGENCE_TOL", "MIN_DEMO_LENGTH", "TeachError", "demonstration_from_log", "refine_from_log"]

DIVERGENCE_TOL = 0.01
"""A refinement's demonstration starts where the person's path was last this close to the reference [m] (robot frame)."""
MIN_DEMO_LENGTH = 0.05
"""A demonstration shorter than this [m] is refused (a click is not a demonstration)."""
_ONSET = 0.002  # a recorded demonstration starts at its first sample this far from where it began [m]


class TeachError(UserError):
    """A trial that cannot teach anything (it did not reach the goal, it hardly moved); the model is unchanged."""


def demonstration_from_log(log: TrialLog, outcome: str, name: str = "recorded demonstration") -> Demonstration:
    """The robot's path of a recorded trial as a demonstration, from its motion onset to its end.

    Raises
    ------
    TeachError
        When the trial did not end at the goal or is shorter than :data:`MIN_DEMO_LENGTH` / 0.2 s.
    """
    if outcome != "goal":
        raise TeachError(f"the demonstration ended in a {outcome}: nothing was learned (it must reach the goal)")
    moved = np.linalg.norm(log.xr - log.xr[0], axis=1) > _ONSET
    first = int(np.argmax(moved)) if moved.any() else 0
    demo = Demonstration(log.t[first:] - log.t[first], log.xr[first:].copy(), name=name)
    length = demo.path_length
    if length < MIN_DEMO_LENGTH or demo.duration <= 0.2:
        raise TeachError(f"the demonstration is too short ({length * 100:.1f} cm); move the robot along the way you want")
    return demo


def refine_from_log(model, log: TrialLog, outcome: str, escaped_at: float, reference, name: str = "refinement"):
    """Algorithm 1 on a person's new way: a refined copy of ``model`` and its report.

    The new demonstration runs from where the person's path left the reference (the last sample
    before the tunnel exit within :data:`DIVERGENCE_TOL` of it; the trial's start when there is
    none) to the goal. The tunnel is wide where the model is certain, so its exit is noticed
    centimetres after the path parted from the reference; teaching only the motion after the exit
    would leave the old points between the start and the exit in charge.

    Parameters
    ----------
    model : ModulatedDS
        Not changed: the refined model is a copy.
    log : TrialLog
        The guided trial, robot frame in ``xr``.
    outcome : str
        Only a trial that reached the ``"goal"`` teaches.
    escaped_at : float
        Trial time at which guidance switched off (the tunnel exit) [s].
    reference : array_like, shape (K, n)
        The reference path the controller guided along (robot frame).

    Returns
    -------
    (ModulatedDS, LearningReport)
    """
    if outcome != "goal":
        raise TeachError(f"the new path ended in a {outcome}: the model is unchanged")
    exit_k = int(np.searchsorted(log.t, escaped_at))
    near = cdist(log.xr[: exit_k + 1], np.asarray(reference, dtype=float)).min(axis=1) <= DIVERGENCE_TOL
    k = int(np.flatnonzero(near)[-1]) if near.any() else 0
    if log.t.size - k <= 10:
        raise TeachError("too little motion after the tunnel exit to teach: the model is unchanged")
    rec = Demonstration(log.t[k:] - log.t[k], log.xr[k:].copy(), name=name)
    demo = rec.preprocess(n_points=max(20, round(RECORDING_RATE * rec.duration)))
    refined = copy.deepcopy(model)
    report: LearningReport = incremental_update(refined, demo)
    return refined, report
