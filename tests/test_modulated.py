"""Locally modulated DS (SPEC 3): targets, locality, clamps and behaviour on the paper's task."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from dsguide import Demonstration, GaussianProcess, LinearDS, ModulatedDS, converges, integrate, task
from dsguide.ds.modulated import truncate_weights
from dsguide.ds.rotations import rotate, rotation_targets

REPRODUCTION_BOUND_M = 0.015
"""The integral curve from a demonstration's start stays within this of the demonstration (both ways)."""
VELOCITY_MEDIAN_REL = 0.03
"""Median relative velocity error on demonstration points where no clamp or cap binds."""
VELOCITY_MAX_OF_BASE = 0.10
"""Largest velocity error there, as a share of the linear DS's peak speed on those points: the GP's error in the
speed scale ``1 + kappa`` multiplies the linear DS's speed, so the error does not shrink with a slower demonstration
(the built-in one's start, accelerating from rest at a fifth of the linear DS's speed, is where it is largest)."""


def single_point_model(x, v, attractor):
    """A model trained on the single pair (x, v) with tiny noise and no speed cap."""
    gp = GaussianProcess(sf=1.0, l=0.001, sn2=1e-12)
    model = ModulatedDS(LinearDS(attractor, max_speed=None), gp)
    Xt, Yt = model.training_targets(np.atleast_2d(x), np.atleast_2d(v))
    gp.fit(Xt, Yt)
    return model


# ---------------------------------------------------------------- reference values
def test_truncation_reference_values():
    w = np.array([0.005, -0.005, 0.01, 0.015, -0.015, 0.02, 0.5, -0.03])
    expected = [0.0, 0.0, 0.0, 0.0075, -0.0075, 0.02, 0.5, -0.03]
    np.testing.assert_allclose(truncate_weights(w), expected, atol=1e-15)
    # continuous at both ends of the ramp
    eps = 1e-9
    assert abs(truncate_weights(np.array([0.01 + eps]))[0]) < 1e-8
    assert truncate_weights(np.array([0.02 - eps]))[0] == pytest.approx(0.02, abs=1e-8)


def test_2d_angle_target_by_hand():
    F = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    V = np.array([[0.0, 3.0], [1.0, -1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(rotation_targets(F, V)[:, 0], [np.pi / 2, -np.pi / 4, np.pi / 2], atol=1e-15)


def test_3d_rotation_vector_against_scipy():
    rng = np.random.default_rng(0)
    F, V = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    P = rotation_targets(F, V)
    rotated = Rotation.from_rotvec(P).apply(F)  # independent implementation
    unit = lambda A: A / np.linalg.norm(A, axis=1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(unit(rotated), unit(V), atol=1e-12)
    # smallest rotation: the axis is perpendicular to both vectors
    assert np.abs(np.einsum("ij,ij->i", P, F)).max() < 1e-12
    np.testing.assert_allclose(rotate(F, P), Rotation.from_rotvec(P).apply(F), atol=1e-12)
    # antiparallel vectors still give a valid half-turn
    P = rotation_targets(np.array([[1.0, 0, 0]]), np.array([[-2.0, 0, 0]]))
    np.testing.assert_allclose(Rotation.from_rotvec(P).apply([[1.0, 0, 0]]), [[-1.0, 0, 0]], atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_single_training_point_reproduces_the_demonstrated_velocity(dim):
    rng = np.random.default_rng(dim)
    attractor = np.zeros(dim)
    for _ in range(20):
        x = rng.uniform(0.3, 0.6, dim)
        v = rng.normal(size=dim)
        v *= rng.uniform(0.3, 2.5) * 0.4 * np.linalg.norm(x) / np.linalg.norm(v)  # |v|/|f| in clamp range
        model = single_point_model(x, v, attractor)
        np.testing.assert_allclose(model(x), v, rtol=0, atol=1e-9 * np.linalg.norm(v) + 1e-12)


def test_two_and_three_d_targets_have_the_documented_columns():
    model = single_point_model(np.array([0.5, 0.0]), np.array([0.0, 0.1]), np.zeros(2))
    phi, kappa = model.targets[0]  # f_o = (-0.2, 0) turned to +y: a clockwise quarter turn
    assert phi == pytest.approx(-np.pi / 2, abs=1e-15) and kappa == pytest.approx(0.1 / 0.2 - 1, abs=1e-15)
    # 3-D: rotation vector (axis times angle), then kappa; f_o = (-0.2, 0, 0) turned to +z
    model = single_point_model(np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.0, 0.1]), np.zeros(3))
    rx, ry, rz, kappa = model.targets[0]
    np.testing.assert_allclose([rx, ry, rz], [0.0, np.pi / 2, 0.0], atol=1e-15)  # -x -> +z: +90 deg about +y
    assert kappa == pytest.approx(0.1 / 0.2 - 1, abs=1e-15)


# ---------------------------------------------------------------- locality and clamps
def test_far_from_data_the_velocity_is_exactly_the_linear_ds(learned):
    model = learned.model
    rng = np.random.default_rng(1)
    far = rng.uniform(-3, 3, (2000, 2))
    far = far[cdist(far, model.X).min(axis=1) > 0.2]
    np.testing.assert_array_equal(model(far), model.base(far))
    for x in far[:50]:
        np.testing.assert_array_equal(model(x), model.base(x))


def test_straight_radius_is_a_region_of_the_exact_linear_ds(learned):
    model = learned.model
    r = model.straight_radius
    assert 0.0 < r < model.r_goal
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3000, 2))
    pts = model.attractor + d / np.linalg.norm(d, axis=1, keepdims=True) * r * np.sqrt(rng.uniform(0, 1, (3000, 1)))
    np.testing.assert_array_equal(model(pts), model.base(pts))
    for x in pts[:100]:
        np.testing.assert_array_equal(model(x), model.base(x))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(y=st.floats(-0.5, 1.0), z=st.floats(-0.5, 1.0))
def test_output_is_finite_capped_and_never_stalls(learned, y, z):
    model = learned.model
    x = np.array([y, z])
    v, f = model(x), model.base(x)
    assert np.isfinite(v).all()
    speed, base = np.linalg.norm(v), np.linalg.norm(f)
    assert speed <= model.max_speed + 1e-12
    # clamp 1 + kappa >= 0.1: the modulation never stops the flow where f_o moves
    assert speed >= min(model.speed_scale_min * base, model.max_speed) - 1e-12


def test_batch_equals_single(learned):
    model = learned.model
    X = np.random.default_rng(3).uniform(-0.1, 0.6, (300, 2))
    V = model(X)
    for x, v in zip(X[:60], V[:60], strict=True):
        np.testing.assert_allclose(model(x), v, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- behaviour on the paper's task
def test_learned_velocity_matches_the_demonstration(learned):
    model, demo = learned.model, learned.demos[0]
    F = model.base(demo.positions)
    sf, sv = np.linalg.norm(F, axis=1), np.linalg.norm(demo.velocities, axis=1)
    free = (
        (np.linalg.norm(demo.positions - model.attractor, axis=1) >= model.r_goal)
        & (sv >= model.speed_scale_min * sf)
        & (sv <= model.speed_scale_max * sf)
        & (sv <= model.max_speed)
    )
    assert free.sum() > 100
    err = np.linalg.norm(model(demo.positions[free]) - demo.velocities[free], axis=1)
    assert np.median(err / sv[free]) < VELOCITY_MEDIAN_REL
    assert err.max() < VELOCITY_MAX_OF_BASE * sf[free].max()


def test_integral_curve_follows_the_demonstration(learned):
    model, demo = learned.model, learned.demos[0]
    curve = integrate(model, demo.positions[0])
    D = cdist(curve, demo.positions)
    assert D.min(axis=1).max() < REPRODUCTION_BOUND_M
    assert D.min(axis=0).max() < REPRODUCTION_BOUND_M
    # and the plain linear DS does not (the test can fail)
    lin = integrate(model.base, demo.positions[0])
    assert cdist(demo.positions, lin).min(axis=1).max() > 5 * REPRODUCTION_BOUND_M


def test_every_start_on_the_workspace_grid_reaches_the_attractor_2d(learned, workspace_grid):
    ok = converges(learned.model, workspace_grid, tol=1e-3)
    assert ok.all(), workspace_grid[~ok]


@pytest.mark.slow
def test_every_start_on_a_grid_reaches_the_attractor_3d(learned_3d, workspace_grid):
    model, _ = learned_3d
    for x_plane in (0.0, 0.05):  # the plane of the attractor, and through the bump of the demonstration
        starts = np.column_stack([np.full(len(workspace_grid), x_plane), workspace_grid])
        ok = converges(model, starts, tol=1e-3)
        assert ok.all(), starts[~ok]


def test_3d_integral_curve_follows_the_demonstration(learned_3d):
    model, demo = learned_3d
    curve = integrate(model, demo.positions[0], method="rk4", dt=0.01)
    D = cdist(curve, demo.positions)
    assert D.min(axis=1).max() < REPRODUCTION_BOUND_M
    assert D.min(axis=0).max() < REPRODUCTION_BOUND_M


def test_variance_low_on_the_demonstration_high_far_away(learned):
    model, demo = learned.model, learned.demos[0]
    inside = np.linalg.norm(demo.positions - model.attractor, axis=1) > model.r_goal + 0.03
    assert model.variance(demo.positions[inside]).max() < 0.05
    assert model.variance(np.array([0.55, 0.05])) == pytest.approx(model.gp.sf, abs=1e-6)


def test_incremental_add_and_remove_update_the_field(learned):
    model = ModulatedDS.fit(learned.demos, LinearDS(task.ATTRACTOR))
    x = np.array([0.2, 0.1])  # far from the demonstration: linear DS
    np.testing.assert_array_equal(model(x), model.base(x))
    v = np.array([0.0, 0.1])
    model.add(x[None], v[None])
    # one point with sn2 = 0.01 gets weight sf / (sf + sn2) = 0.99: a 90 deg turn is
    # reproduced to 0.9 deg, i.e. ~1.6 % of |v|
    assert np.linalg.norm(model(x) - v) < 0.02 * np.linalg.norm(v)
    model.remove([model.n_points - 1])
    np.testing.assert_array_equal(model(x), model.base(x))


# ---------------------------------------------------------------- bad input
def test_fit_rejects_wrong_dimension_and_empty_training_sets():
    demo2 = Demonstration([0.0, 1.0, 2.0], [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]], name="flat")
    with pytest.raises(ValueError, match="'flat': has dimension 2"):
        ModulatedDS.fit(demo2, LinearDS([0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="r_goal"):
        ModulatedDS.fit(demo2, LinearDS([0.1, 0.0]))  # every point within 0.15 m of the attractor
    with pytest.raises(ValueError, match="no demonstrations"):
        ModulatedDS.fit([], LinearDS([0.0, 0.0]))
    with pytest.raises(ValueError, match="2-D and 3-D"):
        ModulatedDS(LinearDS([0.0] * 4))


def test_unit_angle_encoding_averages_across_the_wrap():
    # two neighbouring demonstrated velocities nearly opposite to f_o, on both sides of +-pi:
    # a plain angle average is ~0 (pointing along f_o); the unit encoding keeps ~pi
    base = LinearDS([0.0, 0.0], max_speed=None)
    x = np.array([[0.5, 0.0], [0.5, 0.001]])
    f = base(x)
    v = np.array([[-f[0, 0], 0.02], [-f[1, 0], -0.02]])  # angle ~ +pi - e and -pi + e
    out = {}
    for enc in ("angle", "unit"):
        model = ModulatedDS(base, GaussianProcess(l=0.01, sn2=1e-6), angle_encoding=enc)
        model.gp.fit(*model.training_targets(x, v))
        out[enc] = model(np.array([0.5, 0.0005]))
    assert out["angle"][0] < 0  # points toward the attractor: the wrong way
    assert out["unit"][0] > 0  # points away from it, as demonstrated
    far = np.array([3.0, 3.0])
    np.testing.assert_array_equal(model(far), base(far))  # locality unchanged
    with pytest.raises(ValueError, match="2-D"):
        ModulatedDS(LinearDS(np.zeros(3)), angle_encoding="unit")


def test_unit_encoding_reproduces_a_single_point_exactly():
    base = LinearDS([0.0, 0.0], max_speed=None)
    x, v = np.array([[0.5, 0.2]]), np.array([[0.1, -0.3]])
    model = ModulatedDS(base, GaussianProcess(sf=1.0, l=0.001, sn2=1e-12), angle_encoding="unit")
    model.gp.fit(*model.training_targets(x, v))
    np.testing.assert_allclose(model(x[0]), v[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(model(x), v, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- the speed cap holds everywhere (issue 9)
def test_speed_cap_applies_where_the_modulation_is_inactive(learned):
    cap = 0.05
    model = ModulatedDS.fit(learned.demos, LinearDS(task.ATTRACTOR), max_speed=cap)
    far = np.array([[1.2, -0.6], [-0.8, 0.9], [2.0, 2.0]])  # far from the data: f_o alone is 0.165-0.9 m/s
    assert (np.linalg.norm(model.base(far), axis=1) > cap).all()
    np.testing.assert_allclose(np.linalg.norm(model(far), axis=1), cap, rtol=1e-12, atol=0)
    for x in far:
        assert abs(np.linalg.norm(model(x)) - cap) < 1e-12
    on_data = model(model.X)
    assert np.linalg.norm(on_data, axis=1).max() <= cap + 1e-12
