"""Calibration of the simulated novices on recorded free-mode trials (issue 13).

Tolerances: features of synthetic motions against their closed forms within 1 % (the 100 Hz
resampling and the zero-phase filter's edges); the objective of a sample against itself exactly 0.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dsguide.cli import main
from dsguide.scene import default_scene, dense_curve
from dsguide.study.calibration import (
    FEATURES,
    FITTED,
    _coordinates,
    _population,
    calibrate,
    distance,
    fitted_values,
    load_free_trials,
    simulate_free,
    trial_features,
)
from dsguide.study.protocol import Population
from dsguide.teleop.trial import TrialLog

REAL = Path(__file__).resolve().parents[1] / "data" / "real_study_free" / "logs"


def line_log(rate: float, speed: float, offset: float, seconds: float = 3.0, rest: float = 0.5) -> TrialLog:
    """A robot at rest, then moving at constant speed along +y, ``offset`` above the line z = 0.2."""
    t = np.arange(0.0, rest + seconds, 1.0 / rate)
    y = np.where(t < rest, 0.0, speed * (t - rest))
    xr = np.column_stack([y, np.full_like(y, 0.2 + offset)])
    log = TrialLog.empty(2, t.size)
    log.t, log.xr, log.xm = t, xr, xr / 3
    log.meta = {"outcome": "goal"}
    return log


DEMO = np.column_stack([np.linspace(-0.1, 1.0, 2000), np.full(2000, 0.2)])


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_features_of_a_straight_constant_speed_motion(rate):
    f = trial_features(line_log(rate, 0.1, 0.01), DEMO)
    assert f["success"]
    assert f["deviation_m"] == pytest.approx(0.01, rel=1e-3)  # distance to the nearest vertex of a 0.55 mm polyline
    assert f["path_length_m"] == pytest.approx(0.3, rel=0.01)
    assert f["time_s"] == pytest.approx(3.5, rel=0.01)  # from the go: 0.5 s at rest, then 3 s of motion
    assert f["onset_s"] == pytest.approx(0.5 + 0.002 / 0.1, abs=1.5 / rate)  # 2 mm into the motion
    assert f["rest_share"] < 0.02 and math.isnan(f["end_distance_m"]) and math.isnan(f["rest_share_failed"])
    assert f["peak_speed_m_s"] == pytest.approx(0.1, rel=0.02)  # the filter smooths the start's kink a little


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_the_approach_is_the_time_spent_5_to_20_cm_from_the_goal(rate):
    """Reference value: at 0.1 m/s along +y toward a goal 0.35 m ahead, the robot is 5-20 cm from it for
    y in (0.15, 0.30]: 1.5 s (to a sample at 100 Hz); without a goal, or in a failed trial, it is not defined."""
    goal = np.array([0.35, 0.2])
    assert trial_features(line_log(rate, 0.1, 0.0), DEMO, goal=goal)["approach_s"] == pytest.approx(1.5, abs=0.011)
    assert math.isnan(trial_features(line_log(rate, 0.1, 0.0), DEMO)["approach_s"])
    assert math.isnan(trial_features(line_log(rate, 0.1, 0.0), DEMO, goal=goal, success=False)["approach_s"])


def test_features_do_not_depend_on_the_log_rate():
    a, b = trial_features(line_log(100.0, 0.08, 0.02), DEMO), trial_features(line_log(1000.0, 0.08, 0.02), DEMO)
    for k in FEATURES:
        if math.isnan(a[k]):  # the failed trials' features of a successful one
            assert math.isnan(b[k]), k
            continue
        assert a[k] == pytest.approx(b[k], rel=0.01, abs=1e-9), k


def test_a_trial_has_the_features_of_its_kind():
    log = line_log(100.0, 0.1, 0.0)
    log.meta = {"outcome": "stopped"}
    f = trial_features(log, DEMO, goal=np.array([0.5, 0.2]))
    assert not f["success"]
    for k, (_, which) in FEATURES.items():
        assert math.isnan(f[k]) == (which == "successful"), k
    assert f["end_distance_m"] == pytest.approx(0.5 - 0.3, abs=1e-3)  # stopped at y = 0.3, the goal at 0.5
    log.meta = {"outcome": "goal"}
    f = trial_features(log, DEMO, goal=np.array([0.5, 0.2]))
    for k, (_, which) in FEATURES.items():
        assert math.isnan(f[k]) == (which == "failed"), k


def test_objective_is_zero_against_itself_and_grows_with_a_shift():
    rng = np.random.default_rng(0)
    rows = [{"success": bool(s), **{f: float(v) for f, v in zip(FEATURES, rng.normal(1, 0.2, len(FEATURES)), strict=True)}}
            for s in rng.integers(0, 2, 40)]  # fmt: skip
    assert distance(rows, rows)[0] == 0.0
    shifted = [{**r, "time_s": r["time_s"] + 0.5} for r in rows]
    worse = [{**r, "time_s": r["time_s"] + 1.0} for r in rows]
    assert 0 < distance(shifted, rows)[0] < distance(worse, rows)[0]
    flipped = [{**r, "success": not r["success"]} for r in rows]
    assert distance(flipped, rows)[1]["success"] > 0


@pytest.mark.parametrize("tau", [0.2, 0.72])
def test_the_robot_lag_is_recovered_from_a_log(tau):
    """Reference: a master moving along a curve at 100 Hz and a robot that trails its command (beta 1/3) with a
    first-order lag of tau, plus a constant 2 cm offset and 1 mm of sensor noise: robot_lag finds tau to 3 %."""
    from dsguide.study.calibration import robot_lag
    from dsguide.teleop.trial import LaggedFollower

    rate, beta = 100.0, 1.0 / 3.0
    t = np.arange(0.0, 12.0, 1.0 / rate)
    xm = 0.05 * np.column_stack([np.sin(0.6 * t), np.sin(1.1 * t + 0.3)])
    cmd = (xm - xm[0]) / beta + np.array([0.1, 0.2])
    robot = LaggedFollower(tau)
    robot.reset(cmd[0])
    xr = np.array([robot.step(c, 1.0 / rate) for c in cmd]) + np.array([0.0, 0.02])
    xr += np.random.default_rng(0).normal(0.0, 0.001, xr.shape)
    log = TrialLog.empty(2, t.size)
    log.t, log.xm, log.xr = t, xm, xr
    assert robot_lag(log, beta) == pytest.approx(tau, rel=0.03)


def test_the_real_studys_robot_trails_by_about_0_7_s():
    rows = load_free_trials(REAL, default_scene())
    lags = np.array([r["robot_lag_s"] for r in rows])
    assert np.all(np.isfinite(lags)) and 0.6 < np.median(lags) < 0.85, np.sort(lags)


def stall_log(rate: float, freeze: float, tau: float = 0.7, seconds: float = 6.0) -> TrialLog:
    """A command moving at 50 mm/s (robot frame, beta 1/3) and a robot trailing it with a first-order lag of
    ``tau`` that stays put from ``freeze`` on (inf: never)."""
    from dsguide.teleop.trial import LaggedFollower

    beta, t = 1.0 / 3.0, np.arange(0.0, seconds, 1.0 / rate)
    cmd = np.column_stack([0.05 * t, np.full_like(t, 0.2)])
    robot = LaggedFollower(tau)
    robot.reset(cmd[0])
    xr = np.empty_like(cmd)
    for k, (tk, c) in enumerate(zip(t, cmd, strict=True)):
        xr[k] = robot.step(c, 1.0 / rate) if tk < freeze else xr[k - 1]
    log = TrialLog.empty(2, t.size)
    log.t, log.xr, log.xm = t, xr, (cmd - cmd[0]) * beta
    return log


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_a_robot_that_stops_following_its_command_is_found_when_the_gap_opens(rate):
    """Reference: lag 0.7 s behind a command at 50 mm/s, the robot trails it by 35 mm (> STALL_GAP) but moves at
    50 mm/s: no stall. Frozen at 2 s it is still at once and already 30 mm or more behind (the lag's gap at 2 s:
    0.05 (2 - 0.7 (1 - e^(-2/0.7))) = 66 mm): the stall starts at the first still sample, within one sample
    at either rate."""
    from dsguide.study.calibration import robot_stall

    assert math.isnan(robot_stall(stall_log(rate, math.inf), 1.0 / 3.0))
    assert robot_stall(stall_log(rate, 2.0), 1.0 / 3.0) == pytest.approx(2.0, abs=1.5 / rate)


def test_a_robot_frozen_close_to_its_command_has_not_stalled_until_the_command_moves_away():
    """Ideal follower (tau -> 0) frozen at 2 s: still at once, but the command is 30 mm away only 0.6 s later."""
    from dsguide.study.calibration import robot_stall

    assert robot_stall(stall_log(100.0, 2.0, tau=1e-3), 1.0 / 3.0) == pytest.approx(2.6, abs=0.015)


def test_simulated_robots_never_stall_and_the_real_one_did_in_most_failures():
    """Behaviour: the simulated robot (a lag) follows its command in every trial, successful or not; in the
    real study's free-mode logs, 11 of the 14 failed trials and none of the 16 successful ones hold a stall
    (measured: docs/study.md)."""
    from dsguide.study.calibration import stall_counts

    sim = simulate_free(Population.resolve("calibrated"), default_scene(), subjects=6, trials=3, seed=1)
    counts = stall_counts(sim)
    assert counts["failed"][0] == counts["successful"][0] == 0 and counts["failed"][1] > 0, counts
    assert stall_counts(load_free_trials(REAL, default_scene())) == {"failed": [11, 14], "successful": [0, 16]}


def test_objective_weighs_trials_that_end_on_a_wall():
    """Reference value: the recorded failures all stopped short; 12 of 40 simulated ones ending on a wall
    (the same success) add ((12/40 - 0) / SUCCESS_SCALE)^2 = 9, and nothing else changes."""
    from dsguide.study.calibration import SUCCESS_SCALE

    rng = np.random.default_rng(1)
    real = [{"success": bool(s), "outcome": "goal" if s else "stopped",
             **{f: float(v) for f, v in zip(FEATURES, rng.normal(1, 0.2, len(FEATURES)), strict=True)}}
            for s in rng.integers(0, 2, 40)]  # fmt: skip
    failed = [i for i, r in enumerate(real) if not r["success"]][:12]
    sim = [{**r, "outcome": "collision"} if i in failed else r for i, r in enumerate(real)]
    D, terms = distance(sim, real)
    assert terms["collision"] == pytest.approx((12 / 40 / SUCCESS_SCALE) ** 2, rel=1e-12) == pytest.approx(9.0)
    assert D == pytest.approx(terms["collision"], rel=1e-12) and terms["success"] == 0.0


def test_parameter_coordinates_span_the_bounds():
    base = Population()
    lo, hi = _population(base, np.zeros(len(FITTED))), _population(base, np.ones(len(FITTED)))
    for name, (_, _, a, b, _) in FITTED.items():
        assert fitted_values(lo)[name] == pytest.approx(a) and fitted_values(hi)[name] == pytest.approx(b)
    assert lo.stiffness == base.stiffness and lo.yield_ == base.yield_  # the response to guidance is not fitted


def test_simulation_uses_common_random_numbers():
    scene = default_scene()
    a = simulate_free(Population(), scene, subjects=2, trials=2, seed=3)
    b = simulate_free(Population(), scene, subjects=2, trials=2, seed=3)
    assert a == b
    u = _coordinates(Population())
    u[list(FITTED).index("speed")] = 0.0  # the slowest preferred speed of the search
    slower = simulate_free(_population(Population(), u), scene, subjects=2, trials=2, seed=3)
    assert np.nanmean([r["peak_speed_m_s"] for r in slower]) < np.nanmean([r["peak_speed_m_s"] for r in a])


@pytest.mark.slow
def test_calibration_recovers_a_known_population():
    """Trials of a population with a slow preferred speed: the fit moves the speed there from the textbook 0.12 m/s."""
    from dsguide import backend

    if backend() != "native":  # ~1,000 simulated trials: 10 minutes on the Python reference, whose trials equal the core's
        pytest.skip("runs on the native backend (the Python reference's trials are tested equal in test_native.py)")
    scene = default_scene()
    truth = Population(speed=(0.05, 0.2))
    real = simulate_free(truth, scene, subjects=12, trials=3, seed=99)
    seen = []
    result = calibrate(real, scene, budget=16, subjects=12, seed=0, fit=("speed",), start=Population(),
                       progress=lambda done, total: seen.append((done, total)))  # fmt: skip
    # the progress counts the profile too (2 neighbours per fitted parameter) and ends complete
    assert {t for _, t in seen} == {16 + 2} and seen[-1] == (18, 18)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)
    assert result.settings["profile_evaluations"] + len(result.history) <= 18
    speed = fitted_values(result.population)["speed"]
    assert abs(math.log(speed / 0.05)) < abs(math.log(0.12 / 0.05)) / 2
    assert result.objective == min(result.history)
    assert len(result.history) <= 16
    assert set(result.identifiability) == {"speed"}
    assert fitted_values(result.population)["corner_cut"] == Population().corner_cut[0]  # not fitted: kept
    assert fitted_values(result.population)["speed_cv"] == Population().speed[1]
    with pytest.raises(ValueError, match="fit must name some of"):
        calibrate(real, scene, budget=4, fit=("sped",))


def test_a_start_outside_the_search_ranges_is_named_with_where_the_search_starts():
    from dsguide.study.calibration import FITTED, start_clipped

    hi = FITTED["homing_pace"][3]
    start = replace(Population(), homing_pace=(hi + 0.5, 0.3), homing_distance=(0.1, 0.3))
    clipped = start_clipped(start)
    assert clipped["homing_pace"] == (hi + 0.5, hi)
    assert "homing_distance" not in clipped and "speed" not in clipped  # inside their ranges
    assert clipped["stop_dwell"] == (math.inf, FITTED["stop_dwell"][3])  # the textbook hand never stops: the search's top


def test_bad_log_folders_are_refused(tmp_path):
    scene = default_scene()
    with pytest.raises(ValueError, match="no trial logs"):
        load_free_trials(tmp_path, scene)
    log = line_log(100.0, 0.1, 0.0)
    log.save(tmp_path / "only.csv")
    with pytest.raises(ValueError, match=r"1 trial log.*at least 5 free-mode trials"):  # one trial is no distribution
        load_free_trials(tmp_path, scene)
    for k in range(5):
        log.save(tmp_path / f"t{k}.csv")
    assert len(load_free_trials(tmp_path, scene)) == 6
    bad = line_log(100.0, 0.1, 0.0)
    bad.meta = {}
    bad.save(tmp_path / "a.csv")
    with pytest.raises(ValueError, match=r"a\.csv: no outcome"):
        load_free_trials(tmp_path, scene)
    with pytest.raises(ValueError, match="budget"):
        calibrate([{"success": True}], scene, budget=1)


@pytest.mark.parametrize(
    "meta, rows, pattern",
    [
        (
            {"outcome": "goal", "controller": "VSDS", "condition": "VS"},
            None,
            r"x\.csv: a guided trial \(controller 'VSDS', condition 'VS' in its meta line\); calibration fits free-mode",
        ),
        ({"outcome": "goal", "condition": "OL"}, None, r"a guided trial \(condition 'OL' in its meta line\); calibration fits"),
        ({"outcome": "goal", "controller": "FreeMode", "condition": "VS"}, None, r"\(condition 'VS' in its meta line\)"),
        ({"outcome": "goal", "scene": "lower wall"}, None, r"a trial of the scene 'lower wall'"),
        ({"outcome": "goal", "start": [0.1, 0.05]}, None, r"the trial started at \[0\.1, 0\.05\], \d+ mm from the scene's start"),
        ({"outcome": "goal"}, 0, r"x\.csv: 0 samples: not a trial"),
    ],
)
def test_calibration_refuses_guided_trials_other_tasks_and_empty_logs(tmp_path, meta, rows, pattern):
    scene = default_scene()
    good = line_log(100.0, 0.1, 0.0)
    for k in range(5):
        good.save(tmp_path / f"t{k}.csv")
    log = line_log(100.0, 0.1, 0.0)
    log.meta = meta
    if rows == 0:
        log = TrialLog.empty(2, 0)
        log.meta = meta
    log.save(tmp_path / "x.csv")
    with pytest.raises(ValueError, match=pattern):
        load_free_trials(tmp_path, scene)


@pytest.mark.slow
def test_calibrate_command_on_a_subset_of_the_real_study(tmp_path, capsys):
    files = sorted(REAL.glob("*.csv"))
    assert len(files) == 30, "data/real_study_free/logs (30 trials) is part of the project"
    subset = tmp_path / "logs"
    subset.mkdir()
    for f in files[::5]:  # 6 of the 30 trials
        shutil.copy(f, subset)
    out = tmp_path / "cal"
    assert main(["calibrate", str(subset), "--budget", "4", "--subjects", "4", "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "KS D" in printed and "success recorded / simulated" in printed and "robot stopped following" in printed
    pop = Population.load(out / "population.toml")
    assert pop.yield_ == Population().yield_
    assert ("no homing phase" in captured.err) == (pop.homing_distance[0] == 0.0)  # a pace without a phase is named
    assert (out / "calibration.png").read_bytes()[-8:-4] == b"IEND"
    assert main(["study", "--population", str(out / "population.toml"), "--subjects", "2", "--trials", "1",
                 "--out", str(tmp_path / "st"), "--quiet"]) == 0  # fmt: skip


def test_calibrate_says_when_the_fit_has_no_homing_phase(tmp_path, capsys):
    """Two evaluations from the default start (no homing phase) keep it: the homing pace then does nothing, and
    the notes say so."""
    subset = tmp_path / "logs"
    subset.mkdir()
    for f in sorted(REAL.glob("*.csv"))[::5]:
        shutil.copy(f, subset)
    assert main(["calibrate", str(subset), "--budget", "2", "--subjects", "2", "--out", str(tmp_path / "cal"), "--quiet"]) == 0
    assert Population.load(tmp_path / "cal" / "population.toml").homing_distance[0] == 0.0
    assert "no homing phase, so the fitted homing_pace has no effect" in capsys.readouterr().err


def test_the_builtin_calibrated_population_is_shipped_and_differs_from_the_textbook_one():
    cal = Population.resolve("calibrated")
    assert cal != Population() and Population.resolve("textbook") == Population() and Population.resolve(None) == Population()
    assert cal.yield_ == Population().yield_
    with pytest.raises(ValueError, match="neither 'textbook', 'calibrated' nor an existing file"):
        Population.resolve("calibratd")


def test_real_logs_features_are_finite_where_defined():
    files = sorted(REAL.glob("*.csv"))
    assert len(files) == 30, "data/real_study_free/logs (30 trials) is part of the project"
    rows = load_free_trials(REAL, default_scene())
    assert len(rows) == len(files) == 30
    assert sum(r["success"] for r in rows) == 16  # the authors' flags
    demo = dense_curve(default_scene().waypoints)
    assert demo.shape[1] == 2
    for r in rows:
        assert math.isfinite(r["deviation_m"]) and math.isfinite(r["peak_speed_m_s"])
        assert math.isfinite(r["time_s"]) == r["success"]


def _stats(success, time_means, jerk_means, time_pairs, jerk_pairs, p=0.001):
    def metric(means, pairs):
        post = [{"A": a, "B": b, "p": 0.01 if frozenset((a, b)) in pairs else 0.9} for a, b in
                [("FL", "FR"), ("FL", "OL"), ("FL", "VS"), ("FR", "OL"), ("FR", "VS"), ("OL", "VS")]]  # fmt: skip
        return {"means": means, "test": "friedman", "p": p, "posthoc": post}

    return {
        "success_rate": {c: {"share_of_trials": v} for c, v in success.items()},
        "metrics": {"time_s": metric(time_means, time_pairs), "jerk": metric(jerk_means, jerk_pairs)},
    }


def test_comparison_with_the_paper_counts_agreements():
    from dsguide.study.paper import PAPER, compare_with_paper

    fs = frozenset
    ideal = _stats(
        PAPER["success_rate"],
        {"VS": 5.0, "OL": 8.0, "FL": 9.0, "FR": 10.0},
        {"VS": 1.0, "OL": 1.1, "FL": 1.2, "FR": 2.0},
        {fs(("FR", "VS")), fs(("OL", "VS")), fs(("FL", "VS"))},
        {fs(("FR", "VS")), fs(("FR", "OL")), fs(("FL", "FR"))},
    )
    rows = compare_with_paper(ideal)
    assert all(r["agrees"] for r in rows), [r for r in rows if not r["agrees"]]
    # the jerk the other way round (free mode smoothest) and VS not fastest: those statements disagree
    wrong = _stats(
        {"VS": 0.5, "OL": 0.77, "FL": 0.73, "FR": 0.53},
        {"VS": 9.0, "OL": 8.0, "FL": 9.0, "FR": 10.0},
        {"VS": 2.0, "OL": 2.1, "FL": 2.2, "FR": 1.0},
        {fs(("FR", "VS"))},
        {fs(("FR", "VS")), fs(("FR", "OL")), fs(("FL", "FR"))},
    )
    bad = {r["measure"] for r in compare_with_paper(wrong) if not r["agrees"]}
    assert {"success rate VS", "highest success", "execution time: OL vs VS", "jerk: FR vs VS"} <= bad
    assert any(m.startswith("execution time: omnibus") for m in bad) and any(m.startswith("jerk: omnibus") for m in bad)
    assert "success rate OL" not in bad


def test_a_statement_keeps_its_name_whichever_omnibus_test_ran():
    """Replicates are matched by statement name: a seed whose times happen to pass the normality check (RM-ANOVA)
    and one whose times do not (Friedman) make the same statement, counted in both when both agree."""
    from dsguide.study.paper import PAPER, compare_with_paper
    from dsguide.study.replicates import agreement

    fs = frozenset
    times, jerks = {"VS": 5.0, "OL": 8.0, "FL": 9.0, "FR": 10.0}, {"VS": 1.0, "OL": 1.1, "FL": 1.2, "FR": 2.0}
    time_pairs = {fs(("FR", "VS")), fs(("OL", "VS")), fs(("FL", "VS"))}
    jerk_pairs = {fs(("FR", "VS")), fs(("FR", "OL")), fs(("FL", "FR"))}
    args = (PAPER["success_rate"], times, jerks, time_pairs, jerk_pairs)
    friedman, anova = _stats(*args), _stats(*args)
    anova["metrics"]["time_s"]["test"] = "rm_anova"
    a, b = compare_with_paper(friedman), compare_with_paper(anova)
    assert [r["measure"] for r in a] == [r["measure"] for r in b]
    assert "rm_anova" in next(r["simulation"] for r in b if r["measure"] == "execution time: omnibus, fastest")
    assert all(s["agrees"] == 2 for s in agreement([a, b]))
