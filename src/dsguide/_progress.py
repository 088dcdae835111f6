"""Progress on the command line: numbered stages with their wall time, and counters inside long stages.

Every stage that can take more than a couple of seconds reports: a stage prints its label
when it starts and its duration when it ends; a counted loop inside it (the convergence
grid, the study's trials, the LASA shapes) calls :meth:`Progress.update`, which redraws
one line on a terminal and prints a line every 10 % into a log file.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from contextlib import contextmanager

__all__ = ["Progress"]


class Progress:
    """Print numbered stages with their wall time, and counts within them, to a stream (stderr by default).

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
        self._stage_t0 = self._t0
        self._label = ""
        self._last_decile = -1
        self._counting = False

    @property
    def _out(self):
        return self.stream or sys.stderr

    def _write(self, text: str) -> None:
        if self.quiet:
            return
        try:
            self._out.write(text)
            self._out.flush()
        except (BrokenPipeError, ValueError):  # its reader went away (| head) or it was closed: the work goes on
            self.quiet = True
            if self.stream is None:  # later messages to stderr (notes, errors) must not fail either
                with contextlib.suppress(OSError, ValueError):
                    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stderr.fileno())

    def note(self, text: str) -> None:
        """A line of its own between the stages (``text`` without a newline)."""
        self._write(f"{text}\n")

    @property
    def _tty(self) -> bool:
        isatty = getattr(self._out, "isatty", None)
        return bool(isatty and isatty())

    @contextmanager
    def stage(self, label: str):
        """Context manager for one stage: prints the label, then its duration."""
        self._i += 1
        self._label = f"[{self._i}/{self.total}] {label}"
        self._last_decile, self._counting = -1, False
        self._write(f"{self._label} ... ")
        self._stage_t0 = time.perf_counter()
        try:
            yield self
        except BaseException:
            self._write(("\n" if self._counting else "") + "stopped\n")
            raise
        if self._counting:
            self._write(f"\n{self._label}: done")
        self._write(f" {time.perf_counter() - self._stage_t0:.2f} s\n")

    def update(self, done: int, total: int, what: str = "") -> None:
        """Report ``done`` of ``total`` items of the current stage (with the time left, estimated)."""
        if self.quiet or total <= 0:
            return
        elapsed = time.perf_counter() - self._stage_t0
        left = f", ~{elapsed * (total - done) / done:.0f} s left" if done else ""
        text = f"{done}/{total}{' ' + what if what else ''} ({elapsed:.0f} s{left})"
        if self._tty:
            self._write(f"\r{self._label} ... {text}   ")
            self._counting = True
            return
        decile = 10 * done // total
        if decile > self._last_decile:
            self._last_decile = decile
            self._write(f"\n  {text}")
            self._counting = True

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._t0
