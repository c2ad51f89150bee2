"""A critic of the whole school, one score per frame transition (``critic.school``, issue 12).

The per-role critics (§4.3) score one agent's transition at a time, and a role's ES fitness is
their mean over agents and frames. A school that splits into locally aligned groups is made of
transitions that each look expert-like, so they cannot see it (docs/results.md, session 9).
This critic reads the school's order parameters of §6.1 instead
(:func:`ppgail.metrics.swarm.swarm_metrics`), per frame, for the whole prey group:

* polarization ``|mean_i v̂_i|`` and milling ``|mean_i r̂_ic x v̂_i|`` (both in [0, 1]);
* sparsity (mean distance to the prey's centre of mass) / the arena diagonal;
* with a predator: the mean prey-predator distance / the arena diagonal.

A transition is ``[f_t, f_{t+1} - f_t]``, standardised by the expert training windows' mean
and std (the order parameters move by ~0.01 per step; under the gradient penalty's 1-Lipschitz
bound the raw deltas would be invisible). It is a WGAN-GP critic like the others
(:func:`ppgail.models.critic.critic_loss`): trained on expert windows against windows cut from
line 5's rollout, and its score, averaged over a member's frames, is added to the ES fitness of
the roles in ``critic.school.roles`` with ``critic.school.weight``. It sees no pursuit or
escape alignment and no nearest-prey distance, the chase quantities the judge reports.
"""

from __future__ import annotations

import torch

from ppgail.metrics.swarm import swarm_metrics
from ppgail.models.critic import Critic, critic_loss, make_optimizer
from ppgail.train.rewards import mean_score

FEATURES = ("polarization", "milling", "sparsity", "predator_prey_distance")


def school_features(pos: torch.Tensor, heading: torch.Tensor, present: torch.Tensor,
                    n_predators: int, dist_scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``pos [..., A, 2]``, ``heading``/``present [..., A]`` -> ``(f [..., F], valid [...])``:
    the order parameters of :data:`FEATURES` (the predator one only with a predator); a frame
    is valid when every one of them is defined (at least two prey, the predator present)."""
    m = swarm_metrics(pos.float(), heading.float(), present.bool(), n_predators)
    names = FEATURES if n_predators else FEATURES[:3]
    scale = {"sparsity": dist_scale, "predator_prey_distance": dist_scale}
    f = torch.stack([m[k] / scale.get(k, 1.0) for k in names], -1)
    prey = present.bool()[..., n_predators:].sum(-1)
    valid = torch.isfinite(f).all(-1) & (prey >= 2)
    return torch.nan_to_num(f, nan=0.0), valid


def transitions(f: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Frame features ``[..., S, F]`` -> transitions ``[..., S-1, 2F]`` and their validity."""
    return torch.cat([f[..., :-1, :], f[..., 1:, :] - f[..., :-1, :]], -1), valid[..., :-1] & valid[..., 1:]


def cut_windows(pos: torch.Tensor, heading: torch.Tensor, present: torch.Tensor, length: int,
                n: int, generator: torch.Generator | None = None):
    """``n`` random windows of ``length`` frames from rollouts ``[E, S, A, ...]``: a random
    episode and start each; returns ``(pos, heading, present)`` of ``[n, length, A, ...]``."""
    E, S = pos.shape[:2]
    if S < length:
        raise ValueError(f"a rollout of {S} frames is shorter than one window ({length} frames)")
    e = torch.randint(E, (n,), generator=generator)
    s = torch.randint(S - length + 1, (n,), generator=generator)
    t = (s[:, None] + torch.arange(length)).to(pos.device)
    e = e.to(pos.device)[:, None]
    return pos[e, t], heading[e, t], present[e, t]


class SchoolCritic:
    """The school critic, its RMSProp optimiser and the expert standardisation (module
    docstring). ``cfg``: the ``critic.school`` node; ``ds``: the expert dataset (training
    split) the standardisation is computed from."""

    def __init__(self, cfg, ds, hidden, dist_scale: float, device):
        self.weight = float(cfg.weight)
        self.roles = tuple(str(r) for r in cfg.roles)
        self.lr, self.lambda_gp = float(cfg.lr), float(cfg.lambda_gp)
        self.balance = int(cfg.balance)
        self.n_predators, self.dist_scale = int(ds.n_predators), float(dist_scale)
        n_feat = len(FEATURES) if self.n_predators else len(FEATURES) - 1
        self.critic = Critic(2 * n_feat, tuple(hidden)).to(device)
        self.optim = make_optimizer(self.critic, self.lr)
        idx = ds.split["train"]
        x, v = self.raw(ds.pos[idx].to(device), ds.heading[idx].to(device), ds.present[idx].to(device))
        if int(v.sum()) < 2:
            raise ValueError("critic.school needs expert training windows with at least two prey and "
                             f"the predator present in two frames in a row; found {int(v.sum())} transitions")
        xs = x[v]
        self.mean, self.std = xs.mean(0), xs.std(0).clamp_min(1e-6)

    def raw(self, pos, heading, present):
        f, valid = school_features(pos, heading, present, self.n_predators, self.dist_scale)
        return transitions(f, valid)

    def inputs(self, pos, heading, present):
        """Standardised transitions ``[..., S-1, 2F]`` and their validity."""
        x, v = self.raw(pos, heading, present)
        return (x - self.mean) / self.std, v

    def score(self, pos, heading, present) -> tuple[torch.Tensor, torch.Tensor]:
        """Scores ``[..., S-1]`` (higher = more expert-like) and validity of every transition."""
        x, v = self.inputs(pos, heading, present)
        with torch.no_grad():
            return self.critic(x), v

    def member_score(self, pos, heading, present) -> torch.Tensor:
        """Mean valid score per population member of rollouts ``[P, E, S, A, ...]`` -> ``[P]``."""
        return mean_score(*self.score(pos, heading, present))

    def update(self, expert: tuple, policy: tuple, generator=None) -> dict:
        """One WGAN-GP step (eq. 13) on expert and policy windows ``(pos, heading, present)``."""
        xe, ve = self.inputs(*expert)
        xp, vp = self.inputs(*policy)
        loss, st = critic_loss(self.critic, xe, xp, self.lambda_gp, ve, vp, generator)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        return st

    def state_dict(self) -> dict:
        return {"critic": self.critic.state_dict(), "optim": self.optim.state_dict()}

    def load_state_dict(self, s: dict) -> None:
        self.critic.load_state_dict(s["critic"])
        self.optim.load_state_dict(s["optim"])
