"""The MuJoCo KUKA LBR iiwa 14 as the remote robot (issue 11): kinematics against the published
offsets, IK and joint impedance over seeded targets, collisions reported by the physics engine, and
the paper's scenarios giving the same outcomes as with the ideal follower.

Tolerances: forward kinematics 1e-9 m (exact geometry); IK 1e-6 m and 1e-5 rad (converged);
tracking a 0.1 m/s path: rms below 0.5 mm, max below 2 mm; holding still under gravity: drift
below 0.05 mm in 1 s; the engine's collision lies within 2 mm (two ticks at 0.5 m/s plus the
arm's lag) of where the scene's geometric check finds it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from dsguide import VSDS
from dsguide.robots import make_follower
from dsguide.robots.mujoco_arm import MujocoArm
from dsguide.scene import Scene, default_scene, dense_curve
from dsguide.teleop import Novice, run_trial

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
D1, D3, D5, D7, TOOL = 0.36, 0.42, 0.40, 0.126, 0.15
"""The iiwa 14 R820's published offsets (base to A2, A2 to A4, A4 to A6, A6 to flange) and the stylus [m]."""


@pytest.fixture(scope="module")
def arm():
    return MujocoArm(default_scene())


def tip_at(arm, q):
    import mujoco

    arm.data.qpos[:] = np.radians(q)
    mujoco.mj_kinematics(arm.model, arm.data)
    return arm.tip


@pytest.mark.parametrize(
    ("q", "expected"),
    [
        ([0, 0, 0, 0, 0, 0, 0], [0, 0, D1 + D3 + D5 + D7 + TOOL]),  # straight up
        ([0, 90, 0, 0, 0, 0, 0], [D3 + D5 + D7 + TOOL, 0, D1]),  # A2 (+y) tips the arm forward
        ([0, 0, 0, 90, 0, 0, 0], [-(D5 + D7 + TOOL), 0, D1 + D3]),  # A4 turns about -y
        ([90, 90, 0, 0, 0, 0, 0], [0, D3 + D5 + D7 + TOOL, D1]),  # A1 swings it to +y
        ([0, 0, 0, 0, 0, 90, 0], [D7 + TOOL, 0, D1 + D3 + D5]),  # A6: the wrist alone
    ],
)
def test_forward_kinematics_match_the_published_offsets(arm, q, expected):
    np.testing.assert_allclose(tip_at(arm, q), expected, atol=1e-9)


def test_ik_reaches_random_targets_in_the_task_with_the_stylus_forward(arm):
    rng = np.random.default_rng(3)
    for _ in range(40):
        p = np.array([rng.uniform(-0.1, 0.6), rng.uniform(0.02, 0.5)])
        q, err = arm.solve_ik(arm.to_base(p))
        assert err < 1e-6, p
        assert np.all(q >= arm.model.jnt_range[:, 0]) and np.all(q <= arm.model.jnt_range[:, 1])
        tip_at(arm, np.degrees(q))
        R = arm.data.site_xmat[arm._tip].reshape(3, 3)
        assert np.linalg.norm(R[:, 2] - [1.0, 0.0, 0.0]) < 1e-5  # the stylus points into the task (+x)
        np.testing.assert_allclose(arm.to_scene(arm.tip), p, atol=1e-6)


def test_the_arm_holds_still_under_gravity_and_stays_within_its_torque_limits(arm):
    scene = default_scene()
    arm.reset(scene.starts["default"])
    x0 = arm.tip
    for _ in range(1000):
        arm.step(scene.starts["default"], 1e-3)
        assert np.all(np.abs(arm.data.ctrl) <= arm.model.actuator_ctrlrange[:, 1] + 1e-12)
    assert np.linalg.norm(arm.tip - x0) < 5e-5


def test_the_arm_tracks_a_path_within_a_millimetre(arm):
    scene = default_scene()
    path = dense_curve(scene.waypoints, 1e-4)  # 0.1 m/s at 1 kHz
    arm.reset(path[0])
    for p in path:
        arm.step(p, 1e-3)
        assert arm.contact() is None
    stats = arm.stats()
    assert stats["tracking_error_rms_mm"] < 0.5
    assert stats["tracking_error_max_mm"] < 2.0
    assert stats["ticks"] == len(path)


def test_the_engine_reports_a_path_through_a_wall_where_the_geometry_does(arm):
    scene = default_scene()
    a, b = scene.starts["default"], np.array([0.40, 0.15])
    touches = scene.collision_check()
    expected = next(a + (b - a) * s for s in np.linspace(0, 1, 20001) if touches((a + (b - a) * s).tolist()))
    arm.reset(a)
    hit = None
    for s in np.linspace(0, 1, 1500):  # 0.3 m/s
        x = arm.step(a + (b - a) * s, 1e-3)
        if (hit := arm.contact()) is not None:
            break
    assert hit == "the arm's tip touched left wall"
    assert abs(x[0] - expected[0]) < 2e-3


def test_touching_the_target_is_the_goal_not_a_collision(learned):
    scene = default_scene()
    vsds = VSDS(learned.model, scene.mapping())
    result = run_trial(scene, vsds, Novice(), seed=0, follower=make_follower("mujoco", scene))
    assert result.outcome == "goal"
    assert result.log.meta["robot"]["follower"] == "MujocoArm"
    assert result.log.meta["robot"]["tracking_error_rms_mm"] < 1.5


def test_a_trial_ends_on_the_engines_collision_and_says_what_touched_what(learned):
    scene = default_scene()
    far = scene.starts["far"]
    vsds = VSDS(learned.model, scene.mapping(far))  # the linear DS from the far start heads into the left wall
    ideal = run_trial(scene, vsds, Novice(), start=far, seed=0)
    arm = run_trial(scene, vsds, Novice(), start=far, seed=0, follower=make_follower("mujoco", scene))
    assert ideal.outcome == arm.outcome == "collision"
    assert arm.log.meta["collision"] == "the arm's tip touched left wall"
    assert abs(arm.duration - ideal.duration) < 0.05


def test_an_unreachable_start_and_bad_axes_give_clear_errors():
    scene = default_scene()
    far = replace(scene, robot={**scene.robot, "plane": 1.5})
    with pytest.raises(ValueError, match="cannot reach the start"):
        MujocoArm(far).reset(scene.starts["default"])
    with pytest.raises(ValueError, match="axes among x, y, z"):
        MujocoArm(replace(scene, axes=["u", "v"]))
    with pytest.raises(ValueError, match="unknown robot"):
        make_follower("ur5", scene)


def test_without_mujoco_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r"dsguide\[mujoco\]"):
        make_follower("mujoco", default_scene())


def test_scene_robot_table_is_validated():
    base = """
[scene]
name = "t"
[goal]
position = [0.4, 0.1]
[starts]
default = [0.0, 0.2]
[demonstration]
waypoints = [[0.0, 0.2], [0.4, 0.1]]
"""
    assert Scene.from_toml(base + "[robot]\nplane = 0.6\n", source="s").robot["plane"] == 0.6
    with pytest.raises(ValueError, match=r"robot\.base"):
        Scene.from_toml(base + "[robot]\nbase = [0.0, 0.0]\n", source="s")
    with pytest.raises(ValueError, match="robot"):
        Scene.from_toml(base + "[robot]\nheight = 1.0\n", source="s")


@pytest.mark.slow
def test_the_papers_scenarios_give_the_same_outcomes_with_the_mujoco_arm(learned):
    from dsguide.teleop.scenarios import run_scenarios

    scene = default_scene()
    ideal, _ = run_scenarios(scene, learned.model)
    arm, results = run_scenarios(scene, learned.model, robot=lambda sc: make_follower("mujoco", sc))

    def outcomes(m):
        out = {}
        for key, v in m.items():
            if "outcome" in v:
                out[key] = v["outcome"]
            else:
                out[key] = (v["before"]["outcome"], v["escape_outcome"], v["after"]["outcome"], v["after"]["reference_collides"])
        return out

    assert outcomes(arm) == outcomes(ideal)
    collisions = {tr.log.meta.get("collision") for r in results.values() for tr in r.trials.values()} - {None}
    assert collisions == {"the arm's tip touched left wall", "the arm's tip touched new block"}


@pytest.mark.slow
def test_demo_runs_the_3d_task_with_the_mujoco_arm(tmp_path):
    out = tmp_path / "d3"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dsguide",
            "demo",
            "--scene",
            str(EXAMPLES / "scenes" / "box_task_3d.toml"),
            "--robot",
            "mujoco",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["motion"]["dimension"] == 3
    assert metrics["scenarios"]["normal"]["success"]
    far = metrics["scenarios"]["refine_far_start"]
    assert (far["before"]["success"], far["after"]["success"]) == (False, True)
    assert metrics["robot"]["tracking_error_rms_mm"] < 1.5
    for name in ("motion_3d.png", "normal_3d.png", "refine_far_start_3d.png"):
        assert (out / name).read_bytes()[-8:] == b"IEND\xaeB`\x82"
    assert "MuJoCo KUKA" in (out / "report.html").read_text()


def test_teleop_drives_the_mujoco_arm_and_logs_its_tracking(tmp_path):
    from dsguide import jobs
    from dsguide.teleop.trial import TrialLog

    result = jobs.teleop(device="sim", robot="mujoco", seconds=1.5, log_dir=tmp_path)
    log = TrialLog.load(result.outputs[0])
    assert log.meta["robot_spec"] == "mujoco"
    assert log.meta["robot"]["ticks"] == len(log)
    assert log.meta["robot"]["tracking_error_max_mm"] < 3.0
    commanded = (log.xm - log.xm[0]) / default_scene().beta + log.xr[0]  # eq. 6: where the master sends the robot
    assert np.abs(log.xr - commanded).max() < 3e-3  # the arm's tip follows it within its tracking error
    assert any("MuJoCo" in str(label) for label, _ in result.rows)
