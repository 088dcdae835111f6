"""Learn the paper's motion generator from the built-in demonstration and plot it.

Run: ``python examples/learn_default_task.py`` (writes ``lmds_streamlines.png`` here).
"""

import matplotlib

matplotlib.use("Agg")

import numpy as np

import dsguide
from dsguide import plot, task
from dsguide.data import default_demonstration

raw = default_demonstration()  # 500 Hz positions, as a haptic device logs them
demo = raw.preprocess(n_points=200)  # filter, velocities, segment, resample (SPEC 2)
ds = dsguide.ModulatedDS.fit(demo, dsguide.LinearDS(task.ATTRACTOR))  # LMDS (SPEC 3-4)

x = np.array([0.1, 0.35])
print(f"M = {ds.n_points} training points; f_r({x}) = {ds(x)} m/s, variance {ds.variance(x):.3f}")
curve = dsguide.integrate(ds, task.DEFAULT_START)
print(f"integral curve from the default start: {len(curve)} points, ends at {curve[-1]}")

ax = plot.plot_streamlines(ds, task.WORKSPACE, demo, starts=[task.DEFAULT_START, task.FAR_START], boxes=task.BOXES)
plot.save_figure(ax, "lmds_streamlines.png")
