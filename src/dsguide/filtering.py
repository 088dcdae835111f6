"""The zero-phase low-pass filter of SPEC 2, shared by demonstration preprocessing and the jerk metric.

A Butterworth filter applied forward and backward (:func:`scipy.signal.filtfilt`) with the
padding of MATLAB's ``filtfilt``, which the reference implementation uses: an odd
reflection of ``3 (nfilt - 1)`` samples at each end (3 for the default first-order filter;
scipy's own default would be ``3 nfilt = 6``), and the filter started in its steady state
for the first sample. Tested against a hand-written MATLAB-style ``filtfilt``.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import signal

from . import defaults
from .errors import UserError

__all__ = ["butterworth", "matlab_padlen", "zero_phase_lowpass"]


@functools.lru_cache(maxsize=32)
def butterworth(order: int, cutoff: float, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """A digital Butterworth low-pass ``(b, a)`` (:func:`scipy.signal.butter`), designed once per order,
    cut-off [Hz] and rate [Hz]: a study filters every trial's log four times with the same filter and
    redesigned it each time (0.8 ms a design). The arrays are read-only (shared by every caller)."""
    b, a = signal.butter(int(order), cutoff, fs=fs)
    b.flags.writeable = a.flags.writeable = False
    return b, a


def matlab_padlen(order: int) -> int:
    """Samples of odd reflection MATLAB's ``filtfilt`` adds at each end: ``3 (order)`` for a Butterworth filter."""
    return 3 * int(order)


def zero_phase_lowpass(
    x: np.ndarray,
    fs: float,
    cutoff: float = defaults.FILTER_CUTOFF_HZ,
    order: int = defaults.FILTER_ORDER,
    *,
    who: str = "signal",
) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``x`` along axis 0 (SPEC 2).

    Parameters
    ----------
    x : ndarray, shape (T,) or (T, n)
        Uniformly sampled signal.
    fs : float
        Sample rate [Hz].
    cutoff : float
        Cut-off [Hz]; must lie below the Nyquist frequency ``fs / 2``.
    order : int
        Filter order.
    who : str
        Named in the error message.

    Raises
    ------
    ValueError
        If the cut-off is not in ``(0, fs / 2)`` or ``order`` is not a positive integer.
    """
    if not (isinstance(order, (int, np.integer)) and order >= 1):
        raise UserError(f"{who}: the filter order must be a positive integer, got {order!r}")
    if not 0 < cutoff < fs / 2:
        raise UserError(f"{who}: filter cut-off {cutoff:g} Hz must lie in (0, {fs / 2:g}) Hz (half the sample rate {fs:g} Hz)")
    b, a = butterworth(int(order), float(cutoff), float(fs))
    pad = min(matlab_padlen(order), x.shape[0] - 1)
    return signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=pad)
