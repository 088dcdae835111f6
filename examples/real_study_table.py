"""The real study's 120 trials (``data/real_study/trials.csv``): their summary, and how to rebuild the table.

Run: ``python examples/real_study_table.py [AUTHORS_CHECKOUT [OUT.csv]]`` from a clone. Without a checkout it
summarises the shipped table; with one (``git clone
https://github.com/xhtsansiro/A_Dynamical-System-Approach-to-Shared-Control``) it rebuilds the table from the
authors' recordings and writes it to ``OUT.csv`` (default ``real_study_trials.csv`` in the current folder):
each trial's success flag and execution time are the authors', its robot jerk is measured from their 500 Hz
recording as dsguide measures every trial (:func:`dsguide.study.authors.trials_table`). The summary (per
condition: success, mean time of the successful trials, mean jerk of all, the successful and the failed
trials) is what ``docs/study.md`` quotes; ``dsguide analyze TABLE --paper`` scores a table against the paper.
"""

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from dsguide.errors import UserError
from dsguide.study.authors import FOLDERS, recorded_trials, trials_table

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("checkout", nargs="?", help="a checkout of the authors' repository (default: summarise the shipped table)")
parser.add_argument("out", nargs="?", default="real_study_trials.csv", help="the table to write (default real_study_trials.csv)")
args = parser.parse_args()
shipped = Path(__file__).resolve().parents[1] / "data" / "real_study" / "trials.csv"
if args.checkout:
    out = Path(args.out)
    try:
        rows = trials_table(recorded_trials(args.checkout))
    except UserError as e:
        raise SystemExit(f"real_study_table: {e}") from None
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    print(f"wrote {out}: {len(rows)} trials of {len({r['subject'] for r in rows})} participants")
else:
    if not shipped.is_file():
        raise SystemExit(f"{shipped}: not found; run this example from a clone of dsguide (the table ships with it)")
    rows = [{**r, "success": int(r["success"]), **{k: float(r[k]) for k in ("time_s", "jerk", "jerk_from_start")}}
            for r in csv.DictReader(shipped.open())]  # fmt: skip
    print(f"{shipped}: {len(rows)} trials of {len({r['subject'] for r in rows})} participants")
for c, _ in FOLDERS:
    sel = [r for r in rows if r["condition"] == c]
    ok = [r for r in sel if r["success"]]
    failed = [r["jerk"] for r in sel if not r["success"]]
    print(f"  {c}: success {len(ok)} of {len(sel)}, time {np.mean([r['time_s'] for r in ok]):.2f} s (successful), jerk "
          f"{np.mean([r['jerk'] for r in sel]):.3f} m/s^3 (all trials; successful {np.mean([r['jerk'] for r in ok]):.3f}, "
          f"failed {np.mean(failed) if failed else math.nan:.3f})")  # fmt: skip
