"""Reading the authors' user study from a checkout of their repository (a small stand-in made here)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsguide.errors import UserError
from dsguide.study.authors import FOLDERS, RATE, recorded_trials, trials_table
from dsguide.teleop.metrics import jerk_rms

NAMES = ("Ann", "Bob")
FLAGS = np.array([[[0, 0, 1], [1, 1, 1], [1, 0, 1], [1, 1, 1]], [[1, 1, 0], [0, 1, 1], [1, 1, 1], [1, 1, 1]]])


def _path(T: int, seconds_at_rest: float = 0.5) -> np.ndarray:
    """A minimum-jerk reach of 0.3 m in y-z after a rest, as x y z rows at 500 Hz."""
    t = np.arange(T) / RATE
    s = np.clip((t - seconds_at_rest) / (t[-1] - seconds_at_rest), 0, 1)
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    return np.column_stack([np.full(T, -0.42), 0.3 * p, 0.15 - 0.1 * p])


def _checkout(root, *, misfile: bool = True, corrupt: bool = True):
    study = root / "Data_Analysis" / "01_Implementation"
    (study / "user_study").mkdir(parents=True)
    table = ["; ".join(", ".join(str(v) for v in FLAGS[i, :, k]) for i in range(2)) for k in range(3)]
    details = "\n".join(f"exp.detailed(:,:,{k + 1}) = [{rows}];" for k, rows in enumerate(table))
    (study / "analyze_userstudy.m").write_text(f"exp.name = {{'{NAMES[0]}', '{NAMES[1]}'}};\n{details}\n")
    times = np.where(FLAGS == 1, 10.0 + np.arange(24).reshape(2, 4, 3), 0.0)  # subject, condition, trial
    if misfile:  # Ann's free-mode time filed under her failed first trial (as one of the authors' is)
        times[0, 0, 0], times[0, 0, 2] = times[0, 0, 2], 0.0
    rows = times.transpose(1, 0, 2).reshape(4, 6)  # one row per condition, three columns per participant
    np.savetxt(study / "user_study" / "exe_time.txt", rows)
    for i, name in enumerate(NAMES):
        folder = study / "user_study" / f"{i + 1:02d}"
        folder.mkdir()
        for _, part in FOLDERS:
            for k in range(3):
                x = _path(3000 + 100 * k)
                np.savetxt(folder / f"{name}_{part}_{k + 1}_robot_real.txt", x)
                command = x.copy()
                if corrupt and (i, part, k) == (1, "flow", 0):
                    command[1000] = 1e243
                np.savetxt(folder / f"{name}_{part}_{k + 1}_robot_desired.txt", command)
    return root


def test_every_trial_is_read_with_its_flag_and_time(tmp_path):
    trials = list(recorded_trials(_checkout(tmp_path)))
    assert len(trials) == 2 * 4 * 3
    first = [(t.subject, t.condition, t.trial) for t in trials[:4]]
    assert first == [("P01", "FR", 1), ("P01", "FR", 2), ("P01", "FR", 3), ("P01", "OL", 1)]
    for t in trials:
        i, j, k = int(t.subject[1:]) - 1, [c for c, _ in FOLDERS].index(t.condition), t.trial - 1
        assert t.success == bool(FLAGS[i, j, k])
        assert math.isnan(t.time_s) if not t.success else t.time_s == 10.0 + 12 * i + 3 * j + k  # the misfiled one moved
        assert t.robot.shape == t.command.shape == (len(t.t), 2) and np.all(t.robot_x == -0.42)
    bob_flow = next(t for t in trials if (t.subject, t.condition, t.trial) == ("P02", "FL", 1))
    assert len(bob_flow.t) == 2999 and np.all(np.abs(bob_flow.command) < 10)  # the corrupt sample dropped, in both
    assert bob_flow.t[1000] == pytest.approx(1001 / RATE, rel=1e-12, abs=0.0)  # and its time is kept


def test_the_table_scores_the_jerk_from_the_onset_and_a_failed_trials_first_80_percent(tmp_path):
    trials = list(recorded_trials(_checkout(tmp_path, corrupt=False)))
    rows = trials_table(trials)
    ann = rows[0]  # failed: the first 80 % of 3000 samples

    def onset(x):  # the first sample 2 mm from the start, by hand
        return int(np.flatnonzero(np.linalg.norm(x - x[0], axis=1) > 0.002)[0])

    t, x = trials[0].t, trials[0].robot
    assert ann["success"] == 0 and ann["jerk"] == jerk_rms(t[onset(x) : 2400], x[onset(x) : 2400])[0]
    assert ann["jerk_from_start"] == jerk_rms(t[:2400], x[:2400])[0]
    ok, t, x = rows[2], trials[2].t, trials[2].robot  # successful: to the end (3200 samples)
    assert ok["success"] == 1 and ok["jerk"] == jerk_rms(t[onset(x) :], x[onset(x) :])[0]


def test_a_missing_or_malformed_file_is_named(tmp_path):
    with pytest.raises(UserError, match="not a checkout"):
        list(recorded_trials(tmp_path))
    root = _checkout(tmp_path / "a")
    missing = root / "Data_Analysis" / "01_Implementation" / "user_study" / "02" / "Bob_vsds_3_robot_real.txt"
    missing.unlink()
    with pytest.raises(UserError, match=r"Bob_vsds_3_robot_real\.txt"):
        list(recorded_trials(root))
    root = _checkout(tmp_path / "b")
    (root / "Data_Analysis" / "01_Implementation" / "user_study" / "exe_time.txt").write_text("1 2 3\n")
    with pytest.raises(UserError, match=r"exe_time.txt: 1 x 3 times, expected 4 x 6"):
        list(recorded_trials(root))
    root = _checkout(tmp_path / "c")
    script = root / "Data_Analysis" / "01_Implementation" / "analyze_userstudy.m"
    script.write_text("\n".join(line for line in script.read_text().splitlines() if "(:,:,3)" not in line))
    with pytest.raises(UserError, match="0/1 flag for every participant"):
        list(recorded_trials(root))
