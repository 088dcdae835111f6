"""How close the real study's arm came to the walls of its bin: a kinematic replay of the recorded trials.

Run: ``python examples/arm_in_the_bin.py [AUTHORS_CHECKOUT]`` from a clone. The authors' robot was a simulated
KUKA LWR 4 in Gazebo, its end-effector moved in the plane x = -0.4197 m between two walls of a bin
(``simple_environment_user_study.world`` in their repository: walls 1 cm thick at y = 0.30 and 0.51 m, 47 cm
tall boxes centred on the floor, so 23.5 cm above it). The arm starts in their ``go_home`` joint
configuration (``client_action_node.cpp``), whose flange is exactly at the study's start (-0.420, -0.047,
0.151) m pointing down, and their Cartesian controller moves it by the pseudo-inverse of the Jacobian with the
orientation held (``cartesian_position.cpp``). This script replays each recorded end-effector path that way
(at 10 Hz) and measures the clearance between the walls and the arm's collision shapes of their URDF
(``kuka_lwr.urdf.xacro``: spheres and cylinders of radius 7 cm; the wrist's mesh taken as a 7 cm sphere),
and prints, for stalled and for successful trials (``dsguide.study.recorded_robot.robot_stall``), the
smallest clearance and when a wall is first touched.

Without a checkout it replays the 30 free-mode logs that ship with dsguide (their end-effector held in the
plane); with one, all 120 trials (their recorded x as well). docs/study.md (*Robot stalls*) quotes the
numbers. The replay is kinematic and its shapes are the URDF's simplified ones: about a centimetre of
uncertainty, the size of the clearances it finds.
"""

import argparse
from pathlib import Path

import numpy as np

from dsguide.errors import UserError
from dsguide.scene import default_scene
from dsguide.study.authors import PLANE_X, recorded_trials, shipped_log
from dsguide.study.recorded_robot import robot_stall
from dsguide.teleop.trial import TrialLog

JOINTS = ((0.11, (0, 0, 1)), (0.2005, (0, -1, 0)), (0.20, (0, 0, 1)), (0.20, (0, 1, 0)), (0.20, (0, 0, 1)),
          (0.19, (0, -1, 0)), (0.078, (0, 0, 1)))  # fmt: skip
"""The LWR's joints (the URDF): offset along the parent's z [m] and rotation axis."""
HOME = np.array([0.0, 0.785398, 0.122173, -2.01099, -0.174533, 0.261799, 0.0])
"""The authors' ``go_home`` configuration [rad]: the flange at the study's start, pointing down."""
SHAPES = {1: [("s", (0, 0, 0), 0.07), ("s", (0, 0.06, 0.2), 0.07), ("c", (0, 0.03, 0.1), -0.291, 0.07, 0.208)],
          2: [("s", (0, 0, 0.2), 0.07), ("s", (0, -0.06, 0), 0.07), ("c", (0, -0.03, 0.1), -0.291, 0.07, 0.208)],
          3: [("s", (0, 0, 0), 0.07), ("s", (0, -0.06, 0.2), 0.07), ("c", (0, -0.03, 0.1), 0.291, 0.07, 0.208)],
          4: [("s", (0, 0, 0.2), 0.07), ("s", (0, 0.06, 0), 0.07), ("c", (0, 0.03, 0.1), 0.291, 0.07, 0.208)],
          5: [("s", (0, 0, 0), 0.07), ("s", (0, 0.04, 0.19), 0.07), ("c", (0, 0.02, 0.095), -0.207, 0.07, 0.198)],
          6: [("s", (0, 0, 0), 0.07)], 7: [("c", (0, 0, 0), 0.0, 0.04, 0.05)]}  # fmt: skip
"""Collision shapes per link (the URDF's): spheres ``(centre, radius)`` and cylinders ``(centre, roll, radius,
length)`` in the link's frame."""
WALLS = {"left wall": ((-0.65, 0.295, 0.0), (-0.15, 0.305, 0.235)), "right wall": ((-0.65, 0.505, 0.0), (-0.15, 0.515, 0.235))}
"""The bin's side walls (the Gazebo world), as boxes (min, max) [m]."""
RATE = 10.0
"""Replay rate [Hz]."""


def _rotation(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def frames(q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each link's frame ``(origin, rotation)``, links 1-7 (the last: the flange)."""
    R, p, out = np.eye(3), np.zeros(3), []
    for (dz, axis), angle in zip(JOINTS, q, strict=True):
        p = p + R @ np.array([0.0, 0.0, dz])
        R = R @ _rotation(axis, angle)
        out.append((p, R))
    return out


def jacobian(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The flange's geometric Jacobian (6 x 7) and position (a joint's axis is fixed in its own link's frame)."""
    links = frames(q)
    axes = [R @ np.asarray(axis, dtype=float) for (_, R), (_, axis) in zip(links, JOINTS, strict=True)]
    flange = links[-1][0]
    linear = np.array([np.cross(a, flange - p) for a, (p, _) in zip(axes, links, strict=True)]).T
    return np.vstack([linear, np.array(axes).T]), flange


def clearance(q: np.ndarray) -> dict[str, float]:
    """Smallest distance [m] between each wall and the arm's shapes (negative: they overlap)."""
    points = []
    for k, (p, R) in enumerate(frames(q), start=1):
        for shape in SHAPES[k]:
            if shape[0] == "s":
                points.append((np.array([p + R @ np.array(shape[1])]), shape[2]))
            else:
                roll = _rotation((1, 0, 0), shape[2])
                centre, length = p + R @ np.array(shape[1]), shape[4]
                axis = R @ roll @ np.array([0.0, 0.0, 1.0])
                points.append((centre + axis * np.linspace(-length / 2, length / 2, 7)[:, None], shape[3]))
    out = {}
    for name, (lo, hi) in WALLS.items():
        lo, hi = np.array(lo), np.array(hi)
        out[name] = min(float(np.linalg.norm(np.maximum(0, np.maximum(lo - P, P - hi)), axis=1).min()) - r for P, r in points)
    return out


def replay(path: np.ndarray) -> list[float]:
    """Clearance to the nearer wall along an end-effector path (rows x, y, z), tracked from :data:`HOME`."""
    q, out = HOME.copy(), []
    for x in path:
        for _ in range(3):
            J, p = jacobian(q)
            q = q + np.linalg.pinv(J) @ np.concatenate([x - p, np.zeros(3)])
        out.append(min(clearance(q).values()))
    return out


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("checkout", nargs="?", help="a checkout of the authors' repository (default: the shipped free-mode logs)")
args = parser.parse_args()
scene = default_scene()
start = frames(HOME)[-1][0]
if not np.allclose(start, [PLANE_X, *scene.mapping().x_r0], atol=2e-3):
    raise SystemExit(f"the home configuration's flange is at {start}, not at the study's start")
trials = []
if args.checkout:
    try:
        for tr in recorded_trials(args.checkout):
            log, x = shipped_log(tr, scene.beta)
            trials.append((f"{tr.subject} {tr.condition} {tr.trial}", tr.success, log, x))
    except UserError as e:
        raise SystemExit(f"arm_in_the_bin: {e}") from None
else:
    logs = Path(__file__).resolve().parents[1] / "data" / "real_study_free" / "logs"
    if not logs.is_dir():
        raise SystemExit(f"{logs}: not found; run this example from a clone of dsguide (the real logs ship with it)")
    for path in sorted(logs.glob("P*.csv")):
        log = TrialLog.load(path)
        trials.append((path.stem, log.meta.get("outcome") == "goal", log, np.full(len(log), PLANE_X)))
groups: dict[str, list] = {"stalled": [], "successful": [], "failed, no stall": []}
step = round(100.0 / RATE)  # the logs are at 100 Hz
for name, success, log, x in trials:
    onset = robot_stall(log, scene.beta)
    c = replay(np.column_stack([x, log.xr])[::step])
    touch = next((i / RATE for i, v in enumerate(c) if v < 0), np.nan)
    key = "stalled" if np.isfinite(onset) else "successful" if success else "failed, no stall"
    groups[key].append((min(c), touch, onset))
    if key == "stalled":
        print(f"  {name}: stall at {onset:5.2f} s, nearest wall {1e3 * min(c):5.1f} mm, first touched at {touch:5.2f} s")
print(f"the arm against the bin's side walls ({len(trials)} trials, replayed from the authors' go_home configuration):")
for key, rows in groups.items():
    if rows:
        m = 1e3 * np.array([r[0] for r in rows])
        before = sum(1 for _, t, o in rows if np.isfinite(o) and np.isfinite(t) and o - 2.0 <= t <= o)
        extra = f", touched 0-2 s before the stall in {before}" if key == "stalled" else ""
        print(f"  {key:17s} {len(rows):3d} trials: nearest wall median {np.median(m):5.1f} mm ({m.min():.0f} to {m.max():.0f}), "
              f"touched in {(m < 0).sum()}{extra}")  # fmt: skip
