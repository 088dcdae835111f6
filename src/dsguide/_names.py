"""The names the command line offers as choices, in one light module (no numpy, no scipy).

``dsguide --help`` and ``dsguide --version`` build the parser from these without importing the
modules that implement them (which the commands import when they run).
"""

from __future__ import annotations

__all__ = ["APP_DEVICES", "LASA_METHODS", "LASA_SHAPES", "MIN_TEST_SUBJECTS", "ROBOTS", "TELEOP_CONTROLLERS"]

ROBOTS = ("ideal", "mujoco")
"""The remote robots: the ideal follower and the MuJoCo KUKA LBR iiwa 14 (extra ``mujoco``)."""
TELEOP_CONTROLLERS = ("vsds", "flow", "impedance", "free")
"""Controllers ``dsguide teleop`` can run."""
APP_DEVICES = ("sim", "forcedimension", "haply")
"""The devices the browser app can put in the hand: the mouse on the simulated master, a Force Dimension device."""
LASA_METHODS = ("lmds", "lmds_unit", "linear", "gp", "gmr")
"""LMDS (SPEC 3 angle targets), LMDS with the wrap-free unit-vector angle encoding, the plain
linear DS, GP regression of the velocity, Gaussian mixture regression."""
LASA_SHAPES = (
    "Angle",
    "BendedLine",
    "CShape",
    "DoubleBendedLine",
    "GShape",
    "heee",
    "JShape",
    "JShape_2",
    "Khamesh",
    "Leaf_1",
    "Leaf_2",
    "Line",
    "LShape",
    "NShape",
    "PShape",
    "RShape",
    "Saeghe",
    "Sharpc",
    "Sine",
    "Snake",
    "Spoon",
    "Sshape",
    "Trapezoid",
    "Worm",
    "WShape",
    "Zshape",
)
"""The 26 single-pattern LASA shapes (the four ``Multi_Models_*`` are left out: several patterns each)."""
MIN_TEST_SUBJECTS = 3
"""The fewest participants with every condition for which a study's tests run (:mod:`dsguide.study.stats`)."""
