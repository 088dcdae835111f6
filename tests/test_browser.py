"""The browser app in a real browser (issue 12): Debian's chromium driven by pytest-playwright.

A scripted mouse drags the robot; the server is ``dsguide serve`` in a subprocess (its own port,
its own output folder). Playwright's browser download is not used: chromium is launched from
``/usr/bin/chromium`` (``apt-get install chromium``; ``.ci/run`` installs it and sets
``DSGUIDE_REQUIRE_BROWSER=1``, so that a missing browser fails there instead of skipping).
"""

from __future__ import annotations

import csv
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

    def __init__(self, out: Path, *extra: str):
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dsguide", "serve", "--port", "0", "--out", str(out), "--trials", "1", *extra],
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
    points = np.asarray(points, dtype=float)
    n0 = len(events(page))
    xy = page.evaluate("(ps) => ps.map(p => window.dsguide.toScreen(p))", points.tolist())
    page.mouse.move(*xy[0])
    page.mouse.down()
    for k in range(1, len(points)):
        steps = max(1, int(np.linalg.norm(points[k] - points[k - 1]) / 0.004))
        for j in range(1, steps + 1):
            a = j / steps
            page.mouse.move(xy[k - 1][0] + a * (xy[k][0] - xy[k - 1][0]), xy[k - 1][1] + a * (xy[k][1] - xy[k - 1][1]))
            time.sleep(0.004 / speed)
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


def _study_steps(page, until_questionnaires: int | None = None):
    """Do what the study page asks until it is done (or ``until_questionnaires`` have been answered)."""
    answered = 0
    ref = reference(page)
    for _ in range(40):
        page.wait_for_function("window.dsguide.study !== null")
        step = page.evaluate("window.dsguide.study.step")
        if step["kind"] == "trial":
            n = page.evaluate("window.dsguide.events.length")
            page.click("#btn-study-trial")
            page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
            got = drag(page, ref, speed=0.4, hold=10.0)
            if "trial_end" not in got:
                page.click("#btn-stop")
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
