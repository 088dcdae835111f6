"""The simulated person's behaviours beyond the textbook hand (teleop.operators): start latency, pauses and
submovements, co-contraction, being carried along, the stop rule with a misremembered goal, a plan within the
device's reach; and what the calibration can say about them.

Reference values by hand, invariants over seeds, behavioural comparisons; both backends (the native hand
is checked equal to the Python one with every behaviour on)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsguide import VSDS, FreeMode, Tunnel
from dsguide.native import backend
from dsguide.scene import default_scene
from dsguide.study.calibration import identifiability
from dsguide.study.protocol import Population
from dsguide.teleop.metrics import trial_metrics
from dsguide.teleop.operators import (
    CARRY_TIME,
    COCONTRACTION_MAX,
    RESCAN_RADIUS,
    STOP_RADIUS,
    YIELD_FORCE,
    HandParameters,
    Novice,
    trial_rng,
)
from dsguide.teleop.plans import PLAN_MARGIN
from dsguide.teleop.trial import centred_mapping, prepare_trial, run_trial

SCENE = default_scene()


def reset(op, controller=None, n_ticks=20000, seed=0):
    mapping = SCENE.mapping()
    op.reset(SCENE, mapping, 1000.0, n_ticks, controller or FreeMode(2), np.random.default_rng(seed))
    return mapping


# ---------------------------------------------------------------- start latency and pauses
def test_the_intention_waits_for_the_go_signal():
    op = Novice(HandParameters(start_delay=0.75, noise=0.0))
    reset(op)
    assert op._pace[:750].max() == 0.0 and op._pace[750:].min() == 1.0  # no pauses: moving from tick 750 on
    res = run_trial(SCENE, FreeMode(2), Novice(HandParameters(start_delay=0.75, noise=0.0)), seed=1, record=False)
    m = trial_metrics(res.log)
    moved = np.linalg.norm(res.log.xr - res.log.xr[0], axis=1)
    assert moved[:750].max() < 1e-9  # a still, noiseless hand holds the device where it is until the go
    assert 0.75 < m["onset_s"] < 1.2
    # signal-dependent noise: a noisy hand (0.3 N) whose noise vanishes at rest also holds still until the go
    quiet = run_trial(SCENE, FreeMode(2), Novice(HandParameters(start_delay=0.75, noise_at_rest=0.0)), seed=1, record=False)
    loud = run_trial(SCENE, FreeMode(2), Novice(HandParameters(start_delay=0.75)), seed=1, record=False)
    assert np.linalg.norm(quiet.log.xr[:750] - quiet.log.xr[0], axis=1).max() < 1e-9
    assert np.linalg.norm(loud.log.xr[:750] - loud.log.xr[0], axis=1).max() > 1e-4  # constant noise moves it
    assert trial_metrics(quiet.log)["onset_s"] > 0.75 > trial_metrics(loud.log)["onset_s"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pauses_take_their_expected_share_of_the_time(seed):
    """Poisson pauses (rate lam per moving second) of exponential length tau: the paused share of a long
    run is lam tau / (1 + lam tau). 2000 s: ~700 pauses, a relative standard error of ~5 %: 20 % tolerance."""
    lam, tau = 0.5, 0.7
    op = Novice(HandParameters(pause_rate=lam, pause_time=tau))
    share = 1.0 - op._pace_rows(2_000_000, 1000.0, np.random.default_rng(seed)).mean()
    assert share == pytest.approx(lam * tau / (1 + lam * tau), rel=0.2, abs=0.0)


def test_submovements_keep_the_mean_pace_and_swing_the_speed():
    """Reference values: back-to-back minimum-jerk strokes 30 p^2 (1 - p)^2 of 0.4 s at 1 kHz: zero at each
    stroke's start, 1.875 at its middle, a mean of 1 over whole strokes (the discrete sum of the profile:
    1 - 1/400^4, to 1e-9)."""
    op = Novice(HandParameters(submovement_time=0.4))
    pace = op._pace_rows(4000, 1000.0, np.random.default_rng(0))
    assert pace[0] == pace[400] == pace[3600] == 0.0
    assert pace[200] == pytest.approx(1.875, rel=1e-12, abs=0.0) and pace.max() == pytest.approx(1.875, rel=1e-12, abs=0.0)
    assert pace.mean() == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_pause_holds_the_submovement_where_it_was(seed):
    """Invariant: the strokes run in moving time; with the paused ticks taken out, the pace is the pause-free one."""
    hand = dict(pause_rate=0.8, pause_time=0.4, start_delay=0.3)
    paused = Novice(HandParameters(**hand))._pace_rows(20000, 1000.0, np.random.default_rng(seed))  # 0/1: where it moves
    strokes = Novice(HandParameters(**hand, submovement_time=0.35))._pace_rows(20000, 1000.0, np.random.default_rng(seed))
    steady = Novice(HandParameters(submovement_time=0.35))._pace_rows(20000, 1000.0, np.random.default_rng(seed))
    moving = paused > 0
    assert 0.1 < 1 - moving.mean() < 0.5  # the pauses and the latency take a real share of the time
    assert np.all(strokes[~moving] == 0.0)
    np.testing.assert_array_equal(strokes[moving], steady[: int(moving.sum())])


def test_a_textbook_hand_has_none_of_the_behaviours():
    op = Novice()
    reset(op, seed=3)
    assert op._pace.min() == 1.0 and op.hand.cocontraction == 0.0 and op.hand.stop_dwell == math.inf


# ---------------------------------------------------------------- co-contraction
def test_cocontraction_by_hand():
    """Stiffness and damping scale by g = min(1 + c a, COCONTRACTION_MAX), a the felt force low-passed
    (a_{k+1} = a_k + dt / tau (|u| - a_k)): the hand held off its target by d, at rest, feels a constant
    force F (with its reaction delay) and pushes back with K g d."""
    c, tau, K, F, d = 0.25, 0.2, 300.0, 3.0, 0.001
    op = Novice(HandParameters(stiffness=K, noise=0.0, yield_=0.0, adapt_time=math.inf, start_delay=100.0, cocontraction=c,
                               cocontraction_time=tau))  # fmt: skip
    reset(op, n_ticks=3000)
    x0 = op._plan[0]
    u = np.array([F, 0.0])
    a, dt = 0.0, 1e-3
    for k in range(1500):
        out = op.force(k * dt, x0 + np.array([d, 0.0]), np.zeros(2), u)
        a += dt / tau * (F - a)  # felt with the reaction delay: the force has been F since before the trial
        g = min(1.0 + c * a, COCONTRACTION_MAX)
        assert out[0] == pytest.approx(-K * g * d, rel=1e-12, abs=1e-15), k
    assert g == pytest.approx(1 + c * F * (1 - math.exp(-1.5 / tau)), rel=1e-3, abs=0.0)  # the closed form of the recurrence
    op2 = Novice(HandParameters(stiffness=K, noise=0.0, yield_=0.0, adapt_time=math.inf, start_delay=100.0, cocontraction=5.0))
    reset(op2, n_ticks=3000)
    for k in range(3000):
        out = op2.force(k * dt, op2._plan[0] + np.array([d, 0.0]), np.zeros(2), u)
    assert out[0] == pytest.approx(-K * COCONTRACTION_MAX * d, rel=1e-9, abs=0.0)  # capped


@pytest.mark.slow  # 24 trials: the Python backend's run of the suite leaves it to the native one
def test_cocontraction_lowers_the_jerk_under_guidance(learned):
    """Behavioural: the same people with VSDS guidance, relaxed vs co-contracting hands. A stiffer, better
    damped hand rings less against the guidance spring; free mode (no felt force) is unchanged."""
    jerk = {0.0: [], 0.5: []}
    free = {0.0: [], 0.5: []}
    for c in jerk:
        for seed in range(6):
            vs = VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
            r = run_trial(SCENE, vs, Novice(HandParameters(cocontraction=c)), seed=seed, record=False)
            jerk[c].append(trial_metrics(r.log)["jerk"])
            f = run_trial(SCENE, FreeMode(2), Novice(HandParameters(cocontraction=c)), seed=seed, record=False)
            free[c].append(trial_metrics(f.log)["jerk"])
    assert np.mean(jerk[0.5]) < 0.95 * np.mean(jerk[0.0]), jerk  # measured: 12 % lower
    np.testing.assert_array_equal(free[0.0], free[0.5])


# ---------------------------------------------------------------- judging progress along the plan
def test_progress_is_not_trapped_inside_a_detour():
    """Reference values on a U-shaped plan (master side, 1 mm spacing: up 10 cm, across 10 cm, down 10 cm):
    a point inside the U near its far leg is nearest to that leg, but a local search from the start stops
    at the start (everything nearby rises). Off the plan by more than RESCAN_RADIUS (robot side) the plan
    ahead is searched; within it the local search stands (a point near the start stays at the start)."""
    op = Novice(HandParameters(noise=0.0, start_delay=100.0))
    mapping = reset(op, n_ticks=100)
    op.force(0.0, op._plan[0], np.zeros(2), np.zeros(2))  # builds the per-tick lists
    u = np.linspace(0.0, 0.1, 101)
    plan = np.vstack(
        [np.column_stack([0 * u, u]), np.column_stack([u[1:], 0 * u[1:] + 0.1]), np.column_stack([0 * u[1:] + 0.1, 0.1 - u[1:]])]
    )
    s_plan = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan, axis=0), axis=1))])
    op._plan, op._lists = plan, (plan.tolist(), s_plan.tolist(), *op._lists[2:])
    for x, expected in (([0.09, 0.0], s_plan[-1]), ([0.09, 0.05], 0.25), ([0.002, 0.0], 0.0)):
        op._seg = [0, 0]
        assert op._project(list(x), 1) == pytest.approx(expected, abs=1e-12), x
    assert RESCAN_RADIUS * mapping.beta > 0.002  # the last point is within the radius: the local search stands


# ---------------------------------------------------------------- giving way to the guidance
def test_yielding_by_hand():
    """The hand held off its (unmoving) target by d, feeling a constant guidance force F: its pull toward the
    target drops to (1 - y) K d, y = yield_ min(1, a / YIELD_FORCE) with a the felt force low-passed as for
    co-contraction; with no force felt (free mode) it does not yield at all."""
    K, tau, d, dt = 300.0, 0.2, 0.004, 1e-3
    for y0, F in ((1.0, 3.0), (0.5, 3.0), (0.5, 0.4), (0.8, 0.0)):
        op = Novice(HandParameters(stiffness=K, noise=0.0, yield_=y0, adapt_time=math.inf, start_delay=100.0,
                                   cocontraction=0.0, cocontraction_time=tau))  # fmt: skip
        reset(op, n_ticks=3000)
        x = op._plan[0] + np.array([d, 0.0])
        a = 0.0
        for k in range(1200):
            out = op.force(k * dt, x, np.zeros(2), np.array([0.0, F]))
            a += dt / tau * (F - a)
            y = y0 * min(1.0, a / YIELD_FORCE)
            assert out[0] == pytest.approx(-(1.0 - y) * K * d, rel=1e-9, abs=1e-12), (y0, F, k)
            assert out[1] == pytest.approx(0.0, abs=1e-12)
        if F >= 3.0:
            assert out[0] == pytest.approx(-(1.0 - y0) * K * d, rel=1e-9, abs=1e-12)  # a reaches YIELD_FORCE in ~0.1 s


def test_a_yielding_hand_never_pushes_harder_than_one_that_does_not():
    """Invariant over seeded random, spiky guidance forces: the yielding hand's force lies between the pull of
    the hand that does not yield and zero (it gives way, it never echoes the force it felt a reaction delay
    ago: a delayed copy of a stiff guidance spring rings), and it changes by at most what its low-passed
    yield allows per tick."""
    K, d = 300.0, np.array([0.003, -0.002])
    for seed in range(5):
        rng = np.random.default_rng(seed)
        u = rng.normal(0.0, 2.0, (1500, 2)) * (rng.random((1500, 1)) < 0.05) * 5.0  # 10 N spikes on 5 % of ticks
        hands = [Novice(HandParameters(stiffness=K, noise=0.0, yield_=y, adapt_time=math.inf, start_delay=100.0))
                 for y in (0.0, 0.7)]  # fmt: skip
        for op in hands:
            reset(op, n_ticks=2000, seed=seed)
        x = hands[0]._plan[0] + d
        prev = None
        for k in range(1500):
            stiff, soft = (op.force(k * 1e-3, x, np.zeros(2), u[k]) for op in hands)
            assert np.all(np.abs(soft) <= np.abs(stiff) + 1e-12) and np.all(soft * stiff >= 0.0)
            if prev is not None:  # |d y| <= yield_ dt / tau * |u - a| / YIELD_FORCE per tick (tau 0.25 s, |u - a| < 60 N)
                assert np.linalg.norm(soft - prev) <= 0.7 * 1e-3 / 0.25 * 60.0 * K * np.linalg.norm(d) + 1e-12
            prev = soft


@pytest.mark.slow  # 24 trials
def test_yielding_lowers_the_fight_with_the_guidance(learned):
    """Behavioural: the same people behind a lagging arm (0.7 s), with VSDS and with the open-loop impedance
    reference: the more they give way, the less work they do against the guidance (opposition, SPEC 14): each
    of them, and a fifth less or more on average; and they still reach the goal."""
    from dsguide.study.protocol import build_controller
    from dsguide.teleop.trial import LaggedFollower

    for condition in ("VS", "OL"):
        ctrl = build_controller(condition, learned.model, SCENE, SCENE.starts["default"])
        opposition = {}
        for y in (0.0, 0.9):
            runs = [run_trial(SCENE, ctrl, Novice(HandParameters(yield_=y, carry=1.0)), seed=seed, record=False,
                              follower=LaggedFollower(0.7)) for seed in range(6)]  # fmt: skip
            assert all(r.outcome == "goal" for r in runs), (condition, y, [r.outcome for r in runs])
            opposition[y] = np.array([trial_metrics(r.log)["opposition"] for r in runs])
        assert np.all(opposition[0.9] < opposition[0.0]), (condition, opposition)
        assert opposition[0.9].mean() < 0.8 * opposition[0.0].mean(), (condition, opposition)


# ---------------------------------------------------------------- being carried along
def test_a_carried_intention_catches_up_at_first_order():
    """Reference values: a hand that has not started (pace 0) holds the device 6 cm ahead along its plan
    (robot side) and takes that progress with the time constant CARRY_TIME: after n ticks the gap is
    (1 - dt / CARRY_TIME)^n of what it was; without carry it stays. What carries the hand is the device it
    holds, not the robot it sees: a robot seen still at the start (a lagging arm) changes nothing while the
    intention stays within ``lead`` of it."""
    for carry, robot_at_start in ((1.0, False), (0.5, False), (0.0, False), (1.0, True)):
        op = Novice(HandParameters(noise=0.0, start_delay=100.0, carry=carry, lead=0.1))
        reset(op, n_ticks=3000)
        j = int(np.searchsorted(op._s, 0.02))  # master side: 2 cm along the plan, within lead (3.3 cm)
        ahead, s_held = op._plan[j], op._s[j]
        seen = op._plan[0] if robot_at_start else None
        for k in range(600):
            op.force(k * 1e-3, ahead, np.zeros(2), np.zeros(2), seen=seen)
            expected = s_held * (1.0 - (1.0 - carry * 1e-3 / CARRY_TIME) ** (k + 1))
            assert op._s_int == pytest.approx(expected, rel=1e-9, abs=1e-15), (carry, k)


@pytest.mark.slow  # 24 trials
def test_carry_lets_the_guidance_help_and_leaves_free_mode_alone(learned):
    """Behavioural: the same people with VSDS, carried (1) or keeping their own pace (0): carried, they fight
    the guidance less (opposition work) and finish sooner; in free mode carry changes little (times within 5 %)."""
    out = {}
    for carry in (0.0, 1.0):
        vs_opp, vs_time, fr_time = [], [], []
        for seed in range(6):
            vs = VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
            m = trial_metrics(run_trial(SCENE, vs, Novice(HandParameters(carry=carry)), seed=seed, record=False).log)
            vs_opp.append(m["opposition"])
            vs_time.append(m["time_s"])
            f = trial_metrics(run_trial(SCENE, FreeMode(2), Novice(HandParameters(carry=carry)), seed=seed, record=False).log)
            fr_time.append(f["time_s"])
        out[carry] = (np.mean(vs_opp), np.mean(vs_time), np.mean(fr_time))
    assert out[1.0][0] < 0.85 * out[0.0][0] and out[1.0][1] < out[0.0][1], out  # measured: 24 % less, 19 % sooner
    assert out[1.0][2] == pytest.approx(out[0.0][2], rel=0.05, abs=0.0), out


@pytest.mark.slow  # 24 trials
def test_submovements_make_free_mode_jerkier_than_guidance(learned):
    """Behavioural: strokes of 0.4 s raise the free-mode jerk several-fold; under VSDS, whose spring carries
    the device along a smooth field, far less (the paper's people: guidance lowers the jerk)."""
    jerk = {}
    for D in (0.0, 0.4):
        vs, fr = [], []
        for seed in range(6):
            hand = HandParameters(noise=0.1, submovement_time=D, carry=1.0, cocontraction=0.3)
            ctrl = VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
            vs.append(trial_metrics(run_trial(SCENE, ctrl, Novice(hand), seed=seed, record=False).log)["jerk"])
            fr.append(trial_metrics(run_trial(SCENE, FreeMode(2), Novice(hand), seed=seed, record=False).log)["jerk"])
        jerk[D] = (np.mean(vs), np.mean(fr))
    assert jerk[0.4][1] > 2.0 * jerk[0.0][1], jerk
    assert jerk[0.4][0] < 1.3 * jerk[0.0][0], jerk


# ---------------------------------------------------------------- the plan
@pytest.mark.parametrize("seed", range(6))
def test_the_plan_stays_within_the_device_reach(seed):
    """Invariant: however badly a novice remembers the path (8 cm bends), their plan keeps PLAN_MARGIN inside
    the device's end stops, from the trial's start; and the plan the trial centres on is the trial's own."""
    op = Novice(HandParameters(noise=0.0), plan_error=0.08, corner_cut=0.5, goal_error=0.05)
    start = SCENE.starts["default"]
    mapping, _ = prepare_trial(SCENE, FreeMode(2), op, start, seed=seed, rate=1000.0, n_ticks=10)
    plan = mapping.to_master(op.plan_remote)
    half = 0.5 * SCENE.device["workspace"]
    goal = mapping.to_master(SCENE.goal)
    lo = np.minimum(-(half - PLAN_MARGIN), np.minimum(plan[0], goal)) - 1e-12
    hi = np.maximum(half - PLAN_MARGIN, np.maximum(plan[0], goal)) + 1e-12
    assert np.all(plan >= lo) and np.all(plan <= hi)
    np.testing.assert_allclose(op.plan_remote[0], start, atol=1e-12)
    preview = op.preview_plan(SCENE, start, seed)
    assert np.allclose(preview[0], op.plan_remote[0]) and centred_mapping(SCENE, start, preview).x_m0 == pytest.approx(
        mapping.x_m0
    )
    textbook = Novice()
    prepare_trial(SCENE, FreeMode(2), textbook, start, seed=seed, rate=1000.0, n_ticks=10)
    shown = textbook.preview_plan(SCENE, start, seed)
    # a textbook plan fits the device: nothing to clip, and the trial's plan is the previewed one (the same draws)
    np.testing.assert_allclose(textbook.plan_remote, shown, rtol=0, atol=1e-12)
    assert not np.allclose(shown, textbook.make_plan(SCENE, start, np.random.default_rng(seed), None))  # not any seed's
    assert np.allclose(shown, textbook.make_plan(SCENE, start, trial_rng(seed), None))


def test_keep_clear_pushes_a_plan_off_the_walls_it_sees():
    """Reference: a straight plan along the ground 5 mm above it is pushed to clearance + end-effector radius
    above it mid-way (the push fades in over 3 clearance from both ends, which stay put)."""
    from dsguide.teleop.plans import keep_clear

    ground = next(b for b in SCENE.colliders if b.kind == "ground")
    z = ground.hi[1] + 0.005
    path = np.column_stack([np.linspace(0.0, 0.2, 301), np.full(301, z)])  # clear of the left wall (y >= 0.295)
    out = keep_clear(SCENE, path, 0.02)
    np.testing.assert_array_equal(out[[0, -1]], path[[0, -1]])
    assert out[150, 1] == pytest.approx(ground.hi[1] + 0.02 + SCENE.end_effector_radius, rel=0, abs=1e-12)
    np.testing.assert_allclose(out[:, 0], path[:, 0], rtol=0, atol=1e-15)  # straight up, off a flat face


# ---------------------------------------------------------------- a robot that lags
def test_a_lagged_robot_closes_its_distance_exponentially():
    """Reference: a constant command; after n ticks of dt the robot is exp(-n dt / tau) of the way from it."""
    from dsguide.teleop.trial import LaggedFollower

    robot = LaggedFollower(0.5)
    robot.reset([0.0, 0.0])
    for _ in range(2000):
        x = robot.step(np.array([1.0, -2.0]), 1e-3)
    np.testing.assert_allclose(x, np.array([1.0, -2.0]) * (1 - math.exp(-2000 * 1e-3 / 0.5)), rtol=1e-12)
    with pytest.raises(ValueError, match="tau"):
        LaggedFollower(0.0)


@pytest.mark.parametrize("native", [False] + ([True] if backend() == "native" else []))
def test_an_operator_who_watches_a_lagging_robot_waits_for_it(native):
    """Behavioural: the same person drives an ideal robot and one trailing by 0.7 s. They steer by the robot
    they see (their intention no more than a lead ahead of it), so they take longer; the robot's log shows
    the lag (it is behind the mapped master), and the native loop gives the same trial as the Python one."""
    from dsguide.teleop.trial import LaggedFollower

    hand = HandParameters(noise=0.0)
    ideal = run_trial(SCENE, FreeMode(2), Novice(hand), seed=2, record=False, native=native)
    lagged = run_trial(SCENE, FreeMode(2), Novice(hand), seed=2, record=False, native=native, follower=LaggedFollower(0.7))
    assert ideal.outcome == lagged.outcome == "goal"
    assert lagged.duration > ideal.duration + 0.7
    assert lagged.log.meta["robot"] == {"follower": "LaggedFollower", "tau_s": 0.7}
    if native:
        python = run_trial(SCENE, FreeMode(2), Novice(hand), seed=2, record=False, native=False, follower=LaggedFollower(0.7))
        assert len(python.log) == len(lagged.log)
        np.testing.assert_allclose(python.log.xr, lagged.log.xr, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- the stop rule
def test_the_stop_rule_ends_a_free_trial_at_rest_at_the_misremembered_goal():
    """A noiseless novice who remembers the goal 6 cm off: in free mode they go there, come to rest, and
    press stop stop_dwell later (outcome "stopped", short of the goal); without the rule the trial times out."""
    hand = {"noise": 0.0, "stop_dwell": 0.8}
    op = Novice(HandParameters(**hand), goal_error=0.06)
    res = run_trial(SCENE, FreeMode(2), op, seed=4, record=False)
    assert res.outcome == "stopped"
    assert np.linalg.norm(res.log.xr[-1] - SCENE.goal) > SCENE.goal_tolerance
    away = np.linalg.norm(res.log.xr - op.plan_remote[-1], axis=1) >= STOP_RADIUS  # robot side
    arrived = int(np.flatnonzero(away)[-1]) + 1  # the first tick of the last stay within the radius of their end
    rested = res.log.t[-1] - res.log.t[arrived]
    assert 0.8 + op.hand.delay <= rested <= 0.8 + 0.5  # the dwell, counted once they see it, and their plan is done
    longer = run_trial(SCENE, FreeMode(2), Novice(HandParameters(noise=0.0, stop_dwell=1.6), goal_error=0.06), seed=4,
                       record=False)  # fmt: skip
    np.testing.assert_array_equal(longer.log.xm[: len(res.log)], res.log.xm)  # the same trial until the first stop ...
    assert longer.log.t[-1] - res.log.t[-1] == pytest.approx(0.8, abs=1.5e-3)  # ... which the dwell delays, tick for tick
    never = run_trial(SCENE, FreeMode(2), Novice(HandParameters(noise=0.0), goal_error=0.06), seed=4, record=False,
                      time_limit=8.0)  # fmt: skip
    assert never.outcome == "timeout"


@pytest.mark.slow  # 16 trials
def test_guidance_takes_a_novice_who_misremembers_the_goal_there(learned):
    """Behavioural: over 8 people with a misremembered goal and the stop rule, free mode ends short far
    more often than VSDS, which pulls them to the goal before they stop."""
    pop = {"goal_error": 0.05, "stop_dwell": 1.0}
    free = vs = 0
    for seed in range(8):
        op = Novice(HandParameters(stop_dwell=pop["stop_dwell"]), goal_error=pop["goal_error"])
        free += run_trial(SCENE, FreeMode(2), op, seed=seed, record=False).outcome == "stopped"
        ctrl = VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
        vs += run_trial(SCENE, ctrl, op, seed=seed, record=False).outcome == "stopped"
    assert free >= 4 and vs <= free - 3, (free, vs)


# ---------------------------------------------------------------- the homing phase
def test_the_homing_intention_advances_at_its_own_pace_without_the_end_ramp():
    """Reference values: with the robot seen at the plan's end (within homing_distance from the first tick), the
    intention advances homing_pace * speed per second (robot side), not slowed toward the end; without a homing
    phase the same hand's intention is slowed by the ramp toward the plan's end (``lead`` long)."""
    out = {}
    for homing, pace in ((0.0, 1.0), (10.0, 1.0), (10.0, 0.5)):
        op = Novice(HandParameters(noise=0.0, homing_distance=homing, homing_pace=pace, lead=0.2))
        reset(op, n_ticks=3000)
        end = op._plan[-1]
        for k in range(500):
            op.force(k * 1e-3, end, np.zeros(2), np.zeros(2), seen=end)
        out[homing, pace] = op._s_int
    full = op._speed * 0.5  # 0.5 s at the preferred speed of this trial (a novice's varies), master side
    assert out[10.0, 1.0] == pytest.approx(full, rel=1e-9, abs=0.0)
    assert out[10.0, 0.5] == pytest.approx(0.5 * full, rel=1e-9, abs=0.0)
    assert out[0.0, 1.0] < 0.99 * full  # the ramp: the plan is shorter than 4 lead


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_in_the_homing_phase_the_hand_steers_as_one_that_neither_yields_nor_is_carried(seed):
    """Reference: from the first tick in its homing phase (homing_pace 1, a short lead: no end ramp this far from
    the end), a hand that yields and is carried outside it pushes exactly as the same hand with yield_ = 0 and
    carry = 0 and no homing phase, whatever the device does and the guidance pushes (seeded random inputs)."""
    rng = np.random.default_rng(seed)
    hands = [HandParameters(noise=0.0, yield_=0.8, carry=1.0, adapt_time=2.0, cocontraction=0.3, homing_distance=10.0,
                            homing_pace=1.0, lead=1e-4),
             HandParameters(noise=0.0, yield_=0.0, carry=0.0, adapt_time=math.inf, cocontraction=0.3, lead=1e-4)]  # fmt: skip
    ops = [Novice(h) for h in hands]
    for op in ops:
        reset(op, n_ticks=3000, seed=seed)
    end = ops[0]._plan[-1]
    x = ops[0]._plan[0].copy()
    for k in range(800):
        x = x + rng.normal(0, 2e-4, 2)
        v, u = rng.normal(0, 0.02, 2), rng.normal(0, 3.0, 2)
        a, b = (op.force(k * 1e-3, x, v, u, seen=end) for op in ops)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert ops[0]._homing and ops[0]._s_int < 0.5 * ops[0]._length  # in the phase, far from the plan's end


@pytest.mark.slow  # 12 trials
def test_a_homing_phase_slows_the_guided_approach(learned):
    """Behavioural: the same yielding, carried people with VSDS, with a homing phase over the last 20 cm at half
    their speed or without one: with it the guidance no longer carries them down onto the target, so they spend
    longer 5-20 cm from the goal (in every seed) and still reach it."""
    from dsguide.study.calibration import trial_features

    approach = {}
    for homing in (0.0, 0.2):
        approach[homing] = []
        for seed in range(6):
            hand = HandParameters(carry=1.0, homing_distance=homing, homing_pace=0.5)
            vs = VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
            res = run_trial(SCENE, vs, Novice(hand), seed=seed, record=False)
            assert res.success, (homing, seed, res.outcome)
            approach[homing].append(trial_features(res.log, SCENE.waypoints, goal=SCENE.goal)["approach_s"])
    assert all(b > a for a, b in zip(approach[0.0], approach[0.2], strict=True)), approach


# ---------------------------------------------------------------- the native hand
@pytest.mark.skipif(backend() != "native", reason="the native hand is compared with the Python one")
@pytest.mark.parametrize("controller", ["free", "vsds"])
def test_the_native_hand_behaves_as_the_python_one(learned, controller):
    for seed in (0, 5):
        results = []
        for native in (True, False):
            ctrl = FreeMode(2) if controller == "free" else VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
            hand = HandParameters(start_delay=0.6, pause_rate=0.4, pause_time=0.5, cocontraction=0.4, stop_dwell=0.8,
                                  noise_at_rest=0.2, submovement_time=0.4, carry=1.0, homing_distance=0.1,
                                  homing_pace=0.4)  # fmt: skip
            op = Novice(hand, goal_error=0.04, corner_cut=-0.5)  # a wide detour: VSDS takes the hand off its plan (the rescan)
            results.append(run_trial(SCENE, ctrl, op, seed=seed, record=False, native=native))
        a, b = (r.log for r in results)
        assert results[0].outcome == results[1].outcome and len(a) == len(b)
        np.testing.assert_allclose(a.xm, b.xm, rtol=0, atol=1e-9)  # [m], every tick
        np.testing.assert_allclose(a.uh, b.uh, rtol=0, atol=1e-6)  # [N]


# ---------------------------------------------------------------- populations and identifiability
def test_a_population_file_may_say_a_person_never_stops(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[population]\nstop_dwell = {mean = inf, cv = 0}\ngoal_error = {mean = 0.02, cv = 0.5}\n")
    pop = Population.load(path)
    params = pop.draw(np.random.default_rng(0))
    assert params["stop_dwell"] == math.inf and params["goal_error"] > 0
    assert pop.operator(params).goal_error == params["goal_error"]
    path.write_text("[population]\ncocontraction = {mean = inf, cv = 0}\n")
    with pytest.raises(ValueError, match=r"population\.cocontraction\.mean.*finite"):
        Population.load(path)
    path.write_text("[population]\nstart_delay = {mean = 30, cv = 0}\n")
    with pytest.raises(ValueError, match=r"start_delay.*outside the plausible range"):
        Population.load(path)


@pytest.mark.parametrize(
    "bad",
    [
        {"start_delay": -1.0},
        {"pause_time": 0.0},
        {"cocontraction": math.nan},
        {"stop_dwell": 0.0},
        {"noise_at_rest": 1.5},
        {"carry": 1.5},
        {"submovement_time": -0.1},
        {"homing_distance": -0.1},
        {"homing_distance": math.nan},
        {"homing_pace": 0.0},
        {"homing_pace": math.inf},
        {"homing_distance": "a"},
        {"homing_pace": True},
        {"stiffness": -1.0},
        {"speed": 0.0},
        {"delay": -1.0},
        {"lead": -1.0},
        {"noise": -1.0},
        {"yield_": 2.0},
        {"damping": math.nan},
        {"adapt_time": 0.0},
    ],
)
def test_hand_parameters_refuse_what_no_hand_has(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        HandParameters(**bad)


def test_identifiability_tells_a_pinned_parameter_from_a_flat_one():
    """A synthetic objective, sharp in the first parameter and flat in the others."""
    from dsguide.study.calibration import FITTED

    u0 = np.full(len(FITTED), 0.5)

    def objective(u):
        return 1.0 + 100.0 * (u[0] - 0.5) ** 2 + 0.001 * (u[1] - 0.5) ** 2

    out = identifiability(u0, objective(u0), objective)
    names = list(FITTED)
    assert out[names[0]]["pinned"] and out[names[0]]["curvature"] == pytest.approx(200.0, rel=1e-9, abs=0.0)
    assert not any(out[n]["pinned"] for n in names[1:])
    assert out[names[0]]["lower"] < out[names[0]]["value"] < out[names[0]]["upper"]
    assert out[names[0]]["shape"] == "pinned" and out[names[1]]["shape"] == "flat"
    assert all(v["descent"] == 0.0 for v in out.values())  # at the minimum: no step lowers D


def test_identifiability_tells_a_one_sided_profile_and_a_search_that_stopped_short():
    """A synthetic objective steep above the fit in the first parameter (flat below) and still falling along the
    second: the first is one-sided, and the second is reported with how much a step lowers D (10 %)."""
    from dsguide.study.calibration import FITTED, short_of_minimum

    u0 = np.full(len(FITTED), 0.5)

    def objective(u):
        return 1.0 + 100.0 * max(0.0, u[0] - 0.5) ** 2 - 1.0 * (u[1] - 0.5)

    out = identifiability(u0, objective(u0), objective)
    names = list(FITTED)
    assert out[names[0]]["shape"] == "one-sided" and not out[names[0]]["pinned"]
    assert out[names[1]]["descent"] == pytest.approx(0.1, rel=1e-9, abs=0.0)
    assert short_of_minimum(out) == {names[1]: pytest.approx(0.1, rel=1e-9, abs=0.0)}
