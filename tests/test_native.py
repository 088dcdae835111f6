"""The native core (issue 10) against its Python reference, and the real-time loop.

Equality tolerances: forces 1e-12 N (the same operations in another order: sums over attractors
are accumulated differently); the device and the collision check are bitwise equal (same
operations, no fused multiply-add). Timing is not asserted here beyond "the loop ran": speed is
measured in ``benchmarks/bench_native.py``.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from dsguide import VSDS, EnergyTank, FreeMode, LinearDS, StartActivation, TerminalBlend, Tunnel, WorkspaceMapping, backend
from dsguide.control import FAULT_INPUT
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice, Novice, release, run_trial, trial_metrics

pytestmark = pytest.mark.skipif(backend() != "native", reason="the native core is not built (or DSGUIDE_BACKEND=python)")

FORCE_TOL = 1e-12
"""Agreement of native and Python forces [N]."""


@pytest.fixture(scope="module")
def pair(learned):
    """A native and a Python VSDS on the paper's task, tunnel on."""
    scene = default_scene()
    mapping = scene.mapping(x_m0=np.zeros(2))
    return VSDS(learned.model, mapping), VSDS(learned.model, mapping, native=False)


def random_state(ctrl, rng, spread=0.01):
    x = ctrl.attractors[rng.integers(ctrl.n_attractors)] + rng.normal(0, spread, ctrl.dim)
    return x, rng.normal(0, 0.1, ctrl.dim)


def same(a, b):
    np.testing.assert_allclose(a.force, b.force, rtol=0, atol=FORCE_TOL)
    assert (a.active, a.fault, a.saturated) == (b.active, b.fault, b.saturated)
    assert a.closeness == pytest.approx(b.closeness, rel=1e-12, abs=1e-300)
    assert a.k_perp == pytest.approx(b.k_perp, rel=1e-12, abs=1e-9)


def test_backend_is_native_and_the_tick_runs_natively(pair):
    native, python = pair
    assert native.native and not python.native


@pytest.mark.parametrize("options", [{}, {"terminal": TerminalBlend(enabled=False)}, {"activation": StartActivation(floor=1.0)}])
def test_vsds_tick_equals_the_python_reference_2d(learned, options):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    a = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False), **options)
    b = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False), native=False, **options)
    rng = np.random.default_rng(1)
    saturated = 0
    for _ in range(3000):
        x, v = random_state(a, rng, spread=rng.choice([0.001, 0.01, 0.05]))
        ca, cb = a.tick(0.5, x, v), b.tick(0.5, x, v)
        same(ca, cb)
        np.testing.assert_allclose(a.spring_term, b.spring_term, rtol=0, atol=FORCE_TOL)
        np.testing.assert_allclose(a.damping_term, b.damping_term, rtol=0, atol=FORCE_TOL)
        saturated += ca.saturated
    assert 0 < saturated < 3000  # both regimes were compared


def test_vsds_tick_equals_the_python_reference_3d(learned_3d):
    model, _ = learned_3d
    start = np.array([0.0, -0.047, 0.151])
    mapping = WorkspaceMapping(1 / 3, start, np.zeros(3))
    a, b = VSDS(model, mapping), VSDS(model, mapping, native=False)
    rng = np.random.default_rng(2)
    for _ in range(1000):
        a.reset(mapping.x_m0)
        b.reset(mapping.x_m0)
        x, v = random_state(a, rng)
        same(a.tick(0.1, x, v), b.tick(0.1, x, v))


def test_tunnel_latch_and_faults_match(pair):
    a, b = pair
    for ctrl in pair:
        ctrl.reset(np.zeros(2))
    inside = a.attractors[5].copy()
    far = inside + np.array([0.2, 0.0])
    sequence = [inside, far, inside, np.array([np.nan, 0.0]), inside]
    for x in sequence:
        ca, cb = a.tick(0.0, x, np.zeros(2)).copy(), b.tick(0.0, x, np.zeros(2)).copy()
        same(ca, cb)
    assert not a.active and not b.active  # latched off after leaving the tunnel, also when back inside
    ca = a.tick(math.inf, inside, np.zeros(2))
    assert ca.fault == FAULT_INPUT and not ca.force.any()
    for ctrl in pair:
        ctrl.reset(np.zeros(2))
    assert a.active and b.active
    same(a.tick(0.0, inside, np.zeros(2)), b.tick(0.0, inside, np.zeros(2)))


def test_energy_tank_over_a_native_vsds_equals_the_python_one(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    runs = []
    for native in (True, False):
        tank = EnergyTank(VSDS(learned.model, mapping, native=native), initial=0.02, maximum=0.05, low=0.005)
        tank.reset(np.zeros(2))
        runs.append(
            release(tank, tank.vsds.attractors[4] + 0.005, 2.0, device=MasterDevice(2, workspace=[1.0, 1.0], friction=3.0))
        )
    np.testing.assert_allclose(runs[0][0], runs[1][0], rtol=0, atol=1e-9)  # positions over 2,000 ticks [m]
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=0, atol=1e-9)  # injected energy [J]


def test_native_device_equals_the_python_device_bitwise():
    from dsguide.native import native_core

    core = native_core()
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        py = MasterDevice(dim, mass=0.3, friction=0.7, max_force=12.0, rate=1000.0)
        nat = core.DeviceCore(dim, 0.3, 0.7, 12.0, 1000.0, py.lower, py.upper)
        x0 = rng.uniform(-0.02, 0.02, dim)
        py.reset(x0)
        nat.reset(x0, np.zeros(dim), 0.0)
        for k in range(3000):
            fc = rng.normal(0, 10, dim)  # saturates often
            fh = rng.normal(0, 2, dim)
            if k % 500 == 7:
                fc[0] = np.nan
            py.step(fc, fh)
            nat.step(fc, fh)
            assert list(nat.x) == py.x.tolist() and list(nat.v) == py.v.tolist()
        assert nat.faults == py.faults > 0


def test_native_collision_check_equals_the_scene():
    from dsguide.native import native_core

    scene = default_scene()
    boxes = np.array([np.concatenate([b.lo, b.hi]) for b in scene.colliders])
    nat = native_core().SceneCore(2, boxes, scene.end_effector_radius)
    touches = scene.collision_check()
    P = np.random.default_rng(4).uniform([-0.2, -0.1], [0.7, 0.5], (5000, 2))
    assert [nat.touches(p) for p in P] == [touches(p.tolist()) for p in P]


def test_a_simulated_trial_is_the_same_on_both_backends(learned):
    scene = default_scene()
    results = [run_trial(scene, VSDS(learned.model, scene.mapping(), native=n), Novice(), seed=2) for n in (True, False)]
    a, b = (r.log for r in results)
    k = min(len(a), len(b), 2000)
    np.testing.assert_allclose(a.xm[:k], b.xm[:k], rtol=0, atol=1e-9)  # per tick over the first 2 s [m]
    assert results[0].outcome == results[1].outcome == "goal"
    ma, mb = trial_metrics(a), trial_metrics(b)
    for key in ("time_s", "jerk", "effort", "opposition"):
        assert ma[key] == pytest.approx(mb[key], rel=1e-6, abs=1e-12)


# ---------------------------------------------------------------- the real-time loop
def make_loop(ctrl, **kw):
    from dsguide.rt import HapticLoop

    dev = MasterDevice(ctrl.dim, workspace=[0.5] * ctrl.dim)
    dev.reset(np.zeros(ctrl.dim) if isinstance(ctrl, FreeMode) else ctrl.mapping.x_m0)
    kw.setdefault("budget", 1.0)  # the watchdog has its own test: a loaded machine must not change these runs
    return HapticLoop(ctrl, dev, **kw)


def ticked(loop, n: int, seconds: float = 60.0) -> None:
    """Wait until the running loop has ticked ``n`` times (a condition, not a fixed sleep; generous bound)."""
    deadline = time.monotonic() + seconds
    while loop.snapshot()["ticks"] < n:
        assert time.monotonic() < deadline, f"the loop ticked {loop.snapshot()['ticks']} of {n} times in {seconds} s"
        time.sleep(0.002)


def test_loop_runs_guides_logs_and_stops_with_zero_force(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    vsds = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False))
    vsds.reset(mapping.x_m0)
    loop = make_loop(vsds, rate_hz=1000.0)
    with loop:
        ticked(loop, 400)
        live = loop.snapshot()
    assert live["active"] and live["ticks"] > 100
    assert np.linalg.norm(live["force"]) > 0.0
    final = loop.snapshot()
    assert final["force"] == [0.0, 0.0], "stopping leaves zero force"
    timing = loop.timing()
    assert timing["ticks"] >= 100 and "lateness_p99_s" in timing
    log = loop.log()
    assert len(log) == timing["ticks"] - timing["dropped_rows"]
    np.testing.assert_allclose(np.diff(log.t), 1e-3, rtol=1e-9, atol=0)  # one row per simulated ms
    assert np.isfinite(log.xm).all() and log.active.all()
    # the guided device moved along the path: farther along than where it started
    assert np.linalg.norm(log.xm[-1] - log.xm[0]) > 1e-3


def test_loop_hand_coupling_and_reference_swap(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    loop = make_loop(FreeMode(2), rate_hz=1000.0)
    target = np.array([0.02, -0.01])
    loop.set_hand(target, 200.0, 10.0)
    with loop:
        ticked(loop, 500)
        moved = loop.snapshot()
        vsds = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False))
        vsds.reset(mapping.x_m0)
        loop.release_hand()
        loop.set_reference(vsds)  # swapped in between two ticks
        swapped = loop.snapshot()["ticks"]
        ticked(loop, swapped + 200)
        guided = loop.snapshot()
    assert np.linalg.norm(np.array(moved["x"]) - target) < 2e-3  # the hand pulled the free device to its target
    assert not moved["active"] and guided["active"]


def test_open_gives_the_simulated_masters_state():
    from dsguide.rt import HapticLoop

    device = MasterDevice(2)
    device.reset(np.array([0.01, -0.02]), np.array([0.1, 0.0]))
    loop = HapticLoop(FreeMode(2), device, rate_hz=1.0)  # 1 Hz: the first tick is a second away
    t, x, v = loop.open()
    assert t == 0.0
    np.testing.assert_array_equal(x, [0.01, -0.02])
    np.testing.assert_array_equal(v, [0.1, 0.0])
    with loop:
        snap = loop.snapshot()
    # before the first tick the snapshot is the device's state (not zeros); a machine too busy to read it
    # within the second has ticked once, and the state moved on
    assert snap["ticks"] > 0 or (snap["x"] == [0.01, -0.02] and snap["v"] == [0.1, 0.0])


def test_watchdog_zeroes_an_overrunning_tick(learned):
    from dsguide.native import native_core

    mapping = default_scene().mapping(x_m0=np.zeros(2))
    vsds = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False))
    vsds.reset(mapping.x_m0)
    loop = make_loop(vsds, rate_hz=1000.0, budget=1e-9)  # every tick is over budget
    with loop:
        ticked(loop, 100)
    log = loop.log()
    assert len(log) > 50 and not log.uc.any()
    assert (log.fault & native_core().FAULT_OVERRUN).all()
    assert loop.timing()["watchdog_trips"] == len(log)


def test_realtime_loop_reports_the_scheduler_it_got(learned):
    """``realtime=True`` (the default) asks for SCHED_FIFO in the loop thread: granted (root, CAP_SYS_NICE, an rtprio
    limit) it is reported as the priority; refused, the loop still guides and says why."""
    from dsguide.jobs import info
    from dsguide.rt import REALTIME_PRIORITY, realtime_available

    mapping = default_scene().mapping(x_m0=np.zeros(2))
    vsds = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False))
    vsds.reset(mapping.x_m0)
    loop = make_loop(vsds, rate_hz=1000.0, realtime=True)
    with loop:
        ticked(loop, 150)
    t = loop.timing()
    assert t["ticks"] > 100 and loop.snapshot()["force"] == [0.0, 0.0]
    if t["priority"]:
        assert t["priority"] == REALTIME_PRIORITY and t["priority_error"] == ""
    else:
        assert t["priority_error"]  # refused: the reason is reported
    assert realtime_available()[0] == bool(t["priority"])  # the probe dsguide info shows predicts it
    assert "real-time loop" in info() and info()["real-time loop"] == realtime_available()[1]
    plain = make_loop(FreeMode(2), rate_hz=1000.0, realtime=False)
    with plain:
        ticked(plain, 10)
    assert plain.timing()["priority"] == 0 and plain.timing()["priority_error"] == ""
    with pytest.raises(ValueError, match="spin"):
        make_loop(FreeMode(2), spin=-1.0)


def test_loop_pins_its_thread_to_a_cpu():
    cpu = max(os.sched_getaffinity(0))
    loop = make_loop(FreeMode(2), rate_hz=1000.0, cpu=cpu)
    with loop:
        ticked(loop, 60)
    t = loop.timing()
    assert t["cpu"] == cpu and t["cpu_error"] == "" and t["ticks"] > 50
    free = make_loop(FreeMode(2), rate_hz=1000.0)
    with free:
        ticked(free, 10)
    assert free.timing()["cpu"] == -1 and free.timing()["cpu_error"] == ""  # not pinned by default
    for bad in (-1, 10_000, 1.5, True):
        with pytest.raises(ValueError, match="cpu must be one of"):
            make_loop(FreeMode(2), cpu=bad)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root to drop the privilege")
def test_a_refused_realtime_request_falls_back_to_the_normal_scheduler():
    """Without the privilege (a process that gave up root) the request is refused: the loop runs on the
    normal scheduler, ticks, and reports the refusal."""
    code = "\n".join(
        [
            "import os, time",
            "from dsguide import FreeMode",
            "from dsguide.rt import HapticLoop, realtime_available",
            "from dsguide.teleop import MasterDevice",
            "os.setgid(65534); os.setuid(65534)  # nobody: no CAP_SYS_NICE, rtprio limit 0",
            "print(realtime_available())",
            "loop = HapticLoop(FreeMode(2), MasterDevice(2), rate_hz=1000.0, realtime=True)",
            "with loop:",
            "    deadline = time.monotonic() + 60  # wait on the ticks, not a fixed time (a loaded machine)",
            "    while loop.timing()['ticks'] <= 100 and time.monotonic() < deadline:",
            "        time.sleep(0.005)",
            "t = loop.timing()",
            "print(t['priority'], t['ticks'] > 100, t['priority_error'])",
        ]
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    probe, loop = run.stdout.strip().splitlines()
    priority, ticked, why = loop.split(" ", 2)
    assert priority == "0" and ticked == "True" and "not permitted" in why
    assert probe.startswith("(False, 'refused (Operation not permitted)")  # dsguide info says so beforehand


def test_loop_refuses_what_the_core_does_not_have(learned):
    from dsguide.rt import HapticLoop

    mapping = default_scene().mapping(x_m0=np.zeros(2))
    from dsguide import FlowController

    with pytest.raises(TypeError, match="has no native tick"):
        HapticLoop(FlowController(lambda x: -np.asarray(x), mapping), MasterDevice(2))  # a DS the core does not know
    with pytest.raises(TypeError, match="native=False"):
        HapticLoop(VSDS(learned.model, mapping, native=False), MasterDevice(2))
    with pytest.raises(ValueError, match="rate_hz"):
        HapticLoop(FreeMode(2), MasterDevice(2), rate_hz=0.0)


def test_python_backend_is_forced_by_the_environment():
    env = {**os.environ, "DSGUIDE_BACKEND": "python"}
    code = "\n".join(
        [
            "import dsguide",
            "from dsguide import FreeMode",
            "from dsguide.rt import HapticLoop",
            "from dsguide.teleop import MasterDevice",
            "print(dsguide.backend())",
            "try:",
            "    HapticLoop(FreeMode(2), MasterDevice(2))",
            "except ImportError as e:",
            "    print('refused:', e)",
        ]
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120).stdout
    assert out.startswith("python") and "refused: HapticLoop needs dsguide's native core" in out
    version = subprocess.run([sys.executable, "-m", "dsguide", "--version"], env=env, capture_output=True, text=True).stdout
    assert "(python backend)" in version


def test_native_ticks_a_linear_ds_too():
    start = np.array([0.0, 0.3])
    a = VSDS(LinearDS([0.4, 0.1]), WorkspaceMapping.identity(start))
    b = VSDS(LinearDS([0.4, 0.1]), WorkspaceMapping.identity(start), native=False)
    rng = np.random.default_rng(5)
    for _ in range(500):
        x, v = random_state(a, rng)
        a.reset(start)
        b.reset(start)
        same(a.tick(0.0, x, v), b.tick(0.0, x, v))


# ---------------------------------------------------------------- the LMDS one-point query
LMDS_TOL = 1e-9
"""Agreement of native and Python LMDS velocities [m/s] and variances (seen: ~1e-12)."""


@pytest.mark.parametrize("encoding", ["angle", "unit"])
def test_native_lmds_query_equals_the_python_model_2d(learned, encoding):
    from dsguide import LinearDS, ModulatedDS

    model = (
        learned.model
        if encoding == "angle"
        else ModulatedDS.fit(learned.demos, LinearDS(learned.model.attractor), angle_encoding="unit")
    )
    core = model.native_twin()
    rng = np.random.default_rng(6)
    far = linear = 0
    for _ in range(2000):
        x = model.X[rng.integers(model.n_points)] + rng.normal(0, rng.choice([0.003, 0.02, 0.3]), 2)
        v, var = core.query(x)
        np.testing.assert_allclose(v, model(x), rtol=0, atol=LMDS_TOL)
        assert var == pytest.approx(model.variance(x), abs=LMDS_TOL)
        assert core.variance(x) == pytest.approx(var, abs=1e-15)
        far += bool(np.array_equal(model(x), model.base(x)))
    for x in model.attractor + rng.normal(0, 0.5 * model.straight_radius, (200, 2)):  # the proven linear region
        np.testing.assert_allclose(core.velocity(x), model(x), rtol=0, atol=LMDS_TOL)
        linear += 1
    assert far > 100 and linear == 200  # queries away from the data and in the goal region were compared


def test_native_lmds_query_equals_the_python_model_3d(learned_3d):
    model, _ = learned_3d
    core = model.native_twin()
    rng = np.random.default_rng(7)
    for _ in range(1000):
        x = model.X[rng.integers(model.n_points)] + rng.normal(0, 0.01, 3)
        v, var = core.query(x)
        np.testing.assert_allclose(v, model(x), rtol=0, atol=LMDS_TOL)
        assert var == pytest.approx(model.variance(x), abs=LMDS_TOL)


def test_native_lmds_query_on_a_dense_model_equals_the_python_model():
    """M = 288 with ~190 near points per query: the weights are accumulated eight rows of P at a time
    (with remainders), as in a real model; the results are the reference's."""
    from dsguide.learning import learn

    model = learn(n_points=420).model
    core = model.native_twin()
    rng = np.random.default_rng(16)
    Q = model.X[rng.integers(model.n_points, size=300)] + rng.normal(0, 0.01, (300, 2))
    native = np.array([np.r_[core.query(x)[0], core.query(x)[1]] for x in Q])
    reference = np.array([np.r_[model(x), model.variance(x)] for x in Q])
    np.testing.assert_allclose(native, reference, rtol=0, atol=LMDS_TOL)
    assert np.ptp(reference[:, :2]) > 0.01  # the queries are modulated, not the base DS everywhere


def test_native_lmds_caps_and_clamps(learned):
    from dsguide import LinearDS, ModulatedDS

    capped = ModulatedDS.fit(learned.demos, LinearDS(learned.model.attractor), max_speed=0.05)
    core = capped.native_twin()
    for x in ([1.2, -0.6], [-0.8, 0.9], capped.X[10] + 0.001):
        assert np.linalg.norm(core.velocity(np.array(x))) <= 0.05 + 1e-15
        np.testing.assert_allclose(core.velocity(np.array(x)), capped(np.array(x)), rtol=0, atol=LMDS_TOL)


# ---------------------------------------------------------------- the flow controller
def test_native_flow_controller_equals_the_python_one(learned, learned_3d):
    from dsguide import FlowController

    cases = [(learned.model, default_scene().mapping(x_m0=np.array([0.01, -0.02])))]
    model3, _ = learned_3d
    cases.append((model3, WorkspaceMapping(1 / 3, np.array([0.0, -0.047, 0.151]), np.zeros(3))))
    cases.append((LinearDS([0.4, 0.1]), WorkspaceMapping(1 / 3, np.array([0.0, 0.3]), np.zeros(2))))
    rng = np.random.default_rng(8)
    for ds, mapping in cases:
        a, b = FlowController(ds, mapping), FlowController(ds, mapping, native=False)
        assert a.native_twin() is not None and b.native_twin() is None
        for ctrl in (a, b):
            ctrl.reset(mapping.x_m0)
        for k in range(1500):
            x = mapping.x_m0 + rng.normal(0, 0.05, mapping.dim)
            v = rng.normal(0, 0.1, mapping.dim) if k % 3 else np.zeros(mapping.dim)
            if k == 700:
                x = x * np.nan
            ca, cb = a.tick(0.1, x, v).copy(), b.tick(0.1, x, v).copy()
            np.testing.assert_allclose(ca.force, cb.force, rtol=0, atol=1e-9)
            assert (ca.active, ca.fault, ca.saturated) == (cb.active, cb.fault, cb.saturated)
            if ca.fault == 0:
                np.testing.assert_allclose(a.desired_velocity, b.desired_velocity, rtol=0, atol=1e-12)


def test_loop_runs_the_flow_controller(learned):
    from dsguide import FlowController

    mapping = default_scene().mapping(x_m0=np.zeros(2))
    flow = FlowController(learned.model, mapping)
    flow.reset(mapping.x_m0)
    loop = make_loop(flow, rate_hz=1000.0)
    with loop:
        ticked(loop, 300)
    log = loop.log()
    assert len(log) > 100 and log.active.all() and np.isfinite(log.uc).all()
    assert np.abs(log.uc).max() > 0.0  # it pushes the resting device toward the desired velocity
    assert loop.snapshot()["force"] == [0.0, 0.0]


# ---------------------------------------------------------------- open-loop impedance
def test_native_impedance_controller_equals_the_python_one(learned):
    from dsguide import ImpedanceController

    mapping = default_scene().mapping(x_m0=np.array([0.01, 0.0]))
    a, b = ImpedanceController(learned.model, mapping), ImpedanceController(learned.model, mapping, native=False)
    assert a.native_twin() is not None and b.native_twin() is None
    for ctrl in (a, b):
        ctrl.reset(mapping.x_m0, t0=0.25)
    rng = np.random.default_rng(9)
    for k in range(2000):
        t = rng.uniform(-1.0, a.duration + 2.0)  # before, along and after the reference
        x = a.desired_position(t) + rng.normal(0, 0.01, 2)
        v = rng.normal(0, 0.1, 2)
        if k == 1000:
            t = math.nan
        ca, cb = a.tick(t, x, v).copy(), b.tick(t, x, v).copy()
        # [N]: the two references are integrated by the core and by Python, ~1e-14 m apart (1800 N/m)
        np.testing.assert_allclose(ca.force, cb.force, rtol=0, atol=1e-10)
        assert (ca.active, ca.fault, ca.saturated, ca.k_perp) == (cb.active, cb.fault, cb.saturated, cb.k_perp)


def test_loop_runs_the_impedance_controller(learned):
    from dsguide import ImpedanceController

    mapping = default_scene().mapping(x_m0=np.zeros(2))
    imp = ImpedanceController(learned.model, mapping)
    imp.reset(mapping.x_m0)
    loop = make_loop(imp, rate_hz=1000.0)
    with loop:
        ticked(loop, 500)
    log = loop.log()
    # the device follows the replayed reference: within a few mm of x_d(t) after the first 0.2 s
    late = log.t > 0.2
    err = np.linalg.norm(log.xm[late] - np.array([imp.desired_position(t) for t in log.t[late]]), axis=1)
    assert late.sum() > 100 and err.max() < 5e-3
    assert loop.snapshot()["force"] == [0.0, 0.0]


def test_native_controllers_copy_and_pickle(learned):
    import copy
    import pickle

    from dsguide import FlowController, ImpedanceController

    mapping = default_scene().mapping(x_m0=np.zeros(2))
    vsds = VSDS(learned.model, mapping)
    vsds.reset(mapping.x_m0)
    vsds.tick(0.0, vsds.attractors[3] + 0.3, np.zeros(2))  # leave the tunnel: latched
    for ctrl in (vsds, FlowController(learned.model, mapping), ImpedanceController(learned.model, mapping)):
        for twin in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
            assert twin.native_twin() is not None and twin.native_twin() is not ctrl.native_twin()
            x, v = mapping.x_m0 + 0.01, np.array([0.02, 0.0])
            np.testing.assert_allclose(twin.tick(0.5, x, v).force, ctrl.tick(0.5, x, v).force, rtol=0, atol=0)
    assert not copy.deepcopy(vsds).active  # the latch survives the copy


# ---------------------------------------------------------------- the energy tank
def test_native_energy_tank_equals_the_python_one_over_a_release(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    runs, tanks = [], []
    for native in (True, False):
        tank = EnergyTank(VSDS(learned.model, mapping, native=native), initial=2e-3, maximum=0.01, low=1e-4)
        tank.reset(np.zeros(2))
        assert (tank.native_twin() is not None) == native
        runs.append(
            release(
                tank,
                tank.vsds.attractors[5] + np.array([0.03, -0.03]),
                1.5,
                device=MasterDevice(2, workspace=[1.0, 1.0], friction=5.0),
            )
        )
        tanks.append(tank)
    np.testing.assert_allclose(runs[0][0], runs[1][0], rtol=0, atol=1e-12)  # positions [m]
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=0, atol=1e-12)  # injected energy [J]
    assert tanks[0].level == pytest.approx(tanks[1].level, abs=1e-12)
    assert tanks[0].injected == pytest.approx(tanks[1].injected, abs=1e-12)
    assert runs[0][1].max() <= 2e-3 + 1e-12  # the guarantee, natively


def test_loop_runs_the_energy_tank(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    tank = EnergyTank(VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False)), initial=0.05, maximum=0.1, low=0.005)
    tank.reset(mapping.x_m0)
    loop = make_loop(tank, rate_hz=1000.0)
    with loop:
        ticked(loop, 300)
        state = loop.snapshot()
    assert state["active"] and 0.0 < state["tank"] <= 0.1


# ---------------------------------------------------------------- simulated trials in the core
def scene_3d():
    """The paper's task extruded 0.2 m along x (the lifted 3-D model's frame)."""
    from dsguide.scene import Scene

    base = default_scene()
    boxes = "\n".join(
        f'[[boxes]]\nname = "{b.name}"\nkind = "{b.kind}"\n'
        f"min = [-0.1, {b.lo[0]}, {b.lo[1]}]\nmax = [0.1, {b.hi[0]}, {b.hi[1]}]\n"
        for b in base.boxes
    )
    waypoints = ", ".join(f"[0.0, {p[0]}, {p[1]}]" for p in base.waypoints)
    text = f"""
[scene]
name = "box reaching, 3-D"
[goal]
position = [0.0, 0.40, 0.10]
[starts]
default = [0.0, -0.047, 0.151]
{boxes}
[demonstration]
waypoints = [{waypoints}]
[device]
workspace = [0.16, 0.16, 0.11]
"""
    return Scene.from_toml(text, source="scene_3d")


def operator_twins(scene, ctrl, op, seed, n_ticks):
    """An operator reset for a trial and its native hand."""
    mapping = ctrl.mapping if hasattr(ctrl, "mapping") else scene.mapping()
    op.reset(scene, mapping, 1000.0, n_ticks, ctrl, np.random.default_rng(seed))
    return op.native_twin()


@pytest.mark.parametrize("dim", [2, 3])
def test_native_hand_equals_the_python_operator(learned, learned_3d, dim):
    from dsguide.teleop import Novice
    from dsguide.teleop.operators import HandParameters

    scene = default_scene() if dim == 2 else scene_3d()
    model = learned.model if dim == 2 else learned_3d[0]
    ctrl = VSDS(model, scene.mapping(), native=False)
    rng = np.random.default_rng(11 + dim)
    hands = [
        HandParameters(),
        HandParameters(yield_=0.0, adapt_time=math.inf, noise=0.0),
        HandParameters(delay=0.0, yield_=1.0),
        HandParameters(carry=1.0, cocontraction=0.4),
        HandParameters(carry=1.0, yield_=0.8, homing_distance=0.5, homing_pace=0.6),
    ]  # the homing phase from the start
    for k, hand in enumerate(hands):
        op = Novice(hand)
        twin = operator_twins(scene, ctrl, op, k, 3000)
        worst = 0.0
        x = ctrl.mapping.x_m0.copy()
        for tick in range(3000):  # a wandering device and random felt forces: every branch of the hand model
            x = x + rng.normal(0, 4e-4, dim)
            v, u = rng.normal(0, 0.05, dim), rng.normal(0, 3.0, dim) * (tick % 500 > 250)
            a, b = op.force(tick * 1e-3, x, v, u), np.array(twin.force(x, v, u))
            worst = max(worst, float(np.abs(a - b).max()))
        assert worst == 0.0, f"hand {k}: native and Python forces differ by {worst:.3g} N"  # same operations: bitwise
        assert op._homing == (hand.homing_distance > 0)


def test_native_hand_searches_the_plan_ahead_as_the_python_one():
    """A U-shaped plan (master side) and a device, then a robot seen, crossing the inside of the U toward its far
    leg: both hands search the plan ahead (RESCAN_RADIUS) at the same ticks and give the same forces, bitwise."""
    from dsguide.teleop import Novice
    from dsguide.teleop.operators import HandParameters

    scene = default_scene()
    ctrl = FreeMode(2)
    op = Novice(HandParameters(carry=1.0, noise=0.0, start_delay=0.2))
    op.reset(scene, scene.mapping(), 1000.0, 2000, ctrl, np.random.default_rng(0))
    u = np.linspace(0.0, 0.06, 61)
    x0 = op._plan[0]
    plan = x0 + np.vstack([np.column_stack([0 * u, u]), np.column_stack([u[1:], 0 * u[1:] + 0.06]),
                           np.column_stack([0 * u[1:] + 0.06, 0.06 - u[1:]])])  # fmt: skip
    op._plan = plan
    op._s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan, axis=0), axis=1))])
    op._length = float(op._s[-1])
    twin = op.native_twin()
    jumps, worst = 0, 0.0
    for tick in range(1500):
        x = x0 + np.array([0.055 * tick / 1500, 0.01])
        seen = x0 + np.array([0.05 * tick / 1500, 0.005])
        before = list(op._seg)
        a = op.force(tick * 1e-3, x, np.zeros(2), np.zeros(2), seen=seen)
        b = np.array(twin.force_seen(x, np.zeros(2), np.zeros(2), seen))
        jumps += any(abs(p - q) > 5 for p, q in zip(op._seg, before, strict=True))
        worst = max(worst, float(np.abs(a - b).max()))
    assert jumps > 0 and worst == 0.0, (jumps, worst)


def test_native_free_mode_equals_the_python_one():
    from dsguide.control import FAULT_INPUT

    a, b = FreeMode(2), FreeMode(2, native=False)
    assert a.native_twin() is not None and b.native_twin() is None
    for x in (np.array([0.1, 0.2]), np.array([np.nan, 0.0])):
        ca, cb = a.tick(0.0, x, np.zeros(2)).copy(), b.tick(0.0, x, np.zeros(2)).copy()
        assert np.array_equal(ca.force, cb.force) and (ca.active, ca.fault) == (cb.active, cb.fault)
    assert ca.fault == FAULT_INPUT


def trial_pair(scene, ctrl, op, seed, **kw):
    return [run_trial(scene, ctrl, op, seed=seed, record=True, native=n, **kw) for n in (True, False)]


@pytest.mark.parametrize("condition", ["VS", "FL", "OL", "FR"])
def test_native_trial_equals_the_python_loop(learned, condition):
    """The same native controller in both loops: the hand, device and checks are the same operations, so bitwise."""
    from dsguide.study.protocol import Population, build_controller

    scene = default_scene()
    ctrl = build_controller(condition, learned.model, scene, scene.starts["default"])
    pop = Population()
    for seed in range(3):
        op = pop.operator(pop.draw(np.random.default_rng(seed)))
        a, b = trial_pair(scene, ctrl, op, seed)
        assert (a.outcome, len(a.log)) == (b.outcome, len(b.log))
        for f in ("t", "xm", "vm", "xr", "vr", "uc", "uh", "active", "closeness", "k_perp", "fault"):
            assert np.array_equal(getattr(a.log, f), getattr(b.log, f)), f
        assert a.log.meta == b.log.meta


def test_native_trial_records_the_escape_like_the_python_loop(learned):
    """An escaping operator under VSDS with the tunnel: the exit time, force peak and recording agree."""
    from dsguide.teleop.operators import Escaper

    base = default_scene()
    scene = base.with_obstacles(list(base.scenario_obstacles))  # the new block on the demonstrated path
    ctrl = VSDS(learned.model, scene.mapping())
    a, b = trial_pair(scene, ctrl, Escaper(), 3)
    assert a.escaped_at is not None and a.escaped_at == b.escaped_at
    assert a.escape_force_peak == b.escape_force_peak > 0
    assert a.outcome == b.outcome
    assert (a.recording is None) == (b.recording is None)
    if a.recording is not None:
        assert np.array_equal(a.recording.positions, b.recording.positions)


def test_native_trial_in_3d_equals_the_python_loop(learned_3d):
    scene = scene_3d()
    ctrl = VSDS(learned_3d[0], scene.mapping())
    a, b = trial_pair(scene, ctrl, Novice(), 5)
    assert a.outcome == b.outcome and np.array_equal(a.log.xm, b.log.xm)


def test_native_trial_against_the_python_reference_controllers(learned):
    """Python controllers and loop vs the whole trial in the core: 1e-9 m per tick over 2 s, the same outcome and metrics."""
    from dsguide.study.protocol import Population

    scene = default_scene()
    pop = Population()
    for seed in range(4):
        op = pop.operator(pop.draw(np.random.default_rng(100 + seed)))
        nat = run_trial(scene, VSDS(learned.model, scene.mapping()), op, seed=seed, native=True)
        ref = run_trial(scene, VSDS(learned.model, scene.mapping(), native=False), op, seed=seed, native=False)
        k = min(len(nat.log), len(ref.log), 2000)
        np.testing.assert_allclose(nat.log.xm[:k], ref.log.xm[:k], rtol=0, atol=1e-9)
        assert nat.outcome == ref.outcome
        ma, mb = trial_metrics(nat.log), trial_metrics(ref.log)
        for key in ("time_s", "jerk", "effort", "opposition"):
            assert ma[key] == pytest.approx(mb[key], rel=1e-6, abs=1e-12), key


def test_native_trial_falls_back_or_refuses_with_a_reason(learned):
    from dsguide.teleop import Follower

    class Lagging(Follower):
        def step(self, x_cmd, dt):
            return x_cmd

    class Custom(Novice):
        def _hand_force(self, k, x, v, seen_x, felt_u):
            return [0.0] * len(x)

    scene = default_scene()
    ctrl = VSDS(learned.model, scene.mapping())
    with pytest.raises(ValueError, match="ideal follower"):
        run_trial(scene, ctrl, Novice(), follower=Lagging(), native=True)
    with pytest.raises(ValueError, match="native hand of the Custom"):
        run_trial(scene, ctrl, Custom(), native=True)
    with pytest.raises(ValueError, match="native tick of the VSDS"):
        run_trial(scene, VSDS(learned.model, scene.mapping(), native=False), Novice(), native=True)
    # by default they run in the Python loop, with the same result as the native loop for the default parts
    res = run_trial(scene, ctrl, Custom(), time_limit=0.5)
    assert res.outcome == "timeout" and np.abs(res.log.uh).max() == 0.0
    a = run_trial(scene, ctrl, Novice(), follower=Lagging(), seed=1)
    b = run_trial(scene, ctrl, Novice(), seed=1)
    assert np.array_equal(a.log.xm, b.log.xm)


def test_the_open_loop_reference_integrated_in_the_core_equals_the_python_loop(learned):
    """The impedance baseline's reference: the core's Euler loop (the LMDS twin) against the Python one, step for step."""
    from dsguide.control.path import open_loop_reference

    for x0 in (np.array([-0.45, 0.2]), np.array([-0.3, -0.1]), np.array([0.0, 0.15])):
        kw = {"rate": 1000.0, "max_duration": 40.0, "tol": 0.001}
        a, b = open_loop_reference(learned.model, x0, native=True, **kw), open_loop_reference(learned.model, x0, **kw)
        assert a.shape == b.shape and a.shape[0] > 1000
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)  # [m]: the twin's 1e-12 m/s per step, over ~1e4 steps
        assert np.linalg.norm(a[-1] - learned.model.attractor) <= 0.001 or a.shape[0] == 40001
