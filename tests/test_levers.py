"""The issue-12 signal levers: pooled policy noise, protected augmentation, relational
critic features, attack-stratified sampling."""

import math
from types import SimpleNamespace

import pytest
import torch
from trainer_helpers import tiny_arena

from ppgail.models.critic import Critic, critic_in_dim
from ppgail.models.policy import ModularPolicy, gaussian
from ppgail.sim.arena import ArenaState
from ppgail.sim.rollout import Windows
from ppgail.train.augment import augment_view, feature_dropout, neighbour_dropout, protected_rows
from ppgail.train.relational import critic_input, relational_features, school_order
from ppgail.train.stratify import StratifiedSampler, attack_mask, attack_split, sampler_from_cfg


# ------------------------------------------------------------------ policy.noise
def _focused_policy(noise, sigma_bias=0.3):
    """Constant per-neighbour sigma; attention focused on neighbour 0 by its feature 0."""
    torch.manual_seed(0)
    p = ModularPolicy(4, (8, 4, 2), noise=noise)
    with torch.no_grad():
        last = p.pin[-1]
        last.weight[1].zero_()
        last.bias[1] = sigma_bias  # sigma_i = softplus(0.3) + 1e-3 for every neighbour
        p.an[-1].weight.zero_()
        p.an[-1].bias.zero_()
    return p


@pytest.mark.parametrize("noise", ["per_neighbour", "pooled"])
def test_policy_noise_has_the_variance_it_claims(noise):
    p = _focused_policy(noise)
    sigma = torch.nn.functional.softplus(torch.tensor(0.3)) + 1e-3
    n = 8
    x = torch.randn(1, n, 4)
    mask = torch.ones(1, n, dtype=torch.bool)
    with torch.no_grad():
        loc, scale = p.distribution(x, mask)  # uniform attention (AN output zeroed)
    want = sigma / math.sqrt(n) if noise == "per_neighbour" else sigma
    torch.testing.assert_close(scale, want.expand(1), rtol=1e-5, atol=1e-6)
    xs = x.expand(40000, n, 4)
    with torch.no_grad():
        a = p(xs, mask.expand(40000, n), generator=torch.Generator().manual_seed(1))
    logit = torch.log(a) - torch.log1p(-a)
    assert abs(float(logit.mean()) - float(loc)) < 4 * float(want) / 200 + 1e-4
    assert abs(float(logit.std()) / float(want) - 1) < 0.03
    # focusing on one neighbour: per-neighbour noise grows sqrt(N)-fold, pooled does not
    w = torch.zeros(1, n)
    w[0, 0] = 1.0
    lf = torch.full((1, n), -1e4)
    lf[0, 0] = 0.0
    _, s_focus, att = gaussian(torch.zeros(1, n), torch.full((1, n), 0.3), lf, mask, 1e-3, noise)
    torch.testing.assert_close(att, w)
    torch.testing.assert_close(s_focus, sigma.expand(1), rtol=1e-5, atol=1e-6)


def test_pooled_population_forward_matches_its_gaussian():
    p = _focused_policy("pooled")
    x = torch.randn(2, 3, 5, 4)
    mask = torch.rand(2, 3, 5) > 0.3
    mask[..., 0] = True
    noise = torch.randn(2, 3, 5)  # per-neighbour common random numbers: column 0 is used
    a = p.population_forward(None, None, x, mask, noise=noise)
    loc, scale = p.distribution(x, mask)
    torch.testing.assert_close(a, torch.sigmoid(loc + scale * noise[..., 0]))
    torch.testing.assert_close(p(x, mask, noise=noise[..., 0]), a)
    assert ModularPolicy(**p.init_kwargs()).noise == "pooled"
    with pytest.raises(ValueError, match="policy.noise"):
        ModularPolicy(4, noise="sometimes")


def test_per_neighbour_distribution_is_exact_law_of_forward():
    torch.manual_seed(2)
    p = ModularPolicy(5, (8, 4, 2))
    x = torch.randn(1, 6, 5)
    mask = torch.tensor([[True, True, False, True, True, False]])
    with torch.no_grad():
        loc, scale = p.distribution(x, mask)
        a = p(x.expand(40000, 6, 5), mask.expand(40000, 6), generator=torch.Generator().manual_seed(0))
    logit = torch.log(a) - torch.log1p(-a)
    assert abs(float(logit.std()) / float(scale) - 1) < 0.03
    assert abs(float(logit.mean()) - float(loc)) < 0.02 * float(scale) + 1e-3


# ------------------------------------------------------------------ protected augmentation
def _role_windows(role, b=64, t=4):
    arena = tiny_arena(n_prey=6)
    g = torch.Generator().manual_seed(0)
    s = arena.random_state((b,), 30.0, g)
    frames = []
    for _ in range(t):
        frames.append(arena.observe(s)[role])
        s = arena.step(s, torch.rand(b, 7, generator=g))
    x = torch.stack([f.x for f in frames], 1)
    m = torch.stack([f.mask for f in frames], 1)
    return x, m


@pytest.mark.parametrize("role", ["prey", "predator"])
def test_protected_rows_are_never_dropped(role):
    x, m = _role_windows(role)
    prot = protected_rows(x, m, role, n_predators=1, k=1)
    assert prot.shape == (64, 1, *m.shape[2:])
    if role == "prey":
        assert bool(prot[..., 0].all()) and not bool(prot[..., 1:].any())
    else:  # the nearest prey of every frame is protected
        rng = torch.hypot(x[..., 0], x[..., 1]).masked_fill(~m, float("inf"))
        near = rng.argmin(-1)  # [B, T, A]
        assert bool(prot.expand_as(m).gather(-1, near[..., None]).all())
    flag = 0 if role == "prey" else None
    g = torch.Generator().manual_seed(1)
    x2, m2 = neighbour_dropout(x, m, 0.9, g, protect=prot)
    keep = prot.expand_as(m) & m
    assert bool(m2[keep].all()) and torch.equal(x2[keep], x[keep])
    # without protection the same draw drops protected rows (the test can fail)
    _, m3 = neighbour_dropout(x, m, 0.9, torch.Generator().manual_seed(1))
    assert not bool(m3[keep].all())
    assert torch.equal(m2 & ~keep, m3 & ~keep)  # same random draws elsewhere
    x4 = feature_dropout(x, 0.9, flag, torch.Generator().manual_seed(2), protect=prot)
    assert torch.equal(x4[keep], x[keep]) and not torch.equal(x4[~keep], x[~keep])
    x5, m5 = augment_view(x, m, 0.0, 0.9, 0.9, flag, torch.Generator().manual_seed(3), protect=prot)
    assert bool(m5[keep].all()) and torch.equal(x5[keep], x[keep])


def test_prey_only_has_nothing_to_protect_and_k_is_checked():
    x, m = _role_windows("predator")
    assert protected_rows(x, m, "prey", n_predators=0) is None
    with pytest.raises(ValueError, match="protect_k"):
        protected_rows(x, m, "predator", 1, k=0)


# ------------------------------------------------------------------ relational features
def _pair_windows(pred_xy0, pred_xy1, prey_heading=0.0):
    """Prey 1 at (25, 25) heading ``prey_heading``; predator at two positions; one more prey."""
    arena = tiny_arena(n_prey=2)
    frames = []
    for pxy in (pred_xy0, pred_xy1):
        pos = torch.tensor([[list(pxy), [25.0, 25.0], [5.0, 45.0]]])
        s = ArenaState.from_positions(pos, torch.tensor([[0.0, prey_heading, 0.0]]))
        frames.append(arena.observe(s))
    win = {r: Windows(*(torch.stack([getattr(f[r], k) for f in frames], 1)
                        for k in ("x", "mask", "agent_mask"))) for r in ("predator", "prey")}
    return arena, win


def test_relational_features_known_geometry():
    arena, win = _pair_windows((28.0, 29.0), (27.0, 26.0))  # range 5 -> sqrt(5)
    f, v = relational_features(win["prey"], "prey", 1, rate_scale=1.0)
    assert f.shape == (1, 1, 2, 5) and bool(v.all())
    d = arena.dist_scale
    want = torch.tensor([0.6, 0.8, 5.0 / d, (5.0 - math.sqrt(5.0)) / d,
                         math.atan2(3 * 1 - 4 * 2, 3 * 2 + 4 * 1)])  # angle from (3, 4) to (2, 1)
    torch.testing.assert_close(f[0, 0, 0], want, rtol=1e-4, atol=1e-5)
    # rotating the prey's heading by 90 deg rotates the bearing by -90 deg
    _, win90 = _pair_windows((28.0, 29.0), (27.0, 26.0), prey_heading=math.pi / 2)
    f90, _ = relational_features(win90["prey"], "prey", 1, rate_scale=1.0)
    torch.testing.assert_close(f90[0, 0, 0, :2], torch.tensor([0.8, -0.6]), rtol=1e-4, atol=1e-5)
    # predator: target = its nearest prey (prey 1 at range 5)
    fp, vp = relational_features(win["predator"], "predator", 1, rate_scale=1.0)
    torch.testing.assert_close(fp[0, 0, 0, 2], torch.tensor(5.0 / d), rtol=1e-4, atol=1e-6)
    assert float(fp[0, 0, 0, 3]) > 0  # approaching


def test_relational_features_invalid_rows_and_gradients():
    _, win = _pair_windows((28.0, 29.0), (27.0, 26.0))
    w = win["prey"]
    mask = w.mask.clone()
    mask[:, 1, 0, 0] = False  # predator missing at the second frame for prey 1
    x = w.x.clone().requires_grad_(True)
    f, v = relational_features(Windows(x, mask, w.agent_mask), "prey", 1)
    assert not bool(v[0, 0, 0]) and bool(v[0, 0, 1])
    assert torch.equal(f[0, 0, 0], torch.zeros(5))
    (g,) = torch.autograd.grad(f.sum(), x)
    assert torch.isfinite(g).all()


def test_critic_input_widths_match():
    _, win = _pair_windows((28.0, 29.0), (27.0, 26.0))
    emb = torch.randn(1, 1, 2, 8)
    for mode, width in (("embedding", 8), ("features", 5), ("both", 13), ("order", 10)):
        h, v = critic_input(mode, emb, win["prey"], "prey", 1)
        assert h.shape == (1, 1, 2, width) and v.shape == (1, 1, 2)
        c = Critic.for_input(mode, 8, (8, 4))
        assert c.in_dim == critic_in_dim(mode, 8) == width and c(h).shape == (1, 1, 2)
        assert Critic(**c.init_kwargs()).input == mode
    with pytest.raises(ValueError, match="critic.input"):
        critic_in_dim("pixels", 8)
    with pytest.raises(ValueError, match="critic.input=features"):
        Critic.for_input("features", 8)(emb)


def _school_windows(prey_headings, pred_heading):
    """Predator and three prey at fixed places; two frames of the same headings."""
    arena = tiny_arena(n_prey=3)
    pos = torch.tensor([[[5.0, 5.0], [20.0, 20.0], [24.0, 20.0], [20.0, 26.0]]])
    s = ArenaState.from_positions(pos, torch.tensor([[pred_heading, *prey_headings]]))
    f = arena.observe(s)
    return {r: Windows(*(torch.stack([getattr(f[r], k)] * 2, 1) for k in ("x", "mask", "agent_mask")))
            for r in ("predator", "prey")}


def test_school_order_known_values_and_the_predator_row_left_out():
    """``critic.input=order``: the mean of the prey neighbours' headings in the focal frame."""
    win = _school_windows((0.0, 0.0, 0.0), math.pi / 2)
    o, v = school_order(win["prey"], "prey", 1)
    assert o.shape == (1, 1, 3, 2) and bool(v.all())
    torch.testing.assert_close(o[0, 0], torch.tensor([[1.0, 0.0]] * 3), rtol=1e-4, atol=1e-5)
    op, _ = school_order(win["predator"], "predator", 1)  # the school heads -90 deg from it
    torch.testing.assert_close(op[0, 0, 0], torch.tensor([0.0, -1.0]), rtol=1e-4, atol=1e-5)
    turned = _school_windows((0.0, 0.0, 0.0), 0.0)        # only the predator turns
    assert torch.equal(school_order(turned["prey"], "prey", 1)[0], o)
    # prey 0 heads +x, prey 1 +y, prey 2 -x: prey 0 sees (+y, -x) -> mean (-1/2, +1/2)
    mixed = _school_windows((0.0, math.pi / 2, math.pi), 0.0)
    om, _ = school_order(mixed["prey"], "prey", 1)
    torch.testing.assert_close(om[0, 0, 0], torch.tensor([-0.5, 0.5]), rtol=1e-4, atol=1e-5)
    alone = Windows(win["prey"].x, win["prey"].mask.clone(), win["prey"].agent_mask)
    alone.mask[..., 1:] = False                             # only the predator row left
    assert not bool(school_order(alone, "prey", 1)[1].any())


# ------------------------------------------------------------------ stratified sampling
def _fake_ds(b=200, t=3, radius_hits=40):
    """Predator far from every prey except in the first ``radius_hits`` windows."""
    pos = torch.zeros(b, t, 3, 2)
    pos[:, :, 0] = torch.tensor([0.0, 0.0])
    pos[:, :, 1] = torch.tensor([30.0, 0.0])
    pos[:, :, 2] = torch.tensor([0.0, 30.0])
    pos[:radius_hits, 1, 1] = torch.tensor([3.0, 0.0])  # frame 1: prey within 8
    present = torch.ones(b, t, 3, dtype=torch.bool)
    present[radius_hits:radius_hits + 10, 1, 0] = False  # absent predator: no attack
    pos[radius_hits:radius_hits + 10, 1, 1] = torch.tensor([1.0, 0.0])
    split = {"train": torch.arange(0, 150), "val": torch.arange(150, b)}
    return SimpleNamespace(pos=pos, present=present, split=split, n_predators=1)


def test_attack_split_and_sampler_share():
    ds = _fake_ds()
    hit = attack_mask(ds.pos, ds.present, 1, 8.0)
    assert int(hit.sum()) == 40 and bool(hit[:40].all())
    att, rest = attack_split(ds, 8.0, "train")
    assert att.numel() == 40 and rest.numel() == 110
    s = StratifiedSampler(att, rest, 0.3)
    assert abs(s.observed_share - 40 / 150) < 1e-9
    idx = s.sample(1000, torch.Generator().manual_seed(0))
    assert idx.shape == (1000,) and int(hit[idx].sum()) == 300
    assert torch.equal(idx, s.sample(1000, torch.Generator().manual_seed(0)))
    assert set(idx.tolist()) <= set(range(150))
    first = idx[:100]
    assert 10 < int(hit[first].sum()) < 50  # shuffled, not attacks first
    assert sampler_from_cfg(ds, {"attack_share": None}) is None
    s2 = sampler_from_cfg(ds, {"attack_share": 1.0, "radius": 8.0}, "train")
    assert bool(hit[s2.sample(50, torch.Generator().manual_seed(1))].all())


def test_stratify_errors_name_the_keys():
    ds = _fake_ds()
    att, rest = attack_split(ds, 8.0)
    with pytest.raises(ValueError, match="attack_share must be in"):
        StratifiedSampler(att, rest, 1.5)
    with pytest.raises(ValueError, match="no window is an attack"):
        StratifiedSampler(att[:0], rest, 0.5)
    with pytest.raises(ValueError, match="radius must be > 0"):
        attack_mask(ds.pos, ds.present, 1, 0.0)
    with pytest.raises(ValueError, match="needs a predator"):
        attack_mask(ds.pos, ds.present, 0, 8.0)


def test_window_attack_mask_matches_positions_and_policy_fallback():
    from ppgail.train.stratify import window_attack_mask

    arena = tiny_arena(n_prey=3)
    s = arena.random_state((64, 3), 40.0, torch.Generator().manual_seed(4))  # [B, T, A]
    obs = arena.observe(s)["predator"]
    by_pos = attack_mask(s.pos, s.present, 1, 8.0)
    by_feat = window_attack_mask(obs.x, obs.mask, 8.0, arena.dist_scale)
    assert 0 < int(by_pos.sum()) < 64 and torch.equal(by_pos, by_feat)
    s_mask = StratifiedSampler.from_mask(by_feat, 0.5)
    idx = s_mask.sample(40, torch.Generator().manual_seed(0))
    assert int(by_feat[idx].sum()) == 20
    none = torch.zeros(10, dtype=torch.bool)
    with pytest.raises(ValueError, match="no window is an attack"):
        StratifiedSampler.from_mask(none, 0.5)
    lax = StratifiedSampler.from_mask(none, 0.5, strict=False)  # a rollout without attacks
    assert lax.sample(8, torch.Generator().manual_seed(0)).shape == (8,)


def test_vicreg_passes_the_protected_rows_to_both_views(monkeypatch):
    """encoder.augment.protect_relations reaches the VICReg views (prey: the predator row)."""
    from omegaconf import OmegaConf

    from ppgail.train import vicreg

    seen = []
    real = vicreg.augment_view

    def spy(*a, **k):
        seen.append(a[7] if len(a) > 7 else k.get("protect"))
        return real(*a, **k)

    monkeypatch.setattr(vicreg, "augment_view", spy)
    cfg = OmegaConf.create({"augment": {"state_noise": 0.0, "neighbour_dropout": 0.5, "feature_dropout": 0.0,
                                        "protect_relations": True, "protect_k": 1},
                            "weights": {"invariance": 25.0, "variance": 25.0, "covariance": 1.0},
                            "variance_target": 1.0})
    from ppgail.models.encoder import TransitionEncoder

    enc = TransitionEncoder(5, 8, 4, 16)
    x = torch.randn(4, 3, 2, 5, 5)
    m = torch.ones(4, 3, 2, 5, dtype=torch.bool)
    a = torch.ones(4, 3, 2, dtype=torch.bool)
    out = vicreg._views_loss(enc, torch.nn.Linear(enc.out_dim, 8),
                             x, m, a, cfg, 0, None, role="prey", n_predators=1)
    assert out is not None
    assert len(seen) == 2 and all(p is not None and bool(p[..., 0].all()) for p in seen)
