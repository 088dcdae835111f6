"""The paper's statements: how often they hold for the real people and for simulated studies, in one figure.

Run: ``python examples/statements_real_vs_simulated.py [--seeds R] [--draws B] [--out FIGURE.png]`` from a clone.
Three series, each a share with its Wilson 95 % interval per statement (docs/study.md, *The simulated study
against the paper*):

- the real people: ``B`` participant-bootstrap draws of 12 of the 10 in ``data/real_study/trials.csv`` (the
  paper's number of participants; :mod:`dsguide.study.bootstrap`), a high estimate: a draw repeats people;
- the calibrated and the textbook population: ``R`` simulated 12-participant studies each (the seeds 0 ... R-1,
  as ``dsguide study --replicates R``).

The defaults (2 seeds, 100 draws, half a minute) show the shape; docs/img/statements_real_vs_simulated.png is
``--seeds 20 --draws 1000`` (3-5 minutes on 2 cores). Prints the three series' shares.
"""

import argparse
import os
import tempfile
from pathlib import Path

from dsguide import jobs
from dsguide.study.bootstrap import bootstrap
from dsguide.study.figures import plot_statement_shares
from dsguide.study.tables import read_trials

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--seeds", type=int, default=2, help="simulated studies per population (default 2)")
parser.add_argument("--draws", type=int, default=100, help="bootstrap draws of the real people (default 100)")
parser.add_argument("--out", default="statements_real_vs_simulated.png", help="the figure (PNG)")
args = parser.parse_args()
if args.seeds < 2 or args.draws < 10:
    parser.error("--seeds must be at least 2 and --draws at least 10 (a share of fewer says little)")

table = Path(__file__).resolve().parents[1] / "data" / "real_study" / "trials.csv"
if not table.is_file():
    raise SystemExit(f"{table}: not found; run this example from a clone of dsguide (the real table ships with it)")
trials, metrics = read_trials(table)
real = bootstrap(trials, metrics, resamples=args.draws, subjects=12, paper=True)
series = {f"real people ({args.draws} draws of 12 of 10)": real["statements"]}
with tempfile.TemporaryDirectory() as tmp:
    for population in ("calibrated", "textbook"):
        result = jobs.study(Path(tmp) / population, population_path=population, replicates=args.seeds,
                            jobs=min(2, os.cpu_count() or 1))  # fmt: skip
        series[f"{population} ({args.seeds} simulated studies of 12)"] = result.summary["paper_replicates"]["statements"]
width = max(len(r["measure"]) for r in real["statements"])
print(f"{'statement':{width}s}  " + "  ".join(f"{label.split(' (')[0]:>12s}" for label in series))
for i, row in enumerate(real["statements"]):
    print(f"{row['measure']:{width}s}  " + "  ".join(f"{100 * rows[i]['share']:11.0f}%" for rows in series.values()))
fig = plot_statement_shares(series, "How often each of the paper's statements holds")
fig.savefig(args.out, dpi=150)
print(f"wrote {args.out}")
