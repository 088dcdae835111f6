"""Parameter sweeps (issue 13): the config, the same results on every executor, resume, a killed worker.

Equality here is byte equality of the sorted table ``sweep.csv``: every trial is seeded by its
subject, condition and number, and each worker uses one BLAS thread.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from dsguide.cli import main
from dsguide.study._remote import Remote, dask_client
from dsguide.study.sweep import SweepConfig, run_sweep, summarize

SMALL = {
    "sweep": {"name": "small", "subjects": 2, "trials": 2, "conditions": ["VS", "FR"], "population": "calibrated"},
    "grid": {"k_perp": [600.0, 1800.0], "device_mass": [0.3, 1.0]},
}


@contextlib.contextmanager
def local_cluster_client():
    """A client of a two-worker local Dask cluster (worker processes, loopback, no dashboard)."""
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


def small(**changes) -> SweepConfig:
    data = {"sweep": {**SMALL["sweep"], **changes.pop("sweep", {})}, "grid": changes.pop("grid", SMALL["grid"])}
    return SweepConfig.from_dict(data, "small.toml")


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(small(), out).read_bytes()


def test_config_grid_and_tasks():
    cfg = small()
    assert cfg.points() == [
        {"k_perp": 600.0, "device_mass": 0.3},
        {"k_perp": 600.0, "device_mass": 1.0},
        {"k_perp": 1800.0, "device_mass": 0.3},
        {"k_perp": 1800.0, "device_mass": 1.0},
    ]
    tasks = cfg.tasks()
    assert len(tasks) == 4 * 2 * 2 and [t.index for t in tasks] == list(range(16))
    cfg = SweepConfig.from_dict({"grid": {"population": {"speed": [0.05, 0.1]}, "tunnel_threshold": [0.3]}})
    assert set(cfg.grid) == {"population.speed", "tunnel_threshold"}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"grid": {"k_prep": [1.0]}}, r"grid\.k_prep': unknown parameter; did you mean 'k_perp'"),
        ({"grid": {"k_perp": []}}, "non-empty list of numbers"),
        ({"grid": {"k_perp": [1.0, 1.0]}}, "repeated values"),
        ({"grid": {"k_perp": [-5.0]}}, "must be positive"),
        ({"grid": {"tunnel_threshold": [1.5]}}, r"\(0, 1\]"),
        ({"grid": {"population": {"sped": [0.1]}}}, "did you mean 'population.speed'"),
        ({"grid": {}}, "at least one parameter"),
        ({"sweep": {"subject": 3}, "grid": {"k_perp": [1.0]}}, "did you mean 'subjects'"),
        ({"sweep": {"conditions": ["XX"]}, "grid": {"k_perp": [1.0]}}, "distinct conditions"),
        ({"sweep": {"trials": 0}, "grid": {"k_perp": [1.0]}}, "positive integer"),
    ],
)
def test_bad_configs_name_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        SweepConfig.from_dict(data, "bad.toml")


def test_a_config_file_that_is_not_toml(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[grid\n")
    with pytest.raises(ValueError, match=r"s\.toml: not valid TOML"):
        SweepConfig.load(p)


def test_summaries_reference_values():
    table = [
        {"k": 1.0, "condition": "VS", "subject": s, "success": w, "time_s": t, "jerk": 1.0, "effort": 2.0, "opposition": 0.0}
        for s, w, t in [(1, 1, 4.0), (1, 0, math.nan), (2, 1, 6.0), (2, 1, 8.0)]
    ]
    (row,) = summarize(table, {"k": [1.0]})
    assert row["success"] == 0.75 and row["n_trials"] == 4
    assert row["success_lo"] == pytest.approx(0.3006, abs=1e-4) and row["success_hi"] == pytest.approx(0.9544, abs=1e-4)
    # per-subject means 4 and 7: mean 5.5, t(0.975, 1) = 12.706, sd 2.1213 / sqrt(2) = 1.5
    assert row["time_s"] == 5.5
    assert row["time_s_hi"] - row["time_s"] == pytest.approx(12.7062 * 1.5, rel=1e-4)


@pytest.mark.slow
def test_a_pool_gives_the_serial_result(serial, tmp_path):
    assert run_sweep(small(), tmp_path, jobs=2).read_bytes() == serial


@pytest.mark.slow
def test_interrupted_and_resumed_equals_uninterrupted(serial, tmp_path):
    path = run_sweep(small(), tmp_path, max_tasks=5)
    assert path.name == "rows.csv" and not (tmp_path / "sweep.csv").exists()
    with (tmp_path / "rows.csv").open("a") as fh:
        fh.write("600.0,0.3,9,0,1,VS,1,12")  # a line torn by the interruption
    with pytest.raises(ValueError, match="--resume"):
        run_sweep(small(), tmp_path)
    with pytest.raises(ValueError, match="cannot resume with other parameters"):
        run_sweep(small(sweep={"seed": 1}), tmp_path, resume=True)
    assert run_sweep(small(), tmp_path, resume=True).read_bytes() == serial


@pytest.mark.slow
def test_a_killed_pool_worker_loses_no_trial(serial, tmp_path):
    killed = []

    def kill_one(done, total):
        if done == 3 and not killed:
            child = multiprocessing.active_children()[0]
            os.kill(child.pid, signal.SIGKILL)
            killed.append(child.pid)

    assert run_sweep(small(), tmp_path, jobs=2, progress=kill_one).read_bytes() == serial
    assert killed


@pytest.mark.slow
@pytest.mark.parametrize("how", ["client", "get_executor"])
def test_dask_cluster_with_a_worker_killed_mid_sweep(serial, tmp_path, how):
    with local_cluster_client() as client:
        pids = client.run(os.getpid)
        killed = []

        def kill_one(done, total):
            if done == 3 and not killed:
                pid = sorted(pids.values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        executor = client if how == "client" else client.get_executor()
        path = run_sweep(small(), tmp_path, executor=executor, workers=2, progress=kill_one)
        assert killed
    assert path.read_bytes() == serial


@pytest.mark.slow
def test_a_dask_result_whose_worker_dies_before_it_is_read_is_recomputed():
    # The race CI met through get_executor(): a task finished, its worker was killed before the result
    # was read, and the wrapper turned the recomputation into "ValueError: not enough values to unpack".
    distributed = pytest.importorskip("distributed")
    with local_cluster_client() as client:
        remote = Remote(client.get_executor())
        assert remote.client is client and Remote(client).client is client
        pids = client.run(os.getpid)
        f = remote.submit(sorted, [3, 1, 2])  # a list, as a task's rows are
        distributed.wait([f])
        (holder,) = client.who_has([f])[f.key]
        os.kill(pids[holder], signal.SIGKILL)
        assert remote.result(f) == [1, 2, 3]
        deadline = time.monotonic() + 10.0  # read results leave the cluster's memory (released asynchronously)
        while f.key in client.futures and time.monotonic() < deadline:
            time.sleep(0.01)
        assert f.key not in client.futures


def test_remote_runs_on_a_plain_executor():
    with ThreadPoolExecutor(2) as ex:
        remote = Remote(ex)
        assert remote.client is None and dask_client(ex) is None
        futures = {remote.submit(sorted, [i, -i]) for i in range(4)}
        done = remote.wait_first(futures)
        assert done and done <= futures
        assert sorted(remote.result(f) for f in futures) == sorted([-i, i] for i in range(4))


@pytest.mark.slow
def test_sweep_command_writes_table_summary_and_figure(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        '[sweep]\nsubjects = 2\ntrials = 1\nconditions = ["VS"]\n[grid]\nk_perp = [600, 1800]\ntunnel_threshold = [0.3, 0.6]\n'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(cfg), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "success by k_perp (VS)" in printed and "per second" in printed
    for name in ("sweep.csv", "summary.csv", "sweep.png", "sweep_summary.json"):
        assert (out / name).exists(), name
    assert len((out / "sweep.csv").read_text().splitlines()) == 1 + 4 * 2
    assert main(["sweep", str(cfg), "--out", str(out), "--quiet"]) == 2  # exists: refused without --resume
    assert "--resume" in capsys.readouterr().err


@pytest.mark.slow
def test_the_study_runs_on_a_dask_cluster_with_the_same_result(tmp_path):
    from dsguide.study.protocol import run_study

    local = run_study(tmp_path / "local", subjects=2, trials=1).read_bytes()
    with local_cluster_client() as client:
        remote = run_study(tmp_path / "dask", subjects=2, trials=1, jobs=2, executor=client.get_executor()).read_bytes()
        # the command line, through the scheduler's address
        assert main(["study", "--subjects", "2", "--trials", "1", "--scheduler", client.scheduler_info()["address"],
                     "--out", str(tmp_path / "cli"), "--quiet"]) == 0  # fmt: skip
    assert remote == local == (tmp_path / "cli" / "trials.csv").read_bytes()


@contextlib.contextmanager
def separate_cluster(tmp_path, workers: int = 2):
    """A Dask scheduler and ``workers`` workers, each its own process started from the command line on
    127.0.0.1, as a cluster's job script would start them; yields the scheduler's address."""
    distributed = pytest.importorskip("distributed")
    from conftest import as_from_a_shell, wait_until

    file = tmp_path / "scheduler.json"
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--scheduler-file", str(file), *common], preexec_fn=as_from_a_shell)]  # fmt: skip
    try:
        assert wait_until(lambda: file.exists() and file.stat().st_size > 0, 60), "the scheduler did not start"
        for _ in range(workers):
            worker = [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(file), "--nthreads", "1"]
            procs.append(subprocess.Popen([*worker, "--host", "127.0.0.1", *common], preexec_fn=as_from_a_shell))
        with distributed.Client(scheduler_file=str(file), timeout=60) as client:
            assert wait_until(lambda: len(client.scheduler_info(n_workers=-1)["workers"]) == workers, 120), "workers missing"
            yield client.scheduler.address, client
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_a_sweep_on_a_cluster_of_separate_processes_equals_the_serial_one(serial, tmp_path):
    """The path a SLURM user takes: scheduler and workers are separate processes (dask-jobqueue starts them the
    same way in its job scripts), and ``dsguide sweep --scheduler ADDRESS`` drives them."""
    cfg = tmp_path / "small.toml"
    cfg.write_text(
        '[sweep]\nname = "small"\nsubjects = 2\ntrials = 2\nconditions = ["VS", "FR"]\npopulation = "calibrated"\n'
        "[grid]\nk_perp = [600.0, 1800.0]\ndevice_mass = [0.3, 1.0]\n"
    )
    with separate_cluster(tmp_path) as (address, client):
        assert main(["sweep", str(cfg), "--scheduler", address, "--out", str(tmp_path / "out"), "--quiet"]) == 0
        held = client.run(lambda: len(__import__("dsguide.study._remote", fromlist=["SHARED"]).SHARED))  # left with the run
    assert (tmp_path / "out" / "sweep.csv").read_bytes() == serial
    assert set(held.values()) == {0}, held


def test_the_slurm_example_submits_one_core_one_thread_workers(capsys):
    """The documented SLURM path (examples/sweeps/slurm_sweep.py): its batch script, written by dask-jobqueue
    without submitting anything, starts one single-threaded worker per one-core job."""
    pytest.importorskip("dask_jobqueue", reason="the SLURM example needs dask-jobqueue (the slurm extra; the test extra has it)")
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "slurm_sweep.py"
    spec = importlib.util.spec_from_file_location("slurm_sweep", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cfg = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "tunnel_stiffness.toml"
    argv = [str(cfg), "--print-job-script", "--queue", "short", "--account", "lab", "--walltime", "00:30:00"]
    assert module.main([*argv, "--extra=--qos=low"]) == 0
    script = capsys.readouterr().out
    for line in ("#SBATCH -p short", "#SBATCH -A lab", "#SBATCH -t 00:30:00", "#SBATCH --qos=low", "#SBATCH --cpus-per-task=1"):
        assert line in script, line
    assert "distributed.cli.dask_worker" in script and "--nthreads 1" in script


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import dsguide.jobs.simulated as study_jobs

    monkeypatch.setattr(study_jobs, "DASK_TIMEOUT_S", 1.0)
    cfg = tmp_path / "s.toml"
    cfg.write_text("[grid]\nk_perp = [600]\n")
    assert main(["sweep", str(cfg), "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "no Dask scheduler reachable at tcp://127.0.0.1:9" in capsys.readouterr().err


def test_key_value_overrides_change_the_file_and_are_checked_like_it(tmp_path, capsys):
    """Reference: the overridden config equals the config written with those values; invariants: a grid scalar is a
    one-value grid, a bare word is a string; a bad override is one line naming it."""
    from dsguide.study.sweep import apply_overrides

    cfg = tmp_path / "s.toml"
    cfg.write_text('[sweep]\nsubjects = 2\ntrials = 1\nconditions = ["VS"]\n[grid]\nk_perp = [600, 1800]\n')
    got = SweepConfig.load(cfg, ["sweep.subjects=3", "grid.k_perp=[900, 1200, 1500]", "grid.beta=0.5"])
    want = SweepConfig.from_dict(
        {"sweep": {"subjects": 3, "trials": 1, "conditions": ["VS"]}, "grid": {"k_perp": [900, 1200, 1500], "beta": [0.5]}},
        "want",
        base=str(tmp_path),
    )
    assert got.subjects == want.subjects == 3 and got.grid == want.grid and got.points() == want.points()
    assert apply_overrides({"sweep": {}}, ["sweep.population=calibrated"]) == {"sweep": {"population": "calibrated"}}
    assert apply_overrides({}, ["grid.population.speed=[0.8, 1.2]"]) == {"grid": {"population.speed": [0.8, 1.2]}}
    for bad, message in [
        ("subjects=3", "expected TABLE.KEY=VALUE"),
        ("sweep.subjects", "expected TABLE.KEY=VALUE"),
        ("grid.k_prep=[1]", "unknown parameter; did you mean 'k_perp'"),
        ("sweep.subjects=-1", "sweep.subjects"),
    ]:
        out = tmp_path / f"out-{abs(hash(bad))}"
        assert main(["sweep", str(cfg), bad, "--out", str(out), "--quiet"]) == 2, bad
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    out = tmp_path / "run"
    assert main(["sweep", str(cfg), "grid.k_perp=[700]", "--out", str(out), "--quiet"]) == 0
    assert len((out / "sweep.csv").read_text().splitlines()) == 1 + 2  # one grid point x 2 subjects x 1 trial
    capsys.readouterr()
    assert main(["sweep", str(cfg), "grid.k_perp=[800]", "--out", str(out), "--resume", "--quiet"]) == 2  # other settings
    assert "cannot resume with other parameters (changed: grid)" in capsys.readouterr().err
