"""The user study (SPEC 14): statistics against scipy/pingouin, TLX, tables, protocol and resume."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pg = pytest.importorskip("pingouin")
pd = pytest.importorskip("pandas")
from scipy import stats as sps  # noqa: E402

from dsguide.cli import main  # noqa: E402
from dsguide.study import TableError, read_preferences, read_questionnaires, read_trials, run_study, schedule, score_tlx  # noqa: E402
from dsguide.study.questionnaires import TLX_PAIRS  # noqa: E402
from dsguide.study.stats import EXACT_SIGNED_RANK_MAX_N, analyze, analyze_metric, mark, signed_rank_test, subject_means  # noqa: E402

CONDS = ["VS", "FL", "OL", "FR"]


def write_trials(path, values, *, success=None):
    """values[subject][condition] -> list of per-trial metric values."""
    lines = ["subject,condition,trial,success,time_s"]
    for s, per in values.items():
        for c, vals in per.items():
            for t, v in enumerate(vals, start=1):
                ok = 1 if success is None else success[s][c][t - 1]
                lines.append(f"{s},{c},{t},{ok},{'' if v is None else v}")
    path.write_text("\n".join(lines) + "\n")
    return path


def normal_fixture(seed=0, n=12):
    rng = np.random.default_rng(seed)
    return {
        f"s{i}": {c: [float(10 + off + rng.normal(0, 1))] for c, off in zip(CONDS, [0, 1, 1.5, 3], strict=True)} for i in range(n)
    }


def frame(values):
    return pd.DataFrame(
        [{"subject": s, "condition": c, "value": float(np.mean(v))} for s, per in values.items() for c, v in per.items()]
    )


# ---------------------------------------------------------------- statistics vs the libraries
def test_normal_data_gives_rm_anova_equal_to_pingouin(tmp_path):
    values = normal_fixture()
    out = analyze(write_trials(tmp_path / "t.csv", values))["metrics"]["time_s"]
    df = frame(values)
    ref = pg.rm_anova(df, dv="value", within="condition", subject="subject", correction=True, detailed=False).iloc[0]
    assert out["test"] == "rm_anova"
    assert out["statistic"] == pytest.approx(ref["F"], rel=1e-12)
    assert out["p"] == pytest.approx(ref["p_unc"] if ref["sphericity"] else ref["p_GG_corr"], rel=1e-12)
    for c in CONDS:
        _, p = sps.shapiro(df.loc[df.condition == c, "value"])
        assert out["normality"][c]["p"] == pytest.approx(p, rel=1e-12)
    post = pg.pairwise_tests(df, dv="value", within="condition", subject="subject", padjust="bonf", parametric=True)
    for mine, (_, theirs) in zip(out["posthoc"], post.iterrows(), strict=True):
        assert (mine["A"], mine["B"]) == (theirs["A"], theirs["B"])
        assert mine["p"] == pytest.approx(theirs["p_corr"], rel=1e-12)
        # independent check of one pair: a paired t-test, Bonferroni over 6 pairs
        a = df[df.condition == mine["A"]].sort_values("subject")["value"].to_numpy()
        b = df[df.condition == mine["B"]].sort_values("subject")["value"].to_numpy()
        assert mine["p"] == pytest.approx(min(1.0, 6 * sps.ttest_rel(a, b).pvalue), rel=1e-9)


def test_two_conditions_are_a_paired_t_test_and_a_signed_rank_test(tmp_path):
    # two conditions: the RM-ANOVA's F is the paired t squared and its p the t-test's, sphericity holds by itself,
    # and the one post hoc pair has nothing to correct; a study of VSDS against free mode only is such a table
    normal = {s: {c: v for c, v in per.items() if c in ("VS", "FR")} for s, per in normal_fixture().items()}
    out = analyze(write_trials(tmp_path / "t.csv", normal))["metrics"]["time_s"]
    a, b = (np.array([normal[s][c][0] for s in normal]) for c in ("FR", "VS"))
    t = sps.ttest_rel(a, b)
    assert out["test"] == "rm_anova" and out["sphericity"] == {"W": 1.0, "p": 1.0, "holds": True}
    assert out["statistic"] == pytest.approx(t.statistic**2, rel=1e-9, abs=0.0)
    assert out["p"] == pytest.approx(t.pvalue, rel=1e-9, abs=0.0)
    (pair,) = out["posthoc"]
    assert (pair["A"], pair["B"]) == ("FR", "VS") and pair["p"] == pytest.approx(t.pvalue, rel=1e-9, abs=0.0)
    skewed = {s: {c: [v[0] + (50.0 if (s, c) == ("s0", "FR") else 0.0)] for c, v in per.items()} for s, per in normal.items()}
    out = analyze(write_trials(tmp_path / "s.csv", skewed))["metrics"]["time_s"]
    assert out["test"] == "friedman"
    (pair,) = out["posthoc"]
    assert (
        pair["p"]
        == pair["p_uncorrected"]
        == signed_rank_test(*(np.array([skewed[s][c][0] for s in skewed]) for c in ("FR", "VS")))[1]
    )


def test_the_study_figure_hides_the_panels_it_does_not_use(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from unittest import mock

    from dsguide.study import figures

    real = Path(__file__).resolve().parents[1] / "data" / "real_study" / "trials.csv"
    stats = analyze(real)  # success and three metrics: 4 panels in a 2 x 3 grid
    with mock.patch.object(figures, "save_figure") as save:
        figures.plot_study(stats, tmp_path / "study.png")
    axes = save.call_args[0][0].axes
    assert [ax.axison for ax in axes] == [True, True, True, True, False, False]


def test_sphericity_violation_uses_the_greenhouse_geisser_p(tmp_path):
    rng = np.random.default_rng(3)
    values = {}
    for i in range(12):
        base = rng.normal(0, 1)
        spread = rng.normal(0, 6)  # one condition with a huge, subject-specific swing: sphericity fails
        values[f"s{i}"] = {
            "VS": [base + rng.normal(0, 0.1)],
            "FL": [base + 1 + rng.normal(0, 0.1)],
            "OL": [base + 0.5 + spread],
            "FR": [base + 2 + rng.normal(0, 0.1)],
        }
    df = frame(values)
    ref = pg.rm_anova(df, dv="value", within="condition", subject="subject", correction=True, detailed=False).iloc[0]
    out = analyze_metric({s: {c: v[0] for c, v in per.items()} for s, per in values.items()}, CONDS)
    assert out["test"] == "rm_anova", "the fixture must be normal in every condition (else the test is vacuous)"
    assert not ref["sphericity"] and not out["sphericity"]["holds"]
    assert out["corrected"] and out["p"] == pytest.approx(ref["p_GG_corr"], rel=1e-12)
    assert out["p"] != pytest.approx(ref["p_unc"], rel=1e-3)


def test_non_normal_data_gives_friedman_and_wilcoxon(tmp_path):
    rng = np.random.default_rng(5)
    values = {
        f"s{i}": {c: [float(rng.exponential(1.0) ** 3 + off)] for c, off in zip(CONDS, [0, 0.5, 1, 2], strict=True)}
        for i in range(12)
    }
    out = analyze(write_trials(tmp_path / "t.csv", values))["metrics"]["time_s"]
    df = frame(values)
    assert out["test"] == "friedman"
    ref = pg.friedman(df, dv="value", within="condition", subject="subject").iloc[0]
    assert out["statistic"] == pytest.approx(ref["Q"], rel=1e-12) and out["p"] == pytest.approx(ref["p_unc"], rel=1e-12)
    wide = df.pivot(index="subject", columns="condition", values="value")
    assert out["statistic"] == pytest.approx(sps.friedmanchisquare(*(wide[c] for c in CONDS)).statistic, rel=1e-9)
    post = pg.pairwise_tests(df, dv="value", within="condition", subject="subject", padjust="bonf", parametric=False)
    assert [p["p"] for p in out["posthoc"]] == pytest.approx(post["p_corr"].tolist(), rel=1e-12)
    assert all(p["test"] == "wilcoxon" for p in out["posthoc"])


def test_signed_rank_reference_values():
    """By hand: d = (1, 2, -3) has R+ = 3 of 6; of the 8 sign patterns, R+ <= 3 in 5 (0, 1, 2, 3, 1+2),
    R+ >= 3 in 5: p = min(1, 2 * 5/8) = 1. d = (1, 2, 3, 4, 5): W = 0, p = 2/32."""
    assert signed_rank_test([1, 2, -3], [0, 0, 0]) == (3.0, 1.0)
    assert signed_rank_test([1, 2, 3, 4, 5], [0] * 5) == (0.0, pytest.approx(2 / 32, abs=1e-15))
    # ties share their mean rank: |d| = (1, 1, 2) -> ranks (1.5, 1.5, 3); R+ = 4.5, R- = 1.5; R+ >= 4.5 in
    # 3 of the 8 patterns (4.5, 4.5, 6): p = 2 * 3/8
    assert signed_rank_test([1, -1, 2], [0, 0, 0]) == (1.5, 0.75)
    assert signed_rank_test([3, 3], [3, 3]) == (0.0, 1.0)  # no non-zero difference: no evidence


def test_signed_rank_equals_scipy_with_and_without_ties():
    """The p of scipy's default method at every size, with ties, zeros or neither: exact up to 13 pairs
    (with ties, its permutation test enumerates the 2^n patterns), exact or asymptotic beyond."""
    rng = np.random.default_rng(11)
    for i in range(60):
        n = int(rng.integers(4, 14)) if i < 40 else int(rng.integers(14, 60))
        x = np.round(rng.normal(size=n), 1)  # one decimal: ties are common
        y = np.round(rng.normal(size=n) + rng.normal(0.0, 0.7), 1 if i % 2 else 6)
        if i % 5 == 0:
            y[:2] = x[:2]  # zero differences, dropped
        if np.all(x == y):
            continue
        ref = sps.wilcoxon(x, y)
        w, p = signed_rank_test(x, y)
        assert w == pytest.approx(float(ref.statistic), abs=1e-12)
        assert p == pytest.approx(float(ref.pvalue), abs=1e-12)


def test_signed_rank_invariants():
    """Over seeded random samples: 0 <= p <= 1, 0 <= W <= n(n+1)/4, symmetric in the samples, unchanged by
    a positive scale, the same on every call."""
    rng = np.random.default_rng(12)
    for _ in range(25):
        n = int(rng.integers(3, EXACT_SIGNED_RANK_MAX_N + 6))
        x = np.round(rng.normal(size=n), 1)
        y = np.round(rng.normal(size=n), 1)
        w, p = signed_rank_test(x, y)
        assert 0.0 <= p <= 1.0 and 0.0 <= w <= n * (n + 1) / 4
        assert signed_rank_test(y, x) == (w, p)
        assert signed_rank_test(4.0 * x, 4.0 * y) == (w, p)  # a power-of-two scale keeps the ties exact
        assert signed_rank_test(x, y) == (w, p)


def test_signed_rank_separates_a_real_shift():
    """Behaviour: 12 pairs shifted by a large effect are significant, a null sample mostly not."""
    rng = np.random.default_rng(13)
    x = rng.normal(size=12)
    assert signed_rank_test(x + 3.0, x + rng.normal(0, 0.3, 12))[1] < 0.01
    nulls = [signed_rank_test(rng.normal(size=12), rng.normal(size=12))[1] for _ in range(200)]
    assert 0.01 <= np.mean(np.array(nulls) < 0.05) <= 0.10  # about alpha under the null (200 draws: +-0.03)


def test_marks():
    assert [mark(p) for p in (0.001, 0.02, 0.07, 0.2, math.nan)] == ["**", "*", "+", "", ""]


def test_failed_trial_time_rules():
    trials = [
        {"subject": "a", "condition": "VS", "trial": "1", "success": True, "time_s": 4.0},
        {"subject": "a", "condition": "VS", "trial": "2", "success": True, "time_s": 6.0},
        {"subject": "a", "condition": "VS", "trial": "3", "success": False, "time_s": math.nan},
        {"subject": "b", "condition": "VS", "trial": "1", "success": False, "time_s": math.nan},
        {"subject": "c", "condition": "VS", "trial": "1", "success": True, "time_s": 9.0},
    ]
    longest = subject_means(trials, "time_s", "longest")
    assert longest["a"]["VS"] == pytest.approx((4 + 6 + 6) / 3)  # the failed trial counts as the subject's longest
    assert longest["b"]["VS"] == 9.0  # all failed: the condition's longest
    ok = subject_means(trials, "time_s", "successful")
    assert ok["a"]["VS"] == 5.0 and math.isnan(ok["b"]["VS"])
    assert subject_means(trials, "success")["a"]["VS"] == pytest.approx(2 / 3)


# ---------------------------------------------------------------- questionnaires and tables
def test_tlx_scoring_by_hand():
    ratings = {"mental": 70, "physical": 20, "temporal": 50, "performance": 30, "effort": 60, "frustration": 40}
    assert score_tlx(ratings) == pytest.approx(270 / 6)
    # choices: mental wins all 5 of its pairs, effort 4, temporal 3, frustration 2, performance 1, physical 0
    rank = {"mental": 5, "effort": 4, "temporal": 3, "frustration": 2, "performance": 1, "physical": 0}
    choices = [a if rank[a] > rank[b] else b for a, b in TLX_PAIRS]
    expected = (5 * 70 + 4 * 60 + 3 * 50 + 2 * 40 + 1 * 30 + 0 * 20) / 15  # = 56.666...
    assert score_tlx(ratings, choices) == pytest.approx(expected)
    with pytest.raises(ValueError, match="pair_01"):
        score_tlx(ratings, ["effort", *choices[1:]])
    with pytest.raises(ValueError, match="15"):
        score_tlx(ratings, choices[:-1])
    with pytest.raises(ValueError, match=r"\[0, 100\]"):
        score_tlx({**ratings, "effort": 120})


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("subject,condition,trial\n1,VS,1\n", "missing column"),
        ("subject,condition,trial,success\n1,XX,1,1\n", "unknown condition 'XX'"),
        ("subject,condition,trial,success\n1,VS,1,1\n1,VS,1,0\n", "duplicate trial"),
        ("subject,condition,trial,success\n1,VS,1,yes\n", "success"),
        ("subject,condition,trial,success,time_s\n1,VS,1,1,fast\n", "not a number"),
        ("subject,condition,trial,success\n1,VS,1\n", "line 2: expected 4 values"),
        ("", "empty"),
    ],
)
def test_malformed_trials(tmp_path, text, match):
    (tmp_path / "t.csv").write_text(text)
    with pytest.raises(TableError, match=match):
        read_trials(tmp_path / "t.csv")


def test_questionnaires_and_preferences(tmp_path):
    q = tmp_path / "q.csv"
    q.write_text("subject,condition,tlx,q1,q2,q3\n1,VS,30,5,0,3.75\n1,FL,50,2.5,2.5,2.5\n")
    rows = read_questionnaires(q)
    assert rows[0]["tlx"] == 30 and rows[0]["q3"] == 3.75
    q.write_text("subject,condition,tlx,q1\n1,VS,30,4\n")
    with pytest.raises(TableError, match="GQ scale"):
        read_questionnaires(q)
    q.write_text("subject,condition,tlx\n1,VS,30\n1,VS,40\n")
    with pytest.raises(TableError, match="duplicate"):
        read_questionnaires(q)
    p = tmp_path / "p.csv"
    p.write_text("subject,preferred\n1,VS\n2,VS\n3,FL\n")
    assert [r["preferred"] for r in read_preferences(p)] == ["VS", "VS", "FL"]
    p.write_text("subject,preferred\n1,VS\n1,FL\n")
    with pytest.raises(TableError, match="duplicate subject"):
        read_preferences(p)


@pytest.mark.slow
def test_analyze_with_questionnaires_excludes_free_mode_from_gq(tmp_path):
    values = normal_fixture(seed=1)
    trials = write_trials(tmp_path / "t.csv", values)
    rng = np.random.default_rng(2)
    lines = ["subject,condition,tlx,q1,q2,q3"]
    for s in values:
        for c in CONDS:
            q1, q2, q3 = rng.choice([0, 1.25, 2.5, 3.75, 5]), rng.choice([0, 2.5, 5]), rng.choice([1.25, 3.75])
            lines.append(f"{s},{c},{rng.uniform(10, 90):.1f},{q1},{q2},{q3}")
    (tmp_path / "q.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "p.csv").write_text(
        "subject,preferred\n" + "\n".join(f"{s},{'VS' if i % 4 else 'FL'}" for i, s in enumerate(values)) + "\n"
    )
    out = analyze(trials, tmp_path / "q.csv", tmp_path / "p.csv")
    assert out["questionnaires"]["q1"]["conditions"] == ["VS", "FL", "OL"]
    assert out["questionnaires"]["tlx"]["conditions"] == CONDS
    assert out["preferences"]["VS"] == pytest.approx(9 / 12)


# ---------------------------------------------------------------- protocol
def test_schedule_randomises_condition_order_per_subject():
    plan = schedule(6, 3, seed=0)
    assert len(plan) == 6 * 4 * 4
    orders = set()
    for s in range(1, 7):
        mine = [p for p in plan if p.subject == s]
        assert [p.kind for p in mine[:4]] == ["familiarisation"] * 4
        assert sorted(p.condition for p in mine[:4]) == sorted(CONDS)
        orders.add(tuple(p.condition for p in mine[:4]))
    assert len(orders) > 1
    assert schedule(6, 3, seed=0) == plan  # deterministic


@pytest.mark.slow
def test_interrupted_and_resumed_study_equals_an_uninterrupted_one(tmp_path):
    full = run_study(tmp_path / "full", subjects=2, trials=1, seed=4)
    part = tmp_path / "part"
    run_study(part, subjects=2, trials=1, seed=4, max_trials=5)  # interrupted after 5 trials
    with (part / "trials.csv").open("a") as fh:
        fh.write("2,VS,1,main,7,123")  # a torn line, as a kill mid-write leaves
    with pytest.raises(ValueError, match="--resume"):
        run_study(part, subjects=2, trials=1, seed=4)
    run_study(part, subjects=2, trials=1, seed=4, resume=True, jobs=2)
    assert (part / "trials.csv").read_text() == full.read_text()


@pytest.mark.slow
def test_study_and_analyze_commands(tmp_path):
    out = tmp_path / "study"
    assert main(["study", "--subjects", "3", "--trials", "1", "--seed", "2", "--out", str(out), "--quiet"]) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["n_subjects"] == 3 and set(stats["success_rate"]) == set(CONDS)
    assert (out / "study.png").exists() and (out / "report.html").exists()
    assert main(["analyze", str(out / "trials.csv"), "--out", str(tmp_path / "an")]) == 0
    assert json.loads((tmp_path / "an" / "stats.json").read_text())["metrics"].keys() == stats["metrics"].keys()
    bad = tmp_path / "bad.csv"
    bad.write_text("subject,condition,trial,success\n1,ZZ,1,1\n")
    assert main(["analyze", str(bad), "--out", str(tmp_path / "x")]) == 2


def test_metrics_command_reads_trial_logs(tmp_path, learned):
    from dsguide import FreeMode
    from dsguide.scene import default_scene
    from dsguide.teleop.operators import Novice
    from dsguide.teleop.trial import run_trial

    logs = tmp_path / "logs"
    logs.mkdir()
    for seed in range(2):
        run_trial(default_scene(), FreeMode(2), Novice(), seed=seed).log.save(logs / f"t{seed}.csv")
    assert main(["metrics", str(logs), "--out", str(tmp_path / "trials.csv")]) == 0
    rows, metrics = read_trials(tmp_path / "trials.csv")
    assert len(rows) == 2 and "jerk" in metrics and {r["condition"] for r in rows} == {"FR"}


def test_population_file_and_draws(tmp_path):
    from dsguide.study import Population

    f = tmp_path / "ops.toml"
    f.write_text("[population]\nstiffness = {mean = 300, cv = 0}\nspeed = {mean = 0.1, cv = 0.5}\n")
    pop = Population.load(f)
    draws = [pop.draw(np.random.default_rng(i)) for i in range(400)]
    assert all(d["stiffness"] == 300 for d in draws)
    speeds = np.array([d["speed"] for d in draws])
    assert np.mean(speeds) == pytest.approx(0.1, rel=0.1) and np.std(speeds) / np.mean(speeds) == pytest.approx(0.5, rel=0.2)
    assert all(0 <= d["yield_"] <= 1 for d in draws)
    f.write_text("[population]\nstrength = {mean = 1, cv = 0}\n")
    with pytest.raises(ValueError, match=r"population\.strength"):
        Population.load(f)
    f.write_text("[population]\nspeed = 0.1\n")
    with pytest.raises(ValueError, match="mean"):
        Population.load(f)


def test_wilson_interval_reference_values():
    from dsguide.study.figures import wilson_interval

    # 8 of 10: the textbook 95 % Wilson interval is (0.4902, 0.9433)
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(0, 10)[0] == 0.0  # never beyond [0, 1]


def test_the_per_process_controller_cache_never_changes_an_outcome(tmp_path, monkeypatch):
    """A study whose controllers are rebuilt for every block equals one that reuses them (the cache is the one
    module-level state the study layer keeps: tests/test_architecture.py allows it on this condition)."""
    from dsguide.study import _cache, protocol

    cached = run_study(tmp_path / "cached", subjects=2, trials=1, seed=6)
    builds = []

    def always_build(self, key, build):
        builds.append(key)
        return build()

    monkeypatch.setattr(_cache.ProcessCache, "get", always_build)
    protocol.CONTROLLERS.clear()
    run_study(tmp_path / "rebuilt", subjects=2, trials=1, seed=6)
    assert len(builds) >= 8  # every block built its own
    assert (tmp_path / "cached" / "trials.csv").read_bytes() == (tmp_path / "rebuilt" / "trials.csv").read_bytes()
    assert len(cached.read_text().splitlines()) > 8  # rows were compared, not two empty tables
