"""The paper's user-study protocol with simulated participants (section 3.4).

Each participant is a :class:`~dsguide.teleop.operators.Novice` whose parameters are drawn
from a documented population (:class:`Population`, seeded per subject). Per participant:
one familiarisation trial per condition, then ``trials`` trials per condition, the
conditions in a per-subject random order. As in the paper the VSDS tunnel is disabled and
VS and OL share the constant stiffness (250 N/m along, 1800 N/m across).

Trials are independent and seeded by ``(seed, subject, condition, trial)``, so the results
do not depend on the order in which they run or on ``jobs``. Each finished trial is
appended to ``trials.csv`` at once; ``resume`` reads what is there and runs only what is
missing; at the end the file is rewritten in a canonical order, so an interrupted and
resumed study gives the same file as an uninterrupted one.
"""

from __future__ import annotations

import csv
import math
import os
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ..teleop.operators import NOVICE_CORNER_CUT, NOVICE_PLAN_ERROR, HandParameters, Novice
from .tables import CONDITIONS

__all__ = ["TRIAL_COLUMNS", "Population", "TrialSpec", "build_controller", "run_study", "schedule"]

TRIAL_COLUMNS = (
    "subject",
    "condition",
    "trial",
    "kind",
    "order",
    "seed",
    "success",
    "outcome",
    "time_s",
    "jerk",
    "log_dimensionless_jerk",
    "effort",
    "opposition",
)
"""Columns of ``trials.csv`` (the tidy format of :mod:`dsguide.study.tables`, plus provenance)."""


@dataclass
class Population:
    """Between-subject variation of the simulated novices: each parameter ``~ mean * LogNormal(0, cv)``.

    The means are the :class:`~dsguide.teleop.operators.Novice` defaults (sources in
    :mod:`dsguide.teleop.operators`); the coefficients of variation are dsguide's choice,
    of the order reported between individuals for arm impedance (~30 %) and movement
    speed and reaction time (~20 %). ``yield_`` is clipped to [0, 1].
    """

    stiffness: tuple[float, float] = (HandParameters.stiffness, 0.3)
    damping: tuple[float, float] = (HandParameters.damping, 0.3)
    speed: tuple[float, float] = (HandParameters.speed, 0.2)
    delay: tuple[float, float] = (HandParameters.delay, 0.2)
    noise: tuple[float, float] = (HandParameters.noise, 0.3)
    yield_: tuple[float, float] = (HandParameters.yield_, 0.3)
    plan_error: tuple[float, float] = (NOVICE_PLAN_ERROR, 0.3)
    corner_cut: tuple[float, float] = (NOVICE_CORNER_CUT, 0.2)

    @classmethod
    def load(cls, path) -> Population:
        """Read ``[population]`` entries ``name = {mean = ..., cv = ...}`` from a TOML file."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{path}: cannot read the operators file ({exc})") from exc
        table = data.get("population")
        if not isinstance(table, dict):
            raise ValueError(f"{path}: needs a [population] table")
        names = {f.name for f in fields(cls)}
        kwargs = {}
        for k, v in table.items():
            if k not in names:
                raise ValueError(f"{path}: field 'population.{k}': unknown parameter; expected one of {sorted(names)}")
            if not (
                isinstance(v, dict) and {"mean", "cv"} <= set(v) and all(isinstance(v[x], (int, float)) for x in ("mean", "cv"))
            ):
                raise ValueError(f"{path}: field 'population.{k}': must be {{mean = <number>, cv = <number>}}")
            if v["mean"] < 0 or v["cv"] < 0:
                raise ValueError(f"{path}: field 'population.{k}': mean and cv must be non-negative")
            kwargs[k] = (float(v["mean"]), float(v["cv"]))
        return cls(**kwargs)

    def draw(self, rng: np.random.Generator) -> dict:
        """One participant's parameters."""
        out = {}
        for f in fields(self):
            mean, cv = getattr(self, f.name)
            sigma = math.sqrt(math.log(1 + cv * cv))
            out[f.name] = mean * float(rng.lognormal(-0.5 * sigma * sigma, sigma)) if cv > 0 else mean
        out["yield_"] = min(max(out["yield_"], 0.0), 1.0)
        return out

    def operator(self, params: dict) -> Novice:
        hand = HandParameters(**{k: params[k] for k in ("stiffness", "damping", "speed", "delay", "noise", "yield_")})
        return Novice(hand, plan_error=params["plan_error"], corner_cut=min(params["corner_cut"], 0.95))


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the protocol."""

    subject: int
    condition: str
    trial: int  # 0 = familiarisation, 1..trials = main
    kind: str
    order: int  # position in the subject's session
    seed: int

    @property
    def key(self) -> tuple:
        return (str(self.subject), self.condition, str(self.trial))


def schedule(subjects: int, trials: int, seed: int, conditions=CONDITIONS) -> list[TrialSpec]:
    """The protocol: per subject one familiarisation trial per condition, then ``trials`` per condition.

    The conditions are in a random order per subject (the same order for the
    familiarisation and the main block), drawn from ``seed``.
    """
    if subjects < 1 or trials < 1:
        raise ValueError("a study needs at least 1 subject and 1 trial per condition")
    out = []
    for s in range(1, subjects + 1):
        rng = np.random.default_rng([seed, s, 0])
        order = [conditions[i] for i in rng.permutation(len(conditions))]
        k = 0
        for kind, numbers in (("familiarisation", [0]), ("main", range(1, trials + 1))):
            for c in order:
                for t in numbers:
                    trial_seed = int(np.random.SeedSequence([seed, s, conditions.index(c), t]).generate_state(1)[0])
                    out.append(TrialSpec(s, c, t, kind, k, trial_seed))
                    k += 1
    return out


# ---------------------------------------------------------------- workers
_WORKER: dict = {}


def build_controller(condition: str, model, scene, start):
    """The controller of a study condition (SPEC 10; tunnel off and constant stiffness for VS)."""
    from ..control import VSDS, ConstantStiffness, FlowController, FreeMode, ImpedanceController, WorkspaceMapping

    mapping = WorkspaceMapping(scene.beta, start, np.zeros(scene.dim))
    if condition == "VS":
        return VSDS(model, start, mapping, tunnel=False, stiffness=ConstantStiffness())
    if condition == "FL":
        return FlowController(model, mapping)
    if condition == "OL":
        return ImpedanceController(model, start, mapping, rate=scene.device["rate"])
    if condition == "FR":
        return FreeMode(scene.dim)
    raise ValueError(f"unknown condition {condition!r}; expected one of {list(CONDITIONS)}")


def _init_worker(scene_path, population: Population, seed: int) -> None:
    from ..teleop.scene import Scene, default_scene
    from ..workflow import expert_demonstration, learn

    scene = Scene.load(scene_path) if scene_path else default_scene()
    demos = [expert_demonstration(scene)] if scene_path else None
    model = learn(demos, attractor=scene.goal).model
    _WORKER.update(scene=scene, model=model, population=population, seed=seed, controllers={})


def _run_one(spec: TrialSpec) -> dict:
    from ..teleop.metrics import trial_metrics
    from ..teleop.trial import run_trial

    w = _WORKER
    scene = w["scene"]
    start = scene.starts["default"]
    ctrl = w["controllers"].get(spec.condition)
    if ctrl is None:
        ctrl = w["controllers"][spec.condition] = build_controller(spec.condition, w["model"], scene, start)
    params = w["population"].draw(np.random.default_rng([w["seed"], spec.subject, 1]))
    result = run_trial(scene, ctrl, w["population"].operator(params), start=start, seed=spec.seed, record=False)
    m = trial_metrics(result.log)
    return {
        "subject": spec.subject,
        "condition": spec.condition,
        "trial": spec.trial,
        "kind": spec.kind,
        "order": spec.order,
        "seed": spec.seed,
        "success": int(m["success"]),
        "outcome": result.outcome,
        **{k: m[k] for k in ("time_s", "jerk", "log_dimensionless_jerk", "effort", "opposition")},
    }


def _format(row: dict) -> list[str]:
    out = []
    for c in TRIAL_COLUMNS:
        v = row[c]
        out.append("" if isinstance(v, float) and not math.isfinite(v) else (repr(v) if isinstance(v, float) else str(v)))
    return out


def _read_done(path: Path) -> dict:
    """Rows already in ``trials.csv`` (a torn last line from an interruption is dropped)."""
    if not path.exists():
        return {}
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.reader([ln for ln in lines if ln.strip()]))
    if not rows:
        return {}
    if tuple(rows[0]) != TRIAL_COLUMNS:
        raise ValueError(f"{path}: not a dsguide study file (header {rows[0]}); use another --out or remove it")
    return {(r[0], r[1], r[2]): r for r in rows[1:] if len(r) == len(TRIAL_COLUMNS)}


def run_study(
    out_dir,
    *,
    subjects: int = 12,
    trials: int = 3,
    seed: int = 0,
    scene_path=None,
    population: Population | None = None,
    jobs: int = 1,
    resume: bool = False,
    progress=None,
    max_trials: int | None = None,
) -> Path:
    """Run (or resume) the protocol; returns the path of ``trials.csv``.

    Parameters
    ----------
    out_dir : path
        Output folder; ``trials.csv`` is appended to as trials finish.
    subjects, trials, seed, scene_path, population, jobs
        See ``dsguide study --help``.
    resume : bool
        Keep the trials already in ``trials.csv`` and run only the missing ones. Without
        it an existing file is an error (nothing is overwritten by accident).
    progress : callable, optional
        Called with ``(done, total)`` after each trial.
    max_trials : int, optional
        Stop after this many new trials (used to test interruptions).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "trials.csv"
    population = population or Population()
    plan = schedule(subjects, trials, seed)
    if path.exists() and not resume:
        raise ValueError(f"{path} exists: pass --resume to continue that study, or choose another --out")
    done = _read_done(path) if resume else {}
    todo = [s for s in plan if s.key not in done]
    if max_trials is not None:
        todo = todo[:max_trials]
    with path.open("w", newline="") as fh:  # rewrite the complete rows we keep (drops a torn line)
        w = csv.writer(fh)
        w.writerow(TRIAL_COLUMNS)
        for row in done.values():
            w.writerow(row)
    total, count = len(plan), len(done)
    with path.open("a", newline="") as fh:
        writer = csv.writer(fh)

        def finished(row):
            nonlocal count
            writer.writerow(_format(row))
            fh.flush()
            os.fsync(fh.fileno())
            count += 1
            if progress:
                progress(count, total)

        if jobs <= 1 or len(todo) <= 1:
            _init_worker(scene_path, population, seed)
            for spec in todo:
                finished(_run_one(spec))
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker, initargs=(scene_path, population, seed)) as pool:
                for fut in as_completed([pool.submit(_run_one, s) for s in todo]):
                    finished(fut.result())
    if count == total:
        _canonicalise(path, plan)
    return path


def _canonicalise(path: Path, plan: list[TrialSpec]) -> None:
    rows = _read_done(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRIAL_COLUMNS)
        for spec in plan:
            w.writerow(rows[spec.key])


def eta(start_time: float, done: int, total: int, first: int) -> str:
    """A short progress line: count, rate and remaining time."""
    elapsed = time.perf_counter() - start_time
    new = done - first
    if new <= 0:
        return f"{done}/{total} trials"
    left = (total - done) * elapsed / new
    return f"{done}/{total} trials, {elapsed:.0f} s elapsed, ~{left:.0f} s left"
