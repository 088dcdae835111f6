"""Variable Stiffness Dynamical Systems guidance (SPEC 5-8, eqs. 6 and 8-13)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import defaults
from .base import Command, Controller
from .mapping import WorkspaceMapping
from .path import reference_path
from .stiffness import ConstantStiffness, VarianceStiffness, tunnel_threshold

__all__ = ["VSDS", "stiffness_matrices"]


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

    Built from a DS and a start in the remote frame. The reference path is the DS's
    integral curve from the start, resampled into ``N`` equal segments of about
    ``spacing`` (SPEC 5); segment ``i`` contributes a spring toward its end point
    ``x_i`` with stiffness ``K_i`` (eq. 8; along the chord ``k_along``, across it
    ``k_perp_i`` from the stiffness profile and the GP variance at ``x_i``, eqs. 11-12),
    blended by normalised Gaussian kernels centred at the segment midpoints (eq. 9).
    The force on the master is (eq. 10)::

        u_c = alpha(x) sum_i w_i(x) K_i (x_i - x) - D xdot

    with the start activation ``alpha`` and the damping ``D`` of SPEC 6, saturated to
    ``max_force``. Guidance is active inside the tunnel ``omega_max >= omega_th``
    (eq. 13, SPEC 8); on leaving it the controller switches to gravity compensation
    (zero force) and stays off until :meth:`reset`.

    Everything is computed in the remote frame when the controller is built and
    mapped to the master at :meth:`reset` (eq. 6: positions and widths scale by
    ``beta``; stiffness values are master-side N/m and are not rescaled).

    Parameters
    ----------
    ds : callable
        First-order DS in the remote frame (:class:`~dsguide.ModulatedDS`,
        :class:`~dsguide.LinearDS` or any callable with an ``attractor``).
    x_r0 : array_like, shape (n,)
        Start of the reference path (the remote robot's initial position) [m].
    mapping : WorkspaceMapping, optional
        Remote-to-master mapping; default the identity (master = remote). Its
        ``x_m0`` is replaced by the position given to :meth:`reset`.
    stiffness : VarianceStiffness or ConstantStiffness, optional
        Profile of ``k_perp`` (default :class:`VarianceStiffness`).
    variance : callable, optional
        GP variance ``s2(x)`` in the remote frame; default ``ds.variance`` when the DS
        has one, else zero (maximal stiffness everywhere).
    k_along : float
        Stiffness along the path [N/m].
    spacing : float
        ``dl``, remote frame [m].
    width_scale : float
        ``s_eps``: kernel widths ``eps_i = s_eps |x_i - x_{i-1}|``.
    start_fraction, start_floor : float
        Start activation: ``alpha = b + sin(asin(1 - b) d / d_a)`` within
        ``d_a = start_fraction * L`` of the start, ``b = start_floor``.
    damping : (float, float)
        Damping along / perpendicular to the stiffness force [N s/m].
    max_force : float
        Saturation [N].
    tunnel : bool
        False disables the tunnel (user-study mode: attraction everywhere).
    tunnel_b1, tunnel_b2, tunnel_s2_low, tunnel_s2_high : float
        Eq. 13 parameters.
    terminal_blend : bool
        dsguide addition (not in the paper): blend the stiffness term into the last
        attractor's spring ``K_N (x* - x)`` with weight ``beta(x) = exp(-|x - x*|^2 / (2 (s_t eps_N)^2))``,
        so that ``x*`` is the rest point. Eq. 10 alone comes to rest where the springs of
        segments ``N`` and ``N - 1`` balance, about half a spacing before ``x*`` (about
        20 mm on the robot with the paper's values). ``False`` gives eq. 10 exactly.
    terminal_width_scale : float
        ``s_t``.
    goal_radius : float, optional
        Attractors this close to the DS's attractor get the maximal stiffness and are
        left out of the tunnel's mean variance; default ``ds.r_goal`` or
        :data:`~dsguide.defaults.GOAL_RADIUS`.
    path_dt : float
        Step of the RK4 path integration [s].

    Attributes
    ----------
    attractors, centers : ndarray, shape (N, n)
        Local attractors ``x_1..x_N`` and kernel centres, master frame [m].
    widths : ndarray, shape (N,)
        Kernel widths ``eps_i``, master frame [m].
    stiffness : ndarray, shape (N, n, n)
        ``K_i`` [N/m].
    variances : ndarray, shape (N,)
        GP variance at each attractor.
    k_perp : ndarray, shape (N,)
        Perpendicular stiffness of each attractor [N/m].
    threshold : float
        Tunnel threshold ``omega_th``.
    path_remote : ndarray, shape (N + 1, n)
        The resampled path ``x_0..x_N`` in the remote frame; ``curve_remote`` is the dense one.
    """

    def __init__(
        self,
        ds: Callable,
        x_r0,
        mapping: WorkspaceMapping | None = None,
        *,
        stiffness: VarianceStiffness | ConstantStiffness | None = None,
        variance: Callable | None = None,
        k_along: float = defaults.K_ALONG,
        spacing: float = defaults.PATH_SPACING,
        width_scale: float = defaults.KERNEL_WIDTH_SCALE,
        start_fraction: float = defaults.START_FRACTION,
        start_floor: float = defaults.START_FLOOR,
        damping: tuple[float, float] = defaults.VSDS_DAMPING,
        max_force: float = defaults.MAX_FORCE,
        tunnel: bool = True,
        tunnel_b1: float = defaults.TUNNEL_B1,
        tunnel_b2: float = defaults.TUNNEL_B2,
        tunnel_s2_low: float = defaults.TUNNEL_S2_LOW,
        tunnel_s2_high: float = defaults.TUNNEL_S2_HIGH,
        terminal_blend: bool = True,
        terminal_width_scale: float = defaults.TERMINAL_WIDTH_SCALE,
        goal_radius: float | None = None,
        path_dt: float = defaults.PATH_DT,
    ):
        x_r0 = np.asarray(x_r0, dtype=float)
        attractor = getattr(ds, "attractor", None)
        if attractor is None:
            raise ValueError("VSDS: the DS needs an 'attractor' attribute")
        if x_r0.shape != np.shape(attractor) or not np.isfinite(x_r0).all():
            raise ValueError(f"VSDS: x_r0 must be a finite vector of shape {np.shape(attractor)}, got {x_r0!r}")
        super().__init__(x_r0.size, max_force)
        for name, value in (
            ("k_along", k_along),
            ("spacing", spacing),
            ("width_scale", width_scale),
            ("start_fraction", start_fraction),
        ):
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"VSDS: {name} must be positive, got {value!r}")
        if not 0 <= start_floor <= 1:
            raise ValueError(f"VSDS: start_floor must lie in [0, 1], got {start_floor!r}")
        if len(damping) != 2 or min(damping) < 0:
            raise ValueError(f"VSDS: damping must be two non-negative values (along, perpendicular), got {damping!r}")
        self.ds = ds
        self.mapping = mapping if mapping is not None else WorkspaceMapping.identity(x_r0)
        if self.mapping.dim != self.dim:
            raise ValueError(f"VSDS: the mapping is {self.mapping.dim}-D, the DS is {self.dim}-D")
        self.profile = stiffness if stiffness is not None else VarianceStiffness()
        self.variance_fn = variance if variance is not None else getattr(ds, "variance", None)
        self.k_along = float(k_along)
        self.spacing = float(spacing)
        self.width_scale = float(width_scale)
        self.start_fraction = float(start_fraction)
        self.start_floor = float(start_floor)
        self.damping = (float(damping[0]), float(damping[1]))
        self._blend_force = defaults.DAMPING_BLEND_FORCE
        self.tunnel_enabled = bool(tunnel)
        self.terminal_blend = bool(terminal_blend)
        self.terminal_width_scale = float(terminal_width_scale)
        self._tunnel_params = (tunnel_b1, tunnel_b2, tunnel_s2_low, tunnel_s2_high)
        self.goal_radius = float(goal_radius if goal_radius is not None else getattr(ds, "r_goal", defaults.GOAL_RADIUS))
        self.path_dt = float(path_dt)
        self._spring = np.zeros(self.dim)  # alpha * sum w_i K_i (x_i - x), last tick
        self._damp = np.zeros(self.dim)  # -D xdot, last tick
        self.regenerate(x_r0)

    # ------------------------------------------------------------------ building
    def regenerate(self, x_r0=None) -> VSDS:
        """Rebuild the path from a new start, or from the same start after the DS changed.

        Keeps the current master anchor; call :meth:`reset` to start a trial.
        """
        if x_r0 is not None:
            x_r0 = np.asarray(x_r0, dtype=float)
            if x_r0.shape != (self.dim,) or not np.isfinite(x_r0).all():
                raise ValueError(f"VSDS.regenerate: x_r0 must be a finite vector of shape ({self.dim},)")
            self.x_r0 = x_r0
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
        in_goal = np.linalg.norm(self._attractors_r - np.asarray(self.ds.attractor, dtype=float), axis=1) < self.goal_radius
        k_perp = np.asarray(self.profile(variances), dtype=float).reshape(N)
        k_perp = np.where(in_goal, self.profile.maximum, k_perp)
        self.variances = variances
        self.k_perp = k_perp
        self.in_goal_region = in_goal
        self.directions = directions
        self.stiffness = stiffness_matrices(directions, self.k_along, k_perp)
        s2_mean = float(variances[~in_goal].mean()) if (~in_goal).any() else 0.0
        self.mean_variance = s2_mean
        self.threshold = tunnel_threshold(s2_mean, *self._tunnel_params)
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
        self._start_radius = self.start_fraction * m.beta * self.length_remote
        self._asin = math.asin(1.0 - self.start_floor)
        # one matrix-vector product gives sum w_i K_i x_i, sum w_i K_i and sum w_i k_perp_i
        B = np.einsum("ijk,ik->ij", self.stiffness, self.attractors)
        ones = np.ones((self.n_attractors, 1))
        self._G = np.ascontiguousarray(np.hstack([B, self.stiffness.reshape(-1, n * n), self.k_perp[:, None], ones]))
        self._start_list = self.start.tolist()
        self.goal = m.to_master(np.asarray(self.ds.attractor, dtype=float))
        self._goal_list = self.goal.tolist()
        self._terminal_K = self.stiffness[-1].tolist()
        self._neg_half_inv_t2 = -0.5 / (self.terminal_width_scale * self.widths[-1]) ** 2 if self.terminal_blend else 0.0
        self._latched_off = False

    def _reset(self, x_m0, t0) -> None:
        self._map(x_m0)

    # ------------------------------------------------------------------ evaluation
    @property
    def n_attractors(self) -> int:
        return self.attractors.shape[0]

    @property
    def active(self) -> bool:
        """False once the operator has left the tunnel (until :meth:`reset`)."""
        return not self._latched_off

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
        if self._latched_off or (self.tunnel_enabled and cmd.closeness < self.threshold):
            self._latched_off = True  # gravity compensation until reset (SPEC 8)
            cmd.force[:] = 0.0
            self._spring[:] = 0.0
            self._damp[:] = 0.0
            cmd.active, cmd.stiffness = False, 0.0
            return
        logk -= m  # log-space normalisation: no 0/0 far from the path
        g = (np.exp(logk, out=logk) @ self._G).tolist()
        # the rest is n-vector arithmetic: Python floats are cheaper than numpy calls here
        n = self.dim
        inv = 1.0 / g[-1]
        xs, vs, x0 = x.tolist(), v.tolist(), self._start_list
        spring = [(g[j] - sum(g[n + j * n + k] * xs[k] for k in range(n))) * inv for j in range(n)]
        if self.terminal_blend:
            eg = [self._goal_list[j] - xs[j] for j in range(n)]
            b = math.exp(self._neg_half_inv_t2 * sum(e * e for e in eg))
            if b > 1e-12:
                K = self._terminal_K
                spring = [(1.0 - b) * spring[j] + b * sum(K[j][k] * eg[k] for k in range(n)) for j in range(n)]
        dist = math.sqrt(sum((xs[j] - x0[j]) ** 2 for j in range(n)))
        if dist < self._start_radius:
            a = self.start_floor + math.sin(self._asin * dist / self._start_radius)
            spring = [a * s for s in spring]
        # damping: d_along along the stiffness force, d_perp across; isotropic as the force vanishes
        d_along, d_perp = self.damping
        fs2 = sum(s * s for s in spring)
        coef = 0.0
        if fs2 > 0.0:
            blend = min(1.0, math.sqrt(fs2) / self._blend_force)
            coef = blend * (d_along - d_perp) * sum(s * u for s, u in zip(spring, vs, strict=True)) / fs2
        damp = [-d_perp * u - coef * s for s, u in zip(spring, vs, strict=True)]
        self._spring[:] = spring
        self._damp[:] = damp
        cmd.force[:] = [s + q for s, q in zip(spring, damp, strict=True)]
        cmd.active, cmd.stiffness = True, g[-2] * inv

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
        F = np.einsum("ki,ijl,kil->kj", W, self.stiffness, self.attractors[None] - X[:, None, :])
        if self.terminal_blend:
            eg = self.goal - X
            b = np.exp(self._neg_half_inv_t2 * np.einsum("ij,ij->i", eg, eg))[:, None]
            F = (1.0 - b) * F + b * (eg @ self.stiffness[-1].T)
        dist = np.linalg.norm(X - self.start, axis=1)
        ramp = self.start_floor + np.sin(self._asin * np.minimum(dist / self._start_radius, 1.0))
        alpha = np.where(dist < self._start_radius, ramp, 1.0)
        F *= alpha[:, None]
        return F[0] if np.ndim(x) == 1 else F

    def __repr__(self) -> str:
        return (
            f"VSDS(N={self.n_attractors}, dim={self.dim}, threshold={self.threshold:.3f}, "
            f"tunnel={self.tunnel_enabled}, profile={self.profile!r})"
        )
