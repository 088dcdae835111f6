"""The paper's constants, each with one name and one default (SPEC sections 1-14).

Every default value that dsguide uses for the motion generator lives here, with the
section of ``docs/algorithms.md`` (and the equation of the paper, Xue, Michel & Lee) it comes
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

CONVERGENCE_DT = 0.02
"""Step of the vectorised convergence check :func:`~dsguide.converges` [s] (RK4; coarser than a path)."""
CONVERGENCE_TOL = 1e-3
"""A start converges when its curve comes this close to the attractor [m]."""
CONVERGENCE_MAX_STEPS = 20_000
"""Steps of the convergence check (400 s of simulated time at the default step)."""

# --- SPEC 9: incremental learning, Algorithm 1 ---------------------------------------
KNOWLEDGE_RADIUS = 0.08
"""``r_th``: old GP points within this of a new point are removed [m]."""
SPEED_ERROR_THRESHOLD = 0.02
"""``Delta1`` of the reference implementation: a new point is added if the predicted speed is off by
more than this share of the demonstrated speed (relative, 2 %; ``speed_test="relative"``)."""
SPEED_DIFFERENCE_THRESHOLD = 0.02
"""``Delta1`` of the paper's Algorithm 1 (``speed_test="difference"``): a new point is added if the
demonstrated speed exceeds the predicted one by more than this [m/s]."""
ANGLE_ERROR_THRESHOLD = 0.015 * 3.141592653589793
"""``Delta2``: a new point is added if the predicted direction is off by more than this [rad]."""

# --- SPEC 5-6: VSDS reference path and guidance force, eqs. 6, 8-10 ----------------
PATH_SPACING = 0.04
"""``dl``: arc length between consecutive VSDS attractors, remote frame [m] (paper section 3.1)."""
PATH_DT = 0.04
"""Step of the RK4 integration of the reference path [s]: attractors within 0.5 mm of a 0.001 s
RK4 integration, as close as the reference implementation's Euler at 0.002 s."""
KERNEL_WIDTH_SCALE = 1.0
"""``s_eps``: kernel width ``eps_i = s_eps |x_i - x_{i-1}|``."""
START_FRACTION = 0.1
"""Start activation acts within ``d_a = START_FRACTION * L`` of the start (L: path length)."""
START_FLOOR = 0.6
"""``b``: start activation at the start point (reference implementation)."""
TERMINAL_WIDTH_SCALE = 1.0
"""Width of the terminal blend toward ``x*``, in units of the last kernel width (dsguide addition:
eq. 10 alone comes to rest about half a spacing before ``x*``; see ``VSDS``)."""
VSDS_DAMPING = (20.0, 30.0)
"""Damping along / perpendicular to the stiffness force [N s/m] (reference implementation)."""
DAMPING_BLEND_FORCE = 0.1
"""Below this stiffness force [N] the VSDS damping blends smoothly to isotropic (perpendicular value)."""
MAPPING_SCALE = 1.0 / 3.0
"""``beta`` of eq. 6: master displacement = beta * remote displacement."""
MAX_FORCE = 12.0
"""Force saturation of the master device [N] (Omega.3)."""

# --- SPEC 7: variance-based stiffness, eqs. 11-12 ---------------------------------
K_ALONG = 250.0
"""Stiffness along the path ``k_{i,1}`` [N/m] (fixed)."""
STIFFNESS_A1 = 1100.0
"""``a1`` of eq. 12 [N/m]."""
STIFFNESS_A2 = 700.0
"""``a2`` of eq. 12 [N/m]: ``k_perp`` runs from ``a1 + a2 = 1800`` to ``a1 - a2 = 400``."""
STIFFNESS_S2_LOW = 0.0
"""``sigma_l^2`` of eq. 12."""
STIFFNESS_S2_HIGH = 0.85
"""``sigma_u^2`` of eq. 12."""
CONSTANT_K_PERP = 1800.0
"""Perpendicular stiffness of the constant profile [N/m] (user study: VS and OL share it; with
:data:`K_ALONG` it is the open-loop impedance stiffness ``K_o = Q diag(250, 1800) Q^T`` of SPEC 10)."""

# --- SPEC 8: tunnel, eq. 13 ----------------------------------------------------------
TUNNEL_B1 = 0.5
"""``b1`` of eq. 13."""
TUNNEL_B2 = 0.2
"""``b2`` of eq. 13: the threshold lies in ``[b1 - b2, b1 + b2] = [0.3, 0.7]``."""
TUNNEL_S2_LOW = 0.0
"""``sigma_l^2`` of eq. 13."""
TUNNEL_S2_HIGH = 1.0
"""``sigma_u^2`` of eq. 13."""

# --- SPEC 10: baseline controllers ----------------------------------------------------
FLOW_GAINS = (45.0, 20.0)
"""Flow controller gains along / perpendicular to the desired velocity [N s/m]."""
IMPEDANCE_TOLERANCE = 1e-4
"""The open-loop impedance reference stops (and is held) within this distance of the attractor [m]."""
IMPEDANCE_MAX_DURATION = 120.0
"""Longest open-loop impedance reference [s] (a DS that never arrives is cut there)."""
IMPEDANCE_DAMPING = (18.0, 46.47)
"""Open-loop impedance damping along / perpendicular [N s/m] (critically damped for 0.3 kg)."""

# --- SPEC 11: master device, eq. 7 ------------------------------------------------------
DEVICE_MASS = 0.3
"""Effective isotropic mass of the master device [kg] (Omega.3-like)."""
DEVICE_FRICTION = 0.5
"""Viscous friction of the master device [N s/m] ("small"; a dsguide choice)."""
DEVICE_WORKSPACE = (0.16, 0.11, 0.11)
"""Extent of the master workspace per axis [m] (about 160 x 110 mm for the task plane)."""
CONTROL_RATE = 1000.0
"""Control and simulation rate [Hz] (reference implementation: 500 Hz; both work)."""
HOLD_STIFFNESS = 500.0
"""Spring holding a real device's axes that a 2-D task does not use, to where they were at the start [N/m]
(a dsguide choice: the Force Dimension adapter and the ROS 2 node)."""
HOLD_DAMPING = 5.0
"""Damping of that hold [N s/m]."""

# --- SPEC 13: the task's optional scene fields ------------------------------------------
GOAL_REACHED_TOLERANCE = 0.01
"""A scene's goal is reached within this distance [m] (``[goal] tolerance``)."""
END_EFFECTOR_RADIUS = 0.01
"""The end-effector is a sphere of this radius [m] (``[scene] end_effector_radius``)."""
TRIAL_TIME_LIMIT = 40.0
"""A trial fails when the goal is not reached within this time [s] (``[scene] time_limit``)."""
DEMONSTRATION_DURATION = 8.0
"""Duration of the expert's demonstration [s] (``[demonstration] duration``)."""

# --- the physics-simulated remote robot (beyond the paper; dsguide's choices) -----------
ROBOT_BASE = (0.0, 0.0, 0.0)
"""Where the robot's base stands in the scene's frame, as (x, y, z) [m] (``[robot] base``)."""
ROBOT_PLANE = 0.70
"""A 2-D scene's plane lies this far along its missing axis from the scene origin [m] (``[robot] plane``)."""
ROBOT_DEPTH = 0.10
"""A 2-D scene's boxes are extruded this deep across its plane [m] (``[robot] depth``)."""
ARM_BANDWIDTH = 12.0
"""Natural frequency of the arm's inertia-shaped joint impedance [Hz] (critically damped)."""
ARM_IK_DAMPING = 0.02
"""Damping of the least-squares IK step [m] (keeps it bounded near singularities)."""
ARM_ORIENTATION_WEIGHT = 0.2
"""Weight of the stylus orientation against its position in the IK [m/rad]."""
ARM_NULL_GAIN = 0.05
"""Share of the distance to the rest posture the IK step moves in the null space, per tick."""

# --- SPEC 12: energy tank (beyond the paper; dsguide's choices) -------------------------
TANK_MAX = 1.0
"""Upper bound ``s_max`` of the tank energy [J]."""
TANK_INITIAL = 0.5
"""Initial tank energy [J]."""
TANK_LOW = 0.02
"""Below this level [J] the tank fades the energy-injecting force smoothly to zero."""

__all__ = [name for name in dir() if name.isupper()]
