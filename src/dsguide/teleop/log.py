"""The trial log: one trial's time series and its ``# meta:`` line, as CSV (the format of ``docs/scenes.md``).

Written by every trial runner (the simulated one, the live loops, the browser app) and read by
``dsguide metrics``, ``dsguide export`` and the calibration; kept apart from the runner so that a
reader of logs needs none of it.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io import atomic_write_text, parse_numeric_rows, read_text

__all__ = ["META_PREFIX", "OUTCOMES", "TrialLog"]


_FIELDS = ("xm", "vm", "xr", "vr", "uc", "uh")
_SCALARS = ("active", "closeness", "k_perp", "fault")
_LEGACY = {"stiffness": "k_perp"}
"""Column names of earlier logs, read as their current names."""
OUTCOMES = ("goal", "collision", "timeout", "stopped", "void")
"""Trial outcomes: the goal reached, a collision, the time limit, stopped by the operator (real devices), or
void: not a trial at all (the browser app's hands-off rule, a page gone, a trial the experimenter voided;
its log says why in ``meta.void`` and it is never scored)."""
META_PREFIX = "# meta:"


@dataclass
class TrialLog:
    """Time series of one trial.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Time [s].
    xm, vm : ndarray, shape (T, n)
        Master position [m] and velocity [m/s].
    xr, vr : ndarray, shape (T, n)
        Remote (robot) position [m] and velocity [m/s].
    uc, uh : ndarray, shape (T, n)
        Controller and human force on the master [N].
    active : ndarray of bool, shape (T,)
        Guidance on (inside the tunnel).
    closeness, k_perp : ndarray, shape (T,)
        ``omega_max`` and the perpendicular stiffness in use [N/m] (NaN where not recorded).
    fault : ndarray of int, shape (T,)
    meta : dict
        Controller, operator, seed, outcome, ... (JSON-able).
    extra : dict of str -> ndarray, shape (T,)
        Further columns a device or experiment recorded (kept on load and save).

    CSV columns: ``t, xm0.., vm0.., xr0.., vr0.., uc0.., uh0.., active, closeness, k_perp, fault``
    and any extra columns after them; a first line ``# meta: {json}`` (``docs/scenes.md``).
    """

    t: np.ndarray
    xm: np.ndarray
    vm: np.ndarray
    xr: np.ndarray
    vr: np.ndarray
    uc: np.ndarray
    uh: np.ndarray
    active: np.ndarray
    closeness: np.ndarray
    k_perp: np.ndarray
    fault: np.ndarray
    meta: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return self.xm.shape[1]

    def __len__(self) -> int:
        return self.t.size

    @staticmethod
    def columns(n: int) -> list[str]:
        """The required columns of an ``n``-D log, in order."""
        return ["t"] + [f"{f}{i}" for f in _FIELDS for i in range(n)] + list(_SCALARS)

    def header(self) -> list[str]:
        return self.columns(self.dim) + list(self.extra)

    def to_csv(self) -> str:
        data = np.column_stack(
            [
                self.t,
                *(getattr(self, f) for f in _FIELDS),
                self.active.astype(float),
                self.closeness,
                self.k_perp,
                self.fault.astype(float),
                *(np.asarray(v, dtype=float) for v in self.extra.values()),
            ]
        )
        buf = io.StringIO()
        buf.write(f"{META_PREFIX} {json.dumps(self.meta, sort_keys=True)}\n")
        buf.write(",".join(self.header()) + "\n")
        np.savetxt(buf, data, delimiter=",", fmt="%.17g")
        return buf.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write the CSV atomically (never half a log on disk)."""
        return atomic_write_text(path, self.to_csv())

    @classmethod
    def load(cls, path: str | Path) -> TrialLog:
        """Read a trial log CSV; errors name the file, the line and what is wrong.

        Columns named as in earlier versions (``stiffness`` for ``k_perp``) are accepted;
        columns beyond the required ones are kept in :attr:`extra`. A log without a
        ``# meta:`` line gets an empty :attr:`meta` (callers that need the outcome say so).
        """
        path = Path(path)
        lines = read_text(path, "trial log").splitlines()
        meta: dict = {}
        numbered = [(i, ln) for i, ln in enumerate(lines, start=1) if ln.strip()]
        if numbered and numbered[0][1].startswith(META_PREFIX):
            lineno, text = numbered.pop(0)
            try:
                meta = json.loads(text[len(META_PREFIX) :])
            except json.JSONDecodeError as exc:
                raise UserError(f"{path}, line {lineno}: the '# meta:' line is not JSON ({exc.msg})") from exc
            if not isinstance(meta, dict):
                raise UserError(f"{path}, line {lineno}: the '# meta:' line must hold a JSON object")
        numbered = [(i, ln) for i, ln in numbered if not ln.lstrip().startswith("#")]
        if not numbered:
            raise UserError(f"{path}: empty trial log (no header line)")
        head_line, head = numbered[0]
        header = [_LEGACY.get(h.strip(), h.strip()) for h in head.split(",")]
        n = sum(1 for h in header if h.startswith("xm") and h[2:].isdigit())
        if n == 0:
            raise UserError(f"{path}, line {head_line}: no position columns xm0..; the header is {header[:6]}...")
        expected = cls.columns(n)
        missing = [h for h in expected if h not in header]
        if missing:
            raise UserError(f"{path}, line {head_line}: missing column(s) {missing}")
        if len(set(header)) != len(header):
            dup = sorted({h for h in header if header.count(h) > 1})
            raise UserError(f"{path}, line {head_line}: duplicate column(s) {dup}")
        vectors = ["t", *(f"{f}{i}" for f in _FIELDS for i in range(n))]  # closeness, k_perp may be NaN
        data = parse_numeric_rows(numbered[1:], header, path, finite=vectors)
        col = {h: data[:, i] for i, h in enumerate(header)}
        t = col["t"]
        if t.size > 1 and (np.diff(t) <= 0).any():
            lineno = numbered[2 + int(np.argmax(np.diff(t) <= 0))][0]
            raise UserError(f"{path}, line {lineno}: time must increase strictly")
        fields = {f: np.column_stack([col[f"{f}{i}"] for i in range(n)]) if t.size else np.zeros((0, n)) for f in _FIELDS}
        outcome = meta.get("outcome")
        if outcome is not None and outcome not in OUTCOMES:
            raise UserError(f"{path}: meta 'outcome' must be one of {list(OUTCOMES)}, got {outcome!r}")
        return cls(
            t=t,
            **fields,
            active=np.nan_to_num(col["active"]).astype(bool),
            closeness=col["closeness"],
            k_perp=col["k_perp"],
            fault=np.nan_to_num(col["fault"]).astype(int),
            meta=meta,
            extra={h: col[h] for h in header if h not in expected},
        )

    def head(self, T: int) -> TrialLog:
        """The first ``T`` rows (a log cut at an event); the same meta."""
        cut = {f: getattr(self, f)[:T] for f in ("t", *_FIELDS, "active", "closeness", "k_perp", "fault")}
        return TrialLog(**cut, meta=dict(self.meta), extra={k: v[:T] for k, v in self.extra.items()})

    @classmethod
    def empty(cls, n: int, T: int) -> TrialLog:
        z = lambda: np.zeros((T, n))  # noqa: E731
        return cls(np.zeros(T), z(), z(), z(), z(), z(), z(), np.zeros(T, bool), np.zeros(T), np.zeros(T), np.zeros(T, int))
