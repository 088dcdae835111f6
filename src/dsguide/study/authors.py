"""The authors' own user study, read from a checkout of their public repository.

Xue, Michel & Lee recorded 10 participants x 4 conditions x 3 trials and published them (with their
analysis script) in ``github.com/xhtsansiro/A_Dynamical-System-Approach-to-Shared-Control``, folder
``Data_Analysis/01_Implementation``: per trial ``user_study/NN/<name>_<condition>_<k>_robot_real.txt``
(the robot end-effector, 500 Hz, columns x y z; the task plane is y-z) and ``..._robot_desired.txt``
(the master mapped to the robot, the robot's command), the success flags in ``analyze_userstudy.m``
(``exp.detailed``) and the execution times of the successful trials in ``user_study/exe_time.txt``
(one row per condition, three columns per participant).

:func:`recorded_trials` reads them as they are (a corrupt sample, |x| of 10 m or more, is dropped;
one execution time filed under a failed trial of a participant's condition that has a successful
trial without one is moved to it); :func:`trials_table` scores them as dsguide scores a trial: the
robot jerk of :func:`~dsguide.teleop.metrics.trial_metrics` (from the motion onset; the first 80 % of
a failed trial) and, beside it, the authors' script's (from the first sample). dsguide ships that
table (``data/real_study/trials.csv``); ``examples/real_study_table.py`` rebuilds it from a checkout.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..filtering import zero_phase_lowpass
from ..teleop.metrics import MIN_JERK_SAMPLES, jerk_rms, jerk_span
from ..teleop.trial import TrialLog

__all__ = ["FOLDERS", "PLANE_X", "RATE", "SHIPPED_RATE", "SHIPPED_SMOOTHING", "RecordedTrial", "recorded_trials", "shipped_log",
           "study_folder", "trials_table"]  # fmt: skip

FOLDERS = (("FR", "no_controller"), ("OL", "impedance"), ("FL", "flow"), ("VS", "vsds"))
"""dsguide's condition labels and the authors' file-name parts, in the order of their tables."""
RATE = 500.0
"""The recordings' rate [Hz] (the authors' control loop)."""
TRIALS = 3
"""Trials per participant and condition."""
PLANE_X = -0.419664
"""The x [m] at which the authors' loop holds the robot's command (``Shared_control.cpp``): the task plane."""
CORRUPT_M = 10.0
"""A sample with a coordinate this large [m] is corrupt (one of the authors' rows holds 1e243 m)."""


@dataclass(frozen=True)
class RecordedTrial:
    """One real trial: ``subject`` (``P01`` ... in the authors' order), ``condition``, ``trial`` (1-3), the
    authors' ``success`` flag and execution time ``time_s`` (NaN for a failed trial), ``t`` [s] and the
    robot's ``robot`` and commanded ``command`` positions in the task plane (y, z) [m], shape (T, 2), and the
    robot's coordinate across the plane ``robot_x`` [m], shape (T,) (its command holds it at :data:`PLANE_X`)."""

    subject: str
    condition: str
    trial: int
    success: bool
    time_s: float
    t: np.ndarray
    robot: np.ndarray
    command: np.ndarray
    robot_x: np.ndarray


def study_folder(root) -> Path:
    """``Data_Analysis/01_Implementation`` of a checkout, checked."""
    folder = Path(root) / "Data_Analysis" / "01_Implementation"
    if not (folder / "analyze_userstudy.m").is_file():
        raise UserError(f"{root}: not a checkout of the authors' repository (no {folder / 'analyze_userstudy.m'})")
    return folder


def _flags(script: str, where: Path) -> tuple[list[str], np.ndarray]:
    """The participants' names and the success flags ``(subject, condition, trial)`` of the analysis script."""
    names = re.search(r"exp\.name = \{(.*?)\};", script, re.S)
    if names is None:
        raise UserError(f"{where}: no 'exp.name = {{...}};' (the participants) found")
    subjects = re.findall(r"'(\w+)'", names.group(1))
    flags = np.full((len(subjects), len(FOLDERS), TRIALS), -1, dtype=int)
    for k, rows in re.findall(r"exp\.detailed\(:,:,(\d)\) = \[(.*?)\];", script, re.S):
        table = [[int(v) for v in r.split(",")] for r in rows.split(";")]
        if int(k) > TRIALS or np.shape(table) != flags.shape[:2]:
            raise UserError(f"{where}: exp.detailed(:,:,{k}) is {np.shape(table)}, expected {flags.shape[:2]}")
        flags[:, :, int(k) - 1] = table
    if (flags < 0).any() or (flags > 1).any():
        raise UserError(f"{where}: exp.detailed must give a 0/1 flag for every participant, condition and trial")
    return subjects, flags


def _times(path: Path, flags: np.ndarray) -> np.ndarray:
    """Execution times ``(subject, condition, trial)`` [s], NaN where a trial failed."""
    try:
        raw = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: {e}") from None
    n = flags.shape[0]
    if raw.shape != (len(FOLDERS), n * TRIALS):
        raise UserError(f"{path}: {raw.shape[0]} x {raw.shape[1]} times, expected {len(FOLDERS)} x {n * TRIALS}")
    times = raw.T.reshape(n, TRIALS, len(FOLDERS)).transpose(0, 2, 1).copy()
    for i, j in zip(*np.nonzero(((times > 0) != (flags == 1)).any(axis=2)), strict=True):
        misfiled = np.flatnonzero((times[i, j] > 0) & (flags[i, j] == 0))
        missing = np.flatnonzero((times[i, j] <= 0) & (flags[i, j] == 1))
        if len(misfiled) == len(missing) == 1:  # filed under the wrong trial: moved to the one that reached the goal
            times[i, j, missing[0]], times[i, j, misfiled[0]] = times[i, j, misfiled[0]], 0.0
    return np.where(flags == 1, np.where(times > 0, times, math.nan), math.nan)


def recorded_trials(root) -> Iterator[RecordedTrial]:
    """Every trial of the authors' study in a checkout ``root``, participant by participant, in the order of
    :data:`FOLDERS`.

    Raises
    ------
    UserError
        If ``root`` is not a checkout, or a table or recording is missing or malformed (the error names the file).
    """
    folder = study_folder(root)
    script = folder / "analyze_userstudy.m"
    subjects, flags = _flags(script.read_text(errors="replace"), script)
    times = _times(folder / "user_study" / "exe_time.txt", flags)
    for i, name in enumerate(subjects):
        for j, (label, part) in enumerate(FOLDERS):
            for k in range(TRIALS):
                base = folder / "user_study" / f"{i + 1:02d}" / f"{name}_{part}_{k + 1}_"
                xr, xd = (_recording(Path(f"{base}{what}.txt")) for what in ("robot_real", "robot_desired"))
                rows = min(len(xr), len(xd))
                xr, xd = xr[:rows], xd[:rows]
                sane = np.all(np.abs(xr) < CORRUPT_M, axis=1) & np.all(np.abs(xd) < CORRUPT_M, axis=1)
                t = np.arange(rows)[sane] / RATE
                yield RecordedTrial(f"P{i + 1:02d}", label, k + 1, bool(flags[i, j, k]), float(times[i, j, k]), t,
                                    xr[sane, 1:], xd[sane, 1:], xr[sane, 0])  # fmt: skip


def _recording(path: Path) -> np.ndarray:
    """The columns x, y, z of one recording (the task plane is y-z)."""
    try:
        data = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: {e}") from None
    if data.shape[1] < 3 or len(data) < MIN_JERK_SAMPLES:
        raise UserError(f"{path}: {data.shape[0]} x {data.shape[1]} values; expected rows of x y z, at least {MIN_JERK_SAMPLES}")
    return data[:, :3]


SHIPPED_RATE = 100.0
"""The rate [Hz] of the shipped free-mode logs (``data/real_study_free``) and of :func:`shipped_log`."""
SHIPPED_SMOOTHING = (20.0, 2)
"""Cut-off [Hz] and order of the zero-phase Butterworth low-pass applied before decimating to :data:`SHIPPED_RATE`
(the authors' robot state arrived only every 2-3 ticks: held samples)."""


def shipped_log(trial: RecordedTrial, beta: float) -> tuple[TrialLog, np.ndarray]:
    """A recorded trial as the shipped free-mode logs are converted: every signal smoothed
    (:data:`SHIPPED_SMOOTHING`) and every 5th sample kept, counted back from the last; the log's master is the
    command mapped back by the scaling ``beta`` (eq. 6, from the first sample). Returns the log (at
    :data:`SHIPPED_RATE`) and the robot's x across the task plane at the same samples."""
    n, step = len(trial.t), round(RATE / SHIPPED_RATE)
    cutoff, order = SHIPPED_SMOOTHING
    xr, xd, x = (
        zero_phase_lowpass(v, RATE, cutoff, order)[n - 1 :: -step][::-1] for v in (trial.robot, trial.command, trial.robot_x)
    )
    log = TrialLog.empty(2, len(xr))
    log.t, log.xr, log.xm = np.arange(len(xr)) / SHIPPED_RATE, xr, (xd - xd[0]) * beta
    return log, x


def trials_table(trials) -> list[dict]:
    """Rows of dsguide's trials table for :class:`RecordedTrial`\\ s: ``subject, condition, trial, success,
    time_s`` (the authors'), ``jerk`` (dsguide's robot jerk: from the motion onset, a failed trial's first
    80 %) and ``jerk_from_start`` (the authors' script's: from the first sample)."""
    rows = []
    for tr in trials:
        i0, end = jerk_span(tr.robot, tr.success)
        rows.append({"subject": tr.subject, "condition": tr.condition, "trial": tr.trial, "success": int(tr.success),
                     "time_s": tr.time_s, "jerk": jerk_rms(tr.t[i0:end], tr.robot[i0:end])[0],
                     "jerk_from_start": jerk_rms(tr.t[:end], tr.robot[:end])[0]})  # fmt: skip
    return rows
