"""Benchmark: the trial runner, in simulated seconds per wall-clock second at 1 kHz.

A novice on the default scene with each controller (VSDS, flow, open-loop impedance, free
mode); the peer is real time itself (a ratio of 1 would just keep up with a real 1 kHz
haptic loop). Trials that end early are repeated over seeds; the JSON has the median
ratio and its spread per controller.

Run: ``python benchmarks/bench_trial.py [--quick]``; writes ``benchmarks/results/bench_trial.json``.
Goal (issue 4): a VSDS trial at least 20 times faster than real time.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from _timing import machine_info, save
from dsguide import VSDS, FlowController, FreeMode, ImpedanceController, Tunnel, WorkspaceMapping
from dsguide.learning import learn
from dsguide.scene import default_scene
from dsguide.teleop.operators import Novice
from dsguide.teleop.trial import run_trial


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer trials (for a smoke run)")
    args = parser.parse_args(argv)
    seeds = range(3 if args.quick else 8)
    scene = default_scene()
    model = learn().model
    start = scene.starts["default"]
    mapping = WorkspaceMapping(scene.beta, start, np.zeros(2))
    makers = {
        "VSDS": lambda: VSDS(model, mapping, tunnel=Tunnel(enabled=False)),
        "flow": lambda: FlowController(model, mapping),
        "impedance": lambda: ImpedanceController(model, mapping),
        "free": lambda: FreeMode(2),
    }
    results = {"machine": machine_info(), "rate_hz": scene.device["rate"], "controllers": {}}
    for name, make in makers.items():
        ctrl = make()
        run_trial(scene, ctrl, Novice(), seed=0)  # warm-up
        ratios, ticks = [], []
        for seed in seeds:
            t0 = time.perf_counter()
            res = run_trial(scene, ctrl, Novice(), seed=seed)
            wall = time.perf_counter() - t0
            ratios.append(res.duration / wall)
            ticks.append(wall / len(res.log))
        q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
        entry = {
            "median_realtime_ratio": statistics.median(ratios),
            "iqr": q[2] - q[0],
            "median_tick_s": statistics.median(ticks),
            "n": len(ratios),
        }
        results["controllers"][name] = entry
        ratio, tick_us = entry["median_realtime_ratio"], entry["median_tick_s"] * 1e6
        print(f"{name:<10} {ratio:6.1f}x real time   ({tick_us:5.1f} us per 1 ms tick)")
    results["goals"] = {"vsds_trial_at_least_20x_real_time": results["controllers"]["VSDS"]["median_realtime_ratio"] >= 20.0}
    print(f"goals: {results['goals']}")
    print(f"saved {save('bench_trial', results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
