"""Refinement by escaping the tunnel (the paper's case 1), step by step.

Run: ``python examples/refinement.py``. A start far from the demonstration, where the
learned DS is the linear one and leads into the box's wall: an operator pushes out of the
VSDS tunnel and demonstrates a path over the wall; Algorithm 1 updates the model; the
regenerated guidance now leads a novice safely to the goal.
"""

import dsguide
from dsguide.learning import incremental_update, learn
from dsguide.scene import default_scene
from dsguide.teleop.operators import Escaper, Novice
from dsguide.teleop.trial import run_trial

scene = default_scene()
model = learn().model
start = scene.starts["far"]
vsds = dsguide.VSDS(model, scene.mapping(start))
print(
    f"before: reference collides = {scene.path_collides(vsds.curve_remote)}, mean k_perp = {vsds.k_perp.mean():.0f} N/m, "
    f"tunnel threshold = {vsds.threshold:.2f}"
)

escape = run_trial(scene, vsds, Escaper(), start=start, seed=0)
print(
    f"the operator left the tunnel after {escape.escaped_at:.2f} s pushing at most {escape.escape_force_peak:.1f} N, "
    f"then demonstrated {escape.recording.duration:.1f} s to the {escape.outcome}"
)

demo = escape.recording.preprocess(n_points=100)
report = incremental_update(model, demo)  # Algorithm 1
vsds.regenerate()
print(
    f"Algorithm 1: {report.removed} points removed, {report.added} added; "
    f"reference collides now = {scene.path_collides(vsds.curve_remote)}"
)

after = run_trial(scene, vsds, Novice(), start=start, seed=0)
print(f"a novice guided by the refined VSDS: {after.outcome} in {after.duration:.1f} s")
