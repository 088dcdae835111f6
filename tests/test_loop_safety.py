"""Safety of the real-time loop with a person's hand on the device (issue 19), through the Python API.

The thread hand-offs themselves are tested in C++ under the sanitizers (``test_sanitizers.py``); here:
a controller set while running and not yet taken does not outlive ``stop()``; a swapped-in controller
starts reset; a log ring far shorter than the run loses no row (the loop drains itself), and a lost
row is an error, never a quiet truncation; a device reading a NaN velocity gives zero force, the
device fault and a counted trip; a device without an armed firmware watchdog is refused unless
allowed; the hold on an unused axis; the firmware watchdog's minimum unit; ``applied`` is the
saturated force; what a native twin copies cannot be changed behind its back, on either backend;
the bindings refuse arrays of the wrong size.

No fixed sleeps: every wait is on a condition, with a generous bound, and what is asserted is what
the code guarantees on a loaded machine (a trip leaves zero force), not that nothing trips.
Tolerances: "zero" is exactly 0.0; forces to 1e-9 N.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import fake_state, wait_until
from dsguide import VSDS, EnergyTank, FreeMode, backend
from dsguide.devices import DeviceError, ForceDimensionDevice
from dsguide.errors import LogLostError
from dsguide.rt import HapticLoop, PythonHapticLoop
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice

needs_native = pytest.mark.skipif(backend() != "native", reason="the native real-time loop needs the native core")
FAULT_DEVICE = 8


def master(x0, dim=2):
    dev = MasterDevice(dim, workspace=[0.5] * dim)
    dev.reset(x0)
    return dev


@pytest.fixture
def vsds(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    ctrl = VSDS(learned.model, mapping)
    ctrl.reset(mapping.x_m0)
    return ctrl


# ---------------------------------------------------------------- controller hand-over
@needs_native
def test_a_controller_set_while_running_and_not_taken_does_not_outlive_stop(vsds):
    loop = HapticLoop(FreeMode(2), master(vsds.mapping.x_m0), 4.0, budget=1.0)  # 4 Hz: stop() comes before a tick
    loop.start()
    loop.set_reference(vsds)  # pending: the loop takes it at its next tick
    loop.stop()
    assert loop.timing()["ticks"] == 0
    loop.set_reference(FreeMode(2))  # set while stopped: this is the one the next start ticks
    with loop:
        assert wait_until(lambda: loop.snapshot()["ticks"] >= 1)
        snap = loop.snapshot()
    assert not snap["active"] and snap["closeness"] == 0.0  # free mode, not the stale VSDS (active, closeness ~1)


@needs_native
def test_a_controller_swapped_in_while_running_starts_reset(vsds, learned):
    far = vsds.mapping.x_m0 + np.array([0.3, 0.0])
    vsds.tick(0.0, far, np.zeros(2))  # left the tunnel: latched off
    assert not vsds.active
    tank = EnergyTank(VSDS(learned.model, vsds.mapping), initial=0.02, maximum=0.05, low=0.005)
    tank.reset(vsds.mapping.x_m0)
    for k in range(400):  # move the tank away from its initial level (it fills up against this motion)
        tank.tick(1e-3 * k, tank.vsds.attractors[5] + 0.01 * (k % 2), np.full(2, 0.2 * (-1) ** k))
    moved = tank.level
    assert abs(moved - 0.02) > 0.01
    loop = HapticLoop(FreeMode(2), master(vsds.mapping.x_m0), 1000.0, budget=1.0)
    with loop:
        assert wait_until(lambda: loop.snapshot()["ticks"] >= 5)
        loop.set_reference(vsds)
        assert wait_until(lambda: loop.snapshot()["closeness"] > 0.0)
        first = loop.snapshot()
        loop.set_reference(tank)
        assert wait_until(lambda: math.isfinite(loop.snapshot()["tank"]))
        level = loop.snapshot()["tank"]
    assert first["active"], "the latched VSDS was handed over latched (not reset)"
    assert abs(level - 0.02) < 0.005, f"the tank at {moved:.4f} J was handed over at {level:.4f} J, not refilled to 0.02 J"


def test_the_python_loop_restarts_a_swapped_in_controller_too(vsds):
    python = VSDS(vsds.ds, vsds.mapping, native=False)
    python.reset(vsds.mapping.x_m0)
    python.tick(0.0, vsds.mapping.x_m0 + np.array([0.3, 0.0]), np.zeros(2))
    assert not python.active
    loop = PythonHapticLoop(FreeMode(2), master(vsds.mapping.x_m0), 1000.0, budget=1.0)
    with loop:
        loop.set_reference(python)
        assert wait_until(lambda: loop.snapshot()["closeness"] > 0.0)
        assert loop.snapshot()["active"]


# ---------------------------------------------------------------- the log
@pytest.mark.parametrize("kind", ["native", "python"])
def test_a_run_many_times_longer_than_the_log_ring_keeps_every_row(kind):
    if kind == "native" and backend() != "native":
        pytest.skip("needs the native core")
    cls = HapticLoop if kind == "native" else PythonHapticLoop
    loop = cls(FreeMode(2), master(np.zeros(2)), 1000.0, log_seconds=0.25, budget=1.0)  # a 250-row ring
    loop.set_hand(np.array([0.01, 0.0]), 50.0, 2.0)
    with loop:
        assert wait_until(lambda: loop.timing()["ticks"] >= 3000, 120.0)  # twelve laps of the ring
    log = loop.log()
    ticks = loop.timing()["ticks"]
    assert len(log) == ticks >= 3000 and loop.dropped_rows == 0
    np.testing.assert_allclose(np.diff(log.t), 1e-3, rtol=0, atol=1e-9)  # contiguous: no row missing
    assert log.t[0] == pytest.approx(1e-3, abs=1e-12)


@needs_native
def test_a_lost_row_is_an_error_never_a_quiet_truncation():
    loop = HapticLoop(FreeMode(2), master(np.zeros(2)), 1000.0, log_seconds=0.05, budget=1.0)  # 50 rows
    loop._drainer._period = 3600.0  # nobody drains it: as if the process were starved
    with loop:
        assert wait_until(lambda: loop.timing()["ticks"] >= 200)
    with pytest.raises(LogLostError, match=r"lost \d+ of \d+ rows") as err:
        loop.log()
    kept = err.value.log
    assert len(kept) == 50 and err.value.dropped == loop.timing()["ticks"] - 50
    assert kept.meta["dropped_rows"] == err.value.dropped and kept.t[0] == pytest.approx(1e-3)  # the first rows


@needs_native
def test_run_live_reports_a_lost_log_and_teleop_fails_with_it(monkeypatch, tmp_path, capsys, learned):
    from dsguide import rt
    from dsguide.cli import main

    make = rt.make_loop
    monkeypatch.setattr(rt, "make_loop", lambda *a, **k: make(*a, log_seconds=0.05, **k))  # a 50-row ring
    original = rt._Drainer.__init__

    def starved(self, drain, period=3600.0):  # nobody drains it: as if the process were starved
        original(self, drain, 3600.0)

    monkeypatch.setattr(rt._Drainer, "__init__", starved)
    code = main(["teleop", "--controller", "free", "--operator", "none", "--seconds", "0.5", "--log", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert code != 0 and "the log lost" in err and "rows kept are in" in err
    assert list(tmp_path.glob("*.csv"))  # the rows kept are saved


# ---------------------------------------------------------------- the device guard
@needs_native
def test_a_nan_velocity_from_the_device_gives_zero_force_a_device_fault_and_a_trip(fake, vsds):
    fake.fakeSetPosition(0.0, 0.0, 0.0)
    dev = ForceDimensionDevice(axes=(1, 2), ramp_s=0.0)
    loop = HapticLoop(vsds, dev, 1000.0, budget=1.0)
    t, x, _ = loop.open()
    vsds.reset(x, t)
    loop.set_reference(vsds)
    with loop:
        assert wait_until(lambda: loop.snapshot()["ticks"] >= 50)
        trips = loop.timing()["watchdog_trips"]
        fake.fakeNanVelocity(1)  # the position stays finite
        assert wait_until(lambda: loop.snapshot()["fault"] == FAULT_DEVICE)
        snap = loop.snapshot()
        written = fake_state(fake)["f"]
        assert loop.timing()["watchdog_trips"] > trips
        fake.fakeNanVelocity(0)
    assert (snap["force"] == [0.0, 0.0] and (written == 0.0).all()) or fake_state(fake)["trips"] > 0
    assert not snap["active"]


@needs_native
@pytest.mark.parametrize("how", ["watchdog_s=0", "no dhdSetWatchdog"])
def test_a_device_without_an_armed_firmware_watchdog_is_refused_unless_allowed(fake, vsds, how, monkeypatch):
    options = {"watchdog_s": 0.0} if how == "watchdog_s=0" else {}
    if how == "no dhdSetWatchdog":
        monkeypatch.setenv("FAKE_FD_NO_WATCHDOG", "1")
    loop = HapticLoop(vsds, ForceDimensionDevice(ramp_s=0.0, **options), 1000.0)
    with pytest.raises(DeviceError, match=r"firmware watchdog is not armed.*allow_no_watchdog"):
        loop.start()
    s = fake_state(fake)
    assert s["open"] == 0 and s["forces_on"] == 0 and (s["f"] == 0.0).all() and not loop.running
    with pytest.raises(DeviceError, match="firmware watchdog is not armed"):  # the Python adapter: the same rule
        ForceDimensionDevice(**options).open()
    assert fake_state(fake)["open"] == 0
    allowed = HapticLoop(vsds, ForceDimensionDevice(ramp_s=0.0, allow_no_watchdog=True, **options), 1000.0, budget=1.0)
    with allowed:
        assert wait_until(lambda: allowed.snapshot()["ticks"] >= 10)
    assert not allowed.timing()["device"]["watchdog_active"]


@needs_native
def test_the_native_loop_holds_an_unused_axis_where_it_was_opened(fake, learned):
    fake.fakeSetPosition(0.0, 0.0, 0.03)  # z at 3 cm; the task uses x and y
    dev = ForceDimensionDevice(axes=(0, 1), ramp_s=0.0, hold_stiffness=500.0, workspace=((-0.05, -0.08), (0.05, 0.08)))
    loop = HapticLoop(FreeMode(2), dev, 1000.0, budget=1.0)
    loop.open()
    zs = []
    with loop:
        assert wait_until(lambda: loop.snapshot()["ticks"] >= 100)
        for _ in range(20):
            zs.append(fake_state(fake)["f"][2])
            time.sleep(0.001)
    assert max(abs(z) for z in zs) < 0.05, f"the hold pulled z with {max(abs(z) for z in zs):.2f} N (held at 0, not 3 cm?)"


def test_the_firmware_watchdog_arms_at_least_its_minimum_unit(fake):
    with ForceDimensionDevice(watchdog_s=50e-6) as dev:
        assert dev.watchdog_active and fake_state(fake)["watchdog"] == pytest.approx(125e-6)
    if backend() == "native":
        loop = HapticLoop(FreeMode(2), ForceDimensionDevice(watchdog_s=50e-6, ramp_s=0.0), 1000.0, budget=1.0)
        with loop:
            assert fake_state(fake)["watchdog"] == pytest.approx(125e-6)


def test_a_failed_read_leaves_zero_force_and_forces_off_before_close(fake):
    dev = ForceDimensionDevice(ramp_s=0.0).open()
    dev.read()
    dev.write_force([0.0, 3.0])
    assert fake_state(fake)["f"][2] == pytest.approx(3.0)
    fake.fakeFailAfter(0)
    with pytest.raises(DeviceError, match="reading the position"):
        dev.read()
    s = fake_state(fake)
    assert dev.is_open and (s["f"] == 0.0).all() and s["forces_on"] == 0  # before close()
    dev.close()


def test_applied_is_the_saturated_force_write_force_returned(fake):
    with ForceDimensionDevice(ramp_s=0.0, max_force=5.0) as dev:
        dev.read()
        out = dev.write_force([30.0, 40.0])
        assert np.linalg.norm(out) == pytest.approx(5.0, abs=1e-12)
        np.testing.assert_array_equal(dev.applied, out)
        np.testing.assert_allclose(dev.applied, [3.0, 4.0], rtol=0, atol=1e-12)
    assert not dev.applied.any()


# ---------------------------------------------------------------- twins and bindings
@needs_native
def test_every_binding_refuses_arrays_of_the_wrong_size(vsds, learned):
    from dsguide.native import native_core

    core = native_core()
    loop = HapticLoop(FreeMode(2), master(np.zeros(2)), 1000.0)
    with pytest.raises(ValueError, match="target"):
        loop._loop.set_hand(np.zeros(1), 10.0, 1.0)  # 1 entry for a 2-D loop (read past it before)
    with pytest.raises(ValueError, match="target"):
        loop._loop.set_hand(np.zeros(3), 10.0, 1.0)
    with pytest.raises(ValueError, match="stiffness"):
        loop._loop.set_hand(np.zeros(2), math.inf, 1.0)
    scene = core.SceneCore(2, np.zeros((1, 4)), 0.01)
    with pytest.raises(ValueError, match="p must have 2"):
        scene.touches(np.zeros(1))
    with pytest.raises(ValueError):
        core.SceneCore(4, np.zeros((1, 8)), 0.01)
    tick = vsds.native_twin()
    with pytest.raises(ValueError):
        tick.tick(0.0, np.zeros(3), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError):
        tick.tick(0.0, np.zeros(2), np.zeros(2), np.zeros(1), np.zeros(2), np.zeros(2))
    lmds = learned.model.native_twin()
    for bad in (np.zeros(1), np.zeros(3)):
        for fn in (lmds.velocity, lmds.variance, lmds.query, lmds.near_count):
            with pytest.raises(ValueError):
                fn(bad)


@needs_native
def test_a_config_with_an_unset_field_is_refused_by_name(vsds):
    from dsguide.native import native_config, native_core

    core = native_core()
    cfg = core.VSDSConfig()
    with pytest.raises(ValueError, match="centers must be set"):
        core.VSDSCore(cfg)
    with pytest.raises(ValueError, match="has no field 'treshold'"):
        native_config("VSDSConfig", treshold=0.3)
    full = {
        name: getattr(vsds._native_config, name)
        for name in dir(vsds._native_config)
        if not name.startswith("_") and name != "check"
    }
    for missing in ("threshold", "max_force", "d_perp", "tunnel_on", "goal"):
        partial = core.VSDSConfig()
        for name, value in full.items():
            if name != missing:
                setattr(partial, name, value)
        with pytest.raises(ValueError, match=missing):
            partial.check()
    loop_cfg = core.LoopConfig()
    loop_cfg.rate_hz = 1000.0
    with pytest.raises(ValueError, match="log_capacity must be set"):
        loop_cfg.check()
    assert os.environ.get("DSGUIDE_BACKEND", "native") in ("native", "")


@needs_native
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts the process's threads in /proc")
def test_a_running_loop_nobody_holds_is_collected_and_its_threads_end():
    import gc
    import weakref

    def threads() -> int:
        return len(list(Path("/proc/self/task").iterdir()))

    before = threads()
    loop = HapticLoop(FreeMode(2), master(np.zeros(2)), 1000.0, budget=1.0)
    loop.start()
    assert wait_until(lambda lp=loop: lp.snapshot()["ticks"] >= 10)
    assert threads() >= before + 2  # the native loop thread and the drainer
    ref = weakref.ref(loop)
    del loop
    gc.collect()
    # the drainer holds the loop weakly: collected, the native side stops (zero force) and both threads end
    assert wait_until(lambda: ref() is None and threads() <= before, 30.0), f"{threads() - before} threads left"
