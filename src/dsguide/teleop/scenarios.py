"""The paper's experiments (section 3.1-3.2): normal execution and the two refinement cases."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from ..control import VSDS, WorkspaceMapping
from ..ds import ModulatedDS
from ..learning import incremental_update
from .operators import Escaper, Novice
from .scene import Scene
from .trial import TrialResult, run_trial

__all__ = ["RECORDING_RATE", "ScenarioResult", "normal_execution", "refinement"]

RECORDING_RATE = 25.0
"""Samples per second of a recorded demonstration after preprocessing (200 over the 8 s expert demonstration)."""


@dataclass
class ScenarioResult:
    """What a scenario produced: JSON-ready numbers, the trials and the controllers for the figures."""

    summary: dict
    trials: dict[str, TrialResult] = field(default_factory=dict)
    controllers: dict[str, VSDS] = field(default_factory=dict)
    model: ModulatedDS | None = None


def _vsds(model, scene: Scene, start) -> VSDS:
    return VSDS(model, start, WorkspaceMapping(scene.beta, start, np.zeros(scene.dim)))


def normal_execution(scene: Scene, model: ModulatedDS, start_name: str = "default", seed: int = 0) -> ScenarioResult:
    """A novice guided by VSDS (tunnel on) from a named start (paper Fig. 5)."""
    start = scene.starts[start_name]
    vsds = _vsds(model, scene, start)
    trial = run_trial(scene, vsds, Novice(), start=start, seed=seed)
    summary = {
        "start": start.tolist(),
        "reference_collides": scene.path_collides(vsds.curve_remote),
        "success": trial.success,
        "outcome": trial.outcome,
        "time_s": trial.duration,
        "left_tunnel": trial.escaped_at is not None,
        "tunnel_threshold": vsds.threshold,
    }
    return ScenarioResult(summary, {"trial": trial}, {"vsds": vsds})


def refinement(scene: Scene, model: ModulatedDS, start, *, obstacles=(), seed: int = 0, max_rounds: int = 3) -> ScenarioResult:
    """Refinement by escaping the tunnel (paper Fig. 6): before, escape and teaching, after.

    1. *before*: the VSDS from ``start`` in the scene with ``obstacles``; does its reference
       path collide, and does a guided novice succeed?
    2. *escape*: an :class:`Escaper` sees the reference collide, pushes out of the tunnel
       (its peak force until then is the escape force) and demonstrates their own path;
       the robot's motion after the tunnel exit is the new demonstration (SPEC 8).
    3. the recording is preprocessed (SPEC 2) and fed to Algorithm 1 on a copy of the model;
       the VSDS is regenerated. While the regenerated reference still collides, the
       operator repeats 2-3, up to ``max_rounds`` rounds in all (the number is reported).
    4. *after*: the same checks with the refined model.
    """
    sc = scene.with_obstacles(list(obstacles)) if obstacles else scene
    start = np.asarray(start, dtype=float)
    model = copy.deepcopy(model)
    vsds = _vsds(model, sc, start)
    before_ref = sc.path_collides(vsds.curve_remote)
    before_path = vsds.curve_remote.copy()
    before = run_trial(sc, vsds, Novice(), start=start, seed=seed)
    escape = run_trial(sc, vsds, Escaper(), start=start, seed=seed)
    summary = {
        "start": start.tolist(),
        "obstacles": [b.name for b in obstacles],
        "before": {
            "reference_collides": before_ref,
            "success": before.success,
            "outcome": before.outcome,
            "k_perp_mean_N_m": float(vsds.k_perp.mean()),
            "tunnel_threshold": vsds.threshold,
        },
        "escape_force_peak_N": escape.escape_force_peak,
        "escaped_at_s": escape.escaped_at,
        "escape_outcome": escape.outcome,
        "points_removed": 0,
        "points_added": 0,
    }
    controllers = {"before": copy.deepcopy(vsds)}
    if escape.recording is None:
        summary["after"] = {"reference_collides": before_ref, "success": False, "outcome": "no demonstration recorded"}
        return ScenarioResult(summary, {"before": before, "escape": escape}, controllers, model)
    rounds, trials = [], {"before": before, "escape": escape}
    while True:
        rec = escape.recording
        demo = rec.preprocess(n_points=max(20, round(RECORDING_RATE * rec.duration)))
        report = incremental_update(model, demo)
        summary["points_removed"] += report.removed
        summary["points_added"] += report.added
        vsds.regenerate()
        after_ref = sc.path_collides(vsds.curve_remote)
        rounds.append(
            {
                "escape_force_peak_N": escape.escape_force_peak,
                "escaped_at_s": escape.escaped_at,
                **report.as_dict(),
                "reference_collides": after_ref,
            }
        )
        if not after_ref or len(rounds) >= max_rounds:
            break
        escape = run_trial(sc, vsds, Escaper(), start=start, seed=seed + len(rounds))
        trials[f"escape{len(rounds) + 1}"] = escape
        if escape.recording is None:
            break
    summary["rounds"] = rounds
    after = run_trial(sc, vsds, Novice(), start=start, seed=seed)
    trials["after"] = after
    summary["after"] = {
        "reference_collides": after_ref,
        "success": after.success,
        "outcome": after.outcome,
        "k_perp_mean_N_m": float(vsds.k_perp.mean()),
        "tunnel_threshold": vsds.threshold,
    }
    summary["before_path_length_m"] = float(np.sum(np.linalg.norm(np.diff(before_path, axis=0), axis=1)))
    controllers["after"] = vsds
    return ScenarioResult(summary, trials, controllers, model)
