"""The simulated person's behaviours beyond the textbook hand (teleop.operators): start latency and pauses,
co-contraction, the stop rule with a misremembered goal; and what the calibration can say about them.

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
from dsguide.teleop.operators import COCONTRACTION_MAX, STOP_RADIUS, HandParameters, Novice
from dsguide.teleop.trial import run_trial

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
    assert share == pytest.approx(lam * tau / (1 + lam * tau), rel=0.2)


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
    assert g == pytest.approx(1 + c * F * (1 - math.exp(-1.5 / tau)), rel=1e-3)  # the closed form of the recurrence
    op2 = Novice(HandParameters(stiffness=K, noise=0.0, yield_=0.0, adapt_time=math.inf, start_delay=100.0, cocontraction=5.0))
    reset(op2, n_ticks=3000)
    for k in range(3000):
        out = op2.force(k * dt, op2._plan[0] + np.array([d, 0.0]), np.zeros(2), u)
    assert out[0] == pytest.approx(-K * COCONTRACTION_MAX * d, rel=1e-9)  # capped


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
    assert np.mean(jerk[0.5]) < 0.8 * np.mean(jerk[0.0]), jerk
    np.testing.assert_array_equal(free[0.0], free[0.5])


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


# ---------------------------------------------------------------- the native hand
@pytest.mark.skipif(backend() != "native", reason="the native hand is compared with the Python one")
@pytest.mark.parametrize("controller", ["free", "vsds"])
def test_the_native_hand_behaves_as_the_python_one(learned, controller):
    for seed in (0, 5):
        results = []
        for native in (True, False):
            ctrl = FreeMode(2) if controller == "free" else VSDS(learned.model, SCENE.mapping(), tunnel=Tunnel(enabled=False))
            hand = HandParameters(start_delay=0.6, pause_rate=0.4, pause_time=0.5, cocontraction=0.4, stop_dwell=0.8,
                                  noise_at_rest=0.2)  # fmt: skip
            op = Novice(hand, goal_error=0.04)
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
    "bad", [{"start_delay": -1.0}, {"pause_time": 0.0}, {"cocontraction": math.nan}, {"stop_dwell": 0.0}, {"noise_at_rest": 1.5}]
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
    assert out[names[0]]["pinned"] and out[names[0]]["curvature"] == pytest.approx(200.0, rel=1e-9)
    assert not any(out[n]["pinned"] for n in names[1:])
    assert out[names[0]]["lower"] < out[names[0]]["value"] < out[names[0]]["upper"]
