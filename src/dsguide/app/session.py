"""The browser app's state, apart from any transport: the scene, the model, the live loop and the study.

:class:`AppSession` takes validated messages (:mod:`dsguide.app.protocol`) and returns replies;
:meth:`AppSession.frame` is called at display rate and returns the live state and the events
(the tunnel left, a trial's end, a model update). The server (:mod:`dsguide.app.server`) only moves
JSON between it and the page; the tests drive it directly too.

The person holds a **virtual handle** (the mouse): a spring-damper ``u_h = K (handle - x_m) - B xdot_m``
between the handle, mapped to the master frame, and the simulated master carries the operator's
force into the same loop that renders the guidance (:data:`HAND_STIFFNESS`, :data:`HAND_DAMPING`).
The loop is :class:`dsguide.rt.HapticLoop` (native, its own thread without the GIL) or, on the
Python backend, :class:`dsguide.rt.PythonHapticLoop`, at the scene's device rate, sharing the machine
with the server and the browser (:data:`dsguide.rt.SHARED_SPIN_SECONDS`).

With ``device="forcedimension"`` the person holds a Force Dimension device instead and *feels* the
guidance: each trial's native loop opens the device, the controller is reset where the handle is
(the robot starts at the trial's start), the mouse is not coupled to anything, and the page shows
what the hand does. A failed SDK call ends the trial with zero force and an ``error`` event.
"""

from __future__ import annotations

import contextlib
import copy
import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .._version import __version__
from ..control import VSDS
from ..demos import Demonstration
from ..devices.base import DeviceError
from ..devices.forcedimension import ForceDimensionDevice, sdk_library
from ..devices.loop import open_native
from ..errors import LogLostError
from ..learning import incremental_update, learn
from ..rt import SHARED_SPIN_SECONDS, make_loop
from ..scene import BOX_KINDS, Box, Scene
from ..study.protocol import build_controller
from ..study.tables import CONDITIONS
from ..teleop.metrics import cut_at_outcome, live_event, trial_metrics
from ..teleop.scenarios import RECORDING_RATE, expert_demonstration
from ..teleop.trial import prepare_trial
from . import DEVICES
from . import protocol as P
from .study import StudyRecorder

__all__ = ["HAND_DAMPING", "HAND_STIFFNESS", "AppSession"]

HAND_STIFFNESS = 800.0
"""Stiffness of the virtual coupling between the mouse handle and the master [N/m] (master frame)."""
HAND_DAMPING = 16.0
"""Damping of the virtual coupling [N s/m] (0.5 of critical for the 0.3 kg master)."""
FIELD_GRID = (26, 18)
"""Arrows of the DS field drawn on the page (columns, rows over the scene's plot bounds)."""
TUNNEL_GRID = (140, 100)
"""Resolution of the grid the tunnel border is traced on."""
MAX_BOXES = 32
"""The most boxes the browser app's scene may hold (every page shares it)."""
MAX_EDITS_PER_S = 10
"""Scene edits applied per second at most after a burst of :data:`EDIT_BURST` (each rebuilds the guidance);
faster ones are refused, not queued."""
EDIT_BURST = 8
MIN_DEMO_LENGTH = 0.05
"""A demonstration shorter than this [m] is refused (a click is not a demonstration)."""
NAMES = {"VS": "VSDS", "FL": "flow", "OL": "open-loop impedance", "FR": "free mode"}
_ASKED = {"trial": "a trial", "questionnaire": "a questionnaire", "preference": "the preference"}


@dataclass
class _Trial:
    """The running trial."""

    kind: str  # "free play", "demonstration", "study"
    condition: str
    start: np.ndarray
    mapping: object
    controller: object
    loop: object
    refine: bool = False
    spec: object = None
    wall0: float = field(default_factory=time.perf_counter)
    was_active: bool = False
    escaped_at: float | None = None
    events: list = field(default_factory=list)


def _robot_frame(scene: Scene) -> dict:
    return {
        "name": scene.name,
        "axes": scene.axes,
        "bounds": list(scene.plot_bounds),
        "goal": scene.goal.tolist(),
        "tolerance": scene.goal_tolerance,
        "radius": scene.end_effector_radius,
        "starts": {k: v.tolist() for k, v in scene.starts.items()},
        "boxes": [{"name": b.name, "kind": b.kind, "min": b.lo.tolist(), "max": b.hi.tolist()} for b in scene.boxes],
        "time_limit": scene.time_limit,
        "max_force": scene.device["max_force"],
    }


class AppSession:
    """One person at one simulated device (see the module).

    Parameters
    ----------
    scene : Scene
        2-D (the page draws a plane).
    out : Path
        Where trial logs (``logs/``) and the study's tables (``study/``) go.
    scene_path : str, optional
        The scene's file (the expert demonstrates its waypoints); None for the paper's task.
    study_trials : int
        Main trials per condition in study mode.
    seed : int
        The study's seed (the counterbalanced orders).
    rate_hz : float, optional
        Loop rate (default the scene's device rate).
    device : {"sim", "forcedimension"}
        The simulated master moved by the mouse, or a Force Dimension device in the person's hand
        (needs the native core and the SDK: checked here).
    """

    def __init__(
        self,
        scene: Scene,
        out,
        *,
        scene_path=None,
        study_trials: int = 3,
        seed: int = 0,
        rate_hz: float | None = None,
        device: str = "sim",
    ):
        if scene.dim != 2:
            raise ValueError(f"{scene.source}: the browser app draws 2-D scenes; this one is {scene.dim}-D")
        if device not in DEVICES:
            raise ValueError(f"unknown device {device!r}; expected one of {list(DEVICES)}")
        self.hardware = device == "forcedimension"
        if self.hardware:
            from .._backend import native_core

            if native_core() is None:
                raise ImportError("the app on a Force Dimension device runs the native real-time loop: see `dsguide info`")
            sdk_library()  # no SDK: a clear error now, not at the first trial
        self.scene = self.base_scene = scene
        self._last_edit, self._edit_tokens = time.monotonic(), float(EDIT_BURST)
        self.out = Path(out)
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self.rate = float(rate_hz or scene.device["rate"])
        self.study_trials, self.seed = int(study_trials), int(seed)
        self._lock = threading.RLock()
        self._base_demos = [expert_demonstration(scene)] if scene_path else None
        self.model = learn(self._base_demos, attractor=scene.goal).model
        self._guidance_cache: dict | None = None
        self.trial: _Trial | None = None
        self.study: StudyRecorder | None = None
        self.hand_seq = 0
        self.hand_t = 0.0
        self._last_hand = None
        self._late: list[float] = []

    # ------------------------------------------------------------ what the page draws
    def hello(self) -> dict:
        from .._backend import backend

        return {
            "type": "hello",
            "version": __version__,
            "backend": backend(),
            "scene": _robot_frame(self.scene),
            "controllers": {c: NAMES[c] for c in CONDITIONS},
            "coupling": None if self.hardware else {"stiffness_N_m": HAND_STIFFNESS, "damping_N_s_m": HAND_DAMPING},
            "device": "Force Dimension device" if self.hardware else "simulated master",
            "rate_hz": self.rate,
            "tlx_scales": list(P.TLX_SCALES),
            "tlx_pairs": [list(p) for p in P.TLX_PAIRS],
            "gq_values": list(P.GQ_VALUES),
        }

    def guidance(self) -> dict:
        """The learned field, the VSDS reference of the default start and its tunnel border (robot frame)."""
        with self._lock:
            if self._guidance_cache is None:
                self._guidance_cache = self._compute_guidance()
            return self._guidance_cache

    def _compute_guidance(self) -> dict:
        import contourpy

        sc = self.scene
        x0, x1, y0, y1 = sc.plot_bounds
        xs, ys = np.linspace(x0, x1, FIELD_GRID[0]), np.linspace(y0, y1, FIELD_GRID[1])
        G = np.array([[x, y] for y in ys for x in xs])
        V = self.model(G)
        speed = np.linalg.norm(V, axis=1, keepdims=True)
        D = V / np.maximum(speed, 1e-12)
        vsds = VSDS(self.model, sc.mapping(sc.starts["default"]))
        pad = 0.1 * max(x1 - x0, y1 - y0)
        gx, gy = np.linspace(x0 - pad, x1 + pad, TUNNEL_GRID[0]), np.linspace(y0 - pad, y1 + pad, TUNNEL_GRID[1])
        GX, GY = np.meshgrid(gx, gy)
        close = vsds.closeness(vsds.mapping.to_master(np.column_stack([GX.ravel(), GY.ravel()]))).reshape(GX.shape)
        lines = contourpy.contour_generator(gx, gy, close).lines(vsds.threshold)
        return {
            "type": "guidance",
            "reference": np.round(vsds.curve_remote, 5).tolist(),
            "tunnel": [np.round(seg, 5).tolist() for seg in lines],
            "field": np.round(np.column_stack([G, D]), 4).tolist(),
            "points": self.model.n_points,
            "reference_collides": sc.path_collides(vsds.curve_remote),
            "k_perp_range": [float(vsds.k_perp.min()), float(vsds.k_perp.max())],
        }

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
            return self._hand(msg)
        if kind == "ping":
            return [{"type": "pong", "t": msg.t}]
        if kind == "start_trial":
            step = self.study.step() if self.study is not None else None
            if step is not None and step.kind != "done":  # in a study, the protocol picks the trial
                return self._study_trial(step)
            return self._start(msg.controller, msg.start, kind="free play", refine=msg.refine)
        if kind == "demonstrate":
            return self._start("FR", msg.start, kind="demonstration")
        if kind == "stop_trial":
            return self._end("stopped") if self.trial else [{"type": "error", "message": "no trial is running"}]
        if kind == "reset_model":
            self._idle("the model")
            self.model = learn(self._base_demos, attractor=self.scene.goal).model
            self._guidance_cache = None
            return [{"type": "model_reset", "points": self.model.n_points}, self.guidance()]
        if kind in ("box_add", "box_update", "box_delete"):
            return self._edit(msg)
        if kind == "study_start":
            self._idle("a study")
            self.study = StudyRecorder(self.out / "study", msg.participant, trials=self.study_trials, seed=self.seed)
            return [self.study_message()]
        if kind == "questionnaire":
            return self._questionnaire(msg)
        if kind == "preference":
            return self._preference(msg)
        raise ValueError(f"unhandled message type {kind!r}")  # pragma: no cover - the protocol lists them all

    def _idle(self, what: str) -> None:
        if self.trial is not None:
            raise ValueError(f"a trial is running: stop it before changing {what}")

    def _hand(self, msg) -> list[dict]:
        self.hand_seq, self.hand_t = msg.seq, msg.t
        self._last_hand = None if msg.x is None else np.asarray(msg.x, dtype=float)
        tr = self.trial
        if tr is None or self.hardware:  # on hardware the person's hand is on the device, not the mouse
            return []
        if self._last_hand is None:
            tr.loop.release_hand()
        else:
            if self._last_hand.shape != (self.scene.dim,):
                raise ValueError(f"the handle has {self._last_hand.size} coordinates; the scene is {self.scene.dim}-D")
            tr.loop.set_hand(tr.mapping.to_master(self._last_hand), HAND_STIFFNESS, HAND_DAMPING)
        return []

    # ------------------------------------------------------------ trials
    def _start(self, condition: str, start_name: str, *, kind: str, refine: bool = False, spec=None) -> list[dict]:
        if self.trial is not None:
            self._end("stopped")
        sc = self.scene
        if start_name not in sc.starts:
            raise ValueError(f"unknown start {start_name!r}; the scene has {sorted(sc.starts)}")
        start = sc.starts[start_name]
        if condition == "VS" and kind != "study":
            ctrl = VSDS(self.model, sc.mapping(start))  # tunnel on: the operator may overrule and teach
        else:
            ctrl = build_controller(condition, self.model, sc, start)  # the study's controllers (VSDS without tunnel)
        if self.hardware:
            mapping, loop = self._open_device(ctrl)
        else:
            mapping, dev = prepare_trial(sc, ctrl, None, start, seed=0, rate=self.rate, n_ticks=0)
            loop = make_loop(ctrl, dev, self.rate, spin=SHARED_SPIN_SECONDS)
            if self._last_hand is not None:
                loop.set_hand(mapping.to_master(self._last_hand), HAND_STIFFNESS, HAND_DAMPING)
        self.trial = _Trial(kind, condition, start, mapping, ctrl, loop, refine=refine and condition == "VS", spec=spec)
        loop.start()
        started = {"type": "trial_started", "kind": kind, "controller": condition, "name": NAMES[condition]}
        return [{**started, "start": start.tolist(), "refine": self.trial.refine, "loop": type(loop).__name__}]

    def _open_device(self, ctrl):
        """A native loop on the Force Dimension device, the controller reset where the handle is
        (the robot starts at the trial's start wherever the handle is)."""
        device = ForceDimensionDevice.for_scene(self.scene, rate_hz=self.rate)
        try:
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
                trial={"kind": tr.kind, "controller": tr.condition, "refine": tr.refine},
            )
            tunnel = getattr(tr.controller, "tunnel_enabled", False)
            if tunnel and tr.was_active and not active and tr.escaped_at is None:
                tr.escaped_at = float(snap["t"])
                events.append({"type": "tunnel_left", "t": tr.escaped_at, "robot": state["robot"]})
            tr.was_active = tr.was_active or active
            if self.hardware and not tr.loop.running:  # a failed SDK call ended the loop (zero force, forces off)
                events.append({"type": "error", "message": f"{tr.loop.error}; the force was zeroed"})
                events += self._end("stopped")
                return state, events
            event = live_event(self.scene, x_r, snap["t"])
            if event is not None:
                events += self._end(event)
            return state, events

    def _end(self, reason: str) -> list[dict]:
        tr, self.trial = self.trial, None
        tr.loop.stop()
        lost = None
        try:
            log = tr.loop.log()
        except LogLostError as exc:  # the rows kept are saved; the trial cannot count
            log, lost = exc.log, str(exc)
        log.xr, log.vr = tr.mapping.to_remote(log.xm), tr.mapping.velocity_to_remote(log.vm)
        log, outcome = cut_at_outcome(log, self.scene, reason)
        study = self.study if tr.kind == "study" else None
        log.meta.update(
            controller=type(tr.controller).__name__,
            condition=tr.condition,
            operator="person (Force Dimension device)" if self.hardware else "person (browser)",
            outcome=outcome,
            scene=self.scene.name,
            start=tr.start.tolist(),
            source="dsguide serve",
            kind=tr.kind,
            coupling=None if self.hardware else {"stiffness_N_m": HAND_STIFFNESS, "damping_N_s_m": HAND_DAMPING},
            device="Force Dimension device" if self.hardware else "simulated master",
            timing={k: v for k, v in tr.loop.timing().items() if isinstance(v, (int, float))},
        )
        if study is not None:
            log.meta.update(subject=study.participant, trial=tr.spec.trial)
            path = study.folder / "logs" / study.log_name(tr.spec)
        else:
            path = self._log_path(tr)
        if len(log):
            log.save(path)
        m = trial_metrics(log) if len(log) else {"success": False, "time_s": math.nan}
        out = [{"type": "trial_end", "outcome": outcome, "success": bool(m["success"]), "time_s": _num(m["time_s"]),
                "duration_s": float(log.t[-1]) if len(log) else 0.0, "log": path.name, "kind": tr.kind}]  # fmt: skip
        if lost is not None:  # an incomplete log is no trial: nothing is recorded, learned or refined from it
            return [*out, {"type": "error", "message": f"{lost}; the trial was not recorded: run it again"}]
        if study is not None:
            study.record_trial(tr.spec, m, outcome)
            out.append(self.study_message())
        elif tr.kind == "demonstration":
            out += self._learn_demonstration(log, outcome)
        elif tr.refine and tr.escaped_at is not None:
            out += self._refine(log, outcome, tr.escaped_at)
        return out

    def _log_path(self, tr: _Trial) -> Path:
        stem = f"{tr.kind.replace(' ', '-')}-{tr.condition}-{time.strftime('%Y%m%d-%H%M%S')}"
        path, k = self.out / "logs" / f"{stem}.csv", 1
        while path.exists():
            k += 1
            path = self.out / "logs" / f"{stem}-{k}.csv"
        return path

    def _learn_demonstration(self, log, outcome: str) -> list[dict]:
        if outcome != "goal":
            return [
                {
                    "type": "error",
                    "message": f"the demonstration ended in a {outcome}: nothing was learned (it must reach the goal)",
                }
            ]
        moved = np.linalg.norm(log.xr - log.xr[0], axis=1) > 0.002
        first = int(np.argmax(moved)) if moved.any() else 0
        demo = Demonstration(log.t[first:] - log.t[first], log.xr[first:].copy(), name="browser demonstration")
        length = float(np.sum(np.linalg.norm(np.diff(demo.positions, axis=0), axis=1)))
        if length < MIN_DEMO_LENGTH or demo.duration <= 0.2:
            return [
                {
                    "type": "error",
                    "message": f"the demonstration is too short ({length * 100:.1f} cm); drag the robot along the way you want",
                }
            ]
        self.model = learn([demo], attractor=self.scene.goal).model
        self._base_demos = [demo]
        self._guidance_cache = None
        return [{"type": "model_learned", "points": self.model.n_points, "length_m": length}, self.guidance()]

    def _refine(self, log, outcome: str, escaped_at: float) -> list[dict]:
        if outcome != "goal":
            return [{"type": "error", "message": f"the new path ended in a {outcome}: the model is unchanged"}]
        k = int(np.searchsorted(log.t, escaped_at))
        if log.t.size - k <= 10:
            return [{"type": "error", "message": "too little motion after the tunnel exit to teach: the model is unchanged"}]
        rec = Demonstration(log.t[k:] - log.t[k], log.xr[k:].copy(), name="browser refinement")
        demo = rec.preprocess(n_points=max(20, round(RECORDING_RATE * rec.duration)))
        model = copy.deepcopy(self.model)
        report = incremental_update(model, demo)
        self.model = model
        self._guidance_cache = None
        return [
            {"type": "model_updated", "removed": report.removed, "added": report.added, "points": model.n_points},
            self.guidance(),
        ]

    # ------------------------------------------------------------ scene editing
    def _edit(self, msg) -> list[dict]:
        self._idle("the scene")
        now = time.monotonic()  # a token bucket: bursts of EDIT_BURST, then MAX_EDITS_PER_S (each edit rebuilds the guidance)
        self._edit_tokens = min(float(EDIT_BURST), self._edit_tokens + (now - self._last_edit) * MAX_EDITS_PER_S)
        self._last_edit = now
        if self._edit_tokens < 1.0:
            raise ValueError(f"too many scene edits: at most {MAX_EDITS_PER_S} per second; this one was not applied")
        self._edit_tokens -= 1.0
        boxes = list(self.scene.boxes)
        if msg.type == "box_add" and len(boxes) >= MAX_BOXES:
            raise ValueError(f"the scene has {len(boxes)} boxes, the most it may have ({MAX_BOXES}); delete one first")
        if msg.type == "box_delete":
            if msg.index >= len(boxes):
                raise ValueError(f"no box {msg.index}; the scene has {len(boxes)}")
            del boxes[msg.index]
        else:
            lo, hi = np.asarray(msg.min, dtype=float), np.asarray(msg.max, dtype=float)
            if lo.shape != (self.scene.dim,) or hi.shape != (self.scene.dim,):
                raise ValueError(f"a box needs {self.scene.dim} coordinates per corner")
            if not (lo < hi).all():
                raise ValueError(f"a box's min must lie below its max on every axis, got {lo.tolist()} and {hi.tolist()}")
            if msg.type == "box_add":
                if msg.kind not in BOX_KINDS:  # pragma: no cover - the protocol checks it
                    raise ValueError(f"unknown kind {msg.kind!r}")
                boxes.append(Box(msg.name, msg.kind, lo, hi))
            else:
                if msg.index >= len(boxes):
                    raise ValueError(f"no box {msg.index}; the scene has {len(boxes)}")
                boxes[msg.index] = replace(boxes[msg.index], lo=lo, hi=hi)
        scene = replace(self.scene, boxes=boxes)
        for name, p in {**scene.starts, "goal": scene.goal}.items():
            if scene.collides(p):
                raise ValueError(
                    f"the box would cover the {'goal' if name == 'goal' else f'start {name!r}'}; the scene is unchanged"
                )
        self.scene = scene
        self._guidance_cache = None
        return [{"type": "scene", "scene": _robot_frame(scene)}, self.guidance()]

    # ------------------------------------------------------------ study mode
    def study_message(self) -> dict:
        """The ``study`` message: the participant and the next step (read from the tables on disk)."""
        step = self.study.step()
        return {"type": "study", "participant": self.study.participant, "subject": self.study.subject,
                "resumed": self.study.resumed, "step": step.as_dict(self.study.order)}  # fmt: skip

    def _study_step(self, expected: str):
        """The study's next step, which must be ``expected`` (else the error says what the study asks for)."""
        if self.study is None:
            raise ValueError("no study is running: start one with a participant code")
        step = self.study.step()
        if step.kind != expected:
            raise ValueError(f"the study asks for the {step.kind} now, not {_ASKED[expected]}")
        return step

    def _study_trial(self, step) -> list[dict]:
        if step.kind != "trial":
            raise ValueError(f"the study asks for the {step.kind} now, not {_ASKED['trial']}")
        return self._start(step.spec.condition, "default", kind="study", spec=step.spec)

    def _questionnaire(self, msg) -> list[dict]:
        step = self._study_step("questionnaire")
        tlx = self.study.record_questionnaire(step.condition, dict(msg.ratings), list(msg.pairs), list(msg.gq))
        return [{"type": "questionnaire_saved", "condition": step.condition, "tlx": tlx}, self.study_message()]

    def _preference(self, msg) -> list[dict]:
        self._study_step("preference")
        self.study.record_preference(msg.preferred)
        return [self.study_message()]

    # ------------------------------------------------------------ shutdown
    def timing(self) -> dict:
        """Lateness of the loop: sampled at display rate over the frames so far, and the running loop's own timing [s]."""
        a = np.asarray(self._late)
        out: dict = {"frames": int(a.size)}
        if a.size:
            out.update(frame_lateness_p50_s=float(np.percentile(a, 50)), frame_lateness_p99_s=float(np.percentile(a, 99)))
        tr = self.trial
        if tr is not None:  # the running loop's own account: every tick's lateness
            out["loop"] = {"type": type(tr.loop).__name__, **tr.loop.timing()}
        return out

    def close(self) -> None:
        """Stop the loop (zero force); a trial in progress is dropped, as the page's reload would."""
        with self._lock:
            if self.trial is not None:
                with contextlib.suppress(Exception):
                    self.trial.loop.stop()
                self.trial = None


def _num(v) -> float | None:
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)
