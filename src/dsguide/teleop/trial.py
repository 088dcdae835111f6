"""One teleoperation trial: operator -> master device <- controller; the remote robot follows (SPEC 11, 13).

The trial log format (CSV) is documented in ``docs/scenes.md`` and :class:`TrialLog`.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control import Controller, WorkspaceMapping
from ..demos import Demonstration
from .device import MasterDevice
from .operators import Operator
from .scene import Scene

__all__ = ["Follower", "IdealFollower", "TrialLog", "TrialResult", "centred_mapping", "run_trial"]


class Follower:
    """The remote robot: turns the mapped master position into a robot position each tick."""

    def reset(self, x_r0: np.ndarray) -> None:
        """Place the robot at ``x_r0`` [m]."""

    def step(self, x_cmd: np.ndarray, dt: float) -> np.ndarray:  # pragma: no cover - interface
        """Advance one tick toward the commanded position; returns the robot position [m]."""
        raise NotImplementedError


class IdealFollower(Follower):
    """Ideal stiff position control: the robot is where it is commanded (the paper's setting)."""

    def step(self, x_cmd, dt):
        return x_cmd


_FIELDS = ("xm", "vm", "xr", "vr", "uc", "uh")
_SCALARS = ("active", "closeness", "stiffness", "fault")


@dataclass
class TrialLog:
    """Time series of one trial.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Time [s].
    xm, vm : ndarray, shape (T, n)
        Master position [m] and velocity [m/s].
    xr, vr : ndarray, shape (T, n)
        Remote (robot) position [m] and velocity [m/s].
    uc, uh : ndarray, shape (T, n)
        Controller and human force on the master [N].
    active : ndarray of bool, shape (T,)
        Guidance on (inside the tunnel).
    closeness, stiffness : ndarray, shape (T,)
        ``omega_max`` and the perpendicular stiffness in use [N/m].
    fault : ndarray of int, shape (T,)
    meta : dict
        Controller, operator, seed, outcome, ... (JSON-able).

    CSV columns: ``t, xm0.., vm0.., xr0.., vr0.., uc0.., uh0.., active, closeness, stiffness, fault``;
    a first line ``# meta: {json}``.
    """

    t: np.ndarray
    xm: np.ndarray
    vm: np.ndarray
    xr: np.ndarray
    vr: np.ndarray
    uc: np.ndarray
    uh: np.ndarray
    active: np.ndarray
    closeness: np.ndarray
    stiffness: np.ndarray
    fault: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return self.xm.shape[1]

    def __len__(self) -> int:
        return self.t.size

    def header(self) -> list[str]:
        n = self.dim
        return ["t"] + [f"{f}{i}" for f in _FIELDS for i in range(n)] + list(_SCALARS)

    def to_csv(self) -> str:
        data = np.column_stack(
            [
                self.t,
                *(getattr(self, f) for f in _FIELDS),
                self.active.astype(float),
                self.closeness,
                self.stiffness,
                self.fault.astype(float),
            ]
        )
        buf = io.StringIO()
        buf.write(f"# meta: {json.dumps(self.meta, sort_keys=True)}\n")
        buf.write(",".join(self.header()) + "\n")
        np.savetxt(buf, data, delimiter=",", fmt="%.17g")
        return buf.getvalue()

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_csv())
        return path

    @classmethod
    def load(cls, path: str | Path) -> TrialLog:
        """Read a trial log CSV; errors name the file and what is wrong."""
        path = Path(path)
        lines = path.read_text().splitlines()
        meta: dict = {}
        body = [ln for ln in lines if ln.strip()]
        if body and body[0].startswith("# meta:"):
            try:
                meta = json.loads(body[0][len("# meta:") :])
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}: the '# meta:' line is not JSON ({exc})") from exc
            body = body[1:]
        if not body:
            raise ValueError(f"{path}: empty trial log")
        header = [h.strip() for h in body[0].split(",")]
        n = sum(1 for h in header if h.startswith("xm"))
        log = cls.empty(n, 0)
        expected = log.header()
        if header != expected:
            missing = [h for h in expected if h not in header]
            raise ValueError(
                f"{path}: columns must be {expected}; missing {missing}" if missing else f"{path}: unexpected columns {header}"
            )
        try:
            data = np.loadtxt(body[1:], delimiter=",", ndmin=2) if len(body) > 1 else np.zeros((0, len(header)))
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
        if data.shape[1] != len(header):
            raise ValueError(f"{path}: rows must have {len(header)} values")
        cols = iter(range(1, len(header)))
        out = {f: data[:, [next(cols) for _ in range(n)]] for f in _FIELDS}
        return cls(
            t=data[:, 0],
            **out,
            active=data[:, -4].astype(bool),
            closeness=data[:, -3],
            stiffness=data[:, -2],
            fault=data[:, -1].astype(int),
            meta=meta,
        )

    @classmethod
    def empty(cls, n: int, T: int) -> TrialLog:
        z = lambda: np.zeros((T, n))  # noqa: E731
        return cls(np.zeros(T), z(), z(), z(), z(), z(), z(), np.zeros(T, bool), np.zeros(T), np.zeros(T), np.zeros(T, int))


@dataclass
class TrialResult:
    """Outcome of :func:`run_trial`."""

    log: TrialLog
    success: bool
    outcome: str  # "goal", "collision" or "timeout"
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
    workspace (scaled by ``1 / beta``), the device's limits bite, as on real hardware.
    """
    start = np.asarray(start, dtype=float)
    pts = [start[None], scene.goal[None]] + [np.asarray(p) for p in paths if p is not None]
    pts = np.vstack(pts)
    center_r = 0.5 * (pts.min(0) + pts.max(0))
    return WorkspaceMapping(scene.beta, start, scene.beta * (start - center_r))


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
        Default :func:`centred_mapping` around the operator's plan. The controller's own
        mapping is re-anchored to it by ``reset``.
    follower : Follower, optional
        Default :class:`IdealFollower`.
    seed : int
        Seeds the operator's randomness.
    time_limit, rate : float, optional
        Default: the scene's.
    record : bool
        When guidance switches off (the operator left the tunnel), record the robot's
        motion from then on as a new :class:`Demonstration` (``result.recording``).

    Returns
    -------
    TrialResult
    """
    start = np.asarray(scene.starts["default"] if start is None else start, dtype=float)
    rate = float(rate or scene.device["rate"])
    limit = float(time_limit or scene.time_limit)
    rng = np.random.default_rng(seed)
    if mapping is None:
        mapping = centred_mapping(
            scene, start, operator.preview_plan(scene, start, seed, controller), controller_path(controller)
        )
    follower = follower or IdealFollower()
    dev = MasterDevice(
        scene.dim,
        mass=scene.device["mass"],
        friction=scene.device["friction"],
        max_force=scene.device["max_force"],
        rate=rate,
        workspace=scene.device["workspace"],
    )
    n_ticks = int(limit * rate)
    x_m0 = mapping.x_m0
    dev.reset(x_m0)
    controller.reset(x_m0, 0.0)
    operator.reset(scene, mapping, rate, n_ticks, controller, np.random.default_rng(rng.integers(2**63)), start=start)
    follower.reset(start)
    n = scene.dim
    width = 1 + 6 * n + 4
    buf = np.empty((n_ticks + 1, width))  # one row per tick: t, xm, vm, xr, vr, uc, uh, active, closeness, stiffness, fault
    boxes = [(b.lo.tolist(), b.hi.tolist()) for b in scene.colliders]
    r2 = scene.end_effector_radius**2
    tol2 = scene.goal_tolerance**2
    goal = scene.goal.tolist()
    inv_beta, xr0, xm0 = 1.0 / mapping.beta, mapping.x_r0.tolist(), np.asarray(x_m0, dtype=float).tolist()
    ideal = type(follower) is IdealFollower
    dt = 1.0 / rate
    x_r = start.tolist()
    outcome = "timeout"
    escaped_at = None
    peak = 0.0
    rec_from = None
    tunnel = getattr(controller, "tunnel_enabled", False)
    u_prev = np.zeros(n)
    xm, vm = dev._x, dev._v  # the device's state lists, updated in place by step()
    k = 0
    for k in range(n_ticks + 1):
        t = k * dt
        x, v = np.array(xm), np.array(vm)
        u_h = operator.force(t, x, v, u_prev)
        cmd = controller.tick(t, x, v)
        u_c = cmd.force
        cmd_r = [(xm[j] - xm0[j]) * inv_beta + xr0[j] for j in range(n)]
        new = cmd_r if ideal else follower.step(np.array(cmd_r), dt).tolist()
        v_r = [(new[j] - x_r[j]) * rate for j in range(n)] if k else [0.0] * n
        x_r = new
        uc, uh = u_c.tolist(), u_h.tolist()
        buf[k] = [t, *xm, *vm, *x_r, *v_r, *uc, *uh, cmd.active, cmd.closeness, cmd.stiffness, cmd.fault]
        if escaped_at is None:
            peak = max(peak, math.sqrt(sum(f * f for f in uh)))
            if tunnel and not cmd.active:
                escaped_at, rec_from = t, k
        hit = False
        for lo, hi in boxes:
            d2 = 0.0
            for j in range(n):
                g = lo[j] - x_r[j] if x_r[j] < lo[j] else (x_r[j] - hi[j] if x_r[j] > hi[j] else 0.0)
                d2 += g * g
            if d2 <= r2:
                hit = True
                break
        if hit:
            outcome = "collision"
            break
        if sum((x_r[j] - goal[j]) ** 2 for j in range(n)) <= tol2:
            outcome = "goal"
            break
        u_prev = u_c.copy()
        dev.step(uc, uh)
    T = k + 1
    rows = buf[:T]
    cols = iter(range(1, 1 + 6 * n))
    fields = {f: np.ascontiguousarray(rows[:, [next(cols) for _ in range(n)]]) for f in _FIELDS}
    log = TrialLog(
        rows[:, 0].copy(),
        **fields,
        active=rows[:, -4].astype(bool),
        closeness=rows[:, -3].copy(),
        stiffness=rows[:, -2].copy(),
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
