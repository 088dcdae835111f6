"""A physics-simulated KUKA LBR iiwa 14 as the remote robot (MuJoCo; the extra ``mujoco``).

The arm (``iiwa14.xml``, written by the project from the published kinematics) stands at the
scene's ``[robot] base``; the scene's boxes become MuJoCo geoms. Each tick the follower

1. maps the commanded scene position to the arm's base frame (a 2-D scene lies in the plane
   ``[robot] plane`` along its missing axis; its boxes are extruded ``[robot] depth`` across it);
2. takes one damped least-squares IK step of the desired joint configuration ``q_d`` toward that
   position with the stylus pointing forward (+x, into the task), a null-space pull toward the start posture and the
   joint limits enforced;
3. applies the inertia-shaped joint impedance ``tau = M (K (q_d - q) + D (qdot_d - qdot)) + c(q, qdot) + g(q)``
   (``K = w^2``, ``D = 2 w``, ``w = 2 pi ARM_BANDWIDTH``: every joint critically damped), clipped to
   the torque limits, and advances MuJoCo one tick (implicit-fast integrator);
4. reports where the stylus tip is (the robot position of the trial) and every contact the engine
   found between the arm and a scene box (a collision ends the trial).

The stylus tip is the scene's end-effector sphere; targets are drawn but never collide (the goal
sits on the target). Tracking error and the cost of each tick are kept (:meth:`MujocoArm.stats`).
"""

from __future__ import annotations

import math
import time
from importlib import resources

import numpy as np

from .. import defaults
from ..errors import UserError
from ..scene import Scene
from ..teleop.trial import Follower

__all__ = ["ARM_MODEL", "MujocoArm", "load_mujoco"]

ARM_MODEL = "iiwa14.xml"
"""The arm's MJCF, shipped beside this module."""
_POSTURE = np.radians([0.0, 30.0, 0.0, -90.0, 0.0, -30.0, 0.0])
"""The IK's seed posture (elbow up, stylus forward) [rad]."""
_BOX_RGBA = {"wall": (0.55, 0.55, 0.6, 1.0), "ground": (0.75, 0.72, 0.65, 1.0), "obstacle": (0.8, 0.3, 0.3, 1.0)}
_TARGET_RGBA = (0.95, 0.45, 0.7, 1.0)


def load_mujoco():
    """Import ``mujoco``, or raise an ``ImportError`` that says what to install."""
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the MuJoCo arm needs the 'mujoco' package: pip install 'dsguide[mujoco]' (or pip install mujoco)"
        ) from exc
    return mujoco


def _world_axes(scene: Scene) -> list[int]:
    """Which base-frame axis (0 x, 1 y, 2 z) each scene axis is."""
    index = {"x": 0, "y": 1, "z": 2}
    names = [a.lower() for a in scene.axes]
    if not set(names) <= set(index) or len(set(names)) != len(names):
        raise UserError(f"{scene.source}: the MuJoCo arm needs scene axes among x, y, z (each once), got {scene.axes}")
    return [index[a] for a in names]


class MujocoArm(Follower):
    """The remote robot as a MuJoCo KUKA LBR iiwa 14 with joint impedance and IK (see the module).

    Parameters
    ----------
    scene : Scene
        Its boxes become geoms; ``scene.robot`` places the arm.
    bandwidth : float
        Natural frequency of the joint impedance [Hz].
    ik_damping : float
        Damping of the least-squares IK step [m].
    orientation_weight : float
        Weight of the stylus orientation against its position in the IK [m/rad].

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The compiled scene and its state (read them to render or inspect).
    engine_collisions : bool
        True: the trial takes collisions from :meth:`contact`, not from the scene's geometry.

    Raises
    ------
    ImportError
        If ``mujoco`` is not installed (the message says what to install).
    ValueError
        If the scene's axes are not among x, y, z.
    """

    engine_collisions = True
    name = "mujoco"

    def __init__(
        self,
        scene: Scene,
        *,
        bandwidth: float = defaults.ARM_BANDWIDTH,
        ik_damping: float = defaults.ARM_IK_DAMPING,
        orientation_weight: float = defaults.ARM_ORIENTATION_WEIGHT,
    ):
        mujoco = load_mujoco()
        self._mj = mujoco
        self.scene = scene
        self._axes = _world_axes(scene)
        placement = scene.robot or {
            "base": np.array(defaults.ROBOT_BASE),
            "plane": defaults.ROBOT_PLANE,
            "depth": defaults.ROBOT_DEPTH,
        }
        self.base = np.asarray(placement["base"], dtype=float)
        self.plane = float(placement["plane"])
        self.depth = float(placement["depth"])
        (self._free,) = [j for j in range(3) if j not in self._axes] or [None]
        spec = mujoco.MjSpec.from_string((resources.files(__package__) / ARM_MODEL).read_text())
        names = []
        for i, box in enumerate(scene.boxes):
            lo, hi = self.to_base(box.lo), self.to_base(box.hi)
            if self._free is not None:
                lo[self._free] = self.plane - 0.5 * self.depth - self.base[self._free]
                hi[self._free] = self.plane + 0.5 * self.depth - self.base[self._free]
            target = box.kind == "target"
            name = f"box{i}:{box.name}"
            spec.worldbody.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=0.5 * (lo + hi),
                size=0.5 * (hi - lo),
                contype=0,
                conaffinity=0 if target else 1,
                rgba=_TARGET_RGBA if target else _BOX_RGBA.get(box.kind, _BOX_RGBA["obstacle"]),
            )
            names.append((name, box.name))
        spec.worldbody.add_site(name="target", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.006, 0, 0], rgba=[0.1, 0.8, 0.2, 0.6])
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._ik = mujoco.MjData(self.model)
        m = self.model
        self._box_geoms: dict[int, str] = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g): b for g, b in names}
        self._tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
        self._target_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "target")
        self._lo, self._hi = m.jnt_range[:, 0].copy(), m.jnt_range[:, 1].copy()
        self._tau_max = m.actuator_ctrlrange[:, 1].copy()
        self._w = 2.0 * math.pi * float(bandwidth)
        self._lambda2 = float(ik_damping) ** 2
        self._w_rot = float(orientation_weight)
        self._R_goal = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # stylus (tool z) along +x, toward the task
        self._jac = np.zeros((6, m.nv))
        self._M = np.zeros((m.nv, m.nv))
        self._e = np.zeros(6)
        self.q_d = _POSTURE.copy()
        self.qd_d = np.zeros(m.nv)
        self._rest = _POSTURE.copy()
        if hasattr(self.data, "qM"):  # MuJoCo 3: mj_fullM(m, dst, qM); MuJoCo 4: mj_fullM(m, d, dst)
            self._full_m = lambda: mujoco.mj_fullM(self.model, self._M, self.data.qM)
        else:
            self._full_m = lambda: mujoco.mj_fullM(self.model, self.data, self._M)
        self._contact: str | None = None
        self._errors: list[float] = []
        self._costs: list[float] = []

    # ------------------------------------------------------------ frames
    def to_base(self, p) -> np.ndarray:
        """A scene point [m] in the arm's base frame (a 2-D point goes into the plane)."""
        p = np.asarray(p, dtype=float)
        out = np.zeros(3)
        if self._free is not None:
            out[self._free] = self.plane
        out[self._axes] = p
        return out - self.base

    def to_scene(self, x) -> np.ndarray:
        """A base-frame point [m] in the scene's coordinates (its distance from the plane dropped)."""
        return (np.asarray(x, dtype=float) + self.base)[self._axes]

    @property
    def tip(self) -> np.ndarray:
        """The stylus tip in the base frame [m]."""
        return self.data.site_xpos[self._tip].copy()

    # ------------------------------------------------------------ IK
    def _ik_step(self, q: np.ndarray, target: np.ndarray, null: float = defaults.ARM_NULL_GAIN) -> np.ndarray:
        """One damped least-squares step of ``q`` toward the tip at ``target`` pointing forward; returns the new q."""
        mj, m, d = self._mj, self.model, self._ik
        d.qpos[:] = q
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_jacSite(m, d, self._jac[:3], self._jac[3:], self._tip)
        R = d.site_xmat[self._tip].reshape(3, 3)
        e = self._e
        e[:3] = target - d.site_xpos[self._tip]
        A = self._R_goal @ R.T  # sum_i r_i x g_i = vee(A - A^T): the rotation that aligns R with the goal
        h = 0.5 * self._w_rot
        e[3], e[4], e[5] = h * (A[2, 1] - A[1, 2]), h * (A[0, 2] - A[2, 0]), h * (A[1, 0] - A[0, 1])
        J = self._jac
        J[3:] *= self._w_rot
        JJt = J @ J.T
        JJt[np.diag_indices(6)] += self._lambda2
        # the damped least-squares step, plus a pull toward the rest posture projected into the
        # null space: dq = v + J^T (J J^T + l^2 I)^-1 (e - J v), one 6x6 solve
        v = null * (self._rest - q)
        dq = v + J.T @ np.linalg.solve(JJt, e - J @ v)
        return np.clip(q + dq, self._lo, self._hi)

    def solve_ik(self, target, q0=None, *, iterations: int = 200, tol: float = 1e-7) -> tuple[np.ndarray, float]:
        """Joint angles putting the tip at the base-frame ``target`` pointing forward; returns (q, position error [m])."""
        q = (_POSTURE if q0 is None else np.asarray(q0, dtype=float)).copy()
        target = np.asarray(target, dtype=float)
        err = np.inf
        for _ in range(iterations):
            q = self._ik_step(q, target, null=0.0)
            err = float(np.linalg.norm(self._e[:3]))
            if err < tol and np.linalg.norm(self._e[3:]) < tol:
                break
        return q, err

    def check_reach(self, points: dict, tolerance: float) -> None:
        """Raise ``ValueError`` naming the first of ``points`` (name -> scene point) the arm's tip cannot come
        within ``tolerance`` [m] of (the inverse kinematics from the rest pose): a trial must not run toward a
        goal the arm cannot touch (it would end in a tracking error taken for a collision)."""
        for name, p in points.items():
            self._reach(name, p, tolerance)

    def _reach(self, name: str, p, tolerance: float = 1e-4) -> np.ndarray:
        """The joint angles putting the tip at scene point ``p``; ``ValueError`` naming it when out of reach."""
        target = self.to_base(p)
        q, err = self.solve_ik(target)
        if err > tolerance:
            raise UserError(
                f"{self.scene.source}: the arm cannot reach the {name} {np.asarray(p).round(4).tolist()} "
                f"(base frame {np.round(target, 4).tolist()}, error {err * 1000:.1f} mm); move [robot] base or plane"
            )
        return q

    # ------------------------------------------------------------ Follower
    def reset(self, x_r0) -> None:
        """Place the arm with its tip at the scene point ``x_r0`` (at rest); raises ``ValueError`` if it cannot reach it."""
        mj, m, d = self._mj, self.model, self.data
        q = self._reach("start", x_r0)
        self._rest = q.copy()
        mj.mj_resetData(m, d)
        d.qpos[:] = q
        mj.mj_forward(m, d)
        self.q_d, self.qd_d = q.copy(), np.zeros(m.nv)
        self._contact = None
        self._errors, self._costs = [], []

    def step(self, x_cmd, dt):
        """Track the commanded scene position for one tick of ``dt`` seconds; returns the tip in scene coordinates [m]."""
        t0 = time.perf_counter()
        mj, m, d = self._mj, self.model, self.data
        if m.opt.timestep != dt:
            m.opt.timestep = dt
        target = self.to_base(x_cmd)
        m.site_pos[self._target_site] = target
        q_new = self._ik_step(self.q_d, target)
        self.qd_d = (q_new - self.q_d) / dt
        self.q_d = q_new
        mj.mj_step1(m, d)  # positions and velocities: mass matrix, bias forces, contacts
        self._full_m()
        w = self._w
        acc = w * w * (self.q_d - d.qpos) + 2.0 * w * (self.qd_d - d.qvel)
        d.ctrl[:] = np.clip(self._M @ acc + d.qfrc_bias, -self._tau_max, self._tau_max)
        mj.mj_step2(m, d)
        mj.mj_kinematics(m, d)  # the tip where the step left it (contacts follow at the next step1)
        tip = d.site_xpos[self._tip]
        self._errors.append(float(np.linalg.norm(tip - target)))
        self._costs.append(time.perf_counter() - t0)
        return self.to_scene(tip)

    def _scan_contacts(self) -> str | None:
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if a in self._box_geoms:
                    link = self._mj.mj_id2name(self.model, self._mj.mjtObj.mjOBJ_GEOM, b) or f"geom {b}"
                    return f"the arm's {link} touched {self._box_geoms[a]}"
        return None

    def contact(self) -> str | None:
        """What touched what, if the engine found the arm in contact with a scene box since the last tick; else None."""
        self._mj.mj_collision(self.model, self.data)
        hit = self._scan_contacts()
        if hit is not None and self._contact is None:
            self._contact = hit
        return hit

    def stats(self) -> dict:
        """Tracking error (tip vs commanded position, base frame) and the cost per tick of the trial so far."""
        err = np.asarray(self._errors) if self._errors else np.zeros(1)
        cost = np.asarray(self._costs) if self._costs else np.zeros(1)
        return {
            "robot": "mujoco iiwa14",
            "ticks": len(self._errors),
            "tracking_error_rms_mm": float(1e3 * np.sqrt(np.mean(err**2))),
            "tracking_error_p99_mm": float(1e3 * np.quantile(err, 0.99)),
            "tracking_error_max_mm": float(1e3 * err.max()),
            "tick_cost_median_us": float(1e6 * np.median(cost)),
            "tick_cost_p99_us": float(1e6 * np.quantile(cost, 0.99)),
            "first_contact": self._contact,
        }
