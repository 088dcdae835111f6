"""Locally modulated DS (LMDS) reshaped by Gaussian-process regression (SPEC 3, eqs. 2-5)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

from .. import defaults
from ..demos import Demonstration
from ..errors import UserError
from ..gp import GaussianProcess
from ..native import SNAPSHOT, backend, native_config, native_core
from .integrate import ds_attractor, point_function
from .linear import LinearDS, as_points
from .rotations import rotate, rotation_dim, rotation_targets

__all__ = ["NATIVE_KERNEL_EPS", "ModulatedDS", "truncate_weights"]

NATIVE_KERNEL_EPS = 1e-16
"""The native query skips training points whose kernel value is below this share of ``sf``."""


def truncate_weights(W: np.ndarray, cut: float = defaults.WEIGHT_CUT, ramp: float = defaults.WEIGHT_RAMP) -> np.ndarray:
    """Truncate GP weights for exact locality (SPEC 3, reference implementation).

    ``|w| < cut`` -> 0; ``cut <= |w| < cut + ramp`` -> ``w * (1 - cos(pi (|w| - cut) / ramp)) / 2``
    (a smooth half-sine ramp from 0 to ``w``); larger weights are kept. Any shape.
    """
    t = np.abs(W)
    t -= cut
    t *= 1.0 / ramp
    np.maximum(t, 0.0, out=t)  # np.clip's wrapper costs more than two ufunc calls
    np.minimum(t, 1.0, out=t)
    # 0.5 - 0.5 cos(pi t) is exactly 0 at t = 0 and exactly 1 at t = 1 in floating point
    t *= np.pi
    np.cos(t, out=t)
    t *= -0.5
    t += 0.5
    t *= W
    return t


class ModulatedDS:
    """A base DS reshaped by a learned modulation ``f_r(x) = (1 + kappa(x)) R(x) f_o(x)`` (eqs. 2-4).

    Build it with :meth:`fit`. Training targets per demonstration point ``(x, v)`` with
    ``f = f_o(x)``: the speed scaling ``kappa = |v|/|f| - 1`` and the rotation taking
    ``f`` to ``v`` (a signed angle in 2-D, a rotation vector in 3-D), each regressed by
    one GP output sharing inputs and kernel (eq. 5).

    Prediction (SPEC 3): GP weights ``w = (K + sn2 I)^-1 k(x)`` are truncated
    (:func:`truncate_weights`), so that far from the data the modulation is *exactly*
    the identity; ``1 + kappa`` is clamped to ``[speed_scale_min, speed_scale_max]``
    (never zero: no spurious attractor); the output speed is capped at ``max_speed``
    everywhere, also where the modulation is inactive (there ``f_r = f_o`` capped).

    Parameters
    ----------
    base : LinearDS or callable
        The original dynamics ``f_o``, batch-capable (``(k, n) -> (k, n)``). Must have an
        ``attractor`` attribute or one must be given.
    gp : GaussianProcess
        The (unfitted or fitted) regressor; its hyperparameters are used.
    attractor : array_like, shape (n,), optional
        The global attractor (default: ``base.attractor``).
    r_goal : float
        Training points closer than this to the attractor are dropped [m] (SPEC 2).
    max_speed : float, optional
        Output speed cap [m/s]; default ``base.max_speed`` (or :data:`defaults.MAX_SPEED`).
    speed_scale_min, speed_scale_max : float
        Clamps of ``1 + kappa``.
    weight_cut, weight_ramp : float
        Truncation of the GP weights (locality).
    min_speed : float
        Points with ``|f_o|`` or ``|v|`` below this [m/s] are skipped (no direction).
    angle_encoding : {"angle", "unit"}
        2-D rotation targets. ``"angle"`` (SPEC 3): the signed angle ``phi`` is regressed.
        ``"unit"`` (a dsguide option): ``(cos phi - 1, sin phi)`` is regressed and the angle
        recovered with ``atan2``; averaging across the +-pi wrap then stays correct (a
        plain angle average of pi - e and -pi + e is ~0, the opposite direction). Zero
        targets are still the identity, so locality is unchanged.
    """

    NATIVE_POLICY = SNAPSHOT
    NATIVE_COPIES = ("base", "gp", "attractor", "weight_cut", "weight_ramp", "speed_scale_min", "speed_scale_max", "max_speed",
                     "_precision", "_cap_base", "_linear_r2", "_unit")  # fmt: skip
    """What :meth:`native_twin` copies: a snapshot of the model (build it again after :meth:`add`/:meth:`remove`)."""

    def __init__(
        self,
        base: Callable,
        gp: GaussianProcess | None = None,
        *,
        attractor=None,
        r_goal: float = defaults.GOAL_RADIUS,
        max_speed: float | None = None,
        speed_scale_min: float = defaults.SPEED_SCALE_MIN,
        speed_scale_max: float = defaults.SPEED_SCALE_MAX,
        weight_cut: float = defaults.WEIGHT_CUT,
        weight_ramp: float = defaults.WEIGHT_RAMP,
        min_speed: float = defaults.MIN_TARGET_SPEED,
        angle_encoding: str = "angle",
    ):
        self.attractor = ds_attractor(base, attractor, "ModulatedDS")
        self.dim = self.attractor.size
        self._n_rot = rotation_dim(self.dim)
        if angle_encoding not in ("angle", "unit"):
            raise UserError(f"ModulatedDS: angle_encoding must be 'angle' or 'unit', got {angle_encoding!r}")
        if angle_encoding == "unit" and self.dim != 2:
            raise UserError("ModulatedDS: angle_encoding='unit' is for 2-D tasks (3-D uses rotation vectors)")
        self.angle_encoding = angle_encoding
        self._unit = angle_encoding == "unit"
        if self._unit:
            self._n_rot = 2
        if not callable(base):
            raise TypeError("ModulatedDS: base must be callable (x -> xdot)")
        self.base = base
        self.gp = gp if gp is not None else GaussianProcess()
        if not 0 < speed_scale_min <= 1 <= speed_scale_max:
            raise UserError("ModulatedDS: need 0 < speed_scale_min <= 1 <= speed_scale_max")
        if max_speed is None:
            max_speed = getattr(base, "max_speed", defaults.MAX_SPEED)
        self.max_speed = math.inf if max_speed is None else float(max_speed)
        self.r_goal = float(r_goal)
        self.speed_scale_min = float(speed_scale_min)
        self.speed_scale_max = float(speed_scale_max)
        self.weight_cut = float(weight_cut)
        self.weight_ramp = float(weight_ramp)
        self.min_speed = float(min_speed)
        self._base_one = point_function(base)
        # the base's own cap already bounds f_o where the modulation is inactive: re-capping
        # at the same value could change the last bit, so only a tighter cap is applied there
        base_cap = getattr(base, "max_speed", None)
        self._cap_base = not (base_cap is not None and float(base_cap) <= self.max_speed)
        self._refresh()

    def _refresh(self) -> None:
        """Drop the caches of the evaluation path after the training data changed (O(1)).

        The precision matrix and the exact-linear radius cost O(M^3); they are rebuilt by
        :meth:`_prepare` (called by :attr:`straight_radius`, hence by every integration),
        not after every incremental update. Until then the one-point path solves with
        the Cholesky factor in O(M^2).
        """
        self._version = self.gp.version
        self._precision = None
        self._linear_r2 = 0.0
        self._outputs = self.gp.outputs if self.gp.n_points else None

    def __getstate__(self) -> dict:
        """Pickle without the O(M^2) caches (rebuilt on load): compact for worker processes."""
        state = self.__dict__.copy()
        for key in ("_precision", "_outputs", "_linear_r2", "_version"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._refresh()
        self._prepare()

    def _prepare(self) -> None:
        """Build the O(M^3) caches: precision matrix and the exact-linear radius."""
        if self.gp.version != self._version:
            self._refresh()
        if self._precision is None and self.gp.n_points:
            self._precision = self.gp.precision
            r = self._exact_radius()  # the region where the model provably equals the base DS
            self._linear_r2 = r * r

    # ------------------------------------------------------------------ learning
    @classmethod
    def fit(
        cls,
        demos: Demonstration | Iterable[Demonstration],
        base: Callable | None = None,
        *,
        gp: GaussianProcess | None = None,
        attractor=None,
        optimize: bool = False,
        **kwargs,
    ) -> ModulatedDS:
        """Learn the modulation from demonstrations.

        Parameters
        ----------
        demos : Demonstration or iterable of Demonstration
            Used as given (call :meth:`Demonstration.preprocess` first); velocities are
            estimated by finite differences when absent.
        base : callable, optional
            The original DS; default ``LinearDS(attractor)`` with SPEC 1 defaults.
        gp : GaussianProcess, optional
            Regressor with the hyperparameters to use (default: SPEC 4 values).
        attractor : array_like, optional
            Needed when ``base`` is not given and has no attractor; default: the mean
            of the demonstrations' last positions.
        optimize : bool
            Fit the GP hyperparameters by marginal likelihood (for data of other scales).
        **kwargs
            Further :class:`ModulatedDS` parameters (``r_goal``, clamps, ...).

        Raises
        ------
        ValueError
            If a demonstration has the wrong dimension, or no training point remains.
        """
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        if not demos:
            raise UserError("ModulatedDS.fit: no demonstrations given")
        for d in demos:
            if not isinstance(d, Demonstration):
                raise TypeError(f"ModulatedDS.fit: expected Demonstration objects, got {type(d).__name__}")
        if base is None:
            if attractor is None:
                attractor = np.mean([d.positions[-1] for d in demos], axis=0)
            base = LinearDS(attractor)
        model = cls(base, gp, attractor=attractor, **kwargs)
        for d in demos:
            if d.dim != model.dim:
                raise UserError(f"demonstration {d.name!r}: has dimension {d.dim}, the DS has dimension {model.dim}")
        X = np.concatenate([d.positions for d in demos])
        V = np.concatenate([d.velocity_estimate() for d in demos])
        Xt, Yt = model.training_targets(X, V)
        if Xt.shape[0] == 0:
            raise UserError(
                "ModulatedDS.fit: no training point remains after dropping points within "
                f"r_goal = {model.r_goal} m of the attractor and points without a direction"
            )
        model.gp.fit(Xt, Yt, optimize=optimize)
        model._prepare()
        return model

    def training_targets(self, X, V) -> tuple[np.ndarray, np.ndarray]:
        """Inputs and targets ``[rotation..., kappa]`` for position-velocity pairs.

        Points within ``r_goal`` of the attractor, and points where ``|f_o|`` or ``|v|``
        is below ``min_speed``, are dropped.

        Parameters
        ----------
        X, V : array_like, shape (k, n)

        Returns
        -------
        X_kept : ndarray, shape (m, n)
        targets : ndarray, shape (m, 2) in 2-D (phi, kappa), (m, 3) with ``angle_encoding="unit"``
            (cos phi - 1, sin phi, kappa), or (m, 4) in 3-D (rotvec, kappa)
        """
        X, _ = as_points(X, self.dim, "ModulatedDS")
        V, _ = as_points(V, self.dim, "ModulatedDS")
        if X.shape != V.shape:
            raise UserError(f"ModulatedDS: positions {X.shape} and velocities {V.shape} differ in shape")
        if not (np.isfinite(X).all() and np.isfinite(V).all()):
            raise UserError("ModulatedDS: positions and velocities must be finite")
        F = np.asarray(self.base(X), dtype=float).reshape(X.shape)
        sf, sv = np.linalg.norm(F, axis=1), np.linalg.norm(V, axis=1)
        keep = (np.linalg.norm(X - self.attractor, axis=1) >= self.r_goal) & (sf >= self.min_speed) & (sv >= self.min_speed)
        X, F, V, sf, sv = X[keep], F[keep], V[keep], sf[keep], sv[keep]
        targets = np.empty((X.shape[0], self._n_rot + 1))
        rot = rotation_targets(F, V)
        if self._unit:
            targets[:, 0], targets[:, 1] = np.cos(rot[:, 0]) - 1.0, np.sin(rot[:, 0])
        else:
            targets[:, : self._n_rot] = rot
        targets[:, -1] = sv / sf - 1.0
        return X, targets

    def add(self, X, V) -> ModulatedDS:
        """Add position-velocity pairs to the model (incremental learning, SPEC 9)."""
        Xt, Yt = self.training_targets(X, V)
        if Xt.shape[0]:
            self.gp.add(Xt, Yt)
            self._refresh()
        return self

    def remove(self, indices) -> ModulatedDS:
        """Remove training points by index into :attr:`X`."""
        self.gp.remove(indices)
        self._refresh()
        return self

    @property
    def X(self) -> np.ndarray:
        """Training inputs, shape (M, n) (empty when untrained)."""
        return self.gp.X if self.gp.n_points else np.empty((0, self.dim))

    @property
    def targets(self) -> np.ndarray:
        """Training targets ``[rotation..., kappa]``, shape (M, 2) or (M, 4)."""
        return self.gp.Y if self.gp.n_points else np.empty((0, self._n_rot + 1))

    @property
    def n_points(self) -> int:
        return self.gp.n_points

    # ------------------------------------------------------------------ evaluation
    def __call__(self, x) -> np.ndarray:
        """Velocity ``f_r(x)`` [m/s] (eq. 4); ``x`` of shape ``(n,)`` or ``(k, n)``."""
        X, single = as_points(x, self.dim, "ModulatedDS")
        if single:
            return self._one(X[0])
        return self._batch(X)

    def _base_capped(self, f: np.ndarray) -> np.ndarray:
        return self._capped(f) if self._cap_base else f

    def _capped(self, v: np.ndarray) -> np.ndarray:
        speed = math.sqrt(v @ v)
        if speed > self.max_speed:
            v *= self.max_speed / speed
        return v

    def _one(self, x: np.ndarray) -> np.ndarray:
        """One validated point, no checks."""
        f = self._base_one(x)
        gp = self.gp
        if gp.version != self._version:
            self._refresh()
        if gp.n_points == 0:
            return self._capped(f)
        e = x - self.attractor
        if e @ e < self._linear_r2:
            return self._base_capped(f)  # inside the proven linear region around the attractor
        P = self._precision
        w = P @ gp.kernel_vector(x) if P is not None else gp.weight_vector(x)
        if np.abs(w).max() < self.weight_cut:
            return self._base_capped(f)  # exactly the base DS (locality), with this model's speed cap
        w = truncate_weights(w, self.weight_cut, self.weight_ramp)
        params = w @ self._outputs
        scale = min(max(1.0 + params[-1], self.speed_scale_min), self.speed_scale_max)
        if self.dim == 2:
            phi = math.atan2(params[1], 1.0 + params[0]) if self._unit else params[0]
            c, s = math.cos(phi), math.sin(phi)
            v = np.array([c * f[0] - s * f[1], s * f[0] + c * f[1]])
        else:
            v = rotate(f[None, :], params[None, :3])[0]
        v *= scale
        return self._capped(v)

    def _batch(self, X: np.ndarray) -> np.ndarray:
        out = np.array(self.base(X), dtype=float).reshape(X.shape)
        active = np.zeros(X.shape[0], dtype=bool)
        if self.gp.n_points:
            params, active = self._modulation(X)
            if active.any():
                P = params[active]
                scale = np.clip(1.0 + P[:, -1], self.speed_scale_min, self.speed_scale_max)
                out[active] = rotate(out[active], self._rotation(P[:, :-1])) * scale[:, None]
        speed = np.linalg.norm(out, axis=1)
        over = speed > self.max_speed
        if not self._cap_base:
            over &= active
        out[over] *= (self.max_speed / speed[over])[:, None]
        return out

    def _rotation(self, P: np.ndarray) -> np.ndarray:
        """Regressed rotation outputs to rotation parameters: angles (k, 1) in 2-D, rotation vectors in 3-D."""
        return np.arctan2(P[:, 1], 1.0 + P[:, 0])[:, None] if self._unit else P

    def _modulation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        W = self.gp.weights(X)
        active = (np.abs(W) >= self.weight_cut).any(axis=1)
        params = np.zeros((X.shape[0], self._n_rot + 1))
        if active.any():
            params[active] = truncate_weights(W[active], self.weight_cut, self.weight_ramp) @ self.gp.outputs
        return params, active

    def modulation(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Predicted modulation parameters after truncation, before clamping.

        Returns
        -------
        rotation : ndarray, shape (k, 1) in 2-D (angle [rad]) or (k, 3) in 3-D (rotation vector)
        kappa : ndarray, shape (k,)
        """
        X, _ = as_points(x, self.dim, "ModulatedDS")
        if self.gp.n_points == 0:
            return np.zeros((X.shape[0], rotation_dim(self.dim))), np.zeros(X.shape[0])
        params, _ = self._modulation(X)
        return self._rotation(params[:, :-1]), params[:, -1]

    def variance(self, x):
        """GP predictive variance ``sigma^2(x)`` in ``[0, sf]`` (SPEC 4); float or shape (k,)."""
        X, single = as_points(x, self.dim, "ModulatedDS")
        if self.gp.n_points == 0:
            return self.gp.sf if single else np.full(X.shape[0], self.gp.sf)
        return self.gp.variance(X[0] if single else X)

    # ------------------------------------------------------------------ native core
    def native_twin(self, kernel_eps: float = NATIVE_KERNEL_EPS):
        """The model as a native one-point evaluator (``dsguide._core.LMDSCore``: ``velocity``, ``variance``).

        A snapshot of the current model (rebuild it after :meth:`add`/:meth:`remove`); tested equal to
        :meth:`__call__` and :meth:`variance`. Training points whose kernel value is below
        ``kernel_eps * sf`` are skipped by a query (their weights change the result by less than
        ``M kernel_eps sf max|P|``, ~3e-12 for the paper's values).

        Parameters
        ----------
        kernel_eps : float
            Relative kernel value below which a training point is not visited.

        Raises
        ------
        ImportError
            Without the native backend.
        TypeError
            When the base DS is not a :class:`LinearDS` (the core knows only that one).
        """
        core = native_core()
        if core is None:
            raise ImportError(f"ModulatedDS.native_twin: the native core is not available (backend: {backend()})")
        if not isinstance(self.base, LinearDS):
            raise TypeError(f"ModulatedDS.native_twin: the core knows LinearDS bases only, got {type(self.base).__name__}")
        if not (0.0 < kernel_eps < 1.0):
            raise UserError(f"ModulatedDS.native_twin: kernel_eps must lie in (0, 1), got {kernel_eps!r}")
        self._prepare()
        M = self.n_points
        X = np.ascontiguousarray(self.gp.X) if M else np.zeros((0, self.dim))
        P = np.ascontiguousarray(self._precision) if M else np.zeros((0, 0))
        Y = np.ascontiguousarray(self.gp.outputs) if M else np.zeros((0, self._n_rot + 1))
        config = native_config(
            "LMDSConfig",
            X=X,
            P=P,
            Y=Y,
            attractor=np.ascontiguousarray(self.attractor),
            neg_AT=np.ascontiguousarray(-self.base.A.T),
            base_cap=float(self.base.max_speed),
            sf=float(self.gp.sf),
            half_inv_l=0.5 / float(self.gp.l),
            cut=float(self.weight_cut),
            ramp=float(self.weight_ramp),
            scale_min=float(self.speed_scale_min),
            scale_max=float(self.speed_scale_max),
            max_speed=float(self.max_speed),
            cap_base=bool(self._cap_base),
            linear_r2=float(self._linear_r2),
            min_angle=defaults.MIN_ROTATION_ANGLE,
            unit=bool(self._unit),
            kernel_d2_cut=-2.0 * float(self.gp.l) * math.log(kernel_eps),
        )
        return core.LMDSCore(config)

    # ------------------------------------------------------------------ structure
    def _exact_radius(self) -> float:
        """Radius around the attractor inside which every truncated GP weight is zero [m].

        For ``|x - x*| <= r``, ``|w_i(x)| <= sum_j |P_ij| sf exp(-(d_j - r)^2 / (2 l))`` with
        ``P = (K + sn2 I)^-1`` and ``d_j = |X_j - x*|``; the radius is the largest ``r``
        keeping this bound below ``weight_cut`` (bisection, 50 halvings).
        """
        gp = self.gp
        P = np.abs(gp.precision)
        d = np.linalg.norm(gp.X - self.attractor, axis=1)

        def bound(r: float) -> float:
            gap = np.maximum(d - r, 0.0)
            return float(np.max(P @ (gp.sf * np.exp(-0.5 * gap * gap / gp.l))))

        lo, hi = 0.0, float(d.min())
        if bound(lo) >= self.weight_cut:
            return 0.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if bound(mid) < self.weight_cut else (lo, mid)
        return lo

    @property
    def straight_radius(self) -> float:
        """Radius around the attractor inside which the integral curves are straight [m].

        Inside it the model is provably exactly the base DS (:meth:`_exact_radius`); with
        an isotropic linear base its integral curves are then the straight segments to
        the attractor (SPEC 5, efficiency note). 0 when the base is not an isotropic
        :class:`LinearDS`; infinite without training data.
        """
        if not (isinstance(self.base, LinearDS) and self.base.isotropic):
            return 0.0
        if self.gp.n_points == 0:
            return math.inf
        self._prepare()
        return math.sqrt(self._linear_r2)

    def __repr__(self) -> str:
        return f"ModulatedDS(dim={self.dim}, M={self.n_points}, base={self.base!r}, gp={self.gp!r})"
