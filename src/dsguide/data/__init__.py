"""Data shipped with dsguide: the built-in demonstration of the paper's task (SPEC 13).

``default_demo.csv`` is a synthetic expert demonstration over the box's left wall,
recorded at 500 Hz in the documented CSV format (positions only, as a haptic device
logs them, with a rest before and after the motion, 0.1 mm of physiological tremor in
the 8-12 Hz band and 10 um quantisation).
It is made by :func:`synthesize_default_demonstration` (deterministic, seeded); the
test suite checks that the shipped file is that function's output.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
from scipy import signal

from ..demos import Demonstration
from ..scene import chord_pchip, default_scene

__all__ = ["DEFAULT_DEMO_FILE", "default_demonstration", "synthesize_default_demonstration"]

DEFAULT_DEMO_FILE = "default_demo.csv"
_RATE_HZ = 500.0
_REST_S = 0.4
_TREMOR_M = 1e-4
_TREMOR_BAND_HZ = (8.0, 12.0)
_RESOLUTION_M = 1e-5


def default_demonstration() -> Demonstration:
    """The built-in raw demonstration of the default task (positions only, 500 Hz)."""
    text = resources.files(__package__).joinpath(DEFAULT_DEMO_FILE).read_text()
    return Demonstration.from_csv(text, name="default", source=DEFAULT_DEMO_FILE)


def synthesize_default_demonstration(seed: int = 7) -> Demonstration:
    """Regenerate the built-in demonstration.

    A shape-preserving (PCHIP) curve through the embedded scene's demonstration waypoints,
    parameterised by chord length, is traversed with a minimum-jerk time law in
    ``_DURATION_S`` seconds, with rests of ``_REST_S`` before and after, plus
    band-pass filtered Gaussian tremor (physiological tremor, 8-12 Hz) and device
    quantisation.
    """
    scene = default_scene()
    W = scene.waypoints
    curve, length = chord_pchip(W)
    dense_s = np.linspace(0.0, length, 20_000)
    dense = curve(dense_s)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    n_move = round(scene.demo_duration * _RATE_HZ) + 1
    n_rest = round(_REST_S * _RATE_HZ)
    tau = np.linspace(0.0, 1.0, n_move)
    progress = arc[-1] * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    moving = curve(np.interp(progress, arc, dense_s))
    positions = np.vstack([np.repeat(W[:1], n_rest, axis=0), moving, np.repeat(W[-1:], n_rest, axis=0)])
    rng = np.random.default_rng(seed)
    b, a = signal.butter(2, _TREMOR_BAND_HZ, btype="bandpass", fs=_RATE_HZ)
    tremor = signal.filtfilt(b, a, rng.standard_normal(positions.shape), axis=0)
    tremor *= _TREMOR_M / tremor.std()
    positions = np.round((positions + tremor) / _RESOLUTION_M) * _RESOLUTION_M
    times = np.arange(positions.shape[0]) / _RATE_HZ
    return Demonstration(times, positions, name="default")
