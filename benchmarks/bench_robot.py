"""Benchmark: the MuJoCo KUKA iiwa 14 as the remote robot — cost per tick, tracking error, whole trials.

In the same run:

- one follower tick (IK step, joint impedance, one MuJoCo step, the contact query) beside its
  parts' floor, MuJoCo's own ``mj_step`` of the same model (the peer: the physics alone), as a
  ratio; and beside the budget of a 1 kHz loop (1000 us);
- tracking error along the default demonstration at 0.1, 0.2 and 0.4 m/s (rms, p99, max);
- the paper's scenarios (normal execution, both refinement cases) with the ideal follower and
  with the arm: wall time, outcomes (must agree), and the arm's tracking error in the trials.

Run: ``python benchmarks/bench_robot.py [--quick]``; writes ``benchmarks/results/bench_robot.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from _timing import machine_info, save
from dsguide.learning import learn
from dsguide.robots import make_follower
from dsguide.robots.mujoco_arm import MujocoArm
from dsguide.scene import default_scene, dense_curve
from dsguide.teleop.scenarios import run_scenarios


def tick_costs(arm: MujocoArm, path: np.ndarray, repeat: int) -> dict:
    per = []
    for _ in range(repeat):
        arm.reset(path[0])
        t0 = time.perf_counter()
        for p in path:
            arm.step(p, 1e-3)
            arm.contact()
        per.append((time.perf_counter() - t0) / len(path))
    m, d = arm.model, arm.data
    raw = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(len(path)):
            mujoco.mj_step(m, d)
        raw.append((time.perf_counter() - t0) / len(path))
    q = statistics.quantiles(per, n=4) if len(per) > 1 else [per[0]] * 3
    return {
        "follower_tick_median_us": 1e6 * statistics.median(per),
        "follower_tick_iqr_us": 1e6 * (q[2] - q[0]),
        "mj_step_median_us": 1e6 * statistics.median(raw),
        "ratio_follower_over_mj_step": statistics.median(per) / statistics.median(raw),
        "share_of_1khz_budget": statistics.median(per) / 1e-3,
    }


def tracking(arm: MujocoArm, scene, speeds) -> dict:
    out = {}
    for v in speeds:
        path = dense_curve(scene.waypoints, v * 1e-3)
        arm.reset(path[0])
        for p in path:
            arm.step(p, 1e-3)
        s = arm.stats()
        out[f"{v:g}_m_s"] = {k: s[k] for k in ("tracking_error_rms_mm", "tracking_error_p99_mm", "tracking_error_max_mm")}
    return out


def outcomes(metrics: dict) -> dict:
    out = {}
    for key, v in metrics.items():
        out[key] = v["outcome"] if "outcome" in v else [v["before"]["outcome"], v["escape_outcome"], v["after"]["outcome"]]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = ap.parse_args()
    scene = default_scene()
    arm = MujocoArm(scene)
    path = dense_curve(scene.waypoints, 2e-4)
    res: dict = {"machine": machine_info(), "mujoco": mujoco.__version__}
    res["tick"] = tick_costs(arm, path, 3 if args.quick else 7)
    t = res["tick"]
    print(
        f"follower tick {t['follower_tick_median_us']:.0f} us (IQR {t['follower_tick_iqr_us']:.0f}); "
        f"mj_step alone {t['mj_step_median_us']:.1f} us; ratio {t['ratio_follower_over_mj_step']:.1f}x; "
        f"{100 * t['share_of_1khz_budget']:.0f} % of a 1 kHz tick"
    )
    res["tracking"] = tracking(arm, scene, (0.1, 0.2, 0.4))
    for v, s in res["tracking"].items():
        rms, p99, top = s["tracking_error_rms_mm"], s["tracking_error_p99_mm"], s["tracking_error_max_mm"]
        print(f"tracking at {v}: rms {rms:.2f} mm, p99 {p99:.2f}, max {top:.2f}")
    model = learn(attractor=scene.goal).model
    walls, runs = {}, {}
    for name, robot in (("ideal", None), ("mujoco", lambda sc: make_follower("mujoco", sc))):
        t0 = time.perf_counter()
        metrics, results = run_scenarios(scene, model, robot=robot)
        walls[name] = time.perf_counter() - t0
        runs[name] = (metrics, results)
    stats = [tr.log.meta["robot"] for r in runs["mujoco"][1].values() for tr in r.trials.values()]
    res["scenarios"] = {
        "wall_s": walls,
        "outcomes_ideal": outcomes(runs["ideal"][0]),
        "outcomes_mujoco": outcomes(runs["mujoco"][0]),
        "same_outcomes": outcomes(runs["ideal"][0]) == outcomes(runs["mujoco"][0]),
        "trials": len(stats),
        "simulated_s": float(sum(s["ticks"] for s in stats)) / 1000.0,
        "tracking_error_rms_mm": float(np.sqrt(np.mean([s["tracking_error_rms_mm"] ** 2 for s in stats]))),
        "tracking_error_max_mm": float(max(s["tracking_error_max_mm"] for s in stats)),
        "trial_tick_median_us": float(np.median([s["tick_cost_median_us"] for s in stats])),
        "collisions": sorted(
            {
                tr.log.meta["collision"]
                for r in runs["mujoco"][1].values()
                for tr in r.trials.values()
                if "collision" in tr.log.meta
            }
        ),
    }
    s = res["scenarios"]
    s["mujoco_realtime_ratio"] = s["simulated_s"] / walls["mujoco"]
    rms, top = s["tracking_error_rms_mm"], s["tracking_error_max_mm"]
    print(
        f"scenarios: ideal {walls['ideal']:.1f} s, mujoco {walls['mujoco']:.1f} s ({s['mujoco_realtime_ratio']:.1f}x real time), "
        f"same outcomes: {s['same_outcomes']}; tracking rms {rms:.2f} mm, max {top:.2f} mm; collisions: {s['collisions']}"
    )
    res["goals"] = {
        "follower_tick_within_half_a_1khz_tick": {
            "goal": 0.5,
            "value": t["share_of_1khz_budget"],
            "met": t["share_of_1khz_budget"] <= 0.5,
        },
        "same_outcomes_as_the_ideal_follower": {"goal": True, "value": s["same_outcomes"], "met": bool(s["same_outcomes"])},
        "tracking_rms_in_the_scenarios_mm": {"goal": 1.0, "value": rms, "met": rms <= 1.0},
    }
    print("wrote", save("bench_robot", res))


if __name__ == "__main__":
    main()
