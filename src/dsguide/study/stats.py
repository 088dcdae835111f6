"""The paper's statistical pipeline (section 3.4, SPEC 14) on tidy study data, with pingouin.

Per metric: per-subject means per condition; Shapiro-Wilk per condition; if every condition
is normal, a repeated-measures ANOVA with Mauchly's test (Greenhouse-Geisser corrected p
where sphericity fails), else Friedman; Bonferroni-corrected pairwise post-hoc tests
(paired t after the ANOVA, Wilcoxon signed-rank after Friedman: :func:`signed_rank_test`, exact
with ties too). alpha = 0.05; p < 0.1 is a tendency.
Marks: ``**`` p < 0.01, ``*`` p < 0.05, ``+`` p < 0.1.

pingouin is an optional extra (``pip install "dsguide[study]"``).
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections import defaultdict

import numpy as np
from scipy import stats

from .._names import MIN_TEST_SUBJECTS
from ..errors import UserError
from .tables import CONDITIONS, TableError, read_preferences, read_questionnaires, read_trials

__all__ = ["ALPHA", "FAILED_TIME_RULES", "TENDENCY", "analyze", "analyze_metric", "analyze_trials", "mark", "signed_rank_test",
           "subject_means"]  # fmt: skip

ALPHA = 0.05
"""Significance level."""
TENDENCY = 0.1
"""p below this (and not below ALPHA) is reported as a tendency."""
FAILED_TIME_RULES = ("longest", "successful")
"""How a failed trial's execution time counts: the longest time of the same subject and
condition (or of the condition when all of the subject's trials failed; the reference
implementation), or not at all (successful trials only)."""


def _pingouin():
    require_statistics()
    import pingouin

    return pingouin


def require_statistics() -> None:
    """Raise an ``ImportError`` that names the extra when the statistics' libraries (pandas, pingouin) are
    missing: the study jobs call it before their first trial, not after the last."""
    for module in ("pandas", "pingouin"):
        try:
            __import__(module)
        except ImportError as exc:
            raise ImportError(f"the statistics need {module}: pip install 'dsguide[study]'") from exc


def _col(row, *names):
    for n in names:  # pingouin renamed its columns in 0.7 (p-unc -> p_unc, ...)
        if n in row:
            return row[n]
    raise KeyError(names)


def _sphericity(aov, holds: bool) -> dict:
    """Mauchly's test of an ``rm_anova`` row; two conditions have one difference, so sphericity holds by itself
    (pingouin then reports no test: W = 1, p = 1)."""
    if not any(k in aov for k in ("W_spher", "W-spher")):
        return {"W": 1.0, "p": 1.0, "holds": True}
    return {"W": float(_col(aov, "W_spher", "W-spher")), "p": float(_col(aov, "p_spher", "p-spher")), "holds": holds}


def mark(p) -> str:
    """``**`` p < 0.01, ``*`` p < 0.05, ``+`` p < 0.1, else empty."""
    if p is None or not math.isfinite(p):
        return ""
    return "**" if p < 0.01 else "*" if p < ALPHA else "+" if p < TENDENCY else ""


def subject_means(trials: list[dict], metric: str, failed_time_rule: str = "longest") -> dict:
    """Per-subject means per condition: ``{subject: {condition: mean}}`` (NaN where undefined)."""
    if failed_time_rule not in FAILED_TIME_RULES:
        raise UserError(f"failed_time_rule must be one of {FAILED_TIME_RULES}, got {failed_time_rule!r}")
    groups = defaultdict(list)
    for r in trials:
        groups[(r["subject"], r["condition"])].append(r)
    by_condition = defaultdict(list)
    for r in trials:
        if metric == "time_s" and r["success"] and math.isfinite(r[metric]):
            by_condition[r["condition"]].append(r[metric])
    out = defaultdict(dict)
    for (s, c), rows in groups.items():
        if metric == "success":
            out[s][c] = sum(r["success"] for r in rows) / len(rows)
            continue
        vals = [r[metric] for r in rows if math.isfinite(r[metric]) and (metric != "time_s" or r["success"])]
        if metric == "time_s" and failed_time_rule == "longest":
            longest = max(vals) if vals else (max(by_condition[c]) if by_condition[c] else math.nan)
            vals = vals + [longest] * sum(1 for r in rows if not r["success"])
        out[s][c] = statistics.fmean(vals) if vals else math.nan
    return dict(out)


def analyze_metric(means: dict, conditions) -> dict:
    """Normality, omnibus test and post hoc for per-subject means ``{subject: {condition: value}}``.

    Subjects with a missing condition are left out (complete cases, as repeated measures need).
    """
    pg = _pingouin()
    import pandas as pd  # the study extra, with pingouin

    conditions = list(conditions)
    complete = {s: v for s, v in means.items() if all(c in v and math.isfinite(v[c]) for c in conditions)}
    result = {
        "conditions": conditions,
        "n_subjects": len(complete),
        "means": {c: statistics.fmean(v[c] for v in complete.values()) if complete else math.nan for c in conditions},
        "sds": {c: statistics.stdev(v[c] for v in complete.values()) if len(complete) > 1 else math.nan for c in conditions},
    }
    if len(complete) < MIN_TEST_SUBJECTS:
        result.update(test=None, reason=f"needs at least {MIN_TEST_SUBJECTS} complete subjects, got {len(complete)}")
        return result
    Y = np.array([[v[c] for c in conditions] for v in complete.values()])
    residual = Y - Y.mean(axis=1, keepdims=True) - Y.mean(axis=0, keepdims=True) + Y.mean()
    if float(np.abs(residual).max()) <= 1e-12 * max(1.0, float(np.abs(Y).max())):
        result.update(test=None, reason="no variation beyond the subject and condition means: the tests are undefined")
        return result
    df = pd.DataFrame([{"subject": s, "condition": c, "value": v[c]} for s, v in complete.items() for c in conditions])
    normality = {}
    for c in conditions:
        x = df.loc[df.condition == c, "value"].to_numpy()
        if float(x.max() - x.min()) == 0.0:
            normality[c] = {"W": math.nan, "p": math.nan, "normal": False}  # constant: not testable
            continue
        w, p = stats.shapiro(x)  # what pingouin.normality calls, without its n > 3 assertion
        normality[c] = {"W": float(w), "p": float(p), "normal": bool(p > ALPHA)}
    result["normality"] = normality
    parametric = all(n["normal"] for n in normality.values())
    if parametric:
        aov = pg.rm_anova(df, dv="value", within="condition", subject="subject", correction=True, detailed=False).iloc[0]
        spher = bool(aov.get("sphericity", True))
        p_unc = float(_col(aov, "p_unc", "p-unc"))
        p_gg = float(_col(aov, "p_GG_corr", "p-GG-corr")) if "p_GG_corr" in aov or "p-GG-corr" in aov else p_unc
        result.update(
            test="rm_anova",
            statistic=float(aov["F"]),
            df=[float(aov["ddof1"]), float(aov["ddof2"])],
            p_uncorrected=p_unc,
            sphericity=_sphericity(aov, spher),
            epsilon_gg=float(aov["eps"]) if "eps" in aov else 1.0,
            p=p_unc if spher else p_gg,
            corrected=not spher,
        )
    else:
        fr = pg.friedman(df, dv="value", within="condition", subject="subject").iloc[0]
        result.update(
            test="friedman",
            statistic=float(fr["Q"]),
            df=[float(fr["ddof1"])],
            p=float(_col(fr, "p_unc", "p-unc")),
            corrected=False,
        )
    if parametric:
        post = pg.pairwise_tests(df, dv="value", within="condition", subject="subject", padjust="bonf", parametric=True)
        pairs = [
            {
                "A": row["A"],
                "B": row["B"],
                "test": "paired t",
                "statistic": float(row["T"]),
                "p_uncorrected": float(_col(row, "p_unc", "p-unc")),
                "p": float(_col(row, "p_corr", "p-corr", "p_unc", "p-unc")),  # one pair: nothing to correct
            }
            for _, row in post.iterrows()
        ]
    else:
        pairs = _wilcoxon_posthoc(Y, conditions)
    for pair in pairs:
        pair["mark"] = mark(pair["p"])
    result["posthoc"] = pairs
    result["mark"] = mark(result["p"])
    return result


EXACT_SIGNED_RANK_MAX_N = 13
"""Up to this many pairs, a Wilcoxon signed-rank test of data with ties or zero differences enumerates all
``2^n`` sign patterns (the exact distribution); without ties, or beyond, ``scipy.stats.wilcoxon`` decides
(its exact distribution, or its normal approximation), as its default method does."""


def signed_rank_test(x, y) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test of the paired samples ``x`` and ``y``: ``(W, p)``.

    Zero differences are dropped and tied absolute differences share their mean rank, as in
    ``scipy.stats.wilcoxon``; ``W = min(R+, R-)``. With ``n <= EXACT_SIGNED_RANK_MAX_N``
    pairs and ties or zeros, ``p`` is exact: the share of the ``2^n`` equally likely sign patterns whose ``R+``
    is at least as far into either tail as the observed one (doubled, at most 1). That is the p that
    ``scipy.stats.wilcoxon`` (>= 1.15) computes for tied data by its generic permutation test, one
    statistic per pattern (about a second for 12 pairs); here it takes a millisecond. Otherwise scipy's
    own p, as its default method chooses.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    d_all = x - y
    d = d_all[d_all != 0.0]
    n = d.size
    if n == 0:
        return 0.0, 1.0
    ranks = stats.rankdata(np.abs(d))
    tied = n < d_all.size or np.unique(ranks).size < n
    if not tied or d_all.size > EXACT_SIGNED_RANK_MAX_N:  # scipy's exact distribution or its normal approximation
        res = stats.wilcoxon(x, y)
        return float(res.statistic), float(res.pvalue)
    total = float(ranks.sum())
    r_plus = float(ranks[d > 0].sum())
    signs = (np.arange(2**n)[:, None] >> np.arange(n)) & 1  # every sign pattern, one per row
    null = signs @ ranks  # R+ under each pattern
    slack = 1e-9 * total  # sums of half ranks are exact in floating point; the slack only guards rounding
    upper = np.count_nonzero(null >= r_plus - slack) / null.size
    lower = np.count_nonzero(null <= r_plus + slack) / null.size
    return min(r_plus, total - r_plus), min(1.0, 2.0 * min(upper, lower))


def _wilcoxon_posthoc(Y: np.ndarray, conditions: list) -> list[dict]:
    """Bonferroni-corrected pairwise signed-rank tests of the columns of ``Y`` (subjects x conditions), in
    pingouin's order (pairs of the conditions sorted alphabetically)."""
    col = {c: j for j, c in enumerate(conditions)}
    pairs = list(itertools.combinations(sorted(conditions), 2))
    out = []
    for a, b in pairs:
        w, p = signed_rank_test(Y[:, col[a]], Y[:, col[b]])
        out.append({"A": a, "B": b, "test": "wilcoxon", "statistic": w, "p_uncorrected": p, "p": min(1.0, p * len(pairs))})
    return out


def analyze_trials(trials: list[dict], metrics, *, failed_time_rule: str = "longest", conditions=CONDITIONS) -> dict:
    """The trials part of ``stats.json`` (success rates and every metric's tests) for rows as :func:`read_trials`
    returns them: the pipeline :func:`analyze` runs, and :mod:`~dsguide.study.bootstrap` runs on resamples."""
    present = [c for c in conditions if any(r["condition"] == c for r in trials)]
    subjects = {r["subject"] for r in trials}
    out = {
        "conditions": present,
        "n_subjects": len(subjects),
        "n_trials": len(trials),
        "failed_time_rule": failed_time_rule,
        "alpha": ALPHA,
        "tendency": TENDENCY,
    }
    rates = subject_means(trials, "success")
    out["success_rate"] = {
        c: {
            "share_of_trials": statistics.fmean(r["success"] for r in trials if r["condition"] == c),
            "n_trials": sum(1 for r in trials if r["condition"] == c),
            "subject_mean": statistics.fmean(v[c] for v in rates.values() if c in v),
            "subject_sd": statistics.stdev(v[c] for v in rates.values() if c in v) if len(rates) > 1 else math.nan,
        }
        for c in present
    }
    out["metrics"] = {m: analyze_metric(subject_means(trials, m, failed_time_rule), present) for m in metrics}
    return out


def analyze(
    trials_path,
    questionnaires_path=None,
    preferences_path=None,
    *,
    failed_time_rule: str = "longest",
    conditions=CONDITIONS,
    table: tuple[list[dict], list[str]] | None = None,
) -> dict:
    """Run the whole pipeline on tidy CSV files; returns the ``stats.json`` content (schema in ``docs/study.md``).
    ``table``: the trials as :func:`read_trials` already returned them from ``trials_path`` (not read again)."""
    trials, metrics = table if table is not None else read_trials(trials_path, conditions)
    subjects = sorted({r["subject"] for r in trials})
    q = prefs = None
    if questionnaires_path:  # every table is read and checked before any statistics
        q = read_questionnaires(questionnaires_path, conditions)
        _same_subjects(q, subjects, questionnaires_path, trials_path)
    if preferences_path:
        prefs = read_preferences(preferences_path, conditions)
        _same_subjects(prefs, subjects, preferences_path, trials_path)
    if failed_time_rule not in FAILED_TIME_RULES:
        raise UserError(f"failed_time_rule must be one of {FAILED_TIME_RULES}, got {failed_time_rule!r}")
    out = analyze_trials(trials, metrics, failed_time_rule=failed_time_rule, conditions=conditions)
    present = out["conditions"]
    if q is not None:
        qs = {"tlx": analyze_metric(_by_subject(q, "tlx"), present)}
        guided = [c for c in present if c != "FR"]  # GQ judges the guidance: free mode excluded
        for name in ("q1", "q2", "q3"):
            if any(name in r for r in q):
                qs[name] = analyze_metric(_by_subject(q, name), guided)
        out["questionnaires"] = qs
    if prefs is not None:
        out["preferences"] = {c: sum(p["preferred"] == c for p in prefs) / len(prefs) for c in conditions}
    return out


def _same_subjects(rows: list[dict], subjects: list[str], path, trials_path) -> None:
    """Every subject of a questionnaire or preference table must have trials (cross-table consistency)."""
    unknown = sorted({r["subject"] for r in rows} - set(subjects))
    if unknown:
        shown = ", ".join(repr(u) for u in unknown[:5]) + (" ..." if len(unknown) > 5 else "")
        raise TableError(f"{path}: subject(s) {shown} have no trials in {trials_path} ({len(subjects)} subjects there)")


def _by_subject(rows, key) -> dict:
    out = defaultdict(dict)
    for r in rows:
        if key in r:
            out[r["subject"]][r["condition"]] = r[key]
    return dict(out)
