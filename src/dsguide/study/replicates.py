"""A simulated study is a sample too: the same protocol with other seeds (replicates), how often each of the
paper's statements holds, and how many participants a real study needs (power).

A replicate is the whole study (new participants drawn from the population, new orders, new trials) with
the seed ``seed + r``. Over ``R`` replicates a statement of :func:`~dsguide.study.paper.compare_with_paper`
holds in ``k``; its agreement is ``k / R`` with a Wilson 95 % interval. The power of a test at ``n``
participants is the share of replicates of an ``n``-participant study in which it is significant.
"""

from __future__ import annotations

import math

from .figures import wilson_interval

__all__ = ["POWER_PAIR", "agreement", "power_rows"]

POWER_PAIR = "execution time: OL vs VS"
"""The statement the power analysis is about: the paper's weakest difference (p = 0.04), VS faster than OL."""


def _held(comparisons: list[list[dict]], measure: str) -> tuple[int, int, float, float]:
    """How many of ``comparisons`` (each a :func:`compare_with_paper` list) agree on ``measure``: k, their number
    and the Wilson 95 % interval of the share."""
    hits = [next((r["agrees"] for r in rows if r["measure"] == measure), False) for rows in comparisons]
    k, n = int(sum(hits)), len(hits)
    return (k, n, *wilson_interval(k, n))


def agreement(comparisons: list[list[dict]]) -> list[dict]:
    """Per statement, over replicates (each a :func:`compare_with_paper` list): ``measure``, ``agrees`` (k),
    ``replicates`` (R), ``share`` and its Wilson 95 % ``interval``, in the statements' order."""
    if not comparisons:
        return []
    order = [r["measure"] for r in comparisons[0]]
    out = []
    for measure in order:
        k, n, lo, hi = _held(comparisons, measure)
        out.append({"measure": measure, "agrees": k, "replicates": n, "share": k / n, "interval": [lo, hi]})
    return out


def power_rows(by_subjects: dict[int, list[list[dict]]], statement: str = POWER_PAIR) -> list[dict]:
    """The power of ``statement`` per number of participants: ``subjects``, ``significant`` (k), ``replicates``,
    ``power`` and its Wilson 95 % ``interval``."""
    rows = []
    for n in sorted(by_subjects):
        k, R, lo, hi = _held(by_subjects[n], statement)
        rows.append({"subjects": n, "significant": k, "replicates": R, "power": k / R if R else math.nan, "interval": [lo, hi]})
    return rows
