"""The bad-input corpus (issue 14): every case gives a clear error naming the problem and where, and no traceback."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from bad_inputs.corpus import CLI_CASES, SCENE, demo_csv, good_rows, good_trials, make, trials
from dsguide import (
    VSDS,
    ConvergenceError,
    Damping,
    Demonstration,
    GaussianProcess,
    LinearDS,
    Tunnel,
    WorkspaceMapping,
    integrate,
)
from dsguide.cli import main
from dsguide.scene import Scene, SceneError
from dsguide.study.tables import read_trials
from dsguide.teleop import MasterDevice


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("name, files, argv, code, pattern", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_case(tmp_path, capsys, name, files, argv, code, pattern):
    make(tmp_path, files)
    args = [a.replace("{dir}", str(tmp_path)) for a in argv]
    got, err = run_cli(args, capsys)
    assert got == code, err
    assert re.search(pattern, err), f"{name}: {err!r} does not match {pattern!r}"
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", " ", "["))]  # usage, progress
    assert len(lines) == 1 and re.match(r"dsguide \w+: error: ", lines[0]), f"{name}: one message line, got {err!r}"


def test_metrics_never_replaces_or_truncates_a_file(tmp_path, capsys):
    from bad_inputs.corpus import BAD_LOG_ROWS, log, log_rows

    make(tmp_path, {"logs/a.csv": log(log_rows()), "logs/b.csv": log(BAD_LOG_ROWS), "logs/c.csv": log(log_rows())})
    out = tmp_path / "m.csv"
    code, err = run_cli(["metrics", str(tmp_path / "logs"), "--out", str(out)], capsys)
    assert code == 2 and "b.csv, line 13" in err
    assert not out.exists(), "a bad log half-way must leave no partial table"
    (tmp_path / "logs" / "b.csv").unlink()
    assert run_cli(["metrics", str(tmp_path / "logs"), "--out", str(out)], capsys)[0] == 0
    first = out.read_text()
    assert first.count("\n") == 3
    assert run_cli(["metrics", str(tmp_path / "logs"), "--out", str(out)], capsys)[0] == 2  # exists: refused
    assert out.read_text() == first
    assert run_cli(["metrics", str(tmp_path / "logs"), "--out", str(out), "--force"], capsys)[0] == 0


def test_a_utf8_bom_is_accepted_everywhere(tmp_path):
    bom = "\ufeff"
    (tmp_path / "d.csv").write_text(bom + demo_csv(good_rows()), encoding="utf-8")
    assert Demonstration.load(tmp_path / "d.csv").n_samples == 50
    (tmp_path / "t.csv").write_text(bom + trials(good_trials()), encoding="utf-8")
    rows, metrics = read_trials(tmp_path / "t.csv")
    assert len(rows) == 12 and metrics == ["time_s", "jerk"]
    (tmp_path / "s.toml").write_text(bom + SCENE, encoding="utf-8")
    assert Scene.load(tmp_path / "s.toml").name.startswith("box reaching")


def test_npz_errors_never_suggest_unsafe_loading(tmp_path, capsys):
    from bad_inputs.corpus import CLI_CASES as cases

    for name, files, argv, _, _ in cases:
        if not name.endswith("npz"):
            continue
        make(tmp_path / name, files)
        _, err = run_cli([a.replace("{dir}", str(tmp_path / name)) for a in argv], capsys)
        assert "allow_pickle" not in err and "pickle=True" not in err, err


def test_no_traceback_from_the_console_script(tmp_path):
    """The installed entry point, in a fresh process, for one case of each category."""
    bad = tmp_path / "d.csv"
    bad.write_text("t,x0\n0,nan\n1,1\n")
    for argv in (
        ["learn", str(bad), "--out", str(tmp_path / "o")],
        ["study", "--jobs", "0"],
        ["metrics", str(tmp_path / "none")],
    ):
        proc = subprocess.run([sys.executable, "-m", "dsguide", *argv], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr and proc.stderr.startswith(("dsguide", "usage")), proc.stderr


def test_an_unwritable_output_fails_before_the_work(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    code, err = run_cli(["demo", "--out", str(tmp_path / "f" / "sub")], capsys)
    assert code == 2 and "cannot write" in err
    assert "[1/" not in err, "the output is checked before the first stage starts (not after 50 s of work)"


# ---------------------------------------------------------------- the Python API
def test_gp_remove_refuses_a_float_index():
    gp = GaussianProcess().fit(np.random.default_rng(0).uniform(0, 0.2, (5, 2)), np.arange(5.0))
    with pytest.raises(TypeError, match="integers"):
        gp.remove(1.5)
    assert gp.n_points == 5


def test_integrate_from_far_away_fails_fast():
    base = LinearDS([0.4, 0.1], gain=np.diag([0.4, 0.5]))  # anisotropic: no straight shortcut
    calls = []

    class Counted:  # the same DS, counting its evaluations
        attractor, max_speed = base.attractor, base.max_speed

        def __call__(self, x):
            calls.append(1)
            return base(x)

    with pytest.raises(ConvergenceError, match=r"1e\+03 m from the attractor.*speed cap 0\.2"):
        integrate(Counted(), [1000.0, 0.1])
    assert not calls, "it fails before the first step, not after the 200,000-step cap"


def test_device_with_a_nan_force_stays_finite():
    dev = MasterDevice(2)
    dev.reset([0.0, 0.0])
    for _ in range(10):
        dev.step([math.nan, 0.0])
    assert np.isfinite(dev.x).all() and dev.faults == 10


@pytest.mark.parametrize(
    "make_bad, error, pattern",
    [
        (lambda: VSDS(LinearDS([0.4, 0.1]), [0.0, 0.0]), TypeError, "mapping must be a WorkspaceMapping"),
        (lambda: Damping(-1.0, 2.0), ValueError, "Damping: along must be a finite non-negative"),
        (lambda: Tunnel(b1=0.1, b2=0.2), ValueError, r"Tunnel: the threshold range"),
        (lambda: Tunnel(enabled="no"), TypeError, "Tunnel: enabled must be True or False"),
        (lambda: WorkspaceMapping(0.0, [0.0, 0.0]), ValueError, "beta must be positive"),
        (
            lambda: Demonstration([0.0, 1.0, 2.0], [[0, 0], [np.nan, 1], [1, 1]], name="mine"),
            ValueError,
            r"demonstration 'mine': positions contain NaN or inf \(first at sample 1\)",
        ),
        (
            lambda: Scene.from_toml(SCENE.replace("beta = 0.3333333333333333", "beta = -1")),
            SceneError,
            "mapping.beta': must be positive",
        ),
        (lambda: MasterDevice(2).reset([0.0, np.inf]), ValueError, "x0 must be a finite vector"),
    ],
    ids=[
        "vsds-without-mapping",
        "negative-damping",
        "tunnel-range",
        "tunnel-flag",
        "mapping-beta",
        "demo-nan",
        "scene-beta",
        "device-reset",
    ],
)
def test_api_errors(make_bad, error, pattern):
    with pytest.raises(error, match=pattern):
        make_bad()


def test_data_without_within_subject_variation_give_a_reason_not_a_crash(tmp_path, capsys):
    (tmp_path / "t.csv").write_text(trials(good_trials()))  # time = 10 + subject in every condition
    code, err = run_cli(["analyze", str(tmp_path / "t.csv"), "--out", str(tmp_path / "o")], capsys)
    assert code == 0, err
    import json

    stats = json.loads((tmp_path / "o" / "stats.json").read_text())
    assert stats["metrics"]["time_s"]["test"] is None and "undefined" in stats["metrics"]["time_s"]["reason"]


def test_a_huge_study_streams_its_plan(tmp_path):
    """--subjects 100000 --trials 100: the plan (40 million trials) is never built in memory."""
    import tracemalloc

    from dsguide.study.protocol import iter_schedule, n_trials

    assert n_trials(100_000, 100) == 100_000 * 4 * 101
    tracemalloc.start()
    first = [s for _, s in zip(range(5), iter_schedule(100_000, 100, 0), strict=False)]
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(first) == 5 and peak < 5e6  # bytes: a lazy generator, not 40 M specs


def test_blas_runs_one_thread_inside_dsguide_jobs():
    from threadpoolctl import threadpool_info

    from dsguide._threads import single_blas_thread

    with single_blas_thread():
        assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")


def test_long_commands_report_progress(tmp_path, capsys):
    (tmp_path / "t.csv").write_text(trials(good_trials()))
    code, err = run_cli(["analyze", str(tmp_path / "t.csv"), "--out", str(tmp_path / "o")], capsys)
    assert code == 0 and "[1/2]" in err and "[2/2]" in err
    code, err = run_cli(["analyze", str(tmp_path / "t.csv"), "--out", str(tmp_path / "o2"), "--quiet"], capsys)
    assert code == 0 and err == ""


def test_a_corrupt_json_result_file_names_the_file_and_line(tmp_path):
    from dsguide.io import read_json

    (tmp_path / "r.json").write_text('{\n  "a": 1,\n  "b": \n}\n')
    with pytest.raises(ValueError, match=r"r\.json, line 4: the results file is not JSON"):
        read_json(tmp_path / "r.json", "results file")
