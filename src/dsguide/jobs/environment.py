"""``dsguide info``: versions, the backend, the real-time scheduler, the Force Dimension SDK."""

from __future__ import annotations

import numpy as np

from .._version import __version__
from ..native import ENV_VAR, backend, native_core


def _scheduler(timing: dict) -> str:
    """The loop thread's scheduler from a native loop's ``timing()``, in words."""
    if timing.get("priority"):
        pinned = f", pinned to CPU {timing['cpu']}" if timing.get("cpu", -1) >= 0 else ""
        return f"SCHED_FIFO priority {timing['priority']}{pinned}"
    why = timing.get("priority_error")
    return "normal scheduler" + (f" (real-time refused: {why}; see docs/native.md)" if why else "")


def info() -> dict:
    """Versions, the active backend and the machine (``dsguide info``).

    Returns
    -------
    dict
        ``dsguide, backend, native core, real-time loop, Force Dimension SDK, python, numpy, scipy,
        platform, cpus``.
    """
    import os
    import platform

    import scipy

    from ..rt import realtime_available

    core = native_core()
    return {
        "dsguide": __version__,
        "backend": backend() + ("" if core else f" (the native core is not built, or {ENV_VAR}=python)"),
        "native core": core.__file__ if core else "-",
        "real-time loop": realtime_available()[1] if core else "- (the Python loop has no real-time promise)",
        "Force Dimension SDK": _sdk_found(),
        "Haply Inverse Service": _haply_found(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
    }


def _sdk_found() -> str:
    """Where the Force Dimension SDK's library is (what ``--device forcedimension`` loads), or that it is not found."""
    from ..devices.base import DeviceError
    from ..devices.forcedimension import sdk_library

    try:
        return str(sdk_library())
    except DeviceError:
        return "not found (set FDSDK to the SDK's folder; docs/hardware.md)"


def _haply_found(timeout_s: float = 0.2) -> str:
    """Whether ``--device haply`` can run: the websockets library, and the Inverse Service at its default address
    (its inventory, read after the handshake; no command is sent)."""
    import importlib.util

    if importlib.util.find_spec("websockets") is None:
        return 'no websockets library (pip install "dsguide[haply]")'
    from ..devices.haply import DEFAULT_URL, probe

    return probe(DEFAULT_URL, timeout_s)
