"""One BLAS thread in dsguide's hot paths and worker processes.

dsguide's linear algebra works on small matrices (a few hundred rows at most), where a
multi-threaded BLAS only adds synchronisation: on a loaded 2-core machine ``dsguide learn``
took 24.9 s with numpy's default of two threads and 12.3 s with one. :func:`single_blas_thread`
limits the BLAS (and OpenMP) pools with threadpoolctl, as a context manager or, called
plainly, for the rest of the process (worker processes). :func:`usable_cpus` is the
command line's default number of worker processes.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread", "usable_cpus"]


def single_blas_thread() -> threadpool_limits:
    """Limit the BLAS and OpenMP thread pools to one thread (a context manager; effective at once)."""
    return threadpool_limits(limits=1)


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask: a SLURM allocation or ``taskset`` counts), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity on this platform (macOS)
        return max(1, os.cpu_count() or 1)
