"""Timing helpers shared by the benchmarks: medians and spreads, machine info, JSON output."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy
from threadpoolctl import threadpool_limits

RESULTS = Path(__file__).parent / "results"
BLAS_THREADS = 1
"""Both dsguide and its peers are timed with one BLAS thread: small matrices, a shared noisy machine."""
_LIMITS = threadpool_limits(limits=BLAS_THREADS)  # for the whole benchmark process, peers included


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "blas_threads": BLAS_THREADS,
    }
    try:
        import sklearn

        info["scikit-learn"] = sklearn.__version__
    except ImportError:
        pass
    return info


def measure(fn: Callable[[], object], *, repeat: int = 15, number: int = 1, warmup: int = 2) -> dict:
    """Time ``fn`` ``repeat`` times (each a loop of ``number`` calls); per-call seconds.

    Returns median, the interquartile range and the minimum, in seconds per call.
    """
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t) / number)
    return summarise(samples)


def measure_each(calls: list[Callable[[], object]]) -> dict:
    """Time each call once (for operations that change state, prepared in advance)."""
    samples = []
    for fn in calls:
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return summarise(samples)


def summarise(samples: list[float]) -> dict:
    q = statistics.quantiles(samples, n=4) if len(samples) >= 2 else [samples[0]] * 3
    return {"median_s": statistics.median(samples), "iqr_s": q[2] - q[0], "min_s": min(samples), "n": len(samples)}


def save(name: str, payload: dict) -> Path:
    """Write ``name.json`` to ``benchmarks/results`` (or ``$DSGUIDE_BENCH_OUT`` when set, e.g. by the smoke test)."""
    out = Path(os.environ.get("DSGUIDE_BENCH_OUT", RESULTS))
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    path.write_text(json.dumps(payload, indent=2))
    return path


def fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.2f} ms"
    return f"{seconds:8.2f} s "
