"""The master-side controller interface: reset once per trial, then one cheap tick per control cycle."""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from .. import defaults
from ..errors import UserError
from ..native import Twinned, select_core
from .mapping import WorkspaceMapping

__all__ = ["FAULT_INPUT", "FAULT_NONE", "FAULT_OUTPUT", "Command", "Controller", "FreeMode"]

FAULT_NONE = 0
"""No fault."""
FAULT_INPUT = 1
"""The tick's time, position or velocity was NaN/inf: the force is zero."""
FAULT_OUTPUT = 2
"""The computed force was NaN/inf (should not happen): the force is zero."""


@dataclass
class Command:
    """What a controller tick returns: the force and what a log or a plot wants.

    Attributes
    ----------
    force : ndarray, shape (n,)
        Force on the master device [N], finite and within the force limit.
    active : bool
        Whether guidance is applied (False in free mode and outside the VSDS tunnel).
    closeness : float
        VSDS: ``omega_max`` (eq. 13, unnormalised kernels) in ``[0, 1]``; 0 for other controllers.
    k_perp : float
        Perpendicular stiffness in use [N/m] (weighted over the VSDS attractors); 0 if none.
    fault : int
        :data:`FAULT_NONE`, :data:`FAULT_INPUT` or :data:`FAULT_OUTPUT`.
    saturated : bool
        The force was scaled down to the limit.
    tank : float
        Energy-tank level [J]; NaN without a tank.
    """

    force: np.ndarray
    active: bool = True
    closeness: float = 0.0
    k_perp: float = 0.0
    fault: int = FAULT_NONE
    saturated: bool = False
    tank: float = math.nan

    def copy(self) -> Command:
        """An independent copy (a controller reuses its command object between ticks)."""
        return Command(self.force.copy(), self.active, self.closeness, self.k_perp, self.fault, self.saturated, self.tank)


class Controller(Twinned):
    """Base class of master-side guidance controllers.

    Use: :meth:`reset` at the trial's start with the master's initial position, then
    :meth:`tick` once per control cycle. ``tick`` validates its input (a non-finite
    time, position or velocity gives zero force and a fault), calls the subclass's
    ``_compute`` and saturates the force to ``max_force``. The returned
    :class:`Command` is the controller's own object, updated in place every tick:
    :meth:`Command.copy` it to keep it.

    Every controller that guides along a model is built the same way,
    ``Controller(ds, mapping, **parameters)``: the mapping (eq. 6) owns the frames, and
    its ``x_r0`` is the robot's start. :attr:`mapping` is ``None`` for controllers that
    need no frame (free mode). The table of controllers is in ``docs/guidance.md``.

    What a controller's native tick copies (``NATIVE_COPIES``) is fixed when it is built
    (:data:`dsguide.native.FROZEN`): an assignment raises ``AttributeError``, the arrays are
    read-only, and only :meth:`reset` re-anchors them (and the tick) in the new frame.

    Parameters
    ----------
    dim : int
        Task dimension.
    max_force : float
        Force saturation [N] (SPEC 6: Omega.3, 12 N).
    """

    mapping: WorkspaceMapping | None = None
    """The controller's :class:`~dsguide.control.WorkspaceMapping` (``None``: frame-free)."""
    _native: Any = None  # the configured native tick (dsguide._core), when the subclass has one
    _core: Any = None  # the native module the subclass builds its tick with
    _native_outputs: tuple = ()  # arrays the native tick fills besides the force
    NATIVE_COPIES = frozenset({"dim", "mapping", "max_force", "_max_force", "_max_force2"})

    def __init__(self, dim: int, max_force: float = defaults.MAX_FORCE):
        if not (max_force > 0 and math.isfinite(max_force)):
            raise UserError(f"{type(self).__name__}: max_force must be a positive number of newtons, got {max_force!r}")
        self.dim = int(dim)
        self._max_force = float(max_force)
        self._max_force2 = self._max_force**2
        self._cmd = Command(np.zeros(self.dim))
        self._t0 = 0.0

    @property
    def max_force(self) -> float:
        """Force saturation [N]. Fixed at construction, as everything a native tick copies
        (``NATIVE_COPIES``): build a new controller to change it."""
        return self._max_force

    def reset(self, x_m0, t0: float = 0.0) -> None:
        """Start a trial at master position ``x_m0`` [m] and time ``t0`` [s]."""
        x = np.asarray(x_m0, dtype=float)
        if x.shape != (self.dim,) or not np.isfinite(x).all():
            raise UserError(f"{type(self).__name__}.reset: x_m0 must be a finite vector of shape ({self.dim},), got {x_m0!r}")
        if not math.isfinite(t0):
            raise UserError(f"{type(self).__name__}.reset: t0 must be finite")
        self._t0 = float(t0)
        cmd = self._cmd
        cmd.force[:] = 0.0
        cmd.active, cmd.fault, cmd.saturated = True, FAULT_NONE, False
        with self._rebuilding_twin():  # re-anchoring moves the frame the tick was built in
            self._reset(x, float(t0))

    def restart(self) -> None:
        """:meth:`reset` again at the last reset's anchor and start time (a trial restarted: a left tunnel
        re-armed, a tank refilled). What a real-time loop does to a controller it takes over."""
        anchor = self.mapping.x_m0 if self.mapping is not None else np.zeros(self.dim)
        self.reset(anchor, self._t0)

    def _reset(self, x_m0: np.ndarray, t0: float) -> None:
        """Subclass hook for :meth:`reset`."""

    def __getstate__(self) -> dict:
        """Copy and pickle without the native objects; :meth:`_restore_native` rebuilds them on load."""
        state = {k: v for k, v in self.__dict__.items() if not _is_native(v) and k != "_twin_building"}
        state["_native_wanted"] = self._native is not None
        return state

    def __setstate__(self, state: dict) -> None:
        wanted = state.pop("_native_wanted", False)
        state.pop("_twin_building", None)
        with self._rebuilding_twin():  # on the way out the copies are sealed again (a copied array is writeable)
            self.__dict__.update(state)
            self._native = None
            if wanted:
                self._restore_native()

    def _restore_native(self) -> None:
        """Subclass hook: rebuild the native tick after a copy or unpickling."""

    def native_twin(self):
        """The configured native tick (a ``dsguide._core.ControllerCore``) the real-time loop copies, or None
        (the Python reference ticks). Built with the controller (:data:`dsguide.native.FROZEN`)."""
        return self._native

    @property
    def tunnel_enabled(self) -> bool:
        """Whether the controller switches itself off outside a tunnel (VSDS with a tunnel)."""
        return False

    def check_frame(self, mapping, who: str = "run") -> None:
        """Raise a ``ValueError`` unless ``mapping`` has the controller's ``beta`` and robot start.

        The master anchor ``x_m0`` may differ (:meth:`reset` moves it); a different scale
        or start would make the controller guide in another frame than the trial's.
        """
        own = self.mapping
        if own is None or mapping is None:
            return
        mismatch = own.frame_mismatch(mapping)
        if mismatch == "beta":
            raise UserError(
                f"{who}: {type(self).__name__} was built for a mapping with beta = {own.beta:g}, but the trial uses "
                f"beta = {mapping.beta:g} (the scene's); build it with scene.mapping(start) or a WorkspaceMapping of that beta"
            )
        if mismatch == "start":
            raise UserError(
                f"{who}: {type(self).__name__} was built for the robot start {own.x_r0.tolist()}, but the trial starts at "
                f"{mapping.x_r0.tolist()}; build the controller for that start (or regenerate it)"
            )

    def tick(self, t: float, x_m: np.ndarray, xdot_m: np.ndarray) -> Command:
        """One control cycle.

        Parameters
        ----------
        t : float
            Time [s].
        x_m, xdot_m : ndarray, shape (n,)
            Master position [m] and velocity [m/s].

        Returns
        -------
        Command
            The updated command (reused between ticks). In the native core when the controller
            has a native tick (:meth:`native_twin`).
        """
        cmd = self._cmd
        nat = self._native
        if nat is not None:  # the same guard, computation and saturation, in the native core
            cmd.active, cmd.closeness, cmd.k_perp, cmd.fault, cmd.saturated = nat.tick(
                t, x_m, xdot_m, cmd.force, *self._native_outputs
            )
            return cmd
        f = cmd.force
        probe = t + float(x_m @ x_m) + float(xdot_m @ xdot_m)
        if not math.isfinite(probe):
            f[:] = 0.0
            cmd.fault, cmd.active, cmd.saturated = FAULT_INPUT, False, False
            return cmd
        cmd.fault = FAULT_NONE
        self._compute(t, x_m, xdot_m, cmd)
        n2 = float(f @ f)
        if not math.isfinite(n2):
            f[:] = 0.0
            cmd.fault, cmd.saturated = FAULT_OUTPUT, False
        elif n2 > self._max_force2:
            f *= self.max_force / math.sqrt(n2)
            cmd.saturated = True
        else:
            cmd.saturated = False
        return cmd

    def _compute(self, t: float, x: np.ndarray, v: np.ndarray, cmd: Command) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


def check_mapping(who: str, mapping) -> None:
    """A ``TypeError`` unless ``mapping`` is a :class:`WorkspaceMapping` (it carries the robot's start).

    Parameters
    ----------
    who : str
        Named in the message.
    mapping : object
    """
    if not isinstance(mapping, WorkspaceMapping):
        raise TypeError(
            f"{who}: mapping must be a WorkspaceMapping (its x_r0 is the robot's start), got {type(mapping).__name__}; "
            "use WorkspaceMapping.identity(x_r0) for master = remote"
        )


def _is_native(value) -> bool:
    """A native-core object or module (not copyable, not picklable: rebuilt instead)."""
    return isinstance(value, ModuleType) or type(value).__module__.startswith("dsguide._core")


class FreeMode(Controller):
    """No guidance: ``u_c = 0`` (SPEC 10, the user study's free mode); frame-free.

    Parameters
    ----------
    dim : int
        Task dimension.
    native : bool, optional
        Tick in the native core (default: when the native backend is active; it gives the
        real-time loop and the native trial a free-mode tick).
    """

    def __init__(self, dim: int = 2, *, native: bool | None = None):
        if not (isinstance(dim, int) and dim >= 1):
            raise UserError(f"FreeMode: dim must be a positive integer, got {dim!r}")
        super().__init__(dim)
        core = select_core(native, dim, "FreeMode")
        self._native = core.FreeCore(dim) if core is not None else None

    def _restore_native(self) -> None:
        core = select_core(None, self.dim, "FreeMode")
        self._native = core.FreeCore(self.dim) if core is not None else None

    def _compute(self, t, x, v, cmd):
        cmd.force[:] = 0.0
        cmd.active = False
