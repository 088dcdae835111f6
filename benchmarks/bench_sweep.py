"""Benchmark: a parameter sweep on a local Dask cluster with 1 and 2 workers, and on a local process pool.

The sweep ``examples/sweeps/tunnel_stiffness.toml`` (5 x 5 grid points x 12 participants x 3 VSDS
trials = 900 trials; ``--quick``: a 2 x 2 x 2 x 1 subset). Each run: wall time, trials per second,
per worker, and the scaling from 1 to 2 workers (speed-up and efficiency); the results of every run
are checked byte-identical. The Dask clusters are started here, on 127.0.0.1 only.

Run: ``python benchmarks/bench_sweep.py [--quick]``; writes ``benchmarks/results/bench_sweep.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from _timing import machine_info, save
from dsguide import backend
from dsguide.study.sweep import SweepConfig, run_sweep

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "tunnel_stiffness.toml"


def timed(config, **kw) -> tuple[float, bytes]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = run_sweep(config, tmp, **kw)
        return time.perf_counter() - t0, path.read_bytes()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 2 x 2 grid, 2 participants, 1 trial")
    args = parser.parse_args(argv)
    config = SweepConfig.load(CONFIG)
    if args.quick:
        config = SweepConfig.from_dict(
            {
                "sweep": {"subjects": 2, "trials": 1, "conditions": ["VS"], "population": "calibrated"},
                "grid": {k: v[:2] for k, v in config.grid.items()},
            }
        )
    n_trials = len(config.tasks()) * config.trials
    results: dict = {"machine": machine_info(), "backend": backend(), "config": str(CONFIG), "trials": n_trials, "runs": {}}
    outputs = {}
    for jobs in (1, 2):
        wall, outputs[f"pool_{jobs}"] = timed(config, jobs=jobs)
        results["runs"][f"pool_{jobs}"] = {"workers": jobs, "wall_s": wall, "trials_per_s": n_trials / wall}
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        print("bench_sweep: dask[distributed] is not installed; only the local pool was measured", file=sys.stderr)
    else:
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=None) as cluster, Client(cluster) as client:  # fmt: skip
                wall, outputs[f"dask_{workers}"] = timed(config, executor=client.get_executor(), workers=workers)
            results["runs"][f"dask_{workers}"] = {"workers": workers, "wall_s": wall, "trials_per_s": n_trials / wall}
    for name, r in results["runs"].items():
        r["trials_per_s_per_worker"] = r["trials_per_s"] / r["workers"]
        print(f"{name:8s} {r['workers']} worker(s): {r['wall_s']:6.1f} s  {r['trials_per_s']:6.1f} trials/s  "
              f"({r['trials_per_s_per_worker']:.1f} per worker)")  # fmt: skip
    for kind in ("pool", "dask"):
        if f"{kind}_2" in results["runs"]:
            speedup = results["runs"][f"{kind}_1"]["wall_s"] / results["runs"][f"{kind}_2"]["wall_s"]
            results[f"{kind}_speedup_1_to_2"] = speedup
            print(f"{kind}: speed-up from 1 to 2 workers {speedup:.2f}x (efficiency {speedup / 2:.0%})")
    first = next(iter(outputs.values()))
    results["identical_results"] = all(v == first for v in outputs.values())
    print(f"identical sweep.csv across all runs: {results['identical_results']}")
    results["goals"] = {"identical_results": results["identical_results"]}
    print(f"saved {save('bench_sweep', results)}")
    return 0 if results["identical_results"] else 1


if __name__ == "__main__":
    sys.exit(main())
