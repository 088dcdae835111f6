"""Parameter sweeps of the simulated study (``dsguide sweep CONFIG.toml``), on a process pool or a Dask cluster.

A sweep runs the study's participants over a grid of controller, scene and population parameters
(:data:`PARAMETERS`). The unit of work is a **task**: one grid point, one participant, one
condition, ``trials`` trials with one controller. Tasks go to any :class:`concurrent.futures.Executor`
or Dask client — by default a local process pool, with ``--scheduler ADDRESS`` a Dask cluster
(``distributed.Client(ADDRESS)``, driven through its own futures) — and their rows are appended to ``rows.csv`` as
each task finishes (one write and ``fsync`` per task): a resume (``--resume``) keeps every finished
task and runs only the others, a task lost with a killed worker is run again, and the result does
not depend on the executor, the number of workers or interruptions: every trial is seeded by
``(seed, subject, condition, trial)`` — the same seeds at every grid point (common random numbers:
differences between grid points are not sampling noise of the operators) — and the final tables are
sorted by task.

Config (TOML)::

    [sweep]
    name = "stiffness x device mass"
    subjects = 12            # simulated participants
    trials = 3               # trials per participant, condition and grid point
    conditions = ["VS"]      # any of VS, FL, OL, FR
    seed = 0
    population = "calibrated"  # "textbook", "calibrated" or a population file (relative to this file)
    scene = "default"        # or a scene file (relative to this file)

    [grid]
    k_perp = [600, 1000, 1400, 1800, 2200]
    device_mass = [0.15, 0.3, 0.6, 1.0, 2.0]
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import difflib
import itertools
import math
import multiprocessing
import os
import signal
import tomllib
import uuid
from collections import deque
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy import stats

from .. import __version__
from .._memory import keep_freed_memory
from .._threads import single_blas_thread
from ..control import ConstantStiffness, Tunnel
from ..ds import ModulatedDS
from ..errors import UserError
from ..io import atomic_write_text, check_writable_dir, read_text
from ..learning import learn
from ..native import backend
from ..scene import Scene, default_scene
from ..teleop.conditions import condition_controller
from ..teleop.metrics import trial_metrics
from ..teleop.scenarios import expert_demonstration
from ..teleop.trial import run_trial
from ._cache import ProcessCache
from ._remote import Remote, Shared, resolve, sharing
from .figures import wilson_interval
from .protocol import POPULATION_RANGES, STUDY_PROFILE, Population, keep_parameters
from .tables import CONDITIONS

__all__ = [
    "METRICS",
    "PARAMETERS",
    "ROW_COLUMNS",
    "SweepConfig",
    "SweepContext",
    "SweepTask",
    "run_sweep",
    "summarize",
]

PARAMETERS = {
    "k_perp": "perpendicular stiffness of VS and OL [N/m] (the study's 1800)",
    "k_along": "stiffness along the path of VS and OL [N/m] (250)",
    "tunnel_threshold": "VS with its tunnel on, at this constant closeness threshold in (0, 1] (larger: narrower)",
    "beta": "mapping scale, robot motion per master motion (the scene's 1/3)",
    "device_mass": "master device mass [kg] (0.3)",
    "device_friction": "master device viscous friction [N s/m] (0.5)",
    "max_force": "master device force limit [N] (12)",
}
"""Grid parameters besides ``population.<field>`` (the mean of a population parameter, e.g. ``population.speed``)."""
PLAUSIBLE = {
    "k_perp": (1.0, 20_000.0),
    "k_along": (1.0, 20_000.0),
    "tunnel_threshold": (1e-6, 1.0),
    "beta": (0.01, 10.0),
    "device_mass": (0.01, 20.0),
    "device_friction": (0.0, 200.0),
    "max_force": (0.1, 100.0),
}
"""The range of each grid parameter a desktop haptic device and a table-top task can have; a value beyond
it (a typo, another unit) is refused before thousands of trials are run on it."""
MAX_TASKS = 1_000_000
"""The most tasks (grid points x subjects x conditions) one sweep runs; split a larger one."""
METRICS = ("success", "time_s", "jerk", "effort", "opposition")
ROW_COLUMNS = ("task", "point", "subject", "condition", "trial", "seed", "outcome", *METRICS)
"""Columns of ``rows.csv`` after the grid parameters' columns."""
CONFIG_FILE = "sweep.json"
ROWS_FILE = "rows.csv"
WINDOW_PER_WORKER = 4
RETRIES = 3
"""A task whose worker died is submitted again up to this many times."""
MAX_BATCH = 8
"""Most tasks per submission to a pool or a cluster."""
BATCHES_PER_WORKER = 6
"""Fewest batches per worker (smaller batches below it): the end of a sweep keeps every worker busy."""


@dataclass(frozen=True)
class SweepTask:
    """One grid point, participant and condition: ``trials`` trials with one controller."""

    index: int
    point: int
    subject: int
    condition: str
    values: tuple = ()
    """The point's ``(parameter, value)`` pairs when it is not one of the grid's (a tune's candidate)."""


@dataclass(frozen=True)
class SweepConfig:
    """A sweep: the study's participants over a grid (module docstring)."""

    name: str
    grid: dict
    subjects: int = 12
    trials: int = 3
    conditions: tuple = ("VS",)
    seed: int = 0
    population: str = "textbook"
    scene: str = "default"
    base: str = "."
    """Folder that relative ``population`` and ``scene`` paths are read from."""

    @classmethod
    def load(cls, path, overrides=()) -> SweepConfig:
        """Read and validate a sweep file; errors name the file and the field.

        ``overrides``: ``"table.key=value"`` strings applied over the file before it is checked (the
        command line's ``dsguide sweep FILE sweep.subjects=4 grid.beta=[0.5,1]``): the value is read as a
        TOML value (a bare word that is not one is a string), a ``grid`` value that is not a list becomes
        a one-value list, and ``grid.population.speed`` names a population parameter.
        """
        data, source = read_config(path, "sweep file", overrides)
        return cls.from_dict(data, source, base=str(Path(path).parent))

    @classmethod
    def from_dict(cls, data: dict, source: str = "<sweep>", base: str = ".") -> SweepConfig:
        def fail(where: str, problem: str) -> ValueError:
            return UserError(f"{source}: field '{where}': {problem}")

        unknown = set(data) - {"sweep", "grid"}
        if unknown:
            raise fail(sorted(unknown)[0], "unknown table; expected [sweep] and [grid]")
        sweep, grid = data.get("sweep", {}), data.get("grid")
        if not isinstance(sweep, dict):
            raise fail("sweep", "must be a table")
        if not isinstance(grid, dict) or not grid:
            raise fail("grid", "needs a [grid] table with at least one parameter = [values]")
        allowed = {"name", "subjects", "trials", "conditions", "seed", "population", "scene"}
        for k in sweep:
            if k not in allowed:
                near = difflib.get_close_matches(k, sorted(allowed), n=1)
                raise fail(f"sweep.{k}", f"unknown setting; {'did you mean ' + repr(near[0]) + '?' if near else sorted(allowed)}")
        pop_fields = {f.name for f in fields(Population)}
        names = set(PARAMETERS) | {f"population.{f}" for f in pop_fields}
        clean = {}
        flat = dict(grid)
        if isinstance(flat.get("population"), dict):  # population.speed = [...] parses as a sub-table
            flat.update({f"population.{k}": v for k, v in flat.pop("population").items()})
        for k, values in flat.items():
            if k not in names:
                near = difflib.get_close_matches(k, sorted(names), n=1)
                raise fail(f"grid.{k}", f"unknown parameter; {'did you mean ' + repr(near[0]) + '?' if near else sorted(names)}")
            ok = (
                isinstance(values, list)
                and values
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)
            )
            if not ok:
                raise fail(f"grid.{k}", "must be a non-empty list of numbers")
            if len(set(values)) != len(values):
                raise fail(f"grid.{k}", "has repeated values")
            if k == "tunnel_threshold" and not all(0 < v <= 1 for v in values):
                raise fail(f"grid.{k}", "thresholds must lie in (0, 1]")
            if k != "tunnel_threshold" and not all(v > 0 for v in values) and not k.startswith("population."):
                raise fail(f"grid.{k}", "values must be positive")
            if k.startswith("population.") and not all(v >= 0 for v in values):
                raise fail(f"grid.{k}", "values must be non-negative")
            if k in PLAUSIBLE and not all(PLAUSIBLE[k][0] <= v <= PLAUSIBLE[k][1] for v in values):
                lo, hi = PLAUSIBLE[k]
                bad = next(v for v in values if not lo <= v <= hi)
                raise fail(f"grid.{k}", f"{bad:g} is implausible: {PARAMETERS[k].split(' (')[0]} lies in [{lo:g}, {hi:g}] here")
            if k.startswith("population.") and k[len("population.") :] in POPULATION_RANGES:
                lo, hi = POPULATION_RANGES[k[len("population.") :]]
                bad = [v for v in values if not lo <= v <= hi]
                if bad:
                    raise fail(f"grid.{k}", f"{bad[0]:g} is outside the plausible range [{lo:g}, {hi:g}]")
            clean[k] = [float(v) for v in values]
        kw: dict = {"name": str(sweep.get("name", Path(source).stem)), "grid": clean, "base": base}
        for k in ("subjects", "trials", "seed"):
            if k in sweep:
                v = sweep[k]
                if not isinstance(v, int) or isinstance(v, bool) or (k != "seed" and v < 1):
                    raise fail(f"sweep.{k}", "must be a positive integer" if k != "seed" else "must be an integer")
                if k == "seed" and not 0 <= v < 2**32:
                    raise fail("sweep.seed", f"must be an integer in [0, 2**32), got {v}")
                kw[k] = v
        if "conditions" in sweep:
            c = sweep["conditions"]
            if not (isinstance(c, list) and c and all(x in CONDITIONS for x in c) and len(set(c)) == len(c)):
                raise fail("sweep.conditions", f"must be a list of distinct conditions among {list(CONDITIONS)}")
            kw["conditions"] = tuple(c)
        for k in ("population", "scene"):
            if k in sweep:
                if not isinstance(sweep[k], str):
                    raise fail(f"sweep.{k}", "must be a string")
                kw[k] = sweep[k]
        config = cls(**kw)
        n_points = math.prod(len(v) for v in clean.values())
        n_tasks = n_points * config.subjects * len(config.conditions)
        if n_tasks > MAX_TASKS:
            raise fail(
                "sweep.subjects",
                f"{n_points} grid points x {config.subjects} subjects x {len(config.conditions)} conditions = {n_tasks:,} tasks; "
                f"one sweep runs at most {MAX_TASKS:,} tasks: split it",
            )
        return config

    def points(self) -> list[dict]:
        """The grid's points in order (the last parameter varies fastest)."""
        keys = list(self.grid)
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(self.grid[k] for k in keys))]

    def tasks(self) -> list[SweepTask]:
        out = []
        for p, s, c in itertools.product(range(len(self.points())), range(1, self.subjects + 1), self.conditions):
            out.append(SweepTask(len(out), p, s, c))
        return out

    def resolve_path(self, value: str) -> Path:
        p = Path(value)
        return p if p.is_absolute() else Path(self.base) / p

    def learn_model(self, scene: Scene) -> ModulatedDS:
        """The model every participant is guided along: the built-in demonstration for the default scene, an
        expert's demonstration of the scene otherwise (one BLAS thread)."""
        with single_blas_thread():
            demos = [expert_demonstration(scene)] if self.scene != "default" else None
            return learn(demos, attractor=scene.goal).model

    def load_scene(self) -> tuple[Scene, str]:
        """The scene and its text (for the parameters file)."""
        if self.scene == "default":
            return default_scene(), "default"
        path = self.resolve_path(self.scene)
        text = read_text(path, "scene file")
        return Scene.from_toml(text, source=str(path)), text

    def load_population(self) -> Population:
        spec = self.population
        return Population.resolve(spec if spec in ("textbook", "calibrated") else self.resolve_path(spec))

    def parameters(self, scene_text: str, population: Population) -> dict:
        """What defines the results (stored in ``sweep.json``; a resume with others is refused)."""
        return {
            "dsguide_version": __version__,
            "backend": backend(),
            "grid": self.grid,
            "subjects": self.subjects,
            "trials": self.trials,
            "conditions": list(self.conditions),
            "seed": self.seed,
            "scene": scene_text,
            "population": {f.name: list(getattr(population, f.name)) for f in fields(population)},
        }


CONTROLLERS = ProcessCache(8)
"""Controllers this process built, by (sweep token, condition, grid point)."""


@dataclass
class SweepContext:
    """What every task needs (picklable; sent with each task). Controllers are cached per process."""

    scene: Scene
    model: ModulatedDS
    population: Population
    config: SweepConfig
    token: str = field(default_factory=lambda: uuid.uuid4().hex)

    def point_scene(self, point: dict) -> Scene:
        device = dict(self.scene.device)
        for k, name in (("device_mass", "mass"), ("device_friction", "friction"), ("max_force", "max_force")):
            if k in point:
                device[name] = point[k]
        return replace(self.scene, beta=point.get("beta", self.scene.beta), device=device)

    def point_population(self, point: dict) -> Population:
        changes = {k[len("population.") :]: v for k, v in point.items() if k.startswith("population.")}
        return replace(self.population, **{k: (v, getattr(self.population, k)[1]) for k, v in changes.items()})

    def controller(self, condition: str, point: dict, scene: Scene):
        key = (self.token, condition, tuple(sorted(point.items())))
        return CONTROLLERS.get(key, lambda: build(condition, self.model, scene, point))

    def run(self, task: SweepTask) -> list[dict]:
        """The rows of one task, in trial order."""
        cfg = self.config
        point = dict(task.values) if task.values else cfg.points()[task.point]
        scene = self.point_scene(point)
        population = self.point_population(point)
        ctrl = self.controller(task.condition, point, scene)
        params = population.draw(np.random.default_rng([cfg.seed, task.subject, 1]))
        rows = []
        for trial in range(1, cfg.trials + 1):
            seed = int(
                np.random.SeedSequence([cfg.seed, task.subject, CONDITIONS.index(task.condition), trial]).generate_state(1)[0]
            )
            result = run_trial(
                scene, ctrl, population.operator(params), seed=seed, record=False, follower=population.follower(params)
            )
            m = trial_metrics(result.log)
            rows.append(
                {
                    **point,
                    "task": task.index,
                    "point": task.point,
                    "subject": task.subject,
                    "condition": task.condition,
                    "trial": trial,
                    "seed": seed,
                    "outcome": result.outcome,
                    "success": int(m["success"]),
                    **{k: m[k] for k in METRICS[1:]},
                }
            )
        return rows


def build(condition: str, model, scene: Scene, point: dict):
    """The controller of ``condition`` at a grid point."""
    profile = ConstantStiffness(
        k_along=point.get("k_along", STUDY_PROFILE.k_along), k_perp=point.get("k_perp", STUDY_PROFILE.k_perp)
    )
    th = point.get("tunnel_threshold")
    tunnel = (Tunnel(enabled=False) if th is None else Tunnel(enabled=True, b1=th, b2=0.0)) if condition == "VS" else None
    return condition_controller(condition, model, scene, tunnel=tunnel, profile=profile)


def _run_tasks(context: SweepContext | Shared, tasks: list[SweepTask]) -> list[list[dict]]:
    """The rows of each of ``tasks`` (one submission: a batch of tasks, so the per-task overhead of
    an executor is paid once per batch)."""
    context = resolve(context)
    with single_blas_thread():
        return [context.run(task) for task in tasks]


def batch_size(todo: int, workers: int) -> int:
    """Tasks per submission: at most :data:`MAX_BATCH`, and at least :data:`BATCHES_PER_WORKER` batches per
    worker so that the last ones still spread over all workers."""
    return max(1, min(MAX_BATCH, todo // (BATCHES_PER_WORKER * max(1, workers))))


def read_config(path, what: str, overrides=(), tables: tuple[str, ...] = ("sweep", "grid")) -> tuple[dict, str]:
    """A TOML config's tables with ``overrides`` applied, and the source its errors name (the path, with the
    overrides). ``what`` names the file in errors ("sweep file")."""
    path = Path(path)
    text = read_text(path, what)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from exc
    source = str(path)
    if overrides:
        data = apply_overrides(data, overrides, tables)
        source += f" (with {' '.join(overrides)})"
    return data, source


def process_pool(jobs: int) -> cf.ProcessPoolExecutor:
    """dsguide's local worker processes: forked (they inherit a run's shared context), :func:`_worker_init`."""
    return cf.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork"), initializer=_worker_init)


def apply_overrides(data: dict, overrides, tables: tuple[str, ...] = ("sweep", "grid")) -> dict:
    """``data`` (a sweep file's tables) with ``"table.key=value"`` overrides applied (see :meth:`SweepConfig.load`);
    ``tables`` are the ones the file may have (a tune's: sweep, search, tune)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for item in overrides:
        key, sep, text = str(item).partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) < 2 or not all(parts) or parts[0] not in tables:
            example = "grid.beta=[0.5,1]" if "grid" in tables else "search.k_perp=[600,2000]"
            raise UserError(f"override {item!r}: expected TABLE.KEY=VALUE with TABLE one of {', '.join(tables)} (e.g. {example})")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()  # a bare word: a string (a population name, a scene path)
        if parts[0] == "grid" and not isinstance(value, list):
            value = [value]
        table = out.setdefault(parts[0], {})
        if not isinstance(table, dict):
            raise UserError(f"override {item!r}: [{parts[0]}] in the file is not a table")
        table[".".join(parts[1:])] = value
    return out


def _worker_init() -> None:
    """Pool workers: leave Ctrl-C to the parent; one BLAS thread from the start (as in the parent's run); freed memory
    kept for the next trial (:mod:`dsguide._memory`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    single_blas_thread()
    keep_freed_memory()


def _fmt(v) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def _has_rows(path: Path) -> bool:
    """``rows.csv`` holds at least one row beyond its header (a sweep that failed before its first task left none)."""
    with path.open("rb") as fh:
        return sum(1 for line in fh if line.strip()) > 1


def _read_rows(path: Path, header: list[str], trials: int) -> dict[int, list[list[str]]]:
    """Finished tasks' rows in ``rows.csv`` (a torn last line and incomplete tasks are dropped)."""
    if not path.exists():
        return {}
    lines = read_text(path, "sweep rows file").splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.reader([ln for ln in lines if ln.strip()]))
    if not rows:
        return {}
    if rows[0] != header:
        raise UserError(f"{path}: its columns {rows[0][:4]}... are not this sweep's; use another --out")
    col = header.index("task")
    tasks: dict[int, list[list[str]]] = {}
    for line, r in enumerate(rows[1:], start=2):
        if len(r) == len(header):
            try:
                task = int(r[col])
            except ValueError:
                raise UserError(f"{path}, line {line}: task {r[col]!r} is not a task number; the file is damaged") from None
            tasks.setdefault(task, []).append(r)
    return {k: v for k, v in tasks.items() if len(v) == trials}


def run_sweep(
    config: SweepConfig,
    out,
    *,
    jobs: int = 1,
    executor: cf.Executor | None = None,
    workers: int | None = None,
    resume: bool = False,
    progress=None,
    max_tasks: int | None = None,
) -> Path:
    """Run (or resume) a sweep; returns the path of the sorted table ``sweep.csv``.

    Parameters
    ----------
    config : SweepConfig
    out : path
        Output folder: ``sweep.json`` (parameters), ``rows.csv`` (rows as tasks finish),
        ``sweep.csv`` (all rows, sorted by task) when complete.
    jobs : int
        Local worker processes when no ``executor`` is given (1: in this process).
    executor : concurrent.futures.Executor, optional
        Where tasks run: a :class:`concurrent.futures.Executor` or a ``distributed.Client`` (its
        ``get_executor()`` is unwrapped to the client); dsguide does not shut it down.
    workers : int, optional
        How many tasks the executor runs at once (sizes the window of tasks in flight).
    resume : bool
        Keep finished tasks of ``rows.csv``; refused when the parameters differ.
    progress : callable, optional
        ``(done, total)`` after each task.
    max_tasks : int, optional
        Stop after this many new tasks (tests of interruptions).
    """
    if not (isinstance(jobs, int) and jobs >= 1):
        raise UserError(f"jobs must be a positive integer, got {jobs!r}")
    out = check_writable_dir(out)
    scene, scene_text = config.load_scene()
    population = config.load_population()
    params = config.parameters(scene_text, population)
    rows_path, cfg_path = out / ROWS_FILE, out / CONFIG_FILE
    if rows_path.exists() and not resume and _has_rows(rows_path):
        raise UserError(f"{rows_path} exists: pass --resume to continue that sweep, or choose another --out")
    keep_parameters(cfg_path, params, resume and rows_path.exists(), ROWS_FILE, "sweep")
    header = [*config.grid, *ROW_COLUMNS]
    done = _read_rows(rows_path, header, config.trials) if resume else {}
    with rows_path.open("w", newline="") as fh:  # keep the finished tasks' rows only
        w = csv.writer(fh)
        w.writerow(header)
        for k in sorted(done):
            w.writerows(done[k])
        fh.flush()
        os.fsync(fh.fileno())
    tasks = config.tasks()
    todo = [t for t in tasks if t.index not in done]
    if max_tasks is not None:
        todo = todo[:max_tasks]
    count = len(done)
    if todo:
        context = SweepContext(scene, config.learn_model(scene), population, config)
        with rows_path.open("a", newline="") as fh:
            writer = csv.writer(fh)
            for _, rows in _execute(context, todo, jobs, executor, workers):
                writer.writerows([[_fmt(r[c]) for c in header] for r in rows])
                fh.flush()
                os.fsync(fh.fileno())
                count += 1
                if progress:
                    progress(count, len(tasks))
    if count < len(tasks):
        return rows_path
    final = _read_rows(rows_path, header, config.trials)
    buf = [",".join(header)]
    for k in sorted(final):
        buf += [",".join(r) for r in final[k]]
    return atomic_write_text(out / "sweep.csv", "\n".join(buf) + "\n")


def _execute(context: SweepContext, todo: list[SweepTask], jobs: int, executor, workers):
    """``(task, rows)`` as batches of tasks finish; a batch lost with a dead worker is submitted again.

    The context reaches each worker once (:func:`~dsguide.study._remote.sharing`); a submission is a
    batch of :func:`batch_size` tasks.
    """
    if executor is None and jobs == 1:
        for task in todo:
            yield task, _run_tasks(context, [task])[0]
        return
    own = executor is None
    n_workers = workers or jobs
    size = batch_size(len(todo), n_workers)

    def new_pool():
        return process_pool(jobs)

    remote: Remote | None = None if own else Remote(executor)
    pending: deque[list[SweepTask]] = deque(todo[i : i + size] for i in range(0, len(todo), size))
    inflight: dict = {}
    tries: dict[int, int] = {}
    restarts = 0
    with sharing(context, context.token, remote) as shared:  # before the pool forks: its workers inherit it
        ex = executor or new_pool()
        remote = remote or Remote(ex)

        def restart() -> None:
            """The own pool broke (a worker died): everything in flight goes again, on a new pool."""
            nonlocal ex, remote
            for g, u in inflight.items():
                g.cancel()
                pending.appendleft(u)
            inflight.clear()
            ex.shutdown(wait=False, cancel_futures=True)
            ex = new_pool()
            remote = Remote(ex)

        try:
            while pending or inflight:
                width = WINDOW_PER_WORKER * max(n_workers, remote.threads() or 0)  # a cluster may grow
                while pending and len(inflight) < width:
                    batch = pending.popleft()
                    try:
                        inflight[remote.submit(_run_tasks, shared, batch)] = batch
                    except cf.process.BrokenProcessPool:  # the worker died between two submissions: seen here first
                        restarts += 1
                        if not own or restarts > RETRIES * max(1, len(todo)):
                            raise
                        pending.appendleft(batch)
                        restart()
                for f in remote.wait_first(inflight):
                    batch = inflight.pop(f, None)
                    if batch is None:  # re-queued with the rest of a broken pool's batches
                        continue
                    try:
                        results = remote.result(f)
                    except Exception as exc:  # a worker died (BrokenProcessPool, KilledWorker): run the batch again
                        if not _lost_worker(exc) or tries.get(batch[0].index, 0) >= RETRIES:
                            raise
                        tries[batch[0].index] = tries.get(batch[0].index, 0) + 1
                        pending.appendleft(batch)
                        if own and isinstance(exc, cf.process.BrokenProcessPool):
                            restart()  # the pool is gone: everything in flight goes again
                        continue
                    yield from zip(batch, results, strict=True)
        finally:
            for f in inflight:
                f.cancel()
            if own:
                ex.shutdown(wait=False, cancel_futures=True)


def _lost_worker(exc: BaseException) -> bool:
    """A failure of the worker rather than of the task (those are not retried)."""
    name = type(exc).__name__
    return isinstance(exc, cf.process.BrokenProcessPool) or name in ("KilledWorker", "CommClosedError", "FutureCancelledError")


# ---------------------------------------------------------------------------- tables and figures
def _ci(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95 % t-interval of per-subject means."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return math.nan, math.nan, math.nan
    m = float(v.mean())
    if v.size < 2:
        return m, math.nan, math.nan
    h = float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return m, m - h, m + h


def _mean(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return sum(v) / len(v) if v else math.nan


def summarize(table: list[dict], grid: dict, by: list[str] | None = None) -> list[dict]:
    """Per combination of ``by`` (default: every grid parameter) and condition: success with a 95 % Wilson
    interval over trials, and for the other metrics the mean of per-subject means with a 95 % t-interval."""
    by = list(grid) if by is None else by
    groups: dict = {}
    for r in table:
        groups.setdefault((*(r[k] for k in by), r["condition"]), []).append(r)
    out = []
    for key, rows in sorted(groups.items(), key=lambda kv: tuple(str(x) if isinstance(x, str) else x for x in kv[0])):
        entry = dict(zip([*by, "condition"], key, strict=True))
        wins = sum(int(r["success"]) for r in rows)
        lo, hi = wilson_interval(wins, len(rows))
        entry.update(n_trials=len(rows), success=wins / len(rows), success_lo=lo, success_hi=hi)
        subjects = sorted({r["subject"] for r in rows})
        for metric in METRICS[1:]:
            per = np.array([_mean([float(r[metric]) for r in rows if r["subject"] == s]) for s in subjects])
            entry[metric], entry[f"{metric}_lo"], entry[f"{metric}_hi"] = _ci(per)
        out.append(entry)
    return out
