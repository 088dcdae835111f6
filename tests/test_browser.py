"""The browser app in a real browser (issue 12): Debian's chromium driven by pytest-playwright.

A scripted mouse drags the robot; the server is ``dsguide serve`` in a subprocess (its own port,
its own output folder). Playwright's browser download is not used: chromium is launched from
``/usr/bin/chromium`` (``apt-get install chromium``; ``.ci/run`` installs it and sets
``DSGUIDE_REQUIRE_BROWSER=1``, so that a missing browser fails there instead of skipping).
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("playwright")

from dsguide import backend, jobs
from dsguide.teleop.trial import TrialLog
from page_pointer import press_along

CHROMIUM = os.environ.get("DSGUIDE_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    if os.environ.get("DSGUIDE_REQUIRE_BROWSER"):
        raise RuntimeError(f"DSGUIDE_REQUIRE_BROWSER is set but there is no chromium at {CHROMIUM} (apt-get install chromium)")
    pytest.skip("no chromium (apt-get install chromium)", allow_module_level=True)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="session")
def browser_type_launch_args():
    return {"executable_path": CHROMIUM, "args": ["--no-sandbox", "--disable-gpu"], "headless": True}


@pytest.fixture(scope="session")
def browser_context_args():
    return {"viewport": {"width": 1400, "height": 820}}


class Server:
    """``dsguide serve`` in a subprocess on a free port."""

    def __init__(self, out: Path, *extra: str, port: int = 0):
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dsguide", "serve", "--port", str(port), "--out", str(out), "--trials", "1", *extra],
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.time() + 60
        self.url = None
        while time.time() < deadline and self.url is None:
            line = self.proc.stderr.readline()
            if not line and self.proc.poll() is not None:
                raise RuntimeError(f"dsguide serve exited with {self.proc.returncode}")
            m = re.search(r"open (http://\S+/)", line)
            if m:
                self.url = m.group(1)
        assert self.url, "dsguide serve did not start"

    def alive(self) -> bool:
        with urllib.request.urlopen(self.url + "api/status", timeout=5) as r:
            return json.loads(r.read())["ok"] is True

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path / "app")
    yield s
    s.stop()


def open_page(page, server):
    page.goto(server.url)
    page.wait_for_function("window.dsguide && window.dsguide.guidance && window.dsguide.hello")
    return page


def events(page) -> list[str]:
    return page.evaluate("window.dsguide.events.map(e => e.type)")


def drag(page, points, speed=0.3, hold=6.0, until="trial_end"):
    """Press on the first point and move through ``points`` (robot frame) at ``speed`` [m/s]; hold the last."""
    n0 = len(events(page))
    press_along(page, points, speed)
    deadline = time.time() + hold
    while time.time() < deadline and until not in events(page)[n0:]:
        time.sleep(0.05)
    page.mouse.up()
    return events(page)[n0:]


def reference(page) -> np.ndarray:
    ref = np.asarray(page.evaluate("window.dsguide.guidance.reference"))
    goal = np.asarray(page.evaluate("window.dsguide.scene.goal"))
    return np.vstack([ref[::4], goal, goal + [0.0, -0.015]])  # press a little into the target, as a person would


@pytest.mark.skipif(backend() != "native", reason="the app on a Force Dimension device runs the native loop")
def test_a_force_dimension_device_in_the_hand_moves_the_robot_on_the_page(page, fake_lib, tmp_path):
    # the server (a subprocess) loads the fake SDK through FDSDK, which the fixture set; the guidance alone moves
    # the fake's handle (no hand on it), and the page draws the robot where the device is
    fake_lib.fakeReset(33)
    server = Server(tmp_path / "app", "--device", "forcedimension")
    try:
        open_page(page, server)
        assert page.locator("#loopinfo").inner_text().startswith("Force Dimension device")
        page.click("#btn-start")
        page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && window.dsguide.state.t > 0.5")
        start = np.asarray(page.evaluate("window.dsguide.scene.starts.default"))
        # the device's force ramps up over its first moments and a loaded machine stretches them: wait for the motion
        page.wait_for_function(
            "(() => { const s = window.dsguide.state, a = window.dsguide.scene.starts.default;"
            " return s && s.robot && Math.hypot(s.robot[0] - a[0], s.robot[1] - a[1]) > 1e-3; })()",
            timeout=60_000,
        )
        robot = np.asarray(page.evaluate("window.dsguide.state.robot"))
        assert np.linalg.norm(robot - start) > 1e-3 and 0.0 < page.evaluate("window.dsguide.state.force_norm") <= 10.0
        if "trial_end" not in events(page):
            page.click("#btn-stop")
        page.wait_for_function("window.dsguide.events.some(e => e.type === 'trial_end')")
    finally:
        server.stop()
    (log,) = (tmp_path / "app" / "logs").glob("*.csv")
    meta = TrialLog.load(log).meta
    assert meta["device"] == "Force Dimension device" and meta["operator"] == "person (Force Dimension device)"


def test_the_page_loads_and_draws_the_guidance(page, server):
    open_page(page, server)
    assert page.title().startswith("dsguide")
    assert page.locator("#conn").inner_text() == "connected"
    assert page.locator("input[name=ctrl]").count() == 4
    assert len(page.evaluate("window.dsguide.guidance.reference")) > 50
    assert len(page.evaluate("window.dsguide.guidance.tunnel")) >= 1
    assert "training points" in page.locator("#model-info").inner_text()
    assert server.alive()


def test_a_drag_along_the_reference_under_vsds_reaches_the_goal_and_metrics_score_it(page, server, tmp_path):
    open_page(page, server)
    page.click("#btn-start")
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && window.dsguide.state.trial.waiting")
    assert "press on the robot" in page.locator("#banner").inner_text().lower()  # nothing runs before the hand takes it
    got = drag(page, reference(page))
    assert "trial_end" in got
    end = page.evaluate("window.dsguide.events.filter(e => e.type === 'trial_end').pop()")
    assert end["outcome"] == "goal", end
    assert "goal" in page.locator("#last-trial").inner_text()
    result = jobs.metrics(server.out / "logs", tmp_path / "metrics.csv")
    rows = list(csv.DictReader(open(result.outputs[0])))
    assert len(rows) == 1 and rows[0]["success"] in ("1", "True")


def test_pushing_out_of_the_tunnel_switches_guidance_off(page, server):
    open_page(page, server)
    page.click("#btn-start")
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
    ref = np.asarray(page.evaluate("window.dsguide.guidance.reference"))
    k = len(ref) // 4
    got = drag(page, np.vstack([ref[: k + 1 : 4], ref[k] + [0.15, -0.10]]), hold=3.0, until="tunnel_left")
    assert "tunnel_left" in got
    page.wait_for_function("window.dsguide.state && window.dsguide.state.active === false")
    assert page.locator("#r-active").inner_text() == "off"
    assert "you left the tunnel" in page.locator("#banner").inner_text()
    page.click("#btn-stop")


def test_a_drawn_new_path_changes_the_model(page, server):
    open_page(page, server)
    points_before = page.evaluate("window.dsguide.guidance.points")
    page.check("#refine")
    page.click("#btn-start")
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
    start = page.evaluate("window.dsguide.scene.starts.default")
    lower = [
        start,
        [0.0, 0.16],
        [0.08, 0.21],
        [0.16, 0.26],
        [0.26, 0.285],
        [0.33, 0.275],
        [0.40, 0.22],
        [0.40, 0.10],
        [0.40, 0.085],
    ]
    got = drag(page, lower, speed=0.2, hold=8.0, until="model_updated")
    assert "tunnel_left" in got and "model_updated" in got
    upd = page.evaluate("window.dsguide.events.filter(e => e.type === 'model_updated').pop()")
    assert upd["removed"] > 0 and upd["added"] > 0
    page.wait_for_function(f"window.dsguide.guidance.points === {points_before - upd['removed'] + upd['added']}")  # redrawn
    assert re.search(r"\d+ points removed, \d+ added", page.locator("#messages").inner_text())


def test_malformed_messages_are_rejected_and_the_server_keeps_running(page, server):
    open_page(page, server)
    for raw in [
        '{"type": "rm -rf"}',
        "not json",
        '{"type": "hand", "x": [1e300, 0]}',
        '{"type": "study_start", "participant": "../../etc/passwd"}',
    ]:
        page.evaluate("(raw) => window.dsguide.send(raw)", raw)
    page.wait_for_function("window.dsguide.errors.length >= 4")
    errors = page.evaluate("window.dsguide.errors")
    assert any("unknown message type" in e for e in errors) and any("not JSON" in e for e in errors)
    assert page.locator(".msg.error").count() >= 4  # shown to the person
    n = len(page.evaluate("window.dsguide.rtts"))
    page.wait_for_function(f"window.dsguide.rtts.length > {n}")  # pings still answered
    assert server.alive()


def click_then(page, selector: str, event: str) -> None:
    """Click ``selector`` and wait for the server's next ``event`` message."""
    n = page.evaluate("window.dsguide.events.length")
    page.click(selector)
    page.wait_for_function(f"window.dsguide.events.slice({n}).some(e => e.type === '{event}')")


def open_study(page, server, code: str) -> None:
    """The experimenter opens the study tab and starts (or resumes) participant ``code``."""
    open_page(page, server)
    page.click("#tabs button[data-tab=study]")
    page.fill("#participant", code)
    click_then(page, "#btn-study", "study")


def answer_questionnaire(page, step: dict, k: int) -> None:
    """Move every TLX slider (to 20 + 10 k), choose in every pair, and answer the guidance questions when asked."""
    for i in range(6):
        page.locator("#tlx-scales input[type=range]").nth(i).fill(str(20 + 10 * k))
    for j in range(15):
        page.check(f"input[name=pair-{j}] >> nth={j % 2}")
    assert page.locator("#gq-block").is_visible() == step["guided"]
    if step["guided"]:
        for q in range(3):
            page.check(f"input[name=gq-{q}] >> nth={(q + k) % 5}")


def _study_steps(page, until_questionnaires: int | None = None, answered: int = 0):
    """Do what the study page asks until it is done (or ``until_questionnaires`` have been answered; ``answered``
    counts those answered before, which sets the answers given)."""
    ref = reference(page)
    for _ in range(40):
        page.wait_for_function("window.dsguide.study !== null")
        step = page.evaluate("window.dsguide.study.step")
        if step["kind"] == "trial":
            n = page.evaluate("window.dsguide.events.length")
            page.click("#btn-study-trial")
            try:
                page.wait_for_function(f"window.dsguide.events.slice({n}).some(e => e.type === 'trial_started')")
            except Exception:
                raise AssertionError(
                    f"no trial started: {page.evaluate('[window.dsguide.errors, window.dsguide.role, window.dsguide.study]')}"
                ) from None
            got = drag(page, ref, speed=0.4, hold=10.0)
            if "trial_end" not in got:
                page.click("#btn-study-stop")
            page.wait_for_function(f"window.dsguide.events.slice({n}).some(e => e.type === 'study')")
        elif step["kind"] == "questionnaire":
            if until_questionnaires is not None and answered == until_questionnaires:
                return answered
            answer_questionnaire(page, step, answered)
            click_then(page, "#questionnaire button[type=submit]", "questionnaire_saved")
            answered += 1
        elif step["kind"] == "preference":
            page.check("input[name=pref] >> nth=0")
            click_then(page, "#preference button[type=submit]", "study")
        else:
            return answered
    raise AssertionError("the study did not finish")


def test_a_short_study_killed_midway_resumes_and_its_tables_are_analysed(page, tmp_path):
    out = tmp_path / "app"
    first = Server(out)
    try:
        open_study(page, first, "P01")
        assert _study_steps(page, until_questionnaires=1) == 1  # familiarisation, a condition, its questionnaire
    finally:
        first.kill()  # kill -9 mid-study
    answered = (out / "study" / "questionnaires.csv").read_text()
    assert answered.count("\n") == 2
    second = Server(out)
    try:
        open_study(page, second, "P01")
        assert page.evaluate("window.dsguide.study.resumed")
        assert "resumed" in page.locator("#study-step").inner_text()
        _study_steps(page)
        assert "complete" in page.locator("#study-step").inner_text()
    finally:
        second.stop()
    study = out / "study"
    assert (study / "questionnaires.csv").read_text().startswith(answered)  # the answers given before the kill survive
    trials = list(csv.DictReader(open(study / "trials.csv")))
    assert len(trials) == 8
    quests = list(csv.DictReader(open(study / "questionnaires.csv")))
    assert sorted(r["condition"] for r in quests) == ["FL", "FR", "OL", "VS"]
    tables = [str(study / "trials.csv"), "--questionnaires", str(study / "questionnaires.csv")]
    tables += ["--preferences", str(study / "preferences.csv")]
    cmd = [sys.executable, "-m", "dsguide", "analyze", *tables, "--out", str(tmp_path / "analysis"), "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "analysis" / "stats.json").read_text())


# ---------------------------------------------------------------- issue 20: each finding, in a real browser
def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def status(server) -> dict:
    with urllib.request.urlopen(server.url + "api/status", timeout=5) as r:
        return json.loads(r.read())


def wait_for(check, seconds: float = 30.0, what: str = "condition"):
    deadline = time.time() + seconds
    while time.time() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what} not met within {seconds} s")


def press_and_move(page, points, speed=0.3):
    """Press on the first point and move through the others (robot frame); the button stays down."""
    xy = page.evaluate("(ps) => ps.map(p => window.dsguide.toScreen(p))", np.asarray(points, dtype=float).tolist())
    page.mouse.move(*xy[0])
    page.mouse.down()
    for a, b in itertools.pairwise(xy):
        for j in range(1, 6):
            page.mouse.move(a[0] + j / 5 * (b[0] - a[0]), a[1] + j / 5 * (b[1] - a[1]))
            time.sleep(0.01 / speed)


def test_closing_the_tab_mid_trial_records_no_trial(page, server):
    open_page(page, server)
    page.click("#btn-start")
    press_and_move(page, reference(page)[:6])
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && !window.dsguide.state.trial.waiting")
    page.wait_for_function("window.dsguide.state.t > 0.3")  # it has logged: one ended before its first sample leaves no log
    page.close()  # mid-drag, mid-trial
    wait_for(lambda: not status(server)["trial"], what="the trial to end")
    wait_for(lambda: list((server.out / "logs" / "void").glob("*.csv")), what="its log (written after the trial ends)")
    assert list((server.out / "logs").glob("*.csv")) == []  # no goal, no 3.33 s, no effort 0
    (void,) = (server.out / "logs" / "void").glob("*.csv")
    assert TrialLog.load(void).meta["void"] == "the page that controlled the trial went away"


def test_hands_off_a_study_trial_does_not_begin_and_letting_go_voids_it(page, server):
    open_study(page, server, "P01")
    step = page.evaluate("window.dsguide.study.step")
    page.click("#btn-study-trial")
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && window.dsguide.state.trial.waiting")
    start = page.evaluate("window.dsguide.scene.starts.default")
    t0 = time.time()
    while time.time() - t0 < 4.0:  # longer than VSDS alone needs to reach the goal (3.1-3.3 s): nothing moves
        assert page.evaluate("window.dsguide.state.trial.waiting") and page.evaluate("window.dsguide.state.robot") == start
        time.sleep(0.2)
    assert "press on the robot" in page.locator("#banner").inner_text().lower()
    press_and_move(page, [start, [start[0] + 0.01, start[1] + 0.01]])
    page.wait_for_function("!window.dsguide.state.trial.waiting")
    page.mouse.up()  # lets go, and stays off
    page.wait_for_function("window.dsguide.events.some(e => e.type === 'trial_end' && e.outcome === 'void')", timeout=15000)
    assert "void" in page.locator("#banner").inner_text().lower()
    page.wait_for_function(f"window.dsguide.study.step.done === {step['done']}")  # the same step again
    assert not (server.out / "study" / "trials.csv").exists()
    (row,) = list(csv.DictReader(open(server.out / "study" / "void.csv")))
    assert "off the handle" in row["reason"] and row["subject"] == "P01"


def test_a_reload_mid_drag_leaves_no_ghost_handle(page, server):
    open_page(page, server)
    page.click("#btn-start")
    ref = reference(page)
    press_and_move(page, ref[:8])
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && !window.dsguide.state.trial.waiting")
    page.wait_for_function("window.dsguide.state.t > 0.3")
    page.reload()  # the mouse button still down on the old page
    open_page(page, server)
    page.wait_for_function("window.dsguide.role === 'control'")
    page.mouse.up()
    assert not status(server)["trial"]
    page.click("#btn-start")
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
    time.sleep(1.0)  # a second in which a ghost handle would pull the robot
    assert page.evaluate("window.dsguide.state.trial.waiting") is True
    assert page.evaluate("window.dsguide.state.robot") == page.evaluate("window.dsguide.scene.starts.default")
    page.click("#btn-stop")
    (void,) = wait_for(lambda: list((server.out / "logs" / "void").glob("*.csv")), what="the reloaded trial's void log")
    assert "went away" in TrialLog.load(void).meta["void"]


def test_two_tabs_one_controls_the_other_watches(page, server):
    open_page(page, server)
    page.wait_for_function("window.dsguide.role === 'control'")
    other = page.context.new_page()
    open_page(other, server)
    other.wait_for_function("window.dsguide.role === 'watch'")
    assert "watching" in other.locator("#role").inner_text()
    assert other.locator("#btn-start").is_disabled()
    page.click("#btn-start")
    other.wait_for_function("window.dsguide.events.length >= 0 && window.dsguide.state && window.dsguide.state.trial")
    other.evaluate("window.dsguide.send({type: 'stop_trial'})")  # around the disabled button: still refused
    other.wait_for_function("window.dsguide.errors.some(e => e.includes('another page has the controls'))")
    assert status(server)["trial"]  # A's trial goes on
    page.click("#btn-stop")
    page.close()
    other.wait_for_function("window.dsguide.role === 'control'")
    assert not other.locator("#btn-start").is_disabled()
    other.close()


def test_a_page_of_another_origin_cannot_connect(page, server, tmp_path):
    import http.server
    import threading

    (tmp_path / "evil").mkdir()
    (tmp_path / "evil" / "index.html").write_text("<!doctype html><title>elsewhere</title>")
    handler = lambda *a, **k: http.server.SimpleHTTPRequestHandler(*a, directory=str(tmp_path / "evil"), **k)  # noqa: E731
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        page.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
        ws_url = server.url.replace("http://", "ws://") + "ws"
        got = page.evaluate(
            """(url) => new Promise((done) => {
                const ws = new WebSocket(url); const seen = [];
                ws.onmessage = (e) => { seen.push(JSON.parse(e.data).type);
                  ws.send(JSON.stringify({type: "start_trial", controller: "VS"})); };
                ws.onclose = () => done({opened: seen.length > 0, seen});
                setTimeout(() => done({opened: seen.length > 0, seen, timeout: true}), 5000);
            })""",
            ws_url,
        )
    finally:
        evil.shutdown()
    assert got["opened"] is False and got["seen"] == [], got
    assert server.alive() and not status(server)["trial"]


def test_a_binary_frame_is_refused_and_the_page_goes_on(page, server):
    open_page(page, server)
    page.evaluate("window.dsguide.ws.send(new Uint8Array([1, 2, 3]))")
    page.wait_for_function("window.dsguide.errors.some(e => e.includes('binary frames are not accepted'))")
    n = len(page.evaluate("window.dsguide.rtts"))
    page.wait_for_function(f"window.dsguide.rtts.length > {n}")
    assert server.alive()


def test_answers_given_while_the_server_is_down_are_kept_and_saved_when_it_is_back(page, tmp_path):
    out, port = tmp_path / "app", free_port()
    first = Server(out, port=port)
    second = None
    try:
        open_study(page, first, "P01")
        _study_steps(page, until_questionnaires=0)  # up to the first questionnaire
        step = page.evaluate("window.dsguide.study.step")
        assert step["kind"] == "questionnaire"
        first.kill()
        page.wait_for_function("document.querySelector('#conn').textContent.startsWith('disconnected')")
        answer_questionnaire(page, step, 0)
        page.click("#questionnaire button[type=submit]")
        page.wait_for_function("!document.querySelector('#pending').classList.contains('hidden')")
        assert "not yet saved" in page.locator("#pending").inner_text()
        assert page.locator("#questionnaire").is_visible()  # the form is not cleared
        assert not (out / "study" / "questionnaires.csv").exists()
        second = Server(out, port=port)  # the same folder and port: the page reconnects by itself
        page.wait_for_function("document.querySelector('#pending').classList.contains('hidden')", timeout=30000)
        (row,) = list(csv.DictReader(open(out / "study" / "questionnaires.csv")))
        assert row["subject"] == "P01" and row["condition"] == step["condition"] and row["mental"] == "20.0"
        page.wait_for_function("window.dsguide.study.step.kind === 'trial'")  # the participant goes on from there
        page.reload()  # and a reload shows the same step again
        page.wait_for_function("window.dsguide.study && window.dsguide.study.step && window.dsguide.study.step.kind === 'trial'")
    finally:
        first.stop()
        if second is not None:
            second.stop()


def _protocol(page, out: Path, *, faults: bool) -> None:
    """A whole participant through the counterbalanced protocol (trials = 1); with ``faults`` a reload mid-trial
    and a server kill on the way."""
    port = free_port()
    server = Server(out, port=port)
    try:
        open_study(page, server, "P07")
        if faults:
            _study_steps(page, until_questionnaires=0)
            answer_questionnaire(page, page.evaluate("window.dsguide.study.step"), 0)
            click_then(page, "#questionnaire button[type=submit]", "questionnaire_saved")
            page.wait_for_function("window.dsguide.study.step.kind === 'trial'")
            page.click("#btn-study-trial")  # a reload in the middle of a trial
            press_and_move(page, reference(page)[:6])
            page.wait_for_function("!window.dsguide.state.trial.waiting")
            page.reload()
            page.mouse.up()
            open_page(page, server)
            page.wait_for_function("window.dsguide.study && window.dsguide.study.participant === 'P07'")
            page.click("#btn-study-trial")  # then a kill in the middle of the next one
            press_and_move(page, reference(page)[:6])
            page.wait_for_function("!window.dsguide.state.trial.waiting")
            server.kill()
            page.mouse.up()
            server = Server(out, port=port)
            page.wait_for_function(
                "window.dsguide.study && window.dsguide.study.participant === 'P07' && window.dsguide.role === 'control'",
                timeout=30000,
            )
        _study_steps(page, answered=1 if faults else 0)
        assert "complete" in page.locator("#study-step").inner_text()
    finally:
        server.stop()


def test_a_whole_participant_with_a_reload_and_a_kill_gives_the_tables_of_a_run_without_faults(page, tmp_path):
    clean, faulty = tmp_path / "clean", tmp_path / "faulty"
    _protocol(page, clean, faults=False)
    _protocol(page, faulty, faults=True)
    design = ("subject", "condition", "trial", "kind", "order", "seed")

    def table(folder, name, columns=None):
        rows = list(csv.DictReader(open(folder / "study" / name)))
        return sorted(tuple(r[c] for c in (columns or r)) for r in rows)

    assert table(faulty, "trials.csv", design) == table(clean, "trials.csv", design)
    assert len(table(clean, "trials.csv")) == 8
    assert table(faulty, "questionnaires.csv") == table(clean, "questionnaires.csv")  # the same answers, none lost
    assert table(faulty, "preferences.csv") == table(clean, "preferences.csv")
    voids = list(csv.DictReader(open(faulty / "study" / "void.csv")))
    assert sorted(v["reason"] for v in voids) == ["the page that controlled the trial went away",
                                                   "the server stopped during the trial (killed or crashed)"]  # fmt: skip
    assert not (clean / "study" / "void.csv").exists()
    for folder in (clean, faulty):
        study = folder / "study"
        cmd = [sys.executable, "-m", "dsguide", "analyze", str(study / "trials.csv"), "--questionnaires",
               str(study / "questionnaires.csv"), "--preferences", str(study / "preferences.csv"),
               "--out", str(folder / "analysis"), "--quiet"]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr


def test_teaching_a_way_under_a_new_block_in_the_browser_clears_the_reference(page, server):
    open_page(page, server)
    points0 = page.evaluate("window.dsguide.guidance.points")
    page.click("#tabs button[data-tab=scene]")
    page.click("#btn-add-box")
    a, b = page.evaluate("[window.dsguide.toScreen([0.10, 0.45]), window.dsguide.toScreen([0.20, 0.33])]")
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move(*b, steps=8)
    page.mouse.up()
    page.wait_for_function("window.dsguide.guidance.reference_collides === true")
    page.click("#tabs button[data-tab=guide]")
    page.check("#refine")
    under = [[-0.047, 0.151], [0.0, 0.21], [0.06, 0.25], [0.12, 0.27], [0.20, 0.275], [0.26, 0.30], [0.34, 0.31], [0.42, 0.29],
             [0.42, 0.20],             [0.40, 0.10], [0.40, 0.085]]  # fmt: skip
    page.click("#btn-start")
    got = drag(page, under, speed=0.2, hold=8.0, until="model_updated")
    assert "model_updated" in got
    # the finding: one try takes the reference out of the block (taught from the tunnel exit, three left it through)
    page.wait_for_function("Math.max(...window.dsguide.guidance.reference.map(p => p[1])) < 0.33 - 0.01")
    page.click("#tabs button[data-tab=demo]")  # a demonstration, then back to the scene's
    page.click("#btn-demo")
    lower = [[-0.047, 0.151], [0.0, 0.30], [0.15, 0.30], [0.30, 0.30], [0.40, 0.25], [0.40, 0.10], [0.40, 0.085]]
    assert "model_learned" in drag(page, lower, speed=0.25, hold=6.0, until="model_learned")
    page.click("#btn-reset-model")
    page.wait_for_function(f"window.dsguide.guidance.points === {points0}")


def test_keyboard_alone_runs_a_trial_and_the_layout_fits_800x600(page, server):
    page.set_viewport_size({"width": 800, "height": 600})
    open_page(page, server)
    for selector in ("#btn-start", "#canvas", "#tabs button[data-tab=study]"):  # reachable and visible at 800x600
        box = page.locator(selector).bounding_box()
        assert box and box["x"] >= 0 and box["x"] + box["width"] <= 800 and box["y"] < 600, (selector, box)
    page.focus("input[name=ctrl][value=FR]")
    page.keyboard.press("Space")  # free mode, from the keyboard: the keys alone move the robot
    page.focus("#btn-start")
    page.keyboard.press("Enter")  # Start trial
    page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && window.dsguide.state.trial.waiting")
    page.focus("#canvas")
    page.keyboard.press("Space")  # takes the handle where the robot is: the trial begins
    page.wait_for_function("!window.dsguide.state.trial.waiting")
    start = np.asarray(page.evaluate("window.dsguide.scene.starts.default"))
    for _ in range(8):
        page.keyboard.press("ArrowRight")
    page.wait_for_function(f"window.dsguide.state.robot[0] > {start[0] + 0.02}")  # the robot follows the keys
    page.keyboard.press("Space")  # lets go
    page.focus("#btn-stop")
    page.keyboard.press("Enter")
    page.wait_for_function("window.dsguide.events.some(e => e.type === 'trial_end')")
    page.click("#tabs button[data-tab=study]")
    labels = page.evaluate("[...document.querySelectorAll('#tlx-scales input')].map(i => i.getAttribute('aria-labelledby'))")
    labelled = len(labels) == 6 and all(page.locator(f"#{name}").count() == 1 for name in labels)
    assert labelled and page.locator("label[for=participant]").count() == 1


def test_a_frame_beyond_the_limit_closes_only_that_connection(page, server):
    open_page(page, server)
    page.evaluate("window.dsguide.ws.send('x'.repeat(2 * 1024 * 1024))")  # beyond 1 MiB: uvicorn closes with 1009
    page.wait_for_function("document.querySelector('#conn').textContent.startsWith('disconnected')", timeout=10000)
    page.wait_for_function("document.querySelector('#conn').textContent === 'connected'", timeout=15000)  # and back
    assert server.alive()


def test_an_unanswered_item_is_never_saved_as_an_answer(page, server):
    open_study(page, server, "P03")
    _study_steps(page, until_questionnaires=0)
    step = page.evaluate("window.dsguide.study.step")
    assert step["kind"] == "questionnaire" and step["guided"] == (step["condition"] != "FR")
    for i in range(6):
        page.locator("#tlx-scales input[type=range]").nth(i).fill("40")
    for j in range(14):  # pair 15 left blank
        page.check(f"input[name=pair-{j}] >> nth=0")
    if step["guided"]:
        page.check("input[name=gq-0] >> nth=3")  # Q2 and Q3 left blank
    n = len(page.evaluate("window.dsguide.errors"))
    page.click("#questionnaire button[type=submit]")
    assert "pair 15" in page.locator(".msg.error").first.inner_text()
    if step["guided"]:
        assert "Q2, Q3" in page.locator(".msg.error").first.inner_text()
    assert page.locator("#pending").is_hidden() and not (server.out / "study" / "questionnaires.csv").exists()
    assert len(page.evaluate("window.dsguide.errors")) == n  # nothing was even sent
    answer_questionnaire(page, step, 0)
    click_then(page, "#questionnaire button[type=submit]", "questionnaire_saved")
    (row,) = list(csv.DictReader(open(server.out / "study" / "questionnaires.csv")))
    assert row["pair_15"] != "" and (row["q2"] != "") == step["guided"]
