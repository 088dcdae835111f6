"""The Haply Inverse3 adapter against a mock Inverse Service (tests/mock_inverse_service.py).

The mock keeps the service's contract (an inventory, then one state update per client message); the
adapter must keep it too: one message in flight, a command every tick, the force law of the other
3-axis adapter, zero force on every way out, and a clear error when the service goes away.
"""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

pytest.importorskip("websockets", reason="the Haply adapter needs the websockets library (dsguide[haply])")

from conftest import wait_until
from dsguide import VSDS
from dsguide.devices import DeviceError, HaplyDevice, run_loop
from dsguide.devices.base import held_axes_force
from dsguide.devices.haply import WORKSPACE_HALF_WIDTH
from dsguide.scene import default_scene
from dsguide.teleop.operators import Expert
from mock_inverse_service import MockInverseService


@pytest.fixture(autouse=True)
def patient_reads(monkeypatch):
    """The mock runs in this process and shares the interpreter lock with the loop: on a loaded machine it may
    answer later than the 50 ms a real service gets. The tests that time the service out set their own."""
    import dsguide.devices.haply as haply

    monkeypatch.setattr(haply, "DEFAULT_TIMEOUT_S", 2.0)


@pytest.fixture
def service():
    svc = MockInverseService().start()
    yield svc
    svc.stop()


def test_every_command_is_the_force_law_of_the_guarded_task_force(service):
    """Reference: what reaches the service is held_axes_force(guard(f)) on (x, z), y held, to 1e-12."""
    rng = np.random.default_rng(3)
    dev = HaplyDevice(url=service.url, ramp_s=0.0, max_force=5.0)
    sent = []
    with dev:
        for _ in range(300):
            _, x, _ = dev.read()
            p3, v3 = dev._p3.copy(), dev._v3.copy()
            f = rng.normal(0.0, 4.0, 2)
            guarded = dev.guard(f)
            sent.append(held_axes_force(guarded, (0, 2), p3, v3, dev._hold, dev.hold_stiffness, dev.hold_damping, 1.0, 5.0))
            np.testing.assert_array_equal(x, p3[[0, 2]])
            dev.write_force(f)
    got = np.array(service.commands[1:301])  # the first command is the opening zero
    np.testing.assert_allclose(got, np.array(sent), rtol=0, atol=1e-12)
    assert service.errors == [] and service.profiles == ["dsguide"]


def test_commands_are_finite_and_within_the_limit_for_any_force(service):
    """Invariant over seeded random (also non-finite and huge) task forces: |F| <= max_force, finite."""
    rng = np.random.default_rng(11)
    with HaplyDevice(url=service.url, max_force=4.0, ramp_s=0.0) as dev:
        for i in range(400):
            dev.read()
            f = rng.normal(0.0, 10.0 ** rng.uniform(-2, 3), 2)
            if i % 37 == 0:
                f[rng.integers(2)] = [np.nan, np.inf, -np.inf, 1e308][i % 4]
            dev.write_force(f)
    forces = np.array(service.commands)
    assert np.isfinite(forces).all() and (np.linalg.norm(forces, axis=1) <= 4.0 + 1e-9).all()
    assert dev.faults > 0  # the non-finite ones were replaced by zero and counted


def test_one_message_in_flight_and_a_probe_when_reading_twice(service):
    """The service answers each message once: the adapter never has two outstanding, and a read without
    a write asks with a probe (the force is not changed)."""
    with HaplyDevice(url=service.url) as dev:
        for _ in range(50):
            dev.read()
            dev.write_force([0.5, 0.0])
        dev.read()  # the reply to the last force: the service has taken it
        n = len(service.commands)
        dev.read()  # no write between: a probe, not a force
        assert len(service.commands) == n and service.errors == []
        dev.write_force([0.0, 0.0])
        dev.write_force([0.1, 0.0])  # two writes: the first one's reply is taken before the second is sent
    assert service.messages == dev.exchanges  # every message answered once, the zero of close() too
    assert wait_until(lambda: service.force_at_disconnect is not None)
    np.testing.assert_array_equal(service.force_at_disconnect, np.zeros(3))  # close() left zero force


def test_the_workspace_box_is_placed_around_the_handle_at_open(service):
    """Default guard box: WORKSPACE_HALF_WIDTH around the handle at open(); forces pushing out of it are removed."""
    service.x = np.array([0.03, -0.10, 0.12])
    with HaplyDevice(url=service.url) as dev:
        lo, hi = dev.workspace
        np.testing.assert_allclose(lo, [0.03 - WORKSPACE_HALF_WIDTH, 0.12 - WORKSPACE_HALF_WIDTH])
        np.testing.assert_allclose(hi, [0.03 + WORKSPACE_HALF_WIDTH, 0.12 + WORKSPACE_HALF_WIDTH])
        service.x = np.array([0.03 + 2 * WORKSPACE_HALF_WIDTH, -0.10, 0.12])  # the hand took it out on the +x side
        dev.read()  # the reply to the opening zero (it may predate the move)
        dev.read()  # a probe: the state after the move
        dev.write_force([2.0, 0.0])  # pushing farther out
        dev.read()
        assert dev.applied[0] == 0.0 and dev.guarded >= 1


@pytest.mark.parametrize("version", ["3.5", "3.1"])
def test_the_force_field_follows_the_service_version(version):
    """3.5 names the force ``vector``, 3.1 ``values``: the adapter speaks the one it is told, the mock
    refuses the other (a real service would ignore it: no force at all)."""
    with MockInverseService(version=version) as svc:
        with HaplyDevice(url=svc.url, service_version=version) as dev:
            dev.read()
            dev.write_force([1.0, 0.0])
            dev.read()
        assert svc.errors == []
        other = "3.1" if version == "3.5" else "3.5"
        with HaplyDevice(url=svc.url, service_version=other) as dev:
            dev.read()
        assert svc.errors and "set_cursor_force without" in svc.errors[0]


def _guided_run_that_loses_the_service(service, learned, lose, **options):
    """A guided VSDS run on the mock whose service is lost (``lose()``) at the loop's third status call."""
    scene = default_scene()
    ctrl = VSDS(learned.model, scene.mapping())
    dev = HaplyDevice.for_scene(scene, url=service.url, **options)
    calls = [0]

    def status(_):
        calls[0] += 1
        if calls[0] == 3:
            lose()

    return run_loop(ctrl, dev, scene=scene, seconds=20.0, on_status=status, status_every=0.05), dev


def test_a_service_that_stops_answering_mid_trial_ends_the_run_with_zero_force_and_a_clear_error(service, learned):
    """Loss of service (hung): the read times out, the run ends with the error, the last command is zero."""
    res, dev = _guided_run_that_loses_the_service(service, learned, service.stall, timeout_s=0.05)
    assert res.error is not None and "no reply from the Inverse Service" in res.error and "within 50 ms" in res.error
    assert len(res.log) > 10 and not dev.is_open
    np.testing.assert_array_equal(dev.applied, np.zeros(2))
    assert wait_until(lambda: len(service.commands) and not service.commands[-1].any())  # the zero reached the service


def test_a_service_that_goes_away_mid_trial_is_a_clear_error_and_the_force_is_zero(service, learned):
    """Loss of service (killed): the connection drops; the run ends with the error; nothing pushes."""
    res, dev = _guided_run_that_loses_the_service(service, learned, service.hang_up)
    assert res.error is not None and "Inverse Service" in res.error
    assert any(w in res.error for w in ("closed the connection", "failed", "no reply"))
    np.testing.assert_array_equal(dev.applied, np.zeros(2))
    assert not service.force.any()  # the service dropped the client's force with the client


@pytest.mark.parametrize(
    "setup, message",
    [
        (dict(no_device=True), "lists no Inverse3"),
        (dict(ready=False), "not ready"),
    ],
)
def test_an_inventory_without_a_usable_device_is_refused_at_open(setup, message):
    with MockInverseService(**setup) as svc:
        with pytest.raises(DeviceError, match=message):
            HaplyDevice(url=svc.url).open()


def test_an_unknown_device_id_and_an_absent_service_are_clear_errors(service):
    with pytest.raises(DeviceError, match=r"no Inverse3 'ABCD' on the service \(it lists \['049D'\]\)"):
        HaplyDevice(url=service.url, device_id="ABCD").open()
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceError, match=r"nothing answers at ws://127.0.0.1:\d+ .*Inverse Service running there"):
        HaplyDevice(url=f"ws://127.0.0.1:{port}", connect_timeout_s=0.5).open()


@pytest.mark.parametrize(
    "tamper, message",
    [
        (lambda m: "not json {", "not JSON"),
        (lambda m: json.dumps({"inverse3": "x"}), "without an 'inverse3' list"),
        (lambda m: json.dumps({**m, "inverse3": [{**m["inverse3"][0], "state": {}}]}), "numeric cursor_position"),
        (lambda m: json.dumps(m).replace('"x": 0.0', '"x": NaN', 1), "non-finite"),
        (lambda m: json.dumps({**m, "inverse3": []}), "no longer on the service"),
    ],
)
def test_a_malformed_state_is_a_device_error_that_leaves_zero_force(service, tamper, message):
    service.x = np.zeros(3)  # "x": 0.0 appears in the message for the NaN case
    service.tamper = tamper  # the inventory stays whole: the state updates after it are not
    dev = HaplyDevice(url=service.url)
    dev.open()
    with pytest.raises(DeviceError, match=message):
        dev.read()
    dev.close()
    np.testing.assert_array_equal(dev.applied, np.zeros(2))
    assert wait_until(lambda: len(service.commands) and not service.commands[-1].any())


def test_bad_arguments_are_refused_with_their_name():
    for kwargs, what in [
        (dict(axes=(0, 0)), "axes"),
        (dict(url="http://127.0.0.1:10001"), "ws://"),
        (dict(url="ws://"), "names no host"),
        (dict(url="ws://:10001"), "names no host"),
        (dict(url="ws://127.0.0.1:99999"), "bad port"),
        (dict(url="ws://127.0.0.1:abc"), "bad port"),
        (dict(service_version="2.0"), "service_version"),
        (dict(timeout_s=0.0), "timeout_s"),
        (dict(max_force=-1.0), "max_force"),
    ]:
        with pytest.raises(ValueError, match=what):
            HaplyDevice(**kwargs)


@pytest.mark.slow
def test_teleop_on_the_mock_with_a_simulated_operator_reaches_the_goal(service, tmp_path):
    """``dsguide teleop --device haply:URL``: the paced Python loop over the WebSocket, a simulated
    person's hand on the mock's handle, guided to the goal; the log is written."""
    from dsguide import jobs
    from dsguide.learning import learn
    from dsguide.teleop.scenarios import scene_demonstrations

    scene = default_scene()
    mapping = scene.mapping()
    x3 = np.array([mapping.x_m0[0], -0.12, mapping.x_m0[1]])
    service.x = x3
    op = Expert()
    model = learn(scene_demonstrations(scene), attractor=scene.goal).model
    op.reset(scene, mapping, scene.device["rate"], 60_000, VSDS(model, mapping), np.random.default_rng(0))

    def hand(t, x, v, f):
        out = np.zeros(3)
        out[[0, 2]] = op.force(t, x[[0, 2]], v[[0, 2]], f[[0, 2]])
        return out

    service.set_hand(hand)
    result = jobs.teleop(device=f"haply:{service.url}", controller="vsds", log_dir=tmp_path, operator="none")
    assert result.summary["outcome"] == "goal"
    assert result.summary["timing"]["ticks"] > 500 and service.errors == []
    assert wait_until(lambda: service.force_at_disconnect is not None)
    np.testing.assert_array_equal(service.force_at_disconnect, np.zeros(3))


# ---------------------------------------------------------------- dsguide serve --device haply
def _frames_until_end(session, enough_ticks: int = 10**9, seconds: float = 60.0) -> list[dict]:
    """Watch the session as the server does until a trial_end (or the loop's ticks reach ``enough_ticks``)."""
    import time

    events: list[dict] = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not any(e["type"] == "trial_end" for e in events):
        if session.timing().get("loop", {}).get("ticks", 0) >= enough_ticks:
            break
        time.sleep(0.01)
        events += session.frame()[1]
    return events


def _app_msg(**fields):
    from dsguide.app.protocol import parse_message

    return parse_message(json.dumps(fields))


def test_a_person_on_a_haply_device_in_the_app_feels_the_guidance_and_a_stop_leaves_zero(service, tmp_path):
    from dsguide.app.session import AppSession
    from dsguide.teleop.trial import TrialLog

    scene = default_scene()
    s = AppSession(scene, tmp_path, device=f"haply:{service.url}")
    hello = s.hello()
    assert hello["device"] == "Haply Inverse3" and hello["coupling"] is None
    (started,) = s.handle(_app_msg(type="start_trial", controller="VS", start="default"))
    assert started["type"] == "trial_started" and started["loop"] == "DeviceLoop"
    state, _ = s.frame()
    np.testing.assert_allclose(state["robot"], scene.starts["default"], atol=2e-3)  # the robot starts at the start
    events = _frames_until_end(s, enough_ticks=300)
    assert not [e for e in events if e["type"] == "error"], events
    ended = [e for e in events if e["type"] == "trial_end"]
    (end,) = ended or s.handle(_app_msg(type="stop_trial"))
    assert end["outcome"] in ("stopped", "goal", "collision")
    log = TrialLog.load(tmp_path / "logs" / end["log"])
    assert log.meta["device"] == "Haply Inverse3" and log.meta["operator"] == "person (Haply Inverse3)"
    assert len(log) > 200 and np.linalg.norm(log.uc, axis=1).max() > 0
    assert np.linalg.norm(np.array(service.commands), axis=1).max() <= min(6.0, scene.device["max_force"]) + 1e-9
    assert wait_until(lambda: service.force_at_disconnect is not None)
    np.testing.assert_array_equal(service.force_at_disconnect, np.zeros(3))
    s.close()


def test_a_lost_service_in_the_app_voids_the_trial_and_says_why(service, tmp_path):
    from dsguide.app.session import AppSession

    s = AppSession(default_scene(), tmp_path, device=f"haply:{service.url}")
    s.handle(_app_msg(type="start_trial", controller="VS", start="default"))
    assert wait_until(lambda: s.timing().get("loop", {}).get("ticks", 0) >= 50)
    service.hang_up()
    events = _frames_until_end(s)
    kinds = [e["type"] for e in events]
    assert kinds[-2:] == ["error", "trial_end"] and "Inverse Service" in events[-2]["message"], events
    assert events[-1]["outcome"] == "void" and s.trial is None
    (reply,) = s.handle(_app_msg(type="start_trial", controller="VS", start="default"))  # no service: no trial
    assert reply["type"] == "error" and "nothing answers at" in reply["message"] and s.trial is None
    s.close()


def test_the_probe_reads_the_inventory_without_commanding_anything(service):
    from dsguide.devices.haply import probe

    assert probe(service.url) == f"at {service.url}: Inverse3 049D"
    assert service.commands == [] and service.messages == 0  # nothing was sent on the channel
    with socket.socket() as s:  # something that listens but is not the service: it never answers the handshake
        s.bind(("127.0.0.1", 0))
        s.listen()
        said = probe(f"ws://127.0.0.1:{s.getsockname()[1]}", timeout_s=0.2)
    assert said.startswith("not at ws://127.0.0.1:") and "handshake" in said


def test_a_force_of_the_wrong_shape_and_a_malformed_address_are_one_line_errors(service, capsys):
    from dsguide.cli import main
    from dsguide.errors import UserError

    with HaplyDevice(url=service.url) as dev:
        dev.read()
        with pytest.raises(UserError, match=r"a force of shape \(3,\) for a 2-D device"):
            dev.write_force([1.0, 0.0, 0.0])
    for url, what in [("ws://", "names no host"), ("ws://127.0.0.1:99999", "bad port")]:
        assert main(["teleop", "--device", f"haply:{url}", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_device_that_never_answers_leaves_no_log_folder_behind(tmp_path, capsys):
    """``dsguide teleop --device haply:URL`` with nothing listening: one line naming the address, exit 2, and the
    log folder the command made for this run is gone again (nothing was logged); an existing one is kept."""
    from dsguide.cli import main

    url = "ws://127.0.0.1:9"
    assert main(["teleop", "--device", f"haply:{url}", "--seconds", "1", "--log", str(tmp_path / "new"), "--quiet"]) == 2
    assert f"nothing answers at {url}" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    assert main(["teleop", "--device", f"haply:{url}", "--seconds", "1", "--log", str(kept), "--quiet"]) == 2
    assert kept.is_dir()
