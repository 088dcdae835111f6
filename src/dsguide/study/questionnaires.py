"""NASA-TLX scoring (Hart & Staveland 1988) and the GQ guidance-quality scale (SPEC 14)."""

from __future__ import annotations

import itertools
import math

from ..errors import UserError

__all__ = ["GQ_VALUES", "TLX_PAIRS", "TLX_SCALES", "score_tlx"]

TLX_SCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
"""The six NASA-TLX sub-scales, each rated 0-100."""
TLX_PAIRS = tuple(itertools.combinations(TLX_SCALES, 2))
"""The 15 pairwise comparisons, in this order (``pair_01`` = mental vs physical, ...)."""
GQ_VALUES = (0.0, 1.25, 2.5, 3.75, 5.0)
"""The GQ answers from "absolutely no" to "absolutely yes"."""


def score_tlx(ratings: dict, choices=None) -> float:
    """NASA-TLX workload, 0-100.

    Parameters
    ----------
    ratings : dict
        The six sub-scale ratings (0-100).
    choices : sequence of 15 str, optional
        For each pair of :data:`TLX_PAIRS`, the sub-scale chosen as the larger contributor.
        Without them the raw (unweighted) TLX, the mean of the ratings, is returned; with
        them the weighted TLX ``sum(w_i r_i) / 15`` where ``w_i`` counts how often sub-scale
        ``i`` was chosen.

    Raises
    ------
    ValueError
        For a missing or out-of-range rating, a wrong number of choices, or a choice that is
        not one of its pair.
    """
    r = {}
    for s in TLX_SCALES:
        if s not in ratings:
            raise UserError(f"missing TLX rating '{s}'")
        v = float(ratings[s])
        if not (math.isfinite(v) and 0 <= v <= 100):
            raise UserError(f"TLX rating '{s}' must lie in [0, 100], got {ratings[s]!r}")
        r[s] = v
    if choices is None:
        return sum(r.values()) / len(TLX_SCALES)
    choices = list(choices)
    if len(choices) != len(TLX_PAIRS):
        raise UserError(f"the weighted TLX needs {len(TLX_PAIRS)} pairwise choices, got {len(choices)}")
    weights = dict.fromkeys(TLX_SCALES, 0)
    for k, ((a, b), c) in enumerate(zip(TLX_PAIRS, choices, strict=True), start=1):
        if c not in (a, b):
            raise UserError(f"pair_{k:02d} compares {a} and {b}; the choice {c!r} is neither")
        weights[c] += 1
    return sum(weights[s] * r[s] for s in TLX_SCALES) / len(TLX_PAIRS)
