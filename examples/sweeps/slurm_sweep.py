"""Run a sweep (or a tune) on a SLURM cluster: dask-jobqueue submits the Dask workers as batch jobs.

    pip install "dsguide[slurm]"
    python examples/sweeps/slurm_sweep.py examples/sweeps/tunnel_stiffness.toml --workers 32 \
        --queue normal --account mylab --walltime 02:00:00 --out tunnel-sweep

Run it on the login node (or in a small job of its own): the scheduler runs in this process, each
worker is one SLURM job with one core and one thread (dsguide's tasks are single-threaded Python and
native code; more threads per worker only share a GIL). The sweep is the same as `dsguide sweep
CONFIG --scheduler ADDRESS`: finished tasks are in OUT/rows.csv as they finish, a worker whose job
ends (walltime, preemption) loses no finished task, and `--resume` continues after an interruption.
`--print-job-script` shows the batch script without submitting anything.
"""

from __future__ import annotations

import argparse
import shutil
import sys

from dask_jobqueue import SLURMCluster

from dsguide import jobs


def make_cluster(args) -> SLURMCluster:
    """One core, one thread and ``--memory`` per worker job; the scheduler on this host."""
    return SLURMCluster(
        queue=args.queue,
        account=args.account,
        cores=1,  # one Dask thread per job (worker --nthreads 1)
        processes=1,
        memory=args.memory,
        walltime=args.walltime,
        job_extra_directives=args.extra or [],
        scheduler_options={"dashboard_address": None},
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", help="the sweep's TOML file (or the tune's, with --tune N)")
    p.add_argument("--workers", type=int, default=16, help="worker jobs to submit (default 16)")
    p.add_argument("--queue", help="SLURM partition (-p)")
    p.add_argument("--account", help="SLURM account (-A)")
    p.add_argument("--memory", default="2GB", help="memory per worker job (default 2GB)")
    p.add_argument("--walltime", default="02:00:00", help="walltime per worker job (default 02:00:00)")
    p.add_argument("--extra", action="append", help="another #SBATCH directive, e.g. --extra=--qos=short (repeatable)")
    p.add_argument("--tune", type=int, metavar="N", help="run `dsguide tune` with N candidates instead of a sweep")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    p.add_argument("--out", default="dsguide-sweep", help="output folder")
    p.add_argument("--print-job-script", action="store_true", help="print the worker's batch script and exit")
    args = p.parse_args(argv)
    from dsguide.study.sweep import SweepConfig
    from dsguide.study.tune import TuneConfig

    (TuneConfig if args.tune else SweepConfig).load(args.config)  # a bad file fails here, before any job is submitted
    if not args.print_job_script and shutil.which("sbatch") is None:
        p.error("no sbatch on this machine: run this on a SLURM login node (or --print-job-script to see the job)")
    with make_cluster(args) as cluster:
        if args.print_job_script:
            print(cluster.job_script())
            return 0
        cluster.scale(jobs=args.workers)
        print(
            f"scheduler at {cluster.scheduler_address}; {args.workers} worker jobs asked of SLURM (squeue shows them); "
            "the sweep starts on the first that runs",
            flush=True,
        )
        if args.tune:
            result = jobs.tune(args.config, args.out, n_trials=args.tune, scheduler=cluster.scheduler_address)
        else:
            result = jobs.sweep(args.config, args.out, scheduler=cluster.scheduler_address, resume=args.resume)
        for label, value in result.rows:
            print(f"{label:>12}  {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
