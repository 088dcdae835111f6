"""Benchmark: a Force Dimension device driven by the Python loop and by the native real-time loop.

Both loops drive the same device, the Force Dimension adapter over the test suite's fake SDK
library (``tests/fake_fdsdk``: the DHD calls over a simulated point mass), with the paper's VSDS:
:func:`dsguide.devices.run_loop` (Python: the vendor's Python bindings, one ``dhdGetPosition`` /
``dhdGetLinearVelocity`` / ``dhdSetForce`` through ctypes per tick, paced by sleep-then-spin) and
:func:`dsguide.devices.run_native` (the native loop calls the same C functions from its own thread,
SCHED_FIFO where granted). The runs alternate (Python, native, Python, ...) so that both see the
same machine. Reported per run: ticks, achieved rate, lateness p50/p99/max, overruns (ticks that
started more than a period late), the host's steal time; and per rate the ratio Python / native of
the median overruns and p99.

Run: ``python benchmarks/bench_fd_loop.py [--seconds S] [--repeat R] [--rates 1000,4000] [--quick]``;
writes ``benchmarks/results/bench_fd_loop.json`` (``DSGUIDE_BENCH_OUT`` overrides the folder).
Needs the native core, a C compiler and ``forcedimension-core`` (the Python loop's bindings).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from _timing import machine_info, save
from bench_loop import steal_seconds
from dsguide import VSDS, backend
from dsguide.devices import ForceDimensionDevice, run_loop, run_native
from dsguide.learning import learn
from dsguide.scene import default_scene

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import fake_fdsdk  # noqa: E402  (the test suite's fake SDK)


def one(which: str, vsds: VSDS, rate: float, seconds: float) -> dict:
    dev = ForceDimensionDevice(axes=(1, 2), rate_hz=rate, ramp_s=0.0)
    stolen = steal_seconds()
    run = run_native if which == "native" else run_loop
    res = run(vsds, dev, seconds=seconds)
    stolen = steal_seconds() - stolen
    t = res.timing
    if res.error:
        raise RuntimeError(f"{which} at {rate:g} Hz: {res.error}")
    return {
        "loop": which,
        "rate_hz": rate,
        "seconds": seconds,
        "ticks": int(t["ticks"]),
        "achieved_hz": float(t["rate_hz"]),
        "lateness_p50_us": 1e6 * t["lateness_p50_s"],
        "lateness_p99_us": 1e6 * t["lateness_p99_s"],
        "lateness_max_us": 1e6 * t["lateness_max_s"],
        "overruns": int(t["overruns"]),
        "scheduler": f"SCHED_FIFO {t['priority']}" if t.get("priority") else "normal",
        "max_force_n": float(np.linalg.norm(res.log.uc, axis=1).max()),
        "force_limit_n": dev.max_force,
        "host_steal_ms": stolen * 1e3,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each run [s] (default 20)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per loop and rate, alternated (default 3)")
    ap.add_argument("--rates", default="1000,4000", help="comma-separated loop rates [Hz]")
    ap.add_argument("--quick", action="store_true", help="1 s runs, one each (a smoke test)")
    args = ap.parse_args(argv)
    if backend() != "native":
        print("bench_fd_loop: the native core is not active (see `dsguide info`)", file=sys.stderr)
        return 2
    seconds, repeat = (1.0, 1) if args.quick else (args.seconds, args.repeat)
    rates = [float(r) for r in args.rates.split(",")]
    sdk = Path(tempfile.mkdtemp(prefix="fake_fdsdk_"))
    fake_fdsdk.build(sdk)
    os.environ["FDSDK"] = str(sdk)
    scene = default_scene()
    vsds = VSDS(learn(None, attractor=scene.goal).model, scene.mapping())
    runs = []
    for rate in rates:
        for k in range(repeat):
            for which in ("python", "native"):
                r = one(which, vsds, rate, seconds)
                runs.append(r)
                late = f"{r['lateness_p50_us']:.1f}/{r['lateness_p99_us']:.1f}/{r['lateness_max_us']:.0f} us"
                print(
                    f"{which:>6} {rate:6.0f} Hz run {k + 1}: {r['ticks']} ticks ({r['achieved_hz']:.0f} Hz), lateness "
                    f"p50/p99/max {late}, {r['overruns']} overruns, {r['scheduler']}, steal {r['host_steal_ms']:.0f} ms"
                )
    summary = []
    for rate in rates:
        med = {}
        for which in ("python", "native"):
            rs = [r for r in runs if r["rate_hz"] == rate and r["loop"] == which]
            med[which] = {
                "overruns_median": statistics.median(r["overruns"] for r in rs),
                "lateness_p99_us_median": statistics.median(r["lateness_p99_us"] for r in rs),
                "achieved_hz_median": statistics.median(r["achieved_hz"] for r in rs),
            }
        row = {"rate_hz": rate, **{f"{w}_{k}": v for w, m in med.items() for k, v in m.items()}}
        row["overruns_ratio_python_over_native"] = med["python"]["overruns_median"] / max(med["native"]["overruns_median"], 1)
        row["p99_ratio_python_over_native"] = med["python"]["lateness_p99_us_median"] / max(
            med["native"]["lateness_p99_us_median"], 1e-3
        )
        summary.append(row)
        print(
            f"{rate:6.0f} Hz medians: overruns python {med['python']['overruns_median']:g} / native "
            f"{med['native']['overruns_median']:g}; p99 python {med['python']['lateness_p99_us_median']:.1f} us / native "
            f"{med['native']['lateness_p99_us_median']:.1f} us (x{row['p99_ratio_python_over_native']:.0f})"
        )
    goals = {  # the native loop on hardware holds what it holds on the simulated master (bench_loop's goals)
        f"native_p99_lateness_under_50us_at_{r['rate_hz']:g}Hz": r["native_lateness_p99_us_median"] < 50.0 for r in summary
    }
    native = [r for r in runs if r["loop"] == "native"]
    goals["native_never_over_the_force_limit"] = all(r["max_force_n"] <= r["force_limit_n"] + 1e-9 for r in native)
    print(f"goals: {goals}")
    payload = {"machine": machine_info(), "seconds": seconds, "repeat": repeat, "runs": runs, "summary": summary, "goals": goals}
    print(f"saved {save('bench_fd_loop', payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
