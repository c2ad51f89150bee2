"""``critic.standardise``: the critic's fixed input standardisation, the gradient penalty in
standardised units, old checkpoints, and the trainer wiring (docs/training.md)."""

import pytest
import torch

from ppgail.models.critic import (
    Critic,
    critic_loss,
    gradient_penalty,
    input_standardisation,
    make_optimizer,
)
from ppgail.stages import gail as job
from ppgail.train.relational import relational_features

PP = ["expert=couzin_predator_prey", "trainer=ppo", "critic.input={predator:features,prey:embedding}"]


def test_identity_by_default_and_a_set_standardisation_is_applied():
    torch.manual_seed(0)
    c = Critic(3, (8, 4, 2))
    h = torch.randn(5, 4, 3)
    assert torch.equal(c.in_shift, torch.zeros(3)) and torch.equal(c.in_scale, torch.ones(3))
    assert torch.equal(c(h), c.net(h)[..., 0])
    shift, scale = torch.tensor([1.0, -2.0, 0.5]), torch.tensor([0.1, 2.0, 1.0])
    c.set_standardisation(shift, scale)
    assert torch.allclose(c(h), c.net((h - shift) / scale)[..., 0])
    with pytest.raises(ValueError, match=r"shape \[3\]"):
        c.set_standardisation(torch.zeros(2), torch.ones(2))
    with pytest.raises(ValueError, match="scale finite and > 0"):
        c.set_standardisation(torch.zeros(3), torch.tensor([1.0, 0.0, 1.0]))


def test_standardisation_travels_with_the_weights_and_old_state_dicts_load_as_identity():
    torch.manual_seed(0)
    c = Critic(3, (8, 4, 2))
    c.set_standardisation(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([0.5, 0.5, 2.0]))
    d = Critic(3, (8, 4, 2))
    d.load_state_dict(c.state_dict())
    h = torch.randn(7, 3)
    assert torch.equal(d(h), c(h))
    old = {k: v for k, v in c.state_dict().items() if not k.startswith("in_")}  # before the buffers
    e = Critic(3, (8, 4, 2))
    e.load_state_dict(old)  # strict
    assert torch.equal(e.in_scale, torch.ones(3)) and torch.equal(e(h), c.net(h)[..., 0])


def test_input_standardisation_known_values_masks_and_constant_channels():
    h = torch.tensor([[0.0, 5.0, 1.0], [2.0, 5.0, 3.0], [4.0, 5.0, 5.0], [100.0, 100.0, 100.0]])
    valid = torch.tensor([True, True, True, False])
    mean, sd = input_standardisation(h, valid)
    assert torch.allclose(mean, torch.tensor([2.0, 5.0, 3.0]))
    assert torch.allclose(sd, torch.tensor([2.0, 1.0, 2.0]))  # the constant channel keeps scale 1
    with pytest.raises(ValueError, match="at least 2 valid expert transitions"):
        input_standardisation(h, torch.tensor([True, False, False, False]))


def test_the_penalty_is_in_standardised_units():
    """Scaling a critic's input by s and its standardisation by the same s gives the same
    penalty: the Lipschitz bound is in standard deviations, not raw units."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    c = Critic(4, (8, 4, 2))
    real, fake = torch.randn(32, 4, generator=g), torch.randn(32, 4, generator=g) + 0.5
    gp1 = gradient_penalty(c, real, fake, generator=torch.Generator().manual_seed(2))
    s = torch.tensor([0.01, 1.0, 3.0, 0.2])
    c.set_standardisation(torch.zeros(4), s)
    gp2 = gradient_penalty(c, real * s, fake * s, generator=torch.Generator().manual_seed(2))
    assert gp2.item() == pytest.approx(gp1.item(), rel=1e-5)


def train_gap(standardise: bool) -> float:
    """A WGAN-GP critic on data that differ only by 1 sd in a channel of sd 0.01."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    real = torch.randn(512, 3, generator=g)
    fake = real.clone()
    fake[:, 0] = torch.randn(512, generator=g)  # the other channels are the same points
    real[:, 0] *= 0.01
    fake[:, 0] = fake[:, 0] * 0.01 + 0.01
    c = Critic(3, (16, 8, 4), input="features")
    if standardise:
        c.set_standardisation(*input_standardisation(real))
    opt = make_optimizer(c, 5e-3)
    for _ in range(150):
        loss, st = critic_loss(c, real, fake, 10.0, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return critic_loss(c, real, fake, 10.0, generator=g)[1]["critic/gap"]


def test_standardised_critic_sees_a_shift_in_a_narrow_channel_the_raw_one_cannot():
    raw, std = train_gap(False), train_gap(True)
    assert raw < 0.011          # bounded by the raw shift (1-Lipschitz)
    assert std > 0.3 and std > 20 * raw


def test_trainer_sets_the_named_critics_from_the_expert_train_windows(make_cfg):
    tr = job.build(make_cfg(*PP, "critic.standardise={predator:true}"), torch.device("cpu"))
    assert tr.standardised == ("predator",)
    c = tr.critics["predator"]
    assert torch.equal(tr.critics["prey"].in_scale, torch.ones_like(tr.critics["prey"].in_scale))
    f, v = relational_features(tr.expert_windows("predator", tr.ds.split["train"]), "predator", 1)
    mean, sd = f[v].mean(0), f[v].std(0)
    assert torch.allclose(c.in_shift, mean, rtol=0.2, atol=0.05 * float(sd.max()))
    assert torch.allclose(c.in_scale, sd, rtol=0.2)
    assert float(c.in_scale[2]) < 0.2  # range, in arena diagonals: a narrow raw channel
    off = job.build(make_cfg(*PP), torch.device("cpu"))
    assert off.standardised == () and torch.equal(off.critics["predator"].in_scale, torch.ones(5))


def test_bad_standardise_values_name_the_field(make_cfg):
    for bad in ("critic.standardise=3", "critic.standardise={wolf:true}"):
        with pytest.raises(ValueError, match="critic.standardise"):
            job.build(make_cfg(*PP, bad), torch.device("cpu"))
