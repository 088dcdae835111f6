"""A small simulated user study and the paper's statistics on it.

Run: ``python examples/user_study.py`` (needs ``pip install "dsguide[study]"``; writes ``study/``).
Three simulated participants, one trial per condition after familiarisation — too few for
conclusions, enough to see the files and the pipeline. ``dsguide study`` runs the full protocol.
Run it again and it continues (or, when finished, reuses) the study in ``study/``: ``resume=True``
keeps the finished trials and refuses to mix in a study with other parameters.
"""

from dsguide.study import run_study
from dsguide.study.stats import analyze

path = run_study("study", subjects=3, trials=1, seed=0, resume=True)
stats = analyze(path)
for condition, rate in stats["success_rate"].items():
    time_s = stats["metrics"]["time_s"]["means"][condition]
    print(f"{condition}: success {100 * rate['share_of_trials']:.0f} %, mean time {time_s:.1f} s")
t = stats["metrics"]["time_s"]
print(f"execution time: {t['test']} p = {t['p']:.3g}")
