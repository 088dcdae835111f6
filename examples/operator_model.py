"""The simulated person beside a real one: a recorded free-mode trial, a calibrated participant in free mode
and with VSDS guidance (robot speed, distance to the goal, the felt force and the hand's co-contraction).

Run: ``python examples/operator_model.py [OUT.png]`` (writes ``operator_model.png`` by default; the figure
of docs/study.md). Uses the real logs shipped in ``data/real_study_free`` when run from a clone.
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from dsguide import VSDS, FreeMode, Tunnel
from dsguide.filtering import zero_phase_lowpass
from dsguide.learning import learn
from dsguide.scene import default_scene
from dsguide.study.protocol import Population
from dsguide.teleop.operators import COCONTRACTION_MAX
from dsguide.teleop.trial import TrialLog, run_trial

out = Path(sys.argv[1] if len(sys.argv) > 1 else "operator_model.png")
scene = default_scene()
population = Population.resolve("calibrated")
# the first simulated participant of seeds 0.. who stops short in free mode (a failure like the real ones)
for subject in range(40):
    params = population.draw(np.random.default_rng([0, subject, 7]))
    free = run_trial(
        scene, FreeMode(2), population.operator(params), seed=subject, record=False, follower=population.follower(params)
    )  # the robot of the real study: it lags (robot_lag)
    if free.outcome == "stopped":
        break
model = learn(attractor=scene.goal).model
vs = run_trial(scene, VSDS(model, scene.mapping(), tunnel=Tunnel(enabled=False)), population.operator(params), seed=subject,
               record=False, follower=population.follower(params))  # fmt: skip


def speed(log) -> np.ndarray:
    fs = 1.0 / float(np.median(np.diff(log.t)))
    x = zero_phase_lowpass(log.xr, fs, 3.0)
    return np.linalg.norm(np.gradient(x, log.t, axis=0), axis=1)


def cocontraction(log, hand) -> np.ndarray:
    """The hand's stiffness factor over the trial, from the felt force (teleop.operators' recurrence)."""
    dt = float(np.median(np.diff(log.t)))
    delay = max(0, round(hand.delay / dt))
    felt = np.linalg.norm(log.uc, axis=1)
    a, g = 0.0, np.empty(len(log))
    for k in range(len(log)):
        a += dt / hand.cocontraction_time * (felt[max(k - delay, 0)] - a)
        g[k] = min(1.0 + hand.cocontraction * a, COCONTRACTION_MAX)
    return g


real_dir = Path(__file__).resolve().parents[1] / "data" / "real_study_free" / "logs"
real = TrialLog.load(real_dir / "P09_FR_2.csv") if (real_dir / "P09_FR_2.csv").exists() else None

fig, axes = plt.subplots(2, 2, figsize=(10, 6), constrained_layout=True, sharex="col")
panels = [(real, "a real participant, free mode (P09, trial 2)"), (free.log, f"simulated participant {subject}, free mode")]
for ax, (log, title) in zip(axes[0], panels, strict=True):
    if log is None:
        ax.set_title(f"{title}: not in this installation", fontsize=9)
        continue
    ax.plot(log.t, 100 * speed(log), color="tab:gray", lw=1.0, label="robot speed [cm/s]")
    ax.plot(log.t, 100 * np.linalg.norm(log.xr - scene.goal, axis=1), color="tab:red", lw=1.0, label="distance to the goal [cm]")
    ax.axhline(100 * scene.goal_tolerance, color="tab:red", ls=":", lw=0.8)
    outcome = log.meta.get("outcome", "")
    ax.set_title(f"{title}: {outcome}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
for ax, log, title in ((axes[1, 0], free.log, "free mode"), (axes[1, 1], vs.log, "VSDS guidance")):
    g = cocontraction(log, population.operator(params).hand)
    ax.plot(log.t, np.linalg.norm(log.uc, axis=1), color="tab:blue", lw=1.0, label="guidance force felt [N]")
    ax.plot(log.t, np.linalg.norm(log.uh, axis=1), color="tab:orange", lw=0.8, alpha=0.8, label="hand force [N]")
    ax.plot(log.t, g, color="k", lw=1.4, label="hand stiffness and damping factor g")
    ax.set_title(f"simulated participant {subject}, {title}: {log.meta.get('outcome', '')}", fontsize=9)
    ax.set_xlabel("time from the go signal [s]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
fig.savefig(out, dpi=120)
print(f"wrote {out} (participant {subject}: free mode {free.outcome}, VSDS {vs.outcome})")
