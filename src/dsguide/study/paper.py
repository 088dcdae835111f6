"""The paper's published user-study results (Xue, Michel & Lee, section 3.4 and Fig. 7), for comparison.

Only what the paper states is here: the success rates per condition (read from Fig. 7a), and the
tests of section 3.4 — which omnibus tests were significant and which pairs differed. The paper
gives no means for time and jerk in its text (bar plots only); the recorded free-mode trials
(``real_study_free``) give the free-mode time: 14.8 s (SD 7.0) over the 16 successful trials.
"""

from __future__ import annotations

import math

__all__ = ["PAPER", "compare_with_paper"]

PAPER = {
    "success_rate": {"VS": 0.93, "OL": 0.77, "FL": 0.73, "FR": 0.53},
    "time_s": {
        "test": "friedman",
        "p": 0.0013064,
        # pairs the paper reports as different (VS faster in each)
        "pairs": {("FR", "VS"): 0.003, ("OL", "VS"): 0.04, ("FL", "VS"): 0.003},
        "fastest": "VS",
        "free_mode_mean_s": 14.78,
    },
    "jerk": {
        "test": "friedman",
        "p": 0.003,
        # "all the three guidance conditions reduced the jerk compared to the free mode", none among them
        "pairs": {("FR", "VS"): None, ("FR", "OL"): None, ("FL", "FR"): None},
        "highest": "FR",
    },
}
"""What the paper reports (p-values where it gives them; ``None``: significant, value not given)."""


def _pairs(metric_stats: dict, alpha: float) -> set[frozenset]:
    return {frozenset((r["A"], r["B"])) for r in metric_stats.get("posthoc", []) if r["p"] < alpha}


def compare_with_paper(stats: dict, alpha: float = 0.05) -> list[dict]:
    """Rows ``{measure, paper, simulation, agrees}`` comparing a study's ``stats.json`` with :data:`PAPER`.

    Parameters
    ----------
    stats : dict
        What :func:`dsguide.study.stats.analyze` returns (``stats.json``).
    alpha : float
        Significance level of the simulated study's tests.
    """
    conds = ("VS", "OL", "FL", "FR")
    rows = []
    sr = stats["success_rate"]
    sim_rate = {c: sr[c]["share_of_trials"] for c in conds}
    for c in conds:
        rows.append(
            {
                "measure": f"success rate {c}",
                "paper": f"{100 * PAPER['success_rate'][c]:.0f} %",
                "simulation": f"{100 * sim_rate[c]:.0f} %",
                "agrees": abs(sim_rate[c] - PAPER["success_rate"][c]) <= 0.15,
            }
        )
    ranked = sorted(conds, key=lambda c: -sim_rate[c])
    rows.append(
        {
            "measure": "highest success",
            "paper": "VS",
            "simulation": "=".join(c for c in conds if math.isclose(sim_rate[c], sim_rate[ranked[0]])),
            "agrees": math.isclose(sim_rate["VS"], sim_rate[ranked[0]]),
        }
    )
    for metric, label in (("time_s", "execution time"), ("jerk", "jerk")):
        m = stats["metrics"][metric]
        paper = PAPER[metric]
        means = m["means"]
        if "p" not in m or any(c not in means for c in conds):  # too few participants for the tests
            rows.append({"measure": f"{label}: tests", "paper": "see the paper", "simulation": m.get("reason", "no test"),
                         "agrees": False})  # fmt: skip
            continue
        extreme = min(conds, key=lambda c: means[c]) if metric == "time_s" else max(conds, key=lambda c: means[c])
        expected = "VS" if metric == "time_s" else "FR"
        word = "fastest" if metric == "time_s" else "highest"
        rows.append(
            {
                "measure": f"{label}: omnibus, {word}",  # one name whichever test ran: replicates are matched by it
                "paper": f"p = {paper['p']:.2g}, {expected}",
                "simulation": f"p = {m['p']:.2g} ({m['test']}), {extreme}",
                "agrees": (m["p"] < alpha) == (paper["p"] < alpha) and extreme == expected,
            }
        )
        sig = _pairs(m, alpha)
        for pair, p in paper["pairs"].items():
            key = frozenset(pair)
            a, b = pair
            rows.append(
                {
                    "measure": f"{label}: {a} vs {b}",
                    "paper": "differ" + (f" (p = {p:g})" if p else ""),
                    "simulation": ("differ" if key in sig else "no difference") + f" ({a} {means[a]:.3g}, {b} {means[b]:.3g})",
                    "agrees": key in sig
                    and (
                        (metric == "time_s" and means["VS"] <= min(means[a], means[b]))
                        or (metric == "jerk" and means["FR"] >= max(means[a], means[b]))
                    ),
                }
            )
        guided = [c for c in conds if c != "FR"]
        if metric == "jerk":
            among = [frozenset((a, b)) for i, a in enumerate(guided) for b in guided[i + 1 :]]
            rows.append(
                {
                    "measure": "jerk: among the guided conditions",
                    "paper": "no difference",
                    "simulation": "no difference" if not any(p in sig for p in among) else "differ",
                    "agrees": not any(p in sig for p in among),
                }
            )
    return rows
