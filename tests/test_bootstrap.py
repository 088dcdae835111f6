"""The participant bootstrap (``dsguide analyze --bootstrap``) and the real study's 120 trials it is run on."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dsguide.errors import UserError
from dsguide.study.bootstrap import bootstrap, resample_subjects
from dsguide.study.tables import read_trials

pytest.importorskip("pingouin")

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "data" / "real_study" / "trials.csv"


def _table(n: int, effect: float, seed: int = 0) -> list[dict]:
    """``n`` participants x 4 conditions x 3 trials; VS lowers the jerk by ``effect`` SDs of how much its effect
    varies between people (a paired effect size)."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        person, lower = rng.normal(1.0, 0.2), rng.normal(effect * 0.1, 0.1)
        for c in ("VS", "OL", "FL", "FR"):
            for k in range(3):
                jerk = person - (lower if c == "VS" else 0.0) + rng.normal(0, 0.02)
                rows.append({"subject": f"S{s}", "condition": c, "trial": str(k + 1), "success": True, "jerk": jerk})
    return rows


def test_a_draw_takes_whole_participants_with_replacement():
    rows = _table(5, 0.0)
    drawn = resample_subjects(rows, 7, np.random.default_rng(3))
    expected = np.random.default_rng(3).integers(0, 5, size=7)  # the same generator, drawn independently
    subjects = [r["subject"] for r in drawn]
    assert sorted(set(subjects), key=lambda s: int(s.split(":")[0])) == [f"{j}:S{i}" for j, i in enumerate(expected)]
    for j, i in enumerate(expected):  # every trial of the drawn participant, unchanged but for the name
        mine = [{**r, "subject": "x"} for r in drawn if r["subject"] == f"{j}:S{i}"]
        assert mine == [{**r, "subject": "x"} for r in rows if r["subject"] == f"S{i}"]
    assert len(drawn) == 7 * 12


def test_the_same_seed_gives_the_same_bootstrap_and_another_seed_other_draws():
    rows = _table(8, 0.8)
    a, b = (bootstrap(rows, ["jerk"], resamples=20, seed=5) for _ in range(2))
    assert a == b
    c = bootstrap(rows, ["jerk"], resamples=20, seed=6)
    assert c["seed"] == 6
    draws = [resample_subjects(rows, 8, np.random.default_rng(s)) for s in (5, 6)]
    assert [r["subject"] for r in draws[0]] != [r["subject"] for r in draws[1]]


def test_a_strong_effect_holds_in_every_draw_and_the_pairs_without_one_in_fewer():
    strong = bootstrap(_table(10, 8.0), ["jerk"], resamples=20)
    by = {r["test"]: r for r in strong["tests"]}
    assert by["omnibus"]["share"] == 1.0
    assert all(by[p]["share"] == 1.0 for p in ("FL vs VS", "OL vs VS", "FR vs VS"))
    # No effect among these; a draw repeats people, so it is less varied than a new sample, and a chance difference of
    # this one recurs in more than 5 % of the draws (docs/study.md): fewer than three in four, none in most here.
    assert all(by[p]["share"] < 0.75 for p in ("FL vs FR", "FL vs OL", "FR vs OL"))
    assert sum(by[p]["share"] for p in ("FL vs FR", "FL vs OL", "FR vs OL")) < 1.0
    for r in strong["tests"]:
        assert 0.0 <= r["interval"][0] <= r["share"] <= r["interval"][1] <= 1.0 and r["share"] == r["significant"] / 20


def test_a_larger_draw_finds_a_moderate_effect_more_often():
    rows = _table(10, 1.5, seed=2)
    share = {n: next(r["share"] for r in bootstrap(rows, ["jerk"], resamples=40, subjects=n)["tests"]
                     if r["test"] == "FR vs VS") for n in (5, 10, 30)}  # fmt: skip
    assert share[5] < share[10] < share[30]
    assert share[30] >= 0.9


@pytest.mark.parametrize(("kwargs", "message"), [({"resamples": 5}, "at least 10"), ({"resamples": 1.5e2}, "integer"),
                                                 ({"resamples": 20, "subjects": 2}, "at least 3"),
                                                 ({"resamples": 20, "seed": -1}, "non-negative")])  # fmt: skip
def test_bootstrap_refuses_too_few_draws_or_participants(kwargs, message):
    with pytest.raises(UserError, match=message):
        bootstrap(_table(4, 0.0), ["jerk"], **kwargs)


# ------------------------------------------------------------------ the real study's table
def _real():
    return list(csv.DictReader(REAL.open()))


def test_the_real_table_has_the_papers_success_counts_and_the_shipped_free_mode_times():
    rows = _real()
    assert len(rows) == 120 and len({r["subject"] for r in rows}) == 10
    counts = {c: sum(r["success"] == "1" for r in rows if r["condition"] == c) for c in ("VS", "OL", "FL", "FR")}
    assert counts == {"VS": 28, "OL": 23, "FL": 22, "FR": 16}  # the paper's Fig. 7a: 93, 77, 73, 53 % of 30
    free = {(r["subject"], r["trial"]): r for r in csv.DictReader((ROOT / "data" / "real_study_free" / "trials.csv").open())}
    for r in rows:
        assert (r["time_s"] == "nan") == (r["success"] == "0")
        if r["condition"] == "FR":
            f = free[(r["subject"], r["trial"])]
            assert f["success"] == r["success"]
            assert r["success"] == "0" or float(r["time_s"]) == pytest.approx(float(f["time_s"]), abs=1e-5)


def test_the_real_tables_jerk_is_the_authors_scripts():
    # The authors' analyze_userstudy.m reimplemented independently (first-order 3 Hz Butterworth with filtfilt, diff
    # three times, RMS of |jerk| over the whole 500 Hz recording, a failed trial's first ceil(80 %)) and run once on
    # their recordings: the per-condition means of its values.
    authors = {"FR": 0.253361, "OL": 0.141605, "FL": 0.153287, "VS": 0.173183}
    rows = _real()
    for c, value in authors.items():
        mine = np.mean([float(r["jerk_from_start"]) for r in rows if r["condition"] == c])
        assert mine == pytest.approx(value, rel=5e-3, abs=0.0)  # np.gradient against diff, 80 % against ceil(80 %)
        onset = np.mean([float(r["jerk"]) for r in rows if r["condition"] == c])
        assert onset == pytest.approx(value, rel=0.05, abs=0.0)  # from the motion onset: the rest before it left out


def _dsguide(*args, cwd):
    return subprocess.run([sys.executable, "-m", "dsguide", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_analyze_scores_the_real_study_against_the_paper_with_a_bootstrap(tmp_path):
    r = _dsguide("analyze", str(REAL), "--paper", "--bootstrap", "20", "--subjects", "12", "--out", "a", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    stats = json.loads((tmp_path / "a" / "stats.json").read_text())
    misses = [s["measure"] for s in stats["paper_comparison"] if not s["agrees"]]
    assert misses == ["execution time: OL vs VS", "jerk: FR vs VS"]  # 12 of 14: the authors' 10 people, dsguide's tests
    b = stats["bootstrap"]
    assert (b["resamples"], b["subjects"], b["study_subjects"]) == (20, 12, 10)
    assert len(b["statements"]) == 14 and len(b["agree_counts"]) == 20 and all(0 <= k <= 14 for k in b["agree_counts"])
    assert b["agree_range_90"][0] <= b["agree_median"] <= b["agree_range_90"][1]
    assert {(t["metric"], t["test"]) for t in b["tests"]} >= {("time_s", "omnibus"), ("jerk", "FR vs VS")}
    assert "12 of 14 statements" in r.stdout and "participant bootstrap" in r.stdout
    html = (tmp_path / "a" / "report.html").read_text()
    assert "holds in 20 draws of 12" in html and "Participant bootstrap" in html and "The data agree with 12" in html
    assert "significant here" in html and "simulation" not in html.split("Participant bootstrap")[0].split("Against the paper")[1]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--subjects", "12"], "give --bootstrap"),
        (["--seed", "3"], "give --bootstrap"),
        (["--bootstrap", "20", "--seed", "-1"], "non-negative"),
        (["--bootstrap", "3"], "at least 10"),
        (["--bootstrap", "20", "--subjects", "1"], "at least 3"),
    ],
)
def test_analyze_refuses_a_bootstrap_it_cannot_run(tmp_path, args, message):
    r = _dsguide("analyze", str(REAL), *args, "--out", "a", cwd=tmp_path)
    assert r.returncode != 0 and message in r.stderr and "Traceback" not in r.stderr


def test_a_bootstrap_of_too_few_participants_says_how_many_the_table_has(tmp_path):
    rows = [r for r in _real() if r["subject"] in ("P01", "P02")]
    path = tmp_path / "two.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    r = _dsguide("analyze", str(path), "--bootstrap", "20", "--out", "a", cwd=tmp_path)
    assert r.returncode != 0 and "the table has 2 participant(s)" in r.stderr and not (tmp_path / "a" / "stats.json").exists()


def test_analyze_paper_needs_the_papers_conditions_and_metrics(tmp_path):
    rows, _ = read_trials(REAL)
    path = tmp_path / "no_jerk.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["subject", "condition", "trial", "success", "time_s"])
        w.writerows([r["subject"], r["condition"], r["trial"], int(r["success"]), r["time_s"]] for r in rows)
    r = _dsguide("analyze", str(path), "--paper", "--out", "a", cwd=tmp_path)
    assert r.returncode != 0 and "has no jerk" in r.stderr and "Traceback" not in r.stderr


def test_the_statement_figure_puts_each_series_marker_at_its_share_in_the_first_series_order():
    import matplotlib

    matplotlib.use("Agg")
    from dsguide.study.figures import plot_statement_shares

    def rows(shares):
        return [{"measure": m, "share": s, "interval": [max(0.0, s - 0.1), min(1.0, s + 0.1)]} for m, s in shares.items()]

    fig = plot_statement_shares({"real": rows({"a": 0.2, "b": 0.9}), "simulated": rows({"b": 0.5, "a": 1.0})})
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "b"]  # the first series' order, top to bottom
    real, simulated = (c.lines[0].get_data() for c in ax.containers)  # the markers of each errorbar series
    assert list(real[0]) == pytest.approx([20.0, 90.0], rel=1e-12, abs=0.0)
    assert list(simulated[0]) == pytest.approx([100.0, 50.0], rel=1e-12, abs=0.0)
    assert all(r < s for r, s in zip(real[1], simulated[1], strict=True))  # side by side within a statement's row
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["real", "simulated"]
