"""WGAN-GP critic ("discriminator") of one role on frozen-encoder transitions, thesis §4.3.

* :class:`Critic` (§4.3.1): MLP with three hidden layers and ReLU on the transition
  features ``[z_t, z_{t+1} - z_t]`` -> one Wasserstein score per agent and transition,
  ``[B, T-1, A, 2z] -> [B, T-1, A]``.
* :func:`gradient_penalty` (eq. 12): ``E[(||grad_tau D(tau)||_2 - 1)^2]`` on random
  interpolates ``tau = e * real + (1 - e) * fake``, ``e ~ U[0, 1]`` per transition vector
  (the critic scores each vector independently, so the per-vector gradient is exact), in the
  critic's standardised input space (``critic.standardise``; the identity by default).
* :func:`critic_loss` (eq. 13). **Sign convention:** the critic gives the *expert* higher
  scores (§4.3: "assigning higher scores to transition patterns that resemble expert
  behavior"), so it minimises ``E[D(fake)] - E[D(real)] + lambda * L_GP`` (Gulrajani et
  al. 2017). Eq. 13 as printed (``E_E[D] - E_pi[D] + lambda L_GP``) is the same objective
  with the score negated; here the policy's reward is ``D(fake)`` (higher = more
  expert-like) and ``critic/gap = E[D(real)] - E[D(fake)]`` is the Wasserstein proxy
  (>= 0 once the critic separates the two).
* :func:`decayed_noise`: the Gaussian input-noise std on state channels, decayed linearly
  to zero by ``until_fraction`` of training (§4.5 "Discriminator Noise"); apply it with
  :func:`ppgail.train.augment.add_state_noise` before the encoder.
* :func:`make_optimizer`: RMSProp (§4.3.1).
* ``critic.input`` (issue 12): ``embedding`` (the thesis), ``features`` (the relational
  transition features of :mod:`ppgail.train.relational`: bearing, range, closing speed and
  bearing rate to the predator / nearest prey), ``both`` (concatenated) or ``order`` (the
  embedding and the school's mean heading in the focal frame, :func:`ppgail.train.relational.school_order`);
  :func:`critic_in_dim` gives the matching width, :meth:`Critic.for_input` builds one.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ppgail.models.mlp import MLP

CRITIC_INPUTS = ("embedding", "features", "both", "order")
N_RELATIONAL = 5  # ppgail.train.relational.FEATURE_NAMES
N_ORDER = 2       # ppgail.train.relational.ORDER_NAMES


def check_critic_input(mode: str) -> str:
    if mode not in CRITIC_INPUTS:
        raise ValueError(f"critic.input must be one of {list(CRITIC_INPUTS)}, got {mode!r}")
    return mode


def critic_in_dim(mode: str, embed_dim: int) -> int:
    """Critic input width for ``critic.input=mode`` with an encoder of ``embed_dim`` (2z)."""
    check_critic_input(mode)
    return {"embedding": int(embed_dim), "features": N_RELATIONAL,
            "both": int(embed_dim) + N_RELATIONAL, "order": int(embed_dim) + N_ORDER}[mode]


class Critic(nn.Module):
    """``h [..., in_dim] -> score [...]``; three hidden layers + ReLU, linear output.
    ``input``: the ``critic.input`` mode the width was built for (kept in checkpoints).

    ``in_shift`` / ``in_scale`` (buffers, saved with the weights): the fixed per-channel
    standardisation ``z = (h - in_shift) / in_scale`` that the network sees
    (``critic.standardise``, :meth:`set_standardisation`). They are the identity unless set,
    so the thesis' critic is unchanged; checkpoints written before they existed load as the
    identity. The gradient penalty (eq. 12) is taken with respect to ``z``, so the unit
    Lipschitz bound holds in standard deviations of the expert's channels rather than in raw
    units: a raw channel with a small spread (the relational ``range``, in arena diagonals)
    is then as visible to the critic as any other."""

    def __init__(self, in_dim: int, hidden: Sequence[int] = (64, 32, 16), input: str = "embedding"):
        super().__init__()
        self.in_dim = int(in_dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.input = check_critic_input(input)
        self.net = MLP(self.in_dim, self.hidden, 1)
        self.register_buffer("in_shift", torch.zeros(self.in_dim))
        self.register_buffer("in_scale", torch.ones(self.in_dim))
        self.register_load_state_dict_pre_hook(_identity_if_missing)

    def set_standardisation(self, shift: torch.Tensor, scale: torch.Tensor) -> None:
        """Fix ``z = (h - shift) / scale``; both ``[in_dim]``, ``scale`` > 0."""
        shift, scale = torch.as_tensor(shift).flatten(), torch.as_tensor(scale).flatten()
        if shift.shape != (self.in_dim,) or scale.shape != (self.in_dim,):
            raise ValueError(f"critic standardisation needs shift and scale of shape [{self.in_dim}], "
                             f"got {tuple(shift.shape)} and {tuple(scale.shape)}")
        if not bool(torch.isfinite(shift).all() & torch.isfinite(scale).all() & (scale > 0).all()):
            raise ValueError("critic standardisation: shift must be finite and scale finite and > 0")
        self.in_shift.copy_(shift)
        self.in_scale.copy_(scale)

    def standardise(self, h: torch.Tensor) -> torch.Tensor:
        return (h - self.in_shift) / self.in_scale

    def score(self, z: torch.Tensor) -> torch.Tensor:
        """The score of already standardised inputs ``z [..., in_dim]``."""
        return self.net(z)[..., 0]

    @classmethod
    def for_input(cls, mode: str, embed_dim: int, hidden: Sequence[int] = (64, 32, 16)) -> Critic:
        """A critic whose width matches ``critic.input=mode`` (:func:`critic_in_dim`)."""
        return cls(critic_in_dim(mode, embed_dim), hidden, input=mode)

    def init_kwargs(self) -> dict:
        return {"in_dim": self.in_dim, "hidden": list(self.hidden), "input": self.input}

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        if h.shape[-1] != self.in_dim:
            raise ValueError(
                f"critic (critic.input={self.input}) expects transition features "
                f"[..., {self.in_dim}], got {tuple(h.shape)}"
            )
        return self.score(self.standardise(h))


def _identity_if_missing(module, state_dict, prefix, *args) -> None:
    """Load-time hook: a critic saved before ``in_shift`` / ``in_scale`` existed is the identity."""
    for name, fill in (("in_shift", 0.0), ("in_scale", 1.0)):
        key = prefix + name
        if key not in state_dict and (prefix + "net.0.weight") in state_dict:
            state_dict[key] = torch.full_like(getattr(module, name), fill)


def input_standardisation(h: torch.Tensor, valid: torch.Tensor | None = None,
                          min_scale: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel ``(mean, sd)`` of the valid vectors of ``h [..., d]`` (the expert's
    transitions, for :meth:`Critic.set_standardisation`); a channel with ``sd < min_scale``
    (constant) keeps scale 1. Needs at least two valid vectors."""
    v = _valid_vectors(h, valid).double()
    if v.shape[0] < 2:
        raise ValueError(f"critic.standardise needs at least 2 valid expert transitions, got {v.shape[0]}")
    mean, sd = v.mean(0), v.std(0)
    sd = torch.where(sd < min_scale, torch.ones_like(sd), sd)
    return mean.to(h.dtype), sd.to(h.dtype)


def _valid_vectors(h: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """``[..., d]`` -> ``[n, d]`` keeping the entries where ``mask [...]`` is True."""
    if mask is None:
        return h.reshape(-1, h.shape[-1])
    if mask.shape != h.shape[:-1]:
        raise ValueError(f"mask must have shape {tuple(h.shape[:-1])}, got {tuple(mask.shape)}")
    return h[mask]


def masked_mean(v: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``v`` over the True entries of ``mask`` (all entries when None)."""
    if mask is None:
        return v.mean()
    m = mask.to(v.dtype)
    return (v * m).sum() / m.sum().clamp_min(1.0)


def stratum_weights(valid: torch.Tensor, attack: torch.Tensor, share: float) -> torch.Tensor | None:
    """Per-entry weights (summing to 1) of the stratified mean ``share * mean(attack) +
    (1 - share) * mean(rest)`` over the True entries of ``valid``; None when one stratum is
    empty (the caller then takes the plain mean). ``trainer.stratify.critic_share`` /
    ``bc_share``, ``bc.attack_share``."""
    a, r = valid & attack, valid & ~attack
    na, nr = a.sum(), r.sum()
    if not bool(na) or not bool(nr):
        return None
    return a.float() * (float(share) / na) + r.float() * ((1.0 - float(share)) / nr)


def stratified_masked_mean(v: torch.Tensor, mask: torch.Tensor | None, attack: torch.Tensor | None,
                           share: float | None) -> torch.Tensor:
    """``share * mean(v[attack]) + (1 - share) * mean(v[rest])`` over the True entries of
    ``mask`` (:func:`stratum_weights`); the plain :func:`masked_mean` when ``share`` is None or
    one stratum is empty in this batch."""
    if share is None or attack is None:
        return masked_mean(v, mask)
    w = stratum_weights(torch.ones_like(attack) if mask is None else mask, attack, share)
    return masked_mean(v, mask) if w is None else (v * w.to(v.dtype)).sum()


def gradient_penalty(
    critic: nn.Module,
    real: torch.Tensor,
    fake: torch.Tensor,
    generator: torch.Generator | None = None,
    real_mask: torch.Tensor | None = None,
    fake_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. 12 on random interpolates of valid real and fake transition vectors.

    ``real [..., d]`` and ``fake [..., d]`` may have different leading shapes; the valid
    vectors of each are paired at random (``n = min(n_real, n_fake)``). Differentiable in
    the critic's parameters (``create_graph``).
    """
    r = _valid_vectors(real, real_mask).detach()
    f = _valid_vectors(fake, fake_mask).detach()
    n = min(r.shape[0], f.shape[0])
    if n == 0:
        return real.new_zeros(())
    if r.shape[0] != n:
        r = r[torch.randperm(r.shape[0], generator=generator, device=r.device)[:n]]
    if f.shape[0] != n:
        f = f[torch.randperm(f.shape[0], generator=generator, device=f.device)[:n]]
    eps = torch.rand(n, 1, generator=generator, device=r.device, dtype=r.dtype)
    tau = eps * r + (1 - eps) * f
    if isinstance(critic, Critic):  # the penalty acts on the standardised input (Critic docstring)
        tau, head = critic.standardise(tau).detach(), critic.score
    else:
        head = critic
    tau = tau.requires_grad_(True)
    with torch.enable_grad():
        score = head(tau)
        (grad,) = torch.autograd.grad(score.sum(), tau, create_graph=True)
    return ((grad.norm(dim=-1) - 1.0) ** 2).mean()


def critic_loss(
    critic: nn.Module,
    real: torch.Tensor,
    fake: torch.Tensor,
    lambda_gp: float,
    real_mask: torch.Tensor | None = None,
    fake_mask: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    real_attack: torch.Tensor | None = None,
    fake_attack: torch.Tensor | None = None,
    attack_share: float | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 13 (sign convention in the module docstring): ``E[D(fake)] - E[D(real)] + lambda GP``.

    With ``attack_share`` and the attack masks ``real_attack`` / ``fake_attack`` (shaped like
    the masks), each expectation is stratified (:func:`stratified_masked_mean`,
    ``trainer.stratify.critic_share``); the gradient penalty is not.
    Returns the loss and ``{"critic/loss", "critic/gap", "critic/gp", "critic/real",
    "critic/fake"}`` (floats, for logging).
    """
    d_real = stratified_masked_mean(critic(real), real_mask, real_attack, attack_share)
    d_fake = stratified_masked_mean(critic(fake), fake_mask, fake_attack, attack_share)
    gp = gradient_penalty(critic, real, fake, generator, real_mask, fake_mask)
    loss = d_fake - d_real + lambda_gp * gp
    stats = {
        "critic/loss": float(loss.detach()),
        "critic/gap": float((d_real - d_fake).detach()),
        "critic/gp": float(gp.detach()),
        "critic/real": float(d_real.detach()),
        "critic/fake": float(d_fake.detach()),
    }
    return loss, stats


def decayed_noise(gen: int, num_generations: int, base: float, until_fraction: float = 0.5) -> float:
    """Input-noise std at generation ``gen``: ``base`` at 0, linearly to 0 at
    ``until_fraction * num_generations`` and 0 afterwards (§4.3.1, §4.5)."""
    if num_generations <= 0 or until_fraction <= 0:
        return 0.0
    end = until_fraction * num_generations
    return float(base) * max(0.0, 1.0 - gen / end)


def make_optimizer(critic: nn.Module, lr: float) -> torch.optim.RMSprop:
    """RMSProp for a critic (§4.3.1, following Arjovsky et al. 2017)."""
    return torch.optim.RMSprop(critic.parameters(), lr=float(lr))
