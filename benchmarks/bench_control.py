"""Benchmark: one control tick of the guidance controllers, and building a VSDS.

Jobs, each beside an obvious peer measured in the same run:

* VSDS tick with N = 20, 50, 200 attractors in 2-D and 3-D, against a plain numpy
  evaluation of eq. 10 (all kernels, normalised weights, ``einsum`` over the ``K_i``);
* the flow controller's tick on the LMDS with M ~ 120 and ~ 500 training points,
  against the same tick with scikit-learn's GP predicting the modulation;
* building the VSDS of the default start from the built-in LMDS, against the
  reference implementation's recipe (Euler at 0.002 s to 1e-5 m, then the same resampling).

Run: ``python benchmarks/bench_control.py [--quick]``; writes
``benchmarks/results/bench_control.json``. Goals (issue 3): VSDS tick with N = 50 under
20 us; a VSDS build under 50 ms.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from _timing import fmt, machine_info, measure, save
from dsguide import VSDS, FlowController, LinearDS, ModulatedDS, Tunnel, WorkspaceMapping, integrate, task
from dsguide.control import resample_by_arc_length
from dsguide.data import default_demonstration


def numpy_eq10(ctrl):
    """A plain numpy evaluation of eq. 10 with the controller's arrays (the peer)."""
    C, W2, K, A = ctrl.centers, ctrl.widths**2, ctrl.stiffness_matrices, ctrl.attractors
    d_along, d_perp = ctrl.damping.along, ctrl.damping.perp

    def force(x, v):
        logk = -np.sum((x - C) ** 2, axis=1) / (2 * W2)
        w = np.exp(logk - logk.max())
        w /= w.sum()
        spring = np.einsum("i,ijk,ik->j", w, K, A - x)
        u = spring / np.linalg.norm(spring)
        D = d_perp * np.eye(len(x)) + (d_along - d_perp) * np.outer(u, u)
        return spring - D @ v

    return force


def vsds_with(n_attractors: int, dim: int) -> VSDS:
    """A VSDS on a straight path with exactly ``n_attractors`` segments."""
    goal = np.zeros(dim)
    start = np.zeros(dim)
    start[0] = 0.04 * n_attractors - 0.01
    spacing = float(np.linalg.norm(start - goal)) / n_attractors * 1.0001
    ctrl = VSDS(LinearDS(goal), WorkspaceMapping(1 / 3, start, np.zeros(dim)), spacing=spacing, tunnel=Tunnel(enabled=False))
    ctrl.reset(np.zeros(dim))
    assert ctrl.n_attractors == n_attractors
    return ctrl


def lmds_with(M_target: int) -> ModulatedDS:
    raw = default_demonstration()
    for n in range(M_target, 4 * M_target):
        model = ModulatedDS.fit(raw.preprocess(n_points=n), LinearDS(task.ATTRACTOR))
        if model.n_points >= M_target:
            return model
    return model


def sklearn_flow_tick(model: ModulatedDS, mapping: WorkspaceMapping):
    """The flow controller's tick with scikit-learn predicting the (untruncated) modulation."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    gp = GaussianProcessRegressor(
        ConstantKernel(model.gp.sf, "fixed") * RBF(math.sqrt(model.gp.l), "fixed"), alpha=model.gp.sn2, optimizer=None
    )
    gp.fit(model.X, model.targets)
    base = model.base

    def tick(x, v):
        xr = mapping.to_remote(x)
        phi, kappa = gp.predict(xr[None, :])[0]
        f = base(xr)
        c, s = math.cos(phi), math.sin(phi)
        vd = mapping.beta * min(max(1 + kappa, 0.1), 3.0) * np.array([c * f[0] - s * f[1], s * f[0] + c * f[1]])
        u = vd / np.linalg.norm(vd)
        e = v - vd
        return -(20.0 * e + 25.0 * (u @ e) * u)

    return tick


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (for a smoke run)")
    args = parser.parse_args(argv)
    rep = 5 if args.quick else 15
    results = {"machine": machine_info(), "jobs": []}

    def record(job, ours, peer, peer_name, **info):
        entry = {
            "job": job,
            **info,
            "dsguide": ours,
            "peer": peer_name,
            peer_name: peer,
            "speedup": peer["median_s"] / ours["median_s"],
        }
        results["jobs"].append(entry)
        tag = " ".join(f"{k}={v}" for k, v in info.items())
        ratio = entry["speedup"]
        print(f"{job:<14} {tag:<16} dsguide {fmt(ours['median_s'])}   {peer_name} {fmt(peer['median_s'])}   x{ratio:6.1f}")

    rng = np.random.default_rng(0)
    for dim in (2, 3):
        for N in (20, 50, 200):
            ctrl = vsds_with(N, dim)
            x = ctrl.attractors[N // 2] + rng.normal(0, 0.002, dim)
            v = rng.normal(0, 0.02, dim)
            ref = numpy_eq10(ctrl)
            np.testing.assert_allclose(ctrl.tick(0.0, x, v).force, ref(x, v), rtol=1e-9, atol=1e-9)
            record(
                "VSDS tick",
                measure(lambda c=ctrl, x=x, v=v: c.tick(0.0, x, v), repeat=rep, number=2000),
                measure(lambda r=ref, x=x, v=v: r(x, v), repeat=rep, number=500),
                "numpy_eq10",
                N=N,
                dim=dim,
            )

    mapping = WorkspaceMapping(1 / 3, task.DEFAULT_START, np.zeros(2))
    for M in (120, 500):
        model = lmds_with(M)
        flow = FlowController(model, mapping)
        flow.reset(np.zeros(2))
        x = mapping.to_master(np.array([0.1, 0.37]))
        v = np.array([0.01, 0.0])
        peer = sklearn_flow_tick(model, mapping)
        record(
            "flow tick",
            measure(lambda f=flow, x=x, v=v: f.tick(0.0, x, v), repeat=rep, number=1000),
            measure(lambda p=peer, x=x, v=v: p(x, v), repeat=rep, number=100),
            "sklearn_gp",
            M=model.n_points,
        )

    model = lmds_with(120)

    def reference_build():
        curve = integrate(model, task.DEFAULT_START, method="euler", dt=0.002, shortcut=False)
        return resample_by_arc_length(curve, 0.04), model.variance(curve[::50])

    record(
        "VSDS build",
        measure(lambda: VSDS(model, mapping), repeat=max(3, rep // 2)),
        measure(reference_build, repeat=3),
        "reference_recipe",
        M=model.n_points,
    )

    tick50 = next(j for j in results["jobs"] if j["job"] == "VSDS tick" and j["N"] == 50 and j["dim"] == 2)
    build = next(j for j in results["jobs"] if j["job"] == "VSDS build")
    results["goals"] = {
        "vsds_tick_N50_under_20us": tick50["dsguide"]["median_s"] < 20e-6,
        "vsds_build_under_50ms": build["dsguide"]["median_s"] < 50e-3,
    }
    print(f"goals: {results['goals']}")
    print(f"saved {save('bench_control', results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
