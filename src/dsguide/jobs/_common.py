"""Shared by the jobs: the job result, the constants, the scene and figure helpers, the report of a study's statistics."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import plot
from .._progress import Progress
from ..demos import Demonstration
from ..errors import UserError
from ..io import atomic_write_text, check_new_outputs, check_writable_dir
from ..report import write_report
from ..robots import ROBOTS, make_follower
from ..scene import Scene, default_scene
from ..study.bootstrap import describe as describe_bootstrap
from ..study.bootstrap import significant_tests
from ..study.figures import plot_study
from ..teleop.scenarios import scene_demonstrations

GRID_POINTS = 20
"""Starts per axis of the convergence grid over the workspace."""
GRID_CHUNK = 40
"""Starts checked at once by the convergence stage (between two progress updates)."""
RELEASE_SECONDS = 25.0
"""Simulated time of the release test in :func:`guidance_summary` [s]."""
RELEASE_OFFSET = 0.5
"""The release test starts this many kernel widths off the path."""
TUNNEL_THRESHOLDS = (0.3, 0.7)
"""The wide and the narrow tunnel of the tunnel figure (the ends of eq. 13's range)."""
REPRODUCTION_DT = 0.01
"""RK4 step of the reproduction check of :func:`motion_summary` [s]."""
CONTROLLER_CONDITIONS = {"VSDS": "VS", "EnergyTank": "VS", "FlowController": "FL", "ImpedanceController": "OL", "FreeMode": "FR"}
"""Study condition of a log whose ``# meta:`` has no ``condition`` (by its controller)."""
METRICS_COLUMNS = (
    "subject",
    "condition",
    "trial",
    "success",
    "outcome",
    "onset_s",
    "time_s",
    "movement_time_s",
    "jerk",
    "log_dimensionless_jerk",
    "effort",
    "opposition",
    "file",
)
"""Columns of the table :func:`metrics` writes (the tidy trials format ``analyze`` reads)."""
DEFAULT_SUBJECT = "1"
"""Subject of a log whose ``# meta:`` names none (:func:`metrics` says how many it gave it)."""


@dataclass
class JobResult:
    """What a job wrote and the numbers it reports.

    Attributes
    ----------
    outputs : list of Path
        Files written (the report first, when there is one).
    rows : list of (label, value)
        The summary table the command prints.
    summary : dict
        JSON-ready numbers (what ``metrics.json`` / ``stats.json`` hold).
    notes : list of str
        What the user should know (defaults used, files skipped).
    """

    outputs: list[Path] = field(default_factory=list)
    rows: list[tuple] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def load_scene(path=None) -> Scene:
    """A scene file, or the paper's task when ``path`` is None.

    Parameters
    ----------
    path : str or Path, optional
    """
    return Scene.load(path) if path else default_scene()


def _use_agg() -> None:
    import matplotlib

    matplotlib.use("Agg")


def _save(figures: list, obj, path: Path, caption: str, dpi: int = 150) -> None:
    """Save a figure (:func:`dsguide.plot.save_figure`) and record ``(file name, caption)`` for the report."""
    plot.save_figure(obj, path, dpi)
    figures.append((path.name, caption))


# ---------------------------------------------------------------- summaries


def _start_figures(command: str, scene_path, out, progress: Progress | None, stages: int, *, dims=(2,), outputs=(),
                   overwrite: bool = False):  # fmt: skip
    """Read the scene (of a dimension the job draws), check the output folder (no earlier ``outputs`` in it
    unless ``overwrite``), count the stages."""
    _use_agg()
    scene = load_scene(scene_path)
    if scene.dim not in dims:
        raise UserError(f"{scene.source}: dsguide {command} draws 2-D figures; this scene is {scene.dim}-D")
    out = check_new_outputs(check_writable_dir(out), outputs, overwrite)
    progress = progress or Progress(0, quiet=True)
    progress.total = stages + (0 if scene.builtin else 1)
    return scene, out, progress


def _expert_demonstrations(scene: Scene, progress: Progress, robot=None) -> list[Demonstration] | None:
    """The expert's demonstration of a scene file's waypoints; None (the built-in one) for the default task."""
    if scene.builtin:
        return None
    with progress.stage("the simulated expert demonstrates the scene's waypoints"):
        return scene_demonstrations(scene, robot=robot)


def _robot_factory(robot: str, scene: Scene):
    """``None`` for the ideal follower, else a builder of the named robot (built once here: a missing
    package or an unreachable start fails before the long work)."""
    if robot not in ROBOTS:
        raise UserError(f"unknown robot {robot!r}; expected one of {list(ROBOTS)}")
    if robot == "ideal":
        return None
    arm = make_follower(robot, scene)
    arm.reset(scene.starts["default"])
    if hasattr(arm, "check_reach"):  # every place a trial starts or must get to
        arm.check_reach({f"start {name!r}": p for name, p in scene.starts.items()}, 1e-4)  # a trial starts exactly there
        arm.check_reach({"goal": scene.goal}, scene.goal_tolerance)  # within the goal's own tolerance
    return lambda sc: make_follower(robot, sc)


def _robot_summary(results: dict) -> dict | None:
    """Tracking error and cost per tick of a simulated robot over the scenarios' trials (None: ideal)."""
    stats = [tr.log.meta["robot"] for r in results.values() for tr in r.trials.values() if "robot" in tr.log.meta]
    if not stats:
        return None
    return {
        "follower": stats[0]["follower"],
        "trials": len(stats),
        "ticks": int(sum(s["ticks"] for s in stats)),
        "tracking_error_rms_mm": float(np.sqrt(np.mean([s["tracking_error_rms_mm"] ** 2 for s in stats]))),
        "tracking_error_max_mm": float(max(s["tracking_error_max_mm"] for s in stats)),
        "tick_cost_median_us": float(np.median([s["tick_cost_median_us"] for s in stats])),
        "collisions": sorted(
            {tr.log.meta["collision"] for r in results.values() for tr in r.trials.values() if "collision" in tr.log.meta}
        ),
    }


def _mean_sd(mean: float, sd: float) -> str:
    """``mean (SD)``; a dash for what no complete subject defines, the SD left out for one subject."""
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.3g} ({sd:.2g})" if math.isfinite(sd) else f"{mean:.3g}"


def _stats_report(
    stats: dict,
    out: Path,
    title: str,
    intro: str,
    paper: list | None = None,
    replicates: dict | None = None,
    *,
    bootstrap: dict | None = None,
    who: str = "simulation",
) -> tuple[Path, list]:
    plot_study(stats, out / "study.png")
    conds = stats["conditions"]
    header = ("measure", *conds, "test")
    rows = [
        (
            "success rate [%] (share of trials)",
            *(f"{100 * stats['success_rate'][c]['share_of_trials']:.0f}" for c in conds),
            "",
        )
    ]
    groups = list(stats["metrics"].items()) + list(stats.get("questionnaires", {}).items())
    for name, r in groups:
        cells = [_mean_sd(r["means"][c], r["sds"][c]) if c in r["conditions"] else "" for c in conds]
        test = f"{r['test']} p={r['p']:.3g}{r.get('mark', '')}" if r.get("test") else r.get("reason", "")
        rows.append((f"{name}: mean (SD)", *cells, test))
    if "preferences" in stats:
        rows.append(("preferred [%]", *(f"{100 * stats['preferences'].get(c, 0.0):.0f}" for c in conds), ""))
    sections = []
    if paper:
        agree = sum(r["agrees"] for r in paper)
        text = (
            f"The {who} agree{'s' if who == 'simulation' else ''} with {agree} of the paper's {len(paper)} statements "
            "(success within 15 points; the same significant pairs, in the same direction, at p < 0.05). The paper "
            "gives no means for time and jerk."
        )
        columns: tuple = ("statement", "paper", who, "agrees")
        table = [(r["measure"], r["paper"], r["simulation"], "yes" if r["agrees"] else "no") for r in paper]
        if replicates:
            by = {r["measure"]: r for r in replicates["statements"]}
            R = len(replicates["seeds"])
            text += (f" A simulated study is a sample too: the last column is how often each statement holds over {R} "
                     f"replicates of the whole study (seeds {replicates['seeds'][0]}-{replicates['seeds'][-1]}), with a "
                     "Wilson 95 % interval.")  # fmt: skip
            columns = (*columns, f"agrees in {R} replicates")
            table = [(*row, _share(by.get(row[0]))) for row in table]
        if bootstrap and "statements" in bootstrap:
            by = {r["measure"]: r for r in bootstrap["statements"]}
            lo, hi = bootstrap["agree_range_90"]
            text += (f" The last column is how often each statement holds in {bootstrap['resamples']} draws of "
                     f"{bootstrap['subjects']} of these {bootstrap['study_subjects']} participants with replacement "
                     f"(the participant bootstrap, Wilson 95 % interval); a draw agrees with {bootstrap['agree_median']:.0f} "
                     f"statements at the median, {lo:.0f}-{hi:.0f} in 90 % of the draws.")  # fmt: skip
            columns = (*columns, f"holds in {bootstrap['resamples']} draws of {bootstrap['subjects']}")
            table = [(*row, _share(by.get(row[0]))) for row in table]
        sections.append({"heading": "Against the paper (Xue, Michel & Lee, section 3.4 and Fig. 7)", "text": text,
                         "columns": columns, "table": table})  # fmt: skip
    if bootstrap:
        shares = [_share({**r, "agrees": r["significant"], "replicates": bootstrap["resamples"]}) for r in bootstrap["tests"]]
        own = significant_tests(stats)
        sections.append({
            "heading": "Participant bootstrap",
            "text": (f"{bootstrap['resamples']} draws of {bootstrap['subjects']} participants with replacement from the "
                     f"{bootstrap['study_subjects']} here (seed {bootstrap['seed']}), each analysed as the table is: how often "
                     "each test is significant (p < 0.05, Bonferroni-corrected pairs), with a Wilson 95 % interval. A draw "
                     "repeats people, so it varies less than a new sample would: a share says how firm a finding of this "
                     "study is, not the power of a new one (a difference the study does not find can still recur in many "
                     "draws). A participant without every condition is left out of a test, as in the study's own."),
            "columns": ("metric", "test", "significant here", "significant in"),
            "table": [(r["metric"], r["test"], {True: "yes", False: "no"}.get(own.get((r["metric"], r["test"])), "-"), share)
                      for r, share in zip(bootstrap["tests"], shares, strict=True)],
        })  # fmt: skip
    report = write_report(
        out / "report.html",
        title,
        [
            {
                "heading": "Results (paper Fig. 7)",
                "text": intro,
                "columns": header,
                "table": rows,
                "figures": [
                    (
                        "study.png",
                        "Means with standard deviations (success: 95 % Wilson interval of the share of trials); "
                        "brackets: Bonferroni post hoc after an omnibus effect, ** p<0.01, * p<0.05, + p<0.1.",
                    )
                ],
            },
            *sections,
        ],
    )
    printed = [
        (r[0], "  ".join(f"{c} {v}" for c, v in zip(conds, r[1:-1], strict=True)) + (f"  [{r[-1]}]" if r[-1] else ""))
        for r in rows
    ]
    if paper:
        printed.append(("agrees with the paper", f"{sum(r['agrees'] for r in paper)} of {len(paper)} statements (report.html)"))
        if replicates:
            held = sum(r["share"] > 0.5 for r in replicates["statements"])
            printed.append((f"over {len(replicates['seeds'])} replicates", f"{held} of {len(paper)} statements hold in most"))
    if bootstrap:
        printed.append(("participant bootstrap", describe_bootstrap(bootstrap) + " (report.html)"))
    return report, printed


def _share(row: dict | None) -> str:
    """``k / R (share %, [low, high] %)`` of a replicated statement (or a test over bootstrap draws)."""
    if row is None:
        return ""
    lo, hi = row["interval"]
    return f"{row['agrees']} / {row['replicates']} ({100 * row['share']:.0f} %, [{100 * lo:.0f}, {100 * hi:.0f}] %)"


def _write_dicts(path: Path, rows: list[dict]) -> Path:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [])
    w.writeheader()
    w.writerows(rows)
    return atomic_write_text(path, buf.getvalue())
