"""Study mode of the browser app: the protocol of ``dsguide study`` with a person, written as it goes.

Each participant (a code the experimenter types) gets a subject number in order of arrival and
the counterbalanced schedule :func:`dsguide.study.protocol.iter_schedule` gives that subject for
the study's seed: a familiarisation trial per condition, then the main trials condition by
condition; after each condition's main trials the NASA-TLX (six ratings and the 15 pairwise
comparisons) and the three guidance questions; at the end the preferred condition.

Everything is appended to the tidy tables ``dsguide analyze`` reads, one complete line per write,
flushed and synced to disk before the next step is offered: ``trials.csv`` (the columns of
``dsguide study``, ``subject`` = the participant's code), ``questionnaires.csv``,
``preferences.csv``; ``participants.csv`` maps codes to subject numbers; the trial logs go to
``logs/``. Closing the page or killing the server loses at most the trial in progress; the same
code resumes where the participant stopped (a torn last line, from a kill in mid-write, is
ignored and rewritten).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

from ..study.protocol import TRIAL_COLUMNS, TrialSpec, iter_schedule
from ..study.questionnaires import TLX_PAIRS, TLX_SCALES, score_tlx
from ..study.tables import CONDITIONS

__all__ = ["PARTICIPANT_COLUMNS", "QUESTIONNAIRE_COLUMNS", "StudyRecorder", "StudyStep"]

PARTICIPANT_COLUMNS = ("participant", "subject")
QUESTIONNAIRE_COLUMNS = (
    "subject",
    "condition",
    *TLX_SCALES,
    *(f"pair_{k:02d}" for k in range(1, len(TLX_PAIRS) + 1)),
    "tlx",
    "q1",
    "q2",
    "q3",
)
PREFERENCE_COLUMNS = ("subject", "preferred")


def _read_rows(path: Path) -> list[dict]:
    """The complete rows of a CSV this module wrote (a last line without its newline is dropped)."""
    if not path.exists():
        return []
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # a kill in mid-write: drop the torn line
        path.write_text(text)
    return list(csv.DictReader(io.StringIO(text)))


def _append(path: Path, columns, row: dict) -> None:
    """Append one row (and the header for a new file) in a single write, flushed and synced."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    new = not path.exists() or path.stat().st_size == 0
    if new:
        w.writerow(columns)
    w.writerow(["" if (isinstance(row[c], float) and not math.isfinite(row[c])) else row[c] for c in columns])
    with open(path, "a", encoding="utf-8") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())


@dataclass(frozen=True)
class StudyStep:
    """What the participant does next: a ``trial`` (with its spec), a ``questionnaire`` (after a
    condition), the ``preference`` question, or ``done``."""

    kind: str
    spec: TrialSpec | None = None
    condition: str | None = None
    done: int = 0
    total: int = 0

    def as_dict(self, order: list[str]) -> dict:
        out = {"kind": self.kind, "done": self.done, "total": self.total, "order": order}
        if self.spec is not None:
            out.update(condition=self.spec.condition, trial=self.spec.trial, familiarisation=self.spec.kind == "familiarisation")
        if self.condition is not None:
            out["condition"] = self.condition
        if self.spec is not None or self.condition is not None:
            c = self.spec.condition if self.spec is not None else self.condition
            out["condition_number"] = order.index(c) + 1
        return out


class StudyRecorder:
    """One participant's session: the schedule, where they are in it, and the tables on disk.

    Parameters
    ----------
    folder : Path
        The study's folder (created); the tables and ``logs/`` live there.
    participant : str
        The participant's code (validated by the protocol: letters, digits, ``-``, ``_``).
    trials : int
        Main trials per condition.
    seed : int
        The study's seed (the orders of the conditions).
    """

    def __init__(self, folder: Path, participant: str, *, trials: int, seed: int):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "logs").mkdir(exist_ok=True)
        self.participant, self.trials, self.seed = participant, int(trials), int(seed)
        people = _read_rows(self.folder / "participants.csv")
        known = {r["participant"]: int(r["subject"]) for r in people}
        self.resumed = participant in known
        if participant not in known:
            known[participant] = max(known.values(), default=0) + 1
            _append(
                self.folder / "participants.csv", PARTICIPANT_COLUMNS, {"participant": participant, "subject": known[participant]}
            )
        self.subject = known[participant]
        self.plan = [s for s in iter_schedule(self.subject, self.trials, self.seed) if s.subject == self.subject]
        self.order = [s.condition for s in self.plan if s.kind == "main"][:: self.trials]

    # ------------------------------------------------------------ progress on disk
    def _done_trials(self) -> set[tuple[str, str]]:
        return {(r["condition"], r["trial"]) for r in _read_rows(self.folder / "trials.csv") if r["subject"] == self.participant}

    def _done_questionnaires(self) -> set[str]:
        return {r["condition"] for r in _read_rows(self.folder / "questionnaires.csv") if r["subject"] == self.participant}

    def _preferred(self) -> bool:
        return any(r["subject"] == self.participant for r in _read_rows(self.folder / "preferences.csv"))

    def step(self) -> StudyStep:
        """The next step, from what is on disk (so a restarted server resumes exactly)."""
        trials, quests = self._done_trials(), self._done_questionnaires()
        total = len(self.plan) + len(CONDITIONS) + 1
        done = len(trials) + len(quests) + int(self._preferred())
        for spec in self.plan:
            if spec.kind == "main" and spec.trial == 1 and spec.condition != self.plan[0].condition:
                prev = self.order[self.order.index(spec.condition) - 1]
                if prev not in quests:
                    return StudyStep("questionnaire", condition=prev, done=done, total=total)
            if (spec.condition, str(spec.trial)) not in trials:
                return StudyStep("trial", spec=spec, done=done, total=total)
        if self.order[-1] not in quests:
            return StudyStep("questionnaire", condition=self.order[-1], done=done, total=total)
        if not self._preferred():
            return StudyStep("preference", done=done, total=total)
        return StudyStep("done", done=done, total=total)

    def log_name(self, spec: TrialSpec) -> str:
        return f"{self.participant}_{spec.condition}_{spec.trial}.csv"

    # ------------------------------------------------------------ answers
    def record_trial(self, spec: TrialSpec, metrics: dict, outcome: str) -> None:
        """Append a trial's row (the columns of ``dsguide study``)."""
        row = {
            "subject": self.participant,
            "condition": spec.condition,
            "trial": spec.trial,
            "kind": spec.kind,
            "order": spec.order,
            "seed": spec.seed,
            "success": int(metrics["success"]),
            "outcome": outcome,
            **{k: metrics[k] for k in ("time_s", "jerk", "log_dimensionless_jerk", "effort", "opposition")},
        }
        _append(self.folder / "trials.csv", TRIAL_COLUMNS, row)

    def record_questionnaire(self, condition: str, ratings: dict, pairs: list[str], gq: list[float]) -> float:
        """Append the NASA-TLX and GQ answers of a condition; returns the weighted TLX."""
        tlx = score_tlx(ratings, pairs)
        row = {"subject": self.participant, "condition": condition, **{s: ratings[s] for s in TLX_SCALES}, "tlx": tlx}
        row.update({f"pair_{k:02d}": c for k, c in enumerate(pairs, start=1)})
        row.update({f"q{k}": v for k, v in enumerate(gq, start=1)})
        _append(self.folder / "questionnaires.csv", QUESTIONNAIRE_COLUMNS, row)
        return tlx

    def record_preference(self, preferred: str) -> None:
        _append(self.folder / "preferences.csv", PREFERENCE_COLUMNS, {"subject": self.participant, "preferred": preferred})
