"""bc.fit_noise: the censored maximum-likelihood fit of the BC policy's action noise."""

import math

import pytest
import torch

from ppgail.models.policy import ModularPolicy
from ppgail.train.bc_noise import EPS, censored_log_likelihood, fit_noise


def _expert_of(policy, noise_scale, b=96, t=3, a=4, n=5, seed=0):
    """States and 'expert' actions drawn from ``policy``'s own mean with a known pre-sigmoid
    noise ``noise_scale`` (the same for every frame); actions within EPS of a bound are set to
    the bound exactly, as the Couzin expert's clipped turns are."""
    g = torch.Generator().manual_seed(seed)
    s = torch.randn(b, t, a, n, 4, generator=g)
    mask = torch.rand(b, t, a, n, generator=g) > 0.2
    mask[..., 0] = True
    with torch.no_grad():
        loc, _ = policy.distribution(s, mask)
    pre = loc + noise_scale * torch.randn(loc.shape, generator=g)
    hi = math.log(1 - EPS) - math.log(EPS)
    action = torch.where(pre >= hi, torch.ones_like(pre),
                         torch.where(pre <= -hi, torch.zeros_like(pre), torch.sigmoid(pre)))
    x = torch.cat([s, action[..., None, None].expand(b, t, a, n, 1)], -1)
    x = x * mask[..., None]
    return x, mask, torch.ones(b, t, a, dtype=torch.bool)


def test_censored_likelihood_known_values():
    loc = torch.tensor([0.3, 0.3, 0.3], dtype=torch.float64)
    scale = torch.tensor([0.5, 4.0, 4.0], dtype=torch.float64)
    t = torch.tensor([0.6, 1.0, 0.0], dtype=torch.float64)
    ll = censored_log_likelihood(loc, scale, t)
    z = math.log(0.6 / 0.4)
    assert ll[0].item() == pytest.approx(-0.5 * ((z - 0.3) / 0.5) ** 2 - math.log(0.5 * math.sqrt(2 * math.pi)))
    hi = math.log(1 - EPS) - math.log(EPS)

    def tail(u):  # P(N(0, 1) > u)
        return 0.5 * math.erfc(u / math.sqrt(2))

    assert ll[1].item() == pytest.approx(math.log(tail((hi - 0.3) / 4.0)), rel=1e-9)
    assert ll[2].item() == pytest.approx(math.log(tail((hi + 0.3) / 4.0)), rel=1e-9)
    # far beyond the bound the censored term stays finite (log_ndtr), unlike log(1 - cdf)
    far = censored_log_likelihood(torch.tensor([-30.0]), torch.tensor([0.1]), torch.tensor([1.0]))
    assert torch.isfinite(far).all() and far.item() < -1e3


@pytest.mark.parametrize("noise", ["per_neighbour", "pooled"])
@pytest.mark.parametrize("true_scale", [0.15, 1.2])
def test_fit_recovers_the_expert_noise_and_keeps_the_mean(noise, true_scale):
    torch.manual_seed(0)
    pol = ModularPolicy(4, (16, 8), noise=noise)
    x, mask, am = _expert_of(pol, true_scale)
    s = x[..., :-1]
    with torch.no_grad():
        mean0 = pol(s, mask, deterministic=True)
        an0 = [p.clone() for p in pol.an.parameters()]
    res = fit_noise(pol, x, mask, am, torch.arange(72), torch.arange(72, 96),
                    generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        _, scale = pol.distribution(s, mask)
        mean1 = pol(s, mask, deterministic=True)
    valid = am & mask.any(-1)
    print(f"{noise}: true {true_scale}, fitted mean scale {scale[valid].mean():.3f} "
          f"(before {res.scale_before:.3f}); val ll {res.val_ll_before:.3f} -> {res.val_ll_after:.3f}")
    assert scale[valid].mean().item() == pytest.approx(true_scale, rel=0.15)
    assert res.val_ll_after > res.val_ll_before
    assert torch.equal(mean0, mean1)  # the deterministic actions are untouched, bit for bit
    assert all(torch.equal(a, b) for a, b in zip(an0, pol.an.parameters(), strict=True))


def test_the_bounds_are_censored_not_taken_as_extreme_actions():
    """With a good share of the actions at a bound, the censored fit still finds the noise."""
    torch.manual_seed(1)
    pol = ModularPolicy(4, (16, 8))
    with torch.no_grad():  # a mean near the bound: every mu_i, and so loc, moves by 4
        pol.pin.linears[-1].bias[0] += 4.0
    x, mask, am = _expert_of(pol, 3.0, seed=1)
    tgt = x[..., 0, -1][am & mask.any(-1)]
    at_bound = ((tgt >= 1 - EPS) | (tgt <= EPS)).float().mean().item()
    assert 0.2 < at_bound < 0.6, at_bound
    fit_noise(pol, x, mask, am, torch.arange(72), torch.arange(72, 96),
              generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        _, scale = pol.distribution(x[..., :-1], mask)
    assert scale[am & mask.any(-1)].mean().item() == pytest.approx(3.0, rel=0.15)


def test_errors_name_the_field():
    pol = ModularPolicy(4, (8,))
    x, mask, am = _expert_of(pol, 0.5, b=8)
    with pytest.raises(ValueError, match="bc.noise_frames"):
        fit_noise(pol, x, mask, am, torch.arange(6), torch.arange(6, 8), n_frames=0)
    with pytest.raises(ValueError, match="no present focal agent"):
        fit_noise(pol, x, mask, torch.zeros_like(am), torch.arange(6), None)


def test_bc_stage_fits_the_noise_and_fingerprints_it(make_cfg):
    """The bc stage with bc.fit_noise: the saved policies carry the fitted noise, its report,
    and a fingerprint of their own; off, the fingerprint is the one BC had before the option."""
    from ppgail.data.fingerprint import expected
    from ppgail.stages import bc as bc_stage
    from ppgail.train.bc import load_bc

    cfg = make_cfg("bc.max_epochs=2", "bc.fit_noise=true", "bc.noise_frames=500")
    res = bc_stage.run(cfg)
    nf = res.summary["prey"]["noise"]
    assert nf["frames"] == 500 and nf["val_ll_after"] >= nf["val_ll_before"]
    assert load_bc(res.path)["prey"].pin.linears[-1].bias[1] == res.policies["prey"].pin.linears[-1].bias[1]

    off = make_cfg()
    on = make_cfg("bc.fit_noise=true", "bc.noise_frames=500")
    assert not any(k.startswith("bc.fit_noise") or k.startswith("bc.noise")
                   for k in expected(off, "bc").items)
    assert expected(on, "bc").items["bc.fit_noise"] is True
    assert expected(on, "bc").digest != expected(off, "bc").digest
    from ppgail.config import ConfigError, validate_config

    with pytest.raises(ConfigError, match="bc.noise_frames"):
        validate_config(make_cfg("bc.noise_frames=0"))
    with pytest.raises(ConfigError, match="bc.fit_noise"):
        validate_config(make_cfg("bc.fit_noise=3"))


def _bang_bang_expert(b=48, t=3, a=4, n=5, seed=0):
    """Focal agents that turn at the limit (action exactly 0 or 1) towards the side of their
    first neighbour, as a Couzin fish whose desired turn exceeds env.max_turn does."""
    g = torch.Generator().manual_seed(seed)
    s = torch.randn(b, t, a, n, 4, generator=g)
    mask = torch.ones(b, t, a, n, dtype=torch.bool)
    action = (s[..., 0, 1] > 0).float()  # the first neighbour's dy: left or right, at the limit
    x = torch.cat([s, action[..., None, None].expand(b, t, a, n, 1)], -1)
    return x, mask, torch.ones(b, t, a, dtype=torch.bool)


def test_nll_bc_turns_at_the_limit_where_the_expert_does():
    """bc.loss=nll fits the whole action law: the sampled actions sit at the bounds like the
    expert's; the thesis' MSE fit of the same data samples actions that never reach them."""
    from ppgail.train.bc import fit_bc

    x, mask, am = _bang_bang_expert()
    at_bound = {}
    for loss in ("mse", "nll"):
        torch.manual_seed(0)
        pol = ModularPolicy(4, (32, 16))
        res = fit_bc(pol, x, mask, am, torch.arange(36), torch.arange(36, 48), lr=1e-2,
                     batch_size=8, max_epochs=60, patience=10, generator=torch.Generator().manual_seed(0),
                     progress=False, loss=loss)
        assert ("val_nll" in res.history[-1]) == (loss == "nll")
        with torch.no_grad():
            a = pol(x[36:, ..., :-1], mask[36:], generator=torch.Generator().manual_seed(1))
        at_bound[loss] = ((a >= 1 - EPS) | (a <= EPS)).float().mean().item()
    print(f"sampled actions at the bound: {at_bound} (expert: 1.0)")
    assert at_bound["nll"] > 0.7 and at_bound["mse"] < 0.2, at_bound


def test_bc_loss_errors_and_fingerprint(make_cfg):
    from ppgail.config import ConfigError, validate_config
    from ppgail.data.fingerprint import expected
    from ppgail.train.bc import fit_bc

    pol = ModularPolicy(4, (8,))
    x, mask, am = _bang_bang_expert(b=8)
    with pytest.raises(ValueError, match="bc.loss"):
        fit_bc(pol, x, mask, am, torch.arange(6), torch.arange(6, 8), max_epochs=1, loss="mae",
               progress=False)
    with pytest.raises(ConfigError, match="bc.loss"):
        validate_config(make_cfg("bc.loss=mae"))
    assert "bc.loss" not in expected(make_cfg(), "bc").items  # mse keeps BC's old fingerprint
    assert expected(make_cfg("bc.loss=nll"), "bc").items["bc.loss"] == "nll"


@pytest.mark.parametrize("noise", ["per_neighbour", "pooled"])
@pytest.mark.parametrize("target", [0.1, 0.5, 2.0])
def test_set_scale_reaches_the_target_and_keeps_the_mean(noise, target):
    """train.start_scale: one bias shift of the noise row gives the chosen mean scale on the
    frames it was set on; the deterministic actions and the attention stay bit for bit."""
    from ppgail.train.bc_noise import set_scale

    torch.manual_seed(0)
    pol = ModularPolicy(4, (16, 8), noise=noise)
    x, mask, am = _expert_of(pol, 0.3)
    s = x[..., :-1]
    with torch.no_grad():
        mean0 = pol(s, mask, deterministic=True)
        w0 = pol.pin.linears[-1].weight.clone()
    before, after = set_scale(pol, x, mask, am, torch.arange(96), target)
    with torch.no_grad():
        _, scale = pol.distribution(s, mask)
    assert after == pytest.approx(target, rel=1e-5)
    assert scale[am & mask.any(-1)].mean().item() == pytest.approx(target, rel=1e-5)  # all 96 windows' frames
    assert before != pytest.approx(target, rel=1e-2)  # it did move the noise
    assert torch.equal(mean0, pol(s, mask, deterministic=True))
    assert torch.equal(w0, pol.pin.linears[-1].weight)  # only the noise row's bias changed


def test_set_scale_errors():
    from ppgail.train.bc_noise import set_scale

    pol = ModularPolicy(4, (8,), sigma_min=0.2)
    x, mask, am = _expert_of(pol, 0.5, b=8)
    with pytest.raises(ValueError, match="positive"):
        set_scale(pol, x, mask, am, torch.arange(8), 0.0)
    with pytest.raises(ValueError, match="out of this policy's reach.*sigma_min=0.2"):
        set_scale(pol, x, mask, am, torch.arange(8), 0.05)  # below the floor sigma_min sets
    with pytest.raises(ValueError, match="no present focal agent"):
        set_scale(pol, x, mask, torch.zeros_like(am), torch.arange(8), 0.5)


def test_trainer_starts_from_bc_with_the_chosen_predator_noise(make_cfg, capsys):
    """train.start_scale={predator: s}: the predator starts from BC with mean scale s on the
    training split; the prey start as BC left them; the GAIL stage logs both scales."""
    from ppgail.stages import gail as job
    from ppgail.stages import inputs
    from ppgail.train.gail import GailTrainer

    cfg = make_cfg("expert=couzin_predator_prey", "lever=chase", "stabiliser=[bc_pretrain]",
                   "train.start_scale={predator: 0.37}")
    ds = inputs.expert_dataset(cfg, "cpu")
    bc = inputs.bc_policies(cfg, ds, "cpu")
    tr = GailTrainer(cfg, ds, inputs.encoders(cfg, ds, "cpu"), torch.device("cpu"), bc=bc)
    assert set(tr.start_scale) == {"predator"} and tr.start_scale["predator"][1] == pytest.approx(0.37, rel=1e-5)
    t = ds.roles["predator"]
    idx = ds.split["train"]
    with torch.no_grad():
        _, scale = tr.policies["predator"].distribution(t.x[idx][..., :-1], t.mask[idx])
    valid = t.agent_mask[idx] & t.mask[idx].any(-1)
    assert scale[valid].mean().item() == pytest.approx(0.37, rel=0.02)  # every training frame, not only the 20000
    assert torch.equal(tr.policies["prey"].get_flat("pin"), bc["prey"].get_flat("pin"))
    with pytest.raises(ValueError, match=r"names role\(s\) \['pike'\]"):
        GailTrainer(make_cfg("expert=couzin_predator_prey", "lever=chase", "stabiliser=[bc_pretrain]", "train.start_scale={pike: 0.5}"),
                    ds, inputs.encoders(cfg, ds, "cpu"), torch.device("cpu"), bc=bc)
    with pytest.raises(ValueError, match="must be null or per role"):
        GailTrainer(make_cfg("expert=couzin_predator_prey", "lever=chase", "stabiliser=[bc_pretrain]", "train.start_scale=0.5"),
                    ds, inputs.encoders(cfg, ds, "cpu"), torch.device("cpu"), bc=bc)
    from ppgail.config import ConfigError, validate_config

    for bad in ("train.start_scale=0.5", "train.start_scale={predator: -1}"):
        with pytest.raises(ConfigError, match="train.start_scale"):
            validate_config(make_cfg("expert=couzin_predator_prey", "lever=chase", bad))
    capsys.readouterr()
    job.run(make_cfg("expert=couzin_predator_prey", "lever=chase", "stabiliser=[bc_pretrain]", "train.num_generations=1",
                     "train.start_scale={predator: 0.37}"))
    assert "start/predator/noise_scale=0.37," in capsys.readouterr().out  # logged at step 0 with the band
