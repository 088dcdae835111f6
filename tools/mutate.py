"""Mutation test: apply plausible bugs to dsguide one at a time and check that the test suite kills each.

Each mutant replaces one exact piece of source text (the script fails loudly if the text is
gone, so a refactoring cannot silently retire a mutant) and runs the tests most likely to
catch it (``--all``: the whole fast subset). A mutant is *killed* when pytest fails.

    python tools/mutate.py            # all mutants, their own test files
    python tools/mutate.py --all      # all mutants against pytest -m "not slow"
    python tools/mutate.py tank_half_work explicit_euler

Writes ``tools/mutants.json`` (mutant, killed, seconds, the first failing test).

The mutants change the Python reference implementation, so the tests run with
``DSGUIDE_BACKEND=python``; the native core is held to the reference by ``tests/test_native.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "dsguide"


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str


MUTANTS = (
    Mutant(
        "gp_remove_negative_index",
        "gp.py",
        "idx = np.unique(np.where(idx < 0, idx + M, idx))",
        "idx = np.unique(np.where(idx < 0, idx + M - 1, idx))",
        ("tests/test_gp.py",),
        "off-by-one in GaussianProcess.remove with negative indices",
    ),
    Mutant(
        "kappa_upper_clamp_dropped",
        "ds/modulated.py",
        "scale = min(max(1.0 + params[-1], self.speed_scale_min), self.speed_scale_max)",
        "scale = max(1.0 + params[-1], self.speed_scale_min)",
        ("tests/test_guarantees.py", "tests/test_modulated.py"),
        "the upper 1 + kappa clamp removed",
    ),
    Mutant(
        "tunnel_threshold_over_goal_region",
        "control/vsds.py",
        "s2_mean = float(variances[~in_goal].mean()) if (~in_goal).any() else 0.0",
        "s2_mean = float(variances.mean())",
        ("tests/test_guarantees.py",),
        "tunnel threshold computed over goal-region attractors too",
    ),
    Mutant(
        "parametric_if_any_normal",
        "study/stats.py",
        'parametric = all(n["normal"] for n in normality.values())',
        'parametric = any(n["normal"] for n in normality.values())',
        ("tests/test_guarantees.py", "tests/test_study.py"),
        '"parametric if any condition is normal" instead of all',
    ),
    Mutant(
        "angle_threshold_in_degrees",
        "learning.py",
        "angle_bad = math.acos(min(1.0, max(-1.0, cos))) > angle_threshold",
        "angle_bad = math.degrees(math.acos(min(1.0, max(-1.0, cos)))) > angle_threshold",
        ("tests/test_guarantees.py",),
        "Algorithm 1's angle threshold in degrees",
    ),
    Mutant(
        "speed_error_denominator",
        "learning.py",
        "speed_bad = abs(sv - sp) / sv > speed_threshold",
        "speed_bad = abs(sv - sp) / sp > speed_threshold",
        ("tests/test_guarantees.py",),
        "a wrong speed-error denominator",
    ),
    Mutant(
        "tank_overdraw_cap_removed",
        "control/tank.py",
        "gamma = min(gamma, max(self._level - 0.5 * self.low, 0.0) / planned)",
        "gamma = gamma",
        ("tests/test_guarantees.py", "tests/test_control.py"),
        "the energy tank's overdraw cap removed",
    ),
    Mutant(
        "tank_debits_half_the_work",
        "control/tank.py",
        "self._level = min(max(self._level - work, 0.0), self.maximum)",
        "self._level = min(max(self._level - 0.5 * work, 0.0), self.maximum)",
        ("tests/test_guarantees.py", "tests/test_control.py"),
        "the tank debiting half the work",
    ),
    Mutant(
        "failed_trial_jerk_over_everything",
        "teleop/metrics.py",
        "end = T if success else max(MIN_JERK_SAMPLES, int(FAILED_TRIAL_SHARE * T))",
        "end = T",
        ("tests/test_guarantees.py",),
        "failed-trial jerk over 100 % instead of 80 %",
    ),
    Mutant(
        "device_explicit_euler",
        "teleop/device.py",
        "xj = x[j] + dt * vj",
        "xj = x[j] + dt * v[j]",
        ("tests/test_guarantees.py",),
        "the device integrated with explicit instead of semi-implicit Euler",
    ),
    Mutant(
        "start_activation_constant",
        "control/vsds.py",
        "a = self._start_floor + math.sin(self._asin * dist / self._start_radius)",
        "a = self._start_floor",
        ("tests/test_control.py",),
        "the start activation stuck at its floor",
    ),
    Mutant(
        "truncation_cut_halved",
        "ds/modulated.py",
        "    t -= cut\n",
        "    t -= 0.5 * cut\n",
        ("tests/test_modulated.py",),
        "GP weights truncated at half the documented cut",
    ),
    Mutant(
        "gp_variance_half",
        "gp.py",
        "var = min(max(self.sf - float(v @ v), 0.0), self.sf)",
        "var = min(max(self.sf - 0.5 * float(v @ v), 0.0), self.sf)",
        ("tests/test_gp.py",),
        "one-point GP variance with half the explained part",
    ),
    Mutant(
        "knowledge_radius_halved",
        "learning.py",
        "near = (cdist(model.X, X) <= knowledge_radius).any(axis=1)",
        "near = (cdist(model.X, X) <= 0.5 * knowledge_radius).any(axis=1)",
        ("tests/test_teleop.py",),
        "Algorithm 1 removes points within half of r_th",
    ),
    Mutant(
        "saturation_at_twice_the_limit",
        "control/base.py",
        "elif n2 > self._max_force2:",
        "elif n2 > 4.0 * self._max_force2:",
        ("tests/test_control.py",),
        "the force saturated only above twice the device's maximum",
    ),
)


def run(mutant: Mutant, everything: bool) -> dict:
    path = SRC / mutant.file
    original = path.read_text()
    if original.count(mutant.old) != 1:
        raise SystemExit(f"{mutant.name}: the text to mutate occurs {original.count(mutant.old)} times in {mutant.file}")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-m", "not slow"]
    cmd += [] if everything else list(mutant.tests)
    t0 = time.perf_counter()
    try:
        path.write_text(original.replace(mutant.old, mutant.new))
        env = {**os.environ, "DSGUIDE_BACKEND": "python"}
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800, env=env)
    finally:
        path.write_text(original)
    failed = re.findall(r"^FAILED (\S+)", proc.stdout, re.M)
    return {
        "mutant": mutant.name,
        "what": mutant.what,
        "killed": proc.returncode != 0,
        "seconds": round(time.perf_counter() - t0, 1),
        "killed_by": failed[0] if failed else None,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="mutants to run (default: all)")
    parser.add_argument("--all", action="store_true", help="run the whole fast subset for each mutant")
    args = parser.parse_args()
    chosen = [m for m in MUTANTS if not args.names or m.name in args.names]
    results = []
    for m in chosen:
        r = run(m, args.all)
        results.append(r)
        print(f"{'killed ' if r['killed'] else 'ALIVE  '} {m.name:36s} {r['seconds']:6.1f} s  {r['killed_by'] or ''}", flush=True)
    (ROOT / "tools" / "mutants.json").write_text(json.dumps(results, indent=2) + "\n")
    alive = [r["mutant"] for r in results if not r["killed"]]
    print(f"{len(results) - len(alive)} of {len(results)} mutants killed" + (f"; alive: {alive}" if alive else ""))
    return 1 if alive else 0


if __name__ == "__main__":
    sys.exit(main())
