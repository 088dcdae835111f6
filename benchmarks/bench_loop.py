"""Benchmark: the real-time haptic loop held at 1 kHz and 4 kHz, on an idle machine and with the other core loaded.

The native loop (``dsguide.rt.HapticLoop``) ticks the paper's VSDS on the simulated master
while a Python thread, as the browser app will, moves the operator's hand target along the
reference path at 20 Hz, reads the snapshot and drains the log. Each run lasts ``--seconds``
(60 by default, the issue's length). "Loaded" runs the project's fast test suite in a second
process beside the loop (restarted when it finishes), so both cores are busy. Reported per run:
ticks, lateness p50/p99/max, overruns (ticks that started more than a period late), watchdog
trips, whether every tripped tick left zero force (checked on the logged rows), and the time the
host took from this virtual machine meanwhile (steal time, ``/proc/stat``). Each run is made
with the loop thread on SCHED_FIFO (``HapticLoop``'s default when the system grants it) and on the
normal scheduler (``--scheduler``).

Run: ``python benchmarks/bench_loop.py [--seconds S] [--quick] [--scheduler both|fifo|normal] [--cpu N]
[--rates 1000,4000] [--conditions idle,loaded]``; writes ``benchmarks/results/bench_loop.json`` (or
``bench_loop_<label>.json`` with ``--label``). Goals (issue 10, idle core): p99 lateness under 50 us at
4 kHz, no overrun at 1 kHz.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from _timing import machine_info, save
from dsguide import VSDS, backend
from dsguide.learning import learn
from dsguide.rt import HapticLoop
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice

ROOT = Path(__file__).resolve().parents[1]
FAULT_OVERRUN = 4


class Load:
    """The fast test suite, run again and again in another process until stopped."""

    def __init__(self):
        self._stop = threading.Event()
        self._proc: subprocess.Popen | None = None
        self.runs = 0
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-m", "not slow", "-p", "no:cacheprovider"]
        while not self._stop.is_set():
            self._proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            self._proc.wait()
            self.runs += 1

    def __enter__(self):
        self._thread.start()
        time.sleep(2.0)  # let the suite get going
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            self._proc.wait()
        self._thread.join()


def steal_seconds() -> float:
    """CPU time the hypervisor took from this virtual machine so far, over all CPUs [s] (0 elsewhere)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def run(vsds: VSDS, rate: float, seconds: float, realtime: bool, cpu: int | None = None) -> dict:
    dev = MasterDevice(2)
    dev.reset(vsds.mapping.x_m0)
    vsds.reset(vsds.mapping.x_m0)
    path = vsds.mapping.to_master(vsds.curve_remote)
    loop = HapticLoop(vsds, dev, rate_hz=rate, log_seconds=seconds + 5.0, realtime=realtime, cpu=cpu)
    stolen = steal_seconds()
    with loop:
        t0 = time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds:
            s = (elapsed % 8.0) / 8.0  # sweep the path every 8 s, 1 cm off it
            p = path[min(int(s * len(path)), len(path) - 1)] + np.array([0.0, 0.01])
            loop.set_hand(p, 200.0, 5.0)
            loop.snapshot()
            loop.drain()
            time.sleep(0.05)
    stolen = steal_seconds() - stolen
    log = loop.log()
    t = loop.timing()
    tripped = (log.fault & FAULT_OVERRUN) != 0
    return {
        **{k: t[k] for k in ("ticks", "overruns", "watchdog_trips", "dropped_rows", "priority", "priority_error", "cpu")},
        "lateness_p50_us": t["lateness_p50_s"] * 1e6,
        "lateness_p99_us": t["lateness_p99_s"] * 1e6,
        "lateness_max_us": t["lateness_max_s"] * 1e6,
        "logged_rows": len(log),
        "tripped_rows": int(tripped.sum()),
        "tripped_rows_zero_force": bool((log.uc[tripped] == 0.0).all()),
        "max_force_n": float(np.linalg.norm(log.uc, axis=1).max()) if len(log) else 0.0,
        "host_steal_ms": stolen * 1e3,  # /proc/stat: time the host ran something else on our vCPUs
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each run [s] (default 60)")
    parser.add_argument("--quick", action="store_true", help="2 s runs, idle only")
    parser.add_argument(
        "--scheduler",
        choices=("both", "fifo", "normal"),
        default="both",
        help="the loop thread on SCHED_FIFO (HapticLoop's default, when granted), on the normal scheduler, or both",
    )
    parser.add_argument("--label", default="", help="save as bench_loop_<label>.json (keeps the full run's file)")
    parser.add_argument("--cpu", type=int, default=None, help="pin the loop thread to this CPU (default: not pinned)")
    parser.add_argument("--rates", default="1000,4000", help="comma-separated loop rates [Hz] (default 1000,4000)")
    parser.add_argument("--conditions", default="idle,loaded", help="idle, loaded or both (default idle,loaded)")
    args = parser.parse_args(argv)
    if backend() != "native":
        print("bench_loop: the native core is not built (or DSGUIDE_BACKEND=python); nothing to measure", file=sys.stderr)
        return 1
    seconds = 2.0 if args.quick else args.seconds
    scene = default_scene()
    model = learn().model
    vsds = VSDS(model, scene.mapping(x_m0=np.zeros(2)))
    results: dict = {"machine": machine_info(), "seconds": seconds, "runs": {}}
    schedulers = ("fifo", "normal") if args.scheduler == "both" else (args.scheduler,)
    conditions = ("idle",) if args.quick else tuple(c.strip() for c in args.conditions.split(","))
    rates = tuple(float(r) for r in args.rates.split(","))
    for condition in conditions:
        for scheduler in schedulers:
            for rate in rates:
                realtime = scheduler == "fifo"
                if condition == "loaded":
                    with Load() as load:
                        r = run(vsds, rate, seconds, realtime, args.cpu)
                    r["load_suite_runs"] = load.runs
                else:
                    r = run(vsds, rate, seconds, realtime, args.cpu)
                results["runs"][f"{condition}_{scheduler}_{int(rate)}"] = r
                got = f"FIFO {r['priority']}" if r["priority"] else "normal" + (f" ({r['priority_error']})" if realtime else "")
                print(
                    f"{condition:6s} {got:8s} {rate:5.0f} Hz {seconds:g} s: {r['ticks']} ticks  "
                    f"lateness p50 {r['lateness_p50_us']:.1f} us  p99 {r['lateness_p99_us']:.1f} us  "
                    f"max {r['lateness_max_us']:.0f} us  overruns {r['overruns']}  "
                    f"watchdog {r['watchdog_trips']} (zero force on all: {r['tripped_rows_zero_force']})  "
                    f"max force {r['max_force_n']:.1f} N  host steal {r['host_steal_ms']:.0f} ms"
                )
    runs = results["runs"]
    best = schedulers[0]  # the goals are judged on the loop as HapticLoop runs it by default
    results["goals"] = {"scheduler": best, "watchdog_rows_zero_force": all(r["tripped_rows_zero_force"] for r in runs.values())}
    if f"idle_{best}_1000" in runs:
        results["goals"]["idle_no_overrun_at_1kHz"] = runs[f"idle_{best}_1000"]["overruns"] == 0
    if f"idle_{best}_4000" in runs:
        results["goals"]["idle_p99_lateness_under_50us_at_4kHz"] = runs[f"idle_{best}_4000"]["lateness_p99_us"] < 50.0
    print(f"goals: {results['goals']}")
    print(f"saved {save('bench_loop' + (f'_{args.label}' if args.label else ''), results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
