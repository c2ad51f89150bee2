"""Paired comparison against a baseline (ppgail.analysis.paired): known gains and verdicts,
pooled means that agree with the long-horizon table, NaN episodes, shape errors, the plot."""

import numpy as np
import pytest

from ppgail.analysis import long_horizon as lh
from ppgail.analysis import paired


def noisy(e=24, s=10, seed=0):
    return np.random.default_rng(seed).normal(0.0, 1.0, (e, s))


def test_closer_further_and_tie_against_the_base():
    ex = noisy()
    base = ex + 1.0  # off by 1 everywhere
    series = {"expert": {"m": ex}, "base": {"m": base}, "same": {"m": ex.copy()},
              "worse": {"m": ex + 3.0}, "twin": {"m": base.copy()}}
    tab = paired.paired_table(series, "base", rng=np.random.default_rng(1)).set_index("source")
    assert set(tab.index) == {"same", "worse", "twin"}  # neither the base nor the reference
    assert tab.loc["same", "gain"] == pytest.approx(1.0) and tab.loc["same", "verdict"] == "closer"
    assert tab.loc["same", "delta"] == pytest.approx(-1.0)
    assert tab.loc["worse", "gain"] == pytest.approx(-2.0) and tab.loc["worse", "verdict"] == "further"
    # equal values: gain and interval exactly 0, a tie (what common random numbers give equal weights)
    assert tab.loc["twin", ["gain", "gain_lo", "gain_hi", "delta"]].tolist() == [0, 0, 0, 0]
    assert tab.loc["twin", "verdict"] == "tie"
    assert (tab.gain_lo <= tab.gain).all() and (tab.gain <= tab.gain_hi).all()
    assert tab.loc["same", "expert_sd"] == pytest.approx(ex.mean(1).std(ddof=1))


def test_a_shift_inside_the_noise_is_a_tie_and_the_interval_narrows_with_episodes():
    widths = []
    for e in (16, 256):
        # three independent draws around the same mean: no real gain
        series = {"expert": {"m": noisy(e, 10, seed=e)}, "base": {"m": noisy(e, 10, seed=e + 1)},
                  "src": {"m": noisy(e, 10, seed=e + 2)}}
        r = paired.paired_table(series, "base", rng=np.random.default_rng(2)).iloc[0]
        widths.append(r.gain_hi - r.gain_lo)
        if e == 16:
            assert r.verdict == "tie"
    assert widths[1] < widths[0] / 2  # about 1/sqrt(16) narrower


def test_pooled_means_follow_the_long_horizon_table_with_nan_steps():
    ex = noisy(8, 6)
    src = noisy(8, 6, seed=3)
    src[0, :3] = np.nan  # a threatened-prey metric is NaN on steps without threatened prey
    src[5] = np.nan  # and on a whole episode
    series = {"expert": {"m": ex}, "bc": {"m": ex + 0.5}, "src": {"m": src}}
    r = paired.paired_table(series, "bc", rng=np.random.default_rng(0)).iloc[0]
    means = lh.metric_table(series).set_index("source")["mean"]
    assert r.delta == pytest.approx(means["src"] - means["bc"])
    assert r.gain == pytest.approx(abs(means["bc"] - means["expert"]) - abs(means["src"] - means["expert"]))
    assert np.isfinite([r.gain_lo, r.gain_hi]).all()
    # a metric NaN everywhere for the source: NaN gain, no interval, a tie
    series["src"]["m"] = np.full_like(src, np.nan)
    r = paired.paired_table(series, "bc").iloc[0]
    assert np.isnan(r.gain) and np.isnan(r.gain_lo) and r.verdict == "tie"


def test_errors_name_the_sources_and_the_episode_counts():
    ex = noisy(6, 4)
    with pytest.raises(KeyError, match="'bc_start'"):
        paired.paired_table({"expert": {"m": ex}, "bc": {"m": ex}}, "bc_start")
    with pytest.raises(ValueError, match=r"\[5, 6, 6\].*share the initial states"):
        paired.paired_table({"expert": {"m": ex}, "bc": {"m": ex}, "s": {"m": ex[:5]}}, "bc")


def test_gain_plot_has_one_row_per_metric():
    ex = noisy()
    series = {"expert": {"a": ex, "b": 10 * ex}, "bc": {"a": ex + 1, "b": 10 * ex + 5},
              "gail_best": {"a": ex, "b": 10 * ex}, "gail_last": {"a": ex + 2, "b": 10 * ex}}
    tab = paired.paired_table(series, "bc")
    fig = paired.gain_plot(tab, ["gail_best", "gail_last"], ["a", "b", "missing"])
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "b"]
    assert "gain over bc" in ax.get_xlabel()


def test_seeds_plot_has_a_panel_per_metric_and_a_row_per_run():
    ex = noisy()
    tabs = {f"seed {s}": paired.paired_table({"expert": {"a": ex, "b": ex}, "bc": {"a": ex + s, "b": ex},
                                              "gail_best": {"a": ex, "b": ex + 1}}, "bc")
            for s in (1, 2, 3)}
    fig = paired.seeds_plot(tabs, ["gail_best"], ["a", "b"])
    assert [ax.get_title() for ax in fig.axes] == ["a", "b"]
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["seed 1", "seed 2", "seed 3"]
    xs = fig.axes[0].lines[0].get_xdata()  # gains in expert sd: seed s's bc is s off, gail exact
    assert np.allclose(xs, [s / ex.mean(1).std(ddof=1) for s in (1, 2, 3)])
