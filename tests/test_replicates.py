"""Replicated simulated studies: how often each of the paper's statements holds, and the power analysis."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dsguide.study.figures import wilson_interval
from dsguide.study.replicates import POWER_PAIR, agreement, power_rows


def _rows(**agrees):
    return [{"measure": m, "agrees": a} for m, a in agrees.items()]


def test_agreement_counts_each_statement_over_the_replicates():
    reps = [_rows(a=True, b=False), _rows(a=True, b=True), _rows(a=False, b=False), _rows(a=True, b=False)]
    out = agreement(reps)
    assert [r["measure"] for r in out] == ["a", "b"]
    assert (out[0]["agrees"], out[0]["replicates"], out[0]["share"]) == (3, 4, 0.75)
    assert out[1]["agrees"] == 1
    assert out[0]["interval"] == pytest.approx(list(wilson_interval(3, 4)))
    # Wilson 95 % for 3 of 4, by hand: centre (0.75 + 1.92/4) / (1 + 3.84/4), half-width z / (1 + z^2/n) sqrt(...)
    z = 1.959963984540054
    centre = (0.75 + z * z / 8) / (1 + z * z / 4)
    half = z / (1 + z * z / 4) * (0.75 * 0.25 / 4 + z * z / 64) ** 0.5
    assert out[0]["interval"] == pytest.approx([centre - half, centre + half], rel=1e-12)
    assert agreement([]) == []


def test_power_is_the_share_of_studies_in_which_the_pair_differs():
    by_n = {12: [_rows(**{POWER_PAIR: k < 7}) for k in range(10)], 6: [_rows(**{POWER_PAIR: k < 2}) for k in range(10)]}
    rows = power_rows(by_n)
    assert [(r["subjects"], r["significant"], r["power"]) for r in rows] == [(6, 2, 0.2), (12, 7, 0.7)]
    assert rows[0]["interval"][0] < 0.2 < rows[0]["interval"][1]


def _dsguide(*args, cwd):
    return subprocess.run([sys.executable, "-m", "dsguide", *args], cwd=cwd, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_study_replicates_report_each_statement_with_an_interval(tmp_path):
    r = _dsguide("study", "--subjects", "3", "--trials", "1", "--replicates", "3", "--jobs", "1", "--out", "s", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    stats = json.loads((tmp_path / "s" / "stats.json").read_text())
    rep = stats["paper_replicates"]
    assert rep["seeds"] == [0, 1, 2] and len(rep["statements"]) == len(stats["paper_comparison"]) == 14
    assert all(s["replicates"] == 3 and 0 <= s["interval"][0] <= s["share"] <= s["interval"][1] <= 1 for s in rep["statements"])
    # the first replicate is the study itself: a statement it meets is counted at least once
    for main, s in zip(stats["paper_comparison"], rep["statements"], strict=True):
        assert s["measure"] == main["measure"] and s["agrees"] >= int(main["agrees"])
    assert (tmp_path / "s" / "replicates" / "seed_2" / "trials.csv").exists()
    assert "agrees in 3 replicates" in (tmp_path / "s" / "report.html").read_text()
    assert "over 3 replicates" in r.stdout


@pytest.mark.slow
def test_power_command_writes_its_table_and_resumes(tmp_path):
    args = ("power", "--subjects", "3,4", "--replicates", "2", "--trials", "1", "--population", "textbook", "--out", "p")
    r = _dsguide(*args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "p" / "power.json").read_text())
    rows = summary["power"][POWER_PAIR]
    assert [x["subjects"] for x in rows] == [3, 4] and all(x["replicates"] == 2 for x in rows)
    assert (tmp_path / "p" / "power.png").stat().st_size > 0
    assert "resumed" not in r.stdout
    before = (tmp_path / "p" / "power.csv").read_text()
    again = _dsguide(*args, "--resume", cwd=tmp_path)  # every study is complete: the same table
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "p" / "power.csv").read_text() == before
    assert "4 of 4 studies were finished" in again.stdout  # a resume says what it kept
    refused = _dsguide(*args, cwd=tmp_path)  # without --resume, earlier studies are not silently reused
    assert refused.returncode != 0 and "pass --resume" in refused.stderr
    assert (tmp_path / "p" / "power.csv").read_text() == before
    more = _dsguide(*args[:2], "3,5", *args[3:], "--resume", cwd=tmp_path)  # another count: only its studies run
    assert more.returncode == 0, more.stderr
    assert "2 of 4 studies were finished" in more.stdout
    assert [x["subjects"] for x in json.loads((tmp_path / "p" / "power.json").read_text())["power"][POWER_PAIR]] == [3, 5]


@pytest.mark.parametrize("bad", ["1,6", "2", "six", ""])
def test_power_refuses_participant_counts_that_make_no_study(tmp_path, bad):
    """Two participants run but cannot be tested (the statistics need 3): refused, not an empty table."""
    r = _dsguide("power", "--subjects", bad, "--out", "p", cwd=tmp_path)
    assert r.returncode == 2 and "participant counts of at least 3" in r.stderr
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("command", [("power", "--replicates", "1"), ("calibrate", "logs", "--budget", "1")])
def test_counts_below_two_are_refused_as_arguments(tmp_path, command):
    r = _dsguide(*command, "--out", "p", cwd=tmp_path)
    assert r.returncode == 2 and f"argument {command[-2]}: must be at least 2, got 1" in r.stderr, r.stderr


@pytest.mark.parametrize("command", [("study", "--population", "nonexistent"), ("power", "--population", "nonexistent"),
                                     ("calibrate", "no-such-folder")])  # fmt: skip
def test_a_refused_command_leaves_no_empty_output_folder(tmp_path, command):
    r = _dsguide(*command, "--out", "out", cwd=tmp_path)
    assert r.returncode == 2 and "error:" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()
    (tmp_path / "kept").mkdir()  # a folder that was there before is the user's: it stays
    r = _dsguide(*command, "--out", "kept", cwd=tmp_path)
    assert r.returncode == 2 and (tmp_path / "kept").is_dir()


def test_the_power_figure_draws_its_headline_above_the_other_statements():
    from dsguide.study.figures import plot_power

    rows = lambda p: [{"subjects": n, "power": p, "interval": [0.0, 1.0]} for n in (6, 12)]  # noqa: E731
    fig = plot_power({"time: FR vs VS": rows(0.5), POWER_PAIR: rows(0.5), "jerk: FR vs OL": rows(0.5)}, POWER_PAIR)
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")}
    assert lines[POWER_PAIR].get_zorder() > max(ln.get_zorder() for k, ln in lines.items() if k != POWER_PAIR)


@pytest.mark.slow
def test_a_power_resume_counts_the_trials_of_an_unfinished_study(tmp_path):
    from dsguide.study.protocol import Population, run_study

    folder = tmp_path / "p" / "n3" / "seed_0"
    folder.mkdir(parents=True)
    run_study(folder, subjects=3, trials=1, seed=0, population=Population.resolve("textbook"), max_trials=5)  # interrupted
    r = _dsguide("power", "--subjects", "3", "--replicates", "2", "--trials", "1", "--population", "textbook", "--out", "p",
                 "--resume", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "0 of 2 studies were finished in p and kept, and 5 trials of unfinished ones" in r.stdout, r.stdout
