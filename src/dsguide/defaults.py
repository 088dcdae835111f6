"""The paper's constants, each with one name and one default (SPEC sections 1-5).

Every default value that dsguide uses for the motion generator lives here, with the
section of ``SPEC.md`` (and the equation of the paper, Xue, Michel & Lee) it comes
from. Classes take these as keyword defaults; nothing else in the code base writes
the numbers again. Units are SI (m, s, rad).
"""

from __future__ import annotations

# --- SPEC 1: linear (original) dynamics, eq. 1 -----------------------------------
LINEAR_GAIN = 0.4
"""Gain ``a`` of ``f_o(x) = -a (x - x*)`` [1/s] (paper section 3.1)."""
MAX_SPEED = 0.2
"""Speed cap ``v_max`` of the linear and the modulated DS [m/s] (reference implementation)."""

# --- SPEC 2: demonstrations --------------------------------------------------------
FILTER_CUTOFF_HZ = 3.0
"""Cut-off of the zero-phase Butterworth low-pass filter [Hz]."""
FILTER_ORDER = 1
"""Order of the Butterworth filter (applied forward and backward)."""
MOTION_ONSET_SPEED = 1e-3
"""Speed above which a demonstration counts as moving (segmentation) [m/s]."""
GOAL_RADIUS = 0.15
"""``r_goal``: training points closer than this to the attractor are dropped [m]."""

# --- SPEC 3: locally modulated DS, eqs. 2-4 ----------------------------------------
SPEED_SCALE_MIN = 0.1
"""Lower clamp of ``1 + kappa`` (never zero: no spurious attractor)."""
SPEED_SCALE_MAX = 3.0
"""Upper clamp of ``1 + kappa``."""
MIN_TARGET_SPEED = 1e-6
"""Points where ``|f_o|`` or ``|v|`` is below this have no direction and are skipped [m/s]."""
MIN_ROTATION_ANGLE = 1e-3
"""3-D rotations with a smaller angle are treated as the identity [rad]."""
WEIGHT_CUT = 0.01
"""GP weights ``|w_i|`` below this are set to zero (locality, reference implementation)."""
WEIGHT_RAMP = 0.01
"""Width of the half-sine ramp above :data:`WEIGHT_CUT` (weights above ``0.02`` are kept)."""

# --- SPEC 4: Gaussian process, eq. 5 -----------------------------------------------
GP_SF = 1.0
"""Signal variance ``sf`` of the squared-exponential kernel (not squared)."""
GP_L = 0.001
"""Squared length ``l`` of the kernel [m^2] (length ``sqrt(l)`` ~ 3.2 cm)."""
GP_SN2 = 0.01
"""Noise variance ``sn2`` added on the diagonal."""

# --- SPEC 5: integral curves -------------------------------------------------------
INTEGRATION_DT = 0.002
"""Integration step [s] (reference implementation: Euler at 500 Hz)."""
INTEGRATION_TOL = 1e-5
"""An integral curve has reached the attractor within this distance [m]."""
INTEGRATION_MAX_STEPS = 200_000
"""Step cap of an integration: a non-converging DS raises instead of hanging."""

__all__ = [name for name in dir() if name.isupper()]
