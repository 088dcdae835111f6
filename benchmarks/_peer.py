"""Peers measured from their own source, in the same run: the authors' per-tick VSDS code (``--peer-src``).

The project does not contain the authors' code. The user gives a checkout of their repository
(xhtsansiro/A_Dynamical-System-Approach-to-Shared-Control, MIT licensed). This module builds
``benchmarks/native/authors_tick.cpp`` against it (the peer's ``MotionGeneration.cpp`` and
``utility.cpp``, Eigen 3, ``-O3 -march=native``; its class's ``private:`` made ``public:`` in a copy of
the header, so the harness can set the members a tick reads), checks that it computes dsguide's forces and
closeness on the same attractors to :data:`FORCE_TOLERANCE_N`, and times the two ticks interleaved,
batch by batch, in one process. Without a checkout nothing is reported: the figure is "not measured".
"""

from __future__ import annotations

import os
import re
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = Path("Robot_Control/kuka-lwr-ros-examples/lwr_task_examples/lwr_simple_example")
"""Where the authors' haptic-loop code is in their repository."""
SOURCES = ("src/simple_actions/MotionGeneration.cpp", "src/simple_actions/utility.cpp")
FLAGS = ("-O3", "-march=native", "-std=c++17", "-DNDEBUG", "-w")
CORE_FLAGS = ("-std=c++17", "-O3", "-ffp-contract=off")
"""The native core's own compiler flags (CMakeLists.txt), for the harnesses timed as the core is built."""
FORCE_TOLERANCE_N = 1e-9
"""The peer's force may differ from dsguide's by at most this [N] on every compared state (summation order)."""
CLOSENESS_TOLERANCE = 1e-12
STATES = 400
"""States per configuration: along the path, 1-6 mm off it, moving."""


def _stubs(peer: Path, folder: Path) -> None:
    """``dhdc.h`` / ``drdc.h`` declaring the Force Dimension calls the peer's files make (never in a tick)."""
    text = "\n".join((peer / EXAMPLE / f).read_text(errors="replace") for f in (*SOURCES, "include/simple_actions/utility.h"))
    names = sorted(set(re.findall(r"\b((?:dhd|drd)[A-Z]\w*)\s*\(", text)))
    consts = sorted(set(re.findall(r"\b((?:DHD|DRD)_[A-Z_0-9]+)\b", text)))
    lines = ["#pragma once"]
    lines += [f"#define {c} {8 if c.endswith('MAX_DOF') else 0}" for c in consts]
    for name in names:
        kind = "const char*" if name.endswith("Str") else ("double" if name.endswith("Time") else "int")
        value = '"stub"' if kind == "const char*" else "0"
        lines.append(f"inline {kind} {name}(...) {{ return {value}; }}")
    (folder / "dhdc.h").write_text("\n".join(lines) + "\n")
    (folder / "drdc.h").write_text('#pragma once\n#include "dhdc.h"\n')


def build(peer: Path, out: Path) -> Path:
    """The harness executable, built in ``out`` from the checkout ``peer``; raises SystemExit saying what is missing."""
    peer = Path(peer).expanduser().resolve()
    if not (peer / EXAMPLE / SOURCES[0]).is_file():
        raise SystemExit(f"--peer-src {peer}: no {EXAMPLE / SOURCES[0]} (a checkout of "
                         "xhtsansiro/A_Dynamical-System-Approach-to-Shared-Control is expected)")  # fmt: skip
    eigen = next((p for p in ("/usr/include/eigen3", "/usr/local/include/eigen3") if Path(p, "Eigen").is_dir()), None)
    if eigen is None:
        raise SystemExit("--peer-src: the authors' code needs Eigen 3 (apt-get install libeigen3-dev)")
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if cxx is None:
        raise SystemExit("--peer-src: no C++ compiler")
    _stubs(peer, out)
    # the peer's class with its members public (the harness sets the ones a tick reads); nothing else changes
    header = (peer / EXAMPLE / "include/simple_actions/MotionGeneration.h").read_text(errors="replace")
    (out / "simple_actions").mkdir(exist_ok=True)
    (out / "simple_actions/MotionGeneration.h").write_text(re.sub(r"\bprivate\s*:", "public:", header))
    exe = out / "authors_tick"
    cmd = [
        cxx,
        *FLAGS,
        f"-I{out}",
        f"-I{Path(eigen).parent}",
        f"-I{eigen}",
        f"-I{peer / EXAMPLE / 'include'}",
        f"-I{peer / EXAMPLE / 'include' / 'simple_actions'}",
        f"-I{ROOT / 'src' / 'native'}",
        str(ROOT / "benchmarks/native/authors_tick.cpp"),
        *(str(peer / EXAMPLE / s) for s in SOURCES),
        "-o",
        str(exe),
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def write_config(ctrl, path: Path, seed: int = 0) -> int:
    """The springs of ``ctrl`` (a 2-D VSDS) and :data:`STATES` states near its path, as authors_tick.cpp reads them."""
    ctrl.reset(ctrl.mapping.x_m0)
    n, N = ctrl.dim, ctrl.n_attractors
    rng = np.random.default_rng(seed)
    idx = rng.integers(N // 10, N - max(1, N // 10), STATES)  # away from the start's ramp and the goal
    normal = np.stack([-ctrl.directions[idx, 1], ctrl.directions[idx, 0]], axis=1)
    x = ctrl.attractors[idx] + normal * rng.uniform(0.001, 0.006, (STATES, 1)) * rng.choice([-1, 1], (STATES, 1))
    v = rng.normal(0.0, 0.05, (STATES, n))
    parts = [
        [n, N],
        ctrl.centers.ravel(),
        ctrl.widths,
        ctrl.attractors.ravel(),
        ctrl.stiffness_matrices.ravel(),
        ctrl.k_perp,
        ctrl.start,
        [ctrl._start_radius, ctrl._start_floor, ctrl.damping.along, ctrl.damping.perp, ctrl.damping.blend_force, 1e6],
        [STATES],
        np.hstack([x, v]).ravel(),
    ]
    path.write_text("\n".join(" ".join(repr(float(a)) if not isinstance(a, int) else str(a) for a in p) for p in parts))
    return N


def run_harness(exe: Path, ctrl, repeats: int, batches: int) -> tuple[int, float, float, int, list[tuple[float, float]]]:
    """Run a harness that reads :func:`write_config`'s format (authors_tick.cpp, floor_tick.cpp) on ``ctrl``'s springs.

    Returns ``(N, max force difference [N], max closeness difference, states compared, batches)``, each
    batch ``(other's, dsguide's)`` thread CPU time per tick [s].
    """
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "vsds.txt"
        N = write_config(ctrl, cfg)
        out = subprocess.run([str(exe), str(cfg), str(repeats), str(batches)], capture_output=True, text=True, check=True)
    lines = out.stdout.split("\n")
    check = next(line.split() for line in lines if line.startswith("check"))
    rows = [tuple(map(float, line.split()[1:])) for line in lines if line.startswith("batch")]
    return N, float(check[1]), float(check[2]), int(check[3]), rows


def measure(exe: Path, ctrl, repeats: int, batches: int) -> dict:
    """Check, then time: the peer's and dsguide's tick on ``ctrl``'s springs (thread CPU time, medians of batches)."""
    N, df, dw, compared, rows = run_harness(exe, ctrl, repeats, batches)
    peer, ours = statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows)
    ratios = [a / b for a, b in rows]
    return {
        "N": N,
        "peer_tick_us": peer * 1e6,
        "dsguide_tick_us": ours * 1e6,
        "ratio_peer_to_dsguide": statistics.median(ratios),
        "ratio_spread": [min(ratios), max(ratios)],
        "max_force_diff_N": df,
        "max_closeness_diff": dw,
        "states_compared": compared,
        "same_numbers": compared > STATES // 2 and df <= FORCE_TOLERANCE_N and dw <= CLOSENESS_TOLERANCE,
    }
