"""Wave 2's surfaces without lost data, silent results or tracebacks (issue 25): the cases of the survey
that are not a single CLI call (those are in ``bad_inputs/corpus.py``).

Tolerances: forces to 1e-12 N; "zero" is exactly 0.0.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from dsguide.cli import main
from dsguide.io import atomic_write_bytes, atomic_write_json, atomic_write_text, finite_json, nan_for_null


def run_cli(argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


# ---------------------------------------------------------------- data lost
@pytest.mark.slow
def test_no_command_replaces_the_results_of_an_earlier_run_without_force(tmp_path, capsys):
    out = tmp_path / "g"
    assert run_cli(["guidance", "--out", str(out), "--quiet"], capsys)[0] == 0
    before = (out / "guidance.json").read_bytes()
    code, err = run_cli(["guidance", "--out", str(out), "--quiet"], capsys)
    assert code == 2 and "holds the results of an earlier run (guidance.json); pass --force" in err and "Traceback" not in err
    assert (out / "guidance.json").read_bytes() == before
    assert run_cli(["guidance", "--out", str(out), "--quiet", "--force"], capsys)[0] == 0


@pytest.mark.parametrize(
    "command, files",
    [
        ("demo", ("report.html",)),
        ("demo", ("metrics.json",)),
        ("calibrate", ("population.toml",)),
        ("calibrate", ("calibration.json",)),
        ("analyze", ("stats.json",)),
        ("learn", ("learn.json",)),
    ],
)
def test_each_writer_refuses_an_earlier_result_before_any_work(tmp_path, capsys, command, files):
    from bad_inputs.corpus import demo_csv, good_rows, good_trials, trials

    out = tmp_path / "out"
    out.mkdir()
    for name in files:
        (out / name).write_text("an earlier result\n")
    (tmp_path / "d.csv").write_text(demo_csv(good_rows()))
    (tmp_path / "t.csv").write_text(trials(good_trials()))
    (tmp_path / "logs").mkdir()
    argv = {
        "demo": ["demo", "--out", str(out)],
        "calibrate": ["calibrate", str(tmp_path / "logs"), "--out", str(out)],
        "analyze": ["analyze", str(tmp_path / "t.csv"), "--out", str(out)],
        "learn": ["learn", str(tmp_path / "d.csv"), "--out", str(out)],
    }[command]
    t0 = time.perf_counter()
    code, err = run_cli([*argv, "--quiet"], capsys)
    assert code == 2 and f"({', '.join(files)}); pass --force" in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 30  # refused up front, not after the work
    assert all((out / n).read_text() == "an earlier result\n" for n in files)


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_atomic_writes_get_the_mode_the_umask_gives(tmp_path, umask):
    old = os.umask(umask)
    try:
        a = atomic_write_text(tmp_path / "a.txt", "x\n")
        b = atomic_write_bytes(tmp_path / "b.bin", b"x")
        plain = tmp_path / "plain.txt"
        plain.write_text("x\n")
    finally:
        os.umask(old)
    want = stat.S_IMODE(plain.stat().st_mode)
    assert want == 0o666 & ~umask
    assert stat.S_IMODE(a.stat().st_mode) == want and stat.S_IMODE(b.stat().st_mode) == want


def _strict(text):
    def refuse(name):
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)  # NaN, Infinity: what JSON.parse in a browser refuses


def test_json_results_hold_no_nan_a_strict_reader_refuses(tmp_path):
    data = {"W": math.nan, "p": [1.0, float("inf"), -math.inf, np.float64("nan"), np.float64(0.25)], "n": 3, "s": "x",
            "t": (math.nan, 2)}  # fmt: skip
    out = _strict(atomic_write_json(tmp_path / "r.json", data).read_text())
    assert out == {"W": None, "p": [1.0, None, None, None, 0.25], "n": 3, "s": "x", "t": [None, 2]}
    assert finite_json(data)["p"][4] == 0.25 and finite_json("NaN") == "NaN"  # a string stays a string
    back = nan_for_null(out["p"])
    assert back[0] == 1.0 and all(math.isnan(v) for v in back[1:4]) and back[4] == 0.25


def test_study_stats_json_is_strict_json(tmp_path, capsys):
    """Free mode's opposition is 0 in every trial: its Shapiro-Wilk W is NaN, written as null."""
    code, err = run_cli(["study", "--subjects", "3", "--trials", "1", "--jobs", "1", "--quiet", "--out", str(tmp_path / "s")],
                        capsys)  # fmt: skip
    assert code == 0, err
    stats = _strict((tmp_path / "s" / "stats.json").read_text())
    assert stats["metrics"]["opposition"]["normality"]["FR"]["W"] is None


def test_sigterm_during_export_leaves_no_partial_file(tmp_path):
    pytest.importorskip("mcap_ros2")
    from dsguide.teleop import TrialLog

    n = 200_000  # a long log: the export takes seconds
    t = np.arange(n) * 1e-3
    z = np.zeros((n, 2))
    TrialLog(t, z, z, z, z, z, z, np.ones(n, bool), np.zeros(n), np.zeros(n), np.zeros(n, int)).save(tmp_path / "l.csv")
    out = tmp_path / "l.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "dsguide", "export", str(tmp_path / "l.csv"), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    part = out.with_name(out.name + ".part")
    deadline = time.monotonic() + 120
    while not part.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    if proc.poll() is not None:
        pytest.skip("the export finished before it could be interrupted")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err and "interrupted; no partial export" in err, err
    assert not part.exists() and not out.exists()


# ---------------------------------------------------------------- tracebacks and silent results in the Python API
def test_a_device_that_fails_to_open_in_run_loop_is_an_error_not_a_traceback(fake):
    import os as _os

    from dsguide import FreeMode
    from dsguide.devices import ForceDimensionDevice, run_loop

    _os.environ["FAKE_FD_NO_DEVICE"] = "1"
    try:
        res = run_loop(FreeMode(2), ForceDimensionDevice(), seconds=0.1)
    finally:
        del _os.environ["FAKE_FD_NO_DEVICE"]
    assert res.outcome == "stopped" and "opening the device" in res.error and len(res.log) == 0


@pytest.mark.parametrize("seconds", [-1.0, 0.0, math.nan, True, "1"])
def test_run_loop_refuses_a_run_length_that_is_not_a_positive_time(seconds):
    from dsguide import FreeMode
    from dsguide.devices import SimulatedDevice, run_loop
    from dsguide.scene import default_scene

    with pytest.raises(ValueError, match="run_loop: seconds must be a positive number"):
        run_loop(FreeMode(2), SimulatedDevice(default_scene()), seconds=seconds)


def test_a_huge_finite_force_is_saturated_in_its_direction_not_zeroed(fake):
    from dsguide import backend
    from dsguide.devices import ForceDimensionDevice

    with ForceDimensionDevice(ramp_s=0.0, max_force=8.0) as dev:
        dev.read()
        out = dev.write_force([1e300, 1e300])
        np.testing.assert_allclose(out, [8.0 / math.sqrt(2)] * 2, rtol=0, atol=1e-12)
        assert dev.faults == 0
        out = dev.write_force([-1e300, 3e299])
        np.testing.assert_allclose(out / np.linalg.norm(out), np.array([-10.0, 3.0]) / math.sqrt(109), rtol=0, atol=1e-12)
        assert not dev.write_force([math.inf, 0.0]).any() and dev.faults == 1  # inf is not a force: zeroed
    if backend() == "native":  # the native adapter's force law: the same
        from dsguide.native import native_core

        cfg = ForceDimensionDevice(max_force=8.0, ramp_s=0.0).native_twin()
        applied, _, flags = native_core().dhd_force(cfg, np.zeros(3), np.zeros(3), np.zeros(3), np.array([1e300, 1e300]), 1.0)
        np.testing.assert_allclose(applied, [8.0 / math.sqrt(2)] * 2, rtol=0, atol=1e-12)
        assert flags == 0


@pytest.mark.parametrize("kind", ["native", "python"])
def test_set_hand_refuses_booleans_and_couplings_the_master_cannot_integrate(kind):
    from dsguide import FreeMode, backend
    from dsguide.rt import HapticLoop, PythonHapticLoop
    from dsguide.teleop import MasterDevice

    if kind == "native" and backend() != "native":
        pytest.skip("needs the native core")
    loop = (HapticLoop if kind == "native" else PythonHapticLoop)(FreeMode(2), MasterDevice(2), 1000.0)
    with pytest.raises(ValueError, match="booleans"):
        loop.set_hand([True, False], 100.0, 1.0)
    with pytest.raises(ValueError, match=r"unstable on the simulated master .* at most 300000 N/m"):
        loop.set_hand([0.0, 0.0], 1e12, 16.0)
    with pytest.raises(ValueError, match="stiffness must be a finite, non-negative number"):
        loop.set_hand([0.0, 0.0], math.nan, 1.0)
    loop.set_hand([0.0, 0.0], 300.0, 10.0)  # the app's coupling is fine


@pytest.mark.parametrize("budget", [math.nan, -1.0, 0.0, math.inf])
def test_a_loop_refuses_a_watchdog_budget_that_disables_it_or_always_trips(budget):
    from dsguide import FreeMode, backend
    from dsguide.rt import HapticLoop, PythonHapticLoop
    from dsguide.teleop import MasterDevice

    with pytest.raises(ValueError, match="budget must be a finite positive number of seconds"):
        PythonHapticLoop(FreeMode(2), MasterDevice(2), 1000.0, budget=budget)
    if backend() == "native":
        with pytest.raises(ValueError, match="budget must be a finite positive number of seconds"):
            HapticLoop(FreeMode(2), MasterDevice(2), 1000.0, budget=budget)


# ---------------------------------------------------------------- the server
def test_the_server_answers_binary_frames_and_boolean_coordinates_and_goes_on(tmp_path):
    pytest.importorskip("fastapi")
    from fastapi.testclient import TestClient

    from dsguide.app.server import create_app
    from dsguide.app.session import AppSession
    from dsguide.scene import default_scene

    s = AppSession(default_scene(), tmp_path)
    client = TestClient(create_app(s), base_url="http://127.0.0.1:8765")  # the Host of this machine
    with client, client.websocket_connect("ws://127.0.0.1:8765/ws") as ws:
        assert ws.receive_json()["type"] == "hello"

        def reply_to(send) -> dict:
            send()
            reply = ws.receive_json()
            while reply["type"] in ("state", "guidance", "role", "study"):
                reply = ws.receive_json()
            return reply

        reply = reply_to(lambda: ws.send_bytes(b"\x00\x01binary"))
        assert reply["type"] == "error" and "binary frames are not accepted" in reply["message"]
        reply = reply_to(lambda: ws.send_text(json.dumps({"type": "hand", "x": [True, False], "seq": 1})))
        assert reply["type"] == "error" and "valid number" in reply["message"]
        reply = reply_to(lambda: ws.send_text(json.dumps({"type": "ping", "t": 3.0})))
        assert reply == {"type": "pong", "t": 3.0} or (reply["type"] == "pong" and reply["t"] == 3.0)
    s.close()


def test_serve_warns_off_loopback(tmp_path, capsys, monkeypatch):
    from dsguide import jobs

    monkeypatch.setattr(jobs, "serve", lambda **kw: jobs.JobResult([], [], {}))
    assert main(["serve", "--host", "0.0.0.0", "--out", str(tmp_path), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning: listening on every interface" in err
    assert main(["serve", "--out", str(tmp_path), "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err


# ---------------------------------------------------------------- sweeps
def _tiny_sweep():
    from dsguide.study.sweep import SweepConfig

    return SweepConfig.from_dict(
        {"sweep": {"subjects": 1, "trials": 1, "conditions": ["FR"]}, "grid": {"k_perp": [1000.0, 1800.0]}}
    )


def test_a_sweep_that_failed_before_its_first_task_does_not_block_the_next(tmp_path):
    from dsguide.study.sweep import ROWS_FILE, run_sweep

    (tmp_path / ROWS_FILE).write_text("k_perp,task\n")  # what a sweep that failed early left: a header, no rows
    path = run_sweep(_tiny_sweep(), tmp_path, max_tasks=1)
    assert path.name == ROWS_FILE and len(path.read_text().splitlines()) > 1


def test_a_damaged_task_number_in_rows_csv_names_the_file_and_line(tmp_path):
    from dsguide.study.sweep import ROWS_FILE, run_sweep

    run_sweep(_tiny_sweep(), tmp_path, max_tasks=1)
    rows = tmp_path / ROWS_FILE
    lines = rows.read_text().splitlines()
    cells = lines[1].split(",")
    cells[lines[0].split(",").index("task")] = "abc"
    lines[1] = ",".join(cells)
    rows.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"rows\.csv, line 2: task 'abc' is not a task number"):
        run_sweep(_tiny_sweep(), tmp_path, resume=True)


def test_the_app_bounds_its_scene_and_the_rate_of_edits(tmp_path, monkeypatch):
    pytest.importorskip("pydantic")
    from dsguide.app import session as app_session
    from dsguide.app.protocol import parse_message
    from dsguide.app.session import MAX_BOXES, AppSession
    from dsguide.scene import default_scene

    s = AppSession(default_scene(), tmp_path)
    clock = [s._last_edit]  # the session's own clock, from its start
    monkeypatch.setattr(app_session.time, "monotonic", lambda: clock[0])

    def add(k: int) -> list[dict]:
        clock[0] += 1.0  # a second apart: under the rate limit
        box = {"type": "box_add", "name": f"b{k}", "min": [0.30 + 0.001 * k, -0.05], "max": [0.301 + 0.001 * k, -0.04]}
        return s.handle(parse_message(json.dumps(box)))

    existing = len(s.scene.boxes)
    for k in range(MAX_BOXES - existing):
        assert add(k)[0]["type"] == "scene"
    (refused,) = add(99)
    assert refused["type"] == "error" and f"the most it may have ({MAX_BOXES})" in refused["message"]
    assert len(s.scene.boxes) == MAX_BOXES
    clock[0] += 10.0
    replies = [s.handle(parse_message(json.dumps({"type": "box_delete", "index": 0})))[0] for _ in range(20)]  # at once
    applied = [r for r in replies if r["type"] == "scene"]
    assert len(applied) == app_session.EDIT_BURST  # a burst, then refused, not queued
    assert all("too many scene edits" in r["message"] for r in replies if r["type"] == "error")
    s.close()


def test_deeply_nested_json_is_refused_with_a_reason():
    pytest.importorskip("pydantic")
    from dsguide.app.protocol import ProtocolError, parse_message

    with pytest.raises(ProtocolError, match=r"nested too deeply|not JSON"):
        parse_message("[" * 5000 + "]" * 5000)


def test_a_goal_the_mujoco_arm_cannot_reach_is_refused_before_the_trial(tmp_path, capsys):
    pytest.importorskip("mujoco")
    from importlib import resources

    text = resources.files("dsguide.data").joinpath("default_scene.toml").read_text()
    (tmp_path / "s.toml").write_text(text + "\n[robot]\nbase = [0.0, -0.5, 0.0]\n")  # the start in reach, the goal not
    code, err = run_cli(
        ["teleop", "--scene", str(tmp_path / "s.toml"), "--robot", "mujoco", "--log", str(tmp_path / "t")], capsys
    )
    assert code == 2 and "the arm cannot reach the goal [0.4, 0.1]" in err and "Traceback" not in err
    assert not list(tmp_path.rglob("*.csv"))  # refused before the trial: no log


@pytest.mark.slow
def test_the_demos_progress_never_counts_past_its_total(tmp_path, capsys):
    import re

    assert main(["demo", "--out", str(tmp_path / "d")]) == 0
    counts = [tuple(map(int, m)) for m in re.findall(r"\[(\d+)/(\d+)\]", capsys.readouterr().err)]
    assert counts and all(k <= n for k, n in counts) and counts[-1][0] == counts[-1][1]


# ---------------------------------------------------------------- the newcomer
def test_the_command_line_starts_without_loading_the_heavy_libraries():
    code = (
        "import sys; from dsguide.cli import build_parser; build_parser(); import dsguide; "
        "print(','.join(m for m in ('scipy', 'matplotlib', 'dsguide.jobs', 'dsguide.control') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"dsguide --help imports {out}"
    import dsguide

    assert dsguide.VSDS.__name__ == "VSDS" and "VSDS" in dir(dsguide)  # the public names still resolve
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = dsguide.nope


def test_the_cli_choices_are_the_implementations():
    from dsguide import _names, jobs
    from dsguide.app import DEVICES
    from dsguide.bench.lasa import METHODS, SHAPES
    from dsguide.robots import ROBOTS

    assert (ROBOTS, DEVICES, METHODS, SHAPES) == (_names.ROBOTS, _names.APP_DEVICES, _names.LASA_METHODS, _names.LASA_SHAPES)
    assert jobs.TELEOP_CONTROLLERS == _names.TELEOP_CONTROLLERS


@pytest.mark.slow
def test_the_real_server_survives_a_burst_of_connections_and_binary_frames_without_a_traceback(tmp_path):
    pytest.importorskip("uvicorn")
    import re
    import threading

    from websockets.sync.client import connect

    proc = subprocess.Popen([sys.executable, "-m", "dsguide", "serve", "--port", "0", "--out", str(tmp_path), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if "open http://" in line:
                ready.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert ready.wait(120), "".join(lines)
        url = re.search(r"open (http://\S+)/", "".join(lines)).group(1).replace("http://", "ws://") + "/ws"
        with contextlib.ExitStack() as stack:  # 60 opened at once, closed at once, before their greeting is read
            for _ in range(60):
                stack.enter_context(connect(url, open_timeout=60))
        with connect(url, open_timeout=60, max_size=None) as ws:
            ws.send(b"\x00binary")
            replies = [json.loads(ws.recv(timeout=60)) for _ in range(8)]
            assert any(r["type"] == "error" and "binary frames" in r.get("message", "") for r in replies)
            ws.send("x" * 100_000)  # over 16 kB: an error reply, and the connection goes on
            seen = [json.loads(ws.recv(timeout=60)) for _ in range(8)]
            assert any(r["type"] == "error" and "bytes refused" in r.get("message", "") for r in seen)
            ws.send(json.dumps({"type": "ping", "t": 1.0}))
            assert any(json.loads(ws.recv(timeout=60))["type"] == "pong" for _ in range(30))
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    text = "".join(lines)
    assert "Traceback" not in text and "Exception" not in text, text


# ---------------------------------------------------------------- what a planted bug would break (issue 24's list)
def test_a_rows_csv_cut_inside_its_last_field_has_that_task_recomputed(tmp_path):
    from dsguide.study.sweep import ROWS_FILE, run_sweep

    cfg = _tiny_sweep()
    run_sweep(cfg, tmp_path, max_tasks=2)
    rows = tmp_path / ROWS_FILE
    text = rows.read_text()
    whole = text.rstrip("\n").splitlines()[-1]
    cut = text.rstrip("\n")[:-2]  # the last field cut short: the column count is still right, the newline is gone
    assert len(cut.splitlines()[-1].split(",")) == len(whole.split(","))
    rows.write_text(cut)
    last_task = whole.split(",")[cfg_task_column(cut)]
    path = run_sweep(cfg, tmp_path, resume=True)
    table = path.read_text().splitlines()
    header = table[0].split(",")
    again = [r for r in table[1:] if r.split(",")[header.index("task")] == last_task]
    assert again == [whole]  # the damaged task was run again (seeded: the same row), not kept cut short


def cfg_task_column(text: str) -> int:
    return text.splitlines()[0].split(",").index("task")


def test_a_resume_without_sweep_json_is_refused(tmp_path):
    from dsguide.study.sweep import CONFIG_FILE, run_sweep

    run_sweep(_tiny_sweep(), tmp_path, max_tasks=1)
    (tmp_path / CONFIG_FILE).unlink()
    with pytest.raises(ValueError, match=r"has no sweep\.json beside it"):
        run_sweep(_tiny_sweep(), tmp_path, resume=True)


def test_export_stamps_are_exact_past_one_second():
    from dsguide.export import messages
    from dsguide.teleop import TrialLog

    t = np.array([0.0, 0.999, 1.0, 1.001, 2.5, 3.0000004])
    z = np.zeros((t.size, 2))
    log = TrialLog(t, z, z, z, z, z, z, np.ones(t.size, bool), np.zeros(t.size), np.zeros(t.size), np.zeros(t.size, int))
    stamped = [(ns, msg["header"]["stamp"]) for topic, _, ns, msg in messages(log) if topic == "/master/pose"]
    assert [ns for ns, _ in stamped] == [round(x * 1e9) for x in t]  # rounded, not truncated (1.001 s differs)
    for ns, stamp in stamped:
        assert 0 <= stamp["nanosec"] < 1_000_000_000 and stamp["sec"] * 1_000_000_000 + stamp["nanosec"] == ns


def test_an_atomic_write_that_fails_leaves_no_temporary_file_and_the_old_content(tmp_path, monkeypatch):
    from dsguide import io as dio

    target = tmp_path / "result.json"
    target.write_text("old\n")
    made = []
    original = dio.tempfile.mkstemp

    def spy(*args, **kwargs):
        fd, name = original(*args, **kwargs)
        made.append(name)
        return fd, name

    def broken_fsync(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(dio.tempfile, "mkstemp", spy)
    monkeypatch.setattr(dio.os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="Input/output error"):
        atomic_write_bytes(target, b"new")
    assert made and os.path.dirname(made[0]) == str(tmp_path)  # the temporary file is made in the target's folder
    assert target.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_every_command_says_what_an_interruption_left():
    from dsguide.cli import RESUME_HINTS, build_parser

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = sorted(set(sub.choices) - set(RESUME_HINTS) - {"info"})
    assert not missing, f"Ctrl-C on {missing} would print 'interrupted; ' and nothing after it"


def test_a_resume_with_another_population_names_what_differs(tmp_path, capsys):
    args = ["study", "--subjects", "3", "--trials", "1", "--jobs", "1", "--quiet", "--out", str(tmp_path / "s")]
    code, err = run_cli([*args, "--population", "textbook"], capsys)
    assert code == 0, err
    code, err = run_cli([*args, "--population", "calibrated", "--resume"], capsys)
    assert code == 2 and "changed: population" in err
    assert "population.carry [0.0, 0.0] in the study, [1.0, 0.0] now" in err and "(and " in err and "{" not in err, err


def test_a_study_too_small_for_the_tests_prints_no_nan_and_a_closed_pipe_is_no_error(tmp_path):
    argv = [sys.executable, "-m", "dsguide", "study", "--subjects", "1", "--trials", "1", "--jobs", "1", "--quiet"]
    r = subprocess.run([*argv, "--out", str(tmp_path / "a")], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "nan" not in r.stdout.lower(), r.stdout  # undefined means are a dash, one subject's SD is left out
    assert "needs at least 3 complete subjects" in r.stdout
    # | head: the reader closed the summary before it was printed; the results are written all the same
    proc = subprocess.Popen([*argv, "--out", str(tmp_path / "b")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 0, err
    assert "Broken pipe" not in err and "Traceback" not in err, err
    assert (tmp_path / "b" / "stats.json").exists()
    # 2>&1 | head: the reader of the progress closed it: the work goes on to the end, then a resume says so
    proc = subprocess.Popen([*argv[:-1], "--out", str(tmp_path / "c")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=tmp_path)  # fmt: skip
    proc.stderr.close()
    out = proc.stdout.read().decode()
    assert proc.wait(timeout=300) == 0, out
    assert (tmp_path / "c" / "stats.json").exists() and (tmp_path / "c" / "report.html").exists()
    r = subprocess.run([*argv, "--resume", "--out", str(tmp_path / "c")], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0 and "8 of 8 trials were already in" in r.stdout, r.stdout + r.stderr


def test_a_resume_with_nothing_to_resume_says_so(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dsguide", "study", "--subjects", "1", "--trials", "1", "--jobs", "1", "--resume",
                        "--out", str(tmp_path / "typo")], capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "nothing to resume in" in r.stderr and "0 of 8 trials were already in" in r.stdout


def test_an_interruption_before_anything_was_written_says_so_and_leaves_no_folder(tmp_path, capsys, monkeypatch):
    import dsguide.jobs

    def interrupted(out, **kwargs):  # the study made its folder, then was stopped before its first trial
        os.makedirs(out, exist_ok=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(dsguide.jobs, "study", interrupted)
    code, err = run_cli(["study", "--out", str(tmp_path / "new")], capsys)
    assert code == 130 and "interrupted; nothing was written" in err and "replicates" not in err, err
    assert not (tmp_path / "new").exists()
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "trials.csv").write_text("x\n")
    code, err = run_cli(["study", "--replicates", "3", "--out", str(tmp_path / "old")], capsys)
    assert code == 130 and "finished trials are in" in err and "replicates/seed_<seed>" in err, err
