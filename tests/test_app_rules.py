"""The browser study's rules (issue 20), without a browser: nothing recorded that did not happen,
nothing lost, nobody else at the controls. Each test names the finding it guards; the browser
tests (tests/test_browser.py) repeat the ones a page can show.

Real time: the session's live loop runs; waits are bounded by conditions (``until``), never fixed.
"""

from __future__ import annotations

import csv
import json
import os
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")

from conftest import wait_until
from dsguide.app.protocol import ProtocolError, parse_message
from dsguide.app.session import GRAB_RADIUS, HANDS_OFF_LIMIT_S, AppSession
from dsguide.app.study import StudyRecorder
from dsguide.ds.store import load_model, model_digest
from dsguide.scene import default_scene
from dsguide.study.questionnaires import TLX_PAIRS, TLX_SCALES
from dsguide.teleop.trial import TrialLog
from test_app import answers, drag, msg


@pytest.fixture
def app(tmp_path):
    s = AppSession(default_scene(), tmp_path, study_trials=1)
    yield s
    s.close()


def run_frames(session, until, timeout: float = 20.0) -> list[dict]:
    """Call ``frame`` at ~100 Hz until ``until(events)`` holds (bounded); returns the events."""
    events, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        events += session.frame()[1]
        if until(events):
            return events
        time.sleep(0.01)
    raise AssertionError(f"condition not met within {timeout} s; events {[e['type'] for e in events]}")


def rows(path) -> list[dict]:
    return list(csv.DictReader(open(path))) if path.exists() else []


def ended(events) -> bool:
    return any(e["type"] == "trial_end" for e in events)


# ---------------------------------------------------------------- recorded but never performed
def test_an_untouched_guided_trial_does_not_begin_and_leaves_nothing(app):
    """Hands off: VSDS alone would reach the goal in ~3 s; the trial waits for the hand instead."""
    started = app.handle(msg(type="start_trial", controller="VS"))[0]
    assert started["waiting"] is True
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:  # a second of frames with no hand: nothing moves, nothing ends
        state, events = app.frame()
        assert not events and state["trial"]["waiting"] and state["robot"] == app.scene.starts["default"].tolist()
        time.sleep(0.02)
    assert not app.trial.loop.running
    end = app.handle(msg(type="stop_trial"))[0]
    assert end["outcome"] == "cancelled" and end["log"] is None
    assert list((app.out / "logs").glob("*.csv")) == []


def test_a_press_away_from_the_robot_does_not_take_the_handle(app):
    app.handle(msg(type="start_trial", controller="FR"))
    far = app.scene.starts["default"] + [GRAB_RADIUS * 2, 0.0]
    reply = app.handle(msg(type="hand", x=far.tolist(), seq=1))
    assert reply and "press on the robot" in reply[0]["message"]
    assert app.handle(msg(type="hand", x=(far + 0.001).tolist(), seq=2)) == []  # said once per press
    assert not app.trial.started
    app.handle(msg(type="hand", x=app.scene.starts["default"].tolist(), seq=3))
    assert app.trial.started and app.trial.loop.running
    app.handle(msg(type="stop_trial"))


def test_a_study_trial_with_the_hand_off_is_void_and_done_again(app):
    app.handle(msg(type="study_start", participant="P01"))
    step = app.study.step()
    app.handle(msg(type="study_trial"))
    start = app.scene.starts["default"].tolist()
    app.handle(msg(type="hand", x=start, seq=1))  # takes the handle: the trial begins
    app.handle(msg(type="hand", x=None, seq=2))  # and lets go
    t_off = time.monotonic()
    events = run_frames(app, ended)
    assert time.monotonic() - t_off >= HANDS_OFF_LIMIT_S
    end = next(e for e in events if e["type"] == "trial_end")
    assert end["outcome"] == "void" and "off the handle" in end["void"] and not end["success"]
    folder = app.out / "study"
    assert rows(folder / "trials.csv") == []  # not a trial of the study
    (void,) = rows(folder / "void.csv")
    assert void["subject"] == "P01" and void["condition"] == step.spec.condition and "off the handle" in void["reason"]
    log = TrialLog.load(folder / "logs" / "void" / void["log"])
    assert log.meta["outcome"] == "void" and log.meta["hand_held"][0][0] == 0.0 and log.meta["hand_held"][0][1] is not None
    assert app.study.step() == step  # the same step again


def test_a_page_that_goes_away_voids_its_trial_and_releases_the_handle(app):
    """Reload mid-drag: no ghost handle pulls the next trial."""
    app.handle(msg(type="start_trial", controller="FR"))
    start = app.scene.starts["default"]
    app.handle(msg(type="hand", x=start.tolist(), seq=1))
    app.handle(msg(type="hand", x=(start + [0.02, 0.0]).tolist(), seq=2))  # mid-drag
    run_frames(app, lambda _: app.trial.loop.snapshot()["t"] > 0.2)
    events = app.page_left()
    assert events[0]["outcome"] == "void" and "went away" in events[0]["void"]
    assert app._hand is None and not app._grabbed
    assert list((app.out / "logs").glob("*.csv")) == []  # a void free-play trial is kept apart
    assert len(list((app.out / "logs" / "void").glob("*.csv"))) == 1
    app.handle(msg(type="start_trial", controller="FR"))  # the next trial: nobody holds it, nothing pulls it
    assert not app.trial.started
    app.handle(msg(type="stop_trial"))


def test_a_loop_that_dies_ends_its_trial_void_with_an_error(app):
    app.handle(msg(type="start_trial", controller="VS"))
    app.handle(msg(type="hand", x=app.scene.starts["default"].tolist(), seq=1))
    app.trial.loop.stop()  # behind the session's back, as a dead loop thread would
    events = run_frames(app, ended)
    assert any(e["type"] == "error" and "force was zeroed" in e["message"] for e in events)
    assert next(e for e in events if e["type"] == "trial_end")["outcome"] == "void"
    assert app.trial is None


def test_a_three_coordinate_hand_is_refused_and_blocks_nothing(app):
    reply = app.handle(msg(type="hand", x=[0.0, 0.1, 0.2], seq=1))
    assert "3 coordinates" in reply[0]["message"] and app._hand is None
    app.handle(msg(type="start_trial", controller="FR"))
    events = drag(app, [app.scene.starts["default"], [0.1, 0.2], [0.3, 0.3], app.scene.goal, app.scene.goal - [0, 0.015]])
    assert next(e for e in events if e["type"] == "trial_end")["outcome"] == "goal"


def test_every_condition_reaches_the_same_workspace_and_the_page_is_told_it(app):
    mappings = {}
    for condition in ("FR", "FL", "OL", "VS"):
        app.handle(msg(type="start_trial", controller=condition))
        mappings[condition] = (app.trial.mapping.x_m0.tolist(), app.trial.mapping.x_r0.tolist())
        app.handle(msg(type="stop_trial"))
    assert len(set(map(str, mappings.values()))) == 1, mappings
    lo, hi = (np.asarray(c) for c in app.guidance()["workspace"]["default"])
    ref = np.asarray(app.guidance()["reference"])
    assert (ref >= lo - 1e-9).all() and (ref <= hi + 1e-9).all()  # the guided path lies inside what every condition reaches
    assert np.allclose(hi - lo, np.asarray(app.scene.device["workspace"]) / app.scene.beta)


# ---------------------------------------------------------------- study rules
def test_free_play_is_refused_during_a_study_and_comes_back_after(app):
    app.handle(msg(type="study_start", participant="P01"))
    for m in (msg(type="start_trial", controller="VS"), msg(type="demonstrate"), msg(type="reset_model"),
              msg(type="box_add", min=[0.1, 0.3], max=[0.2, 0.4])):  # fmt: skip
        (reply,) = app.handle(m)
        assert reply["type"] == "error" and "a study is running (participant P01)" in reply["message"]
    replies = app.handle(msg(type="study_leave"))
    assert replies[0] == {"type": "study", "participant": None} and app.study is None
    assert app.handle(msg(type="start_trial", controller="VS"))[0]["type"] == "trial_started"
    app.handle(msg(type="stop_trial"))


def test_participant_codes_are_case_insensitive(tmp_path):
    a = StudyRecorder(tmp_path, "p02", trials=1, seed=0)
    b = StudyRecorder(tmp_path, "P02", trials=1, seed=0)
    assert a.participant == b.participant == "P02" and a.subject == b.subject == 1 and b.resumed
    assert len(rows(tmp_path / "participants.csv")) == 1


def test_a_second_participant_starts_at_their_own_first_trial(tmp_path):
    a = StudyRecorder(tmp_path, "A", trials=1, seed=0)
    for spec in a.plan[:3]:
        a.record_trial(
            spec,
            {"success": 1, "time_s": 9.0, "jerk": 1.0, "log_dimensionless_jerk": -5.0, "effort": 1.0, "opposition": 0.0},
            "goal",
        )
    b = StudyRecorder(tmp_path, "B", trials=1, seed=0)
    assert b.subject == 2 and b.step().kind == "trial" and b.step().spec == b.plan[0] and b.step().done == 0
    assert a.step().spec == a.plan[3]


def test_every_recorded_row_is_synced_once(tmp_path, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    rec = StudyRecorder(tmp_path, "A", trials=1, seed=0)  # participants.csv: one row
    assert len(calls) == 1
    metrics = {"success": 1, "time_s": 9.0, "jerk": 1.0, "log_dimensionless_jerk": -5.0, "effort": 1.0, "opposition": 0.0}
    rec.record_trial(rec.plan[0], metrics, "goal")
    rec.record_void(rec.plan[1], "the experimenter voided it", 1.0, "x.csv")
    rec.record_questionnaire("FR", dict.fromkeys(TLX_SCALES, 10.0), [a for a, _ in TLX_PAIRS], None)
    rec.record_preference("VS")
    assert len(calls) == 5


def test_stop_in_a_study_is_a_failed_trial_and_void_is_a_redo(app):
    app.handle(msg(type="study_start", participant="P01"))
    first = app.study.step()
    start = app.scene.starts["default"].tolist()
    app.handle(msg(type="study_trial"))
    app.handle(msg(type="hand", x=start, seq=1))
    replies = app.handle(msg(type="stop_trial", void=True))
    assert replies[0]["outcome"] == "void" and app.study.step() == first
    app.handle(msg(type="study_trial"))
    app.handle(msg(type="hand", x=start, seq=2))
    run_frames(app, lambda _: app.trial.loop.snapshot()["t"] > 0.2)
    replies = app.handle(msg(type="stop_trial"))
    assert replies[0]["outcome"] == "stopped" and not replies[0]["success"]
    (row,) = rows(app.out / "study" / "trials.csv")
    assert row["outcome"] == "stopped" and row["success"] == "0" and app.study.step() != first


def test_a_study_freezes_its_model_and_a_restart_resumes_the_exact_step(tmp_path):
    s = AppSession(default_scene(), tmp_path, study_trials=1)
    path = [[-0.047, 0.151], [0.0, 0.30], [0.15, 0.34], [0.30, 0.31], [0.40, 0.25], [0.40, 0.10]]
    s.handle(msg(type="demonstrate"))
    events = drag(s, path, speed=0.25)
    assert any(e["type"] == "model_learned" for e in events)
    taught = model_digest(s.model)
    s.handle(msg(type="study_start", participant="P01"))
    s.handle(msg(type="study_trial"))
    s.handle(msg(type="hand", x=s.scene.starts["default"].tolist(), seq=1))
    run_frames(s, lambda _: s.trial.loop.snapshot()["t"] > 0.2)
    s.handle(msg(type="stop_trial"))  # one trial done
    step = s.study.step()
    s.close()  # the server dies (its model was the taught one; a new server learns the scene's)
    s2 = AppSession(default_scene(), tmp_path, study_trials=1)
    try:
        assert s2.study is not None and s2.study.participant == "P01" and s2.study.step() == step
        assert model_digest(s2.model) == taught != model_digest(s2._free_play[0])
        info = json.loads((tmp_path / "study" / "study.json").read_text())
        assert info["model"]["digest"] == taught == model_digest(load_model(tmp_path / "study" / "model.npz"))
        (log,) = (tmp_path / "study" / "logs").glob("*.csv")
        assert TrialLog.load(log).meta["model"]["digest"] == taught
        s2.handle(msg(type="study_leave"))
        assert model_digest(s2.model) != taught  # free play has the server's own model back
    finally:
        s2.close()
    with pytest.raises(ValueError, match="--trials 1"):  # another trial count: refused at start, saying why
        AppSession(default_scene(), tmp_path, study_trials=2)


def test_questionnaire_answers_are_for_a_named_condition_and_a_retry_is_not_doubled(tmp_path):
    s = AppSession(default_scene(), tmp_path, study_trials=1)
    try:
        s.handle(msg(type="study_start", participant="P01"))
        metrics = {"success": 1, "time_s": 9.0, "jerk": 1.0, "log_dimensionless_jerk": -5.0, "effort": 1.0, "opposition": 0.0}
        while s.study.step().kind == "trial":  # the first condition's trials, written as the session would
            spec = s.study.step().spec
            s.study.record_trial(spec, metrics, "goal")
        step = s.study.step()
        assert step.kind == "questionnaire"
        sid = s.study_message()["study_id"]
        (err,) = s.handle(parse_message(json.dumps(answers(condition=step.condition, study="elsewhere"))))
        assert err["type"] == "error" and "another study" in err["message"]  # a page's answer of another --out
        other = next(c for c in ("VS", "FL", "OL", "FR") if c != step.condition)
        (err,) = s.handle(parse_message(json.dumps(answers(condition=other, study=sid))))
        assert err["type"] == "error" and f"not the questionnaire of {other}" in err["message"]
        wrong_gq = answers(condition=step.condition, study=sid)
        wrong_gq["gq"] = None if step.condition != "FR" else [2.5, 2.5, 2.5]
        (err,) = s.handle(parse_message(json.dumps(wrong_gq)))
        assert err["type"] == "error" and "guidance questions" in err["message"]
        good = parse_message(json.dumps(answers(condition=step.condition, study=sid)))
        assert s.handle(good)[0]["type"] == "questionnaire_saved"
        again = s.handle(good)  # the page retries after a lost acknowledgement
        assert again[0] == {"type": "questionnaire_saved", "condition": step.condition, "duplicate": True}
        assert len(rows(tmp_path / "study" / "questionnaires.csv")) == 1
    finally:
        s.close()


@pytest.mark.parametrize(
    ("raw", "pattern"),
    [
        ('{"type": "box_add", "name": "ok<script>", "min": [0, 0], "max": [0.1, 0.1]}', "name: String should match pattern"),
        ('{"type": "box_add", "min": [0, 0], "max": [1e9, 0]}', "max: Value error, must be a finite coordinate"),
        ('{"type": "box_add", "min": [0, 0], "max": [NaN, 0]}', "max: Value error, must be a finite coordinate"),
        ('{"type": "box_update", "index": 0, "min": [0, 0], "max": [0.1, Infinity]}', "max: Value error"),
        ('{"type": "questionnaire", "study": "s", "condition": "XX", "ratings": {}, "pairs": [], "gq": null}', "condition: "),
        ('{"type": "hand", "x": [0, 0.1], "seq": "5"}', "seq: Input should be a valid integer"),
        ('{"type": "stop_trial", "void": "yes"}', "void: Input should be a valid boolean"),
    ],
)
def test_box_and_study_messages_are_checked_field_by_field(raw, pattern):
    with pytest.raises(ProtocolError, match=pattern):
        parse_message(raw)


def test_back_to_the_scenes_demonstration_restores_the_scenes_not_the_last_taught(app):
    scene_points = app.model.n_points
    scene_digest = model_digest(app.model)
    app.handle(msg(type="demonstrate"))
    events = drag(app, [[-0.047, 0.151], [0.0, 0.30], [0.15, 0.34], [0.30, 0.31], [0.40, 0.25], [0.40, 0.10]], speed=0.25)
    assert any(e["type"] == "model_learned" for e in events) and model_digest(app.model) != scene_digest
    replies = app.handle(msg(type="reset_model"))
    assert replies[0]["points"] == scene_points and model_digest(app.model) == scene_digest


# ---------------------------------------------------------------- the server: who may connect, who controls
@pytest.fixture
def client(tmp_path):
    from fastapi.testclient import TestClient

    from dsguide.app.server import create_app

    s = AppSession(default_scene(), tmp_path, study_trials=1)
    with TestClient(create_app(s), base_url="http://127.0.0.1:8765") as c:
        c.session = s
        yield c
    s.close()


def receive_until(ws, kind: str, limit: int = 500) -> dict:
    for _ in range(limit):
        m = ws.receive_json()
        if m["type"] == kind:
            return m
    raise AssertionError(f"no {kind!r} message")


WS = "ws://127.0.0.1:8765/ws"


def test_a_foreign_origin_or_host_is_refused(client):
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as exc:
        with client.websocket_connect(WS, headers={"origin": "http://evil.example"}) as ws:
            ws.receive_json()
    assert exc.value.code == 1008
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect("ws://evil.example:8765/ws", headers={"origin": "http://evil.example:8765"}) as ws:
            ws.receive_json()  # DNS rebinding: the right origin for the wrong host
    r = client.get("http://evil.example:8765/")
    assert r.status_code == 403 and "not this machine" in r.text
    with client.websocket_connect(WS, headers={"origin": "http://127.0.0.1:8765"}) as ws:  # the app's own page
        assert ws.receive_json()["type"] == "hello"


def test_off_loopback_every_request_needs_the_token(tmp_path):
    from fastapi.testclient import TestClient
    from starlette.websockets import WebSocketDisconnect

    from dsguide.app.server import Access, create_app, page_url

    s = AppSession(default_scene(), tmp_path)
    access = Access("0.0.0.0")
    assert access.token and len(access.token) >= 20
    url = page_url("0.0.0.0", 8765, access.token)
    assert url == f"http://127.0.0.1:8765/?token={access.token}"
    with TestClient(create_app(s, access=access), base_url="http://10.0.0.5:8765") as c:
        assert c.get("/").status_code == 403 and "needs its token" in c.get("/").text
        assert c.get("/?token=wrong").status_code == 403
        assert c.get(f"/?token={access.token}").status_code == 200
        assert c.get("/static/app.js").status_code == 200  # the page's code is not a secret
        assert c.get("/api/status").status_code == 403
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("ws://10.0.0.5:8765/ws") as ws:
                ws.receive_json()
        with c.websocket_connect(f"ws://10.0.0.5:8765/ws?token={access.token}") as ws:
            assert ws.receive_json()["type"] == "hello"
    s.close()
    assert page_url("::1", 8000, None) == "http://[::1]:8000/"


def test_one_page_controls_the_others_watch_and_the_oldest_takes_over(client):
    with client.websocket_connect(WS) as a:
        assert receive_until(a, "role")["role"] == "control"
        with client.websocket_connect(WS) as b:
            assert receive_until(b, "role")["role"] == "watch"
            b.send_text(json.dumps({"type": "start_trial", "controller": "VS"}))
            err = receive_until(b, "error")
            assert "another page has the controls" in err["message"] and client.session.trial is None
            b.send_text(json.dumps({"type": "hand", "x": [0.0, 0.15], "seq": 1}))
            assert "another page has the controls" in receive_until(b, "error")["message"]
            a.send_text(json.dumps({"type": "start_trial", "controller": "FR"}))
            assert receive_until(b, "trial_started")["controller"] == "FR"  # the watcher is shown what happens
            a.close()
            end = receive_until(b, "trial_end")
            assert end["outcome"] == "cancelled"  # the controlling page went away before the hand took the handle
            assert receive_until(b, "role")["role"] == "control"
            b.send_text(json.dumps({"type": "start_trial", "controller": "VS"}))
            assert receive_until(b, "trial_started")["controller"] == "VS"
            b.send_text(json.dumps({"type": "stop_trial"}))
            receive_until(b, "trial_end")


def test_a_binary_frame_gets_an_error_and_the_connection_goes_on(client):
    with client.websocket_connect(WS) as ws:
        receive_until(ws, "hello")
        ws.send_bytes(b"\x00\x01binary")
        assert "binary frames are not accepted" in receive_until(ws, "error")["message"]
        ws.send_text(json.dumps({"type": "ping", "t": 3.0}))
        assert receive_until(ws, "pong")["t"] == 3.0


def test_the_server_watches_a_trial_with_no_page_connected(client):
    """Close the tab mid-trial: nothing but the server's own ticker calls ``frame`` here, and it ends the trial."""
    s = client.session
    start, goal = s.scene.starts["default"], s.scene.goal
    s.handle(msg(type="start_trial", controller="FR"))
    path = np.linspace(start, [0.3, 0.3], 40).tolist() + np.linspace([0.3, 0.3], goal - [0, 0.015], 40).tolist()
    for k, p in enumerate(path):  # the hand moves; no frame() is called by the test
        s.handle(msg(type="hand", x=p, seq=k + 1))
        time.sleep(0.03)

    def ended() -> bool:  # the watcher ends a trial under the session's lock: seen under it, its log is written
        with s._lock:
            if s.trial is None:
                return True
        s.handle(msg(type="hand", x=path[-1], seq=1000))
        time.sleep(0.05)
        return False

    assert wait_until(ended, 15), "nothing watched the trial"
    (log,) = (s.out / "logs").glob("*.csv")
    assert TrialLog.load(log).meta["outcome"] == "goal"


def test_a_failure_in_the_trial_watcher_is_said_and_stops_the_trial(client, monkeypatch):
    with client.websocket_connect(WS) as ws:
        receive_until(ws, "hello")
        ws.send_text(json.dumps({"type": "start_trial", "controller": "FR"}))
        receive_until(ws, "trial_started")
        monkeypatch.setattr(client.session, "frame", lambda: (_ for _ in ()).throw(RuntimeError("planted")))
        err = receive_until(ws, "error")
        assert "trial watcher failed (planted)" in err["message"]
        assert client.session.trial is None


def test_a_study_trial_interrupted_by_a_server_kill_is_void_on_restart(tmp_path):
    s = AppSession(default_scene(), tmp_path, study_trials=1)
    s.handle(msg(type="study_start", participant="P01"))
    step = s.study.step()
    s.handle(msg(type="study_trial"))
    s.handle(msg(type="hand", x=s.scene.starts["default"].tolist(), seq=1))
    assert (tmp_path / "study" / "inprogress.json").exists()
    s.trial.loop.stop()  # kill -9: nothing of the session's runs any more
    s2 = AppSession(default_scene(), tmp_path, study_trials=1)
    try:
        assert "interrupted by a server stop" in s2.notice and not (tmp_path / "study" / "inprogress.json").exists()
        (row,) = rows(tmp_path / "study" / "void.csv")
        assert (
            row["reason"] == "the server stopped during the trial (killed or crashed)" and row["condition"] == step.spec.condition
        )
        assert s2.study.step() == step and rows(tmp_path / "study" / "trials.csv") == []
    finally:
        s2.close()


BLOCK = {"min": [0.10, 0.33], "max": [0.20, 0.45]}
UNDER = [[-0.047, 0.151], [0.0, 0.21], [0.06, 0.25], [0.12, 0.27], [0.20, 0.275], [0.26, 0.30], [0.34, 0.31], [0.42, 0.29],
         [0.42, 0.20],         [0.40, 0.10], [0.40, 0.085]]  # fmt: skip
"""A way under a block put on the reference (refinement case 2), drawn from the start."""


def block_clearance(scene, path) -> float:
    """The end-effector's least clearance from the added block along ``path`` [m] (negative: through it)."""
    block = next(b for b in scene.boxes if b.name == "block")
    return float(block.distance(np.asarray(path)).min() - scene.end_effector_radius)


def test_one_refinement_under_a_new_block_takes_the_reference_out_of_it(app):
    """The demonstration starts where the path left the reference, not where the tunnel noticed (1.3 s later).

    What is asserted is the finding: the regenerated reference clears the block after one try (taught from the
    tunnel exit, three tries left it through the block). Whether it also clears the left wall's corner depends
    on how close to it the person drew (the reference is a smoother integral curve); the page says which."""
    assert app.handle(msg(type="box_add", name="block", **BLOCK))[1]["reference_collides"] is True
    assert block_clearance(app.scene, app.guidance()["reference"]) < 0
    app.handle(msg(type="start_trial", controller="VS", refine=True))
    events = drag(app, UNDER, speed=0.2, hold=4.0)
    upd = next(e for e in events if e["type"] == "model_updated")
    assert upd["removed"] > 0 and upd["added"] > 0
    g = app.guidance()
    assert block_clearance(app.scene, g["reference"]) > 0 and max(p[1] for p in g["reference"]) < BLOCK["min"][1]


@pytest.mark.parametrize(("value", "pattern"), [("50", "valid number"), (True, "valid number"), (37.3, "multiple of 5")])
def test_tlx_ratings_are_numbers_in_the_scale_s_steps(value, pattern):
    bad = answers()
    bad["ratings"]["mental"] = value
    with pytest.raises(ProtocolError, match=pattern):
        parse_message(json.dumps(bad))
    bad = answers()
    bad["gq"][0] = "3.75"
    with pytest.raises(ProtocolError, match="gq #1: Input should be a valid number"):
        parse_message(json.dumps(bad))


def test_a_host_that_only_starts_with_127_is_not_this_machine(client):
    r = client.get("http://127.evil.example:8765/api/status")
    assert r.status_code == 403 and "not this machine" in r.text
    assert client.get("http://127.1.2.3:8765/api/status").status_code == 200  # a loopback address is


def test_a_server_on_a_study_folder_with_other_settings_is_refused_at_start(tmp_path):
    s = AppSession(default_scene(), tmp_path, study_trials=1)
    s.handle(msg(type="study_start", participant="P01"))
    s.close()
    with pytest.raises(ValueError, match="--trials 1 --seed 0"):
        AppSession(default_scene(), tmp_path, study_trials=3)


def test_the_page_that_held_the_controls_takes_them_back_and_a_watcher_may_take_them_between_trials(client):
    a_url, b_url = WS + "?client=tab-a-000001", WS + "?client=tab-b-000002"
    with client.websocket_connect(a_url) as a:
        assert receive_until(a, "role")["role"] == "control"
        assert receive_until(a, "study") == {"type": "study", "participant": None}  # no study: the page is told so
        with client.websocket_connect(b_url) as b:
            assert receive_until(b, "role")["role"] == "watch"
            a.close()  # A reloads: B is given the controls meanwhile
            assert receive_until(b, "role")["role"] == "control"
            with client.websocket_connect(a_url) as a2:  # A is back (the same tab's id): it takes them again
                assert receive_until(a2, "role")["role"] == "control"
                assert "is back" in receive_until(b, "role")["message"]
                b.send_text(json.dumps({"type": "take_control"}))  # B's person presses 'Take the controls'
                assert receive_until(b, "role")["role"] == "control"
                assert receive_until(a2, "role")["role"] == "watch"
                a2.send_text(json.dumps({"type": "start_trial", "controller": "FR"}))
                assert "only watches" in receive_until(a2, "error")["message"]
                b.send_text(json.dumps({"type": "start_trial", "controller": "FR"}))
                receive_until(b, "trial_started")
                a2.send_text(json.dumps({"type": "take_control"}))  # never in the middle of a trial
                assert "a trial is running" in receive_until(a2, "error")["message"]
                b.send_text(json.dumps({"type": "stop_trial"}))
                receive_until(b, "trial_end")
    assert json.loads((client.session.out / "control.json").read_text()) == {"client": "tab-b-000002"}


def test_serve_keeps_a_given_token_and_refuses_a_weak_one(tmp_path, capsys):
    from dsguide.app.server import Access
    from dsguide.cli import main

    assert main(["serve", "--host", "0.0.0.0", "--token", "short", "--out", str(tmp_path), "--port", "0"]) == 2
    assert "--token must be 16 to 128 letters" in capsys.readouterr().err
    assert Access("0.0.0.0", "abcdefghijklmnop1234").token == "abcdefghijklmnop1234"  # the same URL after a restart
