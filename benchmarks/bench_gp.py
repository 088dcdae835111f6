"""Benchmark: dsguide's GaussianProcess against scikit-learn's GaussianProcessRegressor.

Jobs (paper hyperparameters sf = 1, l = 0.001 m^2, sn2 = 0.01; 2-D inputs over the
task's workspace; 2 outputs as in the LMDS):

* predict mean and variance at one point, M = 100, 300, 1000 training points;
* predict mean and variance on a 10,000-point grid, same M;
* add one training point at M = 500 (scikit-learn has no update: it refits on 501);
  timed over consecutive adds to one model (M = 500, 501, ...), as incremental
  learning does them;
* remove one training point at M ~ 500 (scikit-learn refits on 499).

Run: ``python benchmarks/bench_gp.py [--quick]``. Prints a table and writes
``benchmarks/results/bench_gp.json`` (medians, interquartile ranges, machine info).
Goals (SPEC/issue 2): one-point predict at M = 300 under 30 us; an add at M = 500 at
least 20 times faster than the scikit-learn refit.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from _timing import fmt, machine_info, measure, measure_each, save
from dsguide import GaussianProcess, task

try:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
except ImportError:  # pragma: no cover
    sys.exit("bench_gp needs scikit-learn: pip install 'dsguide[bench]'")

SF, L, SN2 = 1.0, 0.001, 0.01


def sklearn_gp():
    kernel = ConstantKernel(SF, "fixed") * RBF(math.sqrt(L), "fixed")
    return GaussianProcessRegressor(kernel=kernel, alpha=SN2, optimizer=None)


def training_data(M, rng):
    lo = np.array([task.WORKSPACE[0], task.WORKSPACE[2]])
    hi = np.array([task.WORKSPACE[1], task.WORKSPACE[3]])
    return rng.uniform(lo, hi, (M, 2)), rng.normal(size=(M, 2))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (for a smoke run)")
    args = parser.parse_args(argv)
    rep = 5 if args.quick else 15
    rng = np.random.default_rng(0)
    ymin, ymax, zmin, zmax = task.WORKSPACE
    gx, gy = np.meshgrid(np.linspace(ymin, ymax, 100), np.linspace(zmin, zmax, 100))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    results = {"machine": machine_info(), "hyperparameters": {"sf": SF, "l": L, "sn2": SN2}, "jobs": []}

    def record(job, M, ours, theirs):
        entry = {"job": job, "M": M, "dsguide": ours, "sklearn": theirs, "speedup": theirs["median_s"] / ours["median_s"]}
        results["jobs"].append(entry)
        ratio = entry["speedup"]
        print(f"{job:<26} M={M:<5} dsguide {fmt(ours['median_s'])}   sklearn {fmt(theirs['median_s'])}   x{ratio:7.1f}")

    for M in (100, 300, 1000):
        X, Y = training_data(M, rng)
        gp, ref = GaussianProcess(SF, L, SN2).fit(X, Y), sklearn_gp().fit(X, Y)
        x = grid[4321]
        record(
            "predict one point",
            M,
            measure(lambda gp=gp, x=x: gp.predict(x), repeat=rep, number=2000),
            measure(lambda ref=ref, x=x: ref.predict(x[None, :], return_std=True), repeat=rep, number=200),
        )
        record(
            "predict 10,000-point grid",
            M,
            measure(lambda gp=gp: gp.predict(grid), repeat=max(3, rep // 3)),
            measure(lambda ref=ref: ref.predict(grid, return_std=True), repeat=max(3, rep // 3)),
        )

    # adds and removes as incremental learning does them: one after another on one model
    M, n_updates = 500, 2 * rep
    X, Y = training_data(M + n_updates, rng)
    gp = GaussianProcess(SF, L, SN2).fit(X[:M], Y[:M])
    ours = measure_each([lambda i=i: gp.add(X[i], Y[i]) for i in range(M, M + n_updates)])
    theirs = measure(lambda: sklearn_gp().fit(X[: M + 1], Y[: M + 1]), repeat=rep)
    record("add one point", M, ours, theirs)
    check = gp.predict(grid[:100])[0] - GaussianProcess(SF, L, SN2).fit(X, Y).predict(grid[:100])[0]
    results["add_max_abs_error_vs_refit"] = float(np.abs(check).max())

    gp = GaussianProcess(SF, L, SN2).fit(X[: M + n_updates], Y[: M + n_updates])
    ours = measure_each([lambda: gp.remove(M // 2) for _ in range(n_updates)])
    theirs = measure(lambda: sklearn_gp().fit(X[: M - 1], Y[: M - 1]), repeat=rep)
    record("remove one point", M, ours, theirs)

    one = next(j for j in results["jobs"] if j["job"] == "predict one point" and j["M"] == 300)
    add = next(j for j in results["jobs"] if j["job"] == "add one point")
    results["goals"] = {
        "predict_one_point_M300_under_30us": one["dsguide"]["median_s"] < 30e-6,
        "add_M500_at_least_20x_faster_than_sklearn_refit": add["speedup"] >= 20.0,
    }
    print(f"goals: {results['goals']}; add vs refit max |error| = {results['add_max_abs_error_vs_refit']:.2e}")
    print(f"saved {save('bench_gp', results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
