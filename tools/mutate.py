"""Mutation test: apply plausible bugs to dsguide one at a time and check that the test suite kills each.

Each mutant replaces one exact piece of source text (the script fails loudly if the text is
gone, so a refactoring cannot silently retire a mutant) and runs the tests most likely to
catch it (``--all``: the whole fast subset). A mutant is *killed* when pytest fails.

    python tools/mutate.py            # all mutants, their own test files
    python tools/mutate.py --all      # all mutants against pytest -m "not slow"
    python tools/mutate.py tank_half_work explicit_euler

Writes ``tools/mutants.json`` (mutant, killed, seconds, the first failing test).

The Python mutants change the Python reference implementation, so their tests run with
``DSGUIDE_BACKEND=python``; the native core is held to the reference by ``tests/test_native.py``.
The native mutants (``native=True``: the real-time loop, the device adapter) change the C++ core:
dsguide is reinstalled with the mutant (the way it is installed now: editable or not) and their tests
run with ``DSGUIDE_BACKEND=native``; the original is reinstalled afterwards, also when interrupted.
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
    native: bool = False  # a C++ mutant (file relative to src/dsguide, e.g. "../native/loop.hpp")


MUTANTS = (
    # ---- issue 20: the browser study (planted bugs that no test caught before it)
    Mutant(
        "box_name_pattern_unanchored",
        "app/protocol.py",
        'pattern=r"^[A-Za-z0-9 _.()-]+$")]',
        'pattern=r"^[A-Za-z0-9 _.()-]+")]',
        ("tests/test_app_rules.py",),
        "a box name pattern without its $ accepts 'ok<script>'",
    ),
    Mutant(
        "box_max_unchecked",
        "app/protocol.py",
        '@field_validator("x", "min", "max", check_fields=False)',
        '@field_validator("x", "min", check_fields=False)',
        ("tests/test_app_rules.py",),
        "a box's max not checked (1e9 or NaN pass)",
    ),
    Mutant(
        "steps_counted_over_all_participants",
        "app/study.py",
        'for r in _read_rows(self.folder / "trials.csv") if r["subject"] == self.participant}',
        'for r in _read_rows(self.folder / "trials.csv")}',
        ("tests/test_app_rules.py",),
        "a participant's step counted from every participant's trials",
    ),
    Mutant(
        "row_not_synced",
        "app/study.py",
        "        f.flush()\n        os.fsync(f.fileno())",
        "        f.flush()",
        ("tests/test_app_rules.py",),
        "a study row appended without fsync",
    ),
    Mutant(
        "hands_off_never_voids",
        "app/session.py",
        "if study and tr.off_since is not None and time.perf_counter() - tr.off_since > HANDS_OFF_LIMIT_S:",
        "if False and study and tr.off_since is not None:",
        ("tests/test_app_rules.py",),
        "a study trial with the hand off is never void",
    ),
    Mutant(
        "page_left_keeps_the_hand",
        "app/session.py",
        "        with self._lock:\n            self.release_hand()\n            if self.trial is None:",
        "        with self._lock:\n            if self.trial is None:",
        ("tests/test_app_rules.py",),
        "a page that went away leaves its handle (a ghost hand)",
    ),
    Mutant(
        "refine_from_the_tunnel_exit",
        "app/session.py",
        "k = int(np.flatnonzero(near)[-1]) if near.any() else 0",
        "k = exit_k",
        ("tests/test_app_rules.py",),
        "a refinement taught from the tunnel exit (the reference stays through the block)",
    ),
    Mutant(
        "questionnaire_retry_not_acknowledged",
        "app/session.py",
        "if study.has_questionnaire(msg.condition):",
        "if False:",
        ("tests/test_app_rules.py",),
        "a retried questionnaire refused instead of acknowledged",
    ),
    Mutant(
        "any_origin_accepted",
        "app/server.py",
        "if websocket and origin is not None and origin not in",
        "if False and origin not in",
        ("tests/test_app_rules.py",),
        "the websocket accepts any Origin",
    ),
    Mutant(
        "watchers_take_the_controls",
        "app/server.py",
        'if clients[0] is not client and msg.type != "ping":',
        "if False:",
        ("tests/test_app_rules.py",),
        "every page may act, not only the controlling one",
    ),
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
    # ---- the real-time core and the device adapter (issue 19)
    Mutant(
        "loop_guard_ignores_velocity",
        "../native/loop.hpp",
        "bool finite = std::isfinite(t + dot(x, x, n_) + dot(v, v, n_));",
        "bool finite = std::isfinite(t + dot(x, x, n_));",
        ("tests/test_loop_safety.py::test_a_nan_velocity_from_the_device_gives_zero_force_a_device_fault_and_a_trip",),
        "the loop's device guard checks the position only (a NaN velocity is not a device fault)",
        native=True,
    ),
    Mutant(
        "handover_without_reset",
        "../native/loop.hpp",
        "        ctrl_ = h->ctrl.get();\n        if (ctrl_) ctrl_->reset();",
        "        ctrl_ = h->ctrl.get();",
        ("tests/test_loop_safety.py::test_a_controller_swapped_in_while_running_starts_reset",),
        "a controller handed over while running is not reset (a latched tunnel carries over)",
        native=True,
    ),
    Mutant(
        "hold_at_the_origin",
        "../native/dhd.hpp",
        "for (int k = 0; k < 3; ++k) hold_[k] = p_[k];",
        "for (int k = 0; k < 3; ++k) hold_[k] = 0.0;",
        ("tests/test_loop_safety.py::test_the_native_loop_holds_an_unused_axis_where_it_was_opened",),
        "the native adapter holds the unused axes at the origin, not where the device was opened",
        native=True,
    ),
    Mutant(
        "watchdog_below_one_unit",
        "../native/dhd.hpp",
        "std::max(1L, std::lround(c_.watchdog_s / 125e-6))",
        "std::max(0L, std::lround(c_.watchdog_s / 125e-6))",
        ("tests/test_loop_safety.py::test_the_firmware_watchdog_arms_at_least_its_minimum_unit",),
        "a watchdog below one firmware unit (125 us) is written as 0 (disabled) by the native adapter",
        native=True,
    ),
    Mutant(
        "applied_is_the_request",
        "devices/base.py",
        "        self._write(g)\n        self._applied = g",
        "        self._write(g)\n        self._applied = np.array(f, dtype=float).reshape(self.dim)",
        ("tests/test_loop_safety.py::test_applied_is_the_saturated_force_write_force_returned",),
        "Device.applied reports the requested force, not the saturated one",
    ),
    Mutant(
        "python_loop_swaps_closeness_and_k_perp",
        "rt.py",
        "float(cmd.active), cmd.closeness, cmd.k_perp, float(fault), lateness]",
        "float(cmd.active), cmd.k_perp, cmd.closeness, float(fault), lateness]",
        ("tests/test_rt.py::test_python_loop_ticks_what_the_native_loop_ticks",),
        "the Python loop logs closeness and k_perp in each other's column",
        native=True,  # compared with the native loop: needs the core
    ),
)


def reinstall() -> None:
    """Rebuild and reinstall dsguide from the source tree (editable if it is installed editable)."""
    probe = [sys.executable, "-c", "import dsguide, pathlib; print(pathlib.Path(dsguide.__file__).resolve())"]
    where = subprocess.run(probe, capture_output=True, text=True, env={**os.environ, "DSGUIDE_BACKEND": "python"}).stdout
    editable = where.strip().startswith(str(SRC))
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--force-reinstall"]
    subprocess.run([*pip, *(["-e"] if editable else []), "."], cwd=ROOT, check=True, capture_output=True, timeout=1800)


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
        if mutant.native:  # the mutated core, installed as dsguide is installed now
            reinstall()
            env["DSGUIDE_BACKEND"] = "native"
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800, env=env)
    finally:
        path.write_text(original)
        if mutant.native:
            reinstall()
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
