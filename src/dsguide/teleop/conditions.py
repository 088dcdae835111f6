"""The four conditions of the paper's comparison as controllers, built in one place.

``VS`` VSDS, ``FL`` the flow baseline, ``OL`` open-loop impedance, ``FR`` free mode (SPEC 10). The
study, the sweep, ``dsguide teleop`` and the browser app all build their controllers here; what
differs between them is only the tunnel and the stiffness profile they pass (the study's VSDS has
no tunnel and constant stiffness; the app's free play and ``dsguide teleop`` keep the defaults).
"""

from __future__ import annotations

from ..control import VSDS, FlowController, FreeMode, ImpedanceController
from ..errors import UserError
from ..scene import Scene

__all__ = ["CONDITION_NAMES", "TELEOP_CONDITIONS", "condition_controller"]

CONDITION_NAMES = {"VS": "VSDS", "FL": "flow", "OL": "open-loop impedance", "FR": "free mode"}
"""What each condition is called on a page or in a report."""
TELEOP_CONDITIONS = {"vsds": "VS", "flow": "FL", "impedance": "OL", "free": "FR"}
"""``dsguide teleop --controller`` names and their conditions."""


def condition_controller(condition: str, model, scene: Scene, start=None, *, tunnel=None, profile=None):
    """The controller of ``condition`` for a trial from ``start`` (default: the scene's default start).

    Parameters
    ----------
    condition : {"VS", "FL", "OL", "FR"}
    model : ModulatedDS
        The learned motion.
    scene : Scene
        Its mapping (eq. 6) for the start, its dimension and device rate.
    start : array_like, optional
        Robot start [m].
    tunnel : Tunnel, optional
        VSDS only (default: VSDS's own, enabled).
    profile : stiffness profile, optional
        VSDS and open-loop impedance (default: theirs).
    """
    mapping = scene.mapping(scene.starts["default"] if start is None else start)
    stiffness = {} if profile is None else {"profile": profile}
    if condition == "VS":
        return VSDS(model, mapping, **({} if tunnel is None else {"tunnel": tunnel}), **stiffness)
    if condition == "FL":
        return FlowController(model, mapping)
    if condition == "OL":
        return ImpedanceController(model, mapping, rate=scene.device["rate"], **stiffness)
    if condition == "FR":
        return FreeMode(scene.dim)
    raise UserError(f"unknown condition {condition!r}; expected one of {list(CONDITION_NAMES)}")
