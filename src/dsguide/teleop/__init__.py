"""Teleoperation: master device, simulated operators, the trial runner and its logs, metrics, the paper's scenarios.

Data flows one way: a controller (:mod:`dsguide.control`) and an operator act on the
master device; the remote robot follows the mapped master position; a trial writes a
:class:`TrialLog`; :func:`trial_metrics` scores it (SPEC 11, 13, 14).
"""

from ..scene import Box, Scene, SceneError, default_scene
from .device import MasterDevice
from .log import OUTCOMES, TrialLog
from .metrics import OnsetRule, jerk_rms, trial_metrics
from .operators import Escaper, Expert, HandParameters, Novice, Operator
from .scenarios import ScenarioResult, expert_demonstration, normal_execution, refinement
from .trial import Follower, IdealFollower, TrialResult, centred_mapping, release, run_trial

__all__ = [
    "OUTCOMES",
    "Box",
    "Escaper",
    "Expert",
    "Follower",
    "HandParameters",
    "IdealFollower",
    "MasterDevice",
    "Novice",
    "OnsetRule",
    "Operator",
    "ScenarioResult",
    "Scene",
    "SceneError",
    "TrialLog",
    "TrialResult",
    "centred_mapping",
    "default_scene",
    "expert_demonstration",
    "jerk_rms",
    "normal_execution",
    "refinement",
    "release",
    "run_trial",
    "trial_metrics",
]
