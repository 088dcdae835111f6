"""``dsguide study``, ``calibrate``, ``sweep`` and ``tune``: simulated participants, at scale."""

from __future__ import annotations

import csv
import math
import time

from .. import plot
from .._names import MIN_TEST_SUBJECTS
from .._progress import Progress
from .._threads import single_blas_thread
from ..errors import UserError
from ..io import atomic_write_json, atomic_write_text, check_new_outputs, check_writable_dir
from ..study.paper import compare_with_paper
from ..study.protocol import Population, finished_trials, n_trials, run_study
from ..study.replicates import agreement
from ..study.stats import analyze as analyze_tables
from ..study.stats import require_statistics
from ._common import JobResult, _stats_report, _use_agg, _write_dicts, load_scene

DASK_TIMEOUT_S = 10.0
"""How long ``--scheduler`` waits for the Dask scheduler to answer [s]."""


def study(
    out,
    *,
    subjects: int = 12,
    trials: int = 3,
    seed: int = 0,
    scene_path=None,
    population_path=None,
    jobs: int = 1,
    resume: bool = False,
    failed_time: str = "longest",
    scheduler: str | None = None,
    progress: Progress | None = None,
    replicates: int = 1,
) -> JobResult:
    """The paper's user study with simulated participants: ``trials.csv``, ``stats.json``, ``report.html``.

    Parameters
    ----------
    out : str or Path
        Output folder (``trials.csv`` grows there as trials finish).
    subjects, trials, seed : int
        Participants, trials per condition after the familiarisation trial, seed.
    scene_path : str or Path, optional
    population_path : str or Path, optional
        A population TOML file (default: the built-in population).
    jobs : int
        Worker processes.
    resume : bool
        Continue an interrupted study with the same parameters.
    failed_time : {"longest", "successful"}
        The failed-trial time rule (SPEC 14).
    scheduler : str, optional
        Address of a Dask scheduler: the blocks of trials run on its workers (extra ``cluster``).
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    replicates : int
        Run the study this many times, with the seeds ``seed, seed + 1, ...`` (the others in
        ``out/replicates/``), and report how often each of the paper's statements holds, with a 95 %
        interval (:mod:`dsguide.study.replicates`). The paper's task only.
    """
    if not (isinstance(replicates, int) and replicates >= 1):
        raise UserError(f"study: replicates must be a positive integer, got {replicates!r}")
    if replicates > 1 and scene_path is not None:
        raise UserError("study: --replicates compares with the paper's statements, which are about the paper's task (no --scene)")
    require_statistics()  # before the first trial, not after the last
    _use_agg()
    client, executor, workers = _dask(scheduler)  # before the folder: a wrong address leaves nothing behind
    out = check_writable_dir(out)
    population = Population.resolve(population_path)
    total = n_trials(subjects, trials)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2 + (replicates > 1)
    t0 = time.perf_counter()
    where = f"the Dask cluster at {scheduler}" if scheduler else f"{jobs} process(es)"
    folders = [out] + [out / "replicates" / f"seed_{seed + r}" for r in range(1, replicates)]
    kept = sum(finished_trials(f) for f in folders) if resume else 0  # what the resume keeps (said at the end)
    try:
        if resume and not kept:
            progress.note(f"nothing to resume in {out} (no trials there yet): a new study starts")
        with progress.stage(f"{total} trials ({subjects} subject{'s' * (subjects != 1)} x 4 conditions x (1 + {trials}) "
                            f"trials, {where})"):  # fmt: skip
            path = run_study(
                out,
                subjects=subjects,
                trials=trials,
                seed=seed,
                scene_path=scene_path,
                population=population,
                jobs=workers or jobs,
                resume=resume,
                progress=lambda done, n: progress.update(done, n, "trials"),
                executor=executor,
            )
        if replicates > 1:
            more = replicates - 1
            seeds = f"the seed {seed + 1}" if more == 1 else f"the seeds {seed + 1}..{seed + more}"
            with progress.stage(f"{more} replicate{'s' if more > 1 else ''} with {seeds}"):
                for r, folder in enumerate(folders[1:], start=1):
                    folder.mkdir(parents=True, exist_ok=True)
                    run_study(folder, subjects=subjects, trials=trials, seed=seed + r, population=population,
                              jobs=workers or jobs, resume=resume, executor=executor)  # fmt: skip
                    progress.update(r, replicates - 1, "replicates")
    finally:
        if client is not None:
            client.close()
    with progress.stage("statistics and report"):
        stats = analyze_tables(path, failed_time_rule=failed_time)
        stats["protocol"] = {
            "subjects": subjects,
            "trials_per_condition": trials,
            "seed": seed,
            "total_trials": total,
            "familiarisation_per_condition": 1,
            "wall_time_s": time.perf_counter() - t0,
        }
        stats["population"] = str(population_path or "textbook")
        paper = compare_with_paper(stats) if scene_path is None else None  # the paper's task only
        if paper:
            stats["paper_comparison"] = paper
        if replicates > 1:
            others = [compare_with_paper(analyze_tables(f / "trials.csv", failed_time_rule=failed_time)) for f in folders[1:]]
            seeds = [seed + r for r in range(replicates)]
            stats["paper_replicates"] = {"seeds": seeds, "statements": agreement([paper, *others])}
        atomic_write_json(out / "stats.json", stats)
        report, rows = _stats_report(
            stats,
            out,
            "dsguide study: simulated participants",
            f"{subjects} simulated novice{'s' * (subjects != 1)} ({stats['population']} population), {trials} "
            f"trial{'s' * (trials != 1)} per condition after one "
            "familiarisation trial each; VS with the tunnel off and the same constant stiffness as OL. Failed trials' times: "
            f"{failed_time} rule.",
            paper,
            stats.get("paper_replicates"),
        )
    if resume:
        rows.append(("resumed", f"{kept} of {total * replicates} trials were already in {out} and kept"))
    return JobResult([path, out / "stats.json", report], rows, stats)


def power(
    out,
    *,
    subjects=(6, 12, 24),
    replicates: int = 20,
    trials: int = 3,
    seed: int = 0,
    population_path=None,
    jobs: int = 1,
    resume: bool = False,
    progress: Progress | None = None,
) -> JobResult:
    """How many participants a real study needs: ``power.csv``, ``power.json``, ``power.png``.

    For each participant count, ``replicates`` simulated studies (seeds ``seed, seed + 1, ...``, each in
    ``out/n<N>/seed_<S>/``, resumable); the power of each of the paper's pairwise statements is the share
    of studies in which it holds (significant at 0.05 after Bonferroni, in the paper's direction), with a
    Wilson 95 % interval. The headline is :data:`~dsguide.study.replicates.POWER_PAIR`.

    Parameters
    ----------
    out : path
        Output folder (one study per count and seed below it; kept, so a rerun resumes).
    subjects : iterable of int
        Participant counts to try (each >= 2).
    replicates : int
        Simulated studies per count (>= 2).
    trials, seed, population_path
        As ``dsguide study``: trials per condition, the first seed, the population (name or TOML file).
    jobs : int
        Worker processes for each study.
    resume : bool
        Keep the studies already finished in ``out``.
    progress : Progress, optional

    Returns
    -------
    JobResult
        ``power.csv`` (count, statement, power, interval), ``power.json`` and the figure ``power.png``.
    """
    from ..study.replicates import POWER_PAIR, power_rows

    counts = sorted({int(n) for n in subjects})
    if not counts or counts[0] < MIN_TEST_SUBJECTS:
        raise UserError(f"power: subjects must be participant counts of at least {MIN_TEST_SUBJECTS} (the tests need "
                        f"them), got {list(subjects)!r}")  # fmt: skip
    if not (isinstance(replicates, int) and replicates >= 2):
        raise UserError(f"power: replicates must be an integer >= 2, got {replicates!r}")
    require_statistics()
    _use_agg()
    out = check_writable_dir(out)
    population = Population.resolve(population_path)
    earlier = sorted(out.glob("n*/seed_*/trials.csv"))
    if earlier and not resume:
        raise UserError(f"{out}: {len(earlier)} earlier power studies are there (e.g. {earlier[0].parent}); pass --resume "
                        "to continue them, or choose another --out")  # fmt: skip
    progress = progress or Progress(0, quiet=True)
    progress.total = len(counts) + 1
    by_n: dict[int, list[list[dict]]] = {}
    folders = {(n, r): out / f"n{n}" / f"seed_{seed + r}" for n in counts for r in range(replicates)}
    done = {key: finished_trials(f) for key, f in folders.items()} if resume else {}
    kept = sum(count == n_trials(key[0], trials) for key, count in done.items())
    partial = sum(count for key, count in done.items() if 0 < count < n_trials(key[0], trials))
    if resume and not any(done.values()):
        progress.note(f"nothing to resume in {out} (no studies there yet): new studies start")
    for n in counts:
        with progress.stage(f"{replicates} studies of {n} participants ({n_trials(n, trials)} trials each)"):
            by_n[n] = []
            for r in range(replicates):
                folder = folders[n, r]
                folder.mkdir(parents=True, exist_ok=True)
                path = run_study(folder, subjects=n, trials=trials, seed=seed + r, population=population, jobs=jobs,
                                 resume=resume)  # fmt: skip
                by_n[n].append(compare_with_paper(analyze_tables(path)))
                progress.update(r + 1, replicates, "studies")
    with progress.stage("power per statement, figure"):
        statements = [r["measure"] for r in by_n[counts[0]][0] if " vs " in r["measure"]]
        table = {m: power_rows(by_n, m) for m in statements}
        summary = {"population": str(population_path or "textbook"), "replicates": replicates, "trials": trials,
                   "seed": seed, "headline": POWER_PAIR, "power": table}  # fmt: skip
        json_path = atomic_write_json(out / "power.json", summary)
        csv_rows = [{"statement": m, **{k: v for k, v in row.items() if k != "interval"}, "low": row["interval"][0],
                     "high": row["interval"][1]} for m, rows_ in table.items() for row in rows_]  # fmt: skip
        csv_path = _write_dicts(out / "power.csv", csv_rows)
        from ..study.figures import plot_power

        fig_path = out / "power.png"
        plot.save_figure(plot_power(table, POWER_PAIR), fig_path, 130)
    rows = [(f"{POWER_PAIR}, {r['subjects']} participants",
             f"power {100 * r['power']:.0f} % [{100 * r['interval'][0]:.0f}, {100 * r['interval'][1]:.0f}] "
             f"({r['significant']} of {r['replicates']} studies)") for r in table.get(POWER_PAIR, [])]  # fmt: skip
    if resume:
        more = f", and {partial} trials of unfinished ones" if partial else ""
        rows.append(("resumed", f"{kept} of {len(folders)} studies were finished in {out} and kept{more}"))
    return JobResult([csv_path, json_path, fig_path], rows, summary)


def calibrate(
    logdir,
    out,
    *,
    scene_path=None,
    budget: int = 120,
    subjects: int = 40,
    seed: int = 0,
    progress: Progress | None = None,
    overwrite: bool = False,
    jobs: int = 1,
    start_path=None,
) -> JobResult:
    """Fit the simulated novices to recorded free-mode trials: ``population.toml``, ``calibration.json``, a figure.

    Parameters
    ----------
    logdir : str or Path
        Folder of free-mode trial logs with outcomes (e.g. the real study's ``real_study_free/logs``).
    out : str or Path
        Output folder.
    scene_path : str or Path, optional
        The task the logs were recorded on (default: the paper's).
    budget : int
        Evaluations of the fit's objective.
    subjects : int
        Simulated participants per evaluation (3 trials each).
    seed : int
    progress : Progress, optional
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    jobs : int
        Worker processes for the simulated participants (the result does not depend on it).
    start_path : str or Path, optional
        A population (name or TOML file) to start from: its unfitted fields are kept and its fitted values
        are the search's first candidate, each clipped to its search range (a note says which were; default: the
        textbook population with the literature co-contraction and carry).
    """
    from ..study.calibration import (
        FEATURES,
        FITTED,
        fitted_values,
        load_free_trials,
        population_toml,
        short_of_minimum,
        stall_counts,
    )
    from ..study.calibration import calibrate as fit
    from ..study.figures import plot_calibration

    _use_agg()
    scene = load_scene(scene_path)
    out = check_new_outputs(check_writable_dir(out), ("population.toml", "calibration.json"), overwrite)
    progress = progress or Progress(0, quiet=True)
    progress.total = 3
    with progress.stage(f"features of the recorded trials in {logdir}"):
        real = load_free_trials(logdir, scene)
    with progress.stage(f"fit ({budget} evaluations x {subjects} simulated participants x 3 trials, then a profile)"):
        from ..study.sweep import process_pool

        pool = process_pool(jobs) if jobs > 1 else None
        try:
            with single_blas_thread():
                start = Population.resolve(start_path) if start_path is not None else None
                result = fit(real, scene, budget=budget, subjects=subjects, seed=seed, executor=pool, start=start,
                             progress=lambda d, n: progress.update(d, n, "evaluations"))  # fmt: skip
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
    fitted = fitted_values(result.population)
    with progress.stage("population file, figure"):
        pop_path = atomic_write_text(out / "population.toml", population_toml(result, str(logdir)))
        summary = {
            "source": str(logdir),
            "scene": scene.name,
            "fitted": fitted,
            "objective": result.objective,
            "terms": result.terms,
            "fit": result.fit,
            "settings": result.settings,
            "history": result.history,
            "identifiability": result.identifiability,
            "real": result.real,
            "robot_stalls": {"recorded": stall_counts(result.real), "simulated": stall_counts(result.simulated)},
        }
        json_path = atomic_write_json(out / "calibration.json", summary)
        fig_path = out / "calibration.png"
        plot.save_figure(plot_calibration(result), fig_path, 130)
    rows = [("recorded trials", f"{len(real)} ({100 * result.fit['success']['real']:.0f} % successful)")]
    rows.append(("robot lag (measured, median)", f"{result.settings['robot_lag_s']:.3g} s"))
    rows += [(f"fitted {k}", f"{v:.4g}") for k, v in fitted.items()]
    rows.append(("objective D", f"{result.objective:.4g} ({result.settings['evaluations']} evaluations)"))
    pinned = [k for k, v in result.identifiability.items() if v["pinned"]]
    rows.append(("pinned by the data (profile)", f"{', '.join(pinned) or 'none'} of {len(result.identifiability)}"))
    one_sided = [k for k, v in result.identifiability.items() if v["shape"] == "one-sided"]
    if one_sided:
        rows.append(("pinned on one side only", ", ".join(one_sided)))
    for f in FEATURES:
        g = result.fit[f]
        if "ks_p" in g:
            rows.append((f"{f}: median recorded / simulated", f"{g['real_quartiles'][1]:.3g} / {g['sim_quartiles'][1]:.3g}  "
                         f"(KS D {g['ks_statistic']:.2f}, p {g['ks_p']:.2g})"))  # fmt: skip
    for rate, label in (("success", "success"), ("collision", "ended on a wall")):
        g = result.fit[rate]
        rows.append((f"{label} recorded / simulated", f"{100 * g['real']:.0f} % / {100 * g['sim']:.0f} %"))
    stalls = summary["robot_stalls"]
    rows.append(("robot stopped following its command", "  ".join(
        f"{who}: {s['failed'][0]} of {s['failed'][1]} failed, {s['successful'][0]} of {s['successful'][1]} successful"
        for who, s in stalls.items())))  # fmt: skip
    notes = [
        f"use it: dsguide study --population {pop_path}",
        f"fitted: {', '.join(FITTED)}; the response to guidance and the co-contraction keep their literature values",
    ]
    short = short_of_minimum(result.identifiability)
    if short:
        notes.append("the search stopped short of a minimum along " + ", ".join(f"{k} (D {-100 * v:.0f} % a step away)"
                     for k, v in short.items()) + f": raise --budget, or continue with --start {pop_path}")  # fmt: skip
    if "homing_pace" in result.identifiability and fitted["homing_distance"] == 0.0:
        notes.append("the fitted homing_distance is 0: no homing phase, so the fitted homing_pace has no effect")
    for name, (value, bound) in result.settings["start_clipped"].items():
        notes.append(f"--start's {name} {value:.4g} lies outside its search range: the search started from {bound:.4g}")
    share = {who: s["failed"][0] / max(1, s["failed"][1] + s["successful"][1]) for who, s in stalls.items()}  # of all trials
    if share["recorded"] > share["simulated"]:
        notes.append(f"the recorded robot stopped following its command in {stalls['recorded']['failed'][0]} failed trials: the "
                     "simulated one follows it (a lag), so the fit explains those failures by the person stopping "
                     "(docs/study.md, 'robot stalls')")  # fmt: skip
    return JobResult([pop_path, json_path, fig_path], rows, summary, notes)


def sweep(
    config_path,
    out,
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    overrides=(),
) -> JobResult:
    """A parameter sweep of the simulated study (``dsguide.study.sweep``): ``sweep.csv``, ``summary.csv``, ``sweep.png``.

    Parameters
    ----------
    config_path : str or Path
        The sweep's TOML file.
    out : str or Path
        Output folder.
    jobs : int
        Local worker processes (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``): the tasks run on its workers (extra ``cluster``).
    resume : bool
        Continue an interrupted sweep with the same parameters.
    progress : Progress, optional
    overrides : sequence of str
        ``table.key=value`` over the file (``sweep.subjects=4``, ``grid.beta=[0.5,1]``): what they set is part
        of the sweep's parameters, so a resume needs the same ones.
    """
    from ..study.figures import plot_sweep
    from ..study.sweep import SweepConfig, run_sweep, summarize

    _use_agg()
    config = SweepConfig.load(config_path, overrides)
    client, executor, workers = _dask(scheduler)  # before the folder: a wrong address leaves nothing behind
    out = check_writable_dir(out)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    n_tasks = len(config.tasks())
    where = f"the Dask cluster at {scheduler} ({workers} worker threads)" if scheduler else f"{jobs} process(es)"
    t0 = time.perf_counter()
    try:
        with progress.stage(f"{n_tasks} tasks x {config.trials} trials ({len(config.points())} grid points x "
                            f"{config.subjects} subjects x {len(config.conditions)} conditions) on {where}"):  # fmt: skip
            path = run_sweep(config, out, jobs=jobs, executor=executor, workers=workers, resume=resume,
                             progress=lambda d, n: progress.update(d, n, "tasks"))  # fmt: skip
    finally:
        if client is not None:
            client.close()
    wall = time.perf_counter() - t0
    with progress.stage("summary and figures"):
        with path.open(newline="") as fh:
            table = [
                {k: (v if k in ("condition", "outcome") else float(v)) for k, v in row.items()} for row in csv.DictReader(fh)
            ]
        by_point = summarize(table, config.grid)
        summary_path = _write_dicts(out / "summary.csv", by_point)
        marginals = {p: summarize(table, config.grid, by=[p]) for p in config.grid}
        fig_path = out / "sweep.png"
        plot.save_figure(plot_sweep(marginals, config.conditions), fig_path, 130)
        n_trials = len(table)
        summary = {
            "name": config.name,
            "trials": n_trials,
            "tasks": n_tasks,
            "wall_time_s": wall,
            "trials_per_second": n_trials / wall if wall > 0 else math.nan,
            "workers": workers or jobs,
            "marginals": marginals,
        }
        atomic_write_json(out / "sweep_summary.json", summary)
    rows = [
        ("trials", f"{n_trials} in {wall:.1f} s ({summary['trials_per_second']:.1f} per second on {workers or jobs} workers)")
    ]
    for p, entries in marginals.items():
        for c in config.conditions:
            cells = [f"{e[p]:g}: {100 * e['success']:.0f} %" for e in entries if e["condition"] == c]
            rows.append((f"success by {p} ({c})", "  ".join(cells)))
    return JobResult([path, summary_path, fig_path, out / "sweep_summary.json"], rows, summary)


def tune(
    config_path,
    out,
    *,
    n_trials: int,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: Progress | None = None,
    overrides=(),
) -> JobResult:
    """An Optuna search over the sweep's objective (``dsguide.study.tune``): ``tune.csv``, ``best.json``, ``tune.png``.

    Parameters
    ----------
    config_path : str or Path
        The tune's TOML file ([sweep] settings, [search] parameter = [low, high], optional [tune]).
    out : str or Path
        Output folder; the study's journal is kept there, and the same command continues it.
    n_trials : int
        Finished candidates to reach (a continued tune counts the ones it has).
    jobs : int
        Local worker processes for each candidate's participants (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``).
    progress : Progress, optional
    overrides : sequence of str
        ``table.key=value`` over the file (``search.k_perp=[600,2000]``, ``tune.objective="time_s"``).
    """
    from ..study.figures import plot_tune
    from ..study.tune import TuneConfig, run_tune

    _use_agg()
    config = TuneConfig.load(config_path, overrides)
    client, executor, workers = _dask(scheduler)  # before the folder: a wrong address leaves nothing behind
    out = check_writable_dir(out)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2
    where = f"the Dask cluster at {scheduler} ({workers} worker threads)" if scheduler else f"{jobs} process(es)"
    per = config.sweep.subjects * len(config.sweep.conditions) * config.sweep.trials
    t0 = time.perf_counter()
    pool = None
    try:
        if executor is None and jobs > 1:  # one pool for every candidate (not one each)
            from ..study.sweep import process_pool

            pool = process_pool(jobs)
            executor, workers = pool, jobs
        with progress.stage(f"{n_trials} candidates x {per} trials, then best and default on "
                            f"{config.holdout_subjects} new participants, on {where}"):  # fmt: skip
            result = run_tune(config, out, n_trials=n_trials, jobs=jobs, executor=executor, workers=workers,
                              progress=lambda d, n: progress.update(d, n, "candidates"))  # fmt: skip
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        if client is not None:
            client.close()
    wall = time.perf_counter() - t0
    with progress.stage("table and figure"):
        csv_path = _write_dicts(out / "tune.csv", result.trials)
        best_path = atomic_write_json(out / "best.json", {"best": result.best, "held_out": result.comparison})
        fig_path = out / "tune.png"
        fig = plot_tune(result.trials, config.search, config.objective, result.best, result.comparison, config.log)
        plot.save_figure(fig, fig_path, 130)
    c, d = result.comparison, result.comparison["difference"]
    scale, unit, pct = (100.0, " points", " %") if config.objective == "success" else (1.0, "", "")
    params = ", ".join(f"{k} = {v:.4g}" for k, v in sorted(result.best["params"].items()))
    rows = [
        ("candidates", f"{len(result.trials)} finished in {wall:.1f} s"),
        ("best", f"{params}: {config.objective} {scale * result.best['value']:.1f}{pct} on the tuning participants"),
        (
            "held out",
            f"{c['subjects']} new participants: best {scale * c['best']:.1f}{pct}, default {scale * c['default']:.1f}{pct} "
            f"({c['default_is']})",
        ),
        (
            "difference",
            f"{scale * d['mean']:+.1f}{unit}, 95 % paired bootstrap [{scale * d['low']:+.1f}, {scale * d['high']:+.1f}]",
        ),
    ]
    for m, e in c["metrics"].items():  # the other metrics on the same held-out trials
        if m != config.objective:
            k, md = (100.0, "%") if m == "success" else (1.0, ""), e["difference"]
            rows.append((f"  {m}", f"best {k[0] * e['best']:.3g}{k[1]} vs default {k[0] * e['default']:.3g}{k[1]}: "
                                   f"{k[0] * md['mean']:+.3g} [{k[0] * md['low']:+.3g}, {k[0] * md['high']:+.3g}]"))  # fmt: skip
    summary = {"wall_time_s": wall, "best": result.best, "held_out": c}
    notes = []
    if result.resumed:
        enough = f" (at least --trials {n_trials}; raise it to search further)" if result.resumed >= n_trials else ""
        notes.append(f"continued the tune in {out}: {result.resumed} candidates had finished before{enough}")
    return JobResult([csv_path, best_path, fig_path, result.paths["journal"]], rows, summary, notes)


def _dask(scheduler: str | None):
    """``(client, executor, worker threads)`` of the Dask scheduler at ``scheduler`` (the executor is the client),
    or ``(None, None, None)``."""
    if not scheduler:
        return None, None, None
    try:
        from distributed import Client
    except ImportError as exc:
        raise ImportError('--scheduler needs Dask\'s distributed scheduler: pip install "dsguide[cluster]"') from exc
    try:
        client = Client(scheduler, timeout=DASK_TIMEOUT_S)
    except OSError as exc:
        raise OSError(f"no Dask scheduler reachable at {scheduler} ({exc})") from exc
    except (ValueError, TypeError) as exc:  # not an address at all (http://..., a bare word)
        raise UserError(f"--scheduler {scheduler!r} is not a Dask scheduler's address ({exc}); e.g. tcp://host:8786") from exc
    return client, client, max(1, sum(client.nthreads().values()))  # run_study/run_sweep drive the client's own futures
