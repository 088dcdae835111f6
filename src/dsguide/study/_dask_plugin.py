"""The Dask worker plugin that gives every worker a run's shared context once (imported with Dask only).

It also keeps freed memory for the next trial while the run lasts (:mod:`dsguide._memory`): a
nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536``, under which a trial ran 1.6x slower
than in a plain process; the teardown puts the worker's thresholds back.
"""

from __future__ import annotations

import contextlib
import pickle
from collections.abc import Iterator

from distributed.diagnostics.plugin import WorkerPlugin

from .._memory import keep_freed_memory, restore_malloc_thresholds
from .._threads import single_blas_thread
from ._remote import SHARED

__all__ = ["SharedContext", "install_shared"]


class SharedContext(WorkerPlugin):
    """On each worker (present or joining later): one BLAS thread, and the run's context unpickled once
    into the worker's ``SHARED`` cache; removed again when the run unregisters the plugin."""

    def __init__(self, key: str, blob: bytes):
        self.key, self.blob = key, blob

    def setup(self, worker) -> None:
        single_blas_thread()  # for the worker process; dsguide's matrices are small (see dsguide._threads)
        keep_freed_memory()
        SHARED.put(self.key, pickle.loads(self.blob))

    def teardown(self, worker) -> None:
        SHARED.discard(self.key)
        restore_malloc_thresholds()


@contextlib.contextmanager
def install_shared(client, key: str, blob: bytes) -> Iterator[None]:
    """The plugin registered on ``client``'s cluster for the duration (its workers hold the context)."""
    name = f"dsguide-shared-{key}"
    client.register_plugin(SharedContext(key, blob), name=name)
    try:
        yield
    finally:
        with contextlib.suppress(Exception):  # a cluster already gone has nothing to unregister
            client.unregister_worker_plugin(name)
