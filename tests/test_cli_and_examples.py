"""Smoke tests of every CLI command and every example."""

from __future__ import annotations

import json
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dsguide import Demonstration
from dsguide.cli import main

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("*.py"))


@pytest.mark.slow
def test_demo_writes_report_metrics_and_figures(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    figures = (
        "streamlines.png",
        "variance.png",
        "vsds_streamlines.png",
        "stiffness_profile.png",
        "stiffness_ellipses.png",
        "tunnel.png",
    )
    for name in ("report.html", "metrics.json", *figures):
        assert (out / name).stat().st_size > 0, name
    metrics = json.loads((out / "metrics.json").read_text())
    motion = metrics["motion"]
    assert motion["grid_convergence"] == 1.0
    assert motion["demonstrations"][0]["curve_to_demo_max_m"] < 0.015
    guidance = metrics["guidance"]
    assert guidance["release_rest_distance_to_goal_m"] < 0.01
    assert 0.3 <= guidance["tunnel_threshold"] <= 0.7
    assert "streamlines.png" in (out / "report.html").read_text()
    assert "training points" in capsys.readouterr().out


@pytest.mark.slow
def test_guidance_command(tmp_path):
    assert main(["guidance", "--out", str(tmp_path), "--quiet"]) == 0
    summary = json.loads((tmp_path / "guidance.json").read_text())
    assert summary["n_attractors"] >= 15 and (tmp_path / "tunnel.png").exists()


@pytest.mark.slow
def test_learn_from_files(tmp_path):
    t = np.linspace(0, 4, 400)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 4)
    pos = np.column_stack([0.4 * s, 0.1 * np.sin(np.pi * s)])
    Demonstration(t, pos, name="mine").save(tmp_path / "mine.csv")
    out = tmp_path / "out"
    assert main(["learn", str(tmp_path / "mine.csv"), "--attractor", "0.4", "0.0", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "learn.json").read_text())
    assert summary["n_training_points"] > 50
    assert (out / "streamlines.png").exists()


def test_cli_errors_are_clear_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x0,x1\n0,0,0\n1,nan,0\n")
    assert main(["learn", str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "NaN" in capsys.readouterr().err
    assert main(["learn", str(tmp_path / "missing.csv"), "--quiet"]) == 2


def test_a_user_error_is_one_line_and_a_bug_shows_its_traceback(capsys, monkeypatch):
    from dsguide import jobs
    from dsguide.errors import UserError

    def refuse(**_):
        raise UserError("scene.toml: field 'beta': must be positive")

    monkeypatch.setattr(jobs, "teleop", refuse)
    assert main(["teleop", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "dsguide teleop: error: scene.toml: field 'beta': must be positive"

    def bug(**_):
        return [1, 2][0] + int("not a number")  # a ValueError of dsguide's own making

    monkeypatch.setattr(jobs, "teleop", bug)
    assert main(["teleop", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal error" in err and "This is a bug in dsguide" in err


@pytest.mark.parametrize("device", ["haply", "forcedimension", "replay:trial.csv"])
def test_a_simulated_operator_on_a_real_device_is_refused_not_ignored(capsys, tmp_path, device):
    """--operator picks who holds the simulated master; on a real device or a replay it would do nothing."""
    with pytest.raises(SystemExit) as exc:
        main(["teleop", "--device", device, "--operator", "expert", "--log", str(tmp_path / "logs")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "--operator chooses who holds the simulated master" in err and device in err
    assert not (tmp_path / "logs").exists()  # refused before anything ran


def test_ros_arguments_belong_to_dsguide_ros2_and_a_missing_rclpy_is_one_clear_line(capsys, monkeypatch):
    with pytest.raises(SystemExit) as exc:
        main(["teleop", "--ros-args", "-p", "x:=1"])
    assert exc.value.code == 2 and "--ros-args is for `dsguide ros2`" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "rclpy", None)  # as on a machine without ROS 2
    assert main(["ros2", "--realtime", "off"]) == 2
    err = capsys.readouterr().err
    assert "needs rclpy" in err and "dsguide[ros2]" in err and "Traceback" not in err


def test_console_script_runs():
    res = subprocess.run([sys.executable, "-m", "dsguide", "--version"], capture_output=True, text=True, check=True)
    assert res.stdout.startswith("dsguide ")


def test_info_names_the_backend_and_the_real_time_loop(capsys):
    from dsguide import backend

    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert f"backend          {backend()}" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("real-time loop"))
    if backend() == "native":
        assert "granted" in line or "refused (" in line
    else:
        assert "no real-time promise" in line


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(path)])  # as `python examples/NAME.py`, not pytest's arguments
    runpy.run_path(str(path), run_name="__main__")
    if path.name == "user_study.py":  # run twice: it continues its own study instead of failing
        runpy.run_path(str(path), run_name="__main__")


BENCHMARKS = sorted((Path(__file__).parent.parent / "benchmarks").glob("bench_*.py"))


@pytest.mark.slow
@pytest.mark.parametrize("path", BENCHMARKS, ids=[p.name for p in BENCHMARKS])
def test_benchmark_runs_in_quick_mode(path, tmp_path):
    from dsguide import backend

    if path.name in ("bench_native.py", "bench_loop.py", "bench_fd_loop.py") and backend() != "native":
        pytest.skip("the native core is not built")
    if path.name == "bench_fd_loop.py" and __import__("importlib").util.find_spec("forcedimension_core") is None:
        pytest.skip("the Python loop of bench_fd_loop needs forcedimension-core")
    # a smoke test that the script runs and writes its JSON; the numbers are not checked here
    env = {**__import__("os").environ, "DSGUIDE_BENCH_OUT": str(tmp_path), "MPLBACKEND": "Agg"}
    subprocess.run([sys.executable, str(path), "--quick"], cwd=path.parent, env=env, check=True, capture_output=True, timeout=240)
    payload = json.loads((tmp_path / f"{path.stem}.json").read_text())
    assert "machine" in payload and "goals" in payload


@pytest.mark.slow
def test_demo_with_a_scene_file(tmp_path):
    scene = Path(__file__).parent.parent / "examples" / "scenes" / "lower_wall.toml"
    out = tmp_path / "out"
    assert main(["demo", "--scene", str(scene), "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scene"] == "lower wall"
    case = metrics["scenarios"]["refine_far_start"]
    assert case["before"]["reference_collides"] and not case["after"]["reference_collides"]
    assert (out / "logs" / "normal_trial.csv").exists()


def test_demo_rejects_a_malformed_scene(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene]\n[goal]\nposition = [0.4, 0.1]\n[starts]\n")
    assert main(["demo", "--scene", str(bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "starts.default" in capsys.readouterr().err
