"""Guidance controllers (SPEC 5-8, 10, 12): reference values, invariants and behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsguide import (
    VSDS,
    ConstantStiffness,
    EnergyTank,
    FlowController,
    FreeMode,
    ImpedanceController,
    LinearDS,
    VarianceStiffness,
    WorkspaceMapping,
    integrate,
    task,
)
from dsguide.control import FAULT_INPUT, StartActivation, TerminalBlend, Tunnel, resample_by_arc_length
from dsguide.teleop import MasterDevice
from dsguide.teleop import release as release_master

BETA = 1.0 / 3.0
X_M0 = np.zeros(2)
GOAL_TOLERANCE = task.GOAL_TOLERANCE  # remote frame [m]


@pytest.fixture(scope="module")
def mapping():
    return WorkspaceMapping(BETA, task.DEFAULT_START, X_M0)


@pytest.fixture(scope="module")
def vsds(learned, mapping):
    ctrl = VSDS(learned.model, mapping)
    ctrl.reset(X_M0)
    return ctrl


def release(ctrl, x0, seconds, *, friction=0.5, rate=1000.0, dim=2):
    """Simulate the master with no human force; returns positions and the injected energy over time."""
    return release_master(ctrl, x0, seconds, device=MasterDevice(dim, friction=friction, rate=rate, workspace=[1.0] * dim))


# ---------------------------------------------------------------- mapping and arrays
def test_mapping_reference_values_and_round_trip():
    m = WorkspaceMapping(1 / 3, x_r0=[0.3, 0.3], x_m0=[0.01, -0.02])
    np.testing.assert_allclose(m.to_master([0.6, 0.0]), [0.11, -0.12], atol=1e-15)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 2))
    np.testing.assert_allclose(m.to_remote(m.to_master(X)), X, atol=1e-14)
    np.testing.assert_allclose(m.velocity_to_remote(m.velocity_to_master(X)), X, atol=1e-15)
    with pytest.raises(ValueError, match="beta"):
        WorkspaceMapping(0.0, [0, 0])


def test_vsds_arrays_are_the_mapped_resampled_path(vsds, mapping, learned):
    path = vsds.path_remote
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert vsds.n_attractors == math.ceil(seg.sum() / 0.04 - 1e-9)
    np.testing.assert_allclose(seg, seg.mean(), rtol=0.02)  # equal chords (arc-length resampling)
    np.testing.assert_array_equal(path[0], task.DEFAULT_START)
    np.testing.assert_array_equal(path[-1], learned.model.attractor)
    np.testing.assert_allclose(vsds.attractors, BETA * (path[1:] - task.DEFAULT_START) + X_M0, atol=1e-15)
    np.testing.assert_allclose(vsds.centers, 0.5 * (vsds.attractors + np.vstack([vsds.start, vsds.attractors[:-1]])), atol=1e-15)
    np.testing.assert_allclose(vsds.widths, BETA * seg, rtol=1e-12)
    # stiffness: k_along along the chord, k_perp across, not rescaled by the mapping
    d = np.diff(path, axis=0) / seg[:, None]
    along = np.einsum("ij,ijk,ik->i", d, vsds.stiffness_matrices, d)
    perp_dir = np.column_stack([-d[:, 1], d[:, 0]])
    across = np.einsum("ij,ijk,ik->i", perp_dir, vsds.stiffness_matrices, perp_dir)
    np.testing.assert_allclose(along, 250.0, rtol=1e-12)
    np.testing.assert_allclose(across, vsds.k_perp, rtol=1e-12)
    np.testing.assert_allclose(vsds.variances, learned.model.variance(path[1:]), atol=1e-12)
    assert np.all(vsds.k_perp[vsds.in_goal_region] == 1800.0)


@pytest.mark.slow
def test_path_step_matches_the_reference_integration(learned):
    model = learned.model
    for x0 in (task.DEFAULT_START, np.array([0.0, 0.45]), task.FAR_START):
        ctrl = VSDS(model, WorkspaceMapping.identity(x0))
        reference = resample_by_arc_length(integrate(model, x0, method="euler", dt=0.002), 0.04)
        fine = resample_by_arc_length(integrate(model, x0, method="rk4", dt=0.001), 0.04)
        assert ctrl.path_remote.shape == fine.shape
        assert np.abs(ctrl.path_remote - fine).max() < 5e-4
        assert np.abs(reference - fine).max() < 5e-4


# ---------------------------------------------------------------- eq. 10 by hand
def eq10_by_hand(ctrl, x, v):
    """An independent, loop-by-loop re-computation of eq. 10 + SPEC 6 from the inspectable arrays."""
    N = ctrl.n_attractors
    omega = np.array([math.exp(-np.sum((x - ctrl.centers[i]) ** 2) / (2 * ctrl.widths[i] ** 2)) for i in range(N)])
    w = omega / omega.sum()
    spring = sum(w[i] * ctrl.stiffness_matrices[i] @ (ctrl.attractors[i] - x) for i in range(N))
    L = BETA * np.sum(np.linalg.norm(np.diff(ctrl.path_remote, axis=0), axis=1))
    dist, d_a, b = np.linalg.norm(x - ctrl.start), 0.1 * L, 0.6
    alpha = 1.0 if dist >= d_a else b + math.sin(math.asin(1 - b) * dist / d_a)
    spring = alpha * spring
    u = spring / np.linalg.norm(spring)
    Q = np.column_stack([u, [-u[1], u[0]]])
    D = Q @ np.diag([20.0, 30.0]) @ Q.T
    return spring - D @ v


def test_force_equals_an_independent_computation_of_eq_10(learned, mapping):
    ctrl = VSDS(learned.model, mapping, terminal=TerminalBlend(enabled=False), tunnel=Tunnel(enabled=False))
    ctrl.reset(X_M0)
    rng = np.random.default_rng(4)
    checked = 0
    for i in rng.choice(ctrl.n_attractors - 1, 12, replace=False):
        x = 0.5 * (ctrl.attractors[i] + ctrl.centers[i]) + rng.normal(0, 0.004, 2)  # off the attractors
        v = rng.normal(0, 0.05, 2)
        expected = eq10_by_hand(ctrl, x, v)
        # compare where neither saturation nor the isotropic-damping blend (spring force < 0.1 N) applies
        if np.linalg.norm(expected) < ctrl.max_force and np.linalg.norm(ctrl.spring_force(x)) > 0.1:
            np.testing.assert_allclose(ctrl.tick(0.0, x, v).force, expected, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(ctrl.spring_force(x), ctrl.spring_term, rtol=1e-10, atol=1e-12)
            checked += 1
    assert checked >= 8, f"only {checked} of 12 states were comparable: the test would be vacuous"


def test_the_tick_skips_only_negligible_kernels():
    """The tick sums the kernels within exp(-46) of the largest (NEGLIGIBLE_LOG_WEIGHT); the batch reference
    sums all of them. On a 400-attractor path, where most kernels are cut at every state, the two agree to
    rounding (1e-12 N on forces of ~1-10 N)."""
    from dsguide.control.vsds import NEGLIGIBLE_LOG_WEIGHT

    goal = np.array([0.4, 0.1])
    m = WorkspaceMapping(1 / 3, np.zeros(2), np.zeros(2))
    ctrl = VSDS(LinearDS(goal), m, spacing=float(np.linalg.norm(goal)) / 400, tunnel=Tunnel(enabled=False))
    assert ctrl.n_attractors >= 400
    ctrl.reset(m.x_m0)
    rng = np.random.default_rng(11)
    cut = []
    for i in rng.integers(20, ctrl.n_attractors - 20, 25):
        x = ctrl.attractors[i] + rng.normal(0, 0.0005, 2)
        logk = np.sum((ctrl.centers - x) ** 2, axis=1) * -0.5 / ctrl.widths**2
        cut.append(int(np.sum(logk - logk.max() < NEGLIGIBLE_LOG_WEIGHT)))
        ctrl.tick(0.0, x, np.zeros(2))
        np.testing.assert_allclose(ctrl.spring_term, ctrl.spring_force(x), rtol=0, atol=1e-12)
    assert min(cut) > 0.9 * ctrl.n_attractors, f"the cut must be exercised: only {min(cut)} kernels cut"


def test_start_activation_reference_values(learned, mapping):
    ctrl = VSDS(learned.model, mapping, terminal=TerminalBlend(enabled=False), tunnel=Tunnel(enabled=False))
    ctrl.reset(X_M0)
    full = VSDS(
        learned.model,
        mapping,
        terminal=TerminalBlend(enabled=False),
        tunnel=Tunnel(enabled=False),
        activation=StartActivation(floor=1.0),
    )
    full.reset(X_M0)
    x = ctrl.start.copy()  # at the start: alpha = b = 0.6
    np.testing.assert_allclose(ctrl.spring_force(x), 0.6 * full.spring_force(x), rtol=1e-12)
    # half-way to d_a = 0.1 L: alpha = 0.6 + sin(asin(0.4) / 2) = 0.80412...
    d_a = 0.1 * BETA * ctrl.length_remote
    x = ctrl.start + 0.5 * d_a * ctrl.directions[0]  # along the first chord: the force stays below the limit
    alpha = 0.6 + math.sin(math.asin(0.4) * 0.5)
    np.testing.assert_allclose(ctrl.spring_force(x), alpha * full.spring_force(x), rtol=1e-12, atol=0)
    ctrl.reset(X_M0)
    full.reset(X_M0)
    np.testing.assert_allclose(
        ctrl.tick(0.0, x, np.zeros(2)).force, alpha * full.tick(0.0, x, np.zeros(2)).force, rtol=1e-9, atol=1e-12
    )


# ---------------------------------------------------------------- symmetric attraction
def perpendicular_response(ctrl, i, d):
    """Restoring force across segment i per metre of displacement d [N/m] (zero velocity)."""
    x = ctrl.attractors[i]
    t = ctrl.directions[i]
    nrm = np.array([-t[1], t[0]])
    f0 = ctrl.spring_force(x)
    return [float((ctrl.spring_force(x + s * d * nrm) - f0) @ nrm) / (s * d) for s in (1.0, -1.0)]


def test_small_perpendicular_displacement_gives_k_perp_restoring_force(vsds):
    i = vsds.n_attractors // 2  # mid-path: no start activation, no terminal blend
    plus, minus = perpendicular_response(vsds, i, 1e-4)
    assert plus == pytest.approx(-vsds.k_perp[i], rel=0.1)  # toward the path
    assert minus == pytest.approx(-vsds.k_perp[i], rel=0.1)  # symmetric on both sides


def test_restoring_force_grows_with_lower_variance(learned, mapping):
    responses = []
    for s2 in (0.05, 0.4, 0.8):
        ctrl = VSDS(learned.model, mapping, variance=lambda X, s2=s2: np.full(len(X), s2))
        ctrl.reset(X_M0)
        responses.append(-perpendicular_response(ctrl, ctrl.n_attractors // 2, 1e-4)[0])
    assert responses[0] > responses[1] > responses[2] > 0


@pytest.mark.parametrize("offset_index", [0, 1, 2])
def test_released_master_converges_to_the_goal_2d(vsds, mapping, offset_index):
    rng = np.random.default_rng(offset_index)
    i = rng.integers(1, vsds.n_attractors - 2)
    x0 = vsds.attractors[i] + rng.normal(0, 0.002, 2)
    xs, _ = release(vsds_reset(vsds), x0, 25.0)
    assert np.linalg.norm(xs[-1] - vsds.goal) / BETA < GOAL_TOLERANCE
    assert vsds.active  # never left the tunnel


def vsds_reset(ctrl):
    ctrl.reset(X_M0)
    return ctrl


def test_released_master_converges_to_the_goal_3d(learned_3d):
    model, demo = learned_3d
    start = demo.positions[0]
    ctrl = VSDS(model, WorkspaceMapping(BETA, start, np.zeros(3)))
    ctrl.reset(np.zeros(3))
    rng = np.random.default_rng(9)
    for _ in range(2):
        i = rng.integers(1, ctrl.n_attractors - 2)
        xs, _ = release(vsds_reset3(ctrl), ctrl.attractors[i] + rng.normal(0, 0.002, 3), 25.0, dim=3)
        assert np.linalg.norm(xs[-1] - ctrl.goal) / BETA < GOAL_TOLERANCE


def vsds_reset3(ctrl):
    ctrl.reset(np.zeros(3))
    return ctrl


def test_plain_eq_10_rests_before_the_goal(learned, mapping):
    # documents why the terminal blend exists: without it the rest point is ~half a spacing short
    ctrl = VSDS(learned.model, mapping, terminal=TerminalBlend(enabled=False))
    ctrl.reset(X_M0)
    xs, _ = release(ctrl, ctrl.attractors[-3].copy(), 20.0)
    short = np.linalg.norm(xs[-1] - ctrl.goal) / BETA
    assert 0.3 * 0.04 < short < 0.7 * 0.04


def test_the_simulation_also_works_at_500_hz(vsds):
    xs, _ = release(vsds_reset(vsds), vsds.attractors[3].copy(), 25.0, rate=500.0)
    assert np.linalg.norm(xs[-1] - vsds.goal) / BETA < GOAL_TOLERANCE


# ---------------------------------------------------------------- stiffness profile and tunnel
def test_variance_stiffness_reference_values_and_continuity():
    k = VarianceStiffness()
    assert k(0.0) == 1800.0 and k(-0.1) == 1800.0
    assert k(0.85) == pytest.approx(400.0, abs=1e-12) and k(2.0) == pytest.approx(400.0, abs=1e-12)
    assert k(0.425) == pytest.approx(1100.0, abs=1e-9)  # sin(0) at the midpoint
    s2 = np.linspace(-0.2, 1.2, 20001)
    ks = k(s2)
    assert np.all(np.diff(ks) <= 1e-12)  # monotone: more variance, less stiffness
    assert np.abs(np.diff(ks)).max() < 700 * np.pi / 0.85 * (s2[1] - s2[0]) * 1.0001  # Lipschitz: no jump
    assert ConstantStiffness()(np.array([0.1, 0.9])).tolist() == [1800.0, 1800.0]
    with pytest.raises(ValueError):
        VarianceStiffness(a1=100, a2=700)


def test_tunnel_threshold_range_and_direction():
    s2 = np.linspace(-1, 2, 3001)
    th = np.array([Tunnel().threshold(s) for s in s2])
    assert th.min() == pytest.approx(0.3) and th.max() == pytest.approx(0.7)
    assert np.all(np.diff(th) >= -1e-15)
    assert Tunnel().threshold(0.5) == pytest.approx(0.5, abs=1e-12)


def test_higher_variance_gives_a_narrower_tunnel(learned, mapping):
    areas = []
    for s2 in (0.0, 0.9):
        ctrl = VSDS(learned.model, mapping, variance=lambda X, s2=s2: np.full(len(X), s2))
        ctrl.reset(X_M0)
        lo, hi = ctrl.attractors.min(0) - 0.03, ctrl.attractors.max(0) + 0.03
        g = np.stack(np.meshgrid(*[np.linspace(lo[j], hi[j], 120) for j in range(2)]), -1).reshape(-1, 2)
        areas.append(np.mean(ctrl.closeness(g) >= ctrl.threshold))
        assert 0.3 <= ctrl.threshold <= 0.7
    assert areas[1] < 0.9 * areas[0]


def test_leaving_the_tunnel_latches_guidance_off_until_reset(learned, mapping):
    ctrl = VSDS(learned.model, mapping)
    ctrl.reset(X_M0)
    inside, outside = ctrl.attractors[5], ctrl.attractors[5] + np.array([0.0, 0.05])
    v = np.zeros(2)
    assert ctrl.tick(0.0, inside, v).active
    cmd = ctrl.tick(0.001, outside, v)
    assert not cmd.active and np.all(cmd.force == 0.0) and cmd.closeness < ctrl.threshold
    cmd = ctrl.tick(0.002, inside, v)
    assert not cmd.active and np.all(cmd.force == 0.0)  # latched
    ctrl.reset(X_M0)
    assert ctrl.tick(0.0, inside, v).active
    free = VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False))
    free.reset(X_M0)
    cmd = free.tick(0.0, outside, v)
    assert cmd.active and np.linalg.norm(cmd.force) > 0


def test_regenerate_follows_a_new_start_and_a_changed_model(learned, mapping):
    from dsguide import ModulatedDS

    model = ModulatedDS.fit(learned.demos, LinearDS(task.ATTRACTOR))
    ctrl = VSDS(model, mapping)
    before = ctrl.path_remote.copy()
    ctrl.regenerate(task.FAR_START)
    np.testing.assert_array_equal(ctrl.path_remote[0], task.FAR_START)
    straight = ctrl.path_remote.copy()
    # teach a detour near the far start: the regenerated path must change
    model.add(np.array([[0.12, 0.06], [0.14, 0.07]]), np.array([[0.0, 0.1], [0.0, 0.1]]))
    ctrl.regenerate()
    assert ctrl.path_remote.shape != straight.shape or np.abs(ctrl.path_remote - straight).max() > 0.005
    assert before.shape != straight.shape


# ---------------------------------------------------------------- baselines
def test_flow_controller_tracks_velocity_and_does_not_pull_back(learned, mapping, vsds):
    flow = FlowController(learned.model, mapping)
    flow.reset(X_M0)
    i = vsds.n_attractors // 2
    t = vsds.directions[i]
    x = vsds.attractors[i] + 0.004 * np.array([-t[1], t[0]])  # off the path, inside the tunnel
    vd = BETA * learned.model(mapping.to_remote(x))
    cmd = flow.tick(0.0, x, vd)
    np.testing.assert_allclose(cmd.force, 0.0, atol=1e-12)
    np.testing.assert_allclose(flow.desired_velocity, vd, atol=1e-15)
    # VSDS at the same state pulls back toward the path; the flow controller did not
    spring = vsds_reset(vsds).tick(0.0, x, vd).force
    assert float(spring @ np.array([-t[1], t[0]])) < -1.0
    # moving slower than desired: pushed along v_d, with the along gain
    cmd = flow.tick(0.001, x, np.zeros(2))
    np.testing.assert_allclose(cmd.force, 45.0 * vd, rtol=1e-9)


def test_impedance_force_depends_on_time(learned, mapping):
    imp = ImpedanceController(learned.model, mapping)
    imp.reset(X_M0, t0=0.0)
    x, v = imp.reference[0].copy(), np.zeros(2)
    f0 = imp.tick(0.0, x, v).force.copy()
    f1 = imp.tick(2.0, x, v).force.copy()
    assert np.linalg.norm(f0) < 1e-9
    assert np.linalg.norm(f1) > 1.0
    # the reference is the open-loop integration at the control rate, held at its end
    np.testing.assert_allclose(imp.desired_position(1e6), imp.reference[-1], rtol=0, atol=0)
    assert np.linalg.norm(mapping.to_remote(imp.reference[-1]) - task.ATTRACTOR) < 1e-3
    # on the reference point at rest there is no spring force; the damping acts on the
    # master's absolute velocity (SPEC 10: - D_o xdot_m), not on the tracking error
    k = 1500
    np.testing.assert_allclose(imp.tick(k / imp.rate, imp.reference[k], v).force, 0.0, atol=1e-9)
    vref = (imp.reference[k + 1] - imp.reference[k]) * imp.rate
    u = vref / np.linalg.norm(vref)
    expected = -(46.47 * vref + (18.0 - 46.47) * (u @ vref) * u)
    np.testing.assert_allclose(imp.tick(k / imp.rate, imp.reference[k], vref).force, expected, atol=1e-9)


def test_free_mode_is_zero():
    cmd = FreeMode(2).tick(0.0, np.ones(2), np.ones(2))
    assert not cmd.active and np.all(cmd.force == 0.0)


# ---------------------------------------------------------------- invariants over random states
@pytest.fixture(scope="module")
def all_controllers(learned, mapping):
    ctrls = {
        "vsds": VSDS(learned.model, mapping),
        "vsds-no-tunnel": VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False), profile=ConstantStiffness()),
        "flow": FlowController(learned.model, mapping),
        "impedance": ImpedanceController(learned.model, mapping),
        "free": FreeMode(2),
    }
    ctrls["tank"] = EnergyTank(VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False)))
    return ctrls


def test_force_is_finite_and_bounded_over_thousands_of_random_states(all_controllers):
    rng = np.random.default_rng(12)
    for name, ctrl in all_controllers.items():
        ctrl.reset(X_M0)
        for k in range(3000):
            scale = 10.0 ** rng.uniform(-4, 1)
            x, v = rng.normal(0, scale, 2), rng.normal(0, scale, 2)
            f = ctrl.tick(k * 1e-3, x, v).force
            assert np.isfinite(f).all(), name
            assert float(np.linalg.norm(f)) <= ctrl.max_force * (1 + 1e-12), name


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(x=st.lists(finite_or_not, min_size=2, max_size=2), v=st.lists(finite_or_not, min_size=2, max_size=2), t=finite_or_not)
def test_any_input_gives_a_finite_bounded_force_and_bad_input_a_fault(all_controllers, x, v, t):
    x, v = np.array(x), np.array(v)
    bad = not (np.isfinite(x).all() and np.isfinite(v).all() and math.isfinite(t))
    for name, ctrl in all_controllers.items():
        with np.errstate(all="ignore"):
            cmd = ctrl.tick(t, x, v)
        assert np.isfinite(cmd.force).all(), name
        assert float(np.linalg.norm(cmd.force)) <= ctrl.max_force * (1 + 1e-12), name
        if bad:
            assert cmd.fault == FAULT_INPUT and np.all(cmd.force == 0.0), name


# ---------------------------------------------------------------- energy tank
def test_energy_tank_bounds_the_injected_energy_where_plain_vsds_does_not(learned, mapping):
    x0 = np.array([0.002, 0.0])
    initial = 0.01
    plain = vsds_reset(VSDS(learned.model, mapping))
    _, injected_plain = release(plain, x0, 12.0, friction=3.0)
    tank = EnergyTank(VSDS(learned.model, mapping), initial=initial, maximum=0.05, low=0.005)
    tank.reset(X_M0)
    _, injected_tank = release(tank, x0, 12.0, friction=3.0)
    assert injected_plain.max() > 2 * initial  # a lossy device: plain VSDS keeps injecting
    assert injected_tank.max() <= initial + 1e-12  # never more than the tank held
    assert tank.injected == pytest.approx(injected_tank[-2], abs=1e-9)  # the tank's own bookkeeping agrees


def test_energy_tank_with_a_full_tank_still_guides_to_the_goal(learned, mapping):
    tank = EnergyTank(VSDS(learned.model, mapping))
    tank.reset(X_M0)
    xs, injected = release(tank, np.array([0.002, 0.0]), 25.0)
    assert np.linalg.norm(xs[-1] - tank.vsds.goal) / BETA < GOAL_TOLERANCE
    assert injected.max() <= tank.initial
