"""Integral curves (SPEC 5): analytic references, the goal-region shortcut, non-convergence."""

from __future__ import annotations

import numpy as np
import pytest

from dsguide import ConvergenceError, LinearDS, converges, integrate, velocity_grid


def distance_to_segment(points, a, b):
    """Distance of each point to the segment from a to b."""
    ab = b - a
    t = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - points, axis=1)


def test_rk4_matches_the_analytic_linear_solution():
    ds = LinearDS([0.4, 0.1], gain=0.4, max_speed=None)
    x0 = np.array([0.0, 0.3])
    dt = 0.01
    curve = integrate(ds, x0, dt=dt, method="rk4", tol=1e-4, shortcut=False)
    t = np.arange(len(curve) - 1) * dt
    exact = ds.attractor + (x0 - ds.attractor) * np.exp(-0.4 * t)[:, None]
    np.testing.assert_allclose(curve[:-1], exact, atol=1e-10)
    np.testing.assert_array_equal(curve[-1], ds.attractor)


def test_euler_converges_to_the_attractor_with_reference_step():
    ds = LinearDS([0.4, 0.1])
    curve = integrate(ds, [-0.047, 0.151], shortcut=False)
    assert np.linalg.norm(curve[-2] - ds.attractor) <= 1e-5
    assert len(curve) > 1000  # the exponential tail: why the shortcut exists


def test_shortcut_agrees_with_plain_fine_step_integration(learned):
    model = learned.model
    x0 = learned.demos[0].positions[0]
    fast = integrate(model, x0)
    plain = integrate(model, x0, shortcut=False)
    assert len(fast) < len(plain) // 2
    k = len(fast) - 1  # the shortcut stops after k steps and appends the attractor
    np.testing.assert_array_equal(fast[:k], plain[:k])
    # the rest of the plain curve runs along the appended straight segment
    assert distance_to_segment(plain[k:], fast[k - 1], fast[k]).max() < 1e-9
    assert np.linalg.norm(fast[k - 1] - model.attractor) <= model.straight_radius


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_non_converging_ds_raises_instead_of_hanging():
    def stuck(x):
        return np.zeros_like(x)  # spurious equilibrium everywhere

    stuck.attractor = np.zeros(2)
    with pytest.raises(ConvergenceError, match="spurious attractor"):
        integrate(stuck, [1.0, 1.0], max_steps=100)

    def spin(x):
        return np.array([-x[1], x[0]])  # a limit cycle around the attractor

    with pytest.raises(ConvergenceError, match="did not reach"):
        integrate(spin, [1.0, 0.0], attractor=[0.0, 0.0], max_steps=500)

    def blow_up(x):
        return 1e300 * np.asarray(x)

    with pytest.raises(ConvergenceError, match="non-finite"):
        integrate(blow_up, [1.0, 1.0], attractor=[0.0, 0.0], max_steps=10)


def test_converges_flags_failing_starts():
    def half(X):
        X = np.atleast_2d(X)
        V = -0.4 * X
        V[X[:, 0] > 1.0] = 0.0  # a dead region: starts there never arrive
        return V

    ok = converges(half, np.array([[0.5, 0.5], [2.0, 0.0], [-1.0, 0.3]]), attractor=[0.0, 0.0], max_steps=2000)
    np.testing.assert_array_equal(ok, [True, False, True])


def test_bad_arguments():
    ds = LinearDS([0.0, 0.0])
    with pytest.raises(ValueError, match="dt"):
        integrate(ds, [1.0, 1.0], dt=0.0)
    with pytest.raises(ValueError, match="method"):
        integrate(ds, [1.0, 1.0], method="midpoint")
    with pytest.raises(ValueError, match="shape"):
        integrate(ds, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="attractor"):
        integrate(lambda x: -x, [1.0, 1.0])


def test_velocity_grid():
    ds = LinearDS([0.0, 0.0], max_speed=None)
    xs, ys, U, V = velocity_grid(ds, (-1, 1, 0, 2), resolution=5)
    assert U.shape == (5, 5)
    np.testing.assert_allclose(U[2, 4], -0.4 * xs[4])
    np.testing.assert_allclose(V[3, 0], -0.4 * ys[3])
    with pytest.raises(ValueError, match="bounds"):
        velocity_grid(ds, (1, -1, 0, 1))
