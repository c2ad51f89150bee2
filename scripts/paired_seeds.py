"""The paired comparison against BC over several runs (seeds): a verdict table and one figure.

    PYTHONPATH=src python scripts/paired_seeds.py --out docs/img/chase_paired.png \
        13=<evaluate dir of seed 13> 14=<evaluate dir of seed 14> ...

Each directory is an evaluate stage's output (``paths.evaluate``) holding
``long_horizon_paired.csv`` (``ppgail.analysis.paired``). Prints, per run and source, each
chase metric's gain over the base with its 95 % interval and verdict, and the count of runs in
which the source is "no worse" (no metric ``further``) and "beats" the base (one ``closer``,
none ``further``), the mean gain over the runs with a t interval from their spread (the runs
as the sample: does the source help on average?), and draws
:func:`ppgail.analysis.paired.seeds_plot`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from ppgail.analysis.paired import seeds_plot
from ppgail.analysis.runs import EvaluateError, labelled_outputs

CHASE = ["pursuit_alignment", "threatened_escape_alignment", "contact", "nearest_prey_distance",
         "polarization"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="LABEL=DIR: an evaluate output directory per run")
    ap.add_argument("--sources", nargs="+", default=["gail_best", "gail_last"])
    ap.add_argument("--metrics", nargs="+", default=CHASE)
    ap.add_argument("--out", type=Path, default=None, help="figure path (png)")
    a = ap.parse_args(argv)
    tables = {}
    try:
        paths = labelled_outputs(a.runs, "long_horizon_paired.csv")
    except EvaluateError as err:
        ap.error(str(err))
    for label, path in paths.items():
        tables[label] = pd.read_csv(path)
        missing = set(a.metrics) - set(tables[label].metric)
        if missing:
            ap.error(f"{label}: {path} has no rows for {sorted(missing)}")
    print("| run | source | " + " | ".join(a.metrics) + " | |")
    print("|---|---|" + "---|" * (len(a.metrics) + 1))
    counts = {s: [0, 0] for s in a.sources}
    for label, t in tables.items():
        for src in a.sources:
            q = t[t.source == src].set_index("metric").reindex(a.metrics)
            v = q.verdict.tolist()
            worse, beats = "further" in v, "closer" in v and "further" not in v
            counts[src][0] += not worse
            counts[src][1] += beats
            cells = [f"{r.gain:+.3f} [{r.gain_lo:+.3f}, {r.gain_hi:+.3f}] {r.verdict}"
                     for r in q.itertuples()]
            print(f"| {label} | {src} | " + " | ".join(cells)
                  + f" | {'beats' if beats else 'worse' if worse else 'no worse'} |")
    for src, (nw, b) in counts.items():
        print(f"{src}: no worse in {nw} of {len(tables)} runs, beats the base in {b}")
    if len(tables) > 2:  # over runs: the mean gain and a t interval from the runs' spread
        from scipy.stats import t as student

        print("\nOver runs (mean gain, 95 % t interval over the runs' gains, in the metric's units):")
        for src in a.sources:
            parts = []
            for m in a.metrics:
                g = pd.Series([tb[(tb.source == src) & (tb.metric == m)].gain.iloc[0]
                               for tb in tables.values()])
                h = student.ppf(0.975, len(g) - 1) * g.std(ddof=1) / len(g) ** 0.5
                parts.append(f"{m} {g.mean():+.3f} [{g.mean() - h:+.3f}, {g.mean() + h:+.3f}]")
            print(f"- {src}: " + "; ".join(parts))
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        seeds_plot(tables, a.sources, a.metrics).savefig(a.out, dpi=110)
        print(f"figure: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
