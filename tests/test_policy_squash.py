"""``policy.squash``: the sigmoid of eq. 7 against a clip head that reaches the turn limit."""

import pytest
import torch
from omegaconf import OmegaConf

from ppgail.data.fingerprint import expected
from ppgail.models.policy import (
    CLIP_SLOPE,
    ModularPolicy,
    censored_sq_err,
    check_squash_mode,
    squash,
    unsquash,
)
from ppgail.train.bc import frame_loss
from ppgail.train.bc_noise import censored_log_likelihood

HIDDEN = (16, 8, 4)
PP = ("expert=couzin_predator_prey",)


def test_clip_reaches_the_bounds_and_agrees_with_the_sigmoid_near_straight_on():
    a = torch.tensor([-5.0, -2.0, -1.0, 0.0, 0.3, 2.0, 7.0])
    c = squash(a, "clip")
    assert c.tolist() == pytest.approx([0.0, 0.0, 0.25, 0.5, 0.575, 1.0, 1.0])
    s = squash(a, "sigmoid")
    assert ((s > 0) & (s < 1)).all()  # the sigmoid never reaches a turn at the limit
    # same slope at a = 0
    z = torch.zeros(1, requires_grad=True)
    for mode in ("sigmoid", "clip"):
        (g,) = torch.autograd.grad(squash(z, mode).sum(), z)
        assert float(g) == pytest.approx(CLIP_SLOPE)
    inside = torch.tensor([0.1, 0.3, 0.5, 0.93])
    for mode in ("sigmoid", "clip"):
        torch.testing.assert_close(squash(unsquash(inside, mode), mode), inside)
    with pytest.raises(ValueError, match=r"policy.squash must be one of \['sigmoid', 'clip'\], got 'tanh'"):
        check_squash_mode("tanh")
    with pytest.raises(ValueError, match="policy.squash"):
        squash(a, "tanh")


def test_every_forward_path_uses_the_policy_squash():
    torch.manual_seed(0)
    pol = ModularPolicy(5, HIDDEN, squash="clip")
    with torch.no_grad():  # a mean far beyond the upper bound for every neighbour
        pol.pin.linears[-1].bias[0] = 6.0
        pol.pin.linears[-1].weight[0].zero_()
    x = torch.rand(3, 4, 6, 5) * 2 - 1
    mask = torch.ones(3, 4, 6, dtype=torch.bool)
    assert (pol(x, mask, deterministic=True) == 1.0).all()
    assert (pol(x, mask) == 1.0).float().mean() > 0.9  # sampled: mostly at the limit
    loc, scale = pol.distribution(x, mask)
    torch.testing.assert_close(pol(x, mask, deterministic=True), pol.squash_action(loc))
    pin, an = pol.get_flat("pin").expand(2, -1), pol.get_flat("an").expand(2, -1)
    ap = pol.population_forward(pin, an, x.expand(2, *x.shape), mask.expand(2, *mask.shape),
                                deterministic=True)
    assert (ap == 1.0).all()
    sig = ModularPolicy(**{**pol.init_kwargs(), "squash": "sigmoid"})
    sig.load_state_dict(pol.state_dict())
    out = sig(x, mask, deterministic=True)
    assert (out < 1.0).all() and (out > 0.99).all()


def test_the_squash_is_stored_in_checkpoints_and_old_ones_read_as_sigmoid():
    pol = ModularPolicy(4, HIDDEN, squash="clip")
    assert pol.init_kwargs()["squash"] == "clip"
    assert ModularPolicy(**pol.init_kwargs()).squash == "clip"
    old = {k: v for k, v in pol.init_kwargs().items() if k != "squash"}
    assert ModularPolicy(**old).squash == "sigmoid"
    cfg = OmegaConf.create({"hidden": [16, 8, 4], "sigma_min": 1e-3, "squash": "clip"})
    assert ModularPolicy.from_cfg(cfg, 4).squash == "clip"
    cfg.squash = "hard"
    with pytest.raises(ValueError, match="policy.squash must be one of"):
        ModularPolicy.from_cfg(cfg, 4)


def test_the_censored_error_has_no_dead_zone():
    loc = torch.tensor([3.0, 3.0, 3.0, 1.0, -3.0], requires_grad=True)
    target = torch.tensor([1.0, 0.0, 0.4, 0.6, 0.0])
    err = censored_sq_err(loc, target, "clip")
    u = 0.5 + CLIP_SLOPE * loc.detach()
    assert err[0] == 0.0 and err[4] == 0.0  # beyond the expert's own bound: met
    assert float(err[1].detach()) == pytest.approx(float(u[1]) ** 2)  # beyond the wrong bound: pulled back
    assert float(err[2].detach()) == pytest.approx(float(u[2] - 0.4) ** 2)
    assert float(err[3].detach()) == pytest.approx(float((squash(loc[3].detach(), "clip") - 0.6) ** 2))
    (g,) = torch.autograd.grad(err.sum(), loc)
    assert g[0] == 0 and g[4] == 0 and g[1] > 0 and g[2] > 0
    # the plain squared error of the clamped action has no gradient at all beyond a bound
    (g_plain,) = torch.autograd.grad(((squash(loc, "clip") - target) ** 2).sum(), loc)
    assert g_plain[1] == 0 and g_plain[2] == 0
    torch.testing.assert_close(censored_sq_err(loc, target, "sigmoid"),
                               (torch.sigmoid(loc) - target) ** 2)


def _bang_bang(n=256, seed=0):
    """A focal with one neighbour that turns at the limit towards the neighbour's side."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 1, 4, generator=g) * 2 - 1
    mask = torch.ones(n, 1, dtype=torch.bool)
    target = (x[:, 0, 1] > 0).float()  # dy > 0: full left turn, else full right
    return x, mask, target


def test_bc_with_the_clip_head_learns_a_turn_at_the_limit():
    """Fitted by BC's training loss for the same steps, the clip head turns within 2 % of the
    limit on the frames of a bang-bang expert; the sigmoid head, slowed by its own saturation,
    on about half of them."""
    x, mask, target = _bang_bang()
    heads = {}
    for mode in ("clip", "sigmoid"):
        torch.manual_seed(1)
        pol = ModularPolicy(4, HIDDEN, squash=mode)
        with torch.no_grad():
            assert (pol(x, mask, deterministic=True) == target).sum() == 0  # nothing at the limit yet
        opt = torch.optim.Adam(pol.parameters(), lr=1e-2)
        for _ in range(500):
            opt.zero_grad()
            frame_loss(pol, x, mask, target, censored=True).mean().backward()
            opt.step()
        with torch.no_grad():
            heads[mode] = pol(x, mask, deterministic=True)
    near = {m: float(((h - target).abs() < 0.02).float().mean()) for m, h in heads.items()}
    assert near["clip"] > 0.95 and near["sigmoid"] < 0.6


def test_the_censored_likelihood_follows_the_squash():
    loc, scale = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 1.0, 0.5])
    target = torch.tensor([0.75, 1.0, 0.5])
    ll = censored_log_likelihood(loc, scale, target, squash="clip")
    normal = torch.distributions.Normal(loc, scale)
    assert float(ll[0]) == pytest.approx(float(normal.log_prob(torch.tensor(1.0))[0]))  # (0.75-0.5)/0.25
    hi = (1.0 - 0.01 - 0.5) / CLIP_SLOPE
    assert float(ll[1]) == pytest.approx(float(torch.log(1 - normal.cdf(torch.tensor(hi))[1])), rel=1e-4)
    assert float(ll[2]) == pytest.approx(float(normal.log_prob(torch.tensor(0.0))[2]))


def test_the_bc_fingerprint_holds_the_squash_only_when_it_is_clip(make_cfg):
    base = make_cfg(*PP)
    assert base.policy.squash == "sigmoid"
    fp = expected(base, "bc")
    assert "policy.squash" not in fp.items
    legacy = make_cfg(*PP)
    OmegaConf.set_struct(legacy, False)
    del legacy.policy["squash"]  # a config from before the option: the same artefact
    assert expected(legacy, "bc").digest == fp.digest
    clip = expected(make_cfg(*PP, "policy.squash=clip"), "bc")
    assert clip.digest != fp.digest and clip.items["policy.squash"] == "clip"


def test_tobit_bc_pushes_the_mean_beyond_the_bound_by_the_noise():
    """``bc.loss=tobit`` at a fixed noise: on a bang-bang expert the clip head's mean lands
    beyond the bound by about the noise, so its *sampled* turns stay at the limit; the censored
    MSE stops at the bound, where half the samples fall back inside."""
    x, mask, target = _bang_bang()
    signed = {}
    for loss in ("mse", "tobit"):
        torch.manual_seed(1)
        pol = ModularPolicy(4, HIDDEN, squash="clip")
        opt = torch.optim.Adam(pol.parameters(), lr=1e-2)
        for _ in range(500):
            opt.zero_grad()
            frame_loss(pol, x, mask, target, loss, censored=True, scale=0.5).mean().backward()
            opt.step()
        with torch.no_grad():
            loc, _ = pol.distribution(x, mask)
        signed[loss] = torch.where(target > 0.5, loc, -loc)  # towards the expert's bound
    bound = 0.5 / CLIP_SLOPE
    assert float(signed["mse"].median()) < bound + 0.2
    assert float(signed["tobit"].median()) > bound + 0.4  # most of a noise sd beyond
    with pytest.raises(ValueError, match="bc.loss=tobit needs a positive noise scale"):
        frame_loss(ModularPolicy(4, HIDDEN), x, mask, target, "tobit")


def test_tobit_takes_its_noise_from_the_start_scale(make_cfg, tmp_path):
    from ppgail.config import validate_config
    from ppgail.train.bc import tobit_scale

    cfg = make_cfg(*PP, "bc.loss=tobit", "train.start_scale={predator: 0.5, prey: 1.0}")
    validate_config(cfg)
    assert (tobit_scale(cfg, "predator"), tobit_scale(cfg, "prey")) == (0.5, 1.0)
    assert tobit_scale(make_cfg(*PP, "train.start_scale={predator: 0.5}"), "predator") is None  # mse
    fp = expected(cfg, "bc")
    assert fp.items["train.start_scale.prey"] == 1.0
    other = expected(make_cfg(*PP, "bc.loss=tobit", "train.start_scale={predator: 0.5, prey: 0.8}"), "bc")
    assert other.digest != fp.digest
    assert "train.start_scale.prey" not in expected(make_cfg(*PP, "train.start_scale={prey: 1.0}"), "bc").items


def test_the_bc_stage_and_the_kept_bc_term_run_with_clip_and_tobit(make_cfg):
    """Through the stage: the saved policies carry the clip head, the history holds the
    validation Tobit loss beside the action MSE, and PPO's kept BC term takes the same noise."""
    import pandas as pd

    from ppgail.stages import bc as bc_stage
    from ppgail.stages.inputs import expert_dataset
    from ppgail.train.bc import load_bc
    from ppgail.train.bptt import expert_bc_fn

    cfg = make_cfg(*PP, "trainer=ppo", "bc.max_epochs={predator:2,prey:2}", "policy.squash=clip",
                   "bc.loss=tobit", "train.start_scale={predator: 0.5, prey: 1.0}")
    res = bc_stage.run(cfg)
    hist = pd.read_csv(res.curves["history"])
    assert hist["val_tobit"].notna().all() and hist["val_mse"].between(0, 1).all()
    assert {"best_val_tobit", "best_val_mse"} <= set(res.summary["prey"])
    ds = expert_dataset(cfg, "cpu")
    pols = load_bc(cfg.paths.bc, ds, "cpu")
    assert {p.squash for p in pols.values()} == {"clip"}
    fn = expert_bc_fn(ds, 4, loss="tobit", scales={"predator": 0.5, "prey": 1.0})
    out = fn(pols, torch.Generator().manual_seed(0))
    assert all(torch.isfinite(v) and v > 0 for v in out.values())
    with pytest.raises(ValueError, match="bc.loss=tobit needs a positive noise scale"):
        expert_bc_fn(ds, 4, loss="tobit")(pols, torch.Generator().manual_seed(0))
    cfg.train.start_scale = None
    with pytest.raises(ValueError, match=r"bc.loss=tobit .* needs train.start_scale for predator"):
        bc_stage.run(cfg)
