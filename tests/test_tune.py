"""``dsguide tune``: an Optuna search over the sweep's objective, resumable from its journal (issue 22)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dsguide.cli import main
from dsguide.errors import UserError

optuna = pytest.importorskip("optuna", reason="dsguide tune needs optuna (the tune extra; the test extra has it)")

from dsguide.study.tune import TuneConfig, paired_difference, run_tune  # noqa: E402

SMALL = {
    "sweep": {"name": "small", "subjects": 2, "trials": 1, "conditions": ["VS"], "population": "calibrated"},
    "search": {"k_perp": [600.0, 2400.0], "tunnel_threshold": [0.05, 0.6]},
    "tune": {"holdout_subjects": 2, "log": ["k_perp"]},
}


def rows(subject_values: dict) -> list[dict]:
    return [{"subject": s, "success": v} for s, vs in subject_values.items() for v in vs]


def test_paired_difference_reference_values_and_invariants():
    # reference: per-subject means 1.0, 0.5, 0.0 against 0.5, 0.5, 0.5 -> differences +0.5, 0, -0.5, mean 0
    a = rows({1: [1, 1], 2: [1, 0], 3: [0, 0]})
    b = rows({1: [1, 0], 2: [0, 1], 3: [1, 0]})
    d = paired_difference(a, b, "success", seed=0)
    assert d["mean"] == 0.0 and d["subjects"] == 3
    assert -0.5 <= d["low"] <= 0.0 <= d["high"] <= 0.5  # a bootstrap mean lies within the observed differences
    # invariants over seeded random tables: a table against itself differs by exactly nothing; the interval
    # holds the mean; swapping the two negates everything
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rows({s: rng.integers(0, 2, 3).tolist() for s in range(1, 9)})
        y = rows({s: rng.integers(0, 2, 3).tolist() for s in range(1, 9)})
        assert paired_difference(x, x, "success", 1) == {"mean": 0.0, "low": 0.0, "high": 0.0, "subjects": 8}
        xy, yx = paired_difference(x, y, "success", 1), paired_difference(y, x, "success", 1)
        assert xy["low"] <= xy["mean"] <= xy["high"]
        assert xy["mean"] == pytest.approx(-yx["mean"], abs=1e-12)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"search": {}}, r"needs a \[search\] table"),
        ({"search": {"k_perp": [2400.0, 600.0]}}, "low < high"),
        ({"search": {"k_prep": [600.0, 2400.0]}}, "did you mean 'k_perp'"),
        ({"search": {"k_perp": [600.0, 90000.0]}}, "field 'search.k_perp'"),
        ({"tune": {"objective": "speed"}}, "tune.objective"),
        ({"tune": {"log": ["beta"]}}, "is not searched"),
        ({"tune": {"holdout": 3}}, "did you mean 'holdout_subjects'"),
    ],
)
def test_bad_tune_files_name_the_field(change, message):
    with pytest.raises(UserError, match=message):
        TuneConfig.from_dict({**SMALL, **change}, "t.toml")


@pytest.mark.slow
def test_a_tune_continues_from_its_journal_and_reruns_a_cut_off_candidate(tmp_path):
    config = TuneConfig.from_dict(SMALL, "t.toml")
    first = run_tune(config, tmp_path, n_trials=3)
    assert [t["number"] for t in first.trials] == [0, 1, 2]
    # a candidate cut off by an interruption: asked, never told (the journal holds it as running)
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    study = optuna.load_study(study_name="small", storage=JournalStorage(JournalFileBackend(str(tmp_path / "tune.journal"))))
    cut = study.ask({"k_perp": optuna.distributions.FloatDistribution(600.0, 2400.0, log=True),
                     "tunnel_threshold": optuna.distributions.FloatDistribution(0.05, 0.6)})  # fmt: skip
    again = run_tune(config, tmp_path, n_trials=5)
    done = {t["number"]: t for t in again.trials}
    for t in first.trials:  # the finished candidates are kept as they were, not run again
        assert done[t["number"]] == t
    assert len(again.trials) == 5 and cut.number not in done
    assert any(t["k_perp"] == cut.params["k_perp"] for t in again.trials if t["number"] > cut.number), "not rerun"
    # a continued tune draws new candidates, not its first ones again (its sampler is seeded by the history too)
    first_points = {(t["k_perp"], t["tunnel_threshold"]) for t in first.trials}
    later = [
        (t["k_perp"], t["tunnel_threshold"])
        for t in again.trials
        if t["number"] > cut.number and t["k_perp"] != cut.params["k_perp"]
    ]
    assert later and not first_points & set(later), "a continued tune repeated earlier candidates"
    assert again.resumed == 3
    # the held-out comparison: best and default on the same new people; a resume with other settings is refused
    assert again.comparison["subjects"] == 2 and again.comparison["seed"] != config.sweep.seed
    other = TuneConfig.from_dict({**SMALL, "tune": {"holdout_subjects": 3}}, "t.toml")
    with pytest.raises(UserError, match=r"changed: .*holdout_subjects"):
        run_tune(other, tmp_path, n_trials=6)


@pytest.mark.slow
def test_tune_command_writes_table_best_and_figure(tmp_path, capsys):
    cfg = tmp_path / "t.toml"
    cfg.write_text(
        '[sweep]\nname = "t"\nsubjects = 2\ntrials = 1\nconditions = ["VS"]\n'
        "[search]\nk_perp = [600, 2400]\ntunnel_threshold = [0.05, 0.6]\n[tune]\nholdout_subjects = 2\n"
    )
    out = tmp_path / "out"
    assert main(["tune", str(cfg), "sweep.seed=5", "--trials", "2", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "held out" in printed and "95 % paired bootstrap" in printed
    for name in ("tune.csv", "best.json", "tune.png", "tune.journal", "tune.json"):
        assert (out / name).exists(), name
    best = json.loads((out / "best.json").read_text())
    assert set(best["best"]["params"]) == {"k_perp", "tunnel_threshold"} and 0.0 <= best["held_out"]["best"] <= 1.0
    assert json.loads((out / "tune.json").read_text())["seed"] == 5
