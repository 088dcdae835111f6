"""Benchmark: a parameter sweep on a local Dask cluster with 1 and 2 workers, and on a local process pool.

The sweep ``examples/sweeps/tunnel_stiffness.toml`` (5 x 5 grid points x 12 participants x 3 VSDS
trials = 900 trials; ``--quick``: a 2 x 2 x 2 x 1 subset). Each run: wall time, trials per second,
per worker, the scaling from 1 to 2 workers (speed-up and efficiency) and Dask's throughput as a share
of the pool's at the same worker count. The runs are interleaved (pool, Dask at one worker; pool, Dask
at two; ``--rounds`` times) and each figure is the median over rounds; the ratio is taken per round,
between two runs back to back. The results of every run are checked byte-identical. The Dask clusters
are started here, on 127.0.0.1 only (their start is not timed).

Run: ``python benchmarks/bench_sweep.py [--quick]``; writes ``benchmarks/results/bench_sweep.json``.
"""

from __future__ import annotations

import argparse
import statistics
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


def dask_run(config, workers: int) -> tuple[float, bytes]:
    """One sweep on a fresh local Dask cluster of ``workers`` worker processes (its start not timed)."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:  # fmt: skip
        client.wait_for_workers(workers)
        return timed(config, executor=client, workers=workers)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 2 x 2 grid, 2 participants, 1 trial, one round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the four runs (default 3)")
    args = parser.parse_args(argv)
    config = SweepConfig.load(CONFIG)
    rounds = 1 if args.quick else args.rounds
    if args.quick:
        config = SweepConfig.from_dict(
            {
                "sweep": {"subjects": 2, "trials": 1, "conditions": ["VS"], "population": "calibrated"},
                "grid": {k: v[:2] for k, v in config.grid.items()},
            }
        )
    n_trials = len(config.tasks()) * config.trials
    results: dict = {"machine": machine_info(), "backend": backend(), "config": str(CONFIG), "trials": n_trials,
                     "rounds": rounds, "runs": {}}  # fmt: skip
    try:
        import distributed  # noqa: F401

        have_dask = True
    except ImportError:
        have_dask = False
        print("bench_sweep: dask[distributed] is not installed; only the local pool was measured", file=sys.stderr)
    walls: dict[str, list[float]] = {}
    outputs = {}
    for r in range(rounds):  # interleaved: pool and Dask at one worker count run back to back, every round
        for workers in (1, 2):
            runs = {f"pool_{workers}": lambda w=workers: timed(config, jobs=w)}
            if have_dask:
                runs[f"dask_{workers}"] = lambda w=workers: dask_run(config, w)
            for name, run in runs.items():
                wall, outputs[name] = run()
                walls.setdefault(name, []).append(wall)
                print(f"round {r + 1}/{rounds} {name:7s} {wall:6.1f} s", flush=True)
    for name, w in walls.items():
        workers = int(name.rsplit("_", 1)[1])
        med = statistics.median(w)
        results["runs"][name] = {"workers": workers, "wall_s": med, "wall_s_all": w, "trials_per_s": n_trials / med,
                                 "trials_per_s_per_worker": n_trials / med / workers}  # fmt: skip
        r = results["runs"][name]
        print(f"{name:8s} {workers} worker(s): median {med:6.1f} s  {r['trials_per_s']:6.1f} trials/s  "
              f"({r['trials_per_s_per_worker']:.1f} per worker)")  # fmt: skip
    goals = {}
    for kind in ("pool", "dask"):
        if f"{kind}_2" in walls:
            speedup = results["runs"][f"{kind}_1"]["wall_s"] / results["runs"][f"{kind}_2"]["wall_s"]
            results[f"{kind}_speedup_1_to_2"] = speedup
            print(f"{kind}: speed-up from 1 to 2 workers {speedup:.2f}x (efficiency {speedup / 2:.0%})")
    for workers in (1, 2):
        if f"dask_{workers}" in walls:  # per round (the two ran back to back), then the median of the rounds
            ratios = [p / d for p, d in zip(walls[f"pool_{workers}"], walls[f"dask_{workers}"], strict=True)]
            ratio = statistics.median(ratios)
            results[f"dask_over_pool_throughput_{workers}"] = {"median": ratio, "rounds": ratios}
            goals[f"dask_within_10_percent_of_pool_at_{workers}"] = ratio >= 0.9
            print(f"Dask / pool throughput at {workers} worker(s): {ratio:.2f} (rounds: {', '.join(f'{x:.2f}' for x in ratios)})")
    first = next(iter(outputs.values()))
    results["identical_results"] = all(v == first for v in outputs.values())
    print(f"identical sweep.csv across all runs: {results['identical_results']}")
    results["goals"] = {"identical_results": results["identical_results"], **goals}
    print(f"goals: {results['goals']}")
    print(f"saved {save('bench_sweep', results)}")
    return 0 if results["identical_results"] else 1


if __name__ == "__main__":
    sys.exit(main())
