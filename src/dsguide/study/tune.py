"""A search rather than a grid: ``dsguide tune CONFIG --trials N``, an Optuna study over the sweep's objective.

The config is a sweep's TOML (:mod:`dsguide.study.sweep`) with a ``[search]`` table of ranges instead of a
``[grid]`` of values, and an optional ``[tune]`` table::

    [sweep]
    subjects = 12
    trials = 3
    conditions = ["VS"]
    population = "calibrated"

    [search]                          # parameter = [low, high]; the sweep's parameters
    tunnel_threshold = [0.05, 0.9]
    k_perp = [600, 3000]

    [tune]
    objective = "success"            # or time_s, jerk, effort, opposition (minimised)
    log = ["k_perp"]                 # sampled on a log scale
    holdout_subjects = 24            # fresh participants for the final comparison (default 2 x subjects)

Each candidate runs the sweep's participants at that point with the sweep's seeds (the same simulated
people for every candidate: common random numbers, so candidates differ by their parameters, not by who
happened to try them), on the same executors as the sweep (a process pool, ``--scheduler``). Its
objective is the mean over those trials (success: the share that reached the goal).

Because every candidate is scored on the same people, the best score is optimistic. The final
comparison therefore runs the best candidate and the default (the study's VS: constant stiffness,
no tunnel) on fresh participants (another seed, ``holdout_subjects`` of them). Their difference has a
paired bootstrap interval over participants.

The study lives in ``tune.journal`` (Optuna's journal storage: a plain append-only file, safe to
interrupt). Running the command again with the same ``--out`` continues it up to ``--trials``
finished candidates. A candidate cut off by an interruption is run again; a resume with other
settings is refused (``tune.json``).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io import check_writable_dir
from .protocol import STUDY_PROFILE, keep_parameters
from .sweep import METRICS, SweepConfig, SweepContext, SweepTask, _execute, read_config

__all__ = ["OBJECTIVES", "TuneConfig", "TuneResult", "run_tune"]

OBJECTIVES = {"success": "maximize", **{m: "minimize" for m in METRICS[1:]}}
"""What a tune can optimise, and in which direction: the success rate up, the others' trial means down."""
JOURNAL_FILE = "tune.journal"
PARAMETERS_FILE = "tune.json"
BOOTSTRAP = 10_000
"""Resamples of the paired bootstrap over held-out participants."""
HOLDOUT_SEED_OFFSET = 7919
"""The held-out participants' seed is the sweep's seed plus this (a different sample of people)."""
SAMPLER_SEED_STRIDE = 1_000_003
"""A continued tune's sampler is seeded with the seed plus this times the candidates so far (new draws)."""


@dataclass(frozen=True)
class TuneConfig:
    """A tune: the sweep's participants and conditions (``sweep``, without a grid), the ranges searched."""

    sweep: SweepConfig
    search: dict
    """Parameter -> (low, high)."""
    log: tuple = ()
    objective: str = "success"
    holdout_subjects: int = 0

    @classmethod
    def load(cls, path, overrides=()) -> TuneConfig:
        """Read and check a tune file; ``overrides`` are ``table.key=value`` (``search.k_perp=[600, 2000]``)."""
        data, source = read_config(path, "tune file", overrides, ("sweep", "search", "tune"))
        return cls.from_dict(data, source, base=str(Path(path).parent))

    @classmethod
    def from_dict(cls, data: dict, source: str = "<tune>", base: str = ".") -> TuneConfig:
        def fail(where: str, problem: str) -> UserError:
            return UserError(f"{source}: field '{where}': {problem}")

        unknown = set(data) - {"sweep", "search", "tune"}
        if unknown:
            raise fail(sorted(unknown)[0], "unknown table; expected [sweep], [search] and [tune]")
        search, tune = data.get("search"), data.get("tune", {})
        if not isinstance(search, dict) or not search:
            raise fail("search", "needs a [search] table with at least one parameter = [low, high]")
        if not isinstance(tune, dict):
            raise fail("tune", "must be a table")
        flat = dict(search)
        if isinstance(flat.get("population"), dict):
            flat.update({f"population.{k}": v for k, v in flat.pop("population").items()})
        ranges = {}
        for k, bounds in flat.items():
            ok = (
                isinstance(bounds, list)
                and len(bounds) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in bounds)
                and bounds[0] < bounds[1]
            )
            if not ok:
                raise fail(f"search.{k}", "must be [low, high], two numbers with low < high")
            ranges[k] = (float(bounds[0]), float(bounds[1]))
        # the sweep's checks of names and plausible values, on the two ends of each range
        try:
            sweep = SweepConfig.from_dict({"sweep": data.get("sweep", {}), "grid": {k: list(v) for k, v in ranges.items()}},
                                          source, base=base)  # fmt: skip
        except UserError as exc:  # its words for a grid, said of the search
            raise UserError(str(exc).replace("field 'grid.", "field 'search.")) from None
        allowed = {"objective", "log", "holdout_subjects"}
        for k in tune:
            if k not in allowed:
                near = difflib.get_close_matches(k, sorted(allowed), n=1)
                raise fail(f"tune.{k}", f"unknown setting; {'did you mean ' + repr(near[0]) + '?' if near else sorted(allowed)}")
        objective = tune.get("objective", "success")
        if objective not in OBJECTIVES:
            raise fail("tune.objective", f"must be one of {list(OBJECTIVES)}, got {objective!r}")
        log = tune.get("log", [])
        if not (isinstance(log, list) and all(isinstance(x, str) for x in log)):
            raise fail("tune.log", "must be a list of searched parameter names")
        for name in log:
            if name not in ranges:
                raise fail("tune.log", f"{name!r} is not searched (searched: {sorted(ranges)})")
            if ranges[name][0] <= 0:
                raise fail(f"search.{name}", "a log-scale range must be positive")
        holdout = tune.get("holdout_subjects", 2 * sweep.subjects)
        if not (isinstance(holdout, int) and not isinstance(holdout, bool) and holdout >= 2):
            raise fail("tune.holdout_subjects", "must be an integer >= 2")
        return cls(replace(sweep, grid={}), ranges, tuple(log), objective, holdout)

    def parameters(self, scene_text: str, population) -> dict:
        """What defines the study (``tune.json``): a resume with other settings is refused."""
        return {
            **self.sweep.parameters(scene_text, population),
            "search": {k: list(v) for k, v in self.search.items()},
            "log": list(self.log),
            "objective": self.objective,
            "holdout_subjects": self.holdout_subjects,
        }


@dataclass
class TuneResult:
    """The finished candidates, the best one and its comparison with the default on fresh participants."""

    trials: list[dict]
    best: dict
    comparison: dict
    paths: dict
    resumed: int = 0
    """Candidates that had finished before this run (a continued tune)."""


def _tasks(config: SweepConfig, point: dict, subjects: int) -> list[SweepTask]:
    values = tuple(sorted(point.items()))
    out = []
    for subject in range(1, subjects + 1):
        for condition in config.conditions:
            out.append(SweepTask(len(out), 0, subject, condition, values))
    return out


def _score(rows: list[dict], objective: str) -> float:
    values = np.array([float(r[objective]) for r in rows], dtype=float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else math.nan


def evaluate(context: SweepContext, point: dict, subjects: int, jobs: int, executor, workers) -> list[dict]:
    """The rows of ``subjects`` participants (the context's seed) at ``point``, in task order."""
    rows: dict[int, list[dict]] = {}
    for task, task_rows in _execute(context, _tasks(context.config, point, subjects), jobs, executor, workers):
        rows[task.index] = task_rows
    return [r for k in sorted(rows) for r in rows[k]]


def paired_difference(a: list[dict], b: list[dict], objective: str, seed: int) -> dict:
    """Mean of ``a - b`` per participant (both on the same people) and its 95 % paired bootstrap interval."""
    subjects = sorted({r["subject"] for r in a})

    def per_subject(rows):
        return np.array([_score([r for r in rows if r["subject"] == s], objective) for s in subjects])

    d = per_subject(a) - per_subject(b)
    d = d[np.isfinite(d)]
    if d.size < 2:
        return {"mean": math.nan, "low": math.nan, "high": math.nan, "subjects": int(d.size)}
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, size=(BOOTSTRAP, d.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return {"mean": float(d.mean()), "low": float(low), "high": float(high), "subjects": int(d.size)}


def run_tune(config: TuneConfig, out, *, n_trials: int, jobs: int = 1, executor=None, workers=None, progress=None) -> TuneResult:
    """Run (or continue) the Optuna study until ``n_trials`` candidates have finished; then compare the best with
    the default on held-out participants. Needs optuna (``pip install "dsguide[tune]"``)."""
    try:
        import optuna
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend
        from optuna.trial import TrialState
    except ImportError as exc:
        raise ImportError('dsguide tune needs Optuna: pip install "dsguide[tune]"') from exc
    if not (isinstance(n_trials, int) and n_trials >= 1):
        raise UserError(f"--trials must be a positive integer, got {n_trials!r}")
    out = check_writable_dir(out)
    sweep = config.sweep
    scene, scene_text = sweep.load_scene()
    population = sweep.load_population()
    params = config.parameters(scene_text, population)
    journal, params_path = out / JOURNAL_FILE, out / PARAMETERS_FILE
    keep_parameters(params_path, params, journal.exists(), JOURNAL_FILE, "tune")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(journal)))
    study = optuna.create_study(
        study_name=sweep.name,
        storage=storage,
        direction=OBJECTIVES[config.objective],
        sampler=optuna.samplers.TPESampler(seed=sweep.seed),
        load_if_exists=True,
    )
    # seeded by the seed and the history: a continued tune draws new candidates, not its first ones again
    study.sampler = optuna.samplers.TPESampler(seed=(sweep.seed + SAMPLER_SEED_STRIDE * len(study.trials)) % 2**32)
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):  # cut off by an interruption: again
        study.enqueue_trial(t.params, skip_if_exists=False)
        storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
    model = sweep.learn_model(scene)
    context = SweepContext(scene, model, population, sweep)
    done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    resumed = done
    if progress:
        progress(done, max(n_trials, done))
    while done < n_trials:
        trial = study.ask()
        point = {k: trial.suggest_float(k, lo, hi, log=k in config.log) for k, (lo, hi) in sorted(config.search.items())}
        rows = evaluate(context, point, sweep.subjects, jobs, executor, workers)
        value = _score(rows, config.objective)
        if math.isfinite(value):
            trial.set_user_attr("trials", len(rows))
            study.tell(trial, value)
        else:  # no finite metric at all (e.g. no successful trial for time_s): the candidate says nothing
            study.tell(trial, state=TrialState.FAIL)
        done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        if progress:
            progress(done, n_trials)
    finished = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    trials = [{"number": t.number, **t.params, config.objective: t.value} for t in sorted(finished, key=lambda t: t.number)]
    best = {"number": study.best_trial.number, "value": study.best_value, "params": dict(study.best_params)}
    # the comparison on fresh participants: the best candidate and the default, on the same new people
    holdout = SweepContext(scene, model, population, replace(sweep, seed=(sweep.seed + HOLDOUT_SEED_OFFSET) % 2**32))
    at_best = evaluate(holdout, best["params"], config.holdout_subjects, jobs, executor, workers)
    at_default = evaluate(holdout, {}, config.holdout_subjects, jobs, executor, workers)
    comparison = {
        "objective": config.objective,
        "direction": OBJECTIVES[config.objective],
        "subjects": config.holdout_subjects,
        "seed": holdout.config.seed,
        "best": _score(at_best, config.objective),
        "default": _score(at_default, config.objective),
        "difference": paired_difference(at_best, at_default, config.objective, sweep.seed),
        "default_is": f"the study's VS: constant stiffness (k_along {STUDY_PROFILE.k_along:g}, k_perp "
        f"{STUDY_PROFILE.k_perp:g} N/m), no tunnel",
        "metrics": {  # every metric on the same held-out trials: what the objective's gain costs elsewhere
            m: {
                "best": _score(at_best, m),
                "default": _score(at_default, m),
                "difference": paired_difference(at_best, at_default, m, sweep.seed),
            }
            for m in METRICS
        },
    }
    return TuneResult(trials, best, comparison, {"journal": journal, "parameters": params_path}, resumed)
