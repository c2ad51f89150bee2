"""Encoder-free transition features, standardiser and feature distances."""

import math

import pytest
import torch

from ppgail.metrics import transition_features as tf


def line_scene(steps=3):
    """Predator at the origin heading +y; prey 1 at (3, 0) and prey 2 at (0, 4) heading +x,
    all moving 1 unit per step along their heading: pos [1, S, 3, 2]."""
    t = torch.arange(steps, dtype=torch.float64)
    pos = torch.zeros(1, steps, 3, 2, dtype=torch.float64)
    pos[0, :, 0, 1] = t
    pos[0, :, 1] = torch.stack([3 + t, 0 * t], -1)
    pos[0, :, 2] = torch.stack([t, 4 + 0 * t], -1)
    heading = torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64).expand(1, steps, 3).clone()
    return pos, heading, torch.ones(1, steps, 3, dtype=torch.bool)


def test_known_feature_values():
    pos, hd, pr = line_scene()
    f = tf.transition_features(pos, hd, pr, n_predators=1, k=1)
    assert f["prey"].shape == (2 * 2, len(tf.feature_names("prey", 1, 1)))
    names = tf.feature_names("prey", 1, 1)
    x = dict(zip(names, f["prey"][0].tolist(), strict=True))  # t=0, prey 1
    assert x["speed"] == pytest.approx(1.0) and x["turn"] == pytest.approx(0.0)
    assert x["nb0_dist"] == pytest.approx(5.0)  # to prey 2 at (0, 4)
    assert (x["nb0_cos"], x["nb0_sin"]) == pytest.approx((-3 / 5, 4 / 5))
    assert x["pred_dist"] == pytest.approx(3.0)
    assert (x["pred_cos"], x["pred_sin"]) == pytest.approx((-1.0, 0.0), abs=1e-12)
    # t=1: prey (4, 0), predator (0, 1): d1 = sqrt(17); closing = 3 - sqrt(17) < 0
    assert x["pred_closing"] == pytest.approx(3 - math.sqrt(17))
    p = dict(zip(tf.feature_names("predator", 1, 1), f["predator"][0].tolist(), strict=True))
    assert p["prey_dist"] == pytest.approx(3.0)  # nearest prey: prey 1
    # bearing to (3, 0) from heading +y: -90 deg
    assert (p["prey_cos"], p["prey_sin"]) == pytest.approx((0.0, -1.0), abs=1e-12)
    assert p["prey_closing"] == pytest.approx(3 - math.sqrt(17))


def test_turn_wraps_and_missing_agents_drop_samples():
    pos, hd, pr = line_scene(steps=3)
    hd[0, 1, 1] = 2 * math.pi - 0.1  # prey 1 turns by -0.1, not +2pi-0.1
    f = tf.transition_features(pos, hd, pr, 1, k=1)
    assert f["prey"][0, 1] == pytest.approx(-0.1)
    pr[0, 1, 2] = False  # prey 2 absent at t=1: its two transitions and prey 1's at t=1 drop
    f = tf.transition_features(pos, hd, pr, 1, k=1)
    assert f["prey"].shape[0] == 1
    assert tf.transition_features(pos, hd, pr, 1, k=3)["prey"].shape[0] == 0  # too few nbrs


def test_prey_only_has_no_predator_channels_and_batch_dims_flatten():
    pos, hd, pr = line_scene()
    f = tf.transition_features(pos[..., 1:, :], hd[..., 1:], pr[..., 1:], 0, k=1)
    assert set(f) == {"prey"} and f["prey"].shape[1] == 5
    big = tf.transition_features(pos.expand(4, 2, -1, -1, -1), hd.expand(4, 2, -1, -1),
                                 pr.expand(4, 2, -1, -1), 1, k=1)
    assert big["prey"].shape[0] == 8 * 4


def test_standardiser_round_trip_and_constant_feature():
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(8, 5, 6, 2, generator=g, dtype=torch.float64) * 10
    hd = torch.rand(8, 5, 6, generator=g, dtype=torch.float64) * 6
    st = tf.Standardiser.fit(pos, hd, None, 1, k=2)
    z = st.features({"pos": pos, "heading": hd})
    assert z["prey"].mean(0).abs().max() < 1e-9
    assert (z["prey"].std(0) - 1).abs().max() < 1e-9
    back = tf.Standardiser.from_dict(st.to_dict())
    assert torch.allclose(back.features({"pos": pos, "heading": hd})["predator"], z["predator"])
    with pytest.raises(ValueError, match="features"):
        d = st.to_dict()
        d["mean"]["prey"] = d["mean"]["prey"][:-1]
        tf.Standardiser.from_dict(d)
    # straight, constant-speed motion: speed std 0 -> only centred, no division by 0
    p2, h2, pr2 = line_scene(steps=6)
    st2 = tf.Standardiser.fit(p2, h2, pr2, 1, k=1)
    assert st2.std["prey"][0] == 1.0 and torch.isfinite(st2.features(
        {"pos": p2, "heading": h2, "present": pr2})["prey"]).all()


def test_distance_zero_for_same_cloud_and_grows_with_shift():
    g = torch.Generator().manual_seed(1)
    pos = torch.rand(16, 4, 6, 2, generator=g, dtype=torch.float64) * 10
    hd = torch.rand(16, 4, 6, generator=g, dtype=torch.float64) * 6
    st = tf.Standardiser.fit(pos, hd, None, 1, k=2)
    s = {"pos": pos, "heading": hd}
    same = tf.feature_distance("prey", s, s, st, torch.Generator().manual_seed(0), max_points=10_000)
    assert abs(same["feat_sinkhorn"]) < 1e-4 and abs(same["feat_energy"]) < 1e-5
    # a policy whose school is three times as spread out (and three times as fast)
    wide = {"pos": 3 * pos, "heading": hd}
    far = tf.feature_distance("prey", s, wide, st, torch.Generator().manual_seed(0))
    half = tf.feature_distance("prey", s, {"pos": 1.5 * pos, "heading": hd}, st,
                               torch.Generator().manual_seed(0))
    assert far["feat_sinkhorn"] > half["feat_sinkhorn"] > 0.05
    assert far["feat_energy"] > half["feat_energy"] > 0.01
    prey_only = {"pos": pos[..., 1:, :], "heading": hd[..., 1:]}
    st0 = tf.Standardiser.fit(prey_only["pos"], prey_only["heading"], None, 0, k=2)
    with pytest.raises(KeyError, match="predator"):
        tf.feature_distance("predator", prey_only, prey_only, st0)


class TinyDs:
    """The ExpertDataset attributes feature_band reads."""

    def __init__(self, n=24, seed=2):
        g = torch.Generator().manual_seed(seed)
        self.pos = torch.rand(n, 4, 5, 2, generator=g) * 10
        self.heading = torch.rand(n, 4, 5, generator=g) * 6
        self.present = torch.ones(n, 4, 5, dtype=torch.bool)
        self.n_predators = 1
        self.split = {"train": torch.arange(0, 8), "val": torch.arange(8, n)}


def test_feature_band_uses_val_windows_and_is_reproducible():
    ds = TinyDs()
    st = tf.fit_standardiser(ds, k=2)
    b1 = tf.feature_band(ds, st, batch=8, n_repeats=4, generator=torch.Generator().manual_seed(3))
    b2 = tf.feature_band(ds, st, batch=8, n_repeats=4, generator=torch.Generator().manual_seed(3))
    assert set(b1) == {"predator", "prey"}
    for r in b1:
        for name in tf.DISTANCES:
            assert b1[r][name].values == b2[r][name].values
            assert len(b1[r][name].values) == 4 and b1[r][name].std > 0
    with pytest.raises(ValueError, match="disjoint batches of 9"):
        tf.feature_band(ds, st, batch=9, n_repeats=2)  # 16 val windows < 2 * 9


def test_heading_channels_known_values_and_the_rest_unchanged():
    pos, hd, pr = line_scene()
    plain = tf.transition_features(pos, hd, pr, n_predators=1, k=1)
    f = tf.transition_features(pos, hd, pr, n_predators=1, k=1, headings=True)
    names = tf.feature_names("prey", 1, 1, headings=True)
    assert f["prey"].shape == (4, len(names)) and len(names) == len(tf.feature_names("prey", 1, 1)) + 4
    x = dict(zip(names, f["prey"][0].tolist(), strict=True))  # t=0, prey 1 (heading +x)
    assert (x["nb0_hcos"], x["nb0_hsin"]) == pytest.approx((1.0, 0.0))           # prey 2 also +x
    assert (x["pred_hcos"], x["pred_hsin"]) == pytest.approx((0.0, 1.0), abs=1e-12)  # predator +y
    p = dict(zip(tf.feature_names("predator", 1, 1, True), f["predator"][0].tolist(), strict=True))
    assert (p["prey_hcos"], p["prey_hsin"]) == pytest.approx((0.0, -1.0), abs=1e-12)
    for role in ("prey", "predator"):  # every position channel is what it was
        keep = [i for i, n in enumerate(tf.feature_names(role, 1, 1, True)) if "_h" not in n]
        assert torch.equal(f[role][:, keep], plain[role])
    st = tf.Standardiser.fit(pos.expand(3, -1, -1, -1), hd.expand(3, -1, -1) + torch.arange(3.0)[:, None, None],
                             None, 1, k=1, headings=True)
    back = tf.Standardiser.from_dict(st.to_dict())
    assert back.headings and torch.equal(back.mean["prey"], st.mean["prey"])


def test_only_the_heading_channels_see_alignment():
    """Same isotropic positions and no turning; the prey either all head one way or each its own
    way. The bearings to neighbours are then alike in law (positions carry no direction), so the
    positions-only clouds differ only by sampling; the heading channels tell them apart."""
    g = torch.Generator().manual_seed(0)
    steps, n = 4, 12
    base = torch.rand(16, 1, n, 2, generator=g, dtype=torch.float64) * 20
    pos = base.expand(16, steps, n, 2).clone()
    aligned = torch.zeros(16, steps, n, dtype=torch.float64)
    spread = (torch.rand(16, 1, n, generator=g, dtype=torch.float64) * 2 * math.pi).expand(16, steps, n)
    d = {}
    for h in (False, True):
        st = tf.Standardiser.fit(pos, aligned, None, 0, k=2, headings=h)
        za, zs = st.features({"pos": pos, "heading": aligned}), st.features({"pos": pos, "heading": spread})
        d[h] = tf.distances(za["prey"], zs["prey"], torch.Generator().manual_seed(1), 500)
    assert d[True]["feat_sinkhorn"] > 3 * d[False]["feat_sinkhorn"], d   # 2.53 against 0.54
    assert d[True]["feat_energy"] > 10 * d[False]["feat_energy"], d      # 0.31 against 0.020
