"""The browser app's state, apart from any transport: the scene, the model, the live loop and the study.

:class:`AppSession` takes validated messages (:mod:`dsguide.app.protocol`) and returns replies;
:meth:`AppSession.frame` is called at display rate — by the server's own ticker, whether or not a
page is connected — and returns the live state and the events (the tunnel left, a trial's end, a
model update). The server (:mod:`dsguide.app.server`) only moves JSON between it and the pages; the
tests drive it directly too.

The person holds a **virtual handle** (the mouse): a spring-damper ``u_h = K (handle - x_m) - B xdot_m``
between the handle, mapped to the master frame, and the simulated master carries the operator's
force into the same loop that renders the guidance (:data:`HAND_STIFFNESS`, :data:`HAND_DAMPING`).
The loop is :class:`dsguide.rt.HapticLoop` (native, its own thread without the GIL) or, on the
Python backend, :class:`dsguide.rt.PythonHapticLoop`, at the scene's device rate, sharing the machine
with the server and the browser (:data:`dsguide.rt.SHARED_SPIN_SECONDS`).

**What a trial is** (the rules the page states):

- A trial *begins when the hand holds the handle*: its loop starts at the first press within
  :data:`GRAB_RADIUS` of the robot, not at *Start* (untouched, VSDS would carry the robot to the goal
  alone in 3 s, a trial no one performed). A press elsewhere is ignored, with a message: a real
  handle is grasped where it is.
- A study trial whose hand was off the handle for more than :data:`HANDS_OFF_LIMIT_S` is **void**:
  not a success, not a failure, not in ``trials.csv``; it is logged in ``void.csv`` and done again.
  So is one whose controlling page went away, whose loop died, or that the experimenter voided.
  Every log records when the hand held the handle (``meta.hand_held``).
- When the controlling page goes away, the handle is released (no ghost hand pulls the next trial).

With ``device="forcedimension"`` the person holds a Force Dimension device instead and *feels* the
guidance: each trial's native loop opens the device at *Start* (the hand is on the device, which
cannot tell whether it is held: the experimenter watches), the controller is reset where the handle
is, the mouse is not coupled to anything, and the page shows what the hand does. A failed SDK call
ends the trial with zero force and an ``error`` event. With ``device="haply"`` (or
``"haply:ws://HOST:PORT"``) it is a Haply Inverse3 through the Inverse Service, the same way, in a
Python loop thread (:class:`dsguide.devices.DeviceLoop`): a lost service ends the trial likewise.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._version import __version__
from ..devices.device_loop import open_device_loop
from ..devices.forcedimension import ForceDimensionDevice, sdk_library
from ..devices.haply import HaplyDevice, check_url
from ..devices.loop import open_native
from ..ds.store import model_digest
from ..errors import DeviceError, LogLostError, UserError
from ..io import unique_path
from ..learning import learn
from ..rt import SHARED_SPIN_SECONDS, make_loop
from ..scene import Scene
from ..study.protocol import build_controller
from ..study.tables import CONDITIONS
from ..teleop.conditions import CONDITION_NAMES, condition_controller
from ..teleop.metrics import cut_at_outcome, live_event, trial_metrics
from ..teleop.scenarios import scene_demonstrations
from ..teleop.teach import TeachError, demonstration_from_log, refine_from_log
from ..teleop.trial import prepare_trial
from . import DEVICES
from . import protocol as P
from .study import (
    StudyError,
    StudyRecorder,
    check_study_folder,
    current_participant,
    frozen_study,
    normalise_code,
    set_current,
)
from .view import edited_scene, guidance_view, robot_frame, trial_mappings

__all__ = ["GRAB_RADIUS", "HANDS_OFF_LIMIT_S", "HAND_DAMPING", "HAND_STIFFNESS", "AppSession"]

HAND_STIFFNESS = 800.0
"""Stiffness of the virtual coupling between the mouse handle and the master [N/m] (master frame)."""
HAND_DAMPING = 16.0
"""Damping of the virtual coupling [N s/m] (0.5 of critical for the 0.3 kg master)."""
GRAB_RADIUS = 0.03
"""A press takes the handle when it is at most this far from the robot [m] (robot frame)."""
HANDS_OFF_LIMIT_S = 1.0
"""A study trial with the hand off the handle for longer than this [s] is void."""
MAX_BOXES = 32
"""The most boxes the browser app's scene may hold (every page shares it)."""
MAX_EDITS_PER_S = 10
"""Scene edits applied per second at most after a burst of :data:`EDIT_BURST` (each rebuilds the guidance);
faster ones are refused, not queued."""
EDIT_BURST = 8
NAMES = CONDITION_NAMES
_ASKED = {"trial": "a trial", "questionnaire": "a questionnaire", "preference": "the preference"}


@dataclass
class _Trial:
    """The running (or armed: waiting for the hand) trial."""

    kind: str  # "free play", "demonstration", "study"
    condition: str
    start: np.ndarray
    mapping: object
    controller: object
    loop: object
    refine: bool = False
    spec: object = None
    label: str = ""
    started: bool = False  # the loop runs (the hand took the handle; at once on a device)
    wall0: float = 0.0  # perf_counter at the loop's start
    was_active: bool = False
    escaped_at: float | None = None
    held: list = field(default_factory=list)  # [[from, to], ...] trial seconds the hand held the handle
    off_since: float | None = None  # perf_counter when the hand let go (None: held, or not started)


class AppSession:
    """One person at one simulated device (see the module).

    Parameters
    ----------
    scene : Scene
        2-D (the page draws a plane).
    out : Path
        Where trial logs (``logs/``) and the study's tables (``study/``) go. A study folder with a
        participant at the controls (``study/current.json``) is resumed at once.
    study_trials : int
        Main trials per condition in study mode.
    seed : int
        The study's seed (the counterbalanced orders).
    rate_hz : float, optional
        Loop rate (default the scene's device rate).
    device : {"sim", "forcedimension", "haply"} or "haply:ws://HOST:PORT"
        The simulated master moved by the mouse, a Force Dimension device in the person's hand
        (needs the native core and the SDK: checked here), or a Haply Inverse3 through the Inverse
        Service (default address, or the one given; reached at each trial's start).
    """

    def __init__(
        self,
        scene: Scene,
        out,
        *,
        study_trials: int = 3,
        seed: int = 0,
        rate_hz: float | None = None,
        device: str = "sim",
    ):
        if scene.dim != 2:
            raise UserError(f"{scene.source}: the browser app draws 2-D scenes; this one is {scene.dim}-D")
        if device not in DEVICES and not device.startswith("haply:ws://"):
            raise UserError(f"unknown device {device!r}; expected one of {list(DEVICES)} or haply:ws://HOST:PORT")
        self.haply_url = device[len("haply:") :] if device.startswith("haply:") else None
        if self.haply_url is not None:
            check_url(self.haply_url)  # a malformed address: refused at start, not at the first trial
        self.device_kind = "haply" if device.startswith("haply") else device
        self.hardware = self.device_kind != "sim"
        self.device_name = {"sim": "simulated master", "forcedimension": "Force Dimension device", "haply": HaplyDevice.name}[
            self.device_kind
        ]
        if self.device_kind == "forcedimension":
            from ..native import native_core

            if native_core() is None:
                raise ImportError("the app on a Force Dimension device runs the native real-time loop: see `dsguide info`")
            sdk_library()  # no SDK: a clear error now, not at the first trial
        self.scene = self.base_scene = scene
        self._last_edit, self._edit_tokens = time.monotonic(), float(EDIT_BURST)
        self.out = Path(out)
        (self.out / "logs" / "void").mkdir(parents=True, exist_ok=True)
        self.rate = float(rate_hz or scene.device["rate"])
        self.study_trials, self.seed = int(study_trials), int(seed)
        self._lock = threading.RLock()
        self._scene_demos = scene_demonstrations(scene)  # what "back to the scene's" restores
        self.model = learn(self._scene_demos, attractor=scene.goal).model
        self._view: tuple | None = None  # (guidance message, mappings per start), rebuilt after a model or scene change
        self.trial: _Trial | None = None
        self.study: StudyRecorder | None = None
        self._free_play: tuple | None = None  # the model and scene a study set aside, restored when it is left
        self.hand_seq = 0
        self.hand_t = 0.0
        self._hand: np.ndarray | None = None  # the handle while the mouse is pressed (robot frame), else None
        self._grabbed = False  # the pressed handle holds the robot (it was pressed on it)
        self._told_far = False
        self._late: list[float] = []
        self.resume_error: str | None = None
        self.notice: str | None = None  # said to the next page: a trial voided because the server was killed in it
        check_study_folder(self.out / "study", scene=scene, trials=self.study_trials, seed=self.seed)  # at start, not at a page
        code = current_participant(self.out / "study")
        if code is not None:  # a restart mid-study: the participant goes on at their exact step
            try:
                self._enter_study(code)
            except (StudyError, ValueError) as exc:
                self.resume_error = f"the study of {code} was not resumed: {exc}"

    # ------------------------------------------------------------ what the page draws
    def hello(self) -> dict:
        from ..native import backend

        return {
            "type": "hello",
            "version": __version__,
            "backend": backend(),
            "scene": robot_frame(self.scene),
            "controllers": {c: NAMES[c] for c in CONDITIONS},
            "coupling": None if self.hardware else {"stiffness_N_m": HAND_STIFFNESS, "damping_N_s_m": HAND_DAMPING},
            "device": self.device_name,
            "rate_hz": self.rate,
            "grab_radius_m": GRAB_RADIUS,
            "hands_off_limit_s": HANDS_OFF_LIMIT_S,
            "tlx_scales": list(P.TLX_SCALES),
            "tlx_pairs": [list(p) for p in P.TLX_PAIRS],
            "gq_values": list(P.GQ_VALUES),
        }

    def guidance(self) -> dict:
        """The learned field, the VSDS reference of the default start, its tunnel border and the workspaces (robot frame)."""
        return self._views()[0]

    def _views(self) -> tuple:
        with self._lock:
            if self._view is None:
                mappings = trial_mappings(self.scene, self.model)
                self._view = (guidance_view(self.scene, self.model, mappings), mappings)
            return self._view

    def _changed(self) -> None:
        """The model or the scene changed: the page's drawing and the trials' mappings are rebuilt."""
        self._view = None

    # ------------------------------------------------------------ messages
    def handle(self, msg) -> list[dict]:
        """Act on one validated message; returns the replies (``error`` replies for refused actions)."""
        try:
            if msg.type in ("hand", "ping"):  # the hot path: the loop's set_hand is thread-safe; no lock
                return self._dispatch(msg)
            with self._lock:
                return self._dispatch(msg)
        except (ValueError, RuntimeError) as exc:
            return [{"type": "error", "message": str(exc)}]

    def _dispatch(self, msg) -> list[dict]:
        kind = msg.type
        if kind == "hand":
            return self._hand_message(msg)
        if kind == "ping":
            return [{"type": "pong", "t": msg.t}]
        if kind == "stop_trial":
            if self.trial is None:
                return [{"type": "error", "message": "no trial is running"}]
            if msg.void:
                return self._end("void", void="the experimenter voided it")
            return self._end("stopped")
        if kind in ("study_start", "study_trial", "study_leave", "questionnaire", "preference"):
            return self._study_message(msg)
        if self.study is not None:  # free play is set aside while a study runs
            raise UserError(
                f"a study is running (participant {self.study.participant}): the model, the scene and the trials are the "
                "study's; press 'Leave the study' on the Study tab first"
            )
        if kind == "start_trial":
            return self._start(msg.controller, msg.start, kind="free play", refine=msg.refine)
        if kind == "demonstrate":
            return self._start("FR", msg.start, kind="demonstration")
        if kind == "reset_model":
            self._idle("the model")
            self.model = learn(self._scene_demos, attractor=self.scene.goal).model
            self._changed()
            return [{"type": "model_reset", "points": self.model.n_points}, self.guidance()]
        if kind in ("box_add", "box_update", "box_delete"):
            return self._edit(msg)
        raise UserError(f"unhandled message type {kind!r}")  # pragma: no cover - the protocol lists them all

    def _idle(self, what: str) -> None:
        if self.trial is not None:
            raise UserError(f"a trial is running: stop it before changing {what}")

    # ------------------------------------------------------------ the handle
    def _hand_message(self, msg) -> list[dict]:
        x = None if msg.x is None else np.asarray(msg.x, dtype=float)
        if x is not None and x.shape != (self.scene.dim,):  # checked before anything keeps it
            raise UserError(f"the handle has {x.size} coordinates; the scene is {self.scene.dim}-D")
        self.hand_seq, self.hand_t = msg.seq, msg.t
        if x is None:
            self.release_hand()
            return []
        self._hand = x
        tr = self.trial
        if tr is None or self.hardware:  # on hardware the person's hand is on the device, not the mouse
            return []
        if not self._grabbed:
            robot = tr.start if not tr.started else tr.mapping.to_remote(np.asarray(tr.loop.snapshot()["x"], dtype=float))
            if float(np.linalg.norm(x - robot)) > GRAB_RADIUS:
                if self._told_far:
                    return []
                self._told_far = True
                return [{"type": "error", "message": "press on the robot (the blue disc) to take the handle"}]
            self._grabbed, self._told_far = True, False
            if not tr.started:
                with self._lock:
                    if self.trial is tr and not tr.started:
                        self._begin(tr)
            if tr.off_since is not None:
                now = time.perf_counter()
                tr.held.append([round(now - tr.wall0, 3), None])
                tr.off_since = None
        tr.loop.set_hand(tr.mapping.to_master(x), HAND_STIFFNESS, HAND_DAMPING)
        return []

    def release_hand(self) -> None:
        """The mouse let go of the handle (or its page went away): the coupling is released."""
        self._hand, self._grabbed, self._told_far = None, False, False
        tr = self.trial
        if tr is None or self.hardware or not tr.started:
            return
        tr.loop.release_hand()
        if tr.off_since is None:
            now = time.perf_counter()
            tr.off_since = now
            if tr.held and tr.held[-1][1] is None:
                tr.held[-1][1] = round(now - tr.wall0, 3)

    def page_left(self) -> list[dict]:
        """The controlling page went away: the handle is released, a running trial is void (nobody performs it)."""
        with self._lock:
            self.release_hand()
            if self.trial is None:
                return []
            return self._end("void", void="the page that controlled the trial went away")

    # ------------------------------------------------------------ trials
    def _start(
        self, condition: str, start_name: str, *, kind: str, refine: bool = False, spec=None, label: str = ""
    ) -> list[dict]:
        if self.trial is not None:
            raise UserError("a trial is running: stop it first")
        sc = self.scene
        if start_name not in sc.starts:
            raise UserError(f"unknown start {start_name!r}; the scene has {sorted(sc.starts)}")
        start = sc.starts[start_name]
        if kind == "study":
            ctrl = build_controller(condition, self.model, sc, start)  # the study's controllers (VSDS without tunnel)
        else:
            ctrl = condition_controller(condition, self.model, sc, start)  # VSDS with its tunnel: overrule and teach
        if self.hardware:
            mapping, loop = self._open_device(ctrl)
        else:  # one placement of the master per start, whatever the condition (dsguide.app.view)
            mapping, dev = prepare_trial(
                sc, ctrl, None, start, seed=0, rate=self.rate, n_ticks=0, mapping=self._views()[1][start_name]
            )
            loop = make_loop(ctrl, dev, self.rate, spin=SHARED_SPIN_SECONDS)
        refine = refine and condition == "VS"
        tr = self.trial = _Trial(kind, condition, start, mapping, ctrl, loop, refine=refine, spec=spec, label=label)
        self._grabbed = False  # a new trial is taken by a new press on the robot, never by the last one's hand
        if self.hardware:
            self._begin(tr)
        name = label or NAMES[condition]
        started = {"type": "trial_started", "kind": kind, "controller": None if label else condition, "name": name}
        return [{**started, "start": start.tolist(), "refine": refine, "loop": type(loop).__name__, "waiting": not tr.started}]

    def _begin(self, tr: _Trial) -> None:
        if tr.kind == "study":
            self.study.begin_trial(tr.spec)
        tr.wall0 = time.perf_counter()
        tr.started = True
        tr.held.append([0.0, None])
        if not self.hardware and self._hand is not None:
            tr.loop.set_hand(tr.mapping.to_master(self._hand), HAND_STIFFNESS, HAND_DAMPING)
        tr.loop.start()

    def _open_device(self, ctrl):
        """The loop on the hardware device, the controller reset where the handle is (the robot starts
        at the trial's start wherever the handle is): native on a Force Dimension device, a Python
        thread on a Haply Inverse3."""
        try:
            if self.device_kind == "haply":
                url = {"url": self.haply_url} if self.haply_url else {}
                loop, mapping = open_device_loop(ctrl, HaplyDevice.for_scene(self.scene, rate_hz=self.rate, **url))
            else:
                device = ForceDimensionDevice.for_scene(self.scene, rate_hz=self.rate)
                loop, mapping = open_native(ctrl, device, spin=SHARED_SPIN_SECONDS)
        except DeviceError as exc:
            raise RuntimeError(f"{exc} (the trial did not start)") from None
        return mapping, loop

    def frame(self) -> tuple[dict, list[dict]]:
        """The live state (``state`` message) and the events since the last frame; ends a trial at its event."""
        with self._lock:
            tr = self.trial
            events: list[dict] = []
            state = {"type": "state", "hand_seq": self.hand_seq, "hand_t": self.hand_t, "trial": None}
            if tr is None:
                return state, events
            study = tr.kind == "study"
            state["trial"] = {"kind": tr.kind, "controller": None if study else tr.condition, "label": tr.label,
                              "refine": tr.refine, "waiting": not tr.started}  # fmt: skip
            if not tr.started:
                state.update(t=0.0, robot=tr.start.tolist(), force=[0.0] * self.scene.dim, force_norm=0.0, active=False)
                return state, events
            snap = tr.loop.snapshot()
            x_m = np.asarray(snap["x"], dtype=float)
            x_r = tr.mapping.to_remote(x_m)
            force = np.asarray(snap["force"], dtype=float)
            active = bool(snap["active"])
            self._late.append(float(snap["lateness"]))
            state.update(
                t=snap["t"],
                robot=np.round(x_r, 5).tolist(),
                force=np.round(force, 4).tolist(),
                force_norm=float(np.linalg.norm(force)),
                active=active,
                k_perp=float(snap["k_perp"]),
                closeness=float(snap["closeness"]),
                fault=int(snap["fault"]),
                lateness_us=1e6 * float(snap["lateness"]),
                held=tr.off_since is None,
            )
            tunnel = getattr(tr.controller, "tunnel_enabled", False)
            if tunnel and tr.was_active and not active and tr.escaped_at is None:
                tr.escaped_at = float(snap["t"])
                events.append({"type": "tunnel_left", "t": tr.escaped_at, "robot": state["robot"]})
            tr.was_active = tr.was_active or active
            if not tr.loop.running:  # the loop ended by itself (a failed device call, a dead thread): zero force
                why = getattr(tr.loop, "error", None) or "the haptic loop stopped by itself"
                events.append({"type": "error", "message": f"{why}; the force was zeroed"})
                return state, events + self._end("void", void=f"the loop stopped: {why}")
            if study and tr.off_since is not None and time.perf_counter() - tr.off_since > HANDS_OFF_LIMIT_S:
                return state, events + self._end(
                    "void", void=f"the hand was off the handle for more than {HANDS_OFF_LIMIT_S:g} s"
                )
            event = live_event(self.scene, x_r, snap["t"])
            if event is not None:
                events += self._end(event)
                state["trial"] = None  # sent after the events: the page must not draw the ended trial as running
            return state, events

    def _end(self, reason: str, *, void: str | None = None) -> list[dict]:
        """End the trial: ``reason`` is why the watcher stopped it; ``void`` says why it is no trial at all."""
        tr, self.trial = self.trial, None
        tr.loop.stop()
        study = self.study if tr.kind == "study" else None
        if study is not None:  # written below, whatever the outcome: no longer in progress
            study.end_trial()
        if not tr.started:  # armed, never begun: nothing happened, nothing is written
            out = [{"type": "trial_end", "outcome": "cancelled", "success": False, "time_s": None, "duration_s": 0.0,
                    "log": None, "kind": tr.kind, "void": void}]  # fmt: skip
            return out + ([self.study_message()] if study is not None else [])
        if tr.off_since is None and tr.held and tr.held[-1][1] is None:
            tr.held[-1][1] = round(time.perf_counter() - tr.wall0, 3)
        lost = None
        try:
            log = tr.loop.log()
        except LogLostError as exc:  # the rows kept are saved; the trial cannot count
            log, lost = exc.log, str(exc)
        log.xr, log.vr = tr.mapping.to_remote(log.xm), tr.mapping.velocity_to_remote(log.vm)
        if void is None:
            log, outcome = cut_at_outcome(log, self.scene, reason)
        else:
            outcome = "void"
        if lost is not None and void is None:
            outcome, void = "void", lost
        if not len(log) and void is None:
            outcome, void = "void", "the trial ended before the loop's first sample"
        log.meta.update(
            controller=type(tr.controller).__name__,
            condition=tr.condition,
            operator=f"person ({self.device_name})" if self.hardware else "person (browser)",
            outcome=outcome,
            scene=self.scene.name,
            start=tr.start.tolist(),
            source="dsguide serve",
            kind=tr.kind,
            model={"digest": model_digest(self.model), "points": self.model.n_points},
            hand_held=None if self.hardware else tr.held,
            coupling=None if self.hardware else {"stiffness_N_m": HAND_STIFFNESS, "damping_N_s_m": HAND_DAMPING},
            device=self.device_name,
            timing={k: v for k, v in tr.loop.timing().items() if isinstance(v, (int, float))},
        )
        if void is not None:
            log.meta["void"] = void
        if study is not None:
            log.meta.update(subject=study.participant, trial=tr.spec.trial)
            if void is None:
                path = study.folder / "logs" / study.log_name(tr.spec)
            else:
                path = study.folder / "logs" / "void" / study.void_log_name(tr.spec)
        else:
            path = self._log_path(tr, void is not None)
        if len(log):
            log.save(path)
        m = trial_metrics(log) if len(log) and void is None else {"success": False, "time_s": math.nan}
        duration = float(log.t[-1]) if len(log) else 0.0
        out = [{"type": "trial_end", "outcome": outcome, "success": bool(m["success"]), "time_s": _num(m["time_s"]),
                "duration_s": duration, "log": path.name if len(log) else None, "kind": tr.kind, "void": void}]  # fmt: skip
        if void is not None:  # no trial: nothing is recorded, learned or refined from it
            if study is not None:
                study.record_void(tr.spec, void, duration, path.name if len(log) else "")
                out.append(self.study_message())
            return out
        if study is not None:
            study.record_trial(tr.spec, m, outcome)
            out.append(self.study_message())
        elif tr.kind == "demonstration":
            out += self._learn_demonstration(log, outcome)
        elif tr.refine and tr.escaped_at is not None:
            out += self._refine(log, outcome, tr.escaped_at, np.asarray(tr.controller.curve_remote))
        return out

    def _log_path(self, tr: _Trial, void: bool) -> Path:
        folder = self.out / "logs" / ("void" if void else "")
        return unique_path(folder, f"{tr.kind.replace(' ', '-')}-{tr.condition}-{time.strftime('%Y%m%d-%H%M%S')}")

    def _learn_demonstration(self, log, outcome: str) -> list[dict]:
        try:
            demo = demonstration_from_log(log, outcome, name="browser demonstration")
        except TeachError as exc:
            return [{"type": "error", "message": str(exc)}]
        length = demo.path_length
        self.model = learn([demo], attractor=self.scene.goal).model
        self._changed()
        return [{"type": "model_learned", "points": self.model.n_points, "length_m": length}, self.guidance()]

    def _refine(self, log, outcome: str, escaped_at: float, reference: np.ndarray) -> list[dict]:
        """Algorithm 1 on the person's new way (:func:`~dsguide.teleop.teach.refine_from_log`)."""
        try:
            self.model, report = refine_from_log(self.model, log, outcome, escaped_at, reference, name="browser refinement")
        except TeachError as exc:
            return [{"type": "error", "message": str(exc)}]
        self._changed()
        return [
            {"type": "model_updated", "removed": report.removed, "added": report.added, "points": self.model.n_points},
            self.guidance(),
        ]

    # ------------------------------------------------------------ scene editing
    def _edit(self, msg) -> list[dict]:
        self._idle("the scene")
        now = time.monotonic()  # a token bucket: bursts of EDIT_BURST, then MAX_EDITS_PER_S (each edit rebuilds the guidance)
        self._edit_tokens = min(float(EDIT_BURST), self._edit_tokens + (now - self._last_edit) * MAX_EDITS_PER_S)
        self._last_edit = now
        if self._edit_tokens < 1.0:
            raise UserError(f"too many scene edits: at most {MAX_EDITS_PER_S} per second; this one was not applied")
        self._edit_tokens -= 1.0
        scene = edited_scene(self.scene, msg, MAX_BOXES)
        self.scene = scene
        self._changed()
        return [{"type": "scene", "scene": robot_frame(scene)}, self.guidance()]

    # ------------------------------------------------------------ study mode
    def _enter_study(self, participant: str) -> None:
        """Start or resume ``participant`` in the study of ``out/study`` (frozen at its first participant)."""
        folder = self.out / "study"
        base = self._free_play or (self.model, self.scene)
        model, scene, _ = frozen_study(folder, model=base[0], scene=base[1], trials=self.study_trials, seed=self.seed)
        recorder = StudyRecorder(folder, participant, trials=self.study_trials, seed=self.seed)
        self.notice = recorder.void_interrupted()
        if self._free_play is None:
            self._free_play = (self.model, self.scene)
        self.model, self.scene, self.study = model, scene, recorder
        self._changed()
        set_current(folder, recorder.participant)

    def _leave_study(self) -> None:
        self.study = None
        set_current(self.out / "study", None)
        if self._free_play is not None:
            self.model, self.scene = self._free_play
            self._free_play = None
            self._changed()

    def _study_message(self, msg) -> list[dict]:
        kind = msg.type
        if kind == "study_start":
            self._idle("the participant")
            try:
                self._enter_study(normalise_code(msg.participant))
            except StudyError as exc:
                raise UserError(str(exc)) from None
            notice = [{"type": "error", "message": self.notice}] if self.notice else []
            self.notice = None
            return [*notice, self.study_message(), {"type": "scene", "scene": robot_frame(self.scene)}, self.guidance()]
        if self.study is None:
            raise UserError("no study is running: start one with a participant code")
        if kind == "study_leave":
            self._idle("the study")
            self._leave_study()
            return [{"type": "study", "participant": None}, {"type": "scene", "scene": robot_frame(self.scene)}, self.guidance()]
        if kind == "study_trial":
            step = self.study.step()
            if step.kind != "trial":
                raise UserError(f"the study asks for the {step.kind} now, not {_ASKED['trial']}")
            label = f"condition {self.study.order.index(step.spec.condition) + 1}"
            return self._start(step.spec.condition, "default", kind="study", spec=step.spec, label=label)
        if kind == "questionnaire":
            return self._questionnaire(msg)
        return self._preference(msg)

    def study_message(self) -> dict:
        """The ``study`` message: the participant and the next step (read from the tables on disk)."""
        step = self.study.step()
        return {"type": "study", "participant": self.study.participant, "subject": self.study.subject,
                "resumed": self.study.resumed, "step": step.as_dict(self.study.order), "study_id": self.study.study_id,
                "model": {"digest": model_digest(self.model), "points": self.model.n_points}}  # fmt: skip

    def _same_study(self, msg) -> None:
        here = self.study.study_id
        if msg.study != here:
            raise UserError(f"this answer was given in another study ({msg.study}; this one is {here}): it was not written")

    def _questionnaire(self, msg) -> list[dict]:
        self._same_study(msg)
        study = self.study
        if study.has_questionnaire(msg.condition):  # a retry of an answer already on disk: acknowledged, not doubled
            return [{"type": "questionnaire_saved", "condition": msg.condition, "duplicate": True}, self.study_message()]
        step = study.step()
        if step.kind != "questionnaire" or step.condition != msg.condition:
            now = f"the questionnaire of {step.condition}" if step.kind == "questionnaire" else f"the {step.kind}"
            raise UserError(f"the study asks for {now} now, not the questionnaire of {msg.condition}")
        tlx = study.record_questionnaire(
            step.condition, dict(msg.ratings), list(msg.pairs), None if msg.gq is None else list(msg.gq)
        )
        return [{"type": "questionnaire_saved", "condition": step.condition, "tlx": tlx}, self.study_message()]

    def _preference(self, msg) -> list[dict]:
        self._same_study(msg)
        if self.study.has_preference():  # a retry: acknowledged once more
            return [{"type": "preference_saved", "duplicate": True}, self.study_message()]
        step = self.study.step()
        if step.kind != "preference":
            raise UserError(f"the study asks for the {step.kind} now, not {_ASKED['preference']}")
        self.study.record_preference(msg.preferred)
        return [{"type": "preference_saved"}, self.study_message()]

    # ------------------------------------------------------------ shutdown
    def timing(self) -> dict:
        """Lateness of the loop: sampled at display rate over the frames so far, and the running loop's own timing [s]."""
        a = np.asarray(self._late)
        out: dict = {"frames": int(a.size)}
        if a.size:
            out.update(frame_lateness_p50_s=float(np.percentile(a, 50)), frame_lateness_p99_s=float(np.percentile(a, 99)))
        tr = self.trial
        if tr is not None and tr.started:  # the running loop's own account: every tick's lateness
            out["loop"] = {"type": type(tr.loop).__name__, **tr.loop.timing()}
        return out

    def close(self) -> None:
        """Stop the loop (zero force); a trial in progress is void (its log kept, in a study in ``void.csv``)."""
        with self._lock:
            tr = self.trial
            if tr is not None:
                try:
                    self._end("void", void="the server stopped")
                except Exception:
                    with contextlib.suppress(Exception):
                        tr.loop.stop()
                    self.trial = None


def _num(v) -> float | None:
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)
