"""The native VSDS tick of two revisions of the core, in the thread's CPU time, interleaved.

Builds ``benchmarks/native/tick_bench.cpp`` against the headers of ``src/native`` as they are in the
working tree and as they were at ``--baseline`` (a git revision), with the core's own flags, and runs
the two builds alternately (``--rounds`` times, the order flipped every round) on the same VSDS
configurations: straight paths of N = 20, 50 and 200 attractors. Each run ticks ``--repeats`` times
per batch near the middle of the path and reports the median batch; a run's result is the median of
its batches, the revision's the median (and spread) over rounds. Both builds must compute the same
forces: their checksums (the sum of the force's first component over every tick) are compared
bitwise, so a speed-up that changes a result is refused.

Run: ``python benchmarks/bench_tick_revisions.py [--baseline REV] [--quick]``; prints a table and writes
``benchmarks/results/bench_tick_revisions.json`` (medians, spreads, machine, revisions).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from _peer import CORE_FLAGS
from _timing import machine_info, save
from dsguide import VSDS, LinearDS, Tunnel, WorkspaceMapping

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "2f5a3ce"
"""main before the real-time core's safety work (issue 19): the tick that evaluated every exp()."""


def straight_vsds(n_attractors: int) -> VSDS:
    """A VSDS along a straight linear-DS path with about ``n_attractors`` attractors (bench_native's)."""
    start, goal = np.array([0.0, 0.0]), np.array([0.4, 0.1])
    length = float(np.linalg.norm(goal - start))
    return VSDS(LinearDS(goal), WorkspaceMapping(1 / 3, start, np.zeros(2)), spacing=length / n_attractors,
                tunnel=Tunnel(enabled=False), native=False)  # fmt: skip


def write_config(ctrl: VSDS, path: Path) -> int:
    """The tick's configuration as tick_bench.cpp reads it; returns N."""
    ctrl.reset(ctrl.mapping.x_m0)
    n, N = ctrl.dim, ctrl.n_attractors
    x = ctrl.attractors[N // 2] + np.array([0.001, 0.001])
    v = np.array([0.03, 0.01])
    parts = [
        [n, N],
        ctrl.centers.ravel(),
        ctrl._neg_half_inv_w2,
        ctrl._G.ravel(),
        ctrl.start,
        ctrl.goal,
        ctrl.stiffness_matrices[-1].ravel(),
        [ctrl._start_radius, ctrl._start_floor, ctrl._asin, ctrl._neg_half_inv_t2, int(ctrl._terminal_on)],
        [ctrl._damping[0], ctrl._damping[1], ctrl._blend_force, int(ctrl._tunnel_on), ctrl.threshold, ctrl.max_force],
        x,
        v,
    ]
    path.write_text("\n".join(" ".join(repr(float(a)) if not isinstance(a, int) else str(a) for a in p) for p in parts))
    return N


def headers(rev: str | None, into: Path) -> Path:
    """The src/native headers of ``rev`` (None: the working tree) in ``into``."""
    if rev is None:
        return ROOT / "src" / "native"
    into.mkdir(parents=True)
    names = subprocess.run(["git", "ls-tree", "--name-only", f"{rev}:src/native"], cwd=ROOT, capture_output=True, text=True)
    if names.returncode != 0:
        raise SystemExit(f"bench_tick_revisions: no src/native at revision {rev!r} ({names.stderr.strip()}); pass --baseline")
    for name in names.stdout.split():
        if name.endswith(".hpp"):
            blob = subprocess.run(["git", "show", f"{rev}:src/native/{name}"], cwd=ROOT, capture_output=True, check=True)
            (into / name).write_bytes(blob.stdout)
    return into


def build(include: Path, exe: Path) -> Path:
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if cxx is None:
        raise SystemExit("bench_tick_revisions: no C++ compiler")
    shapes = "g_rows" in (include / "vsds.hpp").read_text()
    cmd = [
        cxx,
        *CORE_FLAGS,
        f"-DDSGUIDE_CONFIG_SHAPES={int(shapes)}",
        f"-I{include}",
        str(ROOT / "benchmarks/native/tick_bench.cpp"),
        "-o",
        str(exe),
    ]
    subprocess.run(cmd, check=True)
    return exe


def run(exe: Path, config: Path, repeats: int, batches: int) -> tuple[float, float, str]:
    out = subprocess.run([str(exe), str(config), str(repeats), str(batches)], capture_output=True, text=True, check=True)
    rows = [tuple(map(float, line.split())) for line in out.stdout.split("\n") if line.strip()]
    checksum = next(line for line in out.stderr.splitlines() if line.startswith("checksum"))
    return statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows), checksum


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=BASELINE, help=f"the git revision to compare with (default {BASELINE})")
    parser.add_argument("--rounds", type=int, default=9, help="alternations of the two builds (default 9)")
    parser.add_argument("--quick", action="store_true", help="a small run (the test suite's smoke test)")
    args = parser.parse_args(argv)
    rounds = 2 if args.quick else args.rounds
    repeats, batches = (2000, 3) if args.quick else (20000, 9)
    sizes = (20, 200) if args.quick else (20, 50, 200)
    revs = {"baseline": args.baseline, "current": None}
    known = subprocess.run(["git", "cat-file", "-e", f"{args.baseline}^{{commit}}"], cwd=ROOT, capture_output=True)
    if known.returncode != 0:  # a clone without that history (shallow, or an sdist): say so, measure nothing
        print(f"bench_tick_revisions: revision {args.baseline!r} is not in this clone: not measured")
        save("bench_tick_revisions", {"machine": machine_info(), "baseline": args.baseline, "measured": False, "goals": {}})
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        exes = {k: build(headers(rev, tmp_path / k), tmp_path / f"tick_{k}") for k, rev in revs.items()}
        configs = {}
        for n in sizes:
            configs[n] = tmp_path / f"vsds_{n}.txt"
            configs[n] = (write_config(straight_vsds(n), configs[n]), configs[n])
        samples = {(n, k): {"cpu": [], "wall": []} for n in sizes for k in revs}
        checksums: dict = {}
        for r in range(rounds):
            order = list(revs) if r % 2 == 0 else list(reversed(revs))
            for n in sizes:
                for k in order:
                    cpu, wall, checksum = run(exes[k], configs[n][1], repeats, batches)
                    samples[(n, k)]["cpu"].append(cpu)
                    samples[(n, k)]["wall"].append(wall)
                    checksums.setdefault((n, k), checksum)
    results: dict = {"machine": machine_info(), "baseline": args.baseline, "current": "working tree",
                     "rounds": rounds, "repeats": repeats, "batches": batches, "sizes": []}  # fmt: skip
    print(f"VSDS tick, CPU time per tick (median of {rounds} interleaved runs), baseline {args.baseline} vs working tree")
    same = True
    for n in sizes:
        N = configs[n][0]
        row: dict = {"N": N}
        for k in revs:
            cpu = samples[(n, k)]["cpu"]
            q = statistics.quantiles(cpu, n=4) if len(cpu) >= 2 else [cpu[0]] * 3
            row[k] = {"cpu_ns": 1e9 * statistics.median(cpu), "cpu_iqr_ns": 1e9 * (q[2] - q[0]),
                      "wall_ns": 1e9 * statistics.median(samples[(n, k)]["wall"])}  # fmt: skip
        row["ratio_baseline_to_current_cpu"] = row["baseline"]["cpu_ns"] / row["current"]["cpu_ns"]
        row["same_forces"] = checksums[(n, "baseline")] == checksums[(n, "current")]
        same &= row["same_forces"]
        results["sizes"].append(row)
        print(
            f"  N={N:4d}  baseline {row['baseline']['cpu_ns']:8.0f} ns (IQR {row['baseline']['cpu_iqr_ns']:5.0f})   "
            f"current {row['current']['cpu_ns']:8.0f} ns (IQR {row['current']['cpu_iqr_ns']:5.0f})   "
            f"x {row['ratio_baseline_to_current_cpu']:.2f}   "
            f"wall {row['baseline']['wall_ns']:.0f} / {row['current']['wall_ns']:.0f} ns   "
            f"same forces: {row['same_forces']}"
        )
    largest = results["sizes"][-1]
    results["measured"] = True
    results["goals"] = {
        "same_forces_bitwise": same,
        "largest_N_not_slower": largest["ratio_baseline_to_current_cpu"] >= 1.0,
    }
    print(f"goals: {results['goals']}")
    print(f"saved {save('bench_tick_revisions', results)}")
    if not same:
        print("bench_tick_revisions: the two revisions compute different forces", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
