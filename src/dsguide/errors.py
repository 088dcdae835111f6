"""The exceptions dsguide raises for what went wrong outside the code: a device, a lost log.

They live on the bottom layer so that every module can raise and catch them without importing the
one that usually does (``dsguide.devices`` re-exports :class:`DeviceError`).
"""

from __future__ import annotations

__all__ = ["DeviceError", "LogLostError"]


class DeviceError(OSError):
    """A device could not be opened, read or written; the message says what failed and what to do."""


class LogLostError(RuntimeError):
    """A real-time loop's log lost rows: its ring filled because nothing drained it in time.

    Attributes
    ----------
    log : TrialLog
        The rows that were kept (the run's first ones), with ``meta["dropped_rows"]``.
    dropped : int
        How many rows were lost.
    """

    def __init__(self, message: str, log=None, dropped: int = 0):
        super().__init__(message)
        self.log = log
        self.dropped = int(dropped)
