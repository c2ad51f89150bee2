"""The chase ablation's table and figure (issue "Learn the chase", item 4): every held-out
long-horizon metric per configuration, read back from MLflow.

Each GAIL job of a sweep (``python train.py -m experiment=chase_ablation``) is its own MLflow
run; ``python -m ppgail.stages.evaluate run_id=...`` logs its long-horizon comparison into it
as ``final/long/<source>/<metric>`` (``ppgail.analysis.long_horizon``; sources ``expert``,
``gail_best``, ``gail_last``, ``bc``, ``bc_start``, ``random``). This module collects those metrics from one
or more stores into one long table (one row per run x source x metric), labels each run by
its configuration (trainer, lever, critic input) and seed, and draws one panel per metric:
every configuration's value per seed (points) and mean (bar), the expert, BC and BC with the set
noise (``bc_start``; means over the seeds present) as reference lines; the table gives each seed
next to its own expert, and the last column says whether the source met the whole chase goal
(``final/goal/<source>/goal_met``, :mod:`ppgail.analysis.goal`; a mean row gives the share of
seeds). Runs without long-horizon metrics are listed and skipped, never silently dropped.

    python -m ppgail.analysis.ablation --store sqlite:///outputs/mlflow.db \
        --out docs/img/chase_ablation.png --table docs/chase_ablation.md

Runs evaluated without MLflow (``tracker=none``, e.g. on a cluster) are read from their
evaluate output directories instead, labelled on the command line (``CONFIG@SEED=DIR``):

    python -m ppgail.analysis.ablation --out chase_ablation.png \
        --evaluated ppo/chase_noise@34=<evaluate dir> --evaluated es/chase_noise@34=<...>
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pandas as pd

# (key under final/long/<source>/, column title); the chase's judges (issue 12 "Goal")
METRICS = (
    ("pursuit_alignment_mean", "pursuit alignment"),
    ("threatened_escape_alignment_mean", "escape (threatened)"),
    ("contact_rate", "contact rate"),
    ("nearest_prey_distance_mean", "predator-nearest-prey distance"),
    ("polarization_mean", "prey polarization"),
    ("prey_nn_distance_mean", "prey nearest-neighbour distance"),   # the school's spacing
    ("prey/feat_sinkhorn_mean", "prey feat. Sinkhorn"),
    ("predator/feat_sinkhorn_mean", "predator feat. Sinkhorn"),
    ("goal_met", "whole goal met"),                                 # final/goal/<source>/goal_met
)
POLICY_SOURCES = ("gail_best", "gail_last")
REFERENCES = ("expert", "bc", "bc_start", "random")


def metric_value(m: dict, source: str, key: str) -> float | None:
    """The value of ``key`` (:data:`METRICS`) for ``source`` among a run's metrics ``m``."""
    if key == "goal_met":
        return m.get(f"final/goal/{source}/goal_met")
    return m.get(f"final/long/{source}/{key}")


def run_label(tags: dict, params: dict) -> str:
    """``trainer/lever[/critic=...][/predator fixed]`` of a GAIL run (its configuration
    without the seed). ``predator fixed``: ES with ``es.predator.lr=0`` (the predator keeps
    its start, e.g. BC, and only the prey learn), however it was set."""
    trainer = tags.get("trainer", params.get("trainer.name", "?"))
    label = f"{trainer}/{params.get('lever_name', 'none')}"
    ci = tags.get("critic_input", "embedding")
    label += f"/critic={ci}" if ci != "embedding" else ""
    try:
        fixed = trainer == "es" and float(params.get("es.predator.lr", "nan")) == 0.0
    except ValueError:
        fixed = False
    return label + ("/predator fixed" if fixed else "")


SEED_SUFFIX = re.compile(r"-s\d+$")


def name_label(run_name: str) -> str:
    """``--label run``: a run's name without its trailing ``-s<seed>``, so that runs named
    ``<config>-s0``, ``<config>-s1`` group as one configuration whatever overrides they
    differ in (the configuration label shows only trainer, lever and critic input)."""
    return SEED_SUFFIX.sub("", run_name)


def gail_runs(stores: list[str], runs: str | None = None, sweep: str | None = None):
    """``(uri, client, run)`` of every GAIL run (tag ``stage=gail``) of ``stores`` (MLflow
    tracking URIs), only those whose name matches the regular expression ``runs`` and, when
    given, tagged ``sweep``."""
    from mlflow.tracking import MlflowClient

    pattern = re.compile(runs) if runs else None
    for uri in stores:
        client = MlflowClient(tracking_uri=uri)
        exps = [e.experiment_id for e in client.search_experiments()]
        for r in client.search_runs(exps) if exps else []:
            tags = r.data.tags
            if tags.get("stage") != "gail" or (sweep and tags.get("sweep") != sweep):
                continue
            if pattern and not pattern.search(r.info.run_name or r.info.run_id):
                continue
            yield uri, client, r


def collect(stores: list[str], sweep: str | None = None,
            runs: str | None = None, label: str = "config") -> tuple[pd.DataFrame, list[str]]:
    """``(table, skipped)``: columns ``store, run, config, seed, source, metric, value`` from
    every GAIL run of ``stores`` (MLflow tracking URIs; only runs tagged ``sweep`` when
    given, only runs whose name matches the regular expression ``runs`` when given), and the
    names of the GAIL runs that have no long-horizon metrics. The references (expert, BC,
    random) are taken once per seed, so a selection should share one BC per seed: select
    with ``runs`` when a store holds runs started from differently trained BC policies.
    ``label="run"`` labels runs by :func:`name_label` instead of :func:`run_label`."""
    if label not in ("config", "run"):
        raise ValueError(f"label must be 'config' or 'run', got {label!r}")
    rows, skipped = [], []
    for uri, _, r in gail_runs(stores, runs, sweep):
        tags, params, m = r.data.tags, r.data.params, r.data.metrics
        have = [k for k in m if k.startswith("final/long/")]
        if not have:
            skipped.append(r.info.run_name or r.info.run_id)
            continue
        name = r.info.run_name or r.info.run_id
        rows += metric_rows(m, uri, name, run_label(tags, params) if label == "config" else name_label(name),
                            int(float(params.get("seed", -1))))
    return pd.DataFrame(rows, columns=COLUMNS), skipped


COLUMNS = ["store", "run", "config", "seed", "source", "metric", "value"]


def metric_rows(m: dict, store: str, run: str, config: str, seed: int) -> list[dict]:
    """The long table's rows (:data:`COLUMNS`) of one run's metrics ``m``."""
    rows = []
    for src in POLICY_SOURCES + REFERENCES:
        for key, _ in METRICS:
            v = metric_value(m, src, key)
            if v is not None:
                rows.append({"store": store, "run": run, "config": config, "seed": seed,
                             "source": src, "metric": key, "value": float(v)})
    return rows


def collect_dirs(specs: list[str]) -> pd.DataFrame:
    """The long table of evaluate output directories, each given as ``CONFIG@SEED=DIR``
    (``ppo/chase_noise@34=outputs/eval/ppo34``): the configuration label and seed come from
    the argument, the metrics from the directory's tables
    (:func:`ppgail.analysis.long_horizon.read_metrics`). Errors name the argument."""
    from ppgail.analysis.long_horizon import read_metrics

    rows = []
    for spec in specs:
        head, sep, directory = spec.partition("=")
        config, at, seed = head.rpartition("@")
        if not sep or not at or not config or not directory or not seed.lstrip("-").isdigit():
            raise ValueError(f"--evaluated {spec!r}: expected CONFIG@SEED=DIR, e.g. "
                             f"ppo/chase_noise@34=outputs/eval/ppo34")
        rows += metric_rows(read_metrics(directory), "dir", f"{config}-s{seed}", config, int(seed))
    return pd.DataFrame(rows, columns=COLUMNS)


def disambiguate(df: pd.DataFrame) -> pd.DataFrame:
    """Two runs with the same configuration label and seed differ in something the label does
    not show (another learning rate, budget, ...): their rows get the run name appended, so
    they are never averaged together."""
    d = df.copy()
    n = d.groupby(["config", "seed"])["run"].transform("nunique")
    d.loc[n > 1, "config"] = d.loc[n > 1, "config"] + " [" + d.loc[n > 1, "run"] + "]"
    return d


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (row, seed), rows ``expert``, ``random``, ``bc`` and ``<config> best|last``,
    and for a row with several seeds also their ``mean``: values of one seed compare with that
    seed's expert (each seed simulates its own expert data and trains its own BC)."""
    if df.empty:
        raise ValueError("no long-horizon metrics to summarise (run the evaluate stage on the runs first)")
    d = disambiguate(df)
    ref = d["source"].isin(REFERENCES)
    d.loc[ref, "row"] = d.loc[ref, "source"]
    d.loc[~ref, "row"] = d.loc[~ref, "config"] + " " + d.loc[~ref, "source"].str.replace("gail_", "")
    # a reference's value is the same for every run of one seed: count it once per seed
    d = pd.concat([d[ref].drop_duplicates(["row", "seed", "metric"]), d[~ref]])
    d["seed"] = d["seed"].astype(str)
    tab = d.pivot_table(index=["row", "seed"], columns="metric", values="value", aggfunc="mean")
    means = d.groupby(["row", "metric"])["value"].mean().unstack("metric")
    multi = d.groupby("row")["seed"].nunique()
    means = means.loc[multi[multi > 1].index]
    means.index = pd.MultiIndex.from_product([means.index, ["mean"]], names=["row", "seed"])
    tab = pd.concat([tab, means]) if len(means) else tab
    tab = tab.reindex(columns=[k for k, _ in METRICS if k in tab.columns])
    rows = [r for r in REFERENCES if r in tab.index.get_level_values(0)]
    rows += sorted(r for r in set(tab.index.get_level_values(0)) if r not in REFERENCES)
    order = sorted(tab.index, key=lambda ix: (rows.index(ix[0]), ix[1] == "mean", ix[1]))
    return tab.loc[order]


def markdown(tab: pd.DataFrame) -> str:
    names = dict(METRICS)
    head = ["row", "seed"] + [names[c] for c in tab.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (row, seed), r in tab.iterrows():
        vals = [f"{r[c]:.3f}" if pd.notna(r[c]) else "" for c in tab.columns]
        lines.append("| " + " | ".join([str(row), str(seed)] + vals) + " |")
    return "\n".join(lines) + "\n"


def figure(df: pd.DataFrame):
    """One panel per metric: per configuration and source (best, last) the seeds' values as
    points over their mean as a bar; expert (red) and BC (green) means as dashed lines."""
    import matplotlib.pyplot as plt
    import seaborn as sns

    from ppgail.analysis.style import source_color, use_style

    use_style()
    df = disambiguate(df)
    pol = df[df["source"].isin(POLICY_SOURCES)].copy()
    pol["source"] = pol["source"].str.replace("gail_", "")
    keys = [k for k, _ in METRICS if k in set(df["metric"])]
    ncol = min(4, len(keys))
    nrow = -(-len(keys) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow), squeeze=False)
    names = dict(METRICS)
    order = sorted(pol["config"].unique())
    for ax, key in zip(axes.flat, keys, strict=False):
        sub = pol[pol["metric"] == key]
        if len(sub):
            sns.barplot(data=sub, x="config", y="value", hue="source", order=order, ax=ax,
                        errorbar=None, alpha=0.45, palette={"best": "#9ecae1", "last": "#1f77b4"})
            sns.stripplot(data=sub, x="config", y="value", hue="source", order=order, ax=ax,
                          dodge=True, palette={"best": "#3182bd", "last": "#08306b"}, legend=False, size=5)
        for ref in ("expert", "bc", "bc_start"):
            v = df[(df["source"] == ref) & (df["metric"] == key)].drop_duplicates("seed")["value"]
            if len(v):
                ax.axhline(float(v.mean()), color=source_color(ref), ls="--", lw=1.5, label=ref)
        ax.set_title(names[key])
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(axis="x", rotation=35)
        for t in ax.get_xticklabels():
            t.set_ha("right")
        if ax.get_legend():
            ax.get_legend().remove()
    for ax in list(axes.flat)[len(keys):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    seen = dict(zip(labels, handles, strict=True))
    fig.legend(seen.values(), seen.keys(), loc="upper center", ncol=len(seen), frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--store", action="append", default=[], help="MLflow tracking URI (repeatable)")
    p.add_argument("--evaluated", action="append", default=[], metavar="CONFIG@SEED=DIR",
                   help="an evaluate output directory of a run evaluated without MLflow (repeatable)")
    p.add_argument("--sweep", default=None, help="only runs tagged with this sweep name")
    p.add_argument("--runs", default=None, help="only runs whose name matches this regular expression")
    p.add_argument("--label", choices=("config", "run"), default="config",
                   help="group runs by configuration (trainer/lever/critic) or by run name "
                        "without its -s<seed> suffix")
    p.add_argument("--out", type=Path, required=True, help="PNG of the figure")
    p.add_argument("--table", type=Path, default=None, help="markdown table (default: printed)")
    a = p.parse_args(argv)
    from ppgail.analysis.style import save_figure

    if not a.store and not a.evaluated:
        p.error("give at least one --store or --evaluated")
    df, skipped = collect(a.store, a.sweep, a.runs, a.label) if a.store else (pd.DataFrame(columns=COLUMNS), [])
    if skipped:
        print(f"[ablation] no long-horizon metrics (evaluate not run) in: {', '.join(sorted(skipped))}")
    if a.evaluated:
        try:
            df = pd.concat([d for d in (df, collect_dirs(a.evaluated)) if not d.empty], ignore_index=True)
        except (ValueError, FileNotFoundError) as err:
            raise SystemExit(f"[ablation] {err}") from err
    if df.empty:
        raise SystemExit(f"[ablation] no GAIL run with long-horizon metrics in {a.store}")
    md = markdown(summary(df))
    save_figure(figure(df), a.out)
    if a.table:
        a.table.write_text(md)
    print(md)
    print(f"[ablation] figure {a.out}")


if __name__ == "__main__":
    main()
