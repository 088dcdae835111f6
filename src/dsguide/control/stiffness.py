"""Authority allocation: stiffness from the GP variance (eqs. 11-12) and the tunnel threshold (eq. 13)."""

from __future__ import annotations

import numpy as np

from .. import defaults

__all__ = ["ConstantStiffness", "VarianceStiffness", "sine_step", "tunnel_threshold"]


def sine_step(s2, low: float, high: float):
    """The smooth transition shared by eqs. 12 and 13.

    ``-1`` for ``s2 < low``, ``sin(pi (s2 - low) / (high - low) - pi / 2)`` in between,
    ``+1`` above ``high``; float or array like ``s2``.
    """
    if not high > low:
        raise ValueError(f"sine_step: need high > low, got low={low!r}, high={high!r}")
    t = np.clip((np.asarray(s2, dtype=float) - low) / (high - low), 0.0, 1.0)
    out = np.sin(np.pi * t - np.pi / 2)
    return float(out) if out.ndim == 0 else out


class VarianceStiffness:
    """Perpendicular stiffness from the GP variance (eq. 12, SPEC 7).

    ``k_perp = a1 - a2 * sine_step(s2, s2_low, s2_high)``: ``a1 + a2 = 1800`` N/m where
    the model is certain, ``a1 - a2 = 400`` N/m where it is not.

    Parameters
    ----------
    a1, a2 : float
        [N/m].
    s2_low, s2_high : float
        Variance range of the transition.
    """

    def __init__(
        self,
        a1: float = defaults.STIFFNESS_A1,
        a2: float = defaults.STIFFNESS_A2,
        s2_low: float = defaults.STIFFNESS_S2_LOW,
        s2_high: float = defaults.STIFFNESS_S2_HIGH,
    ):
        if not (a1 - abs(a2) > 0):
            raise ValueError(f"VarianceStiffness: need a1 > |a2| > 0 so that the stiffness stays positive, got a1={a1}, a2={a2}")
        if not s2_high > s2_low:
            raise ValueError("VarianceStiffness: need s2_high > s2_low")
        self.a1, self.a2, self.s2_low, self.s2_high = float(a1), float(a2), float(s2_low), float(s2_high)

    @property
    def maximum(self) -> float:
        """Stiffness at zero variance [N/m]."""
        return self.a1 + self.a2

    def __call__(self, s2):
        """``k_perp`` [N/m] for a variance or an array of variances."""
        return self.a1 - self.a2 * sine_step(s2, self.s2_low, self.s2_high)

    def __repr__(self) -> str:
        return f"VarianceStiffness(a1={self.a1:g}, a2={self.a2:g}, s2_low={self.s2_low:g}, s2_high={self.s2_high:g})"


class ConstantStiffness:
    """The same perpendicular stiffness everywhere (the user study's setting for VS and OL).

    Parameters
    ----------
    k_perp : float
        [N/m].
    """

    def __init__(self, k_perp: float = defaults.CONSTANT_K_PERP):
        if not k_perp > 0:
            raise ValueError(f"ConstantStiffness: k_perp must be positive, got {k_perp!r}")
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
        return f"ConstantStiffness(k_perp={self.k_perp:g})"


def tunnel_threshold(
    s2_mean: float,
    b1: float = defaults.TUNNEL_B1,
    b2: float = defaults.TUNNEL_B2,
    s2_low: float = defaults.TUNNEL_S2_LOW,
    s2_high: float = defaults.TUNNEL_S2_HIGH,
) -> float:
    """Tunnel threshold ``omega_th`` from the mean attractor variance (eq. 13, SPEC 8).

    ``b1 + b2 * sine_step(s2_mean, s2_low, s2_high)``, in ``[b1 - b2, b1 + b2] = [0.3, 0.7]``:
    an uncertain path gets a higher threshold, i.e. a *narrower* tunnel.
    """
    return b1 + b2 * sine_step(s2_mean, s2_low, s2_high)
