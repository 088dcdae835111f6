"""Where the real study's robot stopped following its command, and what a stalling robot would do to the simulation.

Run: ``python examples/robot_stalls.py [AUTHORS_CHECKOUT]`` from a clone (it reads the real free-mode logs
shipped in ``data/real_study_free``); prints the numbers of docs/study.md ("Robot stalls", and item 2 of the
misses) and writes them to ``robot_stalls.json`` in the current folder:

1. each recorded trial's stall (:func:`dsguide.study.recorded_robot.robot_stall`): when, where, how fast the
   robot was descending and how far its command was;
2. a stall hazard ``c d^p`` (``d`` the robot-command distance) fitted by maximum likelihood to those logs
   while the robot is within :data:`ZONE` of the goal, for p = 0 (a constant rate) to 3, with its
   log-likelihood; and ``c x^p`` (p = 1, 2) for the other :data:`COVARIATES`;
3. the robot-command distance of the calibrated simulated participants in that zone, per condition (the
   study's seed 0), and the share of their trials such a hazard would stall;
4. with a checkout of the authors' repository (``git clone
   https://github.com/xhtsansiro/A_Dynamical-System-Approach-to-Shared-Control``; dsguide ships their free-mode
   trials only), the same on all 120 real trials: the stalls per condition, failed and successful (the robot
   against the command the authors logged, ``robot_desired``, at 100 Hz as the shipped logs), and the stalls
   that free-mode hazard predicts from each real trial's robot-command distance, and what each of the other
   covariates' hazards predicts. This is a check of models made on free mode against the guided trials, not a fit;
5. where a successful trial's time goes, by the robot's distance from the goal, simulated (and recorded, with
   the checkout): the simulated VS hand is slower than the real one within 20 cm of the goal (docs/study.md).
"""

import json
import math
import sys
from itertools import pairwise
from pathlib import Path

import numpy as np

from dsguide.errors import UserError
from dsguide.filtering import zero_phase_lowpass
from dsguide.scene import default_scene
from dsguide.study.authors import PLANE_X, recorded_trials, shipped_log, study_folder
from dsguide.study.calibration import time_in_bands
from dsguide.study.protocol import Population, StudyContext, blocks, learn, scene_demonstrations, schedule
from dsguide.study.recorded_robot import commanded_path, robot_stall, stalled_samples
from dsguide.teleop.trial import TrialLog

ZONE = 0.2
"""The hazard acts while the robot is closer than this to the goal [m]."""
BEFORE = 0.3
"""A stall's distance is read this long before it starts [s] (a stalled robot's distance grows by definition)."""
BANDS = (0.0, 0.05, 0.10, 0.20, 0.30, math.inf)
"""Distance-to-goal bands [m] of the pace comparison (part 5)."""
DISTANCE = "command distance"
"""The robot-command distance ``d``, the first covariate (part 2)."""
COVARIATES = ("command speed", "command acceleration", "command jerk", "robot speed", "robot acceleration", "lateral offset")
"""The other candidate covariates of a stall hazard (part 2): the command's and the robot's motion (differentiated
after a :data:`MOTION_CUTOFF` zero-phase low-pass), and how far beside the goal the robot is (horizontally)."""
OFF_PLANE_MM = 10.0
"""A robot this far from its task plane [mm] has been pushed out of it (part 4: the stalled arm is)."""
MOTION_CUTOFF = 5.0
"""Low-pass cut-off [Hz] of the positions before they are differentiated for the covariates."""

scene = default_scene()
logs = Path(__file__).resolve().parents[1] / "data" / "real_study_free" / "logs"
if not logs.is_dir():
    raise SystemExit(f"{logs}: not found; run this example from a clone of dsguide (the real logs ship with it)")
if len(sys.argv) > 1:
    try:
        study_folder(sys.argv[1])
    except UserError as e:
        raise SystemExit(f"robot_stalls: {e}") from None


def covariates(log: TrialLog) -> dict:
    """Per sample, the :data:`DISTANCE` and the :data:`COVARIATES` of a log."""
    dt = float(np.median(np.diff(log.t)))
    cmd = commanded_path(log, scene.beta)
    out = {DISTANCE: np.linalg.norm(log.xr - cmd, axis=1)}
    for who, x in (("command", cmd), ("robot", log.xr)):
        v = np.gradient(zero_phase_lowpass(x, 1.0 / dt, MOTION_CUTOFF, 2), dt, axis=0)
        a = np.gradient(v, dt, axis=0)
        out[f"{who} speed"], out[f"{who} acceleration"] = np.linalg.norm(v, axis=1), np.linalg.norm(a, axis=1)
        if who == "command":
            out["command jerk"] = np.linalg.norm(np.gradient(a, dt, axis=0), axis=1)
    out["lateral offset"] = np.abs(log.xr[:, 0] - scene.goal[0])
    return out


def band_times(log: TrialLog) -> np.ndarray:
    """Time [s] the robot spends in each of the :data:`BANDS` of distance from the goal."""
    return time_in_bands(log.xr, scene.goal, BANDS, 1.0 / float(np.median(np.diff(log.t))))


def stall_chance(c: float, p: int, x: np.ndarray, dt: float) -> float:
    """The chance that the hazard ``c x^p`` stalls a robot exposed to the covariate values ``x``, ``dt`` apart."""
    return 1.0 - math.exp(-c * float((x**p).sum()) * dt)


# 1. the recorded stalls
exposure, events, recorded = [], [], []  # per log: the covariates near the goal before a stall; per stall: their values
print("recorded free-mode trials with a stall (onset from the trial's start):")
for path in sorted(logs.glob("*.csv")):
    log = TrialLog.load(path)
    dt = float(np.median(np.diff(log.t)))
    cov = covariates(log)
    gap = cov[DISTANCE]
    near = np.linalg.norm(log.xr - scene.goal, axis=1) < ZONE
    onset = robot_stall(log, scene.beta)
    end = len(log) if math.isnan(onset) else int(np.searchsorted(log.t - log.t[0], onset)) - round(BEFORE / dt)
    exposure.append(({name: v[:end][near[:end]] for name, v in cov.items()}, dt))
    row = {"file": path.name, "outcome": log.meta["outcome"], "stall_s": None if math.isnan(onset) else onset}
    if not math.isnan(onset):
        k = int(np.searchsorted(log.t - log.t[0], onset))
        before = max(0, k - round(BEFORE / dt))
        row.update(robot_m=[round(float(v), 3) for v in log.xr[k]],
                   goal_distance_mm=1e3 * float(np.linalg.norm(log.xr[k] - scene.goal)),
                   descent_mm_s=-1e3 * float(log.vr[before, -1]), command_gap_mm=1e3 * float(gap[k]))  # fmt: skip
        row["still_share_after"] = float(np.mean(stalled_samples(log, scene.beta)[k:]))  # sample k + 1 on
        if near[k]:
            events.append({name: v[before] for name, v in cov.items()})
        y, z = row["robot_m"]
        print(f"  {path.name:14s} {log.meta['outcome']:8s} {onset:5.1f} s, robot ({y:.3f}, {z:.3f}), "
              f"{row['goal_distance_mm']:3.0f} mm from the goal, descending at {max(row['descent_mm_s'], 0.0):3.0f} mm/s, "
              f"command {row['command_gap_mm']:3.0f} mm away; stalled for {100 * row['still_share_after']:3.0f} % "
              "of the rest")  # fmt: skip
    recorded.append(row)
failed = [r for r in recorded if r["outcome"] != "goal"]
succeeded = [r for r in recorded if r["outcome"] == "goal"]
print(f"  stalls: {sum(r['stall_s'] is not None for r in failed)} of {len(failed)} failed trials, "
      f"{sum(r['stall_s'] is not None for r in succeeded)} of {len(succeeded)} successful")  # fmt: skip


# 2. the hazard c x^p, by maximum likelihood: c = events / integral of x^p over the exposure
def fit_hazard(name: str, p: int) -> dict:
    """``c`` and the log-likelihood of the stall hazard ``c x^p`` of covariate ``name`` on the free-mode logs."""
    integral = sum(float((x[name] ** p).sum()) * dt for x, dt in exposure)
    c = len(events) / integral
    return {"c": c, "log_likelihood": sum(math.log(c * e[name] ** p) for e in events) - c * integral}


hazards = {}
print(f"stall hazard c d^p while the robot is within {ZONE:g} m of the goal ({len(events)} stalls there):")
for p in range(4):
    hazards[p] = fit_hazard(DISTANCE, p)
    print(f"  p = {p}: c = {hazards[p]['c']:.4g}, log-likelihood {hazards[p]['log_likelihood']:.2f}")
best = max(hazards, key=lambda p: hazards[p]["log_likelihood"])
other_hazards: dict = {}
print("  other covariates x, hazard c x^p:")
for name in COVARIATES:
    for p in (1, 2):
        other_hazards[f"{name}^{p}"] = {"covariate": name, "p": p, **fit_hazard(name, p)}
        print(f"    {name}, p = {p}: log-likelihood {other_hazards[f'{name}^{p}']['log_likelihood']:.2f}")

# 3. the simulated participants' robot-command distance near the goal, and what the best hazard would stall
population = Population.resolve("calibrated")
context = StudyContext(scene, learn(scene_demonstrations(scene), attractor=scene.goal).model, population, 0)
by_condition: dict = {}
pace: dict = {"simulated": {}, "recorded": {}}  # part 5: band times of the successful trials
for block in blocks(schedule(12, 3, 0)):
    for spec, result in context.trials(block):  # the study's trials, as `dsguide study` runs them
        log = result.log
        gap = np.linalg.norm(log.xr - commanded_path(log, scene.beta), axis=1)[np.linalg.norm(log.xr - scene.goal, axis=1) < ZONE]
        dt = float(log.t[1] - log.t[0])
        stall = stall_chance(hazards[best]["c"], best, gap, dt)
        if spec.kind == "main":  # as the study's statistics: the familiarisation trials are not counted
            by_condition.setdefault(spec.condition, []).append((result.success, float(gap.mean()) if gap.size else 0.0, stall))
            if result.success:
                pace["simulated"].setdefault(spec.condition, []).append(band_times(log))
simulated = {}
print(f"calibrated simulated participants (the study's seed 0, its 36 main trials per condition), within {ZONE:g} m of the "
      f"goal, hazard p = {best}:")  # fmt: skip
for c, trials in by_condition.items():
    success, gap, stall = (np.array(v, dtype=float) for v in zip(*trials, strict=True))
    simulated[c] = {"success": success.mean(), "mean_gap_mm": 1e3 * gap.mean(), "would_stall": stall.mean(),
                    "success_with_stalls": float(np.mean(success * (1.0 - stall)))}  # fmt: skip
    print(f"  {c}: success {100 * success.mean():3.0f} %, robot-command distance {1e3 * gap.mean():3.0f} mm, would stall "
          f"{100 * stall.mean():3.0f} %, success with stalls {100 * simulated[c]['success_with_stalls']:3.0f} %")  # fmt: skip


# 4. the authors' 120 real trials (optional): stalls per condition, and what the free-mode hazard predicts
def authors_trials(root: Path):
    """``(condition, success, log, off_plane)`` of every trial in a checkout of the authors' repository, at 100 Hz as
    shipped; ``off_plane`` is how far the robot is from the task plane its command keeps to [m]."""
    for tr in recorded_trials(root):
        log, x = shipped_log(tr, scene.beta)
        yield tr.condition, tr.success, log, np.abs(x - PLANE_X)


guided = {}
if len(sys.argv) > 1:
    c, p = hazards[best]["c"], best
    print(f"the authors' trials in {sys.argv[1]}: stalls, and the free-mode hazard's prediction from each trial's distance")
    off_plane = {"stalled, after the onset": [], "stalled, before it": [], "successful, no stall": []}
    for label, success, log, off in authors_trials(Path(sys.argv[1])):
        onset = robot_stall(log, scene.beta)
        if not math.isnan(onset):
            k = round(onset * 100.0)
            off_plane["stalled, after the onset"].append(1e3 * float(off[k:].max()))
            off_plane["stalled, before it"].append(1e3 * float(off[:k].max()))
        elif success:
            off_plane["successful, no stall"].append(1e3 * float(off.max()))
        cov = covariates(log)
        gap = cov[DISTANCE]
        near = np.linalg.norm(log.xr - scene.goal, axis=1) < ZONE
        end = len(log) if math.isnan(onset) else round(onset * 100.0) - round(BEFORE * 100.0)
        g = gap[:end][near[:end]]
        entry = guided.setdefault(label, {"trials": 0, "failed": [0, 0], "successful": [0, 0], "predicted": 0.0,
                                          "mean_gap_mm": []})  # fmt: skip
        entry["trials"] += 1
        entry["successful" if success else "failed"][1] += 1
        entry["successful" if success else "failed"][0] += int(not math.isnan(onset))
        entry["predicted"] += stall_chance(c, p, g, 0.01)  # the logs are at 100 Hz
        entry["mean_gap_mm"].append(1e3 * float(gap[near].mean()) if near.any() else math.nan)
        for key, h in other_hazards.items():
            entry.setdefault("predicted_by", {}).setdefault(key, 0.0)
            entry["predicted_by"][key] += stall_chance(h["c"], h["p"], cov[h["covariate"]][:end][near[:end]], 0.01)
        if success:
            pace["recorded"].setdefault(label, []).append(band_times(log))
    for label, e in guided.items():
        e["mean_gap_mm"] = float(np.nanmedian(e["mean_gap_mm"]))
        stalls = e["failed"][0] + e["successful"][0]
        print(f"  {label}: stalls in {e['failed'][0]} of {e['failed'][1]} failed and {e['successful'][0]} of "
              f"{e['successful'][1]} successful trials ({100 * stalls / e['trials']:.0f} %), predicted "
              f"{100 * e['predicted'] / e['trials']:.0f} %; robot-command distance near the goal "
              f"{e['mean_gap_mm']:.0f} mm (median)")  # fmt: skip
    print("  predicted stall shares FR / OL / FL / VS by the other covariates' free-mode hazards:")
    for key, h in other_hazards.items():
        share = {c: 100 * guided[c]["predicted_by"][key] / guided[c]["trials"] for c in ("FR", "OL", "FL", "VS")}
        shares = " / ".join(f"{v:3.0f}" for v in share.values())
        print(f"    {key:24s} {shares} %  (free-mode log-likelihood {h['log_likelihood']:.2f})")
    print(f"  the robot's largest distance from the task plane (x = {PLANE_X} m, where its command keeps it) [mm]:")
    for key, v in off_plane.items():
        far = sum(d > OFF_PLANE_MM for d in v)
        print(f"    {key:26s} median {np.median(v):5.1f}, {min(v):4.1f}-{max(v):4.1f}; "
              f"beyond {OFF_PLANE_MM:.0f} mm in {far} of {len(v)}")  # fmt: skip

# 5. where the time of a successful trial goes, by distance from the goal: recorded against simulated
bands = [f"{100 * lo:.0f}-{100 * hi:.0f} cm" if math.isfinite(hi) else f"> {100 * lo:.0f} cm" for lo, hi in pairwise(BANDS)]
paces = {who: {c: np.median(v, axis=0).tolist() for c, v in rows.items()} for who, rows in pace.items()}
print(f"successful trials, median time [s] with the robot in each band of distance from the goal ({', '.join(bands)}):")
for c in ("VS", "OL", "FL", "FR"):
    for who, rows in paces.items():
        if c in rows:
            print(f"  {c} {who:9s} " + "  ".join(f"{v:5.2f}" for v in rows[c]))

results = {"recorded": recorded, "hazards": hazards, "other_hazards": other_hazards, "simulated": simulated,
           "authors_trials": guided, "off_plane_mm": off_plane if len(sys.argv) > 1 else None, "pace_bands": bands,
           "pace": paces}  # fmt: skip
Path("robot_stalls.json").write_text(json.dumps(results, indent=2))
print("wrote robot_stalls.json")
