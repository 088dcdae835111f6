"""Scenes: the task's geometry, starts, demonstration, mapping and device (TOML; SPEC 13).

The format is documented in ``docs/scenes.md``; the paper's task is the embedded
default (``dsguide/data/default_scene.toml``). Every error names the file and the field.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
from scipy import interpolate

from . import defaults
from .control.mapping import WorkspaceMapping
from .errors import UserError
from .io import read_text
from .native import SNAPSHOT, native_core

__all__ = ["BOX_KINDS", "PATH_SAMPLE", "Box", "Scene", "SceneError", "chord_pchip", "default_scene", "dense_curve"]

PLOT_MARGIN = 0.1
"""Margin around the waypoints, goal and starts of the default plot bounds [m]."""

BOX_KINDS = ("wall", "ground", "obstacle", "target")
MAX_ROBOT_DEPTH = 5.0
"""The largest ``[robot] depth`` [m]: a 2-D scene's boxes extruded across the plane, a table top's size at most."""
MAX_ROBOT_OFFSET = 10.0
"""``[robot] base`` lies within this many metres of the scene's origin."""
"""Box kinds; touching a ``target`` box is not a collision (the goal sits on it)."""
COLLISION_SAMPLE = 0.002
"""Spacing of the samples a path collision check takes along each segment [m]."""


PATH_SAMPLE = 0.002
"""Spacing of the dense curves drawn through waypoints (operators' plans) [m]."""


def chord_pchip(points: np.ndarray):
    """The shape-preserving (PCHIP) curve through ``points`` ``(k, n)``, parameterised by chord length.

    Returns ``(curve, length)``: a callable of the chord parameter in ``[0, length]`` and the
    total chord length [m]. Repeated points are dropped. Used by the operators' plans and the
    built-in demonstration.
    """
    points = np.asarray(points, dtype=float)
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(chord) > 1e-12])
    return interpolate.PchipInterpolator(chord[keep], points[keep], axis=0), float(chord[-1])


def dense_curve(points: np.ndarray, spacing: float = PATH_SAMPLE) -> np.ndarray:
    """:func:`chord_pchip` sampled about every ``spacing`` metres (at least 10 samples), shape (K, n)."""
    curve, length = chord_pchip(points)
    return curve(np.linspace(0.0, length, max(10, math.ceil(length / spacing))))


class SceneError(UserError):
    """A malformed scene; the message names the source and the field."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``[lo, hi]`` [m].

    Attributes
    ----------
    name : str
    kind : str
        One of :data:`BOX_KINDS`.
    lo, hi : ndarray, shape (n,)
        Lower and upper corners [m].
    """

    name: str
    kind: str
    lo: np.ndarray
    hi: np.ndarray

    def distance(self, P: np.ndarray) -> np.ndarray:
        """Euclidean distance of points ``(k, n)`` to the box (0 inside)."""
        d = np.maximum(np.maximum(self.lo - P, P - self.hi), 0.0)
        return np.sqrt(np.einsum("ij,ij->i", d, d))


@dataclass
class Scene:
    """A teleoperation task in the remote frame.

    Attributes
    ----------
    name : str
    axes : list of str
        Axis names (``["y", "z"]`` for the paper's plane).
    boxes : list of Box
        Walls, ground, obstacles and the target.
    goal : ndarray, shape (n,)
        The DS attractor [m].
    goal_tolerance : float
        The goal is reached within this distance [m].
    starts : dict of str -> ndarray
        Named start positions (``default`` is required).
    waypoints : ndarray, shape (k, n)
        The initial demonstration passes through these (first = default start, last = goal).
    demo_duration : float
        Duration of the expert's demonstration [s].
    end_effector_radius : float
        The end-effector is a sphere of this radius [m].
    time_limit : float
        Trial time limit [s].
    beta : float
        Workspace mapping scale (eq. 6).
    device : dict
        ``mass, friction, max_force, rate, workspace`` of the master (SPEC 11).
    plot_bounds : tuple
        Figure extent ``(xmin, xmax, ymin, ymax)`` [m] (2-D).
    scenario_obstacles : list of Box
        Boxes added in refinement case 2.
    robot : dict
        Placement of a physics-simulated robot (``[robot]``: ``base`` (x, y, z), ``plane`` and
        ``depth`` of a 2-D scene [m]); used only by :class:`dsguide.robots.MujocoArm`.
    source : str
        Where the scene was read from (named in every error).
    builtin : bool
        The paper's task as embedded in the package (:func:`default_scene`): it is learned from the
        built-in demonstration and compared with the paper's figures; a scene of the user's is learned
        from the simulated expert demonstrating its waypoints. Kept by copies (a box added in the
        browser app does not make it another task).
    """

    name: str
    axes: list[str]
    boxes: list[Box]
    goal: np.ndarray
    goal_tolerance: float
    starts: dict[str, np.ndarray]
    waypoints: np.ndarray
    demo_duration: float
    end_effector_radius: float
    time_limit: float
    beta: float
    device: dict = field(default_factory=dict)
    plot_bounds: tuple = ()
    scenario_obstacles: list[Box] = field(default_factory=list)
    source: str = "<scene>"
    robot: dict = field(default_factory=dict)
    builtin: bool = False

    NATIVE_POLICY = SNAPSHOT
    NATIVE_COPIES = ("dim", "colliders", "end_effector_radius")
    """What :meth:`native_twin` copies (at each trial start)."""

    @property
    def dim(self) -> int:
        return self.goal.size

    @property
    def colliders(self) -> list[Box]:
        """The boxes the end-effector must not touch (all but targets)."""
        return [b for b in self.boxes if b.kind != "target"]

    def mapping(self, start=None, x_m0=None):
        """The scene's remote-to-master mapping (eq. 6) for a robot start (default: the default start).

        ``x_m0`` defaults to the origin; :func:`~dsguide.teleop.run_trial` moves it to centre
        the trial in the device workspace.
        """
        start = self.starts["default"] if start is None else np.asarray(start, dtype=float)
        return WorkspaceMapping(self.beta, start, np.zeros(self.dim) if x_m0 is None else x_m0)

    def box_extents(self) -> dict:
        """``{name: ((xmin, xmax), (ymin, ymax), ...)}`` of every box (what the figures draw)."""
        return {b.name: tuple(zip(b.lo.tolist(), b.hi.tolist(), strict=True)) for b in self.boxes}

    def with_obstacles(self, extra: list[Box]) -> Scene:
        """A copy with more boxes (refinement case 2)."""
        return replace(self, boxes=[*self.boxes, *extra])

    def clearance(self, P) -> np.ndarray:
        """Distance from the end-effector sphere to the nearest collider for points ``(k, n)`` (negative: overlap)."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        if not self.colliders:
            return np.full(P.shape[0], np.inf)
        return np.min([b.distance(P) for b in self.colliders], axis=0) - self.end_effector_radius

    def collides(self, p) -> bool:
        """Whether the end-effector at ``p`` touches a wall, the ground or an obstacle."""
        return bool(self.clearance(p)[0] <= 0.0)

    def collision_check(self):
        """A fast scalar test ``touches(p) -> bool`` for one position given as a list of floats.

        The trial loop's per-tick check (Python floats: no numpy call per tick); the same
        test as :meth:`collides` (``clearance <= 0``), tested equal.
        """
        boxes = [(b.lo.tolist(), b.hi.tolist()) for b in self.colliders]
        r2 = self.end_effector_radius**2
        n = self.dim

        def touches(p) -> bool:
            for lo, hi in boxes:
                d2 = 0.0
                for j in range(n):
                    x = p[j]
                    g = lo[j] - x if x < lo[j] else (x - hi[j] if x > hi[j] else 0.0)
                    d2 += g * g
                if d2 <= r2:
                    return True
            return False

        return touches

    def native_twin(self):
        """The native twin of :meth:`collision_check` (``dsguide._core.SceneCore``), or None on the Python backend.
        A :data:`~dsguide.native.SNAPSHOT` of the colliders, taken at each trial start."""
        core = native_core()
        if core is None or self.dim > core.MAX_DIM:
            return None
        boxes = np.array([np.concatenate([b.lo, b.hi]) for b in self.colliders], dtype=float).reshape(-1, 2 * self.dim)
        return core.SceneCore(self.dim, boxes, float(self.end_effector_radius))

    def first_collision(self, path) -> int | None:
        """Index of the first segment of a polyline along which the end-effector touches a collider, or None.

        Segments are sampled every :data:`COLLISION_SAMPLE` metres.
        """
        path = np.atleast_2d(np.asarray(path, dtype=float))
        if self.clearance(path[:1])[0] <= 0.0:
            return 0
        for i in range(len(path) - 1):
            a, b = path[i], path[i + 1]
            k = max(1, math.ceil(np.linalg.norm(b - a) / COLLISION_SAMPLE))
            pts = a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a)
            if (self.clearance(pts) <= 0.0).any():
                return i
        return None

    def path_collides(self, path) -> bool:
        """Whether the end-effector moving along the polyline touches a collider."""
        return self.first_collision(path) is not None

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read a scene TOML file (see ``docs/scenes.md``)."""
        path = Path(path)
        try:
            text = read_text(path, what="scene file")
        except ValueError as exc:
            raise SceneError(str(exc)) from exc
        return cls.from_toml(text, source=str(path))

    @classmethod
    def from_toml(cls, text: str, source: str = "<scene>") -> Scene:
        """Parse scene TOML text."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SceneError(f"{source}: not valid TOML: {exc}") from exc
        return _parse(data, source)


def _fail(source: str, field: str, problem: str) -> SceneError:
    return SceneError(f"{source}: field '{field}': {problem}")


def _known(table: dict, allowed, where: str, source: str) -> None:
    """Refuse unknown keys, naming the nearest valid one (a misspelt key must not be ignored)."""
    for key in table:
        if key not in allowed:
            near = difflib.get_close_matches(key, list(allowed), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else f"; expected one of {sorted(allowed)}"
            raise _fail(source, f"{where}.{key}" if where else key, f"unknown key{hint}")


def _table(data: dict, key: str, source: str, required: bool = True) -> dict:
    value = data.get(key)
    if value is None:
        if required:
            raise _fail(source, key, "missing table")
        return {}
    if not isinstance(value, dict):
        raise _fail(source, key, "must be a table")
    return value


def _number(table: dict, key: str, where: str, source: str, *, default=None, positive: bool = True) -> float:
    value = table.get(key, default)
    if value is None:
        raise _fail(source, f"{where}.{key}", "missing")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, f"{where}.{key}", f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise _fail(source, f"{where}.{key}", f"must be positive, got {value!r}")
    return float(value)


def _vector(value, field: str, source: str, n: int | None) -> np.ndarray:
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise _fail(source, field, f"must be a list of numbers, got {value!r}")
    arr = np.array(value, dtype=float)
    if not np.isfinite(arr).all():
        raise _fail(source, field, "must be finite")
    if n is not None and arr.size != n:
        raise _fail(source, field, f"must have {n} entries (the scene's dimension), got {arr.size}")
    return arr


def _box(entry, field: str, source: str, n: int) -> Box:
    if not isinstance(entry, dict):
        raise _fail(source, field, "must be a table with name, kind, min and max")
    unknown = set(entry) - {"name", "kind", "min", "max"}
    if unknown:
        raise _fail(source, field, f"unknown key(s) {sorted(unknown)}")
    name = entry.get("name", field)
    kind = entry.get("kind", "obstacle")
    if kind not in BOX_KINDS:
        raise _fail(source, f"{field}.kind", f"must be one of {list(BOX_KINDS)}, got {kind!r}")
    if "min" not in entry or "max" not in entry:
        raise _fail(source, field, "needs 'min' and 'max'")
    lo, hi = _vector(entry["min"], f"{field}.min", source, n), _vector(entry["max"], f"{field}.max", source, n)
    if not (lo < hi).all():
        raise _fail(source, field, f"min must be below max on every axis, got min={lo.tolist()} max={hi.tolist()}")
    return Box(str(name), kind, lo, hi)


_TOP = {"scene", "goal", "starts", "boxes", "demonstration", "mapping", "device", "plot", "scenarios", "robot"}


_KEYS = {
    "scene": {"name", "axes", "end_effector_radius", "time_limit"},
    "goal": {"position", "tolerance"},
    "demonstration": {"waypoints", "duration"},
    "mapping": {"beta"},
    "device": {"mass", "friction", "max_force", "rate", "workspace"},
    "plot": {"bounds"},
    "scenarios": {"obstacles"},
    "robot": {"base", "plane", "depth"},
}


def _parse(data: dict, source: str) -> Scene:
    _known(data, _TOP, "", source)
    for key, allowed in _KEYS.items():
        if isinstance(data.get(key), dict):
            _known(data[key], allowed, key, source)
    scene = _table(data, "scene", source)
    goal_t = _table(data, "goal", source)
    if "position" not in goal_t:
        raise _fail(source, "goal.position", "missing")
    goal = _vector(goal_t["position"], "goal.position", source, None)
    n = goal.size
    if n not in (2, 3):
        raise _fail(source, "goal.position", f"scenes are 2-D or 3-D, got {n} entries")
    axes = scene.get("axes", ["x", "y", "z"][:n] if n == 3 else ["y", "z"])
    if not (isinstance(axes, list) and len(axes) == n and all(isinstance(a, str) for a in axes)):
        raise _fail(source, "scene.axes", f"must be {n} axis names")
    starts_t = _table(data, "starts", source)
    if "default" not in starts_t:
        raise _fail(source, "starts.default", "missing (every scene needs a default start)")
    starts = {str(k): _vector(v, f"starts.{k}", source, n) for k, v in starts_t.items()}
    boxes_raw = data.get("boxes", [])
    if not isinstance(boxes_raw, list):
        raise _fail(source, "boxes", "must be an array of tables ([[boxes]])")
    boxes = [_box(b, f"boxes[{i}]", source, n) for i, b in enumerate(boxes_raw)]
    demo = _table(data, "demonstration", source)
    if "waypoints" not in demo:
        raise _fail(source, "demonstration.waypoints", "missing")
    wps = demo["waypoints"]
    if not isinstance(wps, list) or len(wps) < 2:
        raise _fail(source, "demonstration.waypoints", "must be a list of at least 2 points")
    waypoints = np.array([_vector(w, f"demonstration.waypoints[{i}]", source, n) for i, w in enumerate(wps)])
    mapping = _table(data, "mapping", source, required=False)
    device_t = _table(data, "device", source, required=False)
    device = {
        "mass": _number(device_t, "mass", "device", source, default=defaults.DEVICE_MASS),
        "friction": _number(device_t, "friction", "device", source, default=defaults.DEVICE_FRICTION, positive=False),
        "max_force": _number(device_t, "max_force", "device", source, default=defaults.MAX_FORCE),
        "rate": _number(device_t, "rate", "device", source, default=defaults.CONTROL_RATE),
        "workspace": _vector(device_t.get("workspace", list(defaults.DEVICE_WORKSPACE[:n])), "device.workspace", source, n),
    }
    if device["friction"] < 0:
        raise _fail(source, "device.friction", "must be non-negative")
    if (device["workspace"] <= 0).any():
        raise _fail(source, "device.workspace", "extents must be positive")
    plot_t = _table(data, "plot", source, required=False)
    if "bounds" in plot_t:
        bounds = tuple(_vector(plot_t["bounds"], "plot.bounds", source, 2 * n if n == 2 else None).tolist())
    else:
        pts = np.vstack([waypoints, goal, *starts.values()])
        lo, hi = pts.min(0) - PLOT_MARGIN, pts.max(0) + PLOT_MARGIN
        bounds = (lo[0], hi[0], lo[1], hi[1])
    scen = _table(data, "scenarios", source, required=False)
    obstacles_raw = scen.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise _fail(source, "scenarios.obstacles", "must be an array of tables")
    obstacles = [_box(b, f"scenarios.obstacles[{i}]", source, n) for i, b in enumerate(obstacles_raw)]
    robot_t = _table(data, "robot", source, required=False)
    robot = {
        "base": _vector(robot_t.get("base", list(defaults.ROBOT_BASE)), "robot.base", source, None),
        "plane": _number(robot_t, "plane", "robot", source, default=defaults.ROBOT_PLANE, positive=False),
        "depth": _number(robot_t, "depth", "robot", source, default=defaults.ROBOT_DEPTH),
    }
    if robot["base"].size != 3:
        raise _fail(source, "robot.base", f"must be (x, y, z), 3 entries, got {robot['base'].size}")
    if not (0 < robot["depth"] <= MAX_ROBOT_DEPTH):
        raise _fail(source, "robot.depth", f"must lie in (0, {MAX_ROBOT_DEPTH:g}] m (the boxes' extent across the plane), "
                    f"got {robot['depth']:g}")  # fmt: skip
    if not (np.isfinite(robot["base"]).all() and np.abs(robot["base"]).max() <= MAX_ROBOT_OFFSET):
        raise _fail(source, "robot.base", f"must be within {MAX_ROBOT_OFFSET:g} m of the scene's origin")
    if n == 3 and ("plane" in robot_t or "depth" in robot_t):
        raise _fail(source, "robot", "'plane' and 'depth' place a 2-D scene; a 3-D scene has neither")
    out = Scene(
        name=str(scene.get("name", "scene")),
        axes=axes,
        boxes=boxes,
        goal=goal,
        goal_tolerance=_number(goal_t, "tolerance", "goal", source, default=defaults.GOAL_REACHED_TOLERANCE),
        starts=starts,
        waypoints=waypoints,
        demo_duration=_number(demo, "duration", "demonstration", source, default=defaults.DEMONSTRATION_DURATION),
        end_effector_radius=_number(scene, "end_effector_radius", "scene", source, default=defaults.END_EFFECTOR_RADIUS),
        time_limit=_number(scene, "time_limit", "scene", source, default=defaults.TRIAL_TIME_LIMIT),
        beta=_number(mapping, "beta", "mapping", source, default=defaults.MAPPING_SCALE),
        device=device,
        plot_bounds=bounds,
        scenario_obstacles=obstacles,
        source=source,
        robot=robot,
    )
    for name, p in out.starts.items():
        if out.collides(p):
            raise _fail(source, f"starts.{name}", f"the end-effector at {p.tolist()} touches a box")
    if out.collides(goal):
        raise _fail(source, "goal.position", "the end-effector at the goal touches a wall, the ground or an obstacle")
    if not np.allclose(waypoints[0], starts["default"], rtol=0, atol=1e-9):
        raise _fail(
            source,
            "demonstration.waypoints[0]",
            f"the demonstration must begin at the default start {starts['default'].tolist()}, got {waypoints[0].tolist()}",
        )
    if not np.allclose(waypoints[-1], goal, rtol=0, atol=out.goal_tolerance):
        raise _fail(
            source, "demonstration.waypoints", f"the last waypoint {waypoints[-1].tolist()} must be the goal {goal.tolist()}"
        )
    for i, w in enumerate(waypoints[1:-1], start=1):
        if out.collides(w):
            raise _fail(source, f"demonstration.waypoints[{i}]", f"the end-effector at {w.tolist()} touches a box")
    _check_reachable(out, source)
    return out


def _check_reachable(scene: Scene, source: str) -> None:
    """Every start, the goal and the waypoints must fit into the device workspace together (eq. 6).

    The master's workspace, scaled by ``1 / beta``, bounds the region one trial can reach
    on the robot; a start metres away from the goal cannot be teleoperated.
    """
    reach = scene.device["workspace"] / scene.beta
    for name, p in scene.starts.items():
        pts = np.vstack([p[None], scene.goal[None]])
        if name == "default":
            pts = np.vstack([pts, scene.waypoints])
        extent = pts.max(0) - pts.min(0)
        if (extent > reach).any():
            axis = int(np.argmax(extent - reach))
            raise _fail(
                source,
                f"starts.{name}",
                f"{p.tolist()} is out of reach: the trial spans {extent[axis]:.3g} m along axis '{scene.axes[axis]}', "
                f"but the device workspace ({scene.device['workspace'][axis]:g} m) covers {reach[axis]:.3g} m on the robot "
                f"with beta = {scene.beta:g}",
            )


def default_scene() -> Scene:
    """The paper's task (SPEC 13), embedded in the package.

    Returns
    -------
    Scene
        Parsed from ``dsguide/data/default_scene.toml``.
    """
    text = resources.files("dsguide.data").joinpath("default_scene.toml").read_text()
    return replace(Scene.from_toml(text, source="default_scene.toml"), builtin=True)
