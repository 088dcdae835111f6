"""Tests of the guarantees a reviewer found undefended (issue 9): each fails on the defect or mutant it names.

Reference values are computed independently here (by hand, or with a second simple
implementation); tolerances are written beside each assertion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal, stats

from dsguide import (
    VSDS,
    ConstantStiffness,
    Demonstration,
    EnergyTank,
    FreeMode,
    GaussianProcess,
    LinearDS,
    ModulatedDS,
    Tunnel,
    WorkspaceMapping,
)
from dsguide.filtering import matlab_padlen, zero_phase_lowpass
from dsguide.learning import incremental_update
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice, Novice, TrialLog, release, run_trial, trial_metrics
from dsguide.teleop.metrics import FAILED_TRIAL_SHARE, jerk_rms


# ---------------------------------------------------------------- frames (the mapping owns them)
def test_a_controller_built_for_another_beta_is_refused(learned):
    scene = default_scene()
    identity = VSDS(learned.model, WorkspaceMapping.identity(scene.starts["default"]))
    with pytest.raises(ValueError, match=r"beta = 1,.*beta = 0\.333"):
        run_trial(scene, identity, Novice(), seed=0)


def test_a_controller_built_for_another_start_is_refused(learned):
    scene = default_scene()
    other = VSDS(learned.model, scene.mapping(scene.starts["far"]))
    with pytest.raises(ValueError, match="robot start"):
        run_trial(scene, other, Novice(), seed=0)


def test_the_scene_mapping_guides_a_novice_home(learned):
    scene = default_scene()
    result = run_trial(scene, VSDS(learned.model, scene.mapping()), Novice(), seed=0)
    assert result.outcome == "goal"
    assert result.log.active.mean() == 1.0  # inside the tunnel throughout


@pytest.mark.slow
def test_guidance_job_uses_the_scene_beta(tmp_path):
    from dsguide import jobs

    text = tmp_path / "s.toml"
    text.write_text(_scene_text().replace("beta = 0.3333333333333333", "beta = 0.25"))
    result = jobs.guidance(tmp_path / "out", scene_path=text)
    assert result.summary["beta"] == 0.25


# ---------------------------------------------------------------- the upper speed-scale clamp
def test_upper_speed_scale_clamp_binds(learned):
    attractor = np.array([0.4, 0.1])
    base = LinearDS(attractor, max_speed=None)
    x = np.array([0.0, 0.3])
    f = base(x)
    gp = GaussianProcess(sf=1.0, l=0.001, sn2=1e-12)
    model = ModulatedDS(base, gp, max_speed=None)
    Xt, Yt = model.training_targets(x[None], 10.0 * f[None])  # kappa = 9: above the clamp
    gp.fit(Xt, Yt)
    assert Yt[0, -1] == pytest.approx(9.0, rel=1e-12, abs=0)
    # 1 + kappa is clamped to speed_scale_max = 3 (relative tolerance 1e-12)
    assert np.linalg.norm(model(x)) == pytest.approx(3.0 * np.linalg.norm(f), rel=1e-12, abs=0)
    assert np.linalg.norm(model(x[None])[0]) == pytest.approx(3.0 * np.linalg.norm(f), rel=1e-12, abs=0)


# ---------------------------------------------------------------- tunnel threshold over the path only
def test_tunnel_threshold_leaves_out_goal_region_attractors(learned):
    goal = learned.model.attractor

    def variance(X):  # 1 inside the goal region, 0 elsewhere
        return np.where(np.linalg.norm(X - goal, axis=1) < learned.model.r_goal, 1.0, 0.0)

    ctrl = VSDS(learned.model, default_scene().mapping(), variance=variance)
    assert ctrl.in_goal_region.any() and (~ctrl.in_goal_region).any()
    assert ctrl.mean_variance == 0.0
    assert ctrl.threshold == pytest.approx(Tunnel().b1 - Tunnel().b2, abs=1e-15)  # 0.3


# ---------------------------------------------------------------- Algorithm 1's thresholds
def _rotate(v, angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@pytest.fixture()
def single_point(learned):
    """A model and a point on its data where a new demonstration is judged (copy: tests modify it)."""
    import copy

    model = copy.deepcopy(learned.model)
    x = model.X[60] + np.array([1e-4, 0.0])  # beside a training point: knowledge_radius 0 removes nothing
    return model, x, model(x)


def _judge(model, x, v):
    return incremental_update(model, _demo(x, v), knowledge_radius=0.0)


def test_algorithm_1_direction_threshold_is_in_radians(single_point):
    model, x, pred = single_point
    # Delta2 = 0.015 pi rad = 0.0471 rad (2.7 degrees): 0.03 rad is below it, 0.07 rad above
    assert _judge(model, x, _rotate(pred, 0.03)).added == 0
    assert _judge(model, x, _rotate(pred, 0.07)).added >= 1


def test_algorithm_1_relative_speed_error_is_relative_to_the_demonstrated_speed(single_point):
    model, x, pred = single_point
    # |v| = 1.0203 |v*|: | |v| - |v*| | / |v| = 0.0199 < 2 % (not added); divided by |v*| it would be 2.03 %
    assert _judge(model, x, 1.0203 * pred).added == 0
    assert _judge(model, x, 1.03 * pred).added >= 1


def test_algorithm_1_difference_test_uses_metres_per_second(single_point):
    model, x, pred = single_point
    speed = float(np.linalg.norm(pred))
    slower = pred * (speed - 0.01) / speed  # demonstrated slower than predicted: |v| - |v*| < 0
    assert incremental_update(model, _demo(x, slower), knowledge_radius=0.0, speed_test="difference").added == 0
    faster = pred * (speed + 0.03) / speed  # 0.03 m/s > Delta1 = 0.02 m/s
    assert incremental_update(model, _demo(x, faster), knowledge_radius=0.0, speed_test="difference").added >= 1


def _demo(x, v):
    """Two samples 1e-9 m apart with velocity v: both are judged against (almost) the same prediction."""
    return Demonstration(np.array([0.0, 1.0]), np.array([x, x + 1e-9]), np.array([v, v]), name="probe")


# ---------------------------------------------------------------- energy tank: exact bookkeeping, no overdraw
def test_energy_tank_debits_exactly_the_work_done(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    tank = EnergyTank(VSDS(learned.model, mapping), initial=0.3, maximum=1.0, low=0.02)
    tank.reset(np.zeros(2))
    x0 = tank.vsds.attractors[3] + np.array([0.004, -0.004])
    _, injected = release(tank, x0, 3.0)
    # the tank level falls by exactly the work the applied force did (no clipping at the top here)
    assert tank.initial - tank.level == pytest.approx(tank.injected, abs=1e-12)
    assert tank.injected == pytest.approx(injected[-2], abs=1e-12)
    assert abs(tank.injected) > 1e-3  # the test moves energy (not vacuous)


def test_energy_tank_never_overdraws_in_one_tick(learned):
    mapping = default_scene().mapping(x_m0=np.zeros(2))
    initial = 2e-4  # less than one tick of a 12 N pull at speed can spend (12 N x 0.3 m/s x 1 ms = 3.6 mJ)
    tank = EnergyTank(VSDS(learned.model, mapping, tunnel=Tunnel(enabled=False)), initial=initial, maximum=0.01, low=1e-5)
    tank.reset(np.zeros(2))
    x0 = tank.vsds.attractors[5] + np.array([0.03, -0.03])  # far off the path: the spring saturates
    dev = MasterDevice(2, workspace=[1.0, 1.0], friction=5.0)
    _, injected = release(tank, x0, 2.0, device=dev)
    assert injected.max() <= initial + 1e-12
    assert injected.max() > 0.5 * initial  # it did spend the tank (not vacuous)


# ---------------------------------------------------------------- metrics
def matlab_filtfilt(b, a, x):
    """MATLAB's filtfilt, written out: odd reflection of 3 (nfilt - 1) samples, steady-state start, both ways."""
    nfact = 3 * (max(len(a), len(b)) - 1)
    ext = np.concatenate([2 * x[0] - x[nfact:0:-1], x, 2 * x[-1] - x[-2 : -nfact - 2 : -1]])
    zi = signal.lfilter_zi(b, a)
    y = signal.lfilter(b, a, ext, zi=zi * ext[0])[0]
    y = signal.lfilter(b, a, y[::-1], zi=zi * y[-1])[0][::-1]
    return y[nfact:-nfact]


def test_zero_phase_filter_pads_as_matlab_with_a_jump_near_the_end():
    fs = 100.0
    x = np.zeros(200)
    x[-4:] = 1.0  # a jump four samples before the end: the padding decides the filtered tail
    b, a = signal.butter(1, 3.0, fs=fs)
    ours = zero_phase_lowpass(x, fs)
    np.testing.assert_allclose(ours, matlab_filtfilt(b, a, x), rtol=0, atol=1e-12)
    scipy_default = signal.filtfilt(b, a, x)  # pads 6 samples: a different tail
    assert np.abs(scipy_default[-10:] - ours[-10:]).max() > 1e-3
    assert matlab_padlen(1) == 3


def test_zero_phase_filter_refuses_a_cut_off_above_nyquist():
    with pytest.raises(ValueError, match="half the sample rate"):
        zero_phase_lowpass(np.zeros(50), fs=5.0)  # 3 Hz cut-off, 2.5 Hz Nyquist


def _log(t, xr, outcome="goal", **meta):
    log = TrialLog.empty(2, t.size)
    log.t, log.xr = t, xr
    log.meta = {"outcome": outcome, **meta}
    return log


def test_onset_ignores_sensor_noise_before_the_motion():
    rng = np.random.default_rng(0)
    t = np.arange(0, 3.0, 0.01)
    xr = np.zeros((t.size, 2))
    move = t >= 0.3
    xr[move, 0] = 0.1 * (t[move] - 0.3)  # moves at 0.1 m/s from t = 0.3 s
    xr += rng.normal(0, 2e-4, xr.shape)  # 0.2 mm sensor noise: one-sample speeds of ~30 mm/s
    log = _log(t, xr)
    log.vr = np.gradient(xr, t, axis=0)
    m = trial_metrics(log)
    assert np.linalg.norm(log.vr[:5], axis=1).max() > 1e-3  # a speed threshold would fire at once
    assert 0.3 <= m["onset_s"] <= 0.33  # 2 mm at 0.1 m/s after 0.3 s: 0.32 s, noise +-0.01 s
    assert m["time_s"] == pytest.approx(t[-1], abs=1e-12)  # the execution time does not look at the noise at all


def test_execution_times_are_the_authors_on_their_real_logs():
    """The shipped real free-mode trials carry the authors' recorded execution times (trials.csv): dsguide's
    time_s gives them within 50 ms on average (SPEC 14); onset-to-goal would be ~0.85 s shorter."""
    import csv
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "data" / "real_study_free"
    rows = [r for r in csv.DictReader((folder / "trials.csv").open()) if r["success"] == "1"]
    assert len(rows) == 16
    diff, movement = [], []
    for r in rows:
        m = trial_metrics(TrialLog.load(folder / "logs" / r["file"]))
        assert m["success"]
        diff.append(m["time_s"] - float(r["time_s"]))
        movement.append(m["movement_time_s"] - float(r["time_s"]))
    diff = np.abs(diff)
    assert diff.mean() <= 0.05 and diff.max() <= 0.05  # measured: 18 ms mean, 36 ms largest (the 100 Hz logs' last sample)
    assert np.mean(movement) < -0.5  # onset to goal leaves out the authors' reaction and start-up


def test_failed_trial_jerk_uses_its_first_80_percent():
    t = np.arange(0, 4.0, 0.01)
    xr = np.column_stack([0.05 * np.sin(t), 0.02 * t])
    xr[-30:, 1] += 0.05  # a violent jump in the last 7.5 %: outside the first 80 %
    log = _log(t, xr, outcome="collision")
    m = trial_metrics(log)
    i0 = 1 + int(np.flatnonzero(np.linalg.norm(xr - xr[0], axis=1) > 0.002)[0]) - 1
    end = int(FAILED_TRIAL_SHARE * t.size)
    ref = jerk_rms(t[i0:end], xr[i0:end])[0]
    assert m["jerk"] == pytest.approx(ref, rel=1e-12, abs=0)
    assert m["jerk"] < 0.5 * jerk_rms(t[i0:], xr[i0:])[0]


def test_a_log_without_an_outcome_needs_a_scene(tmp_path):
    t = np.arange(0, 2.0, 0.01)
    log = _log(t, np.column_stack([0.1 * t, 0 * t]))
    log.meta = {}
    with pytest.raises(ValueError, match=r"no outcome.*--scene"):
        trial_metrics(log)


def test_scoring_against_a_scene():
    scene = default_scene()
    start, goal = scene.starts["default"], scene.goal
    t = np.arange(0, 5.0, 0.01)
    # straight from the start to the goal: it crosses the left wall
    s = np.clip(t / 4.0, 0, 1)[:, None]
    log = _log(t, start + s * (goal - start), outcome="goal")
    m = trial_metrics(log, scene=scene)
    assert m["outcome"] == "collision" and not m["success"]
    # over the wall along the waypoints: the goal
    from dsguide.scene import dense_curve

    path = dense_curve(scene.waypoints)
    tt = np.arange(len(path)) * 0.01
    m = trial_metrics(_log(tt, path, outcome="timeout"), scene=scene)
    assert m["outcome"] == "goal" and m["success"]
    # stopped half-way above the box
    half = path[: len(path) // 2]
    m = trial_metrics(_log(tt[: len(half)], half, outcome="goal"), scene=scene)
    assert m["outcome"] == "stopped"


def test_trial_log_keeps_extra_columns_and_reads_legacy_names(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    log = _log(t, np.column_stack([0.1 * t, 0 * t]), outcome="stopped")
    log.extra = {"gripper": np.linspace(0, 1, t.size)}
    path = log.save(tmp_path / "a.csv")
    back = TrialLog.load(path)
    np.testing.assert_array_equal(back.extra["gripper"], log.extra["gripper"])
    assert back.meta["outcome"] == "stopped"
    legacy = path.read_text().replace(",k_perp,", ",stiffness,")
    (tmp_path / "b.csv").write_text(legacy)
    np.testing.assert_array_equal(TrialLog.load(tmp_path / "b.csv").k_perp, log.k_perp)


def test_the_shipped_real_logs_score_with_their_outcomes():
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "data" / "real_study_free" / "logs"
    files = sorted(folder.glob("*.csv"))
    assert len(files) == 30, "data/real_study_free/logs (30 trials) is part of the project"
    for f in files[:6]:
        log = TrialLog.load(f)
        m = trial_metrics(log)
        assert m["outcome"] == log.meta["outcome"]
        assert m["onset_s"] > 0.1  # the noise at the start does not count as motion
        assert math.isfinite(m["jerk"])


# ---------------------------------------------------------------- device: semi-implicit Euler, NaN refused
def test_device_step_is_semi_implicit_euler_by_hand():
    dev = MasterDevice(2, mass=0.5, friction=2.0, rate=100.0, workspace=[1.0, 1.0])
    dev.reset([0.01, -0.02], v0=[0.1, 0.2])
    dev.step(np.array([1.0, -3.0]), np.array([0.5, 0.0]))
    dt, m, c = 0.01, 0.5, 2.0
    v = np.array([0.1, 0.2]) + dt / m * (np.array([1.5, -3.0]) - c * np.array([0.1, 0.2]))
    x = np.array([0.01, -0.02]) + dt * v  # the *new* velocity: semi-implicit
    np.testing.assert_allclose(dev.v, v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dev.x, x, rtol=0, atol=1e-15)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_device_refuses_a_non_finite_force(bad):
    dev = MasterDevice(2)
    dev.reset([0.0, 0.0])
    dev.step(np.array([bad, 1.0]), np.array([0.0, bad]))
    assert np.isfinite(dev.x).all() and np.isfinite(dev.v).all()
    assert dev.faults == 2
    np.testing.assert_array_equal(dev.x, [0.0, 0.0])


# ---------------------------------------------------------------- one implementation: collision checks agree
def test_fast_collision_check_equals_scene_clearance():
    scene = default_scene()
    touches = scene.collision_check()
    rng = np.random.default_rng(1)
    P = rng.uniform([-0.2, -0.1], [0.7, 0.5], (4000, 2))
    # points near box faces, where the two could disagree
    for b in scene.colliders:
        P = np.vstack([P, b.lo + rng.uniform(-0.02, 0.02, (200, 2)), b.hi + rng.uniform(-0.02, 0.02, (200, 2))])
    fast = np.array([touches(p.tolist()) for p in P])
    ref = scene.clearance(P) <= 0.0
    np.testing.assert_array_equal(fast, ref)


# ---------------------------------------------------------------- statistics: independent references
def _rm_anova_by_hand(Y):
    """One-way repeated-measures ANOVA and the Greenhouse-Geisser epsilon from the textbook formulas."""
    n, k = Y.shape
    grand = Y.mean()
    ss_cond = n * ((Y.mean(axis=0) - grand) ** 2).sum()
    ss_subj = k * ((Y.mean(axis=1) - grand) ** 2).sum()
    ss_err = ((Y - grand) ** 2).sum() - ss_cond - ss_subj
    df1, df2 = k - 1, (k - 1) * (n - 1)
    F = (ss_cond / df1) / (ss_err / df2)
    S = np.cov(Y, rowvar=False)
    C = np.eye(k) - 1.0 / k
    D = C @ S @ C  # double-centred covariance
    eps = np.trace(D) ** 2 / ((k - 1) * np.trace(D @ D))
    return F, stats.f.sf(F, df1, df2), eps, stats.f.sf(F, eps * df1, eps * df2)


def test_rm_anova_and_greenhouse_geisser_against_the_textbook_formulas():
    from dsguide.study.stats import analyze_metric

    rng = np.random.default_rng(3)
    conds = ["VS", "FL", "OL", "FR"]
    Y = np.empty((12, 4))
    for i in range(12):
        base = rng.normal(0, 1)
        Y[i] = [
            base + rng.normal(0, 0.1),
            base + 1 + rng.normal(0, 0.1),
            base + 0.5 + rng.normal(0, 6),
            base + 2 + rng.normal(0, 0.1),
        ]
    out = analyze_metric({f"s{i}": dict(zip(conds, Y[i], strict=True)) for i in range(12)}, conds)
    F, p, eps, p_gg = _rm_anova_by_hand(Y)
    assert out["test"] == "rm_anova"
    assert out["statistic"] == pytest.approx(F, rel=1e-10, abs=0)
    assert out["p_uncorrected"] == pytest.approx(p, rel=1e-9, abs=0)
    assert out["epsilon_gg"] == pytest.approx(eps, rel=1e-10, abs=0)
    assert out["corrected"] and out["p"] == pytest.approx(p_gg, rel=1e-9, abs=0)


def test_rm_anova_textbook_example_by_hand():
    """A worked example: 4 subjects x 3 conditions, F computed on paper."""
    from dsguide.study.stats import analyze_metric

    Y = np.array([[5.0, 6.5, 8.0], [6.0, 7.0, 9.5], [5.5, 8.0, 9.0], [7.0, 8.5, 11.0]])
    # grand mean 91/12; condition means 47/8, 15/2, 75/8 -> SS_cond = 589/24
    # subject means 13/2, 15/2, 15/2, 53/6 -> SS_subj = 33/4; SS_total = 407/12 -> SS_err = 9/8
    # F = (589/24 / 2) / (9/8 / 6) = 589/9 = 65.444..., df = (2, 6)
    conds = ["A", "B", "C"]
    out = analyze_metric({f"s{i}": dict(zip(conds, Y[i], strict=True)) for i in range(4)}, conds)
    assert out["test"] == "rm_anova"
    assert out["statistic"] == pytest.approx(589 / 9, rel=1e-12, abs=0)
    assert out["df"] == [2.0, 6.0]
    assert out["p_uncorrected"] == pytest.approx(stats.f.sf(589 / 9, 2, 6), rel=1e-10, abs=0)


def test_one_non_normal_condition_is_enough_for_friedman():
    from dsguide.study.stats import analyze_metric

    rng = np.random.default_rng(2)
    conds = ["VS", "FL", "OL", "FR"]
    means = {}
    for i in range(12):
        means[f"s{i}"] = {c: 10 + off + rng.normal(0, 1) for c, off in zip(conds, [0, 1, 1.5, 3], strict=True)}
        means[f"s{i}"]["FR"] = 13 + (50.0 if i == 0 else 0.0) + 0.01 * i  # one outlier: FR is far from normal
    out = analyze_metric(means, conds)
    normal = [out["normality"][c]["normal"] for c in conds]
    assert not all(normal) and any(normal)
    assert out["test"] == "friedman"


# ---------------------------------------------------------------- stale names, named parameters
def test_lasa_help_lists_every_method(capsys):
    from dsguide.bench.lasa import METHODS
    from dsguide.cli import build_parser

    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["lasa", "--help"])
    text = capsys.readouterr().out
    assert all(m in text for m in METHODS) and "lmds_unit" in text


def test_free_mode_and_the_study_profile_are_shared(learned):
    from dsguide.study.protocol import STUDY_PROFILE, build_controller

    scene = default_scene()
    vs = build_controller("VS", learned.model, scene, scene.starts["default"])
    ol = build_controller("OL", learned.model, scene, scene.starts["default"])
    assert vs.profile is ol.profile is STUDY_PROFILE
    assert isinstance(STUDY_PROFILE, ConstantStiffness) and not vs.tunnel.enabled
    assert isinstance(build_controller("FR", learned.model, scene, scene.starts["default"]), FreeMode)


def test_scene_demonstration_duration_sets_the_experts_speed():
    from dsguide.scene import Scene
    from dsguide.teleop import expert_demonstration

    scene = default_scene()
    slow = Scene.from_toml(_scene_text().replace("duration = 13.0", "duration = 26.0"))
    fast = expert_demonstration(scene)
    slower = expert_demonstration(slow)
    assert slower.duration > 1.5 * fast.duration


def _scene_text() -> str:
    from importlib import resources

    return resources.files("dsguide.data").joinpath("default_scene.toml").read_text()
