"""dsguide's jobs: what each command does, callable and testable from Python.

The command line (:mod:`dsguide.cli`) only parses arguments, calls one of these and prints
what it returns. Each job checks its outputs can be written before any long work, writes
its files atomically, shows progress for every stage and returns a :class:`JobResult`.

===================  ===================================================  ====================
job                  what                                                 module
===================  ===================================================  ====================
:func:`info`         versions, the backend, the scheduler, the SDK        ``jobs.environment``
:func:`demo`         the paper's task (or a scene): learn, guide, report  ``jobs.motion``
:func:`guidance`     the VSDS guidance figures of a scene                 ``jobs.motion``
:func:`learn_files`  learn from demonstration files                       ``jobs.motion``
:func:`study`        the user study with simulated participants           ``jobs.simulated``
:func:`calibrate`    fit the simulated novices to recorded trials         ``jobs.simulated``
:func:`sweep`        the simulated study over a parameter grid            ``jobs.simulated``
:func:`tune`         an Optuna search over the sweep's parameters        ``jobs.simulated``
:func:`teleop`       a device in the live loop                            ``jobs.live``
:func:`serve`        the browser app                                      ``jobs.live``
:func:`export`       a trial log as MCAP or rosbag2                       ``jobs.live``
:func:`metrics`      per-trial metrics of a folder of trial logs          ``jobs.tables``
:func:`analyze`      the paper's statistics on tidy tables                ``jobs.tables``
:func:`lasa`         the LASA handwriting benchmark                       ``jobs.benchmark``
===================  ===================================================  ====================

The shared pieces (:class:`JobResult`, the scene and output checks, the study report) are in
``jobs._common``; the demo's summaries, report rows and figures in ``jobs.figures``.
"""

from __future__ import annotations

from .._names import TELEOP_CONTROLLERS
from ._common import (
    CONTROLLER_CONDITIONS,
    GRID_POINTS,
    METRICS_COLUMNS,
    RELEASE_OFFSET,
    RELEASE_SECONDS,
    TUNNEL_THRESHOLDS,
    JobResult,
    load_scene,
)
from .benchmark import lasa
from .environment import info
from .figures import guidance_summary, motion_summary
from .live import export, serve, teleop
from .motion import demo, guidance, learn_files
from .simulated import DASK_TIMEOUT_S, calibrate, power, study, sweep, tune
from .tables import analyze, metrics

__all__ = [
    "CONTROLLER_CONDITIONS",
    "DASK_TIMEOUT_S",
    "GRID_POINTS",
    "METRICS_COLUMNS",
    "RELEASE_OFFSET",
    "RELEASE_SECONDS",
    "TELEOP_CONTROLLERS",
    "TUNNEL_THRESHOLDS",
    "JobResult",
    "analyze",
    "calibrate",
    "demo",
    "export",
    "guidance",
    "guidance_summary",
    "info",
    "lasa",
    "learn_files",
    "load_scene",
    "metrics",
    "motion_summary",
    "power",
    "serve",
    "study",
    "sweep",
    "teleop",
    "tune",
]
