"""Demonstrations: container, validation, preprocessing (SPEC 2) and file I/O.

File formats
------------
CSV
    A header line, then one row per sample. Columns ``t`` (time [s], strictly
    increasing), ``x0 .. x{n-1}`` (positions [m]) and, optionally, ``v0 .. v{n-1}``
    (velocities [m/s]). Lines starting with ``#`` are comments; the first comment line
    of the form ``# name: ...`` names the demonstration.
NPZ
    ``numpy.savez`` archive with arrays ``times`` (T,), ``positions`` (T, n), optionally
    ``velocities`` (T, n), and ``name`` (0-d string array).
"""

from __future__ import annotations

import csv
import io
import math
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import interpolate

from . import defaults
from .errors import UserError
from .filtering import zero_phase_lowpass
from .io import atomic_write_bytes, atomic_write_text, parse_numeric_rows, read_text

__all__ = ["Demonstration", "load_demonstrations"]

_UNIFORM_RTOL = 0.01
"""Sample intervals within this relative spread count as uniform (else resampled before filtering)."""


def _fail(name: str, problem: str) -> ValueError:
    return UserError(f"demonstration {name!r}: {problem}")


@dataclass
class Demonstration:
    """A time-stamped sequence of positions (velocities optional), validated on construction.

    Parameters
    ----------
    times : array_like, shape (T,)
        Sample times [s], strictly increasing.
    positions : array_like, shape (T, n)
        Positions [m].
    velocities : array_like, shape (T, n), optional
        Velocities [m/s]; estimated by finite differences where needed when absent.
    name : str
        Used in error messages and file names.
    metadata : dict
        Free-form information carried along (not saved to files).

    Raises
    ------
    ValueError
        On NaN/inf, fewer than 2 samples, non-increasing time, mismatched shapes or a
        demonstration that does not move. The message names the demonstration.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None = None
    name: str = "demo"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        name = self.name
        t = np.asarray(self.times, dtype=float)
        p = np.asarray(self.positions, dtype=float)
        if t.ndim != 1:
            raise _fail(name, f"times must have shape (T,), got {t.shape}")
        if p.ndim != 2:
            raise _fail(name, f"positions must have shape (T, n), got {p.shape}")
        if p.shape[0] != t.shape[0]:
            raise _fail(name, f"{t.shape[0]} times but {p.shape[0]} positions")
        if p.shape[1] < 1:
            raise _fail(name, "positions have zero columns")
        if t.shape[0] < 2:
            raise _fail(name, f"needs at least 2 samples, got {t.shape[0]}")
        for label, arr in (("times", t), ("positions", p)):
            bad = ~np.isfinite(arr)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                raise _fail(name, f"{label} contain NaN or inf (first at sample {row})")
        dt = np.diff(t)
        if (dt <= 0).any():
            row = int(np.argmax(dt <= 0)) + 1
            raise _fail(name, f"times must be strictly increasing (sample {row}: {t[row - 1]!r} -> {t[row]!r})")
        if self.velocities is not None:
            v = np.asarray(self.velocities, dtype=float)
            if v.shape != p.shape:
                raise _fail(name, f"velocities must have the shape of positions {p.shape}, got {v.shape}")
            bad = ~np.isfinite(v)
            if bad.any():
                raise _fail(name, f"velocities contain NaN or inf (first at sample {int(np.argwhere(bad)[0][0])})")
            self.velocities = v
        if float(np.max(np.linalg.norm(p - p[0], axis=1))) == 0.0:
            raise _fail(name, "zero-length motion: every position is the same")
        self.times, self.positions = t, p

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """Task dimension ``n``."""
        return self.positions.shape[1]

    @property
    def n_samples(self) -> int:
        return self.positions.shape[0]

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.times[-1] - self.times[0])

    @property
    def sample_rate(self) -> float:
        """Median sample rate [Hz]."""
        return 1.0 / float(np.median(np.diff(self.times)))

    @property
    def path_length(self) -> float:
        """Arc length of the position polyline [m]."""
        return float(np.sum(np.linalg.norm(np.diff(self.positions, axis=0), axis=1)))

    def velocity_estimate(self) -> np.ndarray:
        """The given velocities, or second-order finite differences of the positions, shape (T, n)."""
        if self.velocities is not None:
            return self.velocities
        return np.gradient(self.positions, self.times, axis=0)

    # ------------------------------------------------------------------ preprocessing
    def preprocess(
        self,
        *,
        filter: bool = True,
        cutoff: float = defaults.FILTER_CUTOFF_HZ,
        order: int = defaults.FILTER_ORDER,
        segment: bool = True,
        min_speed: float = defaults.MOTION_ONSET_SPEED,
        n_points: int | None = None,
        spacing: float | None = None,
    ) -> Demonstration:
        """Preprocess as in SPEC 2 and return a new demonstration with velocities.

        Steps (each optional):

        1. zero-phase low-pass filter of the positions: Butterworth of ``order`` with
           ``cutoff`` [Hz], forward and backward at the demonstration's sample rate
           (:func:`dsguide.filtering.zero_phase_lowpass`, MATLAB ``filtfilt`` padding).
           Non-uniformly sampled data are first resampled to a uniform grid at the median interval (cubic spline);
        2. velocities by finite differences when not given, filtered the same way;
        3. segmentation: from the first sample whose speed exceeds ``min_speed`` [m/s]
           to the last such sample (the motion has stopped after it);
        4. resampling in time (cubic spline) to ``n_points`` samples or to a
           ``spacing`` [s] between samples.

        Raises
        ------
        ValueError
            If the cut-off is not below the Nyquist frequency, if the demonstration
            never exceeds ``min_speed`` or if the options are inconsistent.
        """
        if n_points is not None and spacing is not None:
            raise _fail(self.name, "give n_points or spacing, not both")
        t, p = self.times, self.positions
        v = self.velocities
        if filter:
            dts = np.diff(t)
            if np.ptp(dts) > _UNIFORM_RTOL * np.median(dts):
                t_u = np.arange(t[0], t[-1] + 0.5 * np.median(dts), np.median(dts))
                t_u = t_u[t_u <= t[-1]]
                p = interpolate.CubicSpline(t, p, axis=0)(t_u)
                v = None if v is None else interpolate.CubicSpline(t, v, axis=0)(t_u)
                t = t_u
            fs = 1.0 / float(np.median(np.diff(t)))
            who = f"demonstration {self.name!r}"
            p = zero_phase_lowpass(p, fs, cutoff, order, who=who)
            if v is None:
                v = zero_phase_lowpass(np.gradient(p, t, axis=0), fs, cutoff, order, who=who)
        if v is None:
            v = np.gradient(p, t, axis=0)
        if segment:
            moving = np.flatnonzero(np.linalg.norm(v, axis=1) > min_speed)
            if moving.size < 2:
                raise _fail(self.name, f"never moves faster than {min_speed} m/s: nothing to segment")
            sl = slice(moving[0], moving[-1] + 1)
            t, p, v = t[sl], p[sl], v[sl]
        if n_points is not None or spacing is not None:
            if n_points is not None:
                if int(n_points) < 2:
                    raise _fail(self.name, f"n_points must be at least 2, got {n_points}")
                t_new = np.linspace(t[0], t[-1], int(n_points))
            else:
                if not (spacing > 0 and math.isfinite(spacing)):
                    raise _fail(self.name, f"spacing must be a positive number of seconds, got {spacing!r}")
                t_new = np.arange(t[0], t[-1] + 1e-12, spacing)
            p = interpolate.CubicSpline(t, p, axis=0)(t_new)
            v = interpolate.CubicSpline(t, v, axis=0)(t_new)
            t = t_new
        return replace(self, times=t - t[0], positions=p, velocities=v, metadata=dict(self.metadata))

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | Path) -> Path:
        """Write to ``.csv`` or ``.npz`` (chosen by the suffix); returns the path."""
        path = Path(path)
        if path.suffix.lower() == ".csv":
            atomic_write_text(path, self.to_csv())
        elif path.suffix.lower() == ".npz":
            arrays = {"times": self.times, "positions": self.positions, "name": np.array(self.name)}
            if self.velocities is not None:
                arrays["velocities"] = self.velocities
            buf = io.BytesIO()
            np.savez(buf, **arrays)
            atomic_write_bytes(path, buf.getvalue())
        else:
            raise UserError(f"Demonstration.save: unknown file type {path.suffix!r} (use .csv or .npz)")
        return path

    def to_csv(self) -> str:
        """The CSV text of the documented format."""
        n = self.dim
        header = ["t"] + [f"x{i}" for i in range(n)]
        cols = [self.times[:, None], self.positions]
        if self.velocities is not None:
            header += [f"v{i}" for i in range(n)]
            cols.append(self.velocities)
        buf = io.StringIO()
        buf.write(f"# name: {self.name}\n")
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(header)
        for row in np.hstack(cols):
            writer.writerow([repr(float(x)) for x in row])
        return buf.getvalue()

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> Demonstration:
        """Read a ``.csv`` or ``.npz`` file of the documented format.

        Raises
        ------
        ValueError
            Naming the file (and line, for CSV) when it is malformed.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".csv":
            return cls.from_csv(read_text(path, "demonstration file"), name=name, source=str(path), default_name=path.stem)
        if suffix == ".npz":
            return cls._load_npz(path, name)
        raise UserError(f"{path}: unknown demonstration file type {suffix!r} (use .csv or .npz)")

    @classmethod
    def _load_npz(cls, path: Path, name: str | None) -> Demonstration:
        try:
            head = path.read_bytes()[:4]
        except OSError as exc:
            raise UserError(f"{path}: cannot read the demonstration file ({exc.strerror or exc})") from exc
        if head[:2] != b"PK":
            raise UserError(f"{path}: not an NPZ archive (a .npz file is a zip of .npy arrays, as numpy.savez writes it)")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = {"times", "positions"} - set(data.files)
                if missing:
                    raise UserError(f"{path}: missing array(s) {sorted(missing)}; expected times, positions[, velocities, name]")
                arrays = {}
                for key in ("times", "positions", "velocities", "name"):
                    if key in data.files:
                        try:
                            arrays[key] = data[key]
                        except ValueError as exc:  # object arrays need pickle: refused, never suggested
                            raise UserError(
                                f"{path}: array '{key}' is not plain numeric data (object arrays are refused)"
                            ) from exc
        except (zipfile.BadZipFile, EOFError, OSError) as exc:
            raise UserError(f"{path}: corrupt NPZ archive ({exc})") from exc
        for key in ("times", "positions", "velocities"):
            if key in arrays and not np.issubdtype(arrays[key].dtype, np.number):
                raise UserError(f"{path}: array '{key}' must be numeric, got dtype {arrays[key].dtype}")
        stored = str(arrays["name"]) if "name" in arrays else path.stem
        try:
            return cls(arrays["times"], arrays["positions"], arrays.get("velocities"), name=name or stored)
        except ValueError as exc:
            raise UserError(f"{path}: {exc}") from exc

    @classmethod
    def from_csv(cls, text: str, name: str | None = None, source: str = "<csv>", default_name: str = "demo") -> Demonstration:
        """Parse CSV text of the documented format (see the module docstring).

        ``name`` overrides the file's ``# name:`` comment; without either the
        demonstration is called ``default_name``.
        """
        lines = text.splitlines()
        body: list[tuple[int, str]] = []
        stored = None
        for lineno, line in enumerate(lines, start=1):
            stripped = line.strip()
            if not stripped:
                continue
            if stripped.startswith("#"):
                comment = stripped[1:].strip()
                if comment.startswith("name:") and stored is None:
                    stored = comment[5:].strip() or None
                continue
            body.append((lineno, stripped))
        if not body:
            raise UserError(f"{source}: empty demonstration file")
        header = [h.strip() for h in body[0][1].split(",")]
        if not header or header[0] != "t":
            raise UserError(f"{source}, line {body[0][0]}: the header must start with 't', got {header[:3]}")
        xs = [h for h in header if h.startswith("x")]
        vs = [h for h in header if h.startswith("v")]
        n = len(xs)
        if n == 0 or xs != [f"x{i}" for i in range(n)]:
            raise UserError(f"{source}, line {body[0][0]}: position columns must be x0..x{{n-1}}, got {xs}")
        if vs and vs != [f"v{i}" for i in range(n)]:
            raise UserError(f"{source}, line {body[0][0]}: velocity columns must be v0..v{n - 1}, got {vs}")
        if len(header) != 1 + n + len(vs):
            extra = [h for h in header[1:] if h not in xs and h not in vs]
            raise UserError(f"{source}, line {body[0][0]}: unknown column(s) {extra}")
        if len(body) < 2:
            raise UserError(f"{source}: no samples after the header")
        data = parse_numeric_rows(body[1:], header, source)
        vel = data[:, 1 + n :] if vs else None
        try:
            return cls(data[:, 0], data[:, 1 : 1 + n], vel, name=name or stored or default_name)
        except ValueError as exc:
            raise UserError(f"{source}: {exc}") from exc


def load_demonstrations(paths) -> list[Demonstration]:
    """Load several demonstration files (CSV or NPZ).

    Parameters
    ----------
    paths : str, Path or iterable of them
        Files, or folders whose ``*.csv`` and ``*.npz`` files are all loaded (sorted by name).

    Returns
    -------
    list of Demonstration
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out = []
    for path in paths:
        path = Path(path)
        if path.is_dir():
            files = sorted(list(path.glob("*.csv")) + list(path.glob("*.npz")))
            if not files:
                raise UserError(f"{path}: no .csv or .npz demonstrations in this directory")
            out.extend(Demonstration.load(f) for f in files)
        else:
            out.append(Demonstration.load(path))
    return out
