"""One BLAS thread in dsguide's hot paths and worker processes.

dsguide's linear algebra works on small matrices (a few hundred rows at most), where a
multi-threaded BLAS only adds synchronisation: on a loaded 2-core machine ``dsguide learn``
took 24.9 s with numpy's default of two threads and 12.3 s with one. :func:`single_blas_thread`
limits the BLAS (and OpenMP) pools with threadpoolctl, as a context manager or, called
plainly, for the rest of the process (worker processes).
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]


def single_blas_thread() -> threadpool_limits:
    """Limit the BLAS and OpenMP thread pools to one thread (a context manager; effective at once)."""
    return threadpool_limits(limits=1)
