"""The master haptic device (eq. 7, SPEC 11): ``M xddot + C xdot = u_c + u_h``."""

from __future__ import annotations

import math

import numpy as np

from .. import defaults
from ..errors import UserError
from ..native import SNAPSHOT, native_core

__all__ = ["MasterDevice"]


class MasterDevice:
    """A gravity-compensated point-mass haptic device simulated at a fixed rate.

    Semi-implicit Euler (velocity first, then position: stable for the stiff VSDS
    springs at 500 Hz and above). The controller force is saturated to ``max_force``
    (the human's is not); at a workspace limit the position is held and the velocity
    component into the limit is zeroed. A non-finite force (NaN/inf from a faulty
    controller or operator model) is replaced by zero and counted in :attr:`faults`, so
    the state never becomes NaN.

    Parameters
    ----------
    dim : int
        Number of translational axes.
    mass : float
        Effective isotropic mass [kg] (Omega.3-like: 0.3).
    friction : float
        Viscous friction ``C`` [N s/m].
    max_force : float
        Saturation of the controller force [N].
    rate : float
        Simulation rate [Hz] (1 kHz default; 500 Hz works).
    center : array_like, shape (dim,), optional
        Centre of the workspace [m] (default the origin).
    workspace : array_like, shape (dim,), optional
        Extent per axis [m] (default :data:`~dsguide.defaults.DEVICE_WORKSPACE`); ``None``
        entries or ``inf`` mean unbounded.
    """

    NATIVE_POLICY = SNAPSHOT
    NATIVE_COPIES = ("dim", "mass", "friction", "max_force", "rate", "lower", "upper", "x", "v", "t")
    """What :meth:`native_twin` copies (at each loop or trial start)."""

    def __init__(
        self,
        dim: int = 2,
        *,
        mass: float = defaults.DEVICE_MASS,
        friction: float = defaults.DEVICE_FRICTION,
        max_force: float = defaults.MAX_FORCE,
        rate: float = defaults.CONTROL_RATE,
        center=None,
        workspace=None,
    ):
        for name, value in (("mass", mass), ("rate", rate), ("max_force", max_force)):
            if not (value > 0 and math.isfinite(value)):
                raise UserError(f"MasterDevice: {name} must be positive, got {value!r}")
        if friction < 0:
            raise UserError(f"MasterDevice: friction must be non-negative, got {friction!r}")
        self.dim = int(dim)
        self.mass, self.friction, self.max_force, self.rate = float(mass), float(friction), float(max_force), float(rate)
        self.dt = 1.0 / self.rate
        extent = np.asarray(defaults.DEVICE_WORKSPACE[: self.dim] if workspace is None else workspace, dtype=float)
        c = np.zeros(self.dim) if center is None else np.asarray(center, dtype=float)
        if extent.shape != (self.dim,) or c.shape != (self.dim,):
            raise UserError(f"MasterDevice: workspace and center must have {self.dim} entries")
        self.lower, self.upper = c - extent / 2, c + extent / 2
        self._lo, self._hi = self.lower.tolist(), self.upper.tolist()
        self._x = c.tolist()  # the state is kept as Python floats: cheaper than numpy for 2-3 axes
        self._v = [0.0] * self.dim
        self.t = 0.0
        self.faults = 0
        """Steps in which a non-finite force was replaced by zero."""

    @classmethod
    def for_scene(cls, scene, rate: float | None = None, dim: int | None = None) -> MasterDevice:
        """The scene's master (its ``[device]`` table), at ``rate`` [Hz] (default the scene's)."""
        d = scene.device
        return cls(
            dim or scene.dim,
            mass=d["mass"],
            friction=d["friction"],
            max_force=d["max_force"],
            rate=d["rate"] if rate is None else rate,
            workspace=d["workspace"],
        )

    @property
    def x_live(self) -> list[float]:
        """Position [m] as the device's own list, updated in place by :meth:`step` (a fast path: do not modify)."""
        return self._x

    @property
    def v_live(self) -> list[float]:
        """Velocity [m/s] as the device's own list, updated in place by :meth:`step` (do not modify)."""
        return self._v

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t, x, v)``: time [s], position [m] and velocity [m/s] (new arrays)."""
        return self.t, np.array(self._x), np.array(self._v)

    @property
    def x(self) -> np.ndarray:
        """Position [m], shape (dim,) (a new array)."""
        return np.array(self._x)

    @property
    def v(self) -> np.ndarray:
        """Velocity [m/s], shape (dim,) (a new array)."""
        return np.array(self._v)

    def reset(self, x0, v0=None, t0: float = 0.0) -> None:
        """Place the device at ``x0`` [m] (at rest unless ``v0`` is given)."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.dim,) or not np.isfinite(x0).all():
            raise UserError(f"MasterDevice.reset: x0 must be a finite vector of shape ({self.dim},), got {x0!r}")
        v0 = np.zeros(self.dim) if v0 is None else np.asarray(v0, dtype=float)
        if v0.shape != (self.dim,) or not np.isfinite(v0).all():
            raise UserError(f"MasterDevice.reset: v0 must be a finite vector of shape ({self.dim},), got {v0!r}")
        if not math.isfinite(t0):
            raise UserError(f"MasterDevice.reset: t0 must be finite, got {t0!r}")
        self._x[:] = x0.tolist()  # in place: x_live / v_live stay valid
        self._v[:] = v0.tolist()
        self.t = float(t0)

    def step(self, u_c, u_h=None) -> None:
        """Advance one step ``dt`` under the controller force ``u_c`` and the human force ``u_h`` [N].

        Forces may be arrays or sequences of floats.
        """
        fc = u_c.tolist() if isinstance(u_c, np.ndarray) else list(u_c)
        n2 = sum(f * f for f in fc)
        if not math.isfinite(n2):
            fc, n2 = [0.0] * self.dim, 0.0
            self.faults += 1
        if n2 > self.max_force * self.max_force:
            s = self.max_force / math.sqrt(n2)
            fc = [f * s for f in fc]
        if u_h is not None:
            fh = u_h.tolist() if isinstance(u_h, np.ndarray) else list(u_h)
            if not math.isfinite(sum(f * f for f in fh)):
                fh = [0.0] * self.dim
                self.faults += 1
            fc = [a + b for a, b in zip(fc, fh, strict=True)]
        k, c, dt = self.dt / self.mass, self.friction, self.dt
        x, v, lo, hi = self._x, self._v, self._lo, self._hi
        for j in range(self.dim):
            vj = v[j] + k * (fc[j] - c * v[j])
            xj = x[j] + dt * vj
            if xj < lo[j]:
                xj = lo[j]
                vj = max(vj, 0.0)
            elif xj > hi[j]:
                xj = hi[j]
                vj = min(vj, 0.0)
            v[j], x[j] = vj, xj
        self.t += dt

    def native_twin(self, rate: float | None = None):
        """The device's native twin (``dsguide._core.DeviceCore``) in its current state, or None on the Python backend.

        A :data:`~dsguide.native.SNAPSHOT`: the loop that takes it owns the state until it ends.

        Parameters
        ----------
        rate : float, optional
            Its step rate [Hz]; default the device's.
        """
        core = native_core()
        if core is None or self.dim > core.MAX_DIM:
            return None
        twin = core.DeviceCore(
            self.dim, self.mass, self.friction, self.max_force, float(rate or self.rate), self.lower.copy(), self.upper.copy()
        )
        twin.reset(self.x, self.v, self.t)
        return twin
