"""Teleoperation (SPEC 9, 11, 13, 14): scenes, operators, trials, Algorithm 1 and the paper's scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsguide import VSDS, Demonstration, FreeMode, LinearDS, ModulatedDS
from dsguide.learning import incremental_update
from dsguide.scene import Scene, SceneError, default_scene
from dsguide.teleop.metrics import jerk_rms, trial_metrics
from dsguide.teleop.operators import Expert, Novice
from dsguide.teleop.planner import plan_path
from dsguide.teleop.scenarios import normal_execution, refinement
from dsguide.teleop.trial import TrialLog, run_trial


@pytest.fixture(scope="module")
def scene():
    return default_scene()


@pytest.fixture(scope="module")
def case1(scene, learned):
    return refinement(scene, learned.model, scene.starts["far"], seed=0)


@pytest.fixture(scope="module")
def case2(scene, learned):
    return refinement(scene, learned.model, scene.starts["default"], obstacles=scene.scenario_obstacles, seed=0)


# ---------------------------------------------------------------- scenes
def test_default_scene_is_the_papers_task(scene):
    assert scene.dim == 2 and scene.goal.tolist() == [0.40, 0.10]
    assert scene.collides([0.30, 0.10])  # inside the left wall
    assert scene.collides([0.20, 0.005])  # the sphere touches the ground
    assert not scene.collides([0.40, 0.10])  # resting on the target is the goal, not a collision
    assert scene.path_collides(np.array([[0.1, 0.05], [0.4, 0.1]]))  # straight through the wall
    assert not scene.path_collides(scene.waypoints)


HEAD = "[scene]\n[goal]\nposition=[0.4, 0.1]\n[starts]\ndefault=[0, 0.2]\n"
DEMO = "[demonstration]\nwaypoints=[[0,0.2],[0.4,0.1]]\n"
BAD_SCENES = [
    ("[scene]\n[goal]\nposition=[0.4]\n[starts]\ndefault=[0]\n[demonstration]\nwaypoints=[[0],[1]]\n", "goal.position"),
    ("[scene]\n[goal]\nposition=[0.4, 0.1]\n[starts]\nother=[0, 0.2]\n" + DEMO, "starts.default"),
    ("[scene]\n[goal]\nposition=[0.4, 0.1]\n[starts]\ndefault=[0, 0.2, 1]\n" + DEMO, "starts.default"),
    (HEAD + DEMO + "[[boxes]]\nname='w'\nkind='fence'\nmin=[0,0]\nmax=[1,1]\n", "boxes[0].kind"),
    (HEAD + DEMO + "[[boxes]]\nmin=[0.5,0]\nmax=[0.4,1]\n", "boxes[0]"),
    (HEAD + DEMO + "[[boxes]]\nmin=[-1,0.1]\nmax=[1,0.3]\n", "starts.default"),  # the start is inside a box
    (HEAD + DEMO + "[device]\nmass=-1\n", "device.mass"),
    (HEAD, "demonstration"),
    (HEAD + DEMO + "[extra]\n", "extra"),
    ("[scene\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "field"), BAD_SCENES)
def test_malformed_scenes_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=field.replace("[", r"\[").replace("]", r"\]")) as err:
        Scene.load(path)
    assert str(path) in str(err.value)


def test_planner_finds_a_clear_path(scene):
    for start in scene.starts.values():
        path = plan_path(scene, start)
        assert not scene.path_collides(path)
        np.testing.assert_allclose(path[0], start)
        np.testing.assert_allclose(path[-1], scene.goal)


# ---------------------------------------------------------------- trials and logs
def test_trial_log_round_trips_through_csv(scene, learned, tmp_path):
    start = scene.starts["default"]
    res = run_trial(scene, VSDS(learned.model, scene.mapping(start)), Novice(), seed=1, time_limit=3.0)
    path = res.log.save(tmp_path / "trial.csv")
    back = TrialLog.load(path)
    assert back.meta == res.log.meta
    for name in ("t", "xm", "vm", "xr", "vr", "uc", "uh", "active", "closeness", "k_perp", "fault"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res.log, name), err_msg=name)
    (tmp_path / "bad.csv").write_text("t,xm0\n0,1\n")
    with pytest.raises(ValueError, match="missing column"):
        TrialLog.load(tmp_path / "bad.csv")


def test_a_novice_guided_by_vsds_reaches_the_goal(scene, learned):
    for seed in range(3):
        summary = normal_execution(scene, learned.model, "default", seed=seed).summary
        assert summary["success"], (seed, summary)


@pytest.mark.slow
def test_free_mode_novices_sometimes_fail_and_sometimes_succeed(scene):
    outcomes = [run_trial(scene, FreeMode(2), Novice(), seed=s).outcome for s in range(16)]
    assert "goal" in outcomes and "collision" in outcomes, outcomes


def test_the_expert_demonstrates_the_waypoints_safely(scene):
    res = run_trial(scene, FreeMode(2), Expert(), seed=0)
    assert res.success
    from scipy.spatial.distance import cdist

    assert cdist(scene.waypoints[:-1], res.log.xr).min(axis=1).max() < 0.01  # passes the waypoints


def test_the_simulation_runs_at_500_hz(scene, learned):
    start = scene.starts["default"]
    res = run_trial(scene, VSDS(learned.model, scene.mapping(start)), Novice(), seed=0, rate=500.0)
    assert res.success and res.log.meta["rate_hz"] == 500.0


# ---------------------------------------------------------------- refinement (paper Fig. 6)
def test_refinement_case_1_far_start(case1):
    s = case1.summary
    assert s["before"]["reference_collides"] and not s["before"]["success"]
    assert not s["after"]["reference_collides"] and s["after"]["success"]
    assert s["points_added"] > 0


def test_refinement_case_2_new_obstacle(case2):
    s = case2.summary
    assert s["before"]["reference_collides"] and not s["before"]["success"]
    assert not s["after"]["reference_collides"] and s["after"]["success"]
    assert s["points_removed"] > 0 and s["points_added"] > 0  # old knowledge is discarded


def test_escaping_is_easier_far_from_the_demonstration(case1, case2):
    # case 1: low stiffness and a narrow tunnel; case 2: stiff and wide (paper Fig. 6f)
    assert case1.summary["before"]["k_perp_mean_N_m"] < case2.summary["before"]["k_perp_mean_N_m"]
    assert case1.summary["before"]["tunnel_threshold"] > case2.summary["before"]["tunnel_threshold"]
    assert case1.summary["escape_force_peak_N"] < 0.75 * case2.summary["escape_force_peak_N"]


# ---------------------------------------------------------------- Algorithm 1
def line_model():
    t = np.linspace(0, 4, 200)
    pos = np.column_stack([np.linspace(-0.4, 0.0, 200), np.full(200, 0.1)])
    return ModulatedDS.fit(Demonstration(t, pos, np.tile([0.1, 0.0], (200, 1)), name="line"), LinearDS([0.2, 0.0]))


def test_algorithm_1_removes_points_in_the_knowledge_region_and_adds_informative_ones():
    model = line_model()
    M0 = model.n_points
    t = np.linspace(0, 1, 30)
    pos = np.column_stack([np.linspace(-0.35, -0.25, 30), np.full(30, 0.12)])
    new = Demonstration(t, pos, np.tile([0.0, 0.1], (30, 1)), name="up")  # a different direction: informative
    old = model.X.copy()
    report = incremental_update(model, new)
    from scipy.spatial.distance import cdist

    assert report.removed == int((cdist(old, pos) <= 0.08).any(axis=1).sum()) > 0
    assert 0 < report.added <= 30 and model.n_points == M0 - report.removed + report.added
    # a repeated demonstration of what the model already predicts adds (almost) nothing
    near = pos + np.array([0.0, 0.002])
    again = incremental_update(model, Demonstration(t, near, model(near), name="same"), knowledge_radius=1e-4)
    assert again.added <= 2 and again.removed == 0


def test_algorithm_1_speed_tests():
    model = line_model()
    x = np.array([[-0.3, 0.1]])
    v = model(x) * 1.05  # 5 % faster, same direction
    demo = Demonstration([0.0, 0.01], np.vstack([x, x + 1e-4]), np.vstack([v, v]), name="faster")
    rel = incremental_update(line_model(), demo, knowledge_radius=0.0)  # relative test: 5 % > 2 %
    diff = incremental_update(line_model(), demo, knowledge_radius=0.0, speed_test="difference")  # 0.005 m/s < 0.02 m/s
    assert rel.added >= 1 and diff.added == 0
    with pytest.raises(ValueError, match="speed_test"):
        incremental_update(model, demo, speed_test="abs")


# ---------------------------------------------------------------- metrics (SPEC 14)
def test_jerk_of_a_sine_matches_the_analytic_value_through_the_filter_chain():
    # x = A sin(2 pi f t): |jerk| = A (2 pi f)^3 |cos|, RMS A (2 pi f)^3 / sqrt(2); each of the four
    # zero-phase 1st-order 3 Hz passes scales it by 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^2)
    A, f, fs, fc = 0.05, 0.5, 1000.0, 3.0
    t = np.arange(0, 40.0, 1 / fs)
    pos = np.column_stack([A * np.sin(2 * np.pi * f * t), np.zeros_like(t)])
    gain = 1.0 / (1.0 + (np.tan(np.pi * f / fs) / np.tan(np.pi * fc / fs)) ** 2)
    expected = A * (2 * np.pi * f) ** 3 / math.sqrt(2) * gain**4
    rms, _ = jerk_rms(t, pos)
    assert rms == pytest.approx(expected, rel=0.03)  # the rest: transients at the two ends of 40 s of signal


def test_trial_metrics_by_hand():
    n = 2001
    t = np.linspace(0, 2, n)
    log = TrialLog.empty(2, n)
    log.t = t
    log.xr[:, 0] = 0.1 * t
    log.vr[:, 0] = 0.1
    log.uh[:, 0] = 2.0
    log.uc[:, 0] = -1.0  # the human pushes against the guidance
    log.meta = {"outcome": "goal"}
    m = trial_metrics(log)
    # onset: the first sample farther than 2 mm from the start, 0.1 t > 0.002 -> t = 0.021 s (1 ms samples)
    assert m["onset_s"] == pytest.approx(0.021, abs=1e-12)
    assert m["success"] and m["time_s"] == pytest.approx(2.0, abs=1e-12)  # from the trial's start
    assert m["movement_time_s"] == pytest.approx(2.0 - 0.021, abs=1e-12)  # from the onset
    assert m["effort"] == pytest.approx(4.0 * 2.0, rel=1e-3)
    assert m["opposition"] == pytest.approx(2.0 * 2.0, rel=1e-3)
    log.meta = {"outcome": "collision"}
    assert math.isnan(trial_metrics(log)["time_s"])
