"""Linear DS (SPEC 1): reference values, cap, matrix gains, validation."""

from __future__ import annotations

import numpy as np
import pytest

from dsguide import LinearDS


def test_reference_values():
    ds = LinearDS([0.4, 0.1])  # paper: f_o = -0.4 (x - x*), cap 0.2 m/s
    np.testing.assert_allclose(ds([0.4, 0.2]), [0.0, -0.04], atol=1e-15)
    np.testing.assert_array_equal(ds([0.4, 0.1]), [0.0, 0.0])
    far = ds([10.4, 0.1])  # uncapped speed 4 m/s -> capped to 0.2 along -y
    np.testing.assert_allclose(far, [-0.2, 0.0], atol=1e-15)


def test_batch_equals_single_and_keeps_shape():
    rng = np.random.default_rng(0)
    ds = LinearDS([0.1, -0.2, 0.3], gain=0.7, max_speed=0.5)
    X = rng.uniform(-2, 2, (50, 3))
    V = ds(X)
    assert V.shape == (50, 3)
    for x, v in zip(X, V, strict=True):
        np.testing.assert_allclose(ds(x), v, atol=1e-15)
    assert np.all(np.linalg.norm(V, axis=1) <= 0.5 + 1e-12)


def test_matrix_gain_and_isotropy():
    A = np.array([[1.0, 0.5], [-0.5, 0.3]])  # eigenvalues 0.65 +- 0.3i: stable, not symmetric
    ds = LinearDS([0.0, 0.0], gain=A, max_speed=None)
    np.testing.assert_allclose(ds([1.0, 2.0]), -A @ [1.0, 2.0])
    assert not ds.isotropic and ds.straight_radius == 0.0
    assert LinearDS([0, 0], gain=np.eye(2) * 0.4).isotropic


@pytest.mark.parametrize(
    ("gain", "match"),
    [(-0.4, "positive"), (0.0, "positive"), (np.array([[1.0, 0.0], [0.0, -0.1]]), "eigenvalues"), (np.ones((3, 3)), "matrix")],
)
def test_unstable_or_malformed_gain_raises(gain, match):
    with pytest.raises(ValueError, match=match):
        LinearDS([0.0, 0.0], gain=gain)


def test_bad_inputs():
    with pytest.raises(ValueError, match="attractor"):
        LinearDS([np.nan, 0.0])
    with pytest.raises(ValueError, match="max_speed"):
        LinearDS([0.0, 0.0], max_speed=0.0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        LinearDS([0.0, 0.0])(np.zeros(3))
