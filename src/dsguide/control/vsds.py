"""Variable Stiffness Dynamical Systems guidance (SPEC 5-8, eqs. 6 and 8-13)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import defaults
from ..ds.integrate import ds_attractor
from ..errors import UserError
from ..native import native_config, native_core, select_core
from .base import Command, Controller, check_mapping
from .mapping import WorkspaceMapping
from .params import Damping, StartActivation, TerminalBlend, Tunnel
from .path import reference_path
from .stiffness import StiffnessProfile, VarianceStiffness

__all__ = ["NEGLIGIBLE_LOG_WEIGHT", "VSDS", "stiffness_matrices"]

NEGLIGIBLE_LOG_WEIGHT = -46.0
"""A tick sums only the kernels within ``exp(-46) = 1.05e-20`` of the largest (log-space weights above
this). 10,000 of the others would add less than half an ulp to the sum of weights (>= 1), so the cut
changes no result beyond rounding; it spares the exponentials of the attractors more than ~9.6 kernel
widths away. The native tick makes the same cut (``kNegligibleLogWeight``)."""


def stiffness_matrices(directions: np.ndarray, k_along, k_perp) -> np.ndarray:
    """``K_i = Q_i diag(k_along, k_perp, ...) Q_i^T`` with ``Q_i``'s first column ``d_i`` (eq. 8).

    Written as ``k_perp I + (k_along - k_perp) d d^T`` (the perpendicular stiffness is
    isotropic), which needs no explicit basis in 3-D.

    Parameters
    ----------
    directions : ndarray, shape (N, n)
        Unit directions ``d_i``.
    k_along, k_perp : float or ndarray, shape (N,)
        [N/m].

    Returns
    -------
    ndarray, shape (N, n, n)
    """
    N, n = directions.shape
    k_along = np.broadcast_to(np.asarray(k_along, dtype=float), (N,))
    k_perp = np.broadcast_to(np.asarray(k_perp, dtype=float), (N,))
    outer = directions[:, :, None] * directions[:, None, :]
    return k_perp[:, None, None] * np.eye(n) + (k_along - k_perp)[:, None, None] * outer


class VSDS(Controller):
    """VSDS guidance along the integral curve of a first-order DS (SPEC 5-8).

    Built from a DS in the remote frame and the remote-to-master mapping, whose
    ``x_r0`` is the start of the reference path. The reference path is the DS's
    integral curve from ``x_r0``, resampled into ``N`` equal segments of about
    ``spacing`` (SPEC 5); segment ``i`` contributes a spring toward its end point
    ``x_i`` with stiffness ``K_i`` (eq. 8; along the chord ``k_along``, across it
    ``k_perp_i`` from the stiffness profile and the GP variance at ``x_i``, eqs. 11-12),
    blended by normalised Gaussian kernels centred at the segment midpoints (eq. 9).
    The force on the master is (eq. 10)::

        u_c = alpha(x) sum_i w_i(x) K_i (x_i - x) - D xdot

    with the start activation ``alpha`` and the damping ``D`` of SPEC 6, saturated to
    ``max_force``. Guidance is active inside the tunnel ``omega_max >= omega_th``
    (eq. 13, SPEC 8); on leaving it the controller switches to gravity compensation
    (zero force) and stays off until :meth:`reset`. See ``docs/algorithms.md``.

    Everything is computed in the remote frame when the controller is built and
    mapped to the master with the mapping (eq. 6: positions and widths scale by
    ``beta``; stiffness values are master-side N/m and are not rescaled). The mapping
    owns the frame: :meth:`reset` may move the master anchor ``x_m0`` but a trial run
    with another ``beta`` or another robot start is refused (:func:`~dsguide.teleop.run_trial`).

    Parameters
    ----------
    ds : callable
        First-order DS in the remote frame (:class:`~dsguide.ModulatedDS`,
        :class:`~dsguide.LinearDS` or any callable with an ``attractor``).
    mapping : WorkspaceMapping
        Remote-to-master mapping; ``mapping.x_r0`` is the path's start [m] (use
        ``WorkspaceMapping.identity(x_r0)`` for master = remote, or ``scene.mapping(x_r0)``).
    profile : StiffnessProfile, optional
        ``k_along`` and ``k_perp(s2)`` (default :class:`VarianceStiffness`).
    variance : callable, optional
        GP variance ``s2(x)`` in the remote frame; default ``ds.variance`` when the DS
        has one, else zero (maximal stiffness everywhere).
    spacing : float
        ``dl``, remote frame [m].
    width_scale : float
        ``s_eps``: kernel widths ``eps_i = s_eps |x_i - x_{i-1}|``.
    activation : StartActivation
        The start activation ``alpha``.
    damping : Damping
        Along / perpendicular to the stiffness force [N s/m], isotropic below ``blend_force``.
    tunnel : Tunnel
        Eq. 13; ``Tunnel(enabled=False)`` attracts everywhere (user-study mode).
    terminal : TerminalBlend
        dsguide's blend into the last spring so that ``x*`` is the rest point;
        ``TerminalBlend(enabled=False)`` gives eq. 10 exactly.
    max_force : float
        Saturation [N].
    goal_radius : float, optional
        Attractors this close to the DS's attractor get the maximal stiffness and are
        left out of the tunnel's mean variance; default ``ds.r_goal`` or
        :data:`~dsguide.defaults.GOAL_RADIUS`.
    path_dt : float
        Step of the RK4 path integration [s].
    native : bool, optional
        Tick in the native core (default: when the native backend is active, see
        :func:`dsguide.backend`); ``False`` runs the Python reference implementation.

    Attributes
    ----------
    attractors, centers : ndarray, shape (N, n)
        Local attractors ``x_1..x_N`` and kernel centres, master frame [m].
    widths : ndarray, shape (N,)
        Kernel widths ``eps_i``, master frame [m].
    stiffness_matrices : ndarray, shape (N, n, n)
        ``K_i`` [N/m].
    variances : ndarray, shape (N,)
        GP variance at each attractor.
    k_perp : ndarray, shape (N,)
        Perpendicular stiffness of each attractor [N/m].
    threshold : float
        Tunnel threshold ``omega_th``.
    path_remote : ndarray, shape (N + 1, n)
        The resampled path ``x_0..x_N`` in the remote frame; ``curve_remote`` is the dense one.
    spring_term, damping_term : ndarray, shape (n,)
        The last tick's stiffness term ``alpha sum_i w_i K_i (x_i - x)`` and damping
        ``-D xdot`` [N] (before saturation; zero outside the tunnel). Read-only views.
    """

    mapping: WorkspaceMapping
    NATIVE_COPIES = Controller.NATIVE_COPIES | {
        "ds", "profile", "variance_fn", "spacing", "width_scale", "activation", "damping", "tunnel", "terminal", "goal_radius",
        "path_dt", "path_remote", "curve_remote", "length_remote", "variances", "k_perp", "in_goal_region", "directions",
        "stiffness_matrices", "mean_variance", "attractors", "centers", "widths", "start", "goal", "threshold",
        "_ds_attractor", "_attractors_r", "_centers_r", "_widths_r", "_threshold", "_neg_half_inv_w2", "_start_radius",
        "_start_floor", "_asin", "_G", "_start_list", "_goal_list", "_terminal_K", "_terminal_on", "_neg_half_inv_t2",
        "_damping", "_blend_force", "_tunnel_on",
    }  # fmt: skip
    """What the native tick is built from: set by the constructor, :meth:`regenerate` and :meth:`reset` only."""

    def __init__(
        self,
        ds: Callable,
        mapping: WorkspaceMapping,
        *,
        profile: StiffnessProfile | None = None,
        variance: Callable | None = None,
        spacing: float = defaults.PATH_SPACING,
        width_scale: float = defaults.KERNEL_WIDTH_SCALE,
        activation: StartActivation = StartActivation(),
        damping: Damping = Damping(*defaults.VSDS_DAMPING),
        tunnel: Tunnel = Tunnel(),
        terminal: TerminalBlend = TerminalBlend(),
        max_force: float = defaults.MAX_FORCE,
        goal_radius: float | None = None,
        path_dt: float = defaults.PATH_DT,
        native: bool | None = None,
    ):
        check_mapping("VSDS", mapping)
        attractor = ds_attractor(ds, None, "VSDS")
        if mapping.x_r0.shape != np.shape(attractor):
            raise UserError(f"VSDS: the mapping is {mapping.dim}-D, the DS is {np.size(attractor)}-D")
        super().__init__(mapping.dim, max_force)
        for name, value in (("spacing", spacing), ("width_scale", width_scale), ("path_dt", path_dt)):
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise UserError(f"VSDS: {name} must be positive, got {value!r}")
        checks: tuple[tuple[str, object, type], ...] = (
            ("activation", activation, StartActivation),
            ("damping", damping, Damping),
            ("tunnel", tunnel, Tunnel),
            ("terminal", terminal, TerminalBlend),
        )
        for name, obj, kind in checks:
            if not isinstance(obj, kind):
                raise TypeError(f"VSDS: {name} must be a {kind.__name__}, got {obj!r}")
        self.ds = ds
        self._ds_attractor = attractor
        self.mapping = mapping
        self.profile = profile if profile is not None else VarianceStiffness()
        if not isinstance(self.profile, StiffnessProfile):
            raise TypeError(f"VSDS: profile must be a stiffness profile (VarianceStiffness, ConstantStiffness), got {profile!r}")
        self.variance_fn = variance if variance is not None else getattr(ds, "variance", None)
        self.spacing = float(spacing)
        self.width_scale = float(width_scale)
        self.activation = activation
        self.damping = damping
        self.tunnel = tunnel
        self.terminal = terminal
        self.goal_radius = float(goal_radius if goal_radius is not None else getattr(ds, "r_goal", defaults.GOAL_RADIUS))
        self.path_dt = float(path_dt)
        self._core = select_core(native, self.dim, "VSDS")
        self._spring = np.zeros(self.dim)  # alpha * sum w_i K_i (x_i - x), last tick
        self._damp = np.zeros(self.dim)  # -D xdot, last tick
        self.spring_term = self._spring.view()
        self.spring_term.flags.writeable = False
        self.damping_term = self._damp.view()
        self.damping_term.flags.writeable = False
        self._native_outputs = (self._spring, self._damp)
        self.regenerate()

    @property
    def x_r0(self) -> np.ndarray:
        """Start of the reference path, remote frame [m] (``mapping.x_r0``)."""
        return self.mapping.x_r0

    @property
    def threshold(self) -> float:
        """Tunnel threshold ``omega_th`` (SPEC 8), from the tunnel and the mean variance at :meth:`regenerate`.

        Read-only, like every array the tick uses (``centers``, ``attractors``, ...): what the native
        tick copies cannot be changed behind its back. Change the :class:`Tunnel` and build a new VSDS.
        """
        return self._threshold

    @property
    def tunnel_enabled(self) -> bool:
        return self.tunnel.enabled

    @property
    def k_along(self) -> float:
        """Stiffness along the path [N/m] (the profile's)."""
        return self.profile.k_along

    # ------------------------------------------------------------------ building
    def regenerate(self, x_r0=None) -> VSDS:
        """Rebuild the path from a new start, or from the same start after the DS changed.

        Keeps the current master anchor; call :meth:`reset` to start a trial. With :meth:`reset`, the
        only way a change reaches the native tick (``NATIVE_COPIES`` are read-only otherwise).
        """
        with self._rebuilding_twin():
            return self._regenerate(x_r0)

    def _regenerate(self, x_r0) -> VSDS:
        if x_r0 is not None:
            x_r0 = np.asarray(x_r0, dtype=float)
            if x_r0.shape != (self.dim,) or not np.isfinite(x_r0).all():
                raise UserError(f"VSDS.regenerate: x_r0 must be a finite vector of shape ({self.dim},)")
            self.mapping = self.mapping.anchored(x_r0=x_r0)
        points, curve = reference_path(self.ds, self.x_r0, spacing=self.spacing, dt=self.path_dt)
        self.path_remote, self.curve_remote = points, curve
        chords = np.diff(points, axis=0)
        lengths = np.linalg.norm(chords, axis=1)
        lengths = np.where(lengths > 0, lengths, self.spacing)  # a start at the attractor: one degenerate segment
        directions = np.where(lengths[:, None] > 0, chords / lengths[:, None], 0.0)
        directions[np.linalg.norm(directions, axis=1) == 0, 0] = 1.0
        self._attractors_r = points[1:]
        self._centers_r = 0.5 * (points[:-1] + points[1:])
        self._widths_r = self.width_scale * lengths
        self.length_remote = float(np.sum(np.linalg.norm(chords, axis=1)))
        N = self._attractors_r.shape[0]
        if self.variance_fn is None:
            variances = np.zeros(N)
        else:
            variances = np.asarray(self.variance_fn(self._attractors_r), dtype=float).reshape(N)
        in_goal = np.linalg.norm(self._attractors_r - self._ds_attractor, axis=1) < self.goal_radius
        k_perp = np.asarray(self.profile(variances), dtype=float).reshape(N)
        k_perp = np.where(in_goal, self.profile.maximum, k_perp)
        self.variances = variances
        self.k_perp = k_perp
        self.in_goal_region = in_goal
        self.directions = directions
        self.stiffness_matrices = stiffness_matrices(directions, self.k_along, k_perp)
        s2_mean = float(variances[~in_goal].mean()) if (~in_goal).any() else 0.0
        self.mean_variance = s2_mean
        self._threshold = float(self.tunnel.threshold(s2_mean))
        self._map(self.mapping.x_m0)
        return self

    def _map(self, x_m0) -> None:
        """Map the remote-frame arrays to the master (eq. 6) and prepare the tick's arrays."""
        self.mapping = self.mapping.anchored(x_m0=x_m0)
        m = self.mapping
        n = self.dim
        self.attractors = m.to_master(self._attractors_r)
        self.centers = m.to_master(self._centers_r)
        self.widths = m.beta * self._widths_r
        self.start = m.to_master(self.x_r0)
        self._neg_half_inv_w2 = -0.5 / self.widths**2
        self._start_radius = self.activation.fraction * m.beta * self.length_remote
        self._start_floor = self.activation.floor
        self._asin = math.asin(1.0 - self._start_floor)
        # one matrix-vector product gives sum w_i K_i x_i, sum w_i K_i and sum w_i k_perp_i
        B = np.einsum("ijk,ik->ij", self.stiffness_matrices, self.attractors)
        ones = np.ones((self.n_attractors, 1))
        self._G = np.ascontiguousarray(np.hstack([B, self.stiffness_matrices.reshape(-1, n * n), self.k_perp[:, None], ones]))
        self._start_list = self.start.tolist()
        self.goal = m.to_master(self._ds_attractor)
        self._goal_list = self.goal.tolist()
        self._terminal_K = self.stiffness_matrices[-1].tolist()
        self._terminal_on = self.terminal.enabled
        self._neg_half_inv_t2 = -0.5 / (self.terminal.width_scale * self.widths[-1]) ** 2 if self._terminal_on else 0.0
        self._damping = (self.damping.along, self.damping.perp)
        self._blend_force = self.damping.blend_force
        self._tunnel_on = self.tunnel.enabled
        self._latched_off = False
        self._build_native()

    def _build_native(self) -> None:
        """Configure the native tick from the prepared arrays (nothing is computed per tick but the tick)."""
        if self._core is not None:
            config = native_config(
                "VSDSConfig",
                centers=np.ascontiguousarray(self.centers),
                neg_half_inv_w2=np.ascontiguousarray(self._neg_half_inv_w2),
                G=self._G,
                start=np.ascontiguousarray(self.start),
                start_radius=self._start_radius,
                start_floor=self._start_floor,
                asin_term=self._asin,
                goal=np.ascontiguousarray(self.goal),
                terminal_K=np.ascontiguousarray(self.stiffness_matrices[-1]),
                neg_half_inv_t2=self._neg_half_inv_t2,
                terminal_on=self._terminal_on,
                d_along=self._damping[0],
                d_perp=self._damping[1],
                blend_force=self._blend_force,
                tunnel_on=self._tunnel_on,
                threshold=self._threshold,
                max_force=self.max_force,
            )
            self._native_config = config  # what the twin copied, by name (inspectable)
            self._native = self._core.VSDSCore(config)

    def _reset(self, x_m0, t0) -> None:
        self._map(x_m0)

    # ------------------------------------------------------------------ evaluation
    @property
    def n_attractors(self) -> int:
        return self.attractors.shape[0]

    def __getstate__(self) -> dict:
        """As :meth:`Controller.__getstate__`, keeping the tunnel latch of the native tick."""
        state = super().__getstate__()
        if self._native is not None:
            state["_latched_off"] = bool(self._native.latched)
        return state

    def _restore_native(self) -> None:
        self._core = native_core()
        self._build_native()
        if self._native is not None:
            self._native.latched = self._latched_off

    @property
    def active(self) -> bool:
        """False once the operator has left the tunnel (until :meth:`reset`)."""
        return not (self._native.latched if self._native is not None else self._latched_off)

    @property
    def native(self) -> bool:
        """Whether the tick runs in the native core."""
        return self._native is not None

    def closeness(self, x) -> np.ndarray:
        """``omega_max(x) = max_i omega_i(x)`` (unnormalised kernels, SPEC 8) for master positions ``(k, n)`` or ``(n,)``."""
        X = np.atleast_2d(np.asarray(x, dtype=float))
        d2 = ((X[:, None, :] - self.centers[None]) ** 2).sum(-1)
        out = np.exp((d2 * self._neg_half_inv_w2).max(axis=1))
        return out[0] if np.ndim(x) == 1 else out

    def _compute(self, t, x, v, cmd: Command) -> None:
        # vectorised over attractors: kernels, then one product with [K_i x_i | K_i | k_perp_i | 1]
        d = self.centers - x
        logk = np.einsum("ij,ij->i", d, d)
        logk *= self._neg_half_inv_w2
        m = float(logk.max())
        cmd.closeness = math.exp(m)
        if self._latched_off or (self._tunnel_on and cmd.closeness < self._threshold):
            self._latched_off = True  # gravity compensation until reset (SPEC 8)
            cmd.force[:] = 0.0
            self._spring[:] = 0.0
            self._damp[:] = 0.0
            cmd.active, cmd.k_perp = False, 0.0
            return
        logk -= m  # log-space normalisation: no 0/0 far from the path
        logk[logk < NEGLIGIBLE_LOG_WEIGHT] = -math.inf  # the native tick skips them: the same sums
        g = (np.exp(logk, out=logk) @ self._G).tolist()
        # the rest is n-vector arithmetic: Python floats are cheaper than numpy calls here
        n = self.dim
        inv = 1.0 / g[-1]
        xs, vs, x0 = x.tolist(), v.tolist(), self._start_list
        spring = [(g[j] - sum(g[n + j * n + k] * xs[k] for k in range(n))) * inv for j in range(n)]
        if self._terminal_on:
            eg = [self._goal_list[j] - xs[j] for j in range(n)]
            b = math.exp(self._neg_half_inv_t2 * sum(e * e for e in eg))
            if b > 1e-12:
                K = self._terminal_K
                spring = [(1.0 - b) * spring[j] + b * sum(K[j][k] * eg[k] for k in range(n)) for j in range(n)]
        dist = math.sqrt(sum((xs[j] - x0[j]) ** 2 for j in range(n)))
        if dist < self._start_radius:
            a = self._start_floor + math.sin(self._asin * dist / self._start_radius)
            spring = [a * s for s in spring]
        # damping: d_along along the stiffness force, d_perp across; isotropic as the force vanishes
        d_along, d_perp = self._damping
        fs2 = sum(s * s for s in spring)
        coef = 0.0
        if fs2 > 0.0:
            blend = min(1.0, math.sqrt(fs2) / self._blend_force)
            coef = blend * (d_along - d_perp) * sum(s * u for s, u in zip(spring, vs, strict=True)) / fs2
        damp = [-d_perp * u - coef * s for s, u in zip(spring, vs, strict=True)]
        self._spring[:] = spring
        self._damp[:] = damp
        cmd.force[:] = [s + q for s, q in zip(spring, damp, strict=True)]
        cmd.active, cmd.k_perp = True, g[-2] * inv

    def spring_force(self, x) -> np.ndarray:
        """The stiffness term ``alpha(x) sum_i w_i K_i (x_i - x)`` for master positions ``(k, n)`` (eq. 10 without damping).

        With the terminal blend when it is on. A batch reference (used by plots and
        tests): ignores the tunnel.
        """
        X = np.atleast_2d(np.asarray(x, dtype=float))
        logk = ((X[:, None, :] - self.centers[None]) ** 2).sum(-1) * self._neg_half_inv_w2
        logk -= logk.max(axis=1, keepdims=True)
        W = np.exp(logk)
        W /= W.sum(axis=1, keepdims=True)
        F = np.einsum("ki,ijl,kil->kj", W, self.stiffness_matrices, self.attractors[None] - X[:, None, :])
        if self._terminal_on:
            eg = self.goal - X
            b = np.exp(self._neg_half_inv_t2 * np.einsum("ij,ij->i", eg, eg))[:, None]
            F = (1.0 - b) * F + b * (eg @ self.stiffness_matrices[-1].T)
        dist = np.linalg.norm(X - self.start, axis=1)
        ramp = self._start_floor + np.sin(self._asin * np.minimum(dist / self._start_radius, 1.0))
        alpha = np.where(dist < self._start_radius, ramp, 1.0)
        F *= alpha[:, None]
        return F[0] if np.ndim(x) == 1 else F

    def __repr__(self) -> str:
        return (
            f"VSDS(N={self.n_attractors}, dim={self.dim}, threshold={self.threshold:.3f}, "
            f"tunnel={self.tunnel.enabled}, profile={self.profile!r})"
        )
