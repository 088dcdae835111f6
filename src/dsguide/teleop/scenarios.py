"""The paper's experiments (section 3.1-3.2): normal execution and the two refinement cases."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..control import VSDS, FreeMode
from ..demos import Demonstration
from ..ds import ModulatedDS
from ..errors import UserError
from ..learning import incremental_update
from ..scene import Scene, dense_curve
from .operators import Escaper, Expert, Novice
from .trial import Follower, TrialResult, run_trial

__all__ = ["RECORDING_RATE", "ScenarioResult", "expert_demonstration", "normal_execution", "refinement", "run_scenarios"]

RECORDING_RATE = 25.0
"""Samples per second of a recorded demonstration after preprocessing (200 over the 8 s expert demonstration)."""


@dataclass
class ScenarioResult:
    """What a scenario produced: JSON-ready numbers, the trials and the controllers for the figures.

    Attributes
    ----------
    summary : dict
        JSON-ready numbers (``metrics.json``).
    trials : dict of str -> TrialResult
    controllers : dict of str -> VSDS
    model : ModulatedDS, optional
        The (refined) model.
    """

    summary: dict
    trials: dict[str, TrialResult] = field(default_factory=dict)
    controllers: dict[str, VSDS] = field(default_factory=dict)
    model: ModulatedDS | None = None


FollowerFactory = Callable[[Scene], Follower]
"""Builds the remote robot for a scene (``None``: the ideal follower); see :func:`dsguide.robots.make_follower`."""


def _vsds(model, scene: Scene, start) -> VSDS:
    return VSDS(model, scene.mapping(start))


def _follower(robot: FollowerFactory | None, scene: Scene) -> Follower | None:
    return None if robot is None else robot(scene)


def normal_execution(
    scene: Scene, model: ModulatedDS, start_name: str = "default", seed: int = 0, *, robot: FollowerFactory | None = None
) -> ScenarioResult:
    """A novice guided by VSDS (tunnel on) from a named start (paper Fig. 5).

    Parameters
    ----------
    scene : Scene
    model : ModulatedDS
    start_name : str
        A key of ``scene.starts``.
    seed : int
        Seeds the novice.
    robot : callable, optional
        ``robot(scene)`` builds the remote robot (default: the ideal follower).
    """
    start = scene.starts[start_name]
    vsds = _vsds(model, scene, start)
    trial = run_trial(scene, vsds, Novice(), start=start, seed=seed, follower=_follower(robot, scene))
    summary = {
        "start": start.tolist(),
        "reference_collides": scene.path_collides(vsds.curve_remote),
        "success": trial.success,
        "outcome": trial.outcome,
        "duration_s": trial.duration,
        "left_tunnel": trial.escaped_at is not None,
        "tunnel_threshold": vsds.threshold,
    }
    return ScenarioResult(summary, {"trial": trial}, {"vsds": vsds})


def refinement(
    scene: Scene,
    model: ModulatedDS,
    start,
    *,
    obstacles=(),
    seed: int = 0,
    max_rounds: int = 3,
    robot: FollowerFactory | None = None,
) -> ScenarioResult:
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

    Parameters
    ----------
    scene : Scene
    model : ModulatedDS
        Not modified: the refinement works on a copy.
    start : array_like, shape (n,)
        Robot start [m].
    obstacles : sequence of Box
        Boxes added to the scene (case 2).
    seed : int
    max_rounds : int
        Most escape-and-teach rounds.
    robot : callable, optional
        ``robot(scene)`` builds the remote robot of every trial (default: the ideal follower).
    """
    sc = scene.with_obstacles(list(obstacles)) if obstacles else scene
    start = np.asarray(start, dtype=float)
    model = copy.deepcopy(model)
    vsds = _vsds(model, sc, start)
    before_ref = sc.path_collides(vsds.curve_remote)
    before_path = vsds.curve_remote.copy()
    before = run_trial(sc, vsds, Novice(), start=start, seed=seed, follower=_follower(robot, sc))
    escape = run_trial(sc, vsds, Escaper(), start=start, seed=seed, follower=_follower(robot, sc))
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
        escape = run_trial(sc, vsds, Escaper(), start=start, seed=seed + len(rounds), follower=_follower(robot, sc))
        trials[f"escape{len(rounds) + 1}"] = escape
        if escape.recording is None:
            break
    summary["rounds"] = rounds
    after = run_trial(sc, vsds, Novice(), start=start, seed=seed, follower=_follower(robot, sc))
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


def scene_demonstrations(scene: Scene, *, robot: FollowerFactory | None = None) -> list[Demonstration] | None:
    """What a scene's model is learned from: None (the built-in demonstration) for the paper's task, else the
    simulated expert's demonstration of the scene's waypoints (:func:`expert_demonstration`)."""
    return None if scene.builtin else [expert_demonstration(scene, robot=robot)]


def expert_demonstration(scene: Scene, seed: int = 0, *, robot: FollowerFactory | None = None) -> Demonstration:
    """The expert demonstrates the scene's waypoints in free mode; returns the robot's recorded motion.

    The expert's preferred speed is the waypoint path's length over the scene's
    demonstration duration (``[demonstration] duration``). For the embedded default scene
    :func:`~dsguide.learning.learn` uses the built-in demonstration file instead (the same
    kind of data, fixed for reproducibility).

    Parameters
    ----------
    scene : Scene
    seed : int
        Seeds the trial.
    robot : callable, optional
        ``robot(scene)`` builds the remote robot whose motion is recorded (default: ideal).

    Raises
    ------
    ValueError
        If the demonstration ends in a collision or a timeout (naming the scene).
    """
    expert = Expert()
    length = float(np.sum(np.linalg.norm(np.diff(dense_curve(scene.waypoints), axis=0), axis=1)))
    expert.hand = replace(expert.hand, speed=length / scene.demo_duration)
    start = scene.waypoints[0]
    trial = run_trial(scene, FreeMode(scene.dim), expert, start=start, seed=seed, record=False, follower=_follower(robot, scene))
    if not trial.success:
        raise UserError(f"{scene.source}: the expert's demonstration through the waypoints ended in a {trial.outcome}")
    return Demonstration(trial.log.t, trial.log.xr, name="expert")


def run_scenarios(
    scene: Scene, model: ModulatedDS, stage: Callable | None = None, seed: int = 0, *, robot: FollowerFactory | None = None
) -> tuple[dict, dict[str, ScenarioResult]]:
    """The paper's experiments on a scene (section 3.1-3.2).

    Parameters
    ----------
    stage : callable, optional
        ``stage(label)`` returning a context manager around each experiment (progress display).
    robot : callable, optional
        ``robot(scene)`` builds the remote robot of every trial (default: the ideal follower).

    Returns
    -------
    metrics : dict
        ``{"normal": ..., "normal_second": ..., "refine_far_start": ..., "refine_obstacle": ...}``
        (the last two only when the scene has a ``far`` start / scenario obstacles).
    results : dict
        The :class:`ScenarioResult` objects, same keys.
    """
    stage = stage or (lambda label: contextlib.nullcontext())
    results = {}
    with stage("normal execution (paper Fig. 5)"):
        results["normal"] = normal_execution(scene, model, "default", seed, robot=robot)
        if "second" in scene.starts:
            results["normal_second"] = normal_execution(scene, model, "second", seed, robot=robot)
    if "far" in scene.starts:
        with stage("refinement case 1: far start (Fig. 6a-b)"):
            results["refine_far_start"] = refinement(scene, model, scene.starts["far"], seed=seed, robot=robot)
    if scene.scenario_obstacles:
        with stage("refinement case 2: new obstacle (Fig. 6c-e)"):
            results["refine_obstacle"] = refinement(
                scene, model, scene.starts["default"], obstacles=scene.scenario_obstacles, seed=seed, robot=robot
            )
    return {k: v.summary for k, v in results.items()}, results
