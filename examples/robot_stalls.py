"""Where the real study's robot stopped following its command, and what a stalling robot would do to the simulation.

Run: ``python examples/robot_stalls.py`` from a clone (it reads the real free-mode logs shipped in
``data/real_study_free``); prints the numbers of docs/study.md ("Robot stalls", and item 2 of the misses) and
writes them to ``robot_stalls.json``:

1. each recorded trial's stall (:func:`dsguide.study.calibration.robot_stall`): when, where, how fast the
   robot was descending and how far its command was;
2. a stall hazard ``c d^p`` (``d`` the robot-command distance) fitted by maximum likelihood to those logs
   while the robot is within :data:`ZONE` of the goal, for p = 0 (a constant rate) to 3, with its
   log-likelihood;
3. the robot-command distance of the calibrated simulated participants in that zone, per condition (the
   study's seed 0), and the share of their trials such a hazard would stall.
"""

import json
import math
from pathlib import Path

import numpy as np

from dsguide.scene import default_scene
from dsguide.study.calibration import robot_stall
from dsguide.study.protocol import Population, StudyContext, blocks, learn, scene_demonstrations, schedule
from dsguide.teleop.trial import TrialLog, run_trial

ZONE = 0.2
"""The hazard acts while the robot is closer than this to the goal [m]."""
BEFORE = 0.3
"""A stall's distance is read this long before it starts [s] (a stalled robot's distance grows by definition)."""

scene = default_scene()
logs = Path(__file__).resolve().parents[1] / "data" / "real_study_free" / "logs"
if not logs.is_dir():
    raise SystemExit(f"{logs}: not found; run this example from a clone of dsguide (the real logs ship with it)")


def command(log: TrialLog) -> np.ndarray:
    """The master mapped to the robot frame (eq. 6, from the first sample)."""
    return log.xr[0] + (log.xm - log.xm[0]) / scene.beta


# 1. the recorded stalls
exposure, events, recorded = [], [], []
print("recorded free-mode trials with a stall (onset from the trial's start):")
for path in sorted(logs.glob("*.csv")):
    log = TrialLog.load(path)
    cmd, dt = command(log), float(np.median(np.diff(log.t)))
    gap = np.linalg.norm(log.xr - cmd, axis=1)
    near = np.linalg.norm(log.xr - scene.goal, axis=1) < ZONE
    onset = robot_stall(log, scene.beta)
    end = len(log) if math.isnan(onset) else int(np.searchsorted(log.t - log.t[0], onset)) - round(BEFORE / dt)
    exposure.append((gap[:end][near[:end]], dt))
    row = {"file": path.name, "outcome": log.meta["outcome"], "stall_s": None if math.isnan(onset) else onset}
    if not math.isnan(onset):
        k = int(np.searchsorted(log.t - log.t[0], onset))
        before = max(0, k - round(BEFORE / dt))
        row.update(robot_m=log.xr[k].round(3).tolist(), goal_distance_mm=1e3 * float(np.linalg.norm(log.xr[k] - scene.goal)),
                   descent_mm_s=-1e3 * float(log.vr[before, -1]), command_gap_mm=1e3 * float(gap[k]))  # fmt: skip
        if near[k]:
            events.append(gap[before])
        print(f"  {path.name:14s} {log.meta['outcome']:8s} {onset:5.1f} s, robot {row['robot_m']}, "
              f"{row['goal_distance_mm']:3.0f} mm from the goal, descending at {row['descent_mm_s']:3.0f} mm/s, "
              f"command {row['command_gap_mm']:3.0f} mm away")  # fmt: skip
    recorded.append(row)
failed = [r for r in recorded if r["outcome"] != "goal"]
succeeded = [r for r in recorded if r["outcome"] == "goal"]
print(f"  stalls: {sum(r['stall_s'] is not None for r in failed)} of {len(failed)} failed trials, "
      f"{sum(r['stall_s'] is not None for r in succeeded)} of {len(succeeded)} successful")  # fmt: skip

# 2. the hazard c d^p, by maximum likelihood: c = events / integral of d^p over the exposure
hazards = {}
print(f"stall hazard c d^p while the robot is within {ZONE:g} m of the goal ({len(events)} stalls there):")
for p in range(4):
    integral = sum(float((g**p).sum()) * dt for g, dt in exposure)
    c = len(events) / integral
    loglik = sum(math.log(c * d**p) for d in events) - c * integral
    hazards[p] = {"c": c, "log_likelihood": loglik}
    print(f"  p = {p}: c = {c:.4g}, log-likelihood {loglik:.2f}")
best = max(hazards, key=lambda p: hazards[p]["log_likelihood"])

# 3. the simulated participants' robot-command distance near the goal, and what the best hazard would stall
population = Population.resolve("calibrated")
context = StudyContext(scene, learn(scene_demonstrations(scene), attractor=scene.goal).model, population, 0)
by_condition: dict = {}
for block in blocks(schedule(12, 3, 0)):
    controller = context.controller(block[0].condition)
    params = population.draw(np.random.default_rng([0, block[0].subject, 1]))
    for spec in block:
        result = run_trial(scene, controller, population.operator(params), start=scene.starts["default"], seed=spec.seed,
                           record=False, follower=population.follower(params))  # fmt: skip
        log = result.log
        gap = np.linalg.norm(log.xr - command(log), axis=1)[np.linalg.norm(log.xr - scene.goal, axis=1) < ZONE]
        dt = float(log.t[1] - log.t[0])
        stall = 1.0 - math.exp(-hazards[best]["c"] * float((gap**best).sum()) * dt)
        by_condition.setdefault(spec.condition, []).append((result.success, float(gap.mean()) if gap.size else 0.0, stall))
simulated = {}
print(f"calibrated simulated participants (seed 0), within {ZONE:g} m of the goal, hazard p = {best}:")
for c, trials in by_condition.items():
    success, gap, stall = (np.array(v, dtype=float) for v in zip(*trials, strict=True))
    simulated[c] = {"success": success.mean(), "mean_gap_mm": 1e3 * gap.mean(), "would_stall": stall.mean(),
                    "success_with_stalls": float(np.mean(success * (1.0 - stall)))}  # fmt: skip
    print(f"  {c}: success {100 * success.mean():3.0f} %, robot-command distance {1e3 * gap.mean():3.0f} mm, would stall "
          f"{100 * stall.mean():3.0f} %, success with stalls {100 * simulated[c]['success_with_stalls']:3.0f} %")  # fmt: skip

Path("robot_stalls.json").write_text(json.dumps({"recorded": recorded, "hazards": hazards, "simulated": simulated}, indent=2))
print("wrote robot_stalls.json")
