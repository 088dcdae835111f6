"""Where the study's and the sweep's work runs: a :class:`concurrent.futures.Executor` or a Dask client.

A Dask cluster is driven through the client's own futures, not through
``Client.get_executor()``: that wrapper copies each Dask future's outcome into a
``concurrent.futures.Future`` once, and when a worker dies just after a task finished, the
scheduler marks the finished task for recomputation and the wrapper reads the task's *result* as if
it were an exception triple (seen in CI with distributed 2026.11: ``ValueError: not enough values
to unpack``). A Dask future itself survives that: asked for its result, the client waits for the
recomputation. An executor from ``get_executor()`` is therefore unwrapped to its client.
"""

from __future__ import annotations

import concurrent.futures as cf
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["Remote", "dask_client"]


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

    def result(self, future: Any) -> Any:
        value = future.result()
        if self.client is not None:
            future.release()
        return value
