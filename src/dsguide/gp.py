"""Gaussian-process regression with incremental updates (SPEC 4, eq. 5 of the paper).

The kernel follows the paper's convention::

    k(x, x') = sf * exp(-|x - x'|^2 / (2 l))

where ``l`` is a *squared* length and ``sf`` is not squared. The noise variance
``sn2`` is added on the diagonal of the training covariance. The Cholesky factor
``L`` of ``K + sn2 I`` is cached; :meth:`GaussianProcess.add` extends it by a block
row and :meth:`GaussianProcess.remove` deletes rows/columns with Givens rotations
(:func:`scipy.linalg.qr_delete`), both in ``O(M^2)`` per point instead of the
``O(M^3)`` of a refit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt
from scipy.linalg.blas import dtrsv
from scipy.spatial.distance import cdist

from . import defaults
from .errors import UserError

__all__ = ["GaussianProcess"]

_BATCH_CHUNK = 4096
"""Query points processed at once by the batch predictor (bounds the memory)."""
_HEADROOM = 1.25
"""Capacity of the factor's buffers relative to M when they are (re)allocated."""


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise UserError(f"GaussianProcess: {name} must be a positive finite number, got {value!r}")
    return value


class GaussianProcess:
    """Gaussian-process regression with a squared-exponential kernel (eq. 5).

    Several outputs may be regressed at once; they share inputs, kernel and
    factorisation (as the angle and speed-scaling targets of the LMDS do).

    Parameters
    ----------
    sf : float
        Signal variance ``sf`` (the kernel's value at zero distance; not squared).
    l : float
        Squared length ``l`` [input units^2]; the length scale is ``sqrt(l)``.
    sn2 : float
        Noise variance added on the diagonal of the training covariance.

    Attributes
    ----------
    X : ndarray, shape (M, n)
        Training inputs (read-only view).
    Y : ndarray, shape (M,) or (M, p)
        Training outputs, with the dimensionality they were given in (read-only view).
    L : ndarray, shape (M, M)
        Lower Cholesky factor of ``K + sn2 I`` (read-only view).

    Examples
    --------
    >>> import numpy as np
    >>> gp = GaussianProcess(sf=1.0, l=0.01, sn2=1e-4).fit(np.array([[0.0], [0.1]]), np.array([1.0, 2.0]))
    >>> mean, var = gp.predict(np.array([0.0]))
    >>> bool(abs(mean - 1.0) < 1e-2 and 0.0 <= var <= 1.0)
    True
    """

    def __init__(self, sf: float = defaults.GP_SF, l: float = defaults.GP_L, sn2: float = defaults.GP_SN2):
        self._sf = _check_positive("sf", sf)
        self._l = _check_positive("l", l)
        self._sn2 = _check_positive("sn2", sn2)
        self._X: np.ndarray | None = None
        self._Y: np.ndarray | None = None
        self._L: np.ndarray | None = None  # a Fortran-contiguous view into one of _buffers
        self._buffers: list[np.ndarray] = []  # two flat buffers: updates copy from one to the other
        self._active = 0
        self.version = 0  # incremented whenever the data or hyperparameters change (for caches)
        self._alpha: np.ndarray | None = None
        self._precision: np.ndarray | None = None
        self._z: np.ndarray | None = None  # L^-1 Y: mean = (L^-1 k) . z, updated in O(M p) by add
        self._y_was_1d = False
        self._bias: np.ndarray | None = None  # log(sf) - |X_i - c|^2/(2l), for the one-point kernel
        self._center: np.ndarray | None = None
        self._Xc: np.ndarray | None = None

    # ------------------------------------------------------------------ hyperparameters
    @property
    def sf(self) -> float:
        """Signal variance ``sf``; setting it refactorises a fitted process (and bumps :attr:`version`)."""
        return self._sf

    @sf.setter
    def sf(self, value: float) -> None:
        self.set_params(sf=value)

    @property
    def l(self) -> float:
        """Squared length ``l`` [input units^2]; setting it refactorises a fitted process."""
        return self._l

    @l.setter
    def l(self, value: float) -> None:
        self.set_params(l=value)

    @property
    def sn2(self) -> float:
        """Noise variance ``sn2``; setting it refactorises a fitted process."""
        return self._sn2

    @sn2.setter
    def sn2(self, value: float) -> None:
        self.set_params(sn2=value)

    def set_params(self, *, sf: float | None = None, l: float | None = None, sn2: float | None = None) -> GaussianProcess:
        """Change hyperparameters; a fitted process is refactorised at once (``O(M^3)``).

        The cached factor, mean weights and kernel terms are never stale: the predictions
        after ``set_params`` equal those of a new process fitted with the new values.
        """
        new = (
            self._sf if sf is None else _check_positive("sf", sf),
            self._l if l is None else _check_positive("l", l),
            self._sn2 if sn2 is None else _check_positive("sn2", sn2),
        )
        if new == (self._sf, self._l, self._sn2):
            return self
        self._sf, self._l, self._sn2 = new
        if self._X is not None:
            self._factorise()
        else:
            self.version += 1
        return self

    def __getstate__(self) -> dict:
        """Pickle the data and hyperparameters only; the factor is rebuilt on load (compact for worker processes)."""
        return {"sf": self._sf, "l": self._l, "sn2": self._sn2, "X": self._X, "Y": self._Y, "y1d": self._y_was_1d}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["sf"], state["l"], state["sn2"])
        if state["X"] is not None:
            self._X, self._Y, self._y_was_1d = state["X"], state["Y"], state["y1d"]
            self._factorise()

    # ------------------------------------------------------------------ properties
    @property
    def n_points(self) -> int:
        """Number of training points ``M``."""
        return 0 if self._X is None else self._X.shape[0]

    @property
    def dim(self) -> int:
        """Input dimension ``n`` (0 before the first fit)."""
        return 0 if self._X is None else self._X.shape[1]

    @property
    def X(self) -> np.ndarray:
        self._require_fitted()
        view = self._X.view()
        view.flags.writeable = False
        return view

    @property
    def Y(self) -> np.ndarray:
        self._require_fitted()
        view = (self._Y[:, 0] if self._y_was_1d else self._Y).view()
        view.flags.writeable = False
        return view

    @property
    def outputs(self) -> np.ndarray:
        """Training outputs as an ``(M, p)`` array, whatever shape they were given in (read-only view)."""
        self._require_fitted()
        view = self._Y.view()
        view.flags.writeable = False
        return view

    @property
    def L(self) -> np.ndarray:
        self._require_fitted()
        view = self._L.view()
        view.flags.writeable = False
        return view

    @property
    def alpha(self) -> np.ndarray:
        """``(K + sn2 I)^-1 Y``, shape (M, p); computed lazily after an update."""
        self._require_fitted()
        if self._alpha is None:
            self._alpha = sla.cho_solve((self._L, True), self._Y, check_finite=False)
        return self._alpha

    # ------------------------------------------------------------------ kernel
    def kernel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Kernel matrix ``k(A_i, B_j)`` of eq. 5, shape (len(A), len(B)), without noise."""
        A = np.atleast_2d(np.asarray(A, dtype=float))
        B = np.atleast_2d(np.asarray(B, dtype=float))
        d2 = cdist(A, B, "sqeuclidean")
        d2 *= -0.5 / self.l
        np.exp(d2, out=d2)
        d2 *= self.sf
        return d2

    def kernel_vector(self, x: np.ndarray) -> np.ndarray:
        """Kernel vector ``k(x) = [k(x, X_i)]`` for one point, shape (M,): a fast path without checks.

        ``x`` must be a float array of shape ``(n,)`` and the process fitted; for
        validated or batch input use :meth:`kernel`. Uses ``|X_i - x|^2 = |X_i|^2 - 2 X_i.x + |x|^2`` with the first term cached;
        tested against :meth:`kernel` (relative error ~1e-12 for data of the task's scale).
        """
        xc = x - self._center
        s = self._Xc @ xc
        s *= self._inv_l
        s += self._bias - float(xc @ xc) * self._half_inv_l
        return np.exp(s, out=s)

    def _refresh_z(self) -> None:
        self._z = sla.solve_triangular(self._L, self._Y, lower=True, check_finite=False)

    def _refresh_bias(self) -> None:
        # centring the data keeps the expansion's cancellation error small
        self._inv_l, self._half_inv_l = 1.0 / self.l, 0.5 / self.l
        self._center = self._X.mean(axis=0)
        self._Xc = self._X - self._center
        self._bias = math.log(self.sf) - np.einsum("ij,ij->i", self._Xc, self._Xc) * (0.5 / self.l)

    def _extend_bias(self, X: np.ndarray) -> None:
        """Append the cached kernel terms of new rows (the centre stays where the fit put it)."""
        Xc = X - self._center
        self._Xc = np.concatenate([self._Xc, Xc])
        self._bias = np.concatenate([self._bias, math.log(self.sf) - np.einsum("ij,ij->i", Xc, Xc) * (0.5 / self.l)])

    def _next_factor(self, M: int) -> np.ndarray:
        """An uninitialised (M, M) Fortran-contiguous array in the inactive buffer.

        The factor lives in one of two pre-allocated flat buffers; an update writes
        the new factor into the other one and swaps. This keeps the factor contiguous
        (as BLAS wants it) without touching fresh memory on every update: a new
        allocation of a few MB costs more in page faults than the update itself.
        """
        if not self._buffers or self._buffers[0].size < M * M:
            cap = int(M * _HEADROOM) + 8
            old = self._L
            self._buffers = [np.zeros(cap * cap), np.zeros(cap * cap)]
            self._active = 1
            if old is not None:  # keep the current factor readable in buffer 1
                self._L = self._buffers[1][: old.size].reshape(old.shape, order="F")
                self._L[...] = old
        self._active ^= 1
        return self._buffers[self._active][: M * M].reshape((M, M), order="F")

    # ------------------------------------------------------------------ validation
    def _require_fitted(self) -> None:
        if self._X is None:
            raise RuntimeError("GaussianProcess: call fit(X, Y) first")

    def _check_xy(self, X, Y, where: str) -> tuple[np.ndarray, np.ndarray, bool]:
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if X.ndim == 1:
            X = X[:, None]
        if X.ndim != 2:
            raise UserError(f"GaussianProcess.{where}: X must have shape (M, n), got {X.shape}")
        y1d = Y.ndim == 1
        if Y.ndim == 1:
            Y = Y[:, None] if Y.shape[0] == X.shape[0] else Y[None, :]
        if Y.ndim != 2 or Y.shape[0] != X.shape[0]:
            raise UserError(f"GaussianProcess.{where}: Y must have shape (M,) or (M, p) with M = {X.shape[0]}, got {Y.shape}")
        if not (np.isfinite(X).all() and np.isfinite(Y).all()):
            raise UserError(f"GaussianProcess.{where}: X and Y must be finite (found NaN or inf)")
        return np.ascontiguousarray(X), np.ascontiguousarray(Y), y1d

    def _check_query(self, X) -> tuple[np.ndarray, bool]:
        self._require_fitted()
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        Xq = X[None, :] if single else X
        if Xq.ndim != 2 or Xq.shape[1] != self.dim:
            raise UserError(f"GaussianProcess: query points must have shape (n,) or (k, n) with n = {self.dim}, got {X.shape}")
        return Xq, single

    # ------------------------------------------------------------------ fitting
    def fit(self, X, Y, optimize: bool = False, **optimize_kwargs) -> GaussianProcess:
        """Fit to training data by a batch Cholesky factorisation.

        Parameters
        ----------
        X : array_like, shape (M, n)
            Training inputs.
        Y : array_like, shape (M,) or (M, p)
            Training outputs.
        optimize : bool
            If true, fit ``sf``, ``l`` and ``sn2`` by maximising the log marginal
            likelihood (:meth:`optimize`) before the final factorisation.
        **optimize_kwargs
            Passed to :meth:`optimize`.

        Returns
        -------
        GaussianProcess
            ``self``.
        """
        X, Y, y1d = self._check_xy(X, Y, "fit")
        if X.shape[0] == 0:
            raise UserError("GaussianProcess.fit: need at least one training point")
        self._X, self._Y, self._y_was_1d = X, Y, y1d
        self._factorise()
        if optimize:
            self.optimize(**optimize_kwargs)
        return self

    def _factorise(self) -> None:
        K = self.kernel(self._X, self._X)
        K[np.diag_indices_from(K)] += self.sn2
        self._buffers = []
        L = self._next_factor(K.shape[0])
        L[...] = sla.cholesky(K, lower=True, check_finite=False)
        self._L = L
        self._alpha = self._precision = None
        self._refresh_z()
        self._refresh_bias()
        self.version += 1

    def add(self, X, Y) -> GaussianProcess:
        """Append training points, extending the Cholesky factor in ``O(M^2)`` per point.

        Parameters
        ----------
        X : array_like, shape (n,) or (k, n)
            New inputs.
        Y : array_like, shape (p,) or (k, p) (or (k,) for a single output)
            New outputs.
        """
        if self._X is None:
            return self.fit(X, Y)
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[None, :]
        Y = np.asarray(Y, dtype=float)
        if Y.ndim == 0 or (Y.ndim == 1 and X.shape[0] == 1):
            Y = Y.reshape(1, -1)
        X, Y, _ = self._check_xy(X, Y, "add")
        if X.shape[1] != self.dim or Y.shape[1] != self._Y.shape[1]:
            raise UserError(
                f"GaussianProcess.add: expected inputs of dimension {self.dim} and {self._Y.shape[1]} outputs, "
                f"got {X.shape[1]} and {Y.shape[1]}"
            )
        M, k = self.n_points, X.shape[0]
        if k == 1:  # the common case of incremental learning: no LAPACK call for a 1 x 1 block
            k12 = self.kernel_vector(X[0])
            v = dtrsv(self._L, k12, lower=1)
            s = self.sf + self.sn2 - float(v @ v)
            V, L22 = v[:, None], np.array([[math.sqrt(max(s, self.sn2 * 1e-12))]])
        else:
            K12 = self.kernel(self._X, X)  # (M, k)
            V = sla.solve_triangular(self._L, K12, lower=True, check_finite=False)  # (M, k)
            S = self.kernel(X, X)
            S[np.diag_indices_from(S)] += self.sn2
            S -= V.T @ V
            L22 = sla.cholesky(S, lower=True, check_finite=False)
        L = self._next_factor(M + k)
        L[:M, :M] = self._L
        L[:M, M:] = 0.0
        L[M:, :M] = V.T
        L[M:, M:] = L22
        r = Y - V.T @ self._z
        z2 = r / L22[0, 0] if k == 1 else sla.solve_triangular(L22, r, lower=True, check_finite=False)
        self._L = L
        self._z = np.concatenate([self._z, z2])
        self._X = np.concatenate([self._X, X])
        self._Y = np.concatenate([self._Y, Y])
        self._alpha = self._precision = None
        self._extend_bias(X)
        self.version += 1
        return self

    def remove(self, indices: int | Sequence[int] | np.ndarray) -> GaussianProcess:
        """Remove training points by index, downdating the Cholesky factor.

        Each removed point costs ``O(M^2)`` (Givens rotations in
        :func:`scipy.linalg.qr_delete` on ``R = L^T``). Removing every point
        leaves an unfitted process.

        Parameters
        ----------
        indices : int or sequence of int
            Indices into the current training set (negative indices count from the end).
        """
        self._require_fitted()
        M = self.n_points
        raw = np.atleast_1d(np.asarray(indices))
        if raw.size and not (np.issubdtype(raw.dtype, np.integer) or raw.dtype == bool):
            raise TypeError(f"GaussianProcess.remove: indices must be integers, got {raw.dtype} values {raw.tolist()[:5]}")
        if raw.dtype == bool:
            if raw.shape != (M,):
                raise IndexError(f"GaussianProcess.remove: a boolean mask must have {M} entries, got {raw.shape}")
            raw = np.flatnonzero(raw)
        idx = np.unique(raw.astype(np.int64))
        if idx.size == 0:
            return self
        if idx.min() < -M or idx.max() >= M:
            raise IndexError(f"GaussianProcess.remove: index out of range for {M} training points")
        idx = np.unique(np.where(idx < 0, idx + M, idx))
        if idx.size == M:
            self._X = self._Y = self._L = self._z = self._alpha = self._precision = self._bias = None
            self._buffers = []
            self.version += 1
            return self
        R = np.ascontiguousarray(self._L.T)
        Q = np.eye(M)
        # delete from the highest index down: earlier indices stay valid
        for j in idx[::-1]:
            m = R.shape[1]
            Q, R = sla.qr_delete(Q[: R.shape[0], : R.shape[0]], R, int(j), 1, which="col", check_finite=False)
            R = R[: m - 1]
        signs = np.sign(np.diag(R))
        signs[signs == 0] = 1.0
        R *= signs[:, None]
        L = self._next_factor(R.shape[0])
        L[...] = R.T
        self._L = L
        keep = np.ones(M, dtype=bool)
        keep[idx] = False
        self._X = np.ascontiguousarray(self._X[keep])
        self._Y = np.ascontiguousarray(self._Y[keep])
        self._Xc = np.ascontiguousarray(self._Xc[keep])
        self._bias = self._bias[keep]
        self._alpha = self._precision = None
        self._refresh_z()
        self.version += 1
        return self

    # ------------------------------------------------------------------ prediction
    def predict(self, X, return_var: bool = True):
        """Predictive mean and variance (SPEC 4).

        Parameters
        ----------
        X : array_like, shape (n,) or (k, n)
            Query points.
        return_var : bool
            Also return the variance.

        Returns
        -------
        mean : ndarray, shape (p,) / (k, p), or float / (k,) for a single output
            ``k(x)^T (K + sn2 I)^-1 Y``.
        var : float or ndarray, shape (k,)
            ``sf - k(x)^T (K + sn2 I)^-1 k(x)``, in ``[0, sf]``.
        """
        Xq, single = self._check_query(X)
        if single:
            k = self.kernel_vector(Xq[0])
            if not return_var:
                mean = k @ self.alpha
                return mean[0] if self._y_was_1d else mean
            v = dtrsv(self._L, k, lower=1)  # mean = k^T L^-T L^-1 Y = v . z, var = sf - v . v
            mean = v @ self._z
            var = min(max(self.sf - float(v @ v), 0.0), self.sf)
            return (mean[0] if self._y_was_1d else mean), var
        means, variances = [], []
        for start in range(0, Xq.shape[0], _BATCH_CHUNK):
            Ks = self.kernel(Xq[start : start + _BATCH_CHUNK], self._X)
            if return_var:
                V = sla.solve_triangular(self._L, Ks.T, lower=True, check_finite=False)
                means.append(V.T @ self._z)
                variances.append(np.clip(self.sf - np.einsum("ij,ij->j", V, V), 0.0, self.sf))
            else:
                means.append(Ks @ self.alpha)
        mean = np.concatenate(means) if means else np.empty((0, self._Y.shape[1]))
        if self._y_was_1d:
            mean = mean[:, 0]
        if not return_var:
            return mean
        return mean, (np.concatenate(variances) if variances else np.empty(0))

    def variance(self, X):
        """Predictive variance only, ``sf - k^T (K + sn2 I)^-1 k``; float or shape (k,)."""
        Xq, single = self._check_query(X)
        if single:
            v = dtrsv(self._L, self.kernel_vector(Xq[0]), lower=1)
            return min(max(self.sf - float(v @ v), 0.0), self.sf)
        return self.predict(Xq)[1]

    def weights(self, X):
        """GP weight vectors ``w = (K + sn2 I)^-1 k(x)`` (SPEC 3, locality).

        The predictive mean is ``w . Y``; the LMDS truncates ``w`` before using it.

        Returns
        -------
        ndarray, shape (M,) for one point or (k, M)
        """
        Xq, single = self._check_query(X)
        if single:
            return self._weights_one(Xq[0])[0]
        return self.kernel(Xq, self._X) @ self.precision

    @property
    def precision(self) -> np.ndarray:
        """``(K + sn2 I)^-1``, shape (M, M); computed from ``L`` on first use after a change.

        Used by batch calls (a matrix product is far cheaper than a triangular solve per
        call); the one-point path solves with ``L`` instead.
        """
        self._require_fitted()
        if self._precision is None:
            self._precision = sla.cho_solve((self._L, True), np.eye(self.n_points), check_finite=False)
        return self._precision

    def weight_vector(self, x: np.ndarray) -> np.ndarray:
        """GP weights ``w = (K + sn2 I)^-1 k(x)`` for one point, shape (M,): a fast path without checks.

        Two triangular solves with the cached factor (``O(M^2)``); ``x`` as in
        :meth:`kernel_vector`. :meth:`weights` is the validated, batch-capable version.
        """
        return self._weights_one(x)[0]

    def _weights_one(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights and the kernel vector for one validated point; no checks."""
        k = self.kernel_vector(x)
        v = dtrsv(self._L, k, lower=1)
        return dtrsv(self._L, v, lower=1, trans=1), k

    # ------------------------------------------------------------------ hyperparameters
    def log_marginal_likelihood(self, params: Sequence[float] | None = None, eval_gradient: bool = False):
        """Log marginal likelihood of the training data, summed over outputs.

        Parameters
        ----------
        params : (sf, l, sn2), optional
            Hyperparameters to evaluate at (default: the current ones).
        eval_gradient : bool
            Also return the gradient with respect to ``(log sf, log l, log sn2)``.

        Returns
        -------
        lml : float
        grad : ndarray, shape (3,)
            Only if ``eval_gradient``.
        """
        self._require_fitted()
        sf, l, sn2 = (self.sf, self.l, self.sn2) if params is None else map(float, params)
        X, Y = self._X, self._Y
        M, p = Y.shape
        D2 = cdist(X, X, "sqeuclidean")
        Kf = sf * np.exp(-0.5 * D2 / l)
        K = Kf.copy()
        K[np.diag_indices_from(K)] += sn2
        try:
            L = sla.cholesky(K, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return (-np.inf, np.zeros(3)) if eval_gradient else -np.inf
        alpha = sla.cho_solve((L, True), Y, check_finite=False)
        lml = -0.5 * float(np.sum(Y * alpha)) - p * float(np.sum(np.log(np.diag(L)))) - 0.5 * M * p * math.log(2 * math.pi)
        if not eval_gradient:
            return lml
        Kinv = sla.cho_solve((L, True), np.eye(M), check_finite=False)
        inner = alpha @ alpha.T - p * Kinv  # sum over outputs of (a a^T - K^-1)
        dK_dsf = Kf  # d K / d log sf
        dK_dl = Kf * D2 * (0.5 / l)  # d K / d log l
        grad = 0.5 * np.array([np.sum(inner * dK_dsf), np.sum(inner * dK_dl), sn2 * np.trace(inner)])
        return lml, grad

    def optimize(
        self,
        bounds: dict[str, tuple[float, float]] | None = None,
        n_restarts: int = 3,
        seed: int = 0,
    ) -> GaussianProcess:
        """Fit ``sf``, ``l`` and ``sn2`` by maximising the log marginal likelihood.

        L-BFGS-B in log space with the analytic gradient, started from the current
        values and from ``n_restarts`` seeded random points inside the bounds.

        Parameters
        ----------
        bounds : dict, optional
            ``{"sf": (lo, hi), "l": (lo, hi), "sn2": (lo, hi)}``. Defaults scale with
            the data: ``l`` in ``[1e-4, 10] * extent^2``, ``sf`` and ``sn2`` relative to
            the output variance.
        n_restarts : int
            Number of extra random starts.
        seed : int
            Seed of the random starts.
        """
        self._require_fitted()
        extent2 = float(np.sum(np.ptp(self._X, axis=0) ** 2)) or 1.0
        yvar = float(np.var(self._Y)) or 1.0
        default_bounds = {
            "sf": (1e-3 * yvar, 1e3 * yvar),
            "l": (1e-4 * extent2, 10.0 * extent2),
            "sn2": (1e-8 * yvar, 10.0 * yvar),
        }
        if bounds:
            unknown = set(bounds) - set(default_bounds)
            if unknown:
                raise UserError(f"GaussianProcess.optimize: unknown bound(s) {sorted(unknown)}; use sf, l, sn2")
            default_bounds.update(bounds)
        log_bounds = [(math.log(lo), math.log(hi)) for lo, hi in (default_bounds[k] for k in ("sf", "l", "sn2"))]

        def objective(theta):
            lml, grad = self.log_marginal_likelihood(np.exp(theta), eval_gradient=True)
            if not np.isfinite(lml):
                return 1e25, np.zeros(3)
            return -lml, -grad

        current = np.clip(np.log([self.sf, self.l, self.sn2]), [b[0] for b in log_bounds], [b[1] for b in log_bounds])
        rng = np.random.default_rng(seed)
        starts = [current] + [np.array([rng.uniform(lo, hi) for lo, hi in log_bounds]) for _ in range(n_restarts)]
        best = None
        for theta0 in starts:
            res = sopt.minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=log_bounds)
            if best is None or res.fun < best.fun:
                best = res
        self._sf, self._l, self._sn2 = (float(v) for v in np.exp(best.x))
        self._factorise()
        return self

    def __repr__(self) -> str:
        return f"GaussianProcess(sf={self.sf:g}, l={self.l:g}, sn2={self.sn2:g}, M={self.n_points})"
