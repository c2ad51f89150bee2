"""Figures of the long-horizon comparison (:mod:`ppgail.analysis.long_horizon`)."""

from __future__ import annotations

import warnings

import numpy as np

from ppgail.analysis.style import source_color, use_style
from ppgail.metrics.labels import label


def _mean(v: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(np.where(np.isfinite(v), v, np.nan), 0)


def colour_of(source: str) -> str:
    """A source's colour: every ``gail*`` source (best, last, swaps) has GAIL's, ``bc_start``
    (BC with ``train.start_scale``'s noise) BC's."""
    return source_color("gail" if source.startswith("gail") else "bc" if source == "bc_start" else source)


def metric_over_time(series: dict, metric: str, units: str, steps: int, ref: str = "expert"):
    """One metric against the time step: each source's mean over episodes, the reference's
    per-step mean ± sd shaded (the band)."""
    import matplotlib.pyplot as plt

    use_style()
    fig, ax = plt.subplots(figsize=(9.0, 4.2))
    r = series[ref][metric]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        m, s = np.nanmean(r, 0), np.nanstd(r, 0)
    t = np.arange(m.shape[0])
    ax.fill_between(t, m - s, m + s, color=source_color("expert"), alpha=0.15, lw=0,
                    label="expert band (mean ± sd over episodes)")
    styles = {"gail_last": (0, (5, 2)), "random": (0, (1, 1.5))}
    for source, by in series.items():
        ax.plot(t, _mean(by[metric]), color=colour_of(source), lw=2.0 if source == ref else 1.6,
                ls=styles.get(source, "-"), label=source)
    title, ylabel = label(metric, units)
    ax.set_title(f"{title} ({steps} steps)")
    ax.set_xlabel("time step")
    ax.set_ylabel(ylabel)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    return fig  # save_figure's bbox_inches="tight" keeps the outside legend


def pursuit_panels(series: dict, sources: tuple[str, ...], units: str):
    """Predator-to-nearest-prey distance (top) and pursuit alignment (bottom) against time,
    one column per source (expert and GAIL side by side): every episode thin, the mean bold."""
    import matplotlib.pyplot as plt

    use_style()
    metrics = ("nearest_prey_distance", "pursuit_alignment")
    fig, axes = plt.subplots(2, len(sources), figsize=(6.0 * len(sources), 6.8), squeeze=False,
                             sharey="row")
    for j, source in enumerate(sources):
        for i, metric in enumerate(metrics):
            ax = axes[i, j]
            v = series[source][metric]
            t = np.arange(v.shape[1])
            for row in v:
                ax.plot(t, row, color=colour_of(source), lw=0.6, alpha=0.25)
            ax.plot(t, _mean(v), color=colour_of(source), lw=2.2, label=f"{source} (mean)")
            title, ylabel = label(metric, units)
            ax.set_title(f"{source}: {title}")
            ax.set_xlabel("time step")
            ax.set_ylabel(ylabel)
        axes[1, j].set_ylim(-1.05, 1.05)
    fig.tight_layout()
    return fig
