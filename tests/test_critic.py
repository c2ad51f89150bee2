"""WGAN-GP critic (thesis §4.3, eq. 12-13) and its noise schedule."""

import pytest
import torch
from torch import nn

from ppgail.models.critic import (
    Critic,
    critic_loss,
    decayed_noise,
    gradient_penalty,
    make_optimizer,
)


class Linear(nn.Module):
    def __init__(self, w):
        super().__init__()
        self.w = nn.Parameter(w)

    def forward(self, h):
        return h @ self.w


def test_scores_per_agent_and_transition():
    c = Critic(6, (16, 8, 4))
    h = torch.randn(3, 4, 5, 6)
    assert c(h).shape == (3, 4, 5)
    assert sum(isinstance(m, nn.ReLU) for m in c.modules()) == 3
    with pytest.raises(ValueError, match=r"\[\.\.\., 6\]"):
        c(torch.randn(3, 4, 5, 7))


def test_gradient_penalty_of_known_lipschitz_constants():
    g = torch.Generator().manual_seed(0)
    real, fake = torch.randn(8, 3, 4, 6, generator=g), torch.randn(8, 3, 4, 6, generator=g) + 1
    w = torch.randn(6, generator=g)
    unit = Linear(w / w.norm())
    steep = Linear(10 * w / w.norm())
    assert gradient_penalty(unit, real, fake, generator=g).item() == pytest.approx(0, abs=1e-10)
    assert gradient_penalty(steep, real, fake, generator=g).item() == pytest.approx(81, rel=1e-5)
    # masks select the vectors; shapes may differ between expert and policy batches
    gp = gradient_penalty(steep, real, fake[:5], generator=g,
                          real_mask=torch.rand(8, 3, 4, generator=g) > 0.5)
    assert gp.item() == pytest.approx(81, rel=1e-5)
    # differentiable in the critic's parameters
    gradient_penalty(steep, real, fake, generator=g).backward()
    assert steep.w.grad is not None and steep.w.grad.norm() > 0


def test_loss_sign_convention_expert_scores_higher():
    g = torch.Generator().manual_seed(0)
    w = torch.zeros(6)
    w[0] = 1.0
    lin = Linear(w)  # D(h) = h_0, 1-Lipschitz: GP = 0
    real = torch.randn(64, 2, 3, 6, generator=g)
    real[..., 0] += 2.0  # the expert has larger h_0 -> higher score
    fake = torch.randn(64, 2, 3, 6, generator=g)
    loss, stats = critic_loss(lin, real, fake, lambda_gp=10.0, generator=g)
    d_real, d_fake = real[..., 0].mean(), fake[..., 0].mean()
    assert loss.item() == pytest.approx((d_fake - d_real).item(), abs=1e-5)
    assert stats["critic/gap"] == pytest.approx((d_real - d_fake).item(), abs=1e-5) and stats["critic/gap"] > 1.5
    # masked entries do not count
    fmask = torch.ones(64, 2, 3, dtype=torch.bool)
    fmask[:, :, 0] = False
    fake2 = fake.clone()
    fake2[:, :, 0] = 1e3
    _, s1 = critic_loss(lin, real, fake, 10.0, fake_mask=fmask, generator=torch.Generator().manual_seed(1))
    _, s2 = critic_loss(lin, real, fake2, 10.0, fake_mask=fmask, generator=torch.Generator().manual_seed(1))
    assert s1["critic/fake"] == pytest.approx(s2["critic/fake"])


def test_rmsprop_training_separates_expert_from_policy():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    critic = Critic(4, (16, 8, 4))
    opt = make_optimizer(critic, 5e-3)
    assert isinstance(opt, torch.optim.RMSprop)
    real = torch.randn(32, 2, 3, 4, generator=g) * 0.3 + 1.0
    fake = torch.randn(32, 2, 3, 4, generator=g) * 0.3 - 1.0
    _, before = critic_loss(critic, real, fake, 5.0, generator=g)
    for _ in range(60):
        loss, stats = critic_loss(critic, real, fake, 5.0, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert stats["critic/gap"] > before["critic/gap"] + 1.0
    assert stats["critic/gp"] < 1.0  # GP keeps the slope near 1


def test_decayed_noise_is_linear_to_zero_at_half_of_training():
    assert decayed_noise(0, 100, 0.005) == 0.005
    assert decayed_noise(25, 100, 0.005) == pytest.approx(0.0025)
    assert decayed_noise(50, 100, 0.005) == 0.0
    assert decayed_noise(90, 100, 0.005) == 0.0
    assert decayed_noise(30, 100, 1.0, until_fraction=0.6) == pytest.approx(0.5)
