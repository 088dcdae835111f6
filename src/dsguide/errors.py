"""The exceptions dsguide raises for what went wrong outside the code: a device, a lost log.

They live on the bottom layer so that every module can raise and catch them without importing the
one that usually does (``dsguide.devices`` re-exports :class:`DeviceError`).
"""

from __future__ import annotations

__all__ = ["DeviceError", "LogLostError", "UserError"]


class UserError(ValueError):
    """What the user gave — an argument, a file, a scene, a parameter — cannot be used; the message says what
    is wrong and where. The command line prints it as one line. A ``ValueError``: code that catches
    ``ValueError`` keeps working; a ``ValueError`` that is not a ``UserError`` is dsguide's own failure
    (a bug), and the command line shows its traceback."""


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
