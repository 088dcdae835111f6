"""One teleoperation trial: operator -> master device <- controller; the remote robot follows (SPEC 11, 13).

The trial log (CSV, ``docs/scenes.md``) is :class:`dsguide.teleop.log.TrialLog`, re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control import Controller, WorkspaceMapping
from ..demos import Demonstration
from ..errors import UserError
from ..native import native_core, twin
from ..scene import Scene
from .device import MasterDevice
from .log import _FIELDS, OUTCOMES, TrialLog  # the log, re-exported here as before
from .operators import Operator, trial_rng
from .plans import device_reach

__all__ = [
    "OUTCOMES",
    "Follower",
    "IdealFollower",
    "LaggedFollower",
    "TrialLog",
    "TrialResult",
    "centred_mapping",
    "controller_path",
    "prepare_trial",
    "release",
    "run_trial",
]


class Follower:
    """The remote robot: turns the mapped master position into a robot position each tick.

    Subclasses implement :meth:`step` (and :meth:`reset` when they have state). A follower
    that simulates physics may report collisions itself: it sets ``engine_collisions`` and
    implements :meth:`contact`; the trial then ends on the contacts it reports instead of the
    scene's geometric check.

    Attributes
    ----------
    engine_collisions : bool
        The trial asks :meth:`contact` for collisions (default False: the scene's check).
    """

    engine_collisions = False

    def contact(self) -> str | None:
        """What the robot touched at the last step (a description), or None."""
        return None

    def stats(self) -> dict:
        """Numbers about the trial so far that go into the log's meta under ``robot`` (default none)."""
        return {}

    def reset(self, x_r0: np.ndarray) -> None:
        """Place the robot at ``x_r0`` [m]."""

    def step(self, x_cmd: np.ndarray, dt: float) -> np.ndarray:  # pragma: no cover - interface
        """Advance one tick toward the commanded position; returns the robot position [m]."""
        raise NotImplementedError


class IdealFollower(Follower):
    """Ideal stiff position control: the robot is where it is commanded (the paper's setting).

    Returns
    -------
    :meth:`step` returns the commanded position unchanged.
    """

    def step(self, x_cmd, dt):
        return x_cmd


class LaggedFollower(Follower):
    """A robot that trails its command with a first-order lag: ``x_r += (1 - exp(-dt / tau)) (x_cmd - x_r)``.

    What a remote arm under a soft Cartesian controller does (the paper's study: a simulated KUKA arm that
    trailed the master by ~0.5-0.8 s, ``dsguide calibrate`` measures it). The operator watches this robot,
    not their hand: they steer by what they see (:meth:`Operator.force` ``seen``).

    Parameters
    ----------
    tau : float
        Time constant [s], > 0.
    """

    def __init__(self, tau: float):
        if not (isinstance(tau, (int, float)) and math.isfinite(tau) and tau > 0):
            raise UserError(f"LaggedFollower: tau must be a positive number of seconds, got {tau!r}")
        self.tau = float(tau)
        self._x = np.zeros(0)

    def step_share(self, dt: float) -> float:
        """The share of the distance to the command the robot covers in one tick of ``dt``."""
        return -math.expm1(-dt / self.tau)

    def reset(self, x_r0):
        self._x = np.array(x_r0, dtype=float)

    def step(self, x_cmd, dt):
        self._x = self._x + self.step_share(dt) * (np.asarray(x_cmd, dtype=float) - self._x)
        return self._x.copy()

    def stats(self) -> dict:
        return {"tau_s": self.tau}


@dataclass
class TrialResult:
    """Outcome of :func:`run_trial`.

    Attributes
    ----------
    log : TrialLog
    success : bool
        The goal was reached.
    outcome : str
        One of :data:`OUTCOMES`.
    duration : float
        Length of the trial [s].
    escaped_at : float, optional
        When the operator left the tunnel [s].
    escape_force_peak : float
        Largest operator force until then [N].
    recording : Demonstration, optional
        The robot's motion after the tunnel exit (a new demonstration).
    """

    log: TrialLog
    success: bool
    outcome: str  # one of OUTCOMES
    duration: float
    escaped_at: float | None = None
    escape_force_peak: float = 0.0
    recording: Demonstration | None = None


def controller_path(controller) -> np.ndarray | None:
    """The robot-frame path a controller guides along, if it has one (VSDS, open-loop impedance)."""
    for name in ("curve_remote", "reference_remote"):
        path = getattr(controller, name, None)
        if path is not None:
            return np.asarray(path)
    inner = getattr(controller, "vsds", None)
    return controller_path(inner) if inner is not None else None


def centred_mapping(scene: Scene, start, *paths) -> WorkspaceMapping:
    """Eq. 6 with the master start placed so that the trial's region is centred in the device workspace.

    The region is the bounding box of the start, the goal and the given robot-frame paths
    (the operator's plan, the controller's reference). Where it is larger than the device's
    workspace (scaled by ``1 / beta``), the device's limits bite, as on real hardware; the start
    and the goal are kept :data:`~dsguide.teleop.plans.PLAN_MARGIN` inside them all the same.

    Parameters
    ----------
    scene : Scene
    start : array_like, shape (n,)
        Robot start [m].
    *paths : ndarray, shape (k, n)
        Robot-frame paths to include.
    """
    start = np.asarray(start, dtype=float)
    pts = [start[None], scene.goal[None]] + [np.asarray(p) for p in paths if p is not None]
    pts = np.vstack(pts)
    center_r = 0.5 * (pts.min(0) + pts.max(0))
    # a region wider than the device: keep the start and the goal PLAN_MARGIN inside it all the same
    reach = device_reach(scene, start.size) / scene.beta
    ends = np.vstack([start, scene.goal])
    lo, hi = ends.max(0) - reach, ends.min(0) + reach
    center_r = np.where(lo <= hi, np.clip(center_r, lo, hi), center_r)
    return WorkspaceMapping(scene.beta, start, scene.beta * (start - center_r))


def prepare_trial(scene: Scene, controller: Controller, operator, start, *, seed: int, rate: float, n_ticks: int, mapping=None):
    """Set up a trial as :func:`run_trial` does: centre it, build and place the master, reset the parts.

    Parameters
    ----------
    scene : Scene
    controller : Controller
        Reset at the mapping's master start.
    operator : Operator or None
        Reset for ``n_ticks`` with the randomness ``run_trial`` gives ``seed`` (the same person
        for the same seed, whichever loop runs the trial).
    start : ndarray, shape (n,)
        Robot start [m].
    seed : int
    rate : float
        Device rate [Hz].
    n_ticks : int
        Ticks the operator prepares for.
    mapping : WorkspaceMapping, optional
        Default :func:`centred_mapping` around the operator's plan and the controller's path.

    Returns
    -------
    mapping : WorkspaceMapping
    device : MasterDevice
        At the master start, at rest.
    """
    if mapping is None:
        plan = operator.preview_plan(scene, start, seed, controller) if operator is not None else None
        mapping = centred_mapping(scene, start, plan, controller_path(controller))
    dev = MasterDevice.for_scene(scene, rate)
    dev.reset(mapping.x_m0)
    controller.reset(mapping.x_m0, 0.0)
    if operator is not None:
        operator.reset(scene, mapping, rate, n_ticks, controller, trial_rng(seed), start=start)
    return mapping, dev


def run_trial(
    scene: Scene,
    controller: Controller,
    operator: Operator,
    *,
    start=None,
    mapping: WorkspaceMapping | None = None,
    follower: Follower | None = None,
    seed: int = 0,
    time_limit: float | None = None,
    rate: float | None = None,
    record: bool = True,
    native: bool | None = None,
) -> TrialResult:
    """Run one trial until the goal, a collision or the time limit.

    Parameters
    ----------
    scene : Scene
    controller : Controller
        Built for this start (its ``reset`` is called with the mapping's master start).
    operator : Operator
    start : array_like, optional
        Robot start [m]; default ``scene.starts["default"]``.
    mapping : WorkspaceMapping, optional
        Default :func:`centred_mapping` around the operator's plan, with the scene's ``beta``.
        The controller's master anchor is moved to it by ``reset``; a controller built for
        another ``beta`` or robot start is refused (``ValueError``): the mapping owns the frame.
    follower : Follower, optional
        Default :class:`IdealFollower`. A follower with ``engine_collisions`` (the MuJoCo arm,
        :func:`dsguide.robots.make_follower`) ends the trial on the contacts its physics engine
        reports (``meta["collision"]`` says what touched what); its :meth:`Follower.stats`
        (tracking error, cost per tick) go into the log's ``meta["robot"]``.
    seed : int
        Seeds the operator's randomness.
    time_limit, rate : float, optional
        Default: the scene's.
    record : bool
        When guidance switches off (the operator left the tunnel), record the robot's
        motion from then on as a new :class:`Demonstration` (``result.recording``).
    native : bool, optional
        Run the trial's loop in the native core (:func:`dsguide._core.run_trial`: hand, controller,
        device, mapping, collision and goal checks per tick, hundreds of times faster than real
        time). Default: when the native backend is active and the controller, the operator and
        the follower have native twins (the ideal follower; operators that do not override the
        hand model); ``False``: the Python loop (the reference); ``True``: require the core.

    Returns
    -------
    TrialResult

    Raises
    ------
    ValueError
        If the controller's frame (``beta``, robot start) is not the trial's, or the
        dimensions disagree.
    """
    start = np.asarray(scene.starts["default"] if start is None else start, dtype=float)
    if start.shape != (scene.dim,) or not np.isfinite(start).all():
        raise UserError(f"run_trial: start must be a finite vector of shape ({scene.dim},), got {start!r}")
    if controller.dim != scene.dim:
        raise UserError(f"run_trial: the controller is {controller.dim}-D, the scene is {scene.dim}-D")
    rate = float(rate or scene.device["rate"])
    limit = float(time_limit or scene.time_limit)
    frame = scene.mapping(start)
    if mapping is not None:
        mismatch = frame.frame_mismatch(mapping)
        if mismatch == "beta":
            raise UserError(f"run_trial: the mapping has beta = {mapping.beta:g}, the scene {scene.beta:g}")
        if mismatch == "start":
            raise UserError(f"run_trial: the mapping starts the robot at {mapping.x_r0.tolist()}, the trial at {start.tolist()}")
    controller.check_frame(mapping or frame, "run_trial")
    n_ticks = int(limit * rate)
    mapping, dev = prepare_trial(scene, controller, operator, start, seed=seed, rate=rate, n_ticks=n_ticks, mapping=mapping)
    x_m0 = mapping.x_m0
    follower = follower or IdealFollower()
    follower.reset(start)
    n = scene.dim
    ideal = type(follower) is IdealFollower
    engine, collision = follower.engine_collisions, None
    tunnel = getattr(controller, "tunnel_enabled", False)
    lagged = type(follower) is LaggedFollower
    twins = _native_twins(scene, controller, operator, dev, ideal or lagged, rate, native)
    if twins is not None:
        core, tick, hand, device, collider = twins
        rows, code, first_off, peak = core.run_trial(
            tick,
            device,
            hand,
            collider,
            mapping.beta,
            mapping.x_r0,
            np.asarray(x_m0, dtype=float),
            scene.goal,
            scene.goal_tolerance,
            rate,
            n_ticks,
            follower.step_share(1.0 / rate) if lagged else 1.0,
        )
        outcome = NATIVE_OUTCOMES[code]
        escaped_at, rec_from = (float(rows[first_off, 0]), first_off) if tunnel and first_off >= 0 else (None, None)
        result = _result(scene, controller, operator, start, seed, rate, rows, outcome, escaped_at, peak, rec_from, record)
        if lagged:
            result.log.meta["robot"] = {"follower": type(follower).__name__, **follower.stats()}
        return result
    width = 1 + 6 * n + 4
    buf = np.empty((n_ticks + 1, width))  # one row per tick: t, xm, vm, xr, vr, uc, uh, active, closeness, k_perp, fault
    touches = scene.collision_check()
    tol2 = scene.goal_tolerance**2
    goal = scene.goal.tolist()
    inv_beta, xr0, xm0 = 1.0 / mapping.beta, mapping.x_r0.tolist(), np.asarray(x_m0, dtype=float).tolist()
    dt = 1.0 / rate
    x_r = start.tolist()
    outcome = "timeout"
    escaped_at = None
    peak = 0.0
    rec_from = None
    u_prev = np.zeros(n)
    xm, vm = dev.x_live, dev.v_live  # the device's state lists, updated in place by step()
    k = 0
    beta = mapping.beta
    for k in range(n_ticks + 1):
        t = k * dt
        x, v = np.array(xm), np.array(vm)
        # the operator watches the robot (where it was last tick); the ideal one is where the device is
        seen = None if ideal else [beta * (x_r[j] - xr0[j]) + xm0[j] for j in range(n)]
        u_h = operator.force(t, x, v, u_prev, seen) if seen is not None else operator.force(t, x, v, u_prev)
        cmd = controller.tick(t, x, v)
        u_c = cmd.force
        cmd_r = [(xm[j] - xm0[j]) * inv_beta + xr0[j] for j in range(n)]
        new = cmd_r if ideal else follower.step(np.array(cmd_r), dt).tolist()
        v_r = [(new[j] - x_r[j]) * rate for j in range(n)] if k else [0.0] * n
        x_r = new
        uc, uh = u_c.tolist(), u_h.tolist()
        buf[k] = [t, *xm, *vm, *x_r, *v_r, *uc, *uh, cmd.active, cmd.closeness, cmd.k_perp, cmd.fault]
        if escaped_at is None:
            peak = max(peak, math.sqrt(sum(f * f for f in uh)))
            if tunnel and not cmd.active:
                escaped_at, rec_from = t, k
        if engine:
            hit = follower.contact()
            if hit is not None:
                outcome, collision = "collision", hit
                break
        elif touches(x_r):
            outcome = "collision"
            break
        if sum((x_r[j] - goal[j]) ** 2 for j in range(n)) <= tol2:
            outcome = "goal"
            break
        if getattr(operator, "stopped", False):  # the operator pressed stop (their stop rule)
            outcome = "stopped"
            break
        u_prev = u_c.copy()
        dev.step(uc, uh)
    result = _result(scene, controller, operator, start, seed, rate, buf[: k + 1], outcome, escaped_at, peak, rec_from, record)
    if not ideal:
        result.log.meta["robot"] = {"follower": type(follower).__name__, **follower.stats()}
        if collision is not None:
            result.log.meta["collision"] = collision
    return result


NATIVE_OUTCOMES = ("timeout", "goal", "collision", "stopped")
"""The native trial's outcome codes, in order."""


def _native_twins(scene, controller, operator, device, core_follower: bool, rate: float, native: bool | None):
    """The native core and the twins of the trial's parts, or None (then the Python loop runs).

    ``core_follower``: the follower is one the core has (the ideal one or a :class:`LaggedFollower`).

    Call after the parts' reset. ``native=True`` raises when a part has no twin (and says which).
    """
    if native is False:
        return None
    core = native_core()
    missing = "the native core (backend: python)" if core is None else None
    tick = hand = collider = None
    if core is not None:
        tick = twin(controller)
        hand = twin(operator) if core_follower else None
        collider = twin(scene)
        if tick is None:
            missing = f"a native tick of the {type(controller).__name__}"
        elif not core_follower:
            missing = "the ideal follower or a lagged one"
        elif hand is None:
            missing = f"a native hand of the {type(operator).__name__} (it overrides the hand model)"
        elif collider is None:
            missing = "a native collision check"
    if missing is not None:
        if native:
            raise UserError(f"run_trial(native=True): the trial needs {missing}")
        return None
    return core, tick, hand, twin(device, rate=rate), collider


def _result(scene, controller, operator, start, seed, rate, rows, outcome, escaped_at, peak, rec_from, record) -> TrialResult:
    """The trial's log and result from its rows (one per tick, the columns of :meth:`TrialLog.columns`)."""
    n = scene.dim
    T = rows.shape[0]
    cols = iter(range(1, 1 + 6 * n))
    fields = {f: np.ascontiguousarray(rows[:, [next(cols) for _ in range(n)]]) for f in _FIELDS}
    log = TrialLog(
        rows[:, 0].copy(),
        **fields,
        active=rows[:, -4].astype(bool),
        closeness=rows[:, -3].copy(),
        k_perp=rows[:, -2].copy(),
        fault=rows[:, -1].astype(int),
    )
    log.meta = {
        "controller": type(controller).__name__,
        "operator": operator.name,
        "seed": seed,
        "outcome": outcome,
        "rate_hz": rate,
        "scene": scene.name,
        "start": start.tolist(),
    }
    recording = None
    if record and rec_from is not None and outcome == "goal" and T - rec_from > 10:
        recording = Demonstration(
            log.t[rec_from:T] - log.t[rec_from], log.xr[rec_from:T].copy(), name=f"recording-{operator.name}-{seed}"
        )
    return TrialResult(
        log, outcome == "goal", outcome, float(log.t[-1]), escaped_at, peak if escaped_at is not None else 0.0, recording
    )


def release(controller: Controller, x0, seconds: float, *, device: MasterDevice | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Let the master go at ``x0`` with no human force; returns its positions and the injected energy over time.

    Parameters
    ----------
    controller : Controller
        Reset beforehand.
    x0 : array_like, shape (n,)
        Master start [m].
    seconds : float
        Simulated time [s].
    device : MasterDevice, optional
        Default: the SPEC 11 device with an unbounded workspace.

    Returns
    -------
    positions : ndarray, shape (T, n)
    injected : ndarray, shape (T,)
        ``sum u_c . dx`` up to each step [J].
    """
    x0 = np.asarray(x0, dtype=float)
    dev = device or MasterDevice(x0.size, workspace=[np.inf] * x0.size)
    dev.reset(x0)
    out = np.empty((int(seconds * dev.rate), x0.size))
    injected = np.empty(out.shape[0])
    total = 0.0
    for k in range(out.shape[0]):
        t, x, v = dev.read()
        f = controller.tick(t, x, v).force.copy()
        dev.step(f)
        x_new = dev.x
        total += float(f @ (x_new - x))
        out[k], injected[k] = x_new, total
    return out, injected
