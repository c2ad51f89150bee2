"""Model comparison on swarm and predator metrics (thesis §6.1, figures 23-24).

The trained policies and the Couzin model are rolled out from the *same* expert initial
states (frame 0 of expert windows) and compared with the expert windows themselves on the
metrics of :mod:`ppgail.metrics.swarm`: polarization, angular momentum, degree of sparsity
and, with a predator, mean predator-prey distance, predator -> nearest-prey distance and
escape alignment.

**The expert band** of a metric is the mean ± one standard deviation of the metric pooled over
all expert windows and frames (the thesis quotes e.g. "polarization 0.68 ± 0.28"); it is drawn
as a horizontal band. For each source the table gives the mean and std pooled over its
episodes and steps, and ``in_band``: the fraction of time steps at which the source's mean
curve (mean over episodes at that step, the line drawn in the figure) lies inside the band.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np
import pandas as pd
import torch

from ppgail.analysis.style import save_figure, source_color, use_style
from ppgail.metrics import swarm
from ppgail.metrics.labels import label
from ppgail.sim.arena import ArenaState
from ppgail.sim.rollout import policy_rollout  # noqa: F401  (re-exported: the one rollout loop)

SWARM_METRICS = ("polarization", "angular_momentum", "sparsity")
PREDATOR_METRICS = ("predator_prey_distance", "nearest_prey_distance", "escape_alignment")


def metric_names(n_predators: int) -> tuple[str, ...]:
    return SWARM_METRICS + (PREDATOR_METRICS if n_predators else ())


def metric_series(
    pos: torch.Tensor, heading: torch.Tensor, present: torch.Tensor | None, n_predators: int
) -> dict[str, np.ndarray]:
    """The comparison metrics of trajectories ``pos [E, T, A, 2]``, ``heading [E, T, A]``:
    ``{metric: [E, T]}`` (NaN where undefined, e.g. no prey present)."""
    if pos.dim() != 4:
        raise ValueError(f"expected pos [E, T, A, 2], got {tuple(pos.shape)}")
    allm = swarm.swarm_metrics(pos.float(), heading.float(), present, n_predators)
    return {k: allm[k].detach().cpu().double().numpy() for k in metric_names(n_predators)}


@torch.no_grad()
def couzin_rollout(model, init: ArenaState, steps: int, generator: torch.Generator | None = None):
    """The Couzin model (``ppgail.sim.couzin.CouzinModel``) from the same states ``[E, A]``."""
    return model.simulate(init, steps, generator=generator)


def nanmean0(v: np.ndarray) -> np.ndarray:
    """Mean over episodes (axis 0) ignoring NaN/inf; NaN where a step has no finite value."""
    v = np.where(np.isfinite(v), v, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(v, axis=0)


def expert_band(expert: Mapping[str, np.ndarray]) -> dict[str, tuple[float, float]]:
    """``{metric: (mean, std)}`` pooled over all expert windows and frames (NaNs ignored)."""
    out = {}
    for k, v in expert.items():
        v = np.asarray(v, dtype=float)
        v = v[np.isfinite(v)]
        out[k] = (float(v.mean()), float(v.std())) if v.size else (float("nan"), float("nan"))
    return out


def compare_table(
    series: Mapping[str, Mapping[str, np.ndarray]], band: Mapping[str, tuple[float, float]]
) -> pd.DataFrame:
    """Rows (source, metric) with ``mean``, ``std`` (pooled over episodes and steps) and
    ``in_band`` (fraction of steps whose episode-mean lies in the expert mean ± std)."""
    rows = []
    for source, by_metric in series.items():
        for metric, v in by_metric.items():
            v = np.asarray(v, dtype=float)
            finite = v[np.isfinite(v)]
            m, s = band.get(metric, (float("nan"), float("nan")))
            curve = nanmean0(v)
            ok = np.isfinite(curve)
            inside = (curve >= m - s) & (curve <= m + s) & ok
            rows.append({
                "source": source,
                "metric": metric,
                "mean": float(finite.mean()) if finite.size else float("nan"),
                "std": float(finite.std()) if finite.size else float("nan"),
                "in_band": float(inside.sum() / ok.sum()) if ok.any() else float("nan"),
                "expert_mean": m,
                "expert_std": s,
            })
    return pd.DataFrame(rows)


def table_metrics(table: pd.DataFrame, prefix: str = "eval_final") -> dict[str, float]:
    """MLflow metrics ``<prefix>/<source>/<metric>_mean|_std|_in_band`` of a comparison table."""
    out = {}
    for r in table.itertuples():
        for field in ("mean", "std", "in_band"):
            v = float(getattr(r, field))
            if np.isfinite(v):
                out[f"{prefix}/{r.source}/{r.metric}_{field}"] = v
    return out


def plot_comparison(
    series: Mapping[str, Mapping[str, np.ndarray]],
    band: Mapping[str, tuple[float, float]],
    metrics: tuple[str, ...],
    units: str = "arena units",
    title: str | None = None,
):
    """One panel per metric: each source's mean over episodes against the time step, the
    expert band (pooled mean ± std, shaded) and the pooled expert mean (dotted)."""
    import matplotlib.pyplot as plt

    use_style()
    n = len(metrics)
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    for ax, metric in zip(axes.flat, metrics, strict=False):
        m, s = band[metric]
        ax.axhspan(m - s, m + s, color="#c0392b", alpha=0.12, lw=0, label="expert band (mean ± std)")
        ax.axhline(m, color="#c0392b", ls=":", lw=1.2, label="expert pooled mean")
        for source, by_metric in series.items():
            v = np.asarray(by_metric[metric], dtype=float)
            mu = nanmean0(v)
            t = np.arange(mu.shape[0])
            ax.plot(t, mu, color=source_color(source), lw=1.8,
                    ls="-" if source != "expert" else (0, (4, 1.5)), label=f"{source} (mean)")
        name, ylabel = label(metric, units)
        ax.set_title(name)
        ax.set_xlabel("time step")
        ax.set_ylabel(ylabel)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False,
               bbox_to_anchor=(0.5, -0.02))
    if title:
        fig.suptitle(title, fontsize=14, fontweight="bold")
    fig.tight_layout(rect=(0, 0.05, 1, 0.97 if title else 1))
    return fig


def write_comparison(table: pd.DataFrame, fig, out_dir, name: str = "compare"):
    """``<name>.csv`` and ``<name>.png`` under ``out_dir`` (atomically); returns both paths."""
    from pathlib import Path

    from ppgail.data.schema import atomic_path

    out_dir = Path(out_dir)
    csv = out_dir / f"{name}.csv"
    with atomic_path(csv) as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    png = save_figure(fig, out_dir / f"{name}.png")
    return csv, png


# ----------------------------------------------------------------------------- section
def report(ctx, out) -> None:
    """Section "Swarm and predator metrics (§6.1)" of ``summary.md``: expert windows vs
    policy and Couzin rollouts of ``evaluate.compare_steps`` (default ``train.pert_steps``)
    from the same frame-0 states; the band is pooled over every expert window."""
    from ppgail.analysis.report import markdown_table
    from ppgail.analysis.runs import couzin_model
    from ppgail.sim.rollout import initial_state

    cfg, ds, device = ctx.cfg, ctx.ds, ctx.device
    idx = ctx.windows(int(cfg.evaluate.episodes), "compare")
    steps = int(cfg.evaluate.compare_steps or cfg.train.pert_steps)
    init = initial_state(ds, idx, device)
    g = ctx.generator("compare")
    npred = int(ds.n_predators)
    i = idx.to(ds.pos.device)
    series = {"expert": metric_series(ds.pos[i], ds.heading[i], ds.present[i], npred)}
    for name, p in ctx.named.items():
        ro = policy_rollout(ctx.arena, p, init, steps, g)
        series[name] = metric_series(ro.pos, ro.heading, ro.present, npred)
    try:
        ro = couzin_rollout(couzin_model(cfg, ds, device), init, steps, g)
        series["couzin"] = metric_series(ro.pos, ro.heading, ro.present, npred)
    except (ValueError, KeyError, AttributeError) as err:
        out.skipped["couzin baseline"] = str(err)
    band = expert_band(metric_series(ds.pos, ds.heading, ds.present, npred))
    tab = compare_table(series, band)
    names = metric_names(npred)
    fig = plot_comparison(series, band, names, ctx.units,
                          f"{cfg.expert.name}: swarm{' and predator' if npred else ''} metrics "
                          f"({len(idx)} initial states, {steps} steps)")
    out.add(*write_comparison(tab, fig, out.dir, "compare"))
    out.log(table_metrics(tab))
    show = tab.pivot(index="metric", columns="source", values="in_band").reindex(names)
    out.section(
        "Swarm and predator metrics (§6.1)",
        f"![compare](compare.png)\n\nTable: [compare.csv](compare.csv). Fraction of time "
        f"inside the expert band (mean ± std pooled over all {ds.n_windows} expert windows; "
        f"{steps}-step rollouts, see the long-horizon section for the held-out comparison):\n\n"
        + markdown_table(show.reset_index(), ".2f"),
    )
