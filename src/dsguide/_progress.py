"""A small progress reporter for the command line (stages with timings, and counted loops)."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager


class Progress:
    """Print numbered stages with their wall time to a stream (stderr by default).

    Parameters
    ----------
    total : int
        Number of stages, shown as ``[i/total]``.
    stream : file-like, optional
        Where to write; ``None`` means ``sys.stderr``.
    quiet : bool
        Print nothing.
    """

    def __init__(self, total: int, stream=None, quiet: bool = False):
        self.total = total
        self.stream = stream
        self.quiet = quiet
        self._i = 0
        self._t0 = time.perf_counter()

    def _write(self, text: str) -> None:
        if not self.quiet:
            out = self.stream or sys.stderr
            out.write(text)
            out.flush()

    @contextmanager
    def stage(self, label: str):
        """Context manager for one stage: prints the label, then its duration."""
        self._i += 1
        self._write(f"[{self._i}/{self.total}] {label} ... ")
        t = time.perf_counter()
        yield
        self._write(f"{time.perf_counter() - t:.2f} s\n")

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._t0
