"""Device adapters (issue 11): one controller drives the simulated master, a Force Dimension device on a
fake SDK library (the vendor's Python bindings, unchanged, over ``tests/fake_fdsdk/fake_drd.c``) and a
replayed recording; force limits, the workspace guard and zero force on close are tested on each.

Tolerances: forces within 1e-12 N of the limit; "zero" is exactly 0.0.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import as_from_a_shell, fake_state, wait_until
from dsguide import VSDS, backend
from dsguide.devices import DeviceError, ForceDimensionDevice, ReplayDevice, SimulatedDevice, run_loop
from dsguide.devices.forcedimension import DEFAULT_MAX_FORCE
from dsguide.scene import default_scene
from dsguide.teleop import Novice, run_trial


@pytest.fixture(scope="module")
def vsds(learned):
    scene = default_scene()
    return VSDS(learned.model, scene.mapping())


def recorded_log(vsds):
    return run_trial(default_scene(), vsds, Novice(), seed=1, time_limit=1.5).log


def devices(fake_lib, vsds):
    fake_lib.fakeReset(33)
    return {
        "simulated": SimulatedDevice(default_scene(), x0=vsds.mapping.x_m0).attach(None),
        "forcedimension": ForceDimensionDevice(axes=(1, 2), ramp_s=0.0),
        "replay": ReplayDevice(recorded_log(vsds)),
    }


def test_the_same_vsds_drives_every_device(fake_lib, vsds):
    before = (vsds.path_remote.copy(), vsds.threshold, id(vsds))  # reset() moves only its master anchor
    for name, dev in devices(fake_lib, vsds).items():
        res = run_loop(vsds, dev, seconds=0.3)
        log = res.log
        assert len(log) > 50, name
        norms = np.linalg.norm(log.uc, axis=1)
        assert np.isfinite(log.uc).all() and norms.max() <= dev.max_force + 1e-12, name
        assert norms.max() > 0.0, name  # the guidance acted
        assert not dev.is_open and (dev.applied == 0.0).all(), name
        assert res.error is None, (name, res.error)
    assert np.array_equal(vsds.path_remote, before[0]) and vsds.threshold == before[1] and id(vsds) == before[2]


@pytest.mark.parametrize("name", ["simulated", "forcedimension", "replay"])
def test_force_limit_nan_guard_and_zero_force_on_close(fake_lib, vsds, name):
    dev = devices(fake_lib, vsds)[name]
    with dev:
        dev.read()
        f = dev.write_force([300.0, -400.0])
        assert np.linalg.norm(f) == pytest.approx(dev.max_force, abs=1e-12)
        assert f[0] / f[1] == pytest.approx(-0.75)  # the direction is kept
        assert (dev.write_force([np.nan, 1.0]) == 0.0).all() and dev.faults == 1
    assert (dev.applied == 0.0).all() and not dev.is_open
    with pytest.raises(RuntimeError, match="boom"), dev:  # an exception inside the block: still zero force
        dev.read()
        dev.write_force([5.0, 5.0])
        raise RuntimeError("boom")
    assert (dev.applied == 0.0).all()
    if name == "forcedimension":
        s = fake_state(fake_lib)
        assert (s["f"] == 0.0).all() and s["forces_on"] == 0 and s["open"] == 0


def test_workspace_guard_removes_forces_pushing_out(fake_lib, vsds):
    dev = SimulatedDevice(default_scene())
    with dev:
        _, hi = dev.workspace
        dev._last_x = hi + 0.01  # as if the handle had been read beyond the upper corner
        f = dev.write_force([3.0, -2.0])
        assert f[0] == 0.0 and f[1] == -2.0 and dev.guarded == 1  # outward removed, inward kept
    fake_lib.fakeReset(33)
    fake_lib.fakeSetPosition(0.0, 0.2, 0.0)  # y far beyond the Omega.3 box
    with ForceDimensionDevice(ramp_s=0.0) as fd:
        fd.read()
        fd.write_force([4.0, 1.0])
        assert fake_state(fake_lib)["f"][1] == 0.0 and fake_state(fake_lib)["f"][2] == pytest.approx(1.0, abs=0.5)


def test_force_dimension_uses_the_sdk_calls(fake):
    dev = ForceDimensionDevice(axes=(1, 2), ramp_s=0.0, hold_stiffness=500.0)
    fake.fakeSetPosition(0.01, 0.0, 0.0)
    with dev:
        s = fake_state(fake)
        assert s["open"] == 1 and (s["forces_on"] == 1 or s["trips"] > 0) and s["gravity"] == 1  # a trip: the open was held up
        assert dev.system == "omega.3 (fake)" and not dev.has_gripper
        t, x, _ = dev.read()
        assert x.shape == (2,) and math.isfinite(t)
        fake.fakeSetPosition(0.02, 0.0, 0.0)  # the held x axis moved 1 cm: the spring pulls it back
        dev.read()
        dev.write_force([0.0, 0.0])
        assert fake_state(fake)["f"][0] == pytest.approx(-5.0, abs=0.05)
    assert fake_state(fake)["forces_on"] == 0


def test_the_device_watchdog_cuts_forces_when_the_loop_stalls(fake):
    import time

    with ForceDimensionDevice(ramp_s=0.0, watchdog_s=0.005) as dev:
        assert dev.watchdog_active and fake_state(fake)["watchdog"] == pytest.approx(0.005)
        dev.read()
        dev.write_force([0.0, 3.0])
        time.sleep(0.05)  # the stimulus, not a wait: a stall of the whole loop, no new command for 50 ms
        dev.read()
        # what the firmware guarantees: after a stall longer than its watchdog the forces are off (a loaded
        # machine may have tripped it earlier too, between open and the first write)
        assert fake_state(fake)["forces_on"] == 0 and fake_state(fake)["trips"] >= 1


def test_force_dimension_ramps_forces_in(fake):
    with ForceDimensionDevice(ramp_s=10.0) as dev:
        dev.read()
        dev.write_force([0.0, 8.0])
        assert 0.0 < fake_state(fake)["f"][2] < 0.1  # a fraction of 8 N right after open()


def test_seven_dof_device_reads_its_gripper(fake):
    fake.fakeReset(35)
    with ForceDimensionDevice() as dev:
        dev.read()
        assert dev.has_gripper and dev.gripper_gap == pytest.approx(0.02)


def test_a_device_that_fails_mid_run_stops_with_zero_force(fake, vsds):
    fake.fakeFailAfter(40)
    res = run_loop(vsds, ForceDimensionDevice(ramp_s=0.0), seconds=2.0)
    assert res.outcome == "stopped" and "communication error" in res.error and "reading the position" in res.error
    assert 30 <= len(res.log) <= 40 and res.log.meta["error"] == res.error
    s = fake_state(fake)
    assert (s["f"] == 0.0).all() and s["forces_on"] == 0


def test_a_paced_loop_runs_without_the_cyclic_gc_and_restores_it(fake, vsds):
    import gc

    from dsguide import FreeMode

    seen = []

    class Watching(FreeMode):
        def tick(self, t, x, v):
            seen.append(gc.isenabled())
            return super().tick(t, x, v)

    assert gc.isenabled()
    res = run_loop(Watching(2), ForceDimensionDevice(ramp_s=0.0), seconds=0.1)  # paced: real hardware
    assert res.error is None and len(seen) > 50 and not any(seen) and gc.isenabled()
    seen.clear()
    run_loop(Watching(2), ReplayDevice(recorded_log(vsds)))  # not paced: the collector stays on
    assert seen and all(seen) and gc.isenabled()


def test_no_device_connected_is_a_clear_error(fake):
    os.environ["FAKE_FD_NO_DEVICE"] = "1"
    try:
        with pytest.raises(DeviceError, match=r"opening the device \(is it connected.*no device found"):
            ForceDimensionDevice().open()
    finally:
        del os.environ["FAKE_FD_NO_DEVICE"]


def test_a_missing_sdk_is_a_clear_error(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("FDSDK", "FORCEDIM_SDK")}
    env["HOME"] = str(tmp_path)  # no ~/.local/lib/libdrd.so either
    code = (
        "from dsguide.devices import ForceDimensionDevice, DeviceError\n"
        "try:\n    ForceDimensionDevice().open()\nexcept DeviceError as e:\n    print('ERROR', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60).stdout
    assert out.startswith("ERROR") and "install the Force Dimension SDK" in out and "FDSDK" in out


def test_replay_reproduces_the_recording_and_records_the_forces(vsds):
    log = recorded_log(vsds)
    dev = ReplayDevice(log)
    res = run_loop(vsds, dev)
    assert res.outcome == "stopped" and len(res.log) == len(log)
    assert np.array_equal(res.log.xm, log.xm)  # the motion is the recording's
    assert np.array_equal(dev.forces, res.log.uc)
    # the controller renders on recorded motion what it rendered live (same states, same VSDS)
    np.testing.assert_allclose(res.log.uc[1:], log.uc[1:], rtol=0, atol=1e-9)


def test_simulated_device_with_an_operator_reaches_the_goal(vsds):
    scene = default_scene()
    op = Novice()
    mapping = vsds.mapping
    op.reset(scene, mapping, scene.device["rate"], 40_000, vsds, np.random.default_rng(0))
    dev = SimulatedDevice(scene, x0=mapping.x_m0).attach(op)
    res = run_loop(vsds, dev, scene=scene, seconds=30.0)
    assert res.outcome == "goal" and np.abs(res.log.uh).max() > 0


# ---------------------------------------------------------------- the Force Dimension device in the native loop
needs_native = pytest.mark.skipif(backend() != "native", reason="the native real-time loop needs the native core")


@needs_native
def test_native_force_law_equals_the_python_adapter():
    """The native adapter's force law (saturation, workspace guard, held axes, ramp, limit) against the
    Python adapter's (Device.guard + ForceDimensionDevice.device_force), on seeded random states: equal
    to 1e-12 N, including non-finite and huge forces and handles outside the workspace."""
    from dsguide.native import native_core

    core = native_core()
    rng = np.random.default_rng(11)
    for axes in [(1, 2), (0, 1, 2), (2, 0), (0,)]:
        kw = {"max_force": 8.0, "ramp_s": 0.5, "hold_stiffness": 400.0, "hold_damping": 4.0}
        dev = ForceDimensionDevice(axes=axes, library=__file__, **kw)  # the library is not loaded here
        cfg = dev.native_twin()
        for _ in range(300):
            p, v, hold = rng.normal(0, 0.06, 3), rng.normal(0, 0.3, 3), rng.normal(0, 0.02, 3)
            f = rng.normal(0, 6.0, len(axes)) * rng.choice([0.1, 1.0, 100.0])
            if rng.random() < 0.1:
                f[rng.integers(len(axes))] = rng.choice([np.nan, np.inf, -np.inf])
            ramp = rng.choice([0.0, rng.random(), 1.0, 3.0])
            applied, full, flags = core.dhd_force(cfg, hold, p, v, f, ramp)
            dev._last_x = p[list(axes)]
            faults, guarded = dev.faults, dev.guarded
            want = dev.guard(f)
            np.testing.assert_allclose(applied, want, rtol=0, atol=1e-12)
            np.testing.assert_allclose(full, dev.device_force(want, p, v, hold, ramp), rtol=0, atol=1e-12)
            assert bool(flags & 1) == (dev.faults > faults) and bool(flags & 2) == (dev.guarded > guarded)
            assert np.isfinite(full).all() and np.linalg.norm(full) <= 8.0 + 1e-12


@needs_native
def test_native_loop_drives_the_force_dimension_device(fake, vsds):
    from dsguide.rt import HapticLoop

    fake.fakeSetPosition(0.01, 0.0, 0.0)
    dev = ForceDimensionDevice(axes=(1, 2), ramp_s=0.0, watchdog_s=0.01)
    loop = HapticLoop(vsds, dev, 1000.0)
    t, x, _ = loop.open()
    s = fake_state(fake)
    assert s["open"] == 1 and s["forces_on"] == 1 and s["gravity"] == 1 and s["watchdog"] == 0.0  # armed by start()
    assert x.shape == (2,) and math.isfinite(t)
    with pytest.raises(TypeError, match="a person holds"):
        loop.set_hand(np.zeros(2), 100.0, 1.0)
    vsds.reset(x, t)
    loop.set_reference(vsds)
    writes0 = s["writes"]
    with loop:
        assert wait_until(lambda: loop.timing()["ticks"] >= 400, 60.0), "the loop did not tick"
        live = fake_state(fake)
        assert loop.running and live["watchdog"] == pytest.approx(0.01, abs=1e-12)
        # a loop thread held up for over 10 ms on a loaded machine trips the firmware watchdog: forces off
        assert live["forces_on"] == 1 or live["trips"] > 0
    s = fake_state(fake)
    assert (s["f"] == 0.0).all() and s["forces_on"] == 0 and s["open"] == 0
    timing = loop.timing()
    assert timing["ticks"] >= 400 and s["writes"] - writes0 >= timing["ticks"]
    assert timing["device"]["system"] == "omega.3 (fake)" and timing["device"]["watchdog_active"]
    assert not timing["device"]["open"]
    log = loop.log()
    norms = np.linalg.norm(log.uc, axis=1)
    assert len(log) == timing["ticks"] and np.isfinite(log.uc).all() and norms.max() <= dev.max_force + 1e-12
    assert norms.max() > 0.1  # guided: the controller pulled
    if s["trips"] == 0:  # the forces stayed on: the handle moved (after a trip only the hand's spring moves it)
        assert np.linalg.norm(log.xm[-1] - log.xm[0]) > 1e-3
    assert (np.diff(log.t) > 0).all() and log.meta["device"] == "Force Dimension device"
    assert loop.error is None


@needs_native
def test_native_loop_ends_on_a_device_failure_with_zero_force(fake, vsds):
    from dsguide.rt import HapticLoop

    fake.fakeFailAfter(150)
    loop = HapticLoop(vsds, ForceDimensionDevice(ramp_s=0.0), 1000.0)
    t, x, _ = loop.open()
    vsds.reset(x, t)
    loop.set_reference(vsds)
    loop.start()
    deadline = time.monotonic() + 5.0
    while loop.running and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not loop.running, "the loop ends by itself on a failed SDK call"
    s = fake_state(fake)
    assert (s["f"] == 0.0).all() and s["forces_on"] == 0  # emergency: zero force, forces off
    assert "reading the position" in loop.error and "communication error" in loop.error
    loop.stop()
    assert fake_state(fake)["open"] == 0 and len(loop.log()) == 148  # reads 1 (open) + 148 ticks + the failing one
    assert loop.log().meta["error"] == loop.error


@needs_native
def test_native_loop_device_errors_are_clear(fake, vsds, tmp_path):
    from dsguide.rt import HapticLoop

    os.environ["FAKE_FD_NO_DEVICE"] = "1"
    try:
        loop = HapticLoop(vsds, ForceDimensionDevice(), 1000.0)
        with pytest.raises(DeviceError, match=r"opening the device \(is it connected.*no device found"):
            loop.open()
        with pytest.raises(DeviceError, match="opening the device"):
            loop.start()
        assert not loop.running
    finally:
        del os.environ["FAKE_FD_NO_DEVICE"]
    with pytest.raises(DeviceError, match="does not exist"):
        HapticLoop(vsds, ForceDimensionDevice(library=tmp_path / "nowhere.so"), 1000.0)
    libm = next(line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines() if "/libm" in line)
    loop = HapticLoop(vsds, ForceDimensionDevice(library=libm), 1000.0)  # a shared library, not the SDK
    with pytest.raises(DeviceError, match="has no dhdOpen"):
        loop.open()
    with pytest.raises(DeviceError, match="cannot load the SDK"):
        HapticLoop(vsds, ForceDimensionDevice(library=__file__), 1000.0).open()  # a file, not a library
    opened = ForceDimensionDevice().open()
    try:
        with pytest.raises(ValueError, match="open in Python"):
            HapticLoop(vsds, opened, 1000.0)
    finally:
        opened.close()
    with pytest.raises(ValueError, match="device_id"):
        ForceDimensionDevice(device_id=-2)


def test_info_says_where_the_sdk_is(fake_lib, tmp_path, monkeypatch):
    from dsguide.jobs import info

    assert info()["Force Dimension SDK"] == fake_lib._name  # the fixture loaded the library by its path
    monkeypatch.setenv("FDSDK", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))
    if not list(Path("/usr/local/lib").glob("libdrd.so*")):
        assert info()["Force Dimension SDK"].startswith("not found (set FDSDK")


@needs_native
def test_run_native_scores_the_trial_and_leaves_zero_force(fake, vsds):
    from dsguide.devices import run_native

    scene = default_scene()
    res = run_native(vsds, ForceDimensionDevice(ramp_s=0.0), scene=scene, seconds=0.5)
    assert res.error is None and res.outcome in ("timeout", "goal", "collision")
    assert res.log.meta["source"] == "dsguide.devices.run_native" and res.log.meta["loop"] == "HapticLoop"
    assert len(res.log) > 300 and res.timing["ticks"] >= len(res.log)
    np.testing.assert_allclose(res.log.xr, vsds.mapping.to_remote(res.log.xm), rtol=0, atol=1e-12)
    s = fake_state(fake)
    assert (s["f"] == 0.0).all() and s["forces_on"] == 0 and s["open"] == 0
    fake.fakeReset(33)
    fake.fakeFailAfter(60)
    res = run_native(vsds, ForceDimensionDevice(ramp_s=0.0), scene=scene, seconds=2.0)
    assert res.outcome == "stopped" and "communication error" in res.error and res.log.meta["error"] == res.error


# ---------------------------------------------------------------- logs the ecosystem opens
@pytest.fixture(scope="module")
def short_log(vsds):
    return run_trial(default_scene(), vsds, Novice(), seed=2, time_limit=0.4).log


def test_mcap_export_reads_back_every_sample(short_log, tmp_path):
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from dsguide.export import TOPICS, export_log

    path = export_log(short_log, tmp_path / "t.mcap", "mcap")
    seen: dict = {}
    with path.open("rb") as fh:
        for schema, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen.setdefault(channel.topic, []).append((message.log_time, msg))
            assert schema.name == TOPICS[channel.topic]
    assert set(seen) == set(TOPICS)
    assert all(len(v) == len(short_log) for k, v in seen.items() if k != "/dsguide/meta")
    pos = np.array([[m.pose.position.y, m.pose.position.z] for _, m in seen["/robot/pose"]])
    assert np.array_equal(pos, short_log.xr)  # every sample, bit for bit (float64)
    force = np.array([[m.wrench.force.y, m.wrench.force.z] for _, m in seen["/master/guidance_force"]])
    assert np.array_equal(force, short_log.uc)
    assert [t for t, _ in seen["/master/pose"]] == [round(t * 1e9) for t in short_log.t]
    assert [m.data for _, m in seen["/guidance/active"]] == short_log.active.tolist()
    assert json.loads(seen["/dsguide/meta"][0][1].data) == short_log.meta


def test_rosbag2_export_reads_back_every_sample(short_log, tmp_path):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from dsguide.export import TOPICS, export_log

    path = export_log(short_log, tmp_path / "bag", "rosbag2", axes=("x", "y"))
    store = get_typestore(Stores.ROS2_HUMBLE)
    seen: dict = {}
    with Reader(path) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for conn, _t, raw in reader.messages():
            seen.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    assert all(len(v) == len(short_log) for k, v in seen.items() if k != "/dsguide/meta")
    vel = np.array([[m.twist.linear.x, m.twist.linear.y] for m in seen["/master/twist"]])
    assert np.array_equal(vel, short_log.vm)
    assert [m.data for m in seen["/guidance/fault"]] == short_log.fault.tolist()


def test_export_refuses_what_it_cannot_do(short_log, tmp_path):
    from dsguide.export import export_log

    (tmp_path / "x.mcap").write_text("keep me")
    with pytest.raises(ValueError, match="exists"):
        export_log(short_log, tmp_path / "x.mcap", "mcap")
    with pytest.raises(ValueError, match="unknown format"):
        export_log(short_log, tmp_path / "y", "bag")
    with pytest.raises(ValueError, match="do not name 2 distinct axes"):
        export_log(short_log, tmp_path / "z.mcap", "mcap", axes=("y", "y"))
    assert (tmp_path / "x.mcap").read_text() == "keep me"


# ---------------------------------------------------------------- the teleop command
def test_teleop_command_on_each_device(fake_lib, tmp_path, capsys, short_log):
    from dsguide.cli import main

    fake_lib.fakeReset(33)
    logs = tmp_path / "logs"
    assert main(["teleop", "--device", "sim", "--log", str(logs), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "outcome                   goal" in out
    if backend() == "native":  # the native loop says which scheduler its thread ran on
        assert re.search(r"loop thread\s+(SCHED_FIFO priority 80|normal scheduler \(real-time refused: .+\))", out), out
    assert main(["teleop", "--device", "forcedimension", "--seconds", "0.3", "--log", str(logs), "--quiet"]) == 0
    short_log.save(tmp_path / "rec.csv")
    assert main(["teleop", "--device", f"replay:{tmp_path / 'rec.csv'}", "--controller", "flow", "--log", str(logs),
                 "--quiet"]) == 0  # fmt: skip
    files = sorted(logs.glob("*.csv"))
    assert len(files) == 3
    from dsguide.teleop import TrialLog

    devices_seen = {TrialLog.load(f).meta["device"] for f in files}
    fd = next(TrialLog.load(f) for f in files if TrialLog.load(f).meta["device"] == "Force Dimension device")
    assert fd.meta["source"] == ("dsguide.devices.run_native" if backend() == "native" else "dsguide.devices.run_loop")
    assert devices_seen == {"simulated master", "Force Dimension device", "replay"}
    sim = next(TrialLog.load(f) for f in files if TrialLog.load(f).meta["device"] == "simulated master")
    assert sim.meta["loop"] in ("HapticLoop", "PythonHapticLoop")  # sim: the real-time loop
    assert main(["export", str(files[0]), "--out", str(tmp_path / "e.mcap")]) == 0


@needs_native
def test_teleop_on_a_force_dimension_device_in_3d(fake_lib, tmp_path, capsys):
    from dsguide.cli import main
    from dsguide.teleop import TrialLog

    fake_lib.fakeReset(33)
    scene = Path(__file__).parent.parent / "examples" / "scenes" / "box_task_3d.toml"
    assert main(["teleop", "--device", "forcedimension", "--scene", str(scene), "--seconds", "0.3", "--log", str(tmp_path),
                 "--quiet"]) == 0  # fmt: skip
    (path,) = tmp_path.glob("*.csv")
    log = TrialLog.load(path)
    assert log.dim == 3 and log.meta["source"] == "dsguide.devices.run_native" and len(log) > 200
    assert np.isfinite(log.uc).all() and np.linalg.norm(log.uc, axis=1).max() <= DEFAULT_MAX_FORCE + 1e-12
    s = fake_state(fake_lib)
    assert (s["f"] == 0.0).all() and s["forces_on"] == 0 and s["open"] == 0


def test_teleop_command_reports_a_failing_device_and_keeps_the_log(fake_lib, tmp_path, capsys):
    from dsguide.cli import main

    fake_lib.fakeReset(33)
    fake_lib.fakeFailAfter(100)
    assert main(["teleop", "--device", "forcedimension", "--seconds", "5", "--log", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "communication error" in err and "the force was zeroed" in err and "Traceback" not in err
    (log,) = tmp_path.glob("*.csv")
    from dsguide.teleop import TrialLog

    assert TrialLog.load(log).meta["outcome"] == "stopped" and (fake_state(fake_lib)["f"] == 0.0).all()


@pytest.mark.slow
def test_ctrl_c_stops_teleop_with_zero_force_and_a_complete_log(tmp_path):
    import signal

    from dsguide.teleop import TrialLog

    cmd = [sys.executable, "-m", "dsguide", "teleop", "--controller", "free", "--operator", "none", "--seconds", "100000",
           "--log", str(tmp_path)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=as_from_a_shell)
    # the log is written at the end only: wait for the loop to have ticked a while (its status line)
    ticking = threading.Event()

    def watch() -> None:
        for line in proc.stderr:  # the status line, once per second of device time: "t    2.00 s  1000 Hz ..."
            if (m := re.match(r"t\s+([\d.]+) s", line)) and float(m.group(1)) >= 2.0:
                ticking.set()
                break

    threading.Thread(target=watch, daemon=True).start()
    assert ticking.wait(120.0), "teleop never reported 2 s of device time"
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    (log,) = tmp_path.glob("*.csv")
    loaded = TrialLog.load(log)
    assert loaded.meta["outcome"] == "stopped" and len(loaded) > 1000
    assert "outcome                   stopped" in out


# ---------------------------------------------------------------- the simulated master in the real-time loop
@pytest.mark.slow
def test_the_live_loop_with_a_simulated_operator_is_the_simulated_trial_in_real_time():
    """``run_live`` (the native HapticLoop, wall-clock time) and ``run_trial`` (as fast as it can) tick the
    same controller, operator and device in the same order: the same motion to 1e-9 m and the same outcome."""
    from dsguide import backend
    from dsguide.devices import run_live
    from dsguide.learning import learn

    if backend() != "native":
        pytest.skip("the real-time loop with a native operator needs the native core")
    scene = default_scene()
    model = learn(attractor=scene.goal).model
    live = run_live(VSDS(model, scene.mapping()), scene, operator=Novice(), seed=4, budget=1.0)  # no watchdog: equality
    ref = run_trial(scene, VSDS(model, scene.mapping()), Novice(), seed=4)
    assert live.log.meta["loop"] == "HapticLoop"
    assert live.outcome == ref.outcome == "goal"
    # the loop logs the state after each tick's step, run_trial before it: live row k is ref row k + 1
    assert len(live.log) == len(ref.log) - 1
    np.testing.assert_allclose(live.log.xm, ref.log.xm[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(live.log.uh, ref.log.uh[:-1], rtol=0, atol=1e-9)
    assert live.timing["ticks"] >= len(live.log) and live.timing["wall_s"] >= 0.9 * live.log.t[-1]  # in real time
    assert live.log.uc[-1].any() and live.timing["watchdog_trips"] == 0
