"""The real-time loop's thread hand-offs under AddressSanitizer and ThreadSanitizer (issue 19).

``tests/native/loop_stress.cpp`` drives ``src/native/loop.hpp`` directly (no Python, no GIL): controller
swaps from one and from several threads while the loop runs (with the loop thread slowed between
taking a copy and publishing it), a controller set while running then stopped before it was taken,
the swapped-in controller's reset, set_hand storms with snapshot, stats and drain readers, a writer
paused half-way through set_hand, start/stop storms, and the log ring when full. Each scenario is
built once per sanitizer and must exit 0 with no sanitizer report. The old hand-over (the state of
main before this test) failed five of them: a heap-use-after-free, a stale controller after stop(),
the ring losing the run's beginning, 0 ticks in 200 ms behind a paused set_hand, and data races.

These tests build C++ and do not depend on the Python backend: they run once, on the native pass.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "tests" / "native" / "loop_stress.cpp"
HEADERS = ROOT / "src" / "native"
SANITIZERS = {
    "address": ["-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-fno-omit-frame-pointer"],
    "thread": ["-fsanitize=thread"],
}
SCENARIOS = {
    # scenario: seconds of storm (the scenarios that are not storms ignore it)
    "handoff": 2.0,
    "handoff_threads": 2.0,
    "pending_after_stop": 0.0,
    "swap_resets": 0.0,
    "hand_storm": 2.0,
    "hand_stall": 0.0,
    "start_stop_storm": 2.0,
    "ring": 0.0,
}
REPORT_MARKERS = ("ERROR: AddressSanitizer", "WARNING: ThreadSanitizer", "runtime error:", "ERROR: LeakSanitizer")

pytestmark = pytest.mark.skipif(
    os.environ.get("DSGUIDE_BACKEND", "").lower() == "python",
    reason="C++ sanitizer runs do not depend on the backend: they run once, on the native pass",
)


def _compiler() -> str:
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    if cxx is None:
        if os.environ.get("DSGUIDE_BACKEND") == "native":
            pytest.fail("no C++ compiler, but DSGUIDE_BACKEND=native: the sanitizer tests must run")
        pytest.skip("no C++ compiler for the sanitizer builds")
    return cxx


@pytest.fixture(scope="module", params=sorted(SANITIZERS))
def stress(request, tmp_path_factory) -> tuple[str, Path]:
    """The stress harness built with one sanitizer."""
    kind = request.param
    exe = tmp_path_factory.mktemp(f"stress-{kind}") / "loop_stress"
    cmd = [
        _compiler(),
        "-std=c++17",
        "-O1",
        "-g",
        *SANITIZERS[kind],
        f"-I{HEADERS}",
        str(SOURCE),
        "-o",
        str(exe),
        "-pthread",
        "-ldl",
    ]
    built = subprocess.run(cmd, capture_output=True, text=True)
    assert built.returncode == 0, f"the {kind} build failed:\n{built.stderr[-4000:]}"
    return kind, exe


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_loop_hand_offs_are_clean_under_the_sanitizer(stress, scenario):
    kind, exe = stress
    env = dict(os.environ)
    env.pop("LD_PRELOAD", None)
    env["ASAN_OPTIONS"] = "detect_leaks=1:abort_on_error=0:halt_on_error=1"
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1"
    env["TSAN_OPTIONS"] = "halt_on_error=1:second_deadlock_stack=1"
    run = subprocess.run([str(exe), scenario, str(SCENARIOS[scenario])], capture_output=True, text=True, env=env, timeout=600)
    report = run.stderr[-6000:]
    assert not any(m in run.stderr for m in REPORT_MARKERS), f"{kind} sanitizer report in {scenario}:\n{report}"
    assert run.returncode == 0, f"{scenario} under the {kind} sanitizer exited {run.returncode}:\n{report}"
    assert f"{scenario}: ok" in run.stdout
