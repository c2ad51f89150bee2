"""Per-channel marginals of the transition features (ppgail.analysis.marginals)."""

import math

import pytest
import torch

from ppgail.analysis import marginals
from ppgail.metrics.transition_features import Standardiser, feature_names


def _standardiser(k=1):
    st = Standardiser(1, k)
    for role in ("predator", "prey"):
        n = len(feature_names(role, 1, k))
        st.mean[role] = torch.zeros(n, dtype=torch.float64)
        st.std[role] = torch.full((n,), 2.0, dtype=torch.float64)
    return st


def _feats(shift=0.0, n=4000, seed=0):
    g = torch.Generator().manual_seed(seed)
    out = {}
    for role, f in (("predator", 6), ("prey", 9)):
        x = torch.randn(n, f, generator=g, dtype=torch.float64)
        x[:, 1] += shift  # the turn channel only
        out[role] = x
    return out


def test_a_shift_of_one_sd_in_one_channel_is_w1_one_there_only():
    st = _standardiser()
    tab = marginals.marginal_table({"expert": _feats(), "policy": _feats(1.0, seed=1)}, st)
    pol = tab[tab.source == "policy"].set_index(["role", "feature"]).w1
    for role in ("predator", "prey"):
        assert pol[(role, "turn")] == pytest.approx(1.0, abs=0.06)
        others = pol[role].drop("turn")
        assert (others < 0.08).all(), others
    assert (tab[tab.source == "expert"].w1 == 0).all()
    # quantiles in the channel's own units: standardised x * std + mean (std 2 here)
    q = tab[(tab.source == "policy") & (tab.feature == "turn") & (tab.role == "prey")].iloc[0]
    assert q.q50 == pytest.approx(2.0, abs=0.1) and q.q10 < q.q50 < q.q90
    assert marginals.largest(tab, "policy", 1) == {
        "predator": [("turn", pytest.approx(pol[("predator", "turn")]))],
        "prey": [("turn", pytest.approx(pol[("prey", "turn")]))]}


def test_figures_and_errors():
    st = _standardiser()
    feats = {"expert": _feats(), "gail_best": _feats(0.5, seed=2), "bc": _feats(seed=3)}
    tab = marginals.marginal_table(feats, st)
    fig = marginals.heatmap(tab)
    assert len(fig.axes) >= 2  # one heat map per role (+ colour bar)
    fig2 = marginals.turn_histograms(feats, st, max_turn=math.radians(14.3))
    assert [a.get_title().split(":")[0] for a in fig2.axes] == ["predator", "prey"]
    with pytest.raises(KeyError, match="reference source 'expert' is not among"):
        marginals.marginal_table({"bc": _feats()}, st)
    with pytest.raises(ValueError, match="no source besides the reference"):
        marginals.heatmap(tab[tab.source == "expert"])
