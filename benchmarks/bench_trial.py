"""Benchmark: a simulated trial, in simulated seconds per wall-clock second at 1 kHz, and `dsguide study`.

A novice on the default scene with each controller (VSDS, flow, open-loop impedance, free
mode), three ways in the same run: the whole trial in the native core (``run_trial`` on the
native backend: hand, controller, device and checks in C++), the Python trial loop ticking the
native controllers (``native=False`` for the loop), and the Python reference (Python loop and
Python controllers). The peer is real time itself: a ratio of 1 just keeps up with a 1 kHz
haptic loop. Each ratio includes the trial's set-up (the operator's plan and noise, the log).
Then ``dsguide study`` with its defaults (12 participants, 192 trials) is timed as a command on
both backends (``DSGUIDE_BACKEND``), unless ``--quick``.

Run: ``python benchmarks/bench_trial.py [--quick]``; writes ``benchmarks/results/bench_trial.json``.
Goals (issue 10): a VSDS trial at least 500 times faster than real time; ``dsguide study`` under 10 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from _timing import machine_info, save
from dsguide import VSDS, FlowController, FreeMode, ImpedanceController, Tunnel, backend
from dsguide.learning import learn
from dsguide.scene import default_scene
from dsguide.teleop.operators import Novice
from dsguide.teleop.trial import run_trial

GOALS = {"vsds_native_realtime_ratio": 500.0, "study_seconds": 10.0}


def ratios(scene, make, seeds, *, native_controller: bool, native_loop: bool) -> dict:
    ctrl = make(native_controller)
    run_trial(scene, ctrl, Novice(), seed=0, native=native_loop)  # warm-up
    out, ticks = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        res = run_trial(scene, ctrl, Novice(), seed=seed, native=native_loop)
        wall = time.perf_counter() - t0
        out.append(res.duration / wall)
        ticks.append(wall / len(res.log))
    q = statistics.quantiles(out, n=4) if len(out) > 1 else [out[0]] * 3
    return {"median_realtime_ratio": statistics.median(out), "iqr": q[2] - q[0], "median_tick_s": statistics.median(ticks)}


def time_study(backend_name: str) -> float:
    """Wall seconds of ``dsguide study`` with its defaults, as a fresh command on one backend."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "DSGUIDE_BACKEND": backend_name}
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "dsguide", "study", "--out", os.path.join(tmp, "s"), "--quiet"],
            check=True,
            env=env,
            stdout=subprocess.DEVNULL,
        )
        return time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer trials, no study (a smoke run)")
    args = parser.parse_args(argv)
    seeds = range(3 if args.quick else 8)
    scene = default_scene()
    model = learn().model
    mapping = scene.mapping()
    makers = {
        "VSDS": lambda nat: VSDS(model, mapping, tunnel=Tunnel(enabled=False), native=nat),
        "flow": lambda nat: FlowController(model, mapping, native=nat),
        "impedance": lambda nat: ImpedanceController(model, mapping, native=nat),
        "free": lambda nat: FreeMode(2, native=nat),
    }
    native = backend() == "native"
    ways = {"python_reference": (False, False)}
    if native:
        ways = {"native_trial": (True, True), "python_loop_native_controller": (True, False), **ways}
    results: dict = {"machine": machine_info(), "backend": backend(), "rate_hz": scene.device["rate"], "controllers": {}}
    for name, make in makers.items():
        entry = {way: ratios(scene, make, seeds, native_controller=c, native_loop=lp) for way, (c, lp) in ways.items()}
        if native:
            entry["ratio_native_to_reference"] = (
                entry["native_trial"]["median_realtime_ratio"] / entry["python_reference"]["median_realtime_ratio"]
            )
        results["controllers"][name] = entry
        cells = "   ".join(f"{way} {e['median_realtime_ratio']:7.1f}x" for way, e in entry.items() if isinstance(e, dict))
        print(f"{name:<10} {cells}   (real time = 1x)")
    goals = {}
    if native:
        goals["vsds_trial_at_least_500x_real_time"] = (
            results["controllers"]["VSDS"]["native_trial"]["median_realtime_ratio"] >= GOALS["vsds_native_realtime_ratio"]
        )
    if not args.quick:
        study = {b: time_study(b) for b in (("native", "python") if native else ("python",))}
        results["study_default_seconds"] = study
        print("dsguide study (defaults): " + "   ".join(f"{b} {s:.1f} s" for b, s in study.items()))
        if native:
            results["study_ratio_python_to_native"] = study["python"] / study["native"]
            goals["study_under_10s"] = study["native"] < GOALS["study_seconds"]
    results["goals"] = goals
    print(f"goals: {goals}")
    print(f"saved {save('bench_trial', results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
