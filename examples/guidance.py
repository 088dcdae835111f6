"""Haptic guidance on the paper's task: a VSDS controller on a simulated Omega.3-like device.

Run: ``python examples/guidance.py`` (writes the four guidance figures of the paper here:
``vsds_streamlines.png``, ``stiffness_profile.png``, ``stiffness_ellipses.png``, ``tunnel.png``).
Builds the VSDS from the learned DS, shows its inspectable arrays, lets the master go
near the path with no human force (it is pulled along the path to the goal), and shows
the tunnel switching guidance off when the operator pushes out of it.
"""

import matplotlib

matplotlib.use("Agg")

import numpy as np

import dsguide
from dsguide import plot, task
from dsguide.learning import learn
from dsguide.teleop import MasterDevice

model = learn().model  # the LMDS of the built-in demonstration
beta = 1 / 3
# place the master's start so that the task (demonstration box) is centred in the device's workspace
center_r = np.array([0.5 * (task.DEFAULT_START[0] + task.ATTRACTOR[0]), 0.25])
x_m0 = beta * (task.DEFAULT_START - center_r)
mapping = dsguide.WorkspaceMapping(beta=beta, x_r0=task.DEFAULT_START, x_m0=x_m0)
vsds = dsguide.VSDS(model, mapping)
vsds.reset(x_m0)
k_lo, k_hi = vsds.k_perp.min(), vsds.k_perp.max()
print(f"{vsds.n_attractors} attractors; k_perp {k_lo:.0f}..{k_hi:.0f} N/m; tunnel threshold {vsds.threshold:.2f}")

device = MasterDevice(2)  # 0.3 kg, 1 kHz, 12 N, 160 x 110 mm around the origin
device.reset(vsds.attractors[3] + [0.002, -0.002])
for _ in range(20_000):  # 20 s, no human force
    cmd = vsds.tick(device.t, device.x, device.v)
    device.step(cmd.force)
print(f"released near the path: rests {np.linalg.norm(mapping.to_remote(device.x) - task.ATTRACTOR) * 1e3:.2f} mm from the goal")

vsds.reset(x_m0)
device.reset(vsds.attractors[5])
for _ in range(3000):  # the operator pushes 15 N down, off the path (more than the 12 N the device can resist)
    cmd = vsds.tick(device.t, device.x, device.v)
    device.step(cmd.force, np.array([0.0, -15.0]))
    if not cmd.active:
        print(f"left the tunnel after {device.t:.3f} s (closeness {cmd.closeness:.2f} < {vsds.threshold:.2f}): guidance off")
        break

plot.save_figure(plot.plot_vsds_streamlines(vsds, task.WORKSPACE, boxes=task.BOXES), "vsds_streamlines.png")  # Fig. 2 right
plot.save_figure(plot.plot_stiffness_profile(vsds.profile), "stiffness_profile.png")  # Fig. 3 left
others = [dsguide.VSDS(model, mapping.anchored(x_r0=np.array(s))) for s in ((0.0, 0.45), (0.15, 0.25))]
ax = plot.plot_stiffness_ellipses(
    [vsds, *others], task.WORKSPACE, boxes=task.BOXES, labels=["demonstration", "(0, 0.45)", "(0.15, 0.25)"]
)
plot.save_figure(ax, "stiffness_ellipses.png")  # Fig. 3 right
plot.save_figure(plot.plot_tunnel(vsds, task.WORKSPACE, 0.7, boxes=task.BOXES), "tunnel.png")  # Fig. 4, the narrow tunnel
