"""Study mode of the browser app: the protocol of ``dsguide study`` with a person, written as it goes.

Each participant (a code the experimenter types; codes are case-insensitive and kept in capitals,
so ``p02`` and ``P02`` are one person) gets a subject number in order of arrival and the
counterbalanced schedule :func:`dsguide.study.protocol.iter_schedule` gives that subject for the
study's seed: a familiarisation trial per condition, then the main trials condition by condition;
after each condition's main trials the NASA-TLX (six ratings and the 15 pairwise comparisons) and,
after a guided condition, the three guidance questions; at the end the preferred condition.

**A study is frozen when it starts.** The first participant fixes the study's model, boxes, seed and
trials per condition (``study.json``, ``model.npz``): every later participant, and a server restarted
on the folder, runs the same model in the same scene, whatever was taught or edited since; every
trial log names the model's digest. ``current.json`` names the participant at the controls, so that
a restarted server resumes them at their exact step.

Everything is appended to the tidy tables ``dsguide analyze`` reads, one complete line per write,
flushed and synced to disk before the next step is offered: ``trials.csv`` (the columns of
``dsguide study``, ``subject`` = the participant's code), ``questionnaires.csv``,
``preferences.csv``; ``participants.csv`` maps codes to subject numbers; the trial logs go to
``logs/``. A trial that did not happen as the protocol says (the hand off the handle, the page
closed, the experimenter voided it) is not a trial: it goes to ``void.csv`` (its log to
``logs/void/``) and the participant does it again. Closing the page or killing the server loses
at most the trial in progress; a torn last line, from a kill in mid-write, is ignored and rewritten.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
import uuid
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .._version import __version__
from ..ds.store import ModelFileError, load_model, model_digest, save_model
from ..errors import UserError
from ..io import atomic_write_json, finite_json
from ..scene import Box, Scene
from ..study.protocol import TRIAL_COLUMNS, TrialSpec, iter_schedule
from ..study.questionnaires import TLX_PAIRS, TLX_SCALES, score_tlx
from ..study.tables import CONDITIONS

__all__ = [
    "PARTICIPANT_COLUMNS",
    "QUESTIONNAIRE_COLUMNS",
    "VOID_COLUMNS",
    "StudyError",
    "StudyRecorder",
    "StudyStep",
    "frozen_study",
]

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
VOID_COLUMNS = ("subject", "condition", "trial", "kind", "reason", "duration_s", "log", "when")
GUIDED = ("VS", "FL", "OL")
"""The conditions after which the guidance questions are asked (free mode has no guidance to judge)."""


class StudyError(UserError):
    """A study folder that does not fit this server (another scene, seed or trial count), or is damaged."""


def normalise_code(code: str) -> str:
    """A participant's code as it is stored: capitals (codes are case-insensitive)."""
    return code.strip().upper()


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


def _scene_key(scene: Scene) -> dict:
    """What a frozen study requires of the server's scene (the boxes are the study's own)."""
    return {"name": scene.name, "goal": scene.goal.tolist(), "starts": {k: v.tolist() for k, v in scene.starts.items()}}


def study_id(folder: Path) -> str | None:
    """The id of the study frozen in ``folder`` (None: none yet). Answers name it: a page's answer for
    another study (another ``--out``) is refused, never written into this one."""
    try:
        info = json.loads((Path(folder) / "study.json").read_text())
    except (OSError, ValueError):
        return None
    return str(info.get("id") or info.get("model", {}).get("digest") or "") or None


def _damaged(info_path: Path, exc: Exception) -> StudyError:
    return StudyError(f"{info_path}: damaged study file ({exc}); move the folder away or serve with another --out")


def _read_info(info_path: Path) -> dict:
    try:
        info = json.loads(info_path.read_text())
        if not isinstance(info, dict):
            raise UserError("not a JSON object")
        return info
    except (OSError, ValueError) as exc:
        raise _damaged(info_path, exc) from None


def _check_info(info: dict, info_path: Path, *, scene: Scene, trials: int, seed: int) -> None:
    try:
        want = (int(info["trials"]), int(info["seed"]), info["scene"])
    except (ValueError, KeyError, TypeError) as exc:
        raise _damaged(info_path, exc) from None
    have = (int(trials), int(seed), json.loads(json.dumps(finite_json(_scene_key(scene)))))  # as the file has it
    if want != have:
        what = [n for n, a, b in zip(("--trials", "--seed", "the scene"), want, have, strict=True) if a != b]
        raise StudyError(
            f"{info_path.parent.parent}: this folder holds a study started with --trials {want[0]} --seed {want[1]} on scene "
            f"{want[2]['name']!r}; this server differs in {', '.join(what)}: serve it with the study's, or use another --out"
        )


def check_study_folder(folder: Path, *, scene: Scene, trials: int, seed: int) -> None:
    """Refuse a server whose ``--trials``, ``--seed`` or scene differ from the study frozen in ``folder``
    (at start, not at the first page): :class:`StudyError` says what to serve it with."""
    info_path = Path(folder) / "study.json"
    if info_path.exists():
        _check_info(_read_info(info_path), info_path, scene=scene, trials=trials, seed=seed)


def frozen_study(folder: Path, *, model, scene: Scene, trials: int, seed: int):
    """The study's frozen model and scene: written by its first participant, read by every later one.

    Returns ``(model, scene, created)``: the model and the scene (the server's, with the study's boxes)
    the study runs, and whether this call froze them. Raises :class:`StudyError` when the folder's study
    was started with another scene, seed or trial count, or its model file is damaged.
    """
    folder = Path(folder)
    info_path, model_path = folder / "study.json", folder / "model.npz"
    if not info_path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        save_model(model_path, model)
        boxes = [{"name": b.name, "kind": b.kind, "min": b.lo.tolist(), "max": b.hi.tolist()} for b in scene.boxes]
        info = {"format": "dsguide-browser-study-1", "id": uuid.uuid4().hex[:12],
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "dsguide": __version__,
                "trials": int(trials), "seed": int(seed), "scene": _scene_key(scene), "boxes": boxes,
                "model": {"file": model_path.name, "digest": model_digest(model), "points": model.n_points}}  # fmt: skip
        atomic_write_json(info_path, info)  # written last: a kill before it leaves no half-frozen study
        return model, scene, True
    info = _read_info(info_path)  # read once: checked, then its boxes and digest used
    _check_info(info, info_path, scene=scene, trials=trials, seed=seed)
    try:
        boxes = [Box(str(b["name"]), str(b["kind"]), np.asarray(b["min"], float), np.asarray(b["max"], float))
                 for b in info["boxes"]]  # fmt: skip
        digest = info["model"]["digest"]
    except (ValueError, KeyError, TypeError) as exc:
        raise _damaged(info_path, exc) from None
    try:
        frozen = load_model(model_path)
    except ModelFileError as exc:
        raise StudyError(str(exc)) from None
    if model_digest(frozen) != digest:
        raise StudyError(
            f"{model_path}: the model is not the one the study froze (digest {model_digest(frozen)}, study.json says {digest})"
        )
    return frozen, replace(scene, boxes=boxes), False


def current_participant(folder: Path) -> str | None:
    """The participant who was at the controls when the server last ran (None: nobody, or unreadable)."""
    try:
        return normalise_code(json.loads((Path(folder) / "current.json").read_text())["participant"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def set_current(folder: Path, participant: str | None) -> None:
    """Name the participant at the controls (None: nobody; the file is removed)."""
    path = Path(folder) / "current.json"
    if participant is None:
        path.unlink(missing_ok=True)
    else:
        atomic_write_json(path, {"participant": participant})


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
            out["label"] = f"condition {out['condition_number']}"  # what the participant sees: no controller's name
            out["guided"] = c in GUIDED  # the guidance questions are asked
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
        self._study_id: str | None = None
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "logs").mkdir(exist_ok=True)
        participant = normalise_code(participant)
        self.participant, self.trials, self.seed = participant, int(trials), int(seed)
        (self.folder / "logs" / "void").mkdir(exist_ok=True)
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
    @property
    def study_id(self) -> str | None:
        """The id of the study frozen in :attr:`folder` (:func:`study_id`), read from disk until it exists, then kept."""
        if self._study_id is None:
            self._study_id = study_id(self.folder)
        return self._study_id

    def _done_trials(self) -> set[tuple[str, str]]:
        return {(r["condition"], r["trial"]) for r in _read_rows(self.folder / "trials.csv") if r["subject"] == self.participant}

    def has_questionnaire(self, condition: str) -> bool:
        return condition in self._done_questionnaires()

    def _done_questionnaires(self) -> set[str]:
        return {r["condition"] for r in _read_rows(self.folder / "questionnaires.csv") if r["subject"] == self.participant}

    def has_preference(self) -> bool:
        return self._preferred()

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

    def begin_trial(self, spec: TrialSpec) -> None:
        """Mark ``spec`` as in progress (``inprogress.json``): a server killed during it voids it on restart."""
        mark = {"participant": self.participant, "condition": spec.condition, "trial": spec.trial, "kind": spec.kind}
        atomic_write_json(self.folder / "inprogress.json", {**mark, "began": time.time()})

    def end_trial(self) -> None:
        (self.folder / "inprogress.json").unlink(missing_ok=True)

    def void_interrupted(self) -> str | None:
        """A trial this participant began that never ended (the server was killed in it): voided, and said."""
        path = self.folder / "inprogress.json"
        try:
            mark = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if normalise_code(str(mark.get("participant", ""))) != self.participant:
            return None
        spec = next((s for s in self.plan if s.condition == mark.get("condition") and s.trial == mark.get("trial")), None)
        if spec is None:
            path.unlink(missing_ok=True)
            return None
        reason = "the server stopped during the trial (killed or crashed)"
        self.record_void(spec, reason, math.nan, "")  # how long it ran before the kill is not known
        path.unlink(missing_ok=True)
        trial = f"{self.participant}'s trial {spec.trial} of {spec.condition}"
        return f"{trial} was interrupted by a server stop: it is void and comes again"

    def record_void(self, spec: TrialSpec, reason: str, duration_s: float, log: str) -> None:
        """Append a voided trial (not a trial of the study: the participant does it again)."""
        row = {"subject": self.participant, "condition": spec.condition, "trial": spec.trial, "kind": spec.kind, "reason": reason,
               "duration_s": round(float(duration_s), 3), "log": log, "when": time.strftime("%Y-%m-%dT%H:%M:%S")}  # fmt: skip
        _append(self.folder / "void.csv", VOID_COLUMNS, row)

    def void_log_name(self, spec: TrialSpec) -> str:
        k = 1
        while (self.folder / "logs" / "void" / f"{self.participant}_{spec.condition}_{spec.trial}_void{k}.csv").exists():
            k += 1
        return f"{self.participant}_{spec.condition}_{spec.trial}_void{k}.csv"

    def record_questionnaire(self, condition: str, ratings: dict, pairs: list[str], gq: list[float] | None) -> float:
        """Append the NASA-TLX and (after a guided condition) GQ answers of a condition; returns the weighted TLX."""
        if (condition in GUIDED) != (gq is not None):
            asked = "are asked" if condition in GUIDED else "are not asked after free mode"
            raise UserError(f"the guidance questions {asked} (condition {condition})")
        tlx = score_tlx(ratings, pairs)
        row = {"subject": self.participant, "condition": condition, **{s: ratings[s] for s in TLX_SCALES}, "tlx": tlx}
        row.update({f"pair_{k:02d}": c for k, c in enumerate(pairs, start=1)})
        row.update({f"q{k}": v for k, v in enumerate(gq or ("", "", ""), start=1)})
        _append(self.folder / "questionnaires.csv", QUESTIONNAIRE_COLUMNS, row)
        return tlx

    def record_preference(self, preferred: str) -> None:
        _append(self.folder / "preferences.csv", PREFERENCE_COLUMNS, {"subject": self.participant, "preferred": preferred})
