"""The native boundary: where a Python object meets its *twin* in the C++ core (``dsguide._core``).

Which implementation runs
    The native core is built by ``pip install .`` when a C++ compiler is available; otherwise
    dsguide runs on its pure-Python implementation, which is also the reference the core is tested
    against. ``DSGUIDE_BACKEND=python`` forces the Python implementation, ``DSGUIDE_BACKEND=native``
    requires the core (an ``ImportError`` says how to build it). ``dsguide info`` and
    ``dsguide --version`` say which backend is active. This module is the only one that imports the
    core (:func:`native_core`).

How a twin is built
    Every part that can tick in the core has one method, ``part.native_twin(...)``, that returns its
    twin (a ``dsguide._core`` object built from the part's values) or None when the core cannot run
    it; :func:`twin` is what the loops and the trial runner call. The parts: the controllers (VSDS,
    flow, open-loop impedance, free mode, the energy tank), the simulated master, a simulated
    operator's hand, a scene's collision check, an LMDS model and a Force Dimension device.

Which attributes it copies
    Each part's class names them in ``NATIVE_COPIES`` (:func:`copies` lists them).

How a change reaches it: ``NATIVE_POLICY``, one of two rules
    :data:`FROZEN`: the twin is built with the object and what it copies cannot change — assigning
    one of ``NATIVE_COPIES`` raises ``AttributeError`` and its arrays are read-only (a change is a
    new object). The Python reference and the twin can then never disagree. The controllers
    (:class:`Twinned` enforces it) and a Force Dimension device (read-only properties).
    :data:`SNAPSHOT`: the twin is built afresh each time a trial or loop starts, from the object's
    state at that moment: a change between trials reaches the next twin; while a trial runs the
    loop owns the part and nothing reaches it. The simulated master, a hand, a scene's collision
    check, an LMDS model (rebuild after ``add``/``remove``).
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Iterator
from types import ModuleType
from typing import ClassVar

import numpy as np

from .errors import UserError

__all__ = [
    "BACKENDS",
    "ENV_VAR",
    "FROZEN",
    "SNAPSHOT",
    "Twinned",
    "backend",
    "copies",
    "native_config",
    "native_core",
    "select_core",
    "twin",
]

BACKENDS = ("native", "python")
"""The two implementations."""
ENV_VAR = "DSGUIDE_BACKEND"
"""Environment variable that forces one backend."""
FROZEN = "frozen"
"""Policy: the twin is built with the object; what it copies is read-only (a change is a new object)."""
SNAPSHOT = "snapshot"
"""Policy: the twin is built afresh at each trial or loop start, from the object's state then."""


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


def select_core(native: bool | None, dim: int, who: str) -> ModuleType | None:
    """The core a part builds its twin with, or None (the Python reference runs).

    ``native=None`` follows the backend; ``True`` requires the core (``ImportError`` otherwise);
    ``False`` always gives None. None too when ``dim`` exceeds the core's ``MAX_DIM``.
    """
    if native and _CORE is None:
        raise ImportError(f"{who}(native=True): the native core is not available (backend: {backend()})")
    return _CORE if native is not False and _CORE is not None and dim <= _CORE.MAX_DIM else None


def twin(part, **options):
    """``part``'s native twin (``part.native_twin(**options)``), or None: no core, or a part without one."""
    build = getattr(part, "native_twin", None)
    if _CORE is None or build is None:
        return None
    return build(**options)


def copies(part) -> tuple[str, tuple[str, ...]]:
    """The rule by which changes reach ``part``'s twin (:data:`FROZEN` or :data:`SNAPSHOT`) and the
    attributes its twin copies, sorted."""
    cls = part if isinstance(part, type) else type(part)
    policy = getattr(cls, "NATIVE_POLICY", None)
    if policy not in (FROZEN, SNAPSHOT):
        raise TypeError(f"{cls.__name__} declares no native policy (NATIVE_POLICY = FROZEN or SNAPSHOT)")
    return policy, tuple(sorted(cls.NATIVE_COPIES))


class Twinned:
    """Mixin of the :data:`FROZEN` rule: once the object is built, the attributes in ``NATIVE_COPIES``
    cannot be assigned and the arrays among them are read-only.

    The outermost ``__init__`` seals the object when it returns; code that legitimately rebuilds the
    twin (a controller's ``reset`` re-anchoring its frame) does so inside :meth:`_rebuilding_twin`,
    which seals again on exit.
    """

    NATIVE_POLICY: ClassVar[str] = FROZEN
    NATIVE_COPIES: ClassVar[frozenset[str]] = frozenset()

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return

        @functools.wraps(init)
        def sealing_init(self, *args, **kw) -> None:
            with self._rebuilding_twin():
                init(self, *args, **kw)

        cls.__init__ = sealing_init  # type: ignore[misc]

    @contextlib.contextmanager
    def _rebuilding_twin(self) -> Iterator[None]:
        """Inside: the copied attributes can be set. On the way out of the outermost: sealed again."""
        d = self.__dict__
        d["_twin_building"] = d.get("_twin_building", 0) + 1
        try:
            yield
        finally:
            d["_twin_building"] -= 1
            if d["_twin_building"] == 0:
                for name in type(self).NATIVE_COPIES:
                    value = d.get(name)
                    if isinstance(value, np.ndarray):  # a read-only view of a read-only array: its flag cannot be set back
                        value.flags.writeable = False
                        base = value.base
                        if not (isinstance(base, np.ndarray) and base.base is None and not base.flags.writeable):
                            own = value if base is None else value.copy()  # numpy's views point at the data's owner
                            own.flags.writeable = False
                            view = own.view()
                            view.flags.writeable = False
                            d[name] = view
                d["_twin_sealed"] = True

    def __setattr__(self, name: str, value) -> None:
        self._refuse_if_copied(name)
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        self._refuse_if_copied(name)
        object.__delattr__(self, name)

    def _refuse_if_copied(self, name: str) -> None:
        d = self.__dict__
        if name in type(self).NATIVE_COPIES and d.get("_twin_sealed") and not d.get("_twin_building"):
            who = type(self).__name__
            raise AttributeError(
                f"{who}.{name} is fixed once the {who} is built: its tick (and the native core's copy of it) was "
                f"prepared from it; build a new {who} to change it"
            )
