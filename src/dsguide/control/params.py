"""Parameter objects of the guidance controllers: one validated, immutable object per concept.

Every controller takes its parameters as these objects (and stiffness profiles, see
:mod:`dsguide.control.stiffness`), so that one name means one thing across controllers:

=====================  ==============================================================
``Damping``            along / perpendicular damping [N s/m] (VSDS, flow, impedance)
``Tunnel``             eq. 13: whether guidance switches off outside it, and its threshold
``TerminalBlend``      dsguide's blend into the last spring, so that ``x*`` is the rest point
``StartActivation``    the start activation ``alpha`` of SPEC 6
=====================  ==============================================================

The algorithm reference is ``docs/algorithms.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .. import defaults
from ..errors import UserError
from .stiffness import sine_step

__all__ = ["Damping", "StartActivation", "TerminalBlend", "Tunnel"]


def _check(cls: str, name: str, value: float, *, positive: bool = False, unit: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and positive:
        ok = value > 0
    elif ok:
        ok = value >= 0
    if ok and unit:
        ok = value <= 1
    if not ok:
        want = "in [0, 1]" if unit else "positive" if positive else "non-negative"
        raise UserError(f"{cls}: {name} must be a finite {want} number, got {value!r}")


@dataclass(frozen=True)
class Damping:
    """Damping split along a direction and across it: ``D = Q diag(along, perp, ...) Q^T`` [N s/m].

    The direction is the controller's: the VSDS stiffness force (SPEC 6), the flow
    controller's desired velocity, the impedance reference's velocity (SPEC 10).

    Parameters
    ----------
    along, perp : float
        [N s/m].
    blend_force : float
        VSDS only: below this spring force [N] the damping blends smoothly to the
        isotropic ``perp`` value (the direction is undefined where the spring force vanishes).
    """

    along: float
    perp: float
    blend_force: float = defaults.DAMPING_BLEND_FORCE

    def __post_init__(self) -> None:
        _check("Damping", "along", self.along)
        _check("Damping", "perp", self.perp)
        _check("Damping", "blend_force", self.blend_force, positive=True)


@dataclass(frozen=True)
class Tunnel:
    """The tunnel of eq. 13 (SPEC 8): guidance is active while ``omega_max >= threshold``.

    ``threshold(s2_bar) = b1 + b2 * sine_step(s2_bar, s2_low, s2_high)`` in ``[b1 - b2, b1 + b2]``:
    an uncertain path gets a higher threshold, i.e. a narrower tunnel.

    Parameters
    ----------
    enabled : bool
        False: attraction everywhere (the user study's setting).
    b1, b2, s2_low, s2_high : float
        Eq. 13.
    """

    enabled: bool = True
    b1: float = defaults.TUNNEL_B1
    b2: float = defaults.TUNNEL_B2
    s2_low: float = defaults.TUNNEL_S2_LOW
    s2_high: float = defaults.TUNNEL_S2_HIGH

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise TypeError(f"Tunnel: enabled must be True or False, got {self.enabled!r}")
        _check("Tunnel", "b2", self.b2)
        if not (0 < self.b1 - self.b2 and self.b1 + self.b2 <= 1):
            raise UserError(f"Tunnel: the threshold range [b1 - b2, b1 + b2] must lie in (0, 1], got b1={self.b1}, b2={self.b2}")
        if not self.s2_high > self.s2_low:
            raise UserError(f"Tunnel: need s2_high > s2_low, got {self.s2_low}, {self.s2_high}")

    def threshold(self, s2_mean: float) -> float:
        """``omega_th`` for the mean attractor variance (goal-region attractors excluded by the caller)."""
        return self.b1 + self.b2 * sine_step(s2_mean, self.s2_low, self.s2_high)


@dataclass(frozen=True)
class TerminalBlend:
    """Blend of the VSDS stiffness term into the last spring ``K_N (x* - x)`` (SPEC 6, a dsguide departure).

    Weight ``exp(-|x - x*|^2 / (2 (width_scale eps_N)^2))``. Eq. 10 alone rests about half a
    spacing before ``x*``; with the blend a released device rests at ``x*``.

    Parameters
    ----------
    enabled : bool
        False gives eq. 10 exactly.
    width_scale : float
        Width in units of the last kernel width ``eps_N``.
    """

    enabled: bool = True
    width_scale: float = defaults.TERMINAL_WIDTH_SCALE

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise TypeError(f"TerminalBlend: enabled must be True or False, got {self.enabled!r}")
        _check("TerminalBlend", "width_scale", self.width_scale, positive=True)


@dataclass(frozen=True)
class StartActivation:
    """The start activation of SPEC 6: ``alpha = floor + sin(asin(1 - floor) d / d_a)`` for ``d < d_a``.

    ``d`` is the distance from the path's start and ``d_a = fraction * L`` (``L``: path length).

    Parameters
    ----------
    fraction : float
        ``d_a / L``.
    floor : float
        ``b``: the activation at the start, in [0, 1] (1: no activation ramp).
    """

    fraction: float = defaults.START_FRACTION
    floor: float = defaults.START_FLOOR

    def __post_init__(self) -> None:
        _check("StartActivation", "fraction", self.fraction, positive=True)
        _check("StartActivation", "floor", self.floor, unit=True)
