"""Where the study's and the sweep's work runs: a :class:`concurrent.futures.Executor` or a Dask client.

A Dask cluster is driven through the client's own futures, not through
``Client.get_executor()``: that wrapper copies each Dask future's outcome into a
``concurrent.futures.Future`` once, and when a worker dies just after a task finished, the
scheduler marks the finished task for recomputation and the wrapper reads the task's *result* as if
it were an exception triple (seen in CI with distributed 2026.11: ``ValueError: not enough values
to unpack``). A Dask future itself survives that: asked for its result, the client waits for the
recomputation. An executor from ``get_executor()`` is therefore unwrapped to its client.

What every task of a run needs (a sweep's or a study's context: the scene, the model, the
population) reaches each worker process once, not with every task (:func:`sharing`): unpickling a
context refits the model's GP, and a task that paid it each time ran at half the process pool's speed
on Dask. Tasks carry a :class:`Shared` handle and :func:`resolve` it to the worker's copy.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import pickle
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import UserError
from ._cache import ProcessCache

__all__ = ["SHARED", "Remote", "Shared", "dask_client", "resolve", "sharing"]

THREADS_EVERY_S = 1.0
"""How often :meth:`Remote.threads` asks the scheduler [s]."""
SHARED = ProcessCache(4)
"""The values shared with this process's tasks (:func:`sharing`), by key."""


def dask_client(executor: Any) -> Any | None:
    """The ``distributed.Client`` that ``executor`` is or wraps, else ``None``."""
    if executor is None or not type(executor).__module__.startswith("distributed"):
        return None
    if hasattr(executor, "submit") and hasattr(executor, "scheduler_info"):
        return executor  # a Client
    client = getattr(executor, "_client", None)  # a ClientExecutor
    return client if client is not None and hasattr(client, "scheduler_info") else None


class Remote:
    """``submit`` / ``wait_first`` / ``result`` over an executor or a Dask client (see the module's notes).

    Futures of either kind are hashable and have ``cancel()``; ``result(f)`` returns the task's value
    and, on Dask, releases it from the cluster's memory (a finished task then is not recomputed when
    the worker that holds it dies).
    """

    def __init__(self, executor: Any):
        self.client = dask_client(executor)
        self.executor = executor
        self._asked, self._threads = -math.inf, 0

    def submit(self, fn: Callable, *args: Any) -> Any:
        if self.client is not None:
            return self.client.submit(fn, *args, pure=False)  # pure=False: every submission is a new task
        return self.executor.submit(fn, *args)

    def wait_first(self, futures: Iterable) -> set:
        """The futures of ``futures`` that are done, after waiting for at least one."""
        futures = list(futures)
        if self.client is not None:
            from distributed import wait

            return set(wait(futures, return_when="FIRST_COMPLETED").done)
        return set(cf.wait(futures, return_when=cf.FIRST_COMPLETED)[0])

    def threads(self) -> int | None:
        """The Dask cluster's worker threads now (a SLURM cluster grows as its jobs start), else None.
        Asked of the scheduler at most once per :data:`THREADS_EVERY_S`."""
        if self.client is None:
            return None
        now = time.monotonic()
        if now - self._asked >= THREADS_EVERY_S:
            self._asked = now
            with contextlib.suppress(Exception):  # a scheduler that does not answer: keep the last count
                self._threads = sum(self.client.nthreads().values())
        return self._threads

    def result(self, future: Any) -> Any:
        value = future.result()
        if self.client is not None:
            future.release()
        return value


class Shared:
    """Stands for a value every worker holds once: its key, and its bytes where a worker may not hold it
    yet. A task calls :func:`resolve` on it in the worker (not at unpickling: a Dask scheduler unpickles
    a task's arguments too, and holds no shared values)."""

    __slots__ = ("blob", "key")

    def __init__(self, key: str, blob: bytes | None = None):
        self.key, self.blob = key, blob

    def __getstate__(self):
        return self.key, self.blob

    def __setstate__(self, state) -> None:
        self.key, self.blob = state


def resolve(value: Any) -> Any:
    """The worker's copy of a :class:`Shared` value (unpickled on first use, then kept in :data:`SHARED`);
    any other value as it is."""
    if not isinstance(value, Shared):
        return value
    blob = value.blob

    def missing():
        if blob is None:
            raise UserError(f"the run's shared context {value.key} is not on this worker (it joined without dsguide's plugin?)")
        return pickle.loads(blob)

    return SHARED.get(value.key, missing)


@contextlib.contextmanager
def sharing(value: Any, key: str, remote: Remote | None = None, *, start_method: str = "fork") -> Iterator[Shared]:
    """Share ``value`` with the workers for the duration; yields what the tasks take in its place.

    ``remote=None``: the caller's own process pool, started after this with ``start_method`` (forked
    workers inherit the value; other start methods get its bytes once per worker). A Dask client: a worker plugin
    installs it on every worker, also on those that join or restart later, and limits their BLAS to
    one thread. Any other executor: its bytes travel with each task and are unpickled once per process.
    """
    if remote is not None and remote.client is not None:
        from ._dask_plugin import install_shared

        with install_shared(remote.client, key, pickle.dumps(value)):
            yield Shared(key)
        return
    if remote is None:
        SHARED.put(key, value)  # this process's copy: the serial path, and what a forked worker inherits
        try:
            yield Shared(key, None if start_method == "fork" else pickle.dumps(value))
        finally:
            SHARED.discard(key)
        return
    yield Shared(key, pickle.dumps(value))
