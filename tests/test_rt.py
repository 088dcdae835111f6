"""The Python real-time loop (``dsguide.rt.PythonHapticLoop``, the browser app's and teleop's loop on the
Python backend): it guides, logs one row per tick, couples a hand, trips its watchdog with zero force,
stops with zero force, and ticks exactly what the native loop and ``run_trial`` tick.

Tolerances: the same motion per tick to 1e-9 m (the controllers agree to 1e-12 N; the device is the
same semi-implicit Euler); "zero" is exactly 0.0.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import wait_until
from dsguide import VSDS, FreeMode, Tunnel, backend
from dsguide.rt import FAULT_OVERRUN, PythonHapticLoop, make_loop
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice, Novice, run_trial


def device(x0, dim=2):
    dev = MasterDevice(dim, workspace=[0.5] * dim)
    dev.reset(x0)
    return dev


def python_vsds(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    vsds = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False), native=False)
    vsds.reset(mapping.x_m0)
    return vsds


def test_python_loop_guides_logs_and_stops_with_zero_force(learned):
    vsds = python_vsds(learned)
    dev = device(vsds.mapping.x_m0)
    loop = PythonHapticLoop(vsds, dev, 1000.0, budget=1.0)
    with loop:
        assert wait_until(lambda: loop.timing()["ticks"] >= 400)
        live = loop.snapshot()
    assert live["active"] and live["ticks"] > 100 and np.linalg.norm(live["force"]) > 0
    assert not loop.snapshot()["force"].any(), "stopping leaves zero force"
    log = loop.log()
    timing = loop.timing()
    assert len(log) == timing["ticks"] and "lateness_p99_s" in timing
    np.testing.assert_allclose(np.diff(log.t), 1e-3, rtol=1e-9, atol=0)
    assert np.linalg.norm(log.xm[-1] - log.xm[0]) > 1e-3  # guided along the path
    assert log.meta["source"] == "dsguide.rt.PythonHapticLoop" and "lateness_s" in log.extra


def test_python_loop_hand_coupling_pulls_a_free_device_to_its_target():
    loop = PythonHapticLoop(FreeMode(2), device(np.zeros(2)), 1000.0, budget=1.0)
    target = np.array([0.02, -0.01])
    loop.set_hand(target, 200.0, 10.0)
    with loop:
        assert wait_until(lambda: loop.timing()["ticks"] >= 600)
        x = np.array(loop.snapshot()["x"])
    assert np.linalg.norm(x - target) < 2e-3
    with pytest.raises(ValueError, match="finite vector of shape"):
        loop.set_hand([np.nan, 0.0], 200.0, 10.0)


def test_python_loop_watchdog_zeroes_an_overrunning_tick(learned):
    vsds = python_vsds(learned)
    loop = PythonHapticLoop(vsds, device(vsds.mapping.x_m0), 1000.0, budget=1e-9)  # every tick is over budget
    with loop:
        assert wait_until(lambda: loop.timing()["ticks"] >= 60)
    log = loop.log()
    assert len(log) > 50 and not log.uc.any()
    assert (log.fault & FAULT_OVERRUN).all()
    assert loop.timing()["watchdog_trips"] == len(log)


def test_python_loop_ticks_what_the_native_loop_ticks(learned):
    if backend() != "native":
        pytest.skip("needs the native core")
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    logs = []
    for native in (True, False):
        vsds = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False), native=native)
        vsds.reset(mapping.x_m0)
        loop = make_loop(vsds, device(mapping.x_m0), 1000.0, budget=1.0)
        assert type(loop).__name__ == ("HapticLoop" if native else "PythonHapticLoop")
        loop.set_hand(mapping.x_m0 + np.array([0.01, -0.005]), 300.0, 10.0)  # a fixed hand: a deterministic run
        with loop:
            assert wait_until(lambda loop=loop: loop.timing()["ticks"] >= 300), "the loop did not tick"
        logs.append(loop.log())
    a, b = logs
    k = min(len(a), len(b))
    assert k >= 300
    # every logged column, so that no two can be swapped unnoticed
    np.testing.assert_allclose(a.t[:k], b.t[:k], rtol=0, atol=1e-12)
    for name in ("xm", "vm", "uc", "uh", "closeness", "k_perp"):
        np.testing.assert_allclose(getattr(a, name)[:k], getattr(b, name)[:k], rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_array_equal(a.active[:k], b.active[:k])
    np.testing.assert_array_equal(a.fault[:k], b.fault[:k])
    assert a.active[:k].all() and (a.closeness[:k] > 0).all() and (a.k_perp[:k] > 0).all()  # the columns carry values


@pytest.mark.slow
def test_the_python_live_loop_with_a_simulated_operator_is_the_simulated_trial(learned):
    from dsguide.devices import run_live

    scene = default_scene()
    live = run_live(VSDS(learned.model, scene.mapping(), native=False), scene, operator=Novice(), seed=4, budget=1.0)
    ref = run_trial(scene, VSDS(learned.model, scene.mapping(), native=False), Novice(), seed=4, native=False)
    assert live.log.meta["loop"] == "PythonHapticLoop"
    assert live.outcome == ref.outcome == "goal"
    assert len(live.log) == len(ref.log) - 1  # the loop logs after each step, run_trial before it
    np.testing.assert_allclose(live.log.xm, ref.log.xm[1:], rtol=0, atol=1e-9)
