"""Tidy study data: reading and validating trials, questionnaires and preferences CSVs (SPEC 14).

Formats (one header line; comma-separated):

trials
    ``subject, condition, trial, success`` (0/1) and metric columns (``time_s``, ``jerk``,
    ``effort``, ...); a metric may be empty where it is undefined (the time of a failed
    trial). An optional ``kind`` column marks ``familiarisation`` rows, which are ignored.
questionnaires
    ``subject, condition`` and either ``tlx`` (0-100) or the six NASA-TLX sub-scales
    ``mental, physical, temporal, performance, effort, frustration`` (0-100; weighted when
    the 15 pairwise choices ``pair_01..pair_15`` are given, see :mod:`.questionnaires`),
    plus the GQ answers ``q1, q2, q3`` in {0, 1.25, 2.5, 3.75, 5}.
preferences
    ``subject, preferred`` (a condition).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ..errors import UserError
from ..io import read_text
from .questionnaires import TLX_SCALES, score_tlx

__all__ = ["CONDITIONS", "METRIC_RANGES", "TableError", "read_preferences", "read_questionnaires", "read_trials"]

PROVENANCE = ("kind", "order", "seed", "outcome", "file", "onset_s", "movement_time_s")
"""Optional columns (``dsguide study`` and ``dsguide metrics`` write them): not analysed."""
CONDITIONS = ("VS", "FL", "OL", "FR")
"""The paper's conditions: VSDS, flow controller, open-loop impedance, free mode."""


METRIC_RANGES = {
    "time_s": (0.0, 1e5),
    "onset_s": (0.0, 1e5),
    "jerk": (0.0, 1e9),
    "effort": (0.0, 1e12),
    "opposition": (0.0, 1e12),
    "log_dimensionless_jerk": (-1e3, 1e3),
}
"""Plausible ranges of the metrics [SI units]: generous physical bounds (a day-long trial, a jerk of
1e9 m/s^3); a value outside is a unit or export error, and would make the statistics overflow."""
OTHER_METRIC_BOUND = 1e100
"""Other metric columns must be finite with a magnitude below this (their squares must not overflow)."""


class TableError(UserError):
    """A malformed study table; the message names the file, the line and the problem."""


def _read(path) -> tuple[list[str], list[tuple[int, dict]]]:
    """Header and rows with the file's own line numbers (comments and blank lines count)."""
    path = Path(path)
    try:
        text = read_text(path, "table")
    except ValueError as exc:
        raise TableError(str(exc)) from exc
    numbered = [(i, ln) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise TableError(f"{path}: empty file")
    head_line, head = numbered[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise TableError(f"{path}, line {head_line}: duplicate column(s) {dup}")
    rows = []
    for i, line in numbered[1:]:
        fields = next(csv.reader([line]))
        if len(fields) != len(header):
            raise TableError(f"{path}, line {i}: expected {len(header)} values, got {len(fields)}")
        rows.append((i, {h: f.strip() for h, f in zip(header, fields, strict=True)}))
    return header, rows


def _require(path, header, columns):
    missing = [c for c in columns if c not in header]
    if missing:
        raise TableError(f"{path}: missing column(s) {missing}; the header is {header}")


def _number(path, line, column, value, *, allow_empty=False) -> float:
    if value == "":
        if allow_empty:
            return math.nan
        raise TableError(f"{path}, line {line}: column '{column}' is empty")
    try:
        x = float(value)
    except ValueError as exc:
        raise TableError(f"{path}, line {line}: column '{column}' is not a number: {value!r}") from exc
    if math.isinf(x):
        raise TableError(f"{path}, line {line}: column '{column}' is infinite")
    if math.isnan(x) and not allow_empty:
        raise TableError(f"{path}, line {line}: column '{column}' is NaN")
    return x


def _metric(path, line, column, value) -> float:
    x = _number(path, line, column, value, allow_empty=True)
    if math.isnan(x):
        return x
    lo, hi = METRIC_RANGES.get(column, (-OTHER_METRIC_BOUND, OTHER_METRIC_BOUND))
    if not lo <= x <= hi:
        raise TableError(f"{path}, line {line}: column '{column}' = {value} is outside the plausible range [{lo:g}, {hi:g}]")
    return x


def _condition(path, line, value, conditions):
    if value not in conditions:
        raise TableError(f"{path}, line {line}: unknown condition {value!r}; expected one of {list(conditions)}")
    return value


def read_trials(path, conditions=CONDITIONS) -> tuple[list[dict], list[str]]:
    """Read a trials table. Returns the rows (familiarisation rows dropped) and the metric names.

    Raises
    ------
    TableError
        On a missing column, an unknown condition, a duplicate (subject, condition, trial),
        a success value other than 0/1, or a non-number.
    """
    header, rows = _read(path)
    _require(path, header, ["subject", "condition", "trial", "success"])
    metrics = [h for h in header if h not in ("subject", "condition", "trial", "success", *PROVENANCE)]
    out, seen = [], {}
    for line, r in rows:
        if r.get("kind", "") == "familiarisation":
            continue
        cond = _condition(path, line, r["condition"], conditions)
        if r["subject"] == "":
            raise TableError(f"{path}, line {line}: column 'subject' is empty")
        key = (r["subject"], cond, r["trial"])
        if key in seen:
            raise TableError(f"{path}, line {line}: duplicate trial {key} (first on line {seen[key]})")
        seen[key] = line
        if r["success"] not in ("0", "1", "0.0", "1.0", "True", "False", "true", "false"):
            raise TableError(f"{path}, line {line}: column 'success' must be 0 or 1, got {r['success']!r}")
        row = {
            "subject": r["subject"],
            "condition": cond,
            "trial": r["trial"],
            "success": r["success"] in ("1", "1.0", "True", "true"),
        }
        for m in metrics:
            row[m] = _metric(path, line, m, r[m])
        out.append(row)
    if not out:
        raise TableError(f"{path}: no trials")
    return out, metrics


def read_questionnaires(path, conditions=CONDITIONS) -> list[dict]:
    """Read a questionnaires table; TLX is scored from sub-scales when ``tlx`` is absent."""
    header, rows = _read(path)
    _require(path, header, ["subject", "condition"])
    has_scales = all(s in header for s in TLX_SCALES)
    if "tlx" not in header and not has_scales:
        raise TableError(f"{path}: needs a 'tlx' column or the six sub-scales {list(TLX_SCALES)}")
    pairs = [h for h in header if h.startswith("pair_")]
    out, seen = [], {}
    for line, r in rows:
        cond = _condition(path, line, r["condition"], conditions)
        key = (r["subject"], cond)
        if key in seen:
            raise TableError(f"{path}, line {line}: duplicate questionnaire {key} (first on line {seen[key]})")
        seen[key] = line
        row = {"subject": r["subject"], "condition": cond}
        if "tlx" in header and r["tlx"] != "":
            row["tlx"] = _number(path, line, "tlx", r["tlx"])
            if not 0 <= row["tlx"] <= 100:
                raise TableError(f"{path}, line {line}: tlx must lie in [0, 100], got {row['tlx']}")
        else:
            ratings = {s: _number(path, line, s, r[s]) for s in TLX_SCALES}
            choices = [r[p] for p in sorted(pairs)] if pairs else None
            try:
                row["tlx"] = score_tlx(ratings, choices)
            except ValueError as exc:
                raise TableError(f"{path}, line {line}: {exc}") from exc
        for q in ("q1", "q2", "q3"):
            if q in header and r[q] != "":
                v = _number(path, line, q, r[q])
                if v not in (0.0, 1.25, 2.5, 3.75, 5.0):
                    raise TableError(f"{path}, line {line}: {q} must be one of 0, 1.25, 2.5, 3.75, 5 (GQ scale), got {v}")
                row[q] = v
        out.append(row)
    return out


def read_preferences(path, conditions=CONDITIONS) -> list[dict]:
    """Read a preferences table (one row per subject)."""
    header, rows = _read(path)
    _require(path, header, ["subject", "preferred"])
    out, seen = [], {}
    for line, r in rows:
        if r["subject"] in seen:
            raise TableError(f"{path}, line {line}: duplicate subject {r['subject']!r} (first on line {seen[r['subject']]})")
        seen[r["subject"]] = line
        out.append({"subject": r["subject"], "preferred": _condition(path, line, r["preferred"], conditions)})
    return out
