"""The paper's user-study protocol with simulated participants (section 3.4).

Each participant is a :class:`~dsguide.teleop.operators.Novice` whose parameters are drawn
from a documented population (:class:`Population`, seeded per subject). Per participant:
one familiarisation trial per condition, then ``trials`` trials per condition, the
conditions in a per-subject random order. As in the paper the VSDS tunnel is disabled and
VS and OL share the constant stiffness (250 N/m along, 1800 N/m across).

Trials are independent and seeded by ``(seed, subject, condition, trial)``, so the results
do not depend on the order in which they run or on ``jobs``. Each finished trial is
appended to ``trials.csv`` at once, in the plan's order; ``resume`` keeps what is there and
runs only what follows, so an interrupted and resumed study gives the same file as an
uninterrupted one. The run's parameters are stored in ``study.json`` and a resume with other
parameters is refused.
"""

from __future__ import annotations

import collections
import csv
import difflib
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import signal
import tomllib
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path

import numpy as np

from .. import __version__
from .._memory import keep_freed_memory
from .._threads import single_blas_thread
from ..control import ConstantStiffness, Tunnel
from ..ds import ModulatedDS
from ..errors import UserError
from ..io import atomic_write_json, check_writable_dir, finite_json, read_json, read_text
from ..learning import learn
from ..native import backend
from ..scene import Scene, default_scene
from ..teleop.conditions import condition_controller
from ..teleop.metrics import trial_metrics
from ..teleop.operators import NOVICE_CORNER_CUT, NOVICE_PLAN_ERROR, HandParameters, Novice
from ..teleop.scenarios import scene_demonstrations
from ..teleop.trial import LaggedFollower, TrialResult, run_trial
from ._cache import ProcessCache
from ._remote import Remote, Shared, resolve, sharing
from .tables import CONDITIONS

__all__ = [
    "CALIBRATED_FILE",
    "PARAMETERS_FILE",
    "STUDY_PROFILE",
    "TRIAL_COLUMNS",
    "Population",
    "StudyContext",
    "TrialSpec",
    "blocks",
    "build_controller",
    "finished_trials",
    "iter_schedule",
    "n_trials",
    "run_study",
    "schedule",
    "study_parameters",
]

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


CALIBRATED_FILE = "population_free_mode.toml"
"""The built-in calibrated population (package data), made by ``dsguide calibrate`` on the real study's free mode."""


POPULATION_RANGES = {
    "stiffness": (1.0, 5000.0),
    "damping": (0.0, 200.0),
    "speed": (0.005, 2.0),
    "delay": (0.0, 1.0),
    "noise": (0.0, 10.0),
    "yield_": (0.0, 1.0),
    "plan_error": (0.0, 0.3),
    "corner_cut": (-1.0, 0.95),
    "start_delay": (0.0, 10.0),
    "pause_rate": (0.0, 5.0),
    "pause_time": (0.01, 10.0),
    "goal_error": (0.0, 0.3),
    "clearance": (0.0, 0.3),
    "robot_lag": (0.0, 5.0),
    "lead": (0.001, 1.0),
    "cocontraction": (0.0, 5.0),
    "cocontraction_time": (0.01, 5.0),
    "stop_dwell": (0.05, math.inf),
    "noise_at_rest": (0.0, 1.0),
    "submovement_time": (0.0, 5.0),
    "carry": (0.0, 1.0),
    "homing_distance": (0.0, 0.5),
    "homing_pace": (0.05, 3.0),
}
"""The plausible range of each population mean (a human arm on a desktop haptic device; beyond it a
file is a typo or a unit error): the limits are generous bounds around the literature values."""
POPULATION_UNITS = {
    "stiffness": "N/m", "damping": "N s/m", "speed": "m/s", "delay": "s", "noise": "N", "yield_": "a fraction",
    "plan_error": "m", "corner_cut": "a fraction; < 0: a wider detour", "start_delay": "s", "pause_rate": "1/s",
    "pause_time": "s", "goal_error": "m", "clearance": "m", "robot_lag": "s; 0: the ideal follower", "lead": "m",
    "cocontraction": "1/N", "cocontraction_time": "s", "stop_dwell": "s; inf: never stops", "noise_at_rest": "a fraction",
    "submovement_time": "s; 0: a steady pace", "carry": "a fraction",
    "homing_distance": "m; 0: no homing phase", "homing_pace": "a share of speed",
}  # fmt: skip
MAX_CV = 2.0
"""The largest coefficient of variation a population may give (a log-normal spread of 200 %)."""


@dataclass
class Population:
    """Between-subject variation of the simulated novices: each parameter ``~ mean * LogNormal(0, cv)``.

    The means are the :class:`~dsguide.teleop.operators.Novice` defaults (sources in
    :mod:`dsguide.teleop.operators`); the coefficients of variation are dsguide's choice,
    of the order reported between individuals for arm impedance (~30 %) and movement
    speed and reaction time (~20 %). ``yield_``, ``noise_at_rest`` and ``carry`` are clipped to [0, 1].
    """

    stiffness: tuple[float, float] = (HandParameters.stiffness, 0.3)
    damping: tuple[float, float] = (HandParameters.damping, 0.3)
    speed: tuple[float, float] = (HandParameters.speed, 0.2)
    delay: tuple[float, float] = (HandParameters.delay, 0.2)
    noise: tuple[float, float] = (HandParameters.noise, 0.3)
    yield_: tuple[float, float] = (HandParameters.yield_, 0.3)
    plan_error: tuple[float, float] = (NOVICE_PLAN_ERROR, 0.3)
    corner_cut: tuple[float, float] = (NOVICE_CORNER_CUT, 0.2)
    # the behaviours of teleop.operators that the textbook novice does not have (off: 0, or inf)
    start_delay: tuple[float, float] = (HandParameters.start_delay, 0.3)
    pause_rate: tuple[float, float] = (HandParameters.pause_rate, 0.3)
    pause_time: tuple[float, float] = (HandParameters.pause_time, 0.3)
    goal_error: tuple[float, float] = (0.0, 0.3)
    cocontraction: tuple[float, float] = (HandParameters.cocontraction, 0.3)
    cocontraction_time: tuple[float, float] = (HandParameters.cocontraction_time, 0.3)
    stop_dwell: tuple[float, float] = (HandParameters.stop_dwell, 0.3)
    noise_at_rest: tuple[float, float] = (HandParameters.noise_at_rest, 0.0)
    submovement_time: tuple[float, float] = (HandParameters.submovement_time, 0.3)
    carry: tuple[float, float] = (HandParameters.carry, 0.0)
    clearance: tuple[float, float] = (0.0, 0.3)
    lead: tuple[float, float] = (HandParameters.lead, 0.0)
    # the setup the people were recorded on: the robot's lag behind its command (0: the ideal follower)
    robot_lag: tuple[float, float] = (0.0, 0.0)
    # the homing phase (last: a population without it draws the same numbers as before it existed)
    homing_distance: tuple[float, float] = (HandParameters.homing_distance, 0.3)
    homing_pace: tuple[float, float] = (HandParameters.homing_pace, 0.3)

    @classmethod
    def load(cls, path) -> Population:
        """Read ``[population]`` entries ``name = {mean = ..., cv = ...}`` from a TOML file."""
        path = Path(path)
        text = read_text(path, "operators file")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise UserError(f"{path}: not valid TOML: {exc}") from exc
        table = data.get("population")
        if not isinstance(table, dict):
            raise UserError(f"{path}: needs a [population] table")
        names = {f.name for f in fields(cls)}
        kwargs = {}
        for k, v in table.items():
            where = f"{path}: field 'population.{k}'"

            def at(key: str, k=k) -> str:
                return f"{path}: field 'population.{k}.{key}'"

            if k not in names:
                near = difflib.get_close_matches(k, sorted(names), n=1)
                hint = f"did you mean '{near[0]}'?" if near else f"expected one of {sorted(names)}"
                raise UserError(f"{where}: unknown parameter; {hint}")
            if not isinstance(v, dict):
                raise UserError(f"{where}: must be {{mean = <number>, cv = <number>}}")
            for key in v:
                if key not in ("mean", "cv"):
                    near = difflib.get_close_matches(key, ["mean", "cv"], n=1)
                    hint = f"did you mean '{near[0]}'?" if near else "expected mean and cv"
                    raise UserError(f"{at(key)}: unknown key; {hint}")
            for key in ("mean", "cv"):
                value = v.get(key)
                if value is None:
                    raise UserError(f"{where}: needs {key} = <number>")
                endless = key == "mean" and value == math.inf and POPULATION_RANGES[k][1] == math.inf  # stop_dwell = inf
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) or endless):
                    got = str(value).lower() if isinstance(value, bool) else repr(value)  # as TOML spells it
                    raise UserError(f"{at(key)}: must be a finite number, got {got}")
            lo, hi = POPULATION_RANGES[k]
            if not lo <= v["mean"] <= hi:
                raise UserError(
                    f"{at('mean')}: {v['mean']:g} is outside the plausible range [{lo:g}, {hi:g}] ({POPULATION_UNITS[k]})"
                )
            if not 0 <= v["cv"] <= MAX_CV:
                raise UserError(f"{at('cv')}: {v['cv']:g} must lie in [0, {MAX_CV:g}] (a coefficient of variation)")
            kwargs[k] = (float(v["mean"]), float(v["cv"]))
        return cls(**kwargs)

    @classmethod
    def resolve(cls, spec=None) -> Population:
        """A population by name or file: None or ``"textbook"`` (the literature defaults), ``"calibrated"``
        (:data:`CALIBRATED_FILE`, fitted by ``dsguide calibrate`` to the real study's free-mode
        trials), or the path of a ``[population]`` TOML file."""
        if spec is None or str(spec) == "textbook":
            return cls()
        if str(spec) == "calibrated":
            with resources.as_file(resources.files("dsguide.data") / CALIBRATED_FILE) as path:
                return cls.load(path)
        path = Path(spec)
        if not path.exists():
            raise UserError(f"population {str(spec)!r}: neither 'textbook', 'calibrated' nor an existing file")
        return cls.load(path)

    def draw(self, rng: np.random.Generator) -> dict:
        """One participant's parameters."""
        out = {}
        for f in fields(self):
            mean, cv = getattr(self, f.name)
            sigma = math.sqrt(math.log(1 + cv * cv))
            out[f.name] = mean * float(rng.lognormal(-0.5 * sigma * sigma, sigma)) if cv > 0 else mean
        out["yield_"] = min(max(out["yield_"], 0.0), 1.0)
        for share in ("noise_at_rest", "carry"):
            out[share] = min(max(out[share], 0.0), 1.0)
        return out

    def follower(self, params: dict):
        """The robot the participant drives: a :class:`~dsguide.teleop.trial.LaggedFollower` with the
        population's ``robot_lag`` [s] (the setup it was recorded on), or None (the ideal follower)."""
        return LaggedFollower(params["robot_lag"]) if params["robot_lag"] > 0 else None

    def operator(self, params: dict) -> Novice:
        names = ("stiffness", "damping", "speed", "delay", "noise", "yield_", "start_delay", "pause_rate", "pause_time",
                 "cocontraction", "cocontraction_time", "stop_dwell", "noise_at_rest", "submovement_time", "carry",
                 "lead", "homing_distance", "homing_pace")  # fmt: skip
        hand = HandParameters(**{k: params[k] for k in names})
        return Novice(hand, plan_error=params["plan_error"], corner_cut=min(params["corner_cut"], 0.95),
                      goal_error=params["goal_error"], clearance=params["clearance"])  # fmt: skip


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


def n_trials(subjects: int, trials: int, conditions=CONDITIONS) -> int:
    """Number of trials of the protocol, familiarisation included."""
    _check_size(subjects, trials)
    return subjects * len(conditions) * (1 + trials)


def _check_size(subjects, trials) -> None:
    for name, value in (("subjects", subjects), ("trials", trials)):
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
            raise UserError(f"a study needs at least 1 subject and 1 trial per condition; got {name} = {value!r}")


def schedule(subjects: int, trials: int, seed: int, conditions=CONDITIONS) -> list[TrialSpec]:
    """The protocol: per subject one familiarisation trial per condition, then ``trials`` per condition.

    The conditions are in a random order per subject (the same order for the
    familiarisation and the main block), drawn from ``seed``. :func:`iter_schedule`
    generates the same plan lazily.
    """
    return list(iter_schedule(subjects, trials, seed, conditions))


def iter_schedule(subjects: int, trials: int, seed: int, conditions=CONDITIONS) -> Iterator[TrialSpec]:
    """:func:`schedule` as a generator (a large study's plan is never held in memory)."""
    _check_size(subjects, trials)
    for s in range(1, subjects + 1):
        rng = np.random.default_rng([seed, s, 0])
        order = [conditions[i] for i in rng.permutation(len(conditions))]
        k = 0
        for kind, numbers in (("familiarisation", [0]), ("main", range(1, trials + 1))):
            for c in order:
                for t in numbers:
                    trial_seed = int(np.random.SeedSequence([seed, s, conditions.index(c), t]).generate_state(1)[0])
                    yield TrialSpec(s, c, t, kind, k, trial_seed)
                    k += 1


# ---------------------------------------------------------------- controllers and workers
STUDY_PROFILE = ConstantStiffness()
"""The constant stiffness VS and OL share in the study (250 N/m along, 1800 N/m across)."""
PARAMETERS_FILE = "study.json"
"""The run's parameters, stored beside ``trials.csv``; a resume with other parameters is refused."""
WINDOW_PER_JOB = 4
"""Blocks of trials in flight per worker process (bounds the memory of a large study)."""


def build_controller(condition: str, model, scene, start):
    """The controller of a study condition (SPEC 10; tunnel off and constant stiffness for VS)."""
    return condition_controller(condition, model, scene, start, tunnel=Tunnel(enabled=False), profile=STUDY_PROFILE)


CONTROLLERS = ProcessCache(16)
"""Controllers this process built, by (study token, condition): every block of a condition reuses one."""


@dataclass
class StudyContext:
    """What every trial of a study needs, sent once per block of trials to a worker (picklable).

    ``token`` names the study in a worker's controller cache: the controllers of a condition
    depend only on the model, the scene and the start, so a process builds each once (the
    open-loop reference alone takes ~0.3 s) and every block reuses it — as the trials of one
    block already do: ``run_trial`` resets it.
    """

    scene: Scene
    model: ModulatedDS
    population: Population
    seed: int
    token: str = field(default_factory=lambda: uuid.uuid4().hex)

    def controller(self, condition: str):
        """The controller of ``condition`` for this study (built once per process)."""
        build = lambda: build_controller(condition, self.model, self.scene, self.scene.starts["default"])  # noqa: E731
        return CONTROLLERS.get((self.token, condition), build)

    def trials(self, specs: list[TrialSpec]) -> Iterator[tuple[TrialSpec, TrialResult]]:
        """Run consecutive trials of one subject and condition with one controller: each spec with its result
        (the study's participant, seeds and robot; :meth:`run_block` keeps their metrics)."""
        start = self.scene.starts["default"]
        ctrl = self.controller(specs[0].condition)
        params = self.population.draw(np.random.default_rng([self.seed, specs[0].subject, 1]))
        for spec in specs:
            yield spec, run_trial(self.scene, ctrl, self.population.operator(params), start=start, seed=spec.seed,
                                  record=False, follower=self.population.follower(params))  # fmt: skip

    def run_block(self, specs: list[TrialSpec]) -> list[dict]:
        """Run consecutive trials of one subject and condition with one controller; rows in order."""
        rows = []
        for spec, result in self.trials(specs):
            m = trial_metrics(result.log)
            rows.append(
                {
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
            )
        return rows


def _worker_init() -> None:
    """Worker processes: leave Ctrl-C to the parent (which terminates them), use one BLAS thread and keep freed
    memory for the next trial (:mod:`dsguide._memory`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    single_blas_thread()
    keep_freed_memory()


def _run_block(context: StudyContext | Shared, specs: list[TrialSpec]) -> list[dict]:
    context = resolve(context)  # the worker's copy of the study's context
    with single_blas_thread():  # also on executors whose workers dsguide did not start
        return context.run_block(specs)


def _format(row: dict) -> list[str]:
    out = []
    for c in TRIAL_COLUMNS:
        v = row[c]
        out.append("" if isinstance(v, float) and not math.isfinite(v) else (repr(v) if isinstance(v, float) else str(v)))
    return out


def _read_done(path: Path) -> list[list[str]]:
    """The complete rows already in ``trials.csv`` (a torn last line from an interruption is dropped)."""
    if not path.exists():
        return []
    lines = read_text(path, "study file").splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.reader([ln for ln in lines if ln.strip()]))
    if not rows:
        return []
    if tuple(rows[0]) != TRIAL_COLUMNS:
        raise UserError(f"{path}: not a dsguide study file (header {rows[0]}); use another --out or remove it")
    return [r for r in rows[1:] if len(r) == len(TRIAL_COLUMNS)]


def finished_trials(out_dir) -> int:
    """How many complete trial rows an earlier (interrupted or finished) study left in ``out_dir/trials.csv``
    (what a resume keeps; 0 without the file)."""
    return len(_read_done(Path(out_dir) / "trials.csv"))


def blocks(plan) -> Iterator[list[TrialSpec]]:
    """Consecutive trials of the plan with the same subject and condition (one controller each)."""
    block: list[TrialSpec] = []
    for spec in plan:
        if block and (spec.subject, spec.condition) != (block[0].subject, block[0].condition):
            yield block
            block = []
        block.append(spec)
    if block:
        yield block


def study_parameters(subjects, trials, seed, scene_text, population) -> dict:
    """The parameters that define a study's results (stored in :data:`PARAMETERS_FILE`)."""
    return {
        "dsguide_version": __version__,
        "backend": backend(),  # the native core and the Python reference agree to ~1e-9 per tick, not bitwise
        "subjects": int(subjects),
        "trials": int(trials),
        "seed": int(seed),
        "scene_sha256": hashlib.sha256(scene_text.encode()).hexdigest(),
        "population": {f.name: list(getattr(population, f.name)) for f in fields(population)},
    }


def _check_parameters(out_dir: Path, params: dict, resume: bool) -> None:
    keep_parameters(out_dir / PARAMETERS_FILE, params, resume and (out_dir / "trials.csv").exists(), "trials.csv", "study")


def keep_parameters(path: Path, params: dict, resuming: bool, kept: str, run: str) -> None:
    """Write a run's parameters to ``path``; when ``resuming`` (``kept``, its finished work, is there), refuse
    parameters other than the stored ones, naming each with its old and new value. ``run`` names the run
    ("study", "sweep", "tune") in the message."""
    out = path.parent
    if not resuming:
        atomic_write_json(path, params, sort_keys=True)
        return
    if not path.exists():
        raise UserError(f"{out}: {kept} has no {path.name} beside it, so a resume cannot check its parameters")
    stored = read_json(path, f"{run} parameters file")
    written = finite_json(params)  # as the file has them: an infinite stop dwell is null there
    changed = [k for k in params if stored.get(k) != written[k]]
    if changed:
        details = "; ".join(_difference(k, stored.get(k), params[k], run) for k in changed)
        raise UserError(f"{out}: cannot resume with other parameters (changed: {', '.join(changed)}): {details}; "
                        f"use the {run}'s or another --out")  # fmt: skip


def _difference(key: str, old, new, run: str, most: int = 3) -> str:
    """``key``'s old and new value, for a table (a population) the entries that differ, at most ``most``."""
    if isinstance(old, dict) and isinstance(new, dict):
        names = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
        parts = [f"{key}.{k} {_short(old.get(k))} in the {run}, {_short(new.get(k))} now" for k in names[:most]]
        more = f" (and {len(names) - most} more)" if len(names) > most else ""
        return ", ".join(parts) + more
    return f"{key}: {_short(old)} in the {run}, {_short(new)} now"


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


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
    executor=None,
) -> Path:
    """Run (or resume) the protocol; returns the path of ``trials.csv``.

    Trials run in blocks (one subject, one condition, one controller) and are written
    in the plan's order as they finish, each row flushed and fsync'ed; so the file is
    always a prefix of the complete study, a resume runs only what follows it, and an
    interrupted and resumed study is byte-identical to an uninterrupted one. Memory is
    bounded: the plan is generated lazily and at most ``WINDOW_PER_JOB * jobs`` blocks
    are in flight. On Ctrl-C the worker processes are terminated at once and the
    ``KeyboardInterrupt`` propagates; finished rows stay on disk.

    Parameters
    ----------
    out_dir : path
        Output folder: ``trials.csv`` and the run's parameters ``study.json``.
    subjects, trials, seed, scene_path, population
        See ``dsguide study --help``.
    jobs : int
        Worker processes (1: in this process); with ``executor``, how many blocks it runs at once.
    executor : concurrent.futures.Executor or distributed.Client, optional
        Run the blocks there instead (a Dask client's ``get_executor()`` is unwrapped to the client;
        not shut down here).
        The rows are still written in the plan's order.
    resume : bool
        Keep the trials already in ``trials.csv`` and run only the missing ones; refused
        when the parameters differ from the stored ones. Without it an existing file is
        an error (nothing is overwritten by accident).
    progress : callable, optional
        Called with ``(done, total)`` after each trial.
    max_trials : int, optional
        Stop after this many new trials (used to test interruptions).
    """
    if not (isinstance(jobs, int) and jobs >= 1):
        raise UserError(f"jobs must be a positive integer, got {jobs!r}")
    out_dir = Path(out_dir)
    check_writable_dir(out_dir)
    path = out_dir / "trials.csv"
    population = population or Population()
    total = n_trials(subjects, trials)
    if path.exists() and not resume:
        raise UserError(f"{path} exists: pass --resume to continue that study, or choose another --out")
    scene_text = read_text(scene_path, "scene file") if scene_path else "default"
    scene = Scene.from_toml(scene_text, source=str(scene_path)) if scene_path else default_scene()
    _check_parameters(out_dir, study_parameters(subjects, trials, seed, scene_text, population), resume)
    done = _read_done(path) if resume else []
    plan = iter_schedule(subjects, trials, seed)
    for k, row in enumerate(done):
        spec = next(plan, None)
        if spec is None or tuple(row[:3]) != spec.key:
            raise UserError(f"{path}, line {k + 2}: row {row[:3]} is not trial {k + 1} of this study's plan; use another --out")
    with path.open("w", newline="") as fh:  # rewrite the complete rows we keep (drops a torn line)
        w = csv.writer(fh)
        w.writerow(TRIAL_COLUMNS)
        w.writerows(done)
        fh.flush()
        os.fsync(fh.fileno())
    count = len(done)
    if count == total:
        return path
    with single_blas_thread():  # as in the workers: the same floating-point results in every process
        demos = scene_demonstrations(scene)
        context = StudyContext(scene, learn(demos, attractor=scene.goal).model, population, seed)
    todo = blocks(itertools.islice(plan, max_trials) if max_trials is not None else plan)
    with path.open("a", newline="") as fh:
        writer = csv.writer(fh)
        for rows in _execute(context, todo, jobs, executor):
            for row in rows:
                writer.writerow(_format(row))
                fh.flush()
                os.fsync(fh.fileno())
                count += 1
                if progress:
                    progress(count, total)
    return path


def _execute(context: StudyContext, todo: Iterator[list[TrialSpec]], jobs: int, executor=None) -> Iterator[list[dict]]:
    """Rows of each block, in the plan's order; serial, on a bounded window of worker processes, or on an executor."""
    if executor is not None:
        remote = Remote(executor)
        futures: collections.deque = collections.deque()
        with sharing(context, context.token, remote) as shared:  # the context reaches each worker once
            try:
                for block in todo:
                    futures.append(remote.submit(_run_block, shared, block))
                    if len(futures) >= WINDOW_PER_JOB * jobs:
                        yield remote.result(futures.popleft())
                while futures:
                    yield remote.result(futures.popleft())
            finally:
                for f in futures:
                    f.cancel()
        return
    if jobs == 1:
        with single_blas_thread():
            for block in todo:
                yield context.run_block(block)
        return
    ctx = multiprocessing.get_context()
    with sharing(context, context.token, start_method=ctx.get_start_method()) as shared:  # forked workers inherit it
        yield from _pooled(ctx, shared, todo, jobs)


def _pooled(ctx, shared, todo: Iterator[list[TrialSpec]], jobs: int) -> Iterator[list[dict]]:
    pool = ctx.Pool(jobs, initializer=_worker_init)
    try:
        window: collections.deque = collections.deque()
        for block in todo:
            window.append(pool.apply_async(_run_block, (shared, block)))
            if len(window) >= WINDOW_PER_JOB * jobs:
                yield window.popleft().get()
        while window:
            yield window.popleft().get()
        pool.close()
    except BaseException:
        pool.terminate()  # Ctrl-C or an error: stop the workers now, not after their blocks
        raise
    finally:
        pool.join()
