"""File input and output that neither loses nor silently corrupts data.

* :func:`read_text` reads UTF-8 text (a leading byte-order mark, as Excel writes it, is
  accepted) and says which file could not be read or decoded, and why.
* :func:`atomic_write_text` / :func:`atomic_write_bytes` write a temporary file in the
  target's folder, flush and fsync it, then rename it over the target: a reader (or a
  crash) sees the old file or the new one, never half of one.
* :func:`check_new_output` refuses to replace a user's file unless asked to.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import UserError

__all__ = [
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_new_output",
    "check_writable_dir",
    "finite_json",
    "is_number",
    "nan_for_null",
    "parse_numeric_rows",
    "read_json",
    "read_text",
    "unique_path",
]


def read_text(path: str | Path, what: str = "file") -> str:
    """The text of a UTF-8 file (BOM stripped); a ``ValueError`` naming the file on any failure.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the message ("scene file", "trial log", ...).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except IsADirectoryError as exc:
        raise UserError(f"{path}: is a folder, expected a {what}") from exc
    except FileNotFoundError as exc:
        raise UserError(f"{path}: no such {what}") from exc
    except OSError as exc:
        raise UserError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from exc
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise UserError(
            f"{path}, line {line}: the {what} is not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r}); "
            "save it as UTF-8 (CSV/TOML)"
        ) from exc


def is_number(text: str) -> bool:
    """Whether ``float(text)`` succeeds (to name the offending field of a row that does not parse).

    Parameters
    ----------
    text : str
    """
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_numeric_rows(rows: list[tuple[int, str]], header: list[str], source, finite: list[str] | None = None) -> np.ndarray:
    """Comma-separated numeric rows as an array ``(len(rows), len(header))``; errors name the file's line.

    Parameters
    ----------
    rows : list of (line number, text)
        The data lines with their numbers in the file.
    header : list of str
        Column names (their count is the row width).
    source : str or Path
        Named in the messages.
    finite : list of str, optional
        Columns that must be finite (default: all); the earliest offending line is reported.
    """
    width = len(header)
    data = np.empty((len(rows), width))
    for r, (lineno, line) in enumerate(rows):
        fields = line.split(",")
        if len(fields) != width:
            raise UserError(f"{source}, line {lineno}: expected {width} values, got {len(fields)}")
        try:
            data[r] = [float(f) for f in fields]
        except ValueError:
            j = next(j for j, f in enumerate(fields) if not is_number(f))
            raise UserError(f"{source}, line {lineno}: column '{header[j]}' is not a number: {fields[j].strip()!r}") from None
    cols = list(range(width)) if finite is None else [header.index(c) for c in finite]
    nonfinite = ~np.isfinite(data[:, cols])
    if nonfinite.any():
        r, c = np.argwhere(nonfinite)[0]
        raise UserError(f"{source}, line {rows[r][0]}: column '{header[cols[c]]}' is NaN or infinite")
    return data


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename).

    Parameters
    ----------
    path : str or Path
    data : bytes
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, _umask_mode())  # mkstemp makes it 0600: give it the mode a new file gets here
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def _umask_mode() -> int:
    """The mode ``open()`` gives a new file under the process's umask (0o666 & ~umask)."""
    try:  # Linux says it without changing it (os.umask would, for a moment, for every thread)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def read_json(path: str | Path, what: str = "JSON file"):
    """The parsed JSON of a UTF-8 file; a ``ValueError`` naming the file and line when it is not JSON.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the message.
    """
    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}, line {exc.lineno}: the {what} is not JSON ({exc.msg})") from exc


def atomic_write_json(path: str | Path, data, *, sort_keys: bool = False) -> Path:
    """Write ``data`` as indented JSON (with a final newline) atomically; a NaN or infinite number is written
    as ``null`` (JSON has no NaN: a strict reader, a browser's ``JSON.parse``, refuses Python's ``NaN``).

    Parameters
    ----------
    path : str or Path
    data : JSON-able
    sort_keys : bool
    """
    text = json.dumps(finite_json(data), indent=2, sort_keys=sort_keys, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def finite_json(data):
    """``data`` with every NaN or infinite float (numpy's too) replaced by ``None``, in dicts, lists and tuples.

    Parameters
    ----------
    data : object
        A JSON-like value: numbers, strings, ``None``, and dicts, lists and tuples of them.

    Returns
    -------
    object
        The same structure (tuples as lists) that strict JSON (``allow_nan=False``, ``JSON.parse``) accepts.
    """
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_json(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [finite_json(v) for v in data]
    return data


def nan_for_null(data):
    """The inverse of :func:`finite_json` for data that holds numbers only: ``None`` read back as NaN.

    Parameters
    ----------
    data : object
        Numbers and ``None``, alone or in dicts and lists (as :func:`finite_json` wrote them).

    Returns
    -------
    object
        The same structure with every ``None`` replaced by ``math.nan``.
    """
    if data is None:
        return math.nan
    if isinstance(data, dict):
        return {k: nan_for_null(v) for k, v in data.items()}
    if isinstance(data, list):
        return [nan_for_null(v) for v in data]
    return data


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
    text : str
    """
    return atomic_write_bytes(path, text.encode("utf-8"))


def check_new_output(path: str | Path, overwrite: bool = False, flag: str = "--force") -> Path:
    """Refuse to replace an existing file unless ``overwrite``; a ``FileExistsError`` says how to proceed.

    Parameters
    ----------
    path : str or Path
    overwrite : bool
        Allow replacing it.
    flag : str
        The option the message names.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass {flag} to replace it, or choose another output")
    return path


def check_new_outputs(folder: str | Path, names, overwrite: bool = False, flag: str = "--force") -> Path:
    """Refuse, before any work, to replace the results of an earlier run in ``folder`` (the files ``names``)
    unless ``overwrite``: one rule for every command that writes results (a ``FileExistsError`` lists them)."""
    folder = Path(folder)
    found = [n for n in names if (folder / n).exists()]
    if found and not overwrite:
        raise FileExistsError(
            f"{folder} holds the results of an earlier run ({', '.join(found)}); pass {flag} to replace them, "
            "or choose another output folder"
        )
    return folder


def check_writable_dir(path: str | Path) -> Path:
    """Create the output folder if needed and check that it is writable, before any long work.

    Parameters
    ----------
    path : str or Path
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{path}: a file, not a folder; give --out a folder (new or existing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix=".dsguide-write-test-", delete=True)
        probe.close()
    except OSError as exc:
        raise UserError(f"{path}: cannot write to this output folder ({exc.strerror or exc})") from exc
    return path


def unique_path(folder: str | Path, stem: str, suffix: str = ".csv") -> Path:
    """``folder/stem.suffix``, or ``stem-2``, ``stem-3``, ... when taken: a new log never replaces an earlier one.

    Parameters
    ----------
    folder : str or Path
    stem, suffix : str
    """
    folder = Path(folder)
    path, k = folder / f"{stem}{suffix}", 1
    while path.exists():
        k += 1
        path = folder / f"{stem}-{k}{suffix}"
    return path
