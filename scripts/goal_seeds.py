"""The chase goal over several runs (seeds): which sources meet it, and how it was sustained.

    PYTHONPATH=src python scripts/goal_seeds.py 27=<evaluate dir of seed 27> 29=<...> ...

Each directory is an evaluate stage's output (``paths.evaluate``) holding
``long_horizon_goal.csv`` (:mod:`ppgail.analysis.goal`) and, for a run trained with
``train.snapshot_every``, ``long_horizon_sustained.csv``. Prints one row per run: for each
source the criteria it misses (``met`` when none), and the share of the last 20 % of the
run's points that met the whole goal; then, per source, the number of runs that met it.
``--plot out.png`` also draws (:func:`ppgail.analysis.goal.seeds_plot`) each source's goal
ratio per run (met at <= 1), with the range of the last 20 %'s snapshots as a bar.
"""

from __future__ import annotations

import argparse
import sys

import pandas as pd

from ppgail.analysis.goal import GOAL, seeds_plot
from ppgail.analysis.runs import EvaluateError, labelled_outputs
from ppgail.analysis.style import save_figure


def missed(goal: pd.DataFrame, source: str) -> str:
    g = goal[goal.source == source]
    if g.empty:
        return "n/a"
    bad = [c for c, m in zip(g.criterion, g.met, strict=True) if not m and c != GOAL]
    return "met" if not bad else "misses " + ", ".join(bad)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="LABEL=DIR: an evaluate output directory per run")
    ap.add_argument("--sources", nargs="+", default=["bc_start", "gail_best", "gail_last"])
    ap.add_argument("--plot", help="a figure of the goal ratio per run and source (PNG path)")
    a = ap.parse_args(argv)
    rows, met = [], {s: 0 for s in a.sources}
    try:
        paths = labelled_outputs(a.runs, "long_horizon_goal.csv")
    except EvaluateError as err:
        ap.error(str(err))
    ratios, spans = {}, {}
    for label, path in paths.items():
        goal = pd.read_csv(path)
        row = {"run": label}
        ratios[label] = goal[goal.criterion == GOAL].set_index("source")["ratio"]
        for s in a.sources:
            row[s] = missed(goal, s)
            met[s] += row[s] == "met"
        sus = path.parent / "long_horizon_sustained.csv"
        if sus.is_file():
            t = pd.read_csv(sus)
            g = t[t.criterion == GOAL]
            row["sustained"] = f"{g.met.mean():.2f} of {len(g)} points (gen {g.generation.min()}–{g.generation.max()})"
            spans[label] = (float(g.ratio.min()), float(g.ratio.max()))
        else:
            row["sustained"] = "no snapshots"
        rows.append(row)
    cols = ["run", *a.sources, "sustained"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(str(r[c]) for c in cols) + " |")
    print("\nruns meeting the whole goal: " + ", ".join(f"{s} {n} of {len(rows)}" for s, n in met.items()))
    if a.plot:
        print(f"figure: {save_figure(seeds_plot(ratios, spans, a.sources), a.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
