"""A real study is a sample of people: how often would its conclusions hold with other people like them?

The participant bootstrap (Efron & Tibshirani 1993, ch. 6) draws ``n`` of a study's participants with
replacement, each with all of their trials, and runs the whole analysis of :func:`~dsguide.study.stats.analyze_trials`
on the draw (a participant drawn twice counts as two). Over ``B`` draws it counts how often each test is
significant (the omnibus test of every metric and every Bonferroni-corrected pair) and, for the paper's task,
how often each of the paper's statements (:func:`~dsguide.study.paper.compare_with_paper`) holds, each with
a Wilson 95 % interval. With ``n`` above the study's own size it asks what a larger study of the same
population would likely have found; with ``n`` the study's size, how firm its own findings are.

The draws come from one :class:`numpy.random.Generator` seeded with ``seed``: the same table, ``B``, ``n``
and seed give the same result.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..errors import UserError
from .figures import wilson_interval
from .paper import compare_with_paper
from .replicates import agreement
from .stats import ALPHA, analyze_trials

__all__ = ["MIN_RESAMPLES", "bootstrap", "describe", "resample_subjects", "significant_tests"]

MIN_RESAMPLES = 10
"""Fewest draws :func:`bootstrap` accepts (a share of fewer says little)."""


def resample_subjects(trials: list[dict], n: int, rng: np.random.Generator) -> list[dict]:
    """``n`` participants drawn with replacement, each with all of their trials; the ``j``-th draw of subject
    ``s`` is renamed ``"j:s"`` so that a participant drawn twice is two participants to the tests."""
    by_subject = defaultdict(list)
    for r in trials:
        by_subject[r["subject"]].append(r)
    subjects = sorted(by_subject)
    drawn = rng.integers(0, len(subjects), size=n)
    return [{**r, "subject": f"{j}:{subjects[i]}"} for j, i in enumerate(drawn) for r in by_subject[subjects[i]]]


def significant_tests(stats: dict, alpha: float = ALPHA) -> dict[tuple[str, str], bool]:
    """``{(metric, "omnibus" | "A vs B"): significant}`` of one analysis (a test that could not run: not significant)."""
    out = {}
    for metric, r in stats["metrics"].items():
        out[(metric, "omnibus")] = bool(r.get("p") is not None and r["p"] < alpha)
        for pair in r.get("posthoc", []):
            out[(metric, f"{pair['A']} vs {pair['B']}")] = bool(pair["p"] < alpha)
    return out


def bootstrap(
    trials: list[dict],
    metrics,
    *,
    resamples: int,
    subjects: int | None = None,
    seed: int = 0,
    failed_time_rule: str = "longest",
    paper: bool = False,
    progress=None,
) -> dict:
    """The participant bootstrap of a study's trials (rows as :func:`~dsguide.study.tables.read_trials` returns them).

    Parameters
    ----------
    trials : list of dict
    metrics : list of str
        The metric columns to test.
    resamples : int
        Draws ``B`` (at least :data:`MIN_RESAMPLES`).
    subjects : int, optional
        Participants per draw (default: as many as the study has; at least 3, what the tests need).
    seed : int
    failed_time_rule : {"longest", "successful"}
    paper : bool
        Also count the paper's statements (the table is of the paper's task and conditions).
    progress : Progress, optional
        Counts draws.

    Returns
    -------
    dict
        ``resamples``, ``subjects``, ``seed``, ``tests`` (per metric and test: ``metric``, ``test``,
        ``significant`` k, ``share`` and its Wilson 95 % ``interval``; the study's own outcome is not among
        them), and with ``paper``: ``statements`` (as :func:`~dsguide.study.replicates.agreement`) and
        ``agree_counts`` (how many statements held in each draw).
    """
    if not (isinstance(resamples, int) and resamples >= MIN_RESAMPLES):
        raise UserError(f"bootstrap: the number of draws (--bootstrap) must be an integer of at least {MIN_RESAMPLES}, "
                        f"got {resamples!r}")  # fmt: skip
    n_study = len({r["subject"] for r in trials})
    if n_study < 3:
        raise UserError(f"bootstrap: the table has {n_study} participant(s); drawing from them needs at least 3 (what the "
                        "paired tests need)")  # fmt: skip
    n = n_study if subjects is None else subjects
    if not (isinstance(n, int) and n >= 3):
        raise UserError(f"bootstrap: participants per draw (--subjects) must be an integer of at least 3 (what the paired "
                        f"tests need), got {n!r}")  # fmt: skip
    if not (isinstance(seed, int) and seed >= 0):
        raise UserError(f"bootstrap: seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(seed)
    counts: dict[tuple[str, str], int] = defaultdict(int)
    comparisons = []
    for b in range(resamples):
        stats = analyze_trials(resample_subjects(trials, n, rng), metrics, failed_time_rule=failed_time_rule)
        for key, hit in significant_tests(stats).items():
            counts[key] += hit
        if paper:
            comparisons.append(compare_with_paper(stats))
        if progress is not None:
            progress.update(b + 1, resamples, "resamples")
    tests = []
    for (metric, test), k in sorted(counts.items(), key=lambda kv: (metrics.index(kv[0][0]), kv[0][1] != "omnibus", kv[0][1])):
        lo, hi = wilson_interval(k, resamples)
        tests.append({"metric": metric, "test": test, "significant": k, "share": k / resamples, "interval": [lo, hi]})
    out = {"resamples": resamples, "subjects": n, "study_subjects": n_study, "seed": seed, "tests": tests}
    if paper:
        held = [sum(r["agrees"] for r in rows) for rows in comparisons]
        out["statements"] = agreement(comparisons)
        out["agree_counts"] = held
        out["agree_median"] = float(np.median(held))
        out["agree_range_90"] = [float(np.percentile(held, 5)), float(np.percentile(held, 95))]
    return out


def describe(result: dict) -> str:
    """One line: the draws and, for the paper's task, how many statements held (median, 90 % range)."""
    text = f"{result['resamples']} draws of {result['subjects']} of the {result['study_subjects']} participants"
    if "agree_counts" in result:
        lo, hi = result["agree_range_90"]
        n = len(result["statements"])
        text += f": {result['agree_median']:.0f} of {n} statements hold (median; 90 % of draws {lo:.0f}-{hi:.0f})"
    return text
