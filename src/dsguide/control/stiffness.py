"""Authority allocation: stiffness profiles, from the GP variance (eqs. 11-12) or constant.

A *stiffness profile* maps the GP variance at an attractor to the stiffness along the
path ``k_along`` and across it ``k_perp`` [N/m]. The VSDS and the open-loop impedance
controller both take one (``profile=``), so the user study's VS and OL conditions share
literally the same object. The tunnel threshold (eq. 13) is :class:`~dsguide.control.Tunnel`.
"""

from __future__ import annotations

import math

import numpy as np

from .. import defaults
from ..errors import UserError

__all__ = ["ConstantStiffness", "StiffnessProfile", "VarianceStiffness", "sine_step"]


def sine_step(s2, low: float, high: float):
    """The smooth transition shared by eqs. 12 and 13.

    ``-1`` for ``s2 < low``, ``sin(pi (s2 - low) / (high - low) - pi / 2)`` in between,
    ``+1`` above ``high``; float or array like ``s2``.

    Parameters
    ----------
    s2 : float or array_like
        Variance(s).
    low, high : float
        The transition's range (``high > low``).
    """
    if not high > low:
        raise UserError(f"sine_step: need high > low, got low={low!r}, high={high!r}")
    t = np.clip((np.asarray(s2, dtype=float) - low) / (high - low), 0.0, 1.0)
    out = np.sin(np.pi * t - np.pi / 2)
    return float(out) if out.ndim == 0 else out


class StiffnessProfile:
    """Base of the stiffness profiles: ``k_along`` [N/m] and ``k_perp(s2)`` [N/m].

    Attributes
    ----------
    k_along : float
        Stiffness along the path [N/m].
    maximum : float
        The largest ``k_perp`` [N/m].
    """

    k_along: float

    @property
    def maximum(self) -> float:  # pragma: no cover - interface
        """The largest ``k_perp`` [N/m] (given to attractors in the goal region)."""
        raise NotImplementedError

    def __call__(self, s2):  # pragma: no cover - interface
        raise NotImplementedError


def _check_k_along(cls: str, k_along: float) -> float:
    if not (isinstance(k_along, (int, float)) and math.isfinite(k_along) and k_along > 0):
        raise UserError(f"{cls}: k_along must be a positive number of N/m, got {k_along!r}")
    return float(k_along)


class VarianceStiffness(StiffnessProfile):
    """Perpendicular stiffness from the GP variance (eq. 12, SPEC 7).

    ``k_perp = a1 - a2 * sine_step(s2, s2_low, s2_high)``: ``a1 + a2 = 1800`` N/m where
    the model is certain, ``a1 - a2 = 400`` N/m where it is not; ``k_along`` is fixed.

    Parameters
    ----------
    k_along : float
        Stiffness along the path [N/m].
    a1, a2 : float
        [N/m].
    s2_low, s2_high : float
        Variance range of the transition.
    """

    def __init__(
        self,
        *,
        k_along: float = defaults.K_ALONG,
        a1: float = defaults.STIFFNESS_A1,
        a2: float = defaults.STIFFNESS_A2,
        s2_low: float = defaults.STIFFNESS_S2_LOW,
        s2_high: float = defaults.STIFFNESS_S2_HIGH,
    ):
        self.k_along = _check_k_along("VarianceStiffness", k_along)
        if not (a1 - abs(a2) > 0):
            raise UserError(f"VarianceStiffness: need a1 > |a2| > 0 so that the stiffness stays positive, got a1={a1}, a2={a2}")
        if not s2_high > s2_low:
            raise UserError("VarianceStiffness: need s2_high > s2_low")
        self.a1, self.a2, self.s2_low, self.s2_high = float(a1), float(a2), float(s2_low), float(s2_high)

    @property
    def maximum(self) -> float:
        """Stiffness at zero variance [N/m]."""
        return self.a1 + self.a2

    def __call__(self, s2):
        """``k_perp`` [N/m] for a variance or an array of variances."""
        return self.a1 - self.a2 * sine_step(s2, self.s2_low, self.s2_high)

    def __repr__(self) -> str:
        return (
            f"VarianceStiffness(k_along={self.k_along:g}, a1={self.a1:g}, a2={self.a2:g}, "
            f"s2_low={self.s2_low:g}, s2_high={self.s2_high:g})"
        )


class ConstantStiffness(StiffnessProfile):
    """The same stiffness everywhere (the user study's setting, shared by VS and OL).

    Parameters
    ----------
    k_along, k_perp : float
        Along and across the path (or the impedance reference's velocity) [N/m].
    """

    def __init__(self, *, k_along: float = defaults.K_ALONG, k_perp: float = defaults.CONSTANT_K_PERP):
        self.k_along = _check_k_along("ConstantStiffness", k_along)
        if not (isinstance(k_perp, (int, float)) and math.isfinite(k_perp) and k_perp > 0):
            raise UserError(f"ConstantStiffness: k_perp must be a positive number of N/m, got {k_perp!r}")
        self.k_perp = float(k_perp)

    @property
    def maximum(self) -> float:
        return self.k_perp

    def __call__(self, s2):
        """``k_perp`` [N/m], shaped like ``s2``."""
        s2 = np.asarray(s2, dtype=float)
        out = np.full(s2.shape, self.k_perp)
        return float(out) if out.ndim == 0 else out

    def __repr__(self) -> str:
        return f"ConstantStiffness(k_along={self.k_along:g}, k_perp={self.k_perp:g})"
