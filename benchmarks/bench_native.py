"""Benchmark of the native core (issue 10): the VSDS tick in C++, a call from Python, the Python
reference, the scaling with the number of attractors, and the real-time loop's lateness.

Run: ``python benchmarks/bench_native.py [--quick] [--seconds S]``. Prints a table and writes
``benchmarks/results/bench_native.json`` (medians, spreads, machine) and, unless ``--quick``,
``docs/img/native_tick_scaling.png``. Ratios are measured in the same run; the loop's lateness is
reported at 1 kHz and 4 kHz with the simulated device (``--seconds`` each, 10 s by default; the
issue's 60 s with ``--seconds 60``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from _timing import fmt, machine_info, measure, save
from dsguide import VSDS, LinearDS, Tunnel, WorkspaceMapping, backend
from dsguide.learning import learn
from dsguide.native import native_core
from dsguide.rt import HapticLoop
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice

PEER_N = (20, 50, 200)
"""Attractor counts at which the authors' tick is measured (``--peer-src``)."""
GOALS = {"tick_N50_in_loop_us": 1.0, "python_call_us": 2.0}


def straight_vsds(n_attractors: int, native: bool) -> VSDS:
    """A VSDS along a straight linear-DS path with about ``n_attractors`` attractors (scaling runs)."""
    start, goal = np.array([0.0, 0.0]), np.array([0.4, 0.1])
    length = float(np.linalg.norm(goal - start))
    return VSDS(
        LinearDS(goal),
        WorkspaceMapping(1 / 3, start, np.zeros(2)),
        spacing=length / n_attractors,
        tunnel=Tunnel(enabled=False),
        native=native,
    )


def tick_times(ctrl_native: VSDS, ctrl_python: VSDS, x, v, quick: bool) -> dict:
    core = native_core()
    in_loop, in_loop_cpu = core.time_vsds_tick(ctrl_native.native_twin(), x, v, 2000 if quick else 20000, 5 if quick else 15)
    call = measure(lambda: ctrl_native.tick(0.0, x, v), repeat=7 if quick else 15, number=200 if quick else 2000)
    ref = measure(lambda: ctrl_python.tick(0.0, x, v), repeat=7 if quick else 15, number=50 if quick else 500)
    return {"in_loop_s": in_loop, "in_loop_cpu_s": in_loop_cpu, "python_call": call, "python_reference": ref}


def authors_tick(peer_src: str | None, quick: bool) -> dict:
    """The authors' per-tick code beside dsguide's on the same springs (benchmarks/_peer.py), or why not."""
    if not peer_src:
        print("the authors' C++ tick: not measured (pass --peer-src DIR, a checkout of their repository)")
        return {"measured": False, "why": "no --peer-src"}
    import tempfile

    import _peer

    with tempfile.TemporaryDirectory() as tmp:
        exe = _peer.build(Path(peer_src), Path(tmp))
        rows = [_peer.measure(exe, straight_vsds(N, True), 2000 if quick else 20000, 5 if quick else 15) for N in PEER_N]
    for r in rows:
        same = "same numbers" if r["same_numbers"] else "DIFFERENT numbers (not comparable)"
        print(
            f"the authors' tick, N={r['N']:4d}: {r['peer_tick_us']:7.3f} us, dsguide {r['dsguide_tick_us']:6.3f} us in the same "
            f"process: x {r['ratio_peer_to_dsguide']:.1f} ({same}: |dF| <= {r['max_force_diff_N']:.1e} N over "
            f"{r['states_compared']} states)"
        )
    return {
        "measured": all(r["same_numbers"] for r in rows),
        "source": str(peer_src),
        "rows": rows,
        "tolerance_N": _peer.FORCE_TOLERANCE_N,
    }


def eq10_floor(quick: bool) -> dict:
    """dsguide's tick against a minimal eq. 10 loop (benchmarks/native/floor_tick.cpp), interleaved in one process.

    Both are compiled here with the core's own flags (CMakeLists.txt), on the springs of straight paths of
    :data:`PEER_N` attractors, terminal blend and tunnel off; the two must give the same forces to
    ``_peer.FORCE_TOLERANCE_N``.
    """
    import shutil
    import statistics
    import subprocess
    import tempfile

    import _peer

    cxx = shutil.which("c++") or shutil.which("g++")
    if cxx is None:
        print("the eq. 10 floor: not measured (no C++ compiler)")
        return {"measured": False, "why": "no C++ compiler"}
    root = Path(__file__).resolve().parents[1]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "floor_tick"
        source = root / "benchmarks/native/floor_tick.cpp"
        subprocess.run([cxx, *_peer.CORE_FLAGS, f"-I{root / 'src/native'}", str(source), "-o", str(exe)],
                       check=True, capture_output=True, text=True)  # fmt: skip
        repeats, n_batches = (2000, 5) if quick else (20000, 21)
        for N in PEER_N:
            n_att, df, dw, compared, batches = _peer.run_harness(exe, straight_vsds(N, True), repeats, n_batches)
            ratios = [b / a for a, b in batches]
            rows.append({
                "N": n_att,
                "floor_tick_us": statistics.median(a for a, _ in batches) * 1e6,
                "dsguide_tick_us": statistics.median(b for _, b in batches) * 1e6,
                "ratio_dsguide_to_floor": statistics.median(ratios),
                "ratio_spread": [min(ratios), max(ratios)],
                "max_force_diff_N": df,
                "max_closeness_diff": dw,
                "states_compared": compared,
                "same_numbers": df <= _peer.FORCE_TOLERANCE_N and dw <= _peer.CLOSENESS_TOLERANCE,
            })  # fmt: skip
    for r in rows:
        same = "same numbers" if r["same_numbers"] else "DIFFERENT numbers"
        ns = f"{r['floor_tick_us'] * 1e3:6.0f} ns, dsguide {r['dsguide_tick_us'] * 1e3:6.0f} ns"
        print(f"minimal eq. 10 loop, N={r['N']:4d}: {ns}: "
              f"dsguide / floor {r['ratio_dsguide_to_floor']:.2f} [{r['ratio_spread'][0]:.2f}, {r['ratio_spread'][1]:.2f}] "
              f"({same}: |dF| <= {r['max_force_diff_N']:.1e} N)")  # fmt: skip
    return {"measured": all(r["same_numbers"] for r in rows), "flags": list(_peer.CORE_FLAGS), "rows": rows}


def loop_lateness(vsds: VSDS, rate: float, seconds: float) -> dict:
    dev = MasterDevice(2, workspace=[0.5, 0.5])
    dev.reset(vsds.mapping.x_m0)
    vsds.reset(vsds.mapping.x_m0)
    loop = HapticLoop(vsds, dev, rate_hz=rate, log_seconds=max(2.0 * seconds, 1.0))
    with loop:
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            time.sleep(0.05)
            loop.snapshot()  # a display-rate reader, as the app will be
            loop.drain()
    t = loop.timing()
    return {
        k: t[k]
        for k in (
            "ticks",
            "overruns",
            "watchdog_trips",
            "dropped_rows",
            "priority",
            "lateness_p50_s",
            "lateness_p99_s",
            "lateness_max_s",
        )
    }


def lmds_query_times(model, quick: bool, bandwidth: float) -> dict:
    """One-point velocity + variance: native, Python, and the dense ``P k`` product alone (numpy) as a floor."""
    core = model.native_twin()
    xq = model.X[model.n_points // 3] + np.array([0.003, -0.002])
    native_s, native_cpu_s = core.time_query(xq, 200 if quick else 2000, 5 if quick else 15)
    ref = measure(lambda: (model(xq), model.variance(xq)), repeat=5 if quick else 15, number=50 if quick else 300)
    P, k = model.gp.precision, model.gp.kernel_vector(xq)
    matvec = measure(lambda: P @ k, repeat=5 if quick else 15, number=200 if quick else 2000)
    # the query's floor: it reads the rows of P of the near points once (8 bytes each), at best as fast
    # as this machine's L2 cache streams them (bandwidth, from stream_bandwidth)
    near = core.near_count(xq)
    n_read = near * model.n_points
    # how local are the truncated weights? (queries near the data)
    rng = np.random.default_rng(0)
    idx = rng.integers(model.n_points, size=100)
    Q = model.X[idx] + rng.normal(0, 0.01, (100, model.dim))
    W = model.gp.weights(Q)
    on = np.abs(W) >= model.weight_cut
    reach = [np.linalg.norm(model.X[on[i]] - Q[i], axis=1).max() for i in range(len(Q)) if on[i].any()]
    return {
        "M": model.n_points,
        "native_query_us": native_s * 1e6,
        "native_query_cpu_us": native_cpu_s * 1e6,
        "python_query_us": ref["median_s"] * 1e6,
        "dense_matvec_us": matvec["median_s"] * 1e6,
        "near_points": near,
        "P_bytes_read": 8 * n_read,
        "l2_stream_GBps": bandwidth / 1e9,
        "l2_floor_us": 8 * n_read / bandwidth * 1e6,
        "weights_nonzero": float(on.sum(axis=1).mean()),
        "weights_reach_m": float(np.median(reach)) if reach else 0.0,
    }


def stream_bandwidth(quick: bool) -> float:
    """Bytes per second numpy's dot streams from two L2-resident vectors of 256 kB each (the query's floor)."""
    a, b = np.random.default_rng(1).random((2, 32768))
    t = measure(lambda: a @ b, repeat=5 if quick else 15, number=200 if quick else 2000)
    return 16 * a.size / t["median_s"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--quick", action="store_true", help="a small run (the test suite's smoke test)")
    parser.add_argument("--seconds", type=float, default=None, help="seconds of each loop-lateness run (default 10, quick 1)")
    parser.add_argument(
        "--peer-src",
        metavar="DIR",
        help="a checkout of xhtsansiro/A_Dynamical-System-Approach-to-Shared-Control: "
        "its per-tick VSDS code is built, checked equal and timed beside dsguide's (else: not measured)",
    )
    args = parser.parse_args(argv)
    if args.peer_src and not Path(args.peer_src).expanduser().is_dir():
        parser.error(f"--peer-src {args.peer_src}: no such folder (a checkout of the authors' repository is expected)")
    if backend() != "native":
        print("bench_native: the native core is not built (or DSGUIDE_BACKEND=python); nothing to measure", file=sys.stderr)
        return 1
    seconds = args.seconds if args.seconds is not None else (1.0 if args.quick else 10.0)
    results: dict = {"machine": machine_info(), "jobs": []}
    scene = default_scene()
    model = learn().model
    mapping = scene.mapping(x_m0=np.zeros(2))
    a = VSDS(model, mapping, tunnel=Tunnel(enabled=False))
    b = VSDS(model, mapping, tunnel=Tunnel(enabled=False), native=False)
    i = a.n_attractors // 3
    x = a.attractors[i] + np.array([0.002, -0.001])
    v = np.array([0.03, 0.01])
    t = tick_times(a, b, x, v, args.quick)
    row = {
        "job": "VSDS tick, paper task",
        "N": a.n_attractors,
        "native_in_loop_us": t["in_loop_s"] * 1e6,
        "native_in_loop_cpu_us": t["in_loop_cpu_s"] * 1e6,
        "native_python_call_us": t["python_call"]["median_s"] * 1e6,
        "python_reference_us": t["python_reference"]["median_s"] * 1e6,
        "ratio_reference_to_native": t["python_reference"]["median_s"] / t["in_loop_s"],
    }
    results["jobs"].append(row)
    print(
        f"VSDS tick (N={row['N']})  native in C++ {fmt(t['in_loop_s'])}  from Python {fmt(t['python_call']['median_s'])}  "
        f"Python reference {fmt(t['python_reference']['median_s'])}  x {row['ratio_reference_to_native']:.0f}"
    )
    scaling = []
    for N in (10, 20, 50, 100, 200, 500) if not args.quick else (10, 50):
        na, nb = straight_vsds(N, True), straight_vsds(N, False)
        xs = na.attractors[len(na.attractors) // 2] + np.array([0.001, 0.001])
        tt = tick_times(na, nb, xs, v, True)
        native_us, python_us = tt["in_loop_s"] * 1e6, tt["python_reference"]["median_s"] * 1e6
        cpu_us = tt["in_loop_cpu_s"] * 1e6
        scaling.append({"N": na.n_attractors, "native_in_loop_us": native_us, "native_in_loop_cpu_us": cpu_us,
                        "python_reference_us": python_us})  # fmt: skip
        print(f"  N={na.n_attractors:4d}  native {native_us:7.3f} us (CPU {cpu_us:7.3f} us)   Python {python_us:7.1f} us")
    results["scaling"] = scaling
    results["eq10_floor"] = eq10_floor(args.quick)
    results["authors_tick"] = authors_tick(args.peer_src, args.quick)
    n50 = min(scaling, key=lambda r: abs(r["N"] - 50))
    lmds = []
    bandwidth = stream_bandwidth(args.quick)  # once per run: the floor of every M below
    for n_points in (200,) if args.quick else (80, 200, 420, 900, 1800, 2800):
        mdl = learn(n_points=n_points).model
        lmds.append(q := lmds_query_times(mdl, args.quick, bandwidth))
        print(
            f"LMDS velocity + variance, M={q['M']:4d}: native {q['native_query_us']:7.2f} us   "
            f"Python {q['python_query_us']:7.1f} us   x {q['python_query_us'] / q['native_query_us']:.1f}   "
            f"(dense P k alone {q['dense_matvec_us']:.2f} us; "
            f"{q['near_points']} near points read {q['P_bytes_read'] / 1024:.0f} kB of P: floor {q['l2_floor_us']:.2f} us "
            f"at {q['l2_stream_GBps']:.0f} GB/s; truncated weights non-zero {q['weights_nonzero']:.0f}, "
            f"reach {q['weights_reach_m'] * 100:.0f} cm)"
        )
    results["lmds_query"] = lmds
    loops = {}
    for rate in (1000.0, 4000.0):
        loops[str(int(rate))] = r = loop_lateness(VSDS(model, mapping, tunnel=Tunnel(enabled=False)), rate, seconds)
        print(
            f"loop {rate:6.0f} Hz for {seconds:g} s: {r['ticks']} ticks, lateness p50 {r['lateness_p50_s'] * 1e6:.1f} us, "
            f"p99 {r['lateness_p99_s'] * 1e6:.1f} us, max {r['lateness_max_s'] * 1e6:.0f} us, overruns {r['overruns']}, "
            f"watchdog {r['watchdog_trips']}, scheduler {'FIFO ' + str(r['priority']) if r['priority'] else 'normal'}"
        )
    results["loop"] = {"seconds": seconds, "rates": loops}
    near300 = min(lmds, key=lambda r: abs(r["M"] - 300))
    results["goals"] = {
        "lmds_query_M300_under_3us": near300["native_query_us"] <= 3.0,
        "vsds_tick_N50_in_loop_under_1us": n50["native_in_loop_us"] <= GOALS["tick_N50_in_loop_us"],
        "python_call_into_one_tick_under_2us": row["native_python_call_us"] <= GOALS["python_call_us"],
        "no_overrun_at_1kHz": loops["1000"]["overruns"] == 0,
        "p99_lateness_under_50us_at_4kHz": loops["4000"]["lateness_p99_s"] < 50e-6,
    }
    print(f"goals: {results['goals']}")
    if not args.quick:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 3.6), constrained_layout=True)
        Ns = [r["N"] for r in scaling]
        ax.loglog(Ns, [r["native_in_loop_us"] for r in scaling], "o-", label="native core (in C++)")
        ax.loglog(Ns, [r["python_reference_us"] for r in scaling], "s-", label="Python reference")
        peer = results["authors_tick"]
        if peer.get("measured"):
            rows = peer["rows"]
            ax.loglog([r["N"] for r in rows], [r["peer_tick_us"] for r in rows], "^--", color="0.4",
                      label="the authors' C++ tick (measured in this run)")  # fmt: skip
        ax.set_xlabel("attractors N")
        ax.set_ylabel("VSDS tick [us]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        path = Path(__file__).resolve().parents[1] / "docs" / "img" / "native_tick_scaling.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        print(f"figure {path}")
        fig, ax = plt.subplots(figsize=(5.5, 3.6), constrained_layout=True)
        Ms = [r["M"] for r in lmds]
        ax.loglog(Ms, [r["native_query_us"] for r in lmds], "o-", label="native core (in C++)")
        ax.loglog(Ms, [r["python_query_us"] for r in lmds], "s-", label="Python reference")
        ax.loglog(Ms, [r["dense_matvec_us"] for r in lmds], "^:", color="0.4", label="dense P k alone (numpy)")
        ax.loglog(Ms, [r["l2_floor_us"] for r in lmds], "v--", color="0.6", label="reading the near rows of P at L2 speed")
        ax.axhline(3.0, color="0.5", ls="--", label="goal at M = 300 (3 us)")
        ax.set_xlabel("training points M")
        ax.set_ylabel("velocity + variance [us]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        path = path.with_name("native_query_scaling.png")
        fig.savefig(path, dpi=130)
        plt.close(fig)
        print(f"figure {path}")
    print(f"saved {save('bench_native', results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
