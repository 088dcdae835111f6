"""Keep freed memory for the next trial: glibc's trim and mmap thresholds for dsguide's own processes.

A simulated trial allocates and frees its log arrays (megabytes) every time. With glibc's defaults
the heap is trimmed as soon as such an array is freed at its top, and an array above the mmap
threshold is mapped and unmapped on every use, so each trial starts by page-faulting fresh memory.
Dask's workers have it worse: a nanny sets ``MALLOC_TRIM_THRESHOLD_=65536``, which also pins the mmap
threshold at 128 KiB. Measured here (``benchmarks/bench_sweep.py``, docs/performance.md): a sweep task
of three trials took 114 ms in a Dask worker and 61 ms in a plain process; a 144-trial sweep ran in
3.3-3.6 s with glibc's defaults and in 2.8-3.0 s with :func:`keep_freed_memory`.

:func:`keep_freed_memory` raises both thresholds with ``mallopt``: arrays up to 16 MiB come from
the heap, and up to 64 MiB of free heap is kept. It is called by the command line, by dsguide's
worker processes and by its Dask plugin for the length of a run; a library user's own process is
left alone. Not glibc (macOS, Windows, musl): nothing changes.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["GLIBC_MMAP_THRESHOLD", "KEEP_MMAP_THRESHOLD", "KEEP_TRIM_THRESHOLD", "keep_freed_memory", "malloc_thresholds",
           "restore_malloc_thresholds"]  # fmt: skip

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
"""glibc's ``mallopt`` parameters (``malloc.h``)."""
KEEP_TRIM_THRESHOLD = 64 << 20
KEEP_MMAP_THRESHOLD = 16 << 20
"""Arrays up to 16 MiB come from the heap, and up to 64 MiB of free heap is kept."""
GLIBC_MMAP_THRESHOLD = 128 << 10
"""glibc's initial mmap and trim thresholds."""


def malloc_thresholds(trim: int, mmap: int) -> bool:
    """Set glibc's trim and mmap thresholds [bytes]; False where there is no ``mallopt`` (not glibc)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_TRIM_THRESHOLD, int(trim))) and bool(mallopt(M_MMAP_THRESHOLD, int(mmap)))


def keep_freed_memory() -> bool:
    """Raise the thresholds for simulated work (module docstring); False where it cannot."""
    return malloc_thresholds(KEEP_TRIM_THRESHOLD, KEEP_MMAP_THRESHOLD)


def restore_malloc_thresholds() -> bool:
    """Back to the process's start: ``MALLOC_TRIM_THRESHOLD_`` if set (a Dask worker's), else glibc's 128 KiB."""
    trim = os.environ.get("MALLOC_TRIM_THRESHOLD_", "")
    return malloc_thresholds(int(trim) if trim.isdigit() else GLIBC_MMAP_THRESHOLD, GLIBC_MMAP_THRESHOLD)
