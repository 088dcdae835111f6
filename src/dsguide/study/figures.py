"""The user-study figure (paper Fig. 7): bars of means with standard deviations and significance marks."""

from __future__ import annotations

import math

import numpy as np

from ..plot import save_figure
from .stats import TENDENCY

__all__ = ["WILSON_Z", "plot_calibration", "plot_power", "plot_study", "plot_sweep", "plot_tune", "wilson_interval"]

LABELS = {
    "success": "success rate [%]",
    "time_s": "execution time [s]",
    "jerk": "jerk [m/s$^3$]",
    "effort": r"effort $\int |u_h|^2 dt$ [N$^2$s]",
    "opposition": r"opposition [N$^2$s]",
    "log_dimensionless_jerk": "log dimensionless jerk",
    "tlx": "NASA-TLX",
}
COLORS = {"VS": "tab:blue", "FL": "tab:orange", "OL": "tab:green", "FR": "tab:gray"}
WILSON_Z = 1.959963984540054
"""z of the 95 % Wilson interval drawn on the success rates."""


def wilson_interval(successes: float, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (within [0, 1], unlike mean +- SD)."""
    if n <= 0:
        return math.nan, math.nan
    if successes >= n:  # the closed forms, without rounding: (n / (n + z^2), 1) and (0, z^2 / (n + z^2))
        return n / (n + z * z), 1.0
    if successes <= 0:
        return 0.0, z * z / (n + z * z)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _bars(ax, result: dict, label: str, scale: float = 1.0, errors=None):
    conds = result["conditions"]
    means = [result["means"][c] * scale for c in conds]
    if errors is None:
        sds = [result["sds"][c] * scale if math.isfinite(result["sds"][c]) else 0.0 for c in conds]
        yerr = sds
    else:  # asymmetric (lower, upper) intervals
        yerr = np.array([[m - lo * scale, hi * scale - m] for m, (lo, hi) in zip(means, errors, strict=True)]).T
        sds = list(yerr[1])
    x = np.arange(len(conds))
    ax.bar(x, means, yerr=yerr, capsize=4, color=[COLORS.get(c, "tab:purple") for c in conds], alpha=0.85)
    ax.set_xticks(x, conds)
    ax.set_ylabel(label)
    finite = [(m, s) for m, s in zip(means, sds, strict=True) if math.isfinite(m)]
    span = max((abs(m) + s for m, s in finite), default=1.0) or 1.0  # brackets in units of the data's span
    level = max(max((m + s for m, s in finite), default=0.0), 0.0) + 0.05 * span
    omnibus = result.get("p")
    for pair in result.get("posthoc", []) if omnibus is not None and omnibus < TENDENCY else []:  # post hoc only after an effect
        if not pair["mark"]:
            continue
        i, j = conds.index(pair["A"]), conds.index(pair["B"])
        tick = 0.02 * span
        ax.plot([i, i, j, j], [level, level + tick, level + tick, level], color="black", lw=0.8)
        ax.text((i + j) / 2, level + 1.2 * tick, pair["mark"], ha="center", va="bottom", fontsize=9)
        level += 0.15 * span  # room for the mark above the bracket before the next one
    test = result.get("test")
    if test:
        ax.set_title(f"{test.replace('_', ' ')}: p = {result['p']:.3g} {result.get('mark', '')}", fontsize=9)
    low = min((m - s for m, s in finite), default=0.0)
    ax.set_ylim(min(0.0, low - 0.05 * span), level + 0.05 * span)


def _legend_entries(axes) -> tuple[list, list]:
    """The handles and labels of the first of ``axes`` that has any (a panel without data has none)."""
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            return handles, labels
    return [], []


def plot_study(stats: dict, path) -> None:
    """Write the figure: success rate, then every analysed metric and questionnaire."""
    import matplotlib.pyplot as plt

    panels = [("success", None)] + list(stats["metrics"].items())
    panels += [(q, r) for q, r in stats.get("questionnaires", {}).items()]
    n = len(panels)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), constrained_layout=True, squeeze=False)
    for ax, (name, result) in zip(axs.ravel(), panels, strict=False):
        if name == "success":
            conds = stats["conditions"]
            rates = stats["success_rate"]
            result = {
                "conditions": conds,
                "means": {c: rates[c]["share_of_trials"] for c in conds},
                "sds": {c: 0.0 for c in conds},
            }
            intervals = []
            for c in conds:
                trials, share = rates[c].get("n_trials", 0), rates[c]["share_of_trials"]
                intervals.append(wilson_interval(share * trials, trials) if trials else (share, share))
            _bars(ax, result, LABELS["success"] + " (95 % Wilson)", scale=100.0, errors=intervals)
        else:
            _bars(ax, result, LABELS.get(name, name))
    for ax in axs.ravel()[n:]:
        ax.axis("off")
    save_figure(fig, path, dpi=130)


def plot_calibration(result):
    """The calibrated population against the recorded trials: histograms (top) and quantile-quantile plots (bottom).

    One panel pair (histogram over its quantile-quantile plot) per feature of
    :data:`~dsguide.study.calibration.FEATURES` plus the success rate and the search's progress, in two bands
    of pairs; each QQ panel names its Kolmogorov-Smirnov statistic and p-value (its goodness of fit).
    """
    import matplotlib.pyplot as plt

    from .calibration import FEATURES

    feats = list(FEATURES)
    cols = (len(feats) + 2) // 2  # the features and the success rate, in two bands
    fig, grid = plt.subplots(4, cols, figsize=(3.0 * cols, 11.0), constrained_layout=True)

    def pair(k: int):
        """The histogram and QQ axes of the k-th panel pair."""
        band, j = divmod(k, cols)
        return grid[2 * band, j], grid[2 * band + 1, j]

    for k in range(len(feats) + 1, 2 * cols):  # no empty panels
        for ax in pair(k):
            ax.remove()
    for k, f in enumerate(feats):
        label = FEATURES[f][0]
        real = np.array([r[f] for r in result.real], float)
        sim = np.array([r[f] for r in result.simulated], float)
        real, sim = real[np.isfinite(real)], sim[np.isfinite(sim)]
        ax, qq = pair(k)
        if real.size and sim.size:
            bins = np.histogram_bin_edges(np.concatenate([real, sim]), bins=12)
            ax.hist(sim, bins=bins, density=True, alpha=0.5, color="tab:blue", label="simulated")
            ax.hist(real, bins=bins, density=True, histtype="step", lw=2, color="k", label="recorded")
        ax.set_title(f"{label}\n(trials: {real.size} recorded, {sim.size} simulated)", fontsize=8)  # each panel its own n
        ax.tick_params(labelsize=8)
        ax = qq
        if real.size and sim.size:
            q = np.linspace(0.05, 0.95, 19)
            a, b = np.quantile(real, q), np.quantile(sim, q)
            lo, hi = min(a.min(), b.min()), max(a.max(), b.max())
            ax.plot([lo, hi], [lo, hi], color="0.6", lw=1)
            ax.plot(a, b, "o", ms=3.5, color="tab:blue")
            fit = result.fit[f]
            ax.set_title(f"KS D = {fit['ks_statistic']:.2f}, p = {fit['ks_p']:.2g}", fontsize=8)
        ax.set_xlabel("recorded quantiles", fontsize=8)
        ax.set_ylabel("simulated quantiles", fontsize=8)
        ax.tick_params(labelsize=8)
    s = result.fit["success"]
    ax, progress = pair(len(feats))
    ax.bar([0, 1], [100 * s["real"], 100 * s["sim"]], color=["0.3", "tab:blue"])
    for x, (k, n) in enumerate(((s["real"] * s["n_real"], s["n_real"]), (s["sim"] * s["n_sim"], s["n_sim"]))):
        lo, hi = wilson_interval(k, n)
        ax.errorbar([x], [100 * k / n], yerr=[[100 * (k / n - lo)], [100 * (hi - k / n)]], color="k", capsize=4)
    ax.set_xticks([0, 1], ["recorded", "simulated"], fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_title("success rate [%] (95 % Wilson)", fontsize=9)
    ax = progress
    best = np.minimum.accumulate(result.history)
    ax.plot(best, color="tab:blue")
    if best[0] > 10 * best[-1] > 0:  # a cold start falls by decades; a warm one by percent, read better linear
        ax.set_yscale("log")
    ax.set_xlabel("evaluation", fontsize=8)
    ax.set_title("objective D (best so far)", fontsize=9)
    ax.tick_params(labelsize=8)
    handles, labels = _legend_entries(grid[0])
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=9, frameon=False)
    return fig


def plot_power(table: dict, headline: str):
    """Power (share of simulated studies in which a statement holds) against the number of participants,
    one line per pairwise statement of the paper, the headline bold; bands are Wilson 95 % intervals."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 3.8), constrained_layout=True)
    counts: set = set()
    for measure, rows in table.items():
        counts.update(r["subjects"] for r in rows)
        n = np.array([r["subjects"] for r in rows], float)
        p = 100 * np.array([r["power"] for r in rows], float)
        lo = 100 * np.array([r["interval"][0] for r in rows], float)
        hi = 100 * np.array([r["interval"][1] for r in rows], float)
        bold = measure == headline
        line = ax.plot(n, p, "o-", lw=2.2 if bold else 1.0, ms=5 if bold else 3, label=measure, alpha=1.0 if bold else 0.7,
                       zorder=3 if bold else 2)  # fmt: skip
        if bold:
            ax.fill_between(n, lo, hi, color=line[0].get_color(), alpha=0.2, lw=0, zorder=1)
    ax.axhline(80, color="0.5", ls="--", lw=0.8)
    ax.text(ax.get_xlim()[0], 81, " 80 %", fontsize=7, color="0.4", va="bottom")
    ax.set_xlabel("participants")
    ax.set_xticks(sorted(counts))
    ax.set_ylabel("power [%] (statement holds)")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    fig.legend(fontsize=7, loc="outside right center", frameon=False)
    return fig


def plot_sweep(marginals: dict, conditions, metrics=("success", "time_s", "effort")):
    """Effect of each swept parameter (columns) on success, time and effort (rows), one line per condition.

    ``marginals[parameter]`` is :func:`~dsguide.study.sweep.summarize` grouped by that parameter
    alone (pooled over the others); bands are the 95 % intervals (Wilson for success, t over
    per-subject means otherwise).
    """
    import matplotlib.pyplot as plt

    params = list(marginals)
    fig, axes = plt.subplots(len(metrics), len(params), figsize=(3.6 * len(params), 2.6 * len(metrics)),
                             constrained_layout=True, squeeze=False)  # fmt: skip
    for j, p in enumerate(params):
        for i, metric in enumerate(metrics):
            ax = axes[i, j]
            for c in conditions:
                rows = sorted((r for r in marginals[p] if r["condition"] == c), key=lambda r: r[p])
                if not rows:
                    continue
                x = np.array([r[p] for r in rows], float)
                scale = 100.0 if metric == "success" else 1.0
                y = scale * np.array([r[metric] for r in rows], float)
                lo = scale * np.array([r[f"{metric}_lo"] for r in rows], float)
                hi = scale * np.array([r[f"{metric}_hi"] for r in rows], float)
                ax.plot(x, y, "o-", color=COLORS.get(c), label=c, ms=4)
                ax.fill_between(x, lo, hi, color=COLORS.get(c), alpha=0.2, lw=0)
            if i == len(metrics) - 1:
                ax.set_xlabel(p, fontsize=9)
            if j == 0:
                ax.set_ylabel(LABELS.get(metric, metric), fontsize=9)
            if metric == "success":
                ax.set_ylim(0, 105)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
    handles, labels = _legend_entries(axes[0])
    fig.legend(handles, labels, loc="outside lower center", ncol=len(conditions), fontsize=9, frameon=False)
    return fig


def plot_tune(trials: list[dict], search: dict, objective: str, best: dict, comparison: dict, log=()):
    """A tune at a glance: each candidate's score in order with the best so far (left); the candidates over
    the first two searched parameters (``log``: on a log axis), coloured by score, the best one ringed
    (right); the held-out comparison with the default in the title."""
    import matplotlib.pyplot as plt

    scale = 100.0 if objective == "success" else 1.0
    label = LABELS.get(objective, objective)
    maximize = comparison["direction"] == "maximize"
    values = scale * np.array([t[objective] for t in trials], float)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    numbers = [t["number"] for t in trials]
    a.plot(numbers, values, "o", ms=4, color="tab:blue", alpha=0.7, label="candidate")
    running = np.maximum.accumulate(values) if maximize else np.minimum.accumulate(values)
    a.step(numbers, running, where="post", color="k", lw=1.2, label="best so far")
    a.set_xlabel("candidate", fontsize=9)
    a.set_ylabel(label, fontsize=9)
    a.legend(fontsize=8, frameon=False)
    a.grid(alpha=0.3)
    names = sorted(search)
    x = np.array([t[names[0]] for t in trials], float)
    y = np.array([t[names[1]] for t in trials], float) if len(names) > 1 else values
    sc = b.scatter(x, y, c=values, cmap="viridis", s=28, edgecolor="none")
    bx = best["params"][names[0]]
    by = best["params"][names[1]] if len(names) > 1 else scale * best["value"]
    b.scatter([bx], [by], s=140, facecolor="none", edgecolor="tab:red", lw=1.5, label="best")
    b.set_xlabel(names[0], fontsize=9)
    b.set_ylabel(names[1] if len(names) > 1 else label, fontsize=9)
    b.set_xlim(*search[names[0]])
    if names[0] in log:
        b.set_xscale("log")
        b.tick_params(axis="x", which="both", labelrotation=35, labelsize=7)
    if len(names) > 1:
        b.set_ylim(*search[names[1]])
        if names[1] in log:
            b.set_yscale("log")
        fig.colorbar(sc, ax=b, label=label)
    b.legend(fontsize=8, frameon=False)
    b.grid(alpha=0.3)
    d = comparison["difference"]
    fig.suptitle(
        f"held out ({comparison['subjects']} new participants): best {scale * comparison['best']:.1f} vs default "
        f"{scale * comparison['default']:.1f}; difference {scale * d['mean']:+.1f} [{scale * d['low']:+.1f}, "
        f"{scale * d['high']:+.1f}] (95 % paired bootstrap)",
        fontsize=9,
    )
    return fig


def plot_statement_shares(series: dict[str, list[dict]], title: str = ""):
    """How often each of the paper's statements holds, one row per statement and one marker per series
    (``{label: rows}``, each row as :func:`~dsguide.study.replicates.agreement` gives it: ``measure``, ``share``,
    ``interval``), with its Wilson 95 % interval; the statements in the first series' order, top to bottom."""
    import matplotlib.pyplot as plt

    labels = list(series)
    order = [r["measure"] for r in series[labels[0]]]
    fig, ax = plt.subplots(figsize=(8.0, 0.32 * len(order) + 1.4), constrained_layout=True)
    step = 0.6 / (len(labels) - 1) if len(labels) > 1 else 0.0
    for k, label in enumerate(labels):
        by = {r["measure"]: r for r in series[label]}
        y = np.array([i - 0.3 + k * step for i, m in enumerate(order) if m in by])
        rows = [by[m] for m in order if m in by]
        share = 100 * np.array([r["share"] for r in rows])
        lo, hi = (100 * np.array([r["interval"][j] for r in rows]) for j in (0, 1))
        ax.errorbar(share, y, xerr=[share - lo, hi - share], fmt="o", ms=4, capsize=2, lw=1, label=label)
    ax.axvline(50, color="0.5", ls="--", lw=0.8)
    ax.set_yticks(range(len(order)), order, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(-3, 103)
    ax.set_xlabel("holds in [%] (Wilson 95 % interval)")
    ax.grid(axis="x", alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    fig.legend(fontsize=8, loc="outside lower center", ncols=len(labels), frameon=False)
    return fig
