"""Paired comparison of long-horizon sources against a baseline (issue 12's "at least as good as
BC, by more than the judge's noise").

The long-horizon sources all start from the same held-out states, and the policy sources
draw their action noise from one stream (common random numbers,
:func:`ppgail.analysis.long_horizon.report`): two sources with the same weights give the
same rollouts, and close policies share most of their noise. Episode ``i`` of a source, of
the baseline and of the expert reference therefore form one paired unit.

Per source ``s`` and metric ``m``, with ``mean`` the pooled mean over the finite (episode,
step) values as in :func:`ppgail.analysis.long_horizon.metric_table`:

* ``delta = mean_s - mean_base``: how far ``s`` moved the metric from the baseline;
* ``gain = |mean_base - mean_expert| - |mean_s - mean_expert|``: how much closer to the
  expert ``s`` is than the baseline (> 0: closer);
* ``*_lo`` / ``*_hi``: the 95 % percentile interval of a paired bootstrap over episodes
  (``scipy.stats.bootstrap`` with ``paired=True``; an episode index resamples the source's,
  the baseline's and the expert's values together);
* ``verdict``: ``closer`` when ``gain_lo > 0``, ``further`` when ``gain_hi < 0``, else
  ``tie`` (these episodes do not tell the two apart);
* ``expert_sd``: the sd of the expert's per-episode means, the scale of the forest plot
  (:func:`gain_plot`), which puts metrics of different units side by side.

A statistic with no finite value in a resample (a metric that is NaN for every resampled
episode) gives NaN bounds and the verdict ``tie``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd

VERDICTS = ("closer", "tie", "further")


def episode_sums(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sums, counts)`` over the finite values of each episode of ``v [E, S]``: the pooled
    mean of any set of episodes is ``sums.sum() / counts.sum()``."""
    fin = np.isfinite(v)
    return np.where(fin, v, 0.0).sum(1), fin.sum(1).astype(float)


def _pooled(s, c, axis):
    with np.errstate(invalid="ignore", divide="ignore"):
        return s.sum(axis) / c.sum(axis)


def _delta(ss, sc, bs, bc, es, ec, axis=-1):
    return _pooled(ss, sc, axis) - _pooled(bs, bc, axis)


def _gain(ss, sc, bs, bc, es, ec, axis=-1):
    e = _pooled(es, ec, axis)
    return np.abs(_pooled(bs, bc, axis) - e) - np.abs(_pooled(ss, sc, axis) - e)


def _interval(data, stat, resamples: int, rng) -> tuple[float, float]:
    from scipy.stats import bootstrap

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate (identical) samples; NaN resamples
        res = bootstrap(data, stat, paired=True, vectorized=True, axis=-1, method="percentile",
                        n_resamples=int(resamples), rng=rng)
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return (lo, hi) if math.isfinite(lo) and math.isfinite(hi) else (math.nan, math.nan)


def paired_table(series: dict, base: str, ref_key: str = "expert", resamples: int = 2000,
                 rng: np.random.Generator | None = None) -> pd.DataFrame:
    """Rows (source, metric) of every source but ``base`` and ``ref_key`` against ``base``
    (module docstring). ``series``: ``{source: {metric: [E, S]}}`` with the same episodes
    (initial states) in the same order for every source."""
    if base not in series or ref_key not in series:
        raise KeyError(f"paired_table needs the sources {base!r} and {ref_key!r}, got {list(series)}")
    rng = np.random.default_rng(0) if rng is None else rng
    e = series[ref_key][next(iter(series[ref_key]))].shape[0]
    rows = []
    for source, by in series.items():
        if source in (base, ref_key):
            continue
        for metric in by:
            if metric not in series[base] or metric not in series[ref_key]:
                continue
            arrays = [series[source][metric], series[base][metric], series[ref_key][metric]]
            if any(a.shape[0] != e for a in arrays):
                raise ValueError(f"paired_table: {metric} has {[a.shape[0] for a in arrays]} "
                                 f"episodes for {source}/{base}/{ref_key}; they must share the "
                                 "initial states")
            data = tuple(x for a in arrays for x in episode_sums(a))
            delta, gain = float(_delta(*data)), float(_gain(*data))
            if e > 1 and math.isfinite(gain):
                d_lo, d_hi = _interval(data, _delta, resamples, rng)
                g_lo, g_hi = _interval(data, _gain, resamples, rng)
            else:
                d_lo = d_hi = g_lo = g_hi = math.nan
            verdict = "closer" if g_lo > 0 else "further" if g_hi < 0 else "tie"
            ref = data[4] / np.where(data[5] > 0, data[5], np.nan)
            ref = ref[np.isfinite(ref)]
            rows.append({"source": source, "base": base, "metric": metric, "delta": delta,
                         "delta_lo": d_lo, "delta_hi": d_hi, "gain": gain, "gain_lo": g_lo,
                         "gain_hi": g_hi, "verdict": verdict, "episodes": e,
                         "expert_sd": float(ref.std(ddof=1)) if ref.size > 1 else math.nan})
    return pd.DataFrame(rows)


def _in_sd(t: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(gain, xerr [2, n])`` of paired rows in units of their ``expert_sd`` (NaN where the
    row or its scale is missing; zero-length error bars there)."""
    sd = t.expert_sd.where(t.expert_sd > 0)
    g, lo, hi = (np.asarray(t[c] / sd, dtype=float) for c in ("gain", "gain_lo", "gain_hi"))
    return g, np.nan_to_num(np.vstack([g - lo, hi - g]).clip(min=0))


def gain_plot(tab: pd.DataFrame, sources: list[str], metrics: list[str]):
    """Forest plot: per metric (rows) the gain over the baseline with its 95 % interval, in
    units of the expert's per-episode sd (``expert_sd``), one marker per source; right of 0 is
    closer to the expert than the baseline."""
    import matplotlib.pyplot as plt

    metrics = [m for m in metrics if m in set(tab.metric)]
    fig, ax = plt.subplots(figsize=(7, 0.45 * max(len(metrics), 2) + 1.2))
    off = np.linspace(-0.25, 0.25, max(len(sources), 1)) if len(sources) > 1 else [0.0]
    for k, src in enumerate(sources):
        g, err = _in_sd(tab[tab.source == src].set_index("metric").reindex(metrics))
        ax.errorbar(g, np.arange(len(metrics)) + off[k], xerr=err, fmt="o", capsize=3, label=src)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(np.arange(len(metrics)), metrics)
    ax.invert_yaxis()
    base = tab.base.iloc[0] if len(tab) else "base"
    ax.set_xlabel(f"gain over {base} in expert episode sd: (|{base} - expert| - |source - expert|)"
                  " / sd, 95 % paired bootstrap", fontsize=8)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def seeds_plot(tables: dict, sources: list[str], metrics: list[str]):
    """Forest plot over runs: one panel per metric, one row per run (``tables``: ``{label:
    paired table}``, e.g. one per seed), the gain of each of ``sources`` over the run's base
    with its interval, in units of that run's expert episode sd."""
    import matplotlib.pyplot as plt

    labels = list(tables)
    fig, axes = plt.subplots(1, len(metrics), figsize=(2.6 * len(metrics) + 1, 0.35 * len(labels) + 1.6),
                             sharey=True, squeeze=False)
    off = np.linspace(-0.2, 0.2, len(sources)) if len(sources) > 1 else [0.0]
    for ax, metric in zip(axes[0], metrics, strict=True):
        for k, src in enumerate(sources):
            t = pd.concat([tables[lab][(tables[lab].source == src) & (tables[lab].metric == metric)]
                           .iloc[:1].assign(run=lab) for lab in labels]).set_index("run").reindex(labels)
            g, err = _in_sd(t)
            ax.errorbar(g, np.arange(len(labels)) + off[k], xerr=err, fmt="o", ms=4, capsize=2,
                        label=src)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(metric, fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_yticks(np.arange(len(labels)), labels)
    axes[0][0].invert_yaxis()
    bases = sorted({str(t.base.iloc[0]) for t in tables.values() if len(t)})
    fig.supxlabel(f"gain over {'/'.join(bases)} in expert episode sd (> 0: closer to the expert; "
                  "95 % paired bootstrap)", fontsize=8)
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig
