"""Gaussian process (SPEC 4): reference values, invariants, incremental updates, hyperparameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsguide import GaussianProcess

sk_gp = pytest.importorskip("sklearn.gaussian_process")
sk_kernels = pytest.importorskip("sklearn.gaussian_process.kernels")

TOL = 1e-9
"""Agreement of incremental updates / independent implementations (absolute)."""


def sklearn_gp(sf, l, sn2):
    kernel = sk_kernels.ConstantKernel(sf, "fixed") * sk_kernels.RBF(math.sqrt(l), "fixed")
    return sk_gp.GaussianProcessRegressor(kernel=kernel, alpha=sn2, optimizer=None)


def data(seed, M=40, n=2, p=2, scale=0.3):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, scale, (M, n)), rng.normal(size=(M, p))


# ---------------------------------------------------------------- reference values
def test_kernel_convention_l_is_squared_length():
    gp = GaussianProcess(sf=2.0, l=0.001)
    d = math.sqrt(2 * 0.001)  # |x - x'|^2 = 2 l -> exponent -1
    k = gp.kernel(np.array([[0.0, 0.0]]), np.array([[d, 0.0]]))[0, 0]
    assert k == pytest.approx(2.0 * math.exp(-1.0), abs=1e-15)


def test_single_point_by_hand():
    sf, sn2, y = 1.5, 0.2, 3.0
    gp = GaussianProcess(sf=sf, l=0.01, sn2=sn2).fit(np.array([[0.1, 0.2]]), np.array([y]))
    mean, var = gp.predict(np.array([0.1, 0.2]))
    assert mean == pytest.approx(sf / (sf + sn2) * y, abs=1e-14)
    assert var == pytest.approx(sf - sf**2 / (sf + sn2), abs=1e-14)


def test_matches_scikit_learn_mean_variance_and_likelihood():
    X, Y = data(0, M=60)
    Xq = np.random.default_rng(1).uniform(-0.05, 0.35, (200, 2))
    for sf, l, sn2 in [(1.0, 0.001, 0.01), (0.5, 0.004, 1e-4)]:
        gp = GaussianProcess(sf, l, sn2).fit(X, Y)
        ref = sklearn_gp(sf, l, sn2).fit(X, Y)
        mean, var = gp.predict(Xq)
        ref_mean, ref_std = ref.predict(Xq, return_std=True)
        ref_var = ref_std[:, 0] ** 2 if ref_std.ndim == 2 else ref_std**2
        np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=TOL)
        np.testing.assert_allclose(var, ref_var, rtol=0, atol=TOL)
        assert gp.log_marginal_likelihood() == pytest.approx(ref.log_marginal_likelihood_value_, abs=1e-6)


def test_single_point_path_equals_batch_path():
    X, Y = data(2, M=80)
    gp = GaussianProcess().fit(X, Y)
    Xq = np.random.default_rng(3).uniform(0, 0.3, (25, 2))
    mean_b, var_b = gp.predict(Xq)
    W = gp.weights(Xq)
    for i, x in enumerate(Xq):
        mean, var = gp.predict(x)
        np.testing.assert_allclose(mean, mean_b[i], rtol=0, atol=1e-10)
        assert var == pytest.approx(var_b[i], abs=1e-10)
        np.testing.assert_allclose(gp.weights(x), W[i], rtol=0, atol=1e-10)
        np.testing.assert_allclose(gp.weights(x) @ gp.Y, mean, rtol=0, atol=1e-10)


def test_one_output_keeps_its_shape():
    X, Y = data(4, M=10, p=1)
    gp = GaussianProcess().fit(X, Y[:, 0])
    assert gp.Y.shape == (10,)
    assert np.ndim(gp.predict(X[0])[0]) == 0
    assert gp.predict(X)[0].shape == (10,)


# ---------------------------------------------------------------- invariants
@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), M=st.integers(1, 30), sn2=st.floats(1e-6, 1.0), sf=st.floats(0.1, 10.0))
def test_variance_lies_in_zero_sf(seed, M, sn2, sf):
    X, Y = data(seed, M=M)
    gp = GaussianProcess(sf=sf, l=0.002, sn2=sn2).fit(X, Y)
    Xq = np.vstack([X, np.random.default_rng(seed + 1).uniform(-1, 1, (50, 2))])
    var = gp.predict(Xq)[1]
    assert np.all(var >= 0.0) and np.all(var <= sf)
    for x in Xq[:5]:
        assert 0.0 <= gp.variance(x) <= sf


def test_variance_small_near_data_and_sf_far_away():
    X, Y = data(5, M=50)
    gp = GaussianProcess().fit(X, Y)
    assert gp.variance(X).max() < 0.05
    assert gp.variance(np.array([5.0, 5.0])) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), M=st.integers(2, 60), k=st.integers(1, 8), dim=st.sampled_from([2, 3]))
def test_incremental_add_equals_batch_refit(seed, M, k, dim):
    X, Y = data(seed, M=M + k, n=dim)
    inc = GaussianProcess().fit(X[:M], Y[:M])
    rng = np.random.default_rng(seed)
    if rng.random() < 0.5:
        inc.add(X[M:], Y[M:])  # block add
    else:
        for i in range(M, M + k):
            inc.add(X[i], Y[i])  # one at a time
    ref = GaussianProcess().fit(X, Y)
    Xq = rng.uniform(0, 0.3, (30, dim))
    np.testing.assert_allclose(inc.L, ref.L, rtol=0, atol=TOL)
    for a, b in zip(inc.predict(Xq), ref.predict(Xq), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), M=st.integers(3, 60), dim=st.sampled_from([2, 3]))
def test_incremental_remove_equals_batch_refit(seed, M, dim):
    X, Y = data(seed, M=M, n=dim)
    rng = np.random.default_rng(seed)
    drop = rng.choice(M, size=rng.integers(1, M), replace=False)
    inc = GaussianProcess().fit(X, Y).remove(drop)
    keep = np.setdiff1d(np.arange(M), drop)
    ref = GaussianProcess().fit(X[keep], Y[keep])
    np.testing.assert_array_equal(inc.X, X[keep])
    np.testing.assert_allclose(inc.L, ref.L, rtol=0, atol=TOL)
    Xq = rng.uniform(0, 0.3, (30, dim))
    for a, b in zip(inc.predict(Xq), ref.predict(Xq), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL)


def test_long_sequence_of_updates_stays_accurate():
    rng = np.random.default_rng(11)
    X, Y = data(11, M=200)
    gp = GaussianProcess().fit(X[:50], Y[:50])
    present = list(range(50))
    for i in range(50, 200):
        gp.add(X[i], Y[i])
        present.append(i)
        if rng.random() < 0.4:
            j = int(rng.integers(len(present)))
            gp.remove(j)
            present.pop(j)
    ref = GaussianProcess().fit(X[present], Y[present])
    Xq = rng.uniform(0, 0.3, (40, 2))
    np.testing.assert_allclose(gp.predict(Xq)[0], ref.predict(Xq)[0], rtol=0, atol=TOL)


def test_remove_everything_then_add_refits():
    X, Y = data(6, M=5)
    gp = GaussianProcess().fit(X, Y).remove(range(5))
    assert gp.n_points == 0
    gp.add(X[:2], Y[:2])
    np.testing.assert_allclose(gp.predict(X[0])[0], GaussianProcess().fit(X[:2], Y[:2]).predict(X[0])[0], atol=TOL)


# ---------------------------------------------------------------- hyperparameters
def test_likelihood_gradient_matches_finite_differences():
    X, Y = data(7, M=30)
    gp = GaussianProcess(sf=0.8, l=0.003, sn2=0.05).fit(X, Y)
    theta = np.log([0.8, 0.003, 0.05])
    _, grad = gp.log_marginal_likelihood(np.exp(theta), eval_gradient=True)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fd = (gp.log_marginal_likelihood(np.exp(theta + e)) - gp.log_marginal_likelihood(np.exp(theta - e))) / (2 * h)
        assert grad[i] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_optimize_recovers_the_length_scale_of_millimetre_data():
    # a smooth function with a 10 mm length scale sampled in millimetres: the paper's
    # defaults (l = 0.001 m^2) are meaningless here; the fit must find the scale
    rng = np.random.default_rng(8)
    X = rng.uniform(0, 100, (120, 2))
    true_l = 10.0**2
    ref = GaussianProcess(sf=1.0, l=true_l, sn2=1e-8)
    K = ref.kernel(X, X) + 1e-8 * np.eye(len(X))
    Y = np.linalg.cholesky(K) @ rng.standard_normal(len(X)) + 0.01 * rng.standard_normal(len(X))
    gp = GaussianProcess().fit(X, Y)
    before = gp.log_marginal_likelihood()
    gp.optimize()
    assert gp.log_marginal_likelihood() > before
    assert 0.5 * true_l < gp.l < 2.0 * true_l
    gp2 = GaussianProcess().fit(X, Y, optimize=True)
    assert gp2.l == pytest.approx(gp.l, rel=1e-3)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs", [{"sf": 0}, {"l": -1.0}, {"sn2": float("nan")}])
def test_bad_hyperparameters(kwargs):
    with pytest.raises(ValueError, match="positive finite"):
        GaussianProcess(**kwargs)


def test_bad_data_and_queries():
    gp = GaussianProcess()
    with pytest.raises(RuntimeError, match="fit"):
        gp.predict(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        gp.fit(np.array([[0.0, np.nan]]), np.array([1.0]))
    with pytest.raises(ValueError, match="shape"):
        gp.fit(np.zeros((3, 2)), np.zeros(4))
    gp.fit(np.zeros((1, 2)), np.zeros(1))
    with pytest.raises(ValueError, match="n = 2"):
        gp.predict(np.zeros(3))
    with pytest.raises(IndexError):
        gp.remove(5)
    with pytest.raises(ValueError, match="dimension"):
        gp.add(np.zeros(3), np.zeros(1))
    with pytest.raises(ValueError, match="unknown bound"):
        gp.optimize(bounds={"length": (1, 2)})


# ---------------------------------------------------------------- hyperparameters are never stale (issue 9)
@pytest.mark.parametrize("name, value", [("l", 0.004), ("sf", 2.0), ("sn2", 0.1)])
def test_setting_a_hyperparameter_refactorises(name, value):
    X, Y = data(21, M=30)
    gp = GaussianProcess().fit(X, Y)
    version = gp.version
    setattr(gp, name, value)
    assert gp.version > version, "caches keyed on version must see the change"
    ref = GaussianProcess(**{name: value}).fit(X, Y)
    Xq = np.random.default_rng(3).uniform(0, 0.3, (20, 2))
    for a, b in zip(gp.predict(Xq), ref.predict(Xq), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL)
    np.testing.assert_allclose(gp.predict(Xq[0])[0], ref.predict(Xq[0])[0], rtol=0, atol=TOL)
    np.testing.assert_allclose(gp.weight_vector(Xq[0]), ref.weights(Xq[0]), rtol=0, atol=TOL)


def test_a_model_sees_a_changed_hyperparameter(learned):
    import copy

    model = copy.deepcopy(learned.model)
    x = model.X[5] + 0.005
    before = model(x).copy()
    model.gp.l = 4 * model.gp.l
    ref = type(model)(model.base, GaussianProcess(sf=model.gp.sf, l=model.gp.l, sn2=model.gp.sn2))
    ref.gp.fit(model.X, model.targets)
    np.testing.assert_allclose(model(x), ref(x), rtol=0, atol=TOL)
    assert np.abs(model(x) - before).max() > 1e-4


def test_pickle_round_trip_predicts_the_same():
    import pickle

    X, Y = data(5, M=25)
    gp = GaussianProcess(l=0.003).fit(X, Y)
    back = pickle.loads(pickle.dumps(gp))
    Xq = np.random.default_rng(4).uniform(0, 0.3, (10, 2))
    np.testing.assert_allclose(back.predict(Xq)[0], gp.predict(Xq)[0], rtol=0, atol=TOL)
    assert len(pickle.dumps(gp)) < 4 * X.nbytes + 4 * Y.nbytes + 2000, "the factor is not pickled"


# ---------------------------------------------------------------- remove by index (issue 9, 14)
@pytest.mark.parametrize("idx", [-1, -2, [-1, 0], [-3, -1]])
def test_remove_with_negative_indices_equals_refit(idx):
    X, Y = data(8, M=12)
    inc = GaussianProcess().fit(X, Y).remove(idx)
    keep = np.setdiff1d(np.arange(12), np.arange(12)[idx])
    ref = GaussianProcess().fit(X[keep], Y[keep])
    np.testing.assert_array_equal(inc.X, X[keep])
    Xq = np.random.default_rng(2).uniform(0, 0.3, (10, 2))
    np.testing.assert_allclose(inc.predict(Xq)[0], ref.predict(Xq)[0], rtol=0, atol=TOL)


@pytest.mark.parametrize("bad", [1.5, [0, 2.5], np.array([1.0])])
def test_remove_refuses_non_integer_indices(bad):
    X, Y = data(9, M=6)
    gp = GaussianProcess().fit(X, Y)
    with pytest.raises(TypeError, match="integers"):
        gp.remove(bad)
    assert gp.n_points == 6


def test_remove_out_of_range():
    X, Y = data(9, M=6)
    gp = GaussianProcess().fit(X, Y)
    with pytest.raises(IndexError, match="out of range"):
        gp.remove(-7)
    with pytest.raises(IndexError, match="out of range"):
        gp.remove(6)
