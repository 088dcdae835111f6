"""Learn a 3-D reshaped DS from your own demonstrations (here: two synthetic ones).

Run: ``python examples/learn_3d.py``. Shows the Demonstration API with velocities
given, saving/loading CSV, and the 3-D rotation-vector targets.
"""

import tempfile
from pathlib import Path

import numpy as np

import dsguide

rng = np.random.default_rng(0)
goal = np.array([0.5, 0.0, 0.2])
demos = []
for k in range(2):
    t = np.linspace(0.0, 5.0, 400)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 5.0)  # smooth progress from 0 to 1
    start = np.array([0.0, 0.1 * (k - 0.5), 0.2])
    path = start + np.outer(s, goal - start)
    path[:, 2] += 0.15 * np.sin(np.pi * s)  # an arc over an obstacle
    demos.append(dsguide.Demonstration(t, path + rng.normal(0, 2e-5, path.shape), name=f"arc{k}"))

with tempfile.TemporaryDirectory() as folder:
    for d in demos:
        d.save(Path(folder) / f"{d.name}.csv")  # the documented CSV format
    loaded = dsguide.load_demonstrations(folder)

processed = [d.preprocess(n_points=150) for d in loaded]
ds = dsguide.ModulatedDS.fit(processed, dsguide.LinearDS(goal))
curve = dsguide.integrate(ds, processed[0].positions[0], method="rk4", dt=0.01)
print(
    f"3-D LMDS with M = {ds.n_points}; the reproduction rises to z = {curve[:, 2].max():.3f} m "
    f"(demonstration: {processed[0].positions[:, 2].max():.3f} m; the linear DS stays at 0.200 m)"
)
