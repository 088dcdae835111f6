"""Which implementation runs: the native core (C++17, ``dsguide._core``) or the Python reference.

The native core is built by ``pip install .`` when a C++ compiler is available; otherwise dsguide
runs on its pure-Python implementation, which is also the reference the core is tested against.
``DSGUIDE_BACKEND=python`` forces the Python implementation, ``DSGUIDE_BACKEND=native`` requires the
core (an ``ImportError`` says how to build it). ``dsguide info`` and ``dsguide --version`` say which
backend is active.
"""

from __future__ import annotations

import os
from types import ModuleType

from .errors import UserError

__all__ = ["BACKENDS", "ENV_VAR", "backend", "native_config", "native_core"]

BACKENDS = ("native", "python")
"""The two implementations."""
ENV_VAR = "DSGUIDE_BACKEND"
"""Environment variable that forces one backend."""


def _load() -> ModuleType | None:
    wanted = os.environ.get(ENV_VAR, "").strip().lower()
    if wanted not in ("", *BACKENDS):
        raise ImportError(f"{ENV_VAR}={wanted!r}: expected one of {list(BACKENDS)} (or unset)")
    if wanted == "python":
        return None
    try:
        from . import _core
    except ImportError as exc:
        if wanted == "native":
            raise ImportError(
                f"{ENV_VAR}=native, but dsguide's native core is not built ({exc}); install a C++17 compiler and "
                "reinstall (pip install --force-reinstall .), or unset the variable to use the Python implementation"
            ) from exc
        return None
    return _core


_CORE = _load()


def native_core() -> ModuleType | None:
    """The native module.

    Returns
    -------
    module or None
        ``dsguide._core``, or None when the Python implementation is active.
    """
    return _CORE


def backend() -> str:
    """The implementation in use.

    Returns
    -------
    str
        ``"native"`` (the C++ core) or ``"python"`` (the reference implementation).
    """
    return "native" if _CORE is not None else "python"


def native_config(kind: str, **fields):
    """A configuration struct of the native core (``"VSDSConfig"``, ``"LMDSConfig"``, ``"LoopConfig"``), set by name.

    Every field the core reads must be given: the struct's fields start unset (NaN) and the core
    refuses an unset one (``ValueError`` naming it), so no default value lives in the C++ side. An
    unknown name is an error here (a typo would otherwise leave a field unset).

    Raises
    ------
    ImportError
        When the native core is not active.
    ValueError
        For a name the struct does not have, or (from ``check``) an unset or inconsistent field.
    """
    core = native_core()
    if core is None:
        raise ImportError(f"native_config: the native core is not available (backend: {backend()})")
    cfg = getattr(core, kind)()
    known = {n for n in dir(cfg) if not n.startswith("_") and n != "check"}
    for name, value in fields.items():
        if name not in known:
            raise UserError(f"native_config: {kind} has no field {name!r} (fields: {', '.join(sorted(known))})")
        setattr(cfg, name, value)
    cfg.check()
    return cfg
