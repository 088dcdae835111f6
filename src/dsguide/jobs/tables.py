"""``dsguide metrics`` and ``dsguide analyze``: recorded trials to tables and the paper's statistics."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from .._progress import Progress
from ..errors import UserError
from ..io import atomic_write_json, atomic_write_text, check_new_output, check_new_outputs, check_writable_dir
from ..scene import Scene
from ..study.bootstrap import bootstrap as participant_bootstrap
from ..study.paper import compare_with_paper
from ..study.stats import analyze as analyze_tables
from ..study.tables import read_trials
from ..teleop.metrics import trial_metrics
from ..teleop.trial import TrialLog
from ._common import CONTROLLER_CONDITIONS, DEFAULT_SUBJECT, METRICS_COLUMNS, JobResult, _stats_report, _use_agg


def metrics(
    logdir,
    out,
    *,
    scene_path=None,
    condition: str | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> JobResult:
    """Per-trial metrics (SPEC 14) of every ``*.csv`` trial log in ``logdir``, written to ``out`` atomically.

    The subject, condition and trial come from each log's ``# meta:`` line; a log without
    a condition takes it from its controller, or from ``condition``; a log without a
    subject gets :data:`DEFAULT_SUBJECT`, and one without a trial number its position in
    the folder (the notes say how many). With ``scene_path`` every log is scored against
    that scene's boxes, goal and time limit; otherwise the log's own outcome is used.
    Every log is read before anything is written: a bad log leaves no partial table.

    Parameters
    ----------
    logdir : str or Path
        Folder of trial logs.
    out : str or Path
        Output CSV; never replaced unless ``overwrite``.
    scene_path : str or Path, optional
    condition : str, optional
        For logs that name none.
    overwrite : bool
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    """
    logdir = Path(logdir)
    if not logdir.is_dir():
        raise UserError(f"{logdir}: not a folder of trial logs")
    files = sorted(logdir.glob("*.csv"))
    if not files:
        raise UserError(f"{logdir}: no trial logs (*.csv)")
    out = Path(out)
    if out.resolve().parent == logdir.resolve() and out.suffix == ".csv":
        raise UserError(f"{out}: the output would be read as a trial log next time; write it outside {logdir}")
    check_new_output(out, overwrite)
    scene = Scene.load(scene_path) if scene_path else None
    progress = progress or Progress(0, quiet=True)
    progress.total = 1
    defaults_used = {"subject": 0, "trial": 0, "condition": 0}
    rows = []
    with progress.stage(
        f"scoring {len(files)} trial log{'s' * (len(files) != 1)}" + (f" against {scene_path}" if scene_path else "")
    ):
        for i, f in enumerate(files, start=1):
            log = TrialLog.load(f)
            try:
                m = trial_metrics(log, scene=scene)
            except ValueError as exc:
                raise UserError(f"{f}: {exc}") from exc
            meta = log.meta
            cond = meta.get("condition") or CONTROLLER_CONDITIONS.get(meta.get("controller", "")) or condition
            if cond is None:
                raise UserError(f"{f}: no condition in the '# meta:' line and no known controller; pass --condition")
            if "condition" not in meta:
                defaults_used["condition"] += 1
            for key in ("subject", "trial"):
                if key not in meta:
                    defaults_used[key] += 1
            rows.append(
                {
                    "subject": meta.get("subject", DEFAULT_SUBJECT),
                    "condition": cond,
                    "trial": meta.get("trial", i),
                    "file": f.name,
                    **m,
                    "success": int(m["success"]),
                }
            )
            progress.update(i, len(files), "logs")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(METRICS_COLUMNS)
    for row in rows:
        w.writerow(["" if isinstance(row[c], float) and not math.isfinite(row[c]) else row[c] for c in METRICS_COLUMNS])
    atomic_write_text(out, buf.getvalue())
    notes = []
    if defaults_used["subject"]:
        notes.append(f"{defaults_used['subject']} log(s) name no subject: given subject {DEFAULT_SUBJECT!r}")
    if defaults_used["trial"]:
        notes.append(f"{defaults_used['trial']} log(s) have no trial number: numbered by their position in the folder")
    if defaults_used["condition"]:
        notes.append(f"{defaults_used['condition']} log(s) name no condition: taken from the controller or --condition")
    n_ok = sum(r["success"] for r in rows)
    summary = {"n_logs": len(rows), "n_success": n_ok, "scored_against": scene.source if scene else "the logs' outcomes"}
    return JobResult([out], [("trial logs", len(rows)), ("successful", n_ok)], summary, notes)


def analyze(
    trials_path,
    out,
    *,
    questionnaires=None,
    preferences=None,
    failed_time: str = "longest",
    paper: bool = False,
    bootstrap: int = 0,
    subjects: int | None = None,
    seed: int | None = None,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> JobResult:
    """The paper's statistics (SPEC 14) on tidy CSV tables: ``stats.json``, ``study.png``, ``report.html``.

    Parameters
    ----------
    trials_path : str or Path
        The trials table.
    out : str or Path
        Output folder.
    questionnaires, preferences : str or Path, optional
        The questionnaire and preference tables.
    failed_time : {"longest", "successful"}
    paper : bool
        The table is of the paper's task: compare it with the paper's statements (``paper_comparison``).
    bootstrap : int
        Draws of the participant bootstrap (:mod:`dsguide.study.bootstrap`; 0: none): how often each test
        (and with ``paper`` each statement) holds with ``subjects`` participants like these.
    subjects : int, optional
        Participants per bootstrap draw (default: as many as the table has).
    seed : int, optional
        Seed of the bootstrap's draws (default 0).
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    overwrite : bool
        Replace the results of an earlier run in ``out`` (refused by default: ``--force``).
    """
    _use_agg()
    for name, given in (("--subjects", subjects), ("--seed", seed)):
        if given is not None and not bootstrap:
            raise UserError(f"analyze: {name} is a setting of the participant bootstrap; give --bootstrap B as well")
    out = check_new_outputs(check_writable_dir(out), ("stats.json", "report.html"), overwrite)
    progress = progress or Progress(0, quiet=True)
    progress.total = 2 + bool(bootstrap)
    with progress.stage("reading the tables and testing (normality, omnibus, post hoc)"):
        table = read_trials(trials_path)  # once: the bootstrap draws from the same rows
        stats = analyze_tables(trials_path, questionnaires, preferences, failed_time_rule=failed_time, table=table)
        comparison = None
        if paper:
            missing = [m for m in ("time_s", "jerk") if m not in stats["metrics"]] + [
                c for c in ("VS", "OL", "FL", "FR") if c not in stats["conditions"]]  # fmt: skip
            if missing:
                raise UserError(f"analyze --paper: {trials_path} has no {', '.join(missing)}; the paper's statements are "
                                "about its four conditions' success, execution time (time_s) and jerk")  # fmt: skip
            comparison = stats["paper_comparison"] = compare_with_paper(stats)
    if bootstrap:
        trials, metrics = table
        n = subjects or stats["n_subjects"]
        with progress.stage(f"participant bootstrap: {bootstrap} draws of {n} participants"):
            stats["bootstrap"] = participant_bootstrap(
                trials, metrics, resamples=bootstrap, subjects=subjects, seed=0 if seed is None else seed,
                failed_time_rule=failed_time, paper=paper, progress=progress,
            )  # fmt: skip
    with progress.stage("writing stats.json, the figure and the report"):
        atomic_write_json(out / "stats.json", stats)
        report, rows = _stats_report(
            stats, out, "dsguide analyze", f"{stats['n_subjects']} subjects, {stats['n_trials']} trials from {trials_path}.",
            comparison, bootstrap=stats.get("bootstrap"), who="data",
        )  # fmt: skip
    return JobResult([out / "stats.json", report], rows, stats)
