"""Where a source's transitions differ from the expert's, one feature channel at a time.

The encoder-free Sinkhorn (:mod:`ppgail.metrics.transition_features`) is one number over the
whole standardised cloud: 15 channels for a prey (speed, turn, three neighbours, the
predator), 6 for the predator. It says *how far* a source is, not *where*. This module breaks
it down per channel: the 1-D Wasserstein distance (``scipy.stats.wasserstein_distance``)
between a source's channel and the expert's, both standardised by the expert train split's
:class:`~ppgail.metrics.transition_features.Standardiser`, so ``w1 = 1`` is one expert
standard deviation of displacement. Marginals miss what lies in the joint (a source can
match every channel and still pair them wrongly), so this explains the Sinkhorn; it does not
replace it.

It is what showed (docs/results.md, session 18) that the Couzin prey turn at ``env.max_turn``
on about 80 % of their frames while every learned prey does so on under 10 %, and that the
learned schools lack the expert's repulsion zone (nearest-neighbour distance q10 0.3-0.5
against 0.85 arena units). :func:`turn_histograms` draws the first.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import torch

from ppgail.metrics.transition_features import Standardiser, feature_names


def marginal_table(feats: dict[str, dict[str, torch.Tensor]], standardiser: Standardiser,
                   ref: str = "expert") -> pd.DataFrame:
    """Rows ``(source, role, feature)`` with ``w1`` (standardised units, against ``ref``) and
    the channel's q10 / q50 / q90 in its own units (arena units, radians, per step).

    ``feats``: ``{source: {role: standardised features [M, F]}}`` as
    :meth:`Standardiser.features` returns them; ``ref`` must be one of the sources."""
    from scipy.stats import wasserstein_distance

    if ref not in feats:
        raise KeyError(f"the reference source {ref!r} is not among {sorted(feats)}")
    rows = []
    for role in standardiser.mean:
        if role not in feats[ref] or feats[ref][role].shape[0] == 0:
            continue
        names = feature_names(role, standardiser.n_predators, standardiser.k,
                              standardiser.headings)
        mean = standardiser.mean[role].double().numpy()
        std = standardiser.std[role].double().numpy()
        r = feats[ref][role].double().cpu().numpy()
        for src, by in feats.items():
            if role not in by or by[role].shape[0] == 0:
                continue
            x = by[role].double().cpu().numpy()
            q = np.quantile(x * std + mean, [0.1, 0.5, 0.9], axis=0)
            for j, name in enumerate(names):
                rows.append({"source": src, "role": role, "feature": name,
                             "w1": float(wasserstein_distance(x[:, j], r[:, j])),
                             "q10": float(q[0, j]), "q50": float(q[1, j]), "q90": float(q[2, j])})
    return pd.DataFrame(rows, columns=["source", "role", "feature", "w1", "q10", "q50", "q90"])


def largest(table: pd.DataFrame, source: str, n: int = 3) -> dict[str, list[tuple[str, float]]]:
    """``{role: [(feature, w1), ...]}``: the ``n`` channels where ``source`` is furthest off."""
    out = {}
    for role, g in table[table.source == source].groupby("role", sort=True):
        top = g.nlargest(n, "w1")
        out[str(role)] = [(str(f), float(w)) for f, w in zip(top.feature, top.w1, strict=True)]
    return out


def heatmap(table: pd.DataFrame, ref: str = "expert"):
    """One heat map per role, stacked: channels (rows) x sources (columns), cells ``w1``."""
    import matplotlib.pyplot as plt
    import seaborn as sns

    from ppgail.analysis.style import use_style

    use_style()
    tab = table[table.source != ref]
    roles = list(dict.fromkeys(tab.role))
    if not roles:
        raise ValueError(f"no source besides the reference {ref!r} to draw")
    sizes = [tab[tab.role == r].feature.nunique() for r in roles]
    fig, axes = plt.subplots(len(roles), 1, figsize=(3.0 + 1.2 * tab.source.nunique(),
                                                     1.6 * len(roles) + 0.36 * sum(sizes)),
                             squeeze=False, gridspec_kw={"height_ratios": sizes})
    vmax = max(0.5, float(tab.w1.max()))
    for ax, role in zip(axes[:, 0], roles, strict=True):
        g = tab[tab.role == role]
        piv = g.pivot(index="feature", columns="source", values="w1").reindex(
            index=list(dict.fromkeys(g.feature)), columns=list(dict.fromkeys(g.source)))
        sns.heatmap(piv, ax=ax, annot=True, fmt=".2f", cmap="rocket_r", vmin=0.0, vmax=vmax,
                    cbar=True, annot_kws={"fontsize": 7})
        ax.set_title(f"{role}: 1-D Wasserstein to the {ref} (expert sd)")
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_xticks(ax.get_xticks(), ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout(h_pad=1.5)
    return fig


# the variants of one source share its colour (long_horizon_plots' rule) and differ by line style
LINE_STYLES = {"gail_last": "--", "bc_start": "--", "expert_predator_gail_prey": "-.", "gail_predator_expert_prey": ":",
               "bc_predator_gail_prey": "-.", "gail_predator_bc_prey": ":"}


def turn_histograms(feats: dict[str, dict[str, torch.Tensor]], standardiser: Standardiser,
                    max_turn: float, ref: str = "expert", bins: int = 41):
    """The per-step turn (degrees) of every source, one panel per role, the reference filled;
    dotted lines at ``± max_turn`` (radians), where a clipped turner piles up."""
    import matplotlib.pyplot as plt

    from ppgail.analysis.long_horizon_plots import colour_of
    from ppgail.analysis.style import use_style

    use_style()
    roles = [r for r in standardiser.mean if r in feats.get(ref, {})]
    if not roles:
        raise ValueError(f"the reference source {ref!r} has no features to draw")
    lim = np.degrees(float(max_turn)) * 1.08
    edges = np.linspace(-lim, lim, bins + 1)
    fig, axes = plt.subplots(1, len(roles), figsize=(6.2 * len(roles), 3.8), squeeze=False)
    for ax, role in zip(axes[0], roles, strict=True):
        j = feature_names(role, standardiser.n_predators, standardiser.k,
                          standardiser.headings).index("turn")
        m, s = float(standardiser.mean[role][j]), float(standardiser.std[role][j])
        for src, by in feats.items():
            if role not in by or by[role].shape[0] == 0:
                continue
            deg = np.degrees(by[role][:, j].double().cpu().numpy() * s + m)
            if src == ref:
                ax.hist(deg, edges, density=True, color=colour_of(src), alpha=0.3, label=src)
            else:
                ax.hist(deg, edges, density=True, histtype="step", lw=1.5,
                        ls=LINE_STYLES.get(src, "-"), color=colour_of(src), label=src)
        for v in (-np.degrees(max_turn), np.degrees(max_turn)):
            ax.axvline(v, color="0.4", ls=":", lw=1)
        ax.set_title(f"{role}: turn per step (limit ± {np.degrees(max_turn):.3g}°)")
        ax.set_xlabel("turn (degrees per step)")
        ax.set_ylabel("density")
        ax.set_yscale("log")
    axes[0, -1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                       frameon=False)
    fig.tight_layout()
    return fig
