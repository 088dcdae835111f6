"""The browser app without a browser (issue 12): the message schema and its limits, the session's
trials, tunnel, teaching, refinement, scene editing and study mode, and the websocket server.

The person is scripted: a handle dragged along a path at a set speed (the virtual coupling pulls
the simulated master to it), in real time against the live loop. Tolerances: a trial along the
reference reaches the goal within the scene's tolerance (0.01 m); the tables are exact.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")

from dsguide import jobs
from dsguide.app.protocol import MAX_MESSAGE_BYTES, MESSAGE_TYPES, ProtocolError, parse_message
from dsguide.app.session import AppSession
from dsguide.scene import default_scene
from dsguide.study.questionnaires import TLX_PAIRS, TLX_SCALES
from dsguide.teleop.trial import TrialLog


def msg(**fields):
    return parse_message(json.dumps(fields))


def answers(level: float = 40.0, condition: str = "VS", study: str = "s1") -> dict:
    return {
        "type": "questionnaire",
        "study": study,
        "condition": condition,
        "ratings": dict.fromkeys(TLX_SCALES, level),
        "pairs": [a for a, _ in TLX_PAIRS],
        "gq": None if condition == "FR" else [3.75, 1.25, 5.0],
    }


# ---------------------------------------------------------------- the schema
@pytest.mark.parametrize(
    ("raw", "pattern"),
    [
        ("not json", "not JSON"),
        ("[1, 2]", "a message is a JSON object"),
        ('{"type": "teleport"}', "unknown message type 'teleport'"),
        ('{"x": [0, 0]}', "unknown message type None"),
        ('{"type": "hand", "x": [0.1]}', r"bad 'hand' message: x: List should have at least 2 items"),
        ('{"type": "hand", "x": [1e9, 0]}', "must be a finite coordinate within 10 m"),
        ('{"type": "hand", "x": [0, 0], "path": "/etc/passwd"}', "path: Extra inputs are not permitted"),
        ('{"type": "start_trial", "controller": "PID"}', "controller: Input should be 'VS', 'FL', 'OL' or 'FR'"),
        ('{"type": "start_trial", "controller": "VS", "start": "../x"}', "start: String should match pattern"),
        ('{"type": "study_start", "participant": "P 01; rm"}', "participant: String should match pattern"),
        ('{"type": "box_add", "min": [0, 0], "max": [0.1, "a"]}', "max #2: Input should be a valid number"),
        ('{"type": "questionnaire", "ratings": {}, "pairs": [], "gq": []}', "needs exactly the sub-scales"),
        ('{"type": "preference", "preferred": "XX"}', "preferred: Input should be"),
        ('{"type": "ping"}', "t: Field required"),
    ],
)
def test_malformed_messages_are_refused_with_a_reason(raw, pattern):
    with pytest.raises(ProtocolError, match=pattern):
        parse_message(raw)


def test_questionnaire_answers_are_checked_item_by_item():
    bad = answers()
    bad["pairs"][3] = "frustration"
    with pytest.raises(ProtocolError, match=r"pair 4 compares mental and effort; 'frustration' is neither"):
        parse_message(json.dumps(bad))
    bad = answers()
    bad["gq"][1] = 2.0
    with pytest.raises(ProtocolError, match=r"Q2 must be one of \[0.0, 1.25, 2.5, 3.75, 5.0\]"):
        parse_message(json.dumps(bad))
    bad = answers()
    bad["ratings"]["effort"] = 105
    with pytest.raises(ProtocolError, match="less than or equal to 100"):
        parse_message(json.dumps(bad))


def test_oversized_messages_are_refused_before_parsing():
    with pytest.raises(ProtocolError, match=f"at most {MAX_MESSAGE_BYTES}"):
        parse_message('{"type": "ping", "t": 0, "pad": "' + "x" * MAX_MESSAGE_BYTES + '"}')


def test_every_message_type_parses_in_its_valid_form():
    valid = {
        "hand": {"x": [0.1, 0.2], "seq": 3, "t": 1.5},
        "start_trial": {"controller": "VS", "start": "far", "refine": True},
        "stop_trial": {},
        "demonstrate": {},
        "reset_model": {},
        "box_add": {"name": "block", "kind": "obstacle", "min": [0.1, 0.3], "max": [0.2, 0.4]},
        "box_update": {"index": 2, "min": [0.1, 0.3], "max": [0.2, 0.4]},
        "box_delete": {"index": 0},
        "study_start": {"participant": "P-01"},
        "study_trial": {},
        "study_leave": {},
        "questionnaire": {k: v for k, v in answers().items() if k != "type"},
        "preference": {"study": "s1", "preferred": "VS"},
        "take_control": {},
        "ping": {"t": 12.0},
    }
    assert set(valid) == set(MESSAGE_TYPES)
    for kind, fields in valid.items():
        assert parse_message(json.dumps({"type": kind, **fields})).type == kind


# ---------------------------------------------------------------- the session (real time)
@pytest.fixture(scope="module")
def session(tmp_path_factory):
    s = AppSession(default_scene(), tmp_path_factory.mktemp("app"), study_trials=1)
    yield s
    s.close()


def drag(session, path, speed=0.25, hold=2.0):
    """Move the handle along ``path`` at ``speed`` [m/s], then hold it at the end; returns the events."""
    path = np.asarray(path, dtype=float)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    events, t0, seq = [], time.perf_counter(), 0
    while True:
        t = time.perf_counter() - t0
        d = min(s[-1], speed * t)
        p = np.array([np.interp(d, s, path[:, j]) for j in range(path.shape[1])])
        seq += 1
        session.handle(msg(type="hand", x=p.tolist(), seq=seq))
        _, ev = session.frame()
        events += ev
        if any(e["type"] == "trial_end" for e in ev) or t > s[-1] / speed + hold:
            return events
        time.sleep(0.01)


def test_dragging_along_the_reference_under_vsds_reaches_the_goal_and_the_log_scores_it(session, tmp_path):
    ref = session.guidance()["reference"]
    assert session.handle(msg(type="start_trial", controller="VS"))[0]["type"] == "trial_started"
    events = drag(session, ref)
    end = [e for e in events if e["type"] == "trial_end"]
    assert end and end[0]["outcome"] == "goal" and end[0]["success"]
    log = TrialLog.load(session.out / "logs" / end[0]["log"])
    assert np.linalg.norm(log.xr[-1] - default_scene().goal) <= default_scene().goal_tolerance
    assert log.meta["operator"] == "person (browser)" and np.abs(log.uh).max() > 0  # the coupling carried a force
    result = jobs.metrics(session.out / "logs", tmp_path / "m.csv")
    rows = list(__import__("csv").DictReader(open(result.outputs[0])))
    assert any(r["success"] in ("1", "True") for r in rows)


def test_pushing_out_of_the_tunnel_switches_guidance_off(session):
    ref = np.asarray(session.guidance()["reference"])
    session.handle(msg(type="start_trial", controller="VS"))
    k = len(ref) // 4
    out = ref[k] + np.array([0.15, -0.10])  # well off the path, clear of the boxes
    events = drag(session, np.vstack([ref[: k + 1], out]), hold=1.5)
    left = [e for e in events if e["type"] == "tunnel_left"]
    assert left, "no tunnel_left event"
    state, _ = session.frame()
    assert state["active"] is False
    session.handle(msg(type="stop_trial"))


def test_a_path_drawn_after_leaving_the_tunnel_refines_the_model(session):
    """Incremental learning, live: the person leaves the tunnel at once and draws a lower way to the goal."""
    before = session.guidance()
    ref = np.asarray(before["reference"])
    session.handle(msg(type="start_trial", controller="VS", refine=True))
    lower = [[0.0, 0.16], [0.08, 0.21], [0.16, 0.26], [0.26, 0.285], [0.33, 0.275], [0.40, 0.22], [0.40, 0.10]]
    events = drag(session, np.vstack([ref[:1], lower]), speed=0.2)
    kinds = [e["type"] for e in events]
    assert kinds.index("tunnel_left") < kinds.index("trial_end")
    assert next(e for e in events if e["type"] == "trial_end")["outcome"] == "goal"
    upd = next(e for e in events if e["type"] == "model_updated")
    assert upd["added"] > 0 and upd["removed"] > 0
    after = next(e for e in events if e["type"] == "guidance")
    assert after["points"] == before["points"] - upd["removed"] + upd["added"] == session.model.n_points
    new = np.asarray(after["reference"])
    moved = max(np.min(np.linalg.norm(new - p, axis=1)) for p in ref)  # Hausdorff, one way
    assert moved > 0.005  # the regenerated reference is not the old one
    session.handle(msg(type="reset_model"))
    assert session.guidance()["points"] == before["points"]


def test_a_demonstration_is_learned_and_becomes_the_guidance(tmp_path):
    s = AppSession(default_scene(), tmp_path)
    try:
        path = [[-0.047, 0.151], [0.0, 0.30], [0.15, 0.34], [0.30, 0.31], [0.40, 0.25], [0.40, 0.10]]  # lower than the scene's
        assert s.handle(msg(type="demonstrate"))[0]["kind"] == "demonstration"
        events = drag(s, path, speed=0.2)
        learned = next(e for e in events if e["type"] == "model_learned")
        assert learned["length_m"] > 0.6
        g = next(e for e in events if e["type"] == "guidance")
        assert max(p[1] for p in g["reference"]) < 0.37  # the new reference follows the lower demonstration
        assert not g["reference_collides"]
    finally:
        s.close()


def test_scene_editing_adds_moves_and_deletes_boxes_and_guards_the_goal(tmp_path):
    s = AppSession(default_scene(), tmp_path)
    n = len(s.scene.boxes)
    replies = s.handle(msg(type="box_add", name="block", min=[0.10, 0.33], max=[0.20, 0.45]))
    assert replies[0]["type"] == "scene" and len(replies[0]["scene"]["boxes"]) == n + 1
    assert replies[1]["reference_collides"] is True  # the block sits on the reference (refinement case 2)
    replies = s.handle(msg(type="box_update", index=n, min=[0.15, 0.10], max=[0.22, 0.14]))
    assert replies[1]["reference_collides"] is False
    err = s.handle(msg(type="box_add", min=[0.38, 0.08], max=[0.42, 0.12]))
    assert err[0]["type"] == "error" and "would cover the goal" in err[0]["message"]
    assert s.handle(msg(type="box_delete", index=n))[0]["scene"]["boxes"] == s.hello()["scene"]["boxes"]
    assert len(s.scene.boxes) == n
    err = s.handle(msg(type="box_delete", index=99))
    assert "no box 99" in err[0]["message"]
    s.handle(msg(type="start_trial", controller="FR"))
    assert "a trial is running" in s.handle(msg(type="box_delete", index=0))[0]["message"]
    s.close()


def run_study(session, code: str, stop_after_questionnaires: int | None = None) -> list[dict]:
    """A participant completes the study (each trial: the handle along the reference)."""
    ref = session.guidance()["reference"]
    replies = session.handle(msg(type="study_start", participant=code))
    answered = 0
    while True:
        step = [r for r in replies if r["type"] == "study"][-1]["step"]
        if step["kind"] == "trial":
            assert session.handle(msg(type="study_trial"))[0]["type"] == "trial_started"
            events = drag(session, ref, speed=0.3, hold=3.0)
            if not any(e["type"] == "trial_end" for e in events):
                events = session.handle(msg(type="stop_trial"))
            replies = [e for e in events if e["type"] == "study"]
            assert replies, f"no study step after a trial: {events}"
        elif step["kind"] == "questionnaire":
            if stop_after_questionnaires is not None and answered == stop_after_questionnaires:
                return replies
            sid = [r for r in replies if r["type"] == "study"][-1]["study_id"]
            replies = session.handle(parse_message(json.dumps(answers(30 + 10 * answered, step["condition"], sid))))
            assert replies[0]["type"] == "questionnaire_saved"
            answered += 1
        elif step["kind"] == "preference":
            sid = [r for r in replies if r["type"] == "study"][-1]["study_id"]
            replies = session.handle(msg(type="preference", study=sid, preferred=step["order"][0]))
        else:
            return replies


@pytest.mark.slow
def test_a_complete_study_writes_tables_that_analyze_accepts_and_a_restart_resumes(tmp_path):
    s = AppSession(default_scene(), tmp_path, study_trials=1)
    run_study(s, "P01", stop_after_questionnaires=1)  # one condition's questionnaire answered, then the server dies
    s.close()
    folder = tmp_path / "study"
    q_before = (folder / "questionnaires.csv").read_text()
    assert q_before.count("\n") == 2  # header + one answer
    s2 = AppSession(default_scene(), tmp_path, study_trials=1)  # a new server on the same folder
    replies = s2.handle(msg(type="study_start", participant="P01"))
    assert replies[0]["resumed"] is True and replies[0]["step"]["done"] > 0
    replies = run_study(s2, "P01")
    assert replies[-1]["step"]["kind"] == "done"
    s2.close()
    trials = list(__import__("csv").DictReader(open(folder / "trials.csv")))
    assert len(trials) == 8 and {r["kind"] for r in trials} == {"familiarisation", "main"}
    assert (folder / "questionnaires.csv").read_text().startswith(q_before)  # nothing answered was lost or rewritten
    result = jobs.analyze(
        folder / "trials.csv",
        tmp_path / "analysis",
        questionnaires=folder / "questionnaires.csv",
        preferences=folder / "preferences.csv",
    )
    stats = json.loads((tmp_path / "analysis" / "stats.json").read_text())
    assert result.outputs and "success" in json.dumps(stats)
    assert sorted(p.name for p in (folder / "logs").glob("*.csv")) == sorted(
        f"P01_{r['condition']}_{r['trial']}.csv" for r in trials
    )


def test_a_torn_last_line_is_dropped_on_resume(tmp_path):
    from dsguide.app.study import StudyRecorder

    rec = StudyRecorder(tmp_path, "P02", trials=1, seed=0)
    rec.record_questionnaire("VS", dict.fromkeys(TLX_SCALES, 50.0), [a for a, _ in TLX_PAIRS], [2.5, 2.5, 2.5])
    with open(tmp_path / "questionnaires.csv", "a") as f:
        f.write("P02,FL,10,20")  # a kill in mid-write
    rec2 = StudyRecorder(tmp_path, "P02", trials=1, seed=0)
    assert rec2._done_questionnaires() == {"VS"}
    assert (tmp_path / "questionnaires.csv").read_text().endswith("\n")


def test_study_order_is_the_counterbalanced_schedule_of_dsguide_study(tmp_path):
    from dsguide.app.study import StudyRecorder
    from dsguide.study.protocol import schedule

    plan = schedule(3, 2, seed=5)
    for k, code in enumerate(("A", "B", "C"), start=1):
        rec = StudyRecorder(tmp_path, code, trials=2, seed=5)
        assert rec.subject == k
        assert [(s.condition, s.trial, s.kind) for s in rec.plan] == [
            (s.condition, s.trial, s.kind) for s in plan if s.subject == k
        ]


# ---------------------------------------------------------------- a Force Dimension device in the person's hand
needs_native = pytest.mark.skipif(
    __import__("dsguide").backend() != "native", reason="the app on a Force Dimension device runs the native loop"
)


@needs_native
def test_a_person_on_a_force_dimension_device_feels_the_guidance(fake, tmp_path):
    from conftest import fake_state
    from dsguide.devices.forcedimension import DEFAULT_MAX_FORCE

    scene = default_scene()
    s = AppSession(scene, tmp_path, device="forcedimension")
    hello = s.hello()
    assert hello["device"] == "Force Dimension device" and hello["coupling"] is None
    fake.fakeSetPosition(0.0, 0.01, -0.02)  # the handle is wherever the person left it
    (started,) = s.handle(msg(type="start_trial", controller="VS", start="default"))
    assert started["type"] == "trial_started" and started["loop"] == "HapticLoop"
    state, _ = s.frame()
    np.testing.assert_allclose(state["robot"], scene.starts["default"], atol=2e-3)  # the robot starts at the start
    s.handle(msg(type="hand", x=[0.3, 0.3], seq=1))  # the mouse moves nothing on hardware
    assert s.timing()["loop"]["device"]["system"] == "omega.3 (fake)"
    events: list[dict] = []
    deadline = time.monotonic() + 60.0  # generous: wait on the loop's ticks, not on the clock
    while time.monotonic() < deadline and not any(e["type"] == "trial_end" for e in events):
        if s.timing().get("loop", {}).get("ticks", 0) >= 500:
            break
        time.sleep(0.01)
        state, new = s.frame()
        events += new
    if not any(e["type"] == "trial_end" for e in events):
        state, new = s.frame()
        events += new
    assert not [e for e in events if e["type"] == "error"], events
    ended = [e for e in events if e["type"] == "trial_end"]  # the guided handle may have arrived already
    if not ended:  # forces on, unless a loop held up for 10 ms on a loaded machine tripped the firmware watchdog
        assert state["force_norm"] > 0.0 and (fake_state(fake)["forces_on"] == 1 or fake_state(fake)["trips"] > 0)
    (end,) = ended or s.handle(msg(type="stop_trial"))
    assert end["type"] == "trial_end" and end["outcome"] in ("stopped", "goal", "collision")
    f = fake_state(fake)
    assert (f["f"] == 0.0).all() and f["forces_on"] == 0 and f["open"] == 0
    log = TrialLog.load(tmp_path / "logs" / end["log"])
    assert log.meta["device"] == "Force Dimension device" and log.meta["operator"] == "person (Force Dimension device)"
    assert len(log) > 300 and np.linalg.norm(log.uc, axis=1).max() <= DEFAULT_MAX_FORCE + 1e-12
    s.close()


@needs_native
def test_a_device_failure_in_the_app_ends_the_trial_with_zero_force(fake, tmp_path):
    from conftest import fake_state

    s = AppSession(default_scene(), tmp_path, device="forcedimension")
    fake.fakeFailAfter(100)
    s.handle(msg(type="start_trial", controller="VS", start="default"))
    events, deadline = [], time.monotonic() + 5.0
    while not any(e["type"] == "trial_end" for e in events) and time.monotonic() < deadline:
        time.sleep(0.02)
        events += s.frame()[1]
    kinds = [e["type"] for e in events]
    assert kinds[:2] == ["error", "trial_end"] and "communication error" in events[0]["message"]
    assert s.trial is None and (fake_state(fake)["f"] == 0.0).all() and fake_state(fake)["forces_on"] == 0
    os.environ["FAKE_FD_NO_DEVICE"] = "1"
    try:  # no device: the trial does not start, and the page is told why
        (reply,) = s.handle(msg(type="start_trial", controller="VS", start="default"))
    finally:
        del os.environ["FAKE_FD_NO_DEVICE"]
    assert reply["type"] == "error" and "opening the device" in reply["message"] and s.trial is None


@needs_native
def test_the_app_on_a_device_without_the_sdk_is_refused_at_once(tmp_path, monkeypatch):
    from dsguide.devices import DeviceError

    monkeypatch.delenv("FDSDK", raising=False)
    monkeypatch.delenv("FORCEDIM_SDK", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    if list(__import__("pathlib").Path("/usr/local/lib").glob("libdrd.so*")):
        pytest.skip("an SDK is installed in /usr/local/lib")
    with pytest.raises(DeviceError, match="no SDK library"):
        AppSession(default_scene(), tmp_path, device="forcedimension")
    with pytest.raises(ValueError, match="unknown device 'omega'"):
        AppSession(default_scene(), tmp_path, device="omega")


# ---------------------------------------------------------------- the websocket server
def test_the_websocket_refuses_bad_messages_and_keeps_serving(tmp_path):
    from fastapi.testclient import TestClient

    from dsguide.app.server import create_app

    s = AppSession(default_scene(), tmp_path)
    with TestClient(create_app(s), base_url="http://127.0.0.1:8765") as client:
        assert client.get("/api/status").json()["ok"] is True
        assert "<canvas" in client.get("/").text
        assert client.get("/static/../session.py").status_code == 404  # the page's folder only
        with client.websocket_connect("ws://127.0.0.1:8765/ws") as ws:
            hello = ws.receive_json()
            assert hello["type"] == "hello" and hello["scene"]["goal"] == [0.4, 0.1]
            reply = ws.receive_json()
            while reply["type"] == "state":  # the ticker's state may come before the guidance (it is computed first)
                reply = ws.receive_json()
            assert reply["type"] == "guidance"
            for bad in ("{", '{"type": "rm", "path": "/"}', '{"type": "hand", "x": [NaN, 0]}', "x" * (MAX_MESSAGE_BYTES + 1)):
                ws.send_text(bad)
                reply = ws.receive_json()
                while reply["type"] in ("state", "role", "study"):
                    reply = ws.receive_json()
                assert reply["type"] == "error", reply
            ws.send_text(json.dumps({"type": "ping", "t": 7.0}))
            reply = ws.receive_json()
            while reply["type"] != "pong":
                reply = ws.receive_json()
            assert reply["t"] == 7.0  # still serving
    s.close()


def test_serve_without_the_app_extra_says_what_to_install(monkeypatch, tmp_path, capsys):
    from dsguide.cli import main

    monkeypatch.setitem(__import__("sys").modules, "pydantic", None)  # as when dsguide[app] is not installed
    assert main(["serve", "--out", str(tmp_path / "o"), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "dsguide serve: error:" in err and "pip install 'dsguide[app]'" in err
