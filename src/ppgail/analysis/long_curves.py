"""The in-run long-horizon curves (``train.long_eval``) of several runs side by side, read back
from MLflow: one panel per quantity, one line per run, each run's own expert value as a dashed
line of its colour, the band edge (ratio 1) on the ratio panels, and a dotted vertical line
where a role was stopped (``train.long_eval.freeze_ratio``).

The MLflow UI draws one store at a time; seeds of this project often live in separate stores
(one root per seed, so that each seed's encoder and BC are cached), hence this figure.

    python -m ppgail.analysis.long_curves --store sqlite:///outputs/mlflow.db \
        --store sqlite:///root-s1/outputs/mlflow.db --runs '^long200' --out curves.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

# (key under long/, panel title); the judge's quantities (issue "Learn the chase", "Goal")
CURVES = (
    ("pursuit_alignment_mean", "pursuit alignment"),
    ("threatened_escape_alignment_mean", "escape (threatened)"),
    ("contact_rate", "contact rate"),
    ("nearest_prey_distance_mean", "predator-nearest-prey distance"),
    ("polarization", "prey polarization"),
    ("prey/turn_share", "prey turning away from a near predator"),
    ("prey/feat_sinkhorn_band_ratio", "prey feat. Sinkhorn / band edge"),
    ("predator/feat_sinkhorn_band_ratio", "predator feat. Sinkhorn / band edge"),
)
ROLES = ("predator", "prey")
COLUMNS = ["store", "run", "curve", "step", "value"]


def collect(stores: list[str], runs: str | None = None) -> tuple[pd.DataFrame, list[str]]:
    """``(table, skipped)``. ``table`` has columns ``store, run, curve, step, value``: for every
    GAIL run of ``stores`` (MLflow tracking URIs) whose name matches the regular expression
    ``runs``, the history of each ``long/<curve>`` of :data:`CURVES`, the expert's value as
    ``curve="expert/<curve>"`` (step 0) and the generation a role was stopped as
    ``curve="frozen/<role>"`` (value 1). ``skipped``: the matching GAIL runs without
    ``long/*`` curves (``train.long_eval.every=0``)."""
    from ppgail.analysis.ablation import gail_runs

    rows, skipped = [], []
    for uri, client, r in gail_runs(stores, runs):
        name = r.info.run_name or r.info.run_id
        m = r.data.metrics
        if not any(k.startswith("long/") for k in m):
            skipped.append(name)
            continue
        for key, _ in CURVES:
            for h in client.get_metric_history(r.info.run_id, f"long/{key}"):
                rows.append((uri, name, key, int(h.step), float(h.value)))
            if f"long/expert/{key}" in m:
                rows.append((uri, name, f"expert/{key}", 0, float(m[f"long/expert/{key}"])))
        for role in ROLES:
            hist = client.get_metric_history(r.info.run_id, f"long/{role}/frozen")
            stopped = sorted(int(h.step) for h in hist if h.value > 0)
            if stopped:
                rows.append((uri, name, f"frozen/{role}", stopped[0], 1.0))
    return pd.DataFrame(rows, columns=COLUMNS), skipped


def figure(df: pd.DataFrame):
    """One panel per curve of :data:`CURVES` present in ``df`` (from :func:`collect`)."""
    import matplotlib.pyplot as plt

    from ppgail.analysis.style import use_style

    use_style()
    keys = [(k, t) for k, t in CURVES if k in set(df["curve"])]
    ncol = min(4, len(keys))
    nrow = -(-len(keys) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 3.3 * nrow), squeeze=False)
    runs = list(dict.fromkeys(zip(df["store"], df["run"], strict=True)))
    colors = plt.get_cmap("tab10")
    for ax, (key, title) in zip(axes.flat, keys, strict=False):
        for i, (store, run) in enumerate(runs):
            d = df[(df["store"] == store) & (df["run"] == run)]
            c = colors(i % 10)
            cur = d[d["curve"] == key].sort_values("step")
            if cur.empty:
                continue
            ax.plot(cur["step"], cur["value"], color=c, lw=1.6, marker=".", label=run)
            ref = d[d["curve"] == f"expert/{key}"]["value"]
            if len(ref):
                ax.axhline(float(ref.iloc[0]), color=c, ls="--", lw=1.0, alpha=0.7)
            for f in d[d["curve"].str.startswith("frozen/")].itertuples():
                ax.axvline(f.step, color=c, ls=":", lw=1.2)
        if key.endswith("_band_ratio"):
            ax.axhline(1.0, color="black", lw=0.8, label="band edge")
        ax.set_title(title)
        ax.set_xlabel("generation")
    for ax in list(axes.flat)[len(keys):]:
        ax.set_visible(False)
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 5), frameon=False)
    fig.text(0.5, 0.005, "dashed: each run's expert from the same training states; dotted: a "
             "role stopped (train.long_eval.freeze_ratio)", ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.02, 1, 0.92))
    return fig


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--store", action="append", required=True, help="MLflow tracking URI (repeatable)")
    p.add_argument("--runs", default=None, help="only runs whose name matches this regular expression")
    p.add_argument("--out", type=Path, required=True, help="PNG of the figure")
    a = p.parse_args(argv)
    from ppgail.analysis.style import save_figure

    df, skipped = collect(a.store, a.runs)
    if skipped:
        print(f"[long_curves] no long/* curves (train.long_eval.every=0) in: {', '.join(sorted(skipped))}")
    if df.empty:
        raise SystemExit(f"[long_curves] no GAIL run with long/* curves in {a.store}"
                         + (f" matching --runs {a.runs!r}" if a.runs else ""))
    save_figure(figure(df), a.out)
    print(f"[long_curves] {df['run'].nunique()} run(s), figure {a.out}")


if __name__ == "__main__":
    main()
