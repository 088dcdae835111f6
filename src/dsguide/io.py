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
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "check_new_output", "check_writable_dir", "is_number", "read_text"]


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
        raise ValueError(f"{path}: is a folder, expected a {what}") from exc
    except FileNotFoundError as exc:
        raise ValueError(f"{path}: no such {what}") from exc
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from exc
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValueError(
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


def check_writable_dir(path: str | Path) -> Path:
    """Create the output folder if needed and check that it is writable, before any long work.

    Parameters
    ----------
    path : str or Path
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix=".dsguide-write-test-", delete=True)
        probe.close()
    except OSError as exc:
        raise ValueError(f"{path}: cannot write to this output folder ({exc.strerror or exc})") from exc
    return path
