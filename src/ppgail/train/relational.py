"""Relational transition features for the critics (``critic.input=features|both``, issue 12).

The thesis' critic sees only the frozen-encoder embedding (§4.3.1), which the VICReg
augmentation may have taught to ignore the predator-prey relation. These features give the
critic that relation directly, computed from the windows themselves (no trained network):

* prey (with a predator): the target is the predator, row 0 of the prey's neighbour rows
  (``ppgail.data.features``: prey see the predator first);
* predator, and prey of a prey-only scene: the target is the nearest present neighbour at
  the transition's first frame, followed to the second frame (same row).

Per transition ``t -> t+1`` and focal agent, from the target's position ``d = (dx, dy)``
in the focal frame (arena-diagonal units, eq. 2-3)::

    cos_bearing, sin_bearing   direction of the target at t (focal heading = +x)
    range                      |d_t|
    closing_speed              rate_scale * (|d_t| - |d_{t+1}|)   (> 0: approaching)
    bearing_rate               rate_scale * signed angle from d_t to d_{t+1}
                               (the focal's own turn and the target's motion)

``rate_scale`` (default 20) lifts the per-step changes (a step of 2.5 arena units is
0.035 diagonals) to order one. Everything is differentiable (no ``atan2`` at the origin:
invalid rows are replaced by a fixed direction before the maths), so
``critic.input=features`` works with ``trainer=bptt``. Invalid transitions (focal or target
missing at either frame) get zero features and ``valid`` False.

``critic.input=order`` is the embedding and the **school's order** as the focal agent sees it
at the transition's first frame (:func:`school_order`): the mean of the present prey
neighbours' velocity rows in the focal frame, ``(order_along, order_across)``. With unit
speeds its length is the polarization of the neighbours and its first component the focal's
alignment with their mean heading. The chase rose and fell with the school's global order
while the per-transition relations stayed alike (docs/results.md, session 9), and the
attention encoder's embedding need not carry a mean over 31 rows.
"""

from __future__ import annotations

import torch

from ppgail.config import per_role
from ppgail.models.critic import (
    CRITIC_INPUTS,
    N_ORDER,
    N_RELATIONAL,
    check_critic_input,
    critic_in_dim,
)
from ppgail.sim.rollout import Windows

FEATURE_NAMES = ("cos_bearing", "sin_bearing", "range", "closing_speed", "bearing_rate")
N_FEATURES = len(FEATURE_NAMES)
assert N_FEATURES == N_RELATIONAL
ORDER_NAMES = ("order_along", "order_across")
assert len(ORDER_NAMES) == N_ORDER
__all__ = ["CRITIC_INPUTS", "FEATURE_NAMES", "N_FEATURES", "ORDER_NAMES", "critic_in_dim", "critic_input",
           "critic_reward_fn", "relational_features", "school_order"]


def _position_channels(role: str, n_predators: int) -> slice:
    return slice(1, 3) if (role == "prey" and n_predators) else slice(0, 2)


def relational_features(w: Windows, role: str, n_predators: int,
                        rate_scale: float = 20.0) -> tuple[torch.Tensor, torch.Tensor]:
    """``w.x [B, T, A, N, F]`` -> ``(features [B, T-1, A, 5], valid [B, T-1, A])``."""
    if role not in ("predator", "prey"):
        raise ValueError(f"role must be 'predator' or 'prey', got {role!r}")
    if w.x.dim() != 5 or w.x.shape[1] < 2:
        raise ValueError(f"windows must be [B, T, A, N, F] with T >= 2, got {tuple(w.x.shape)}")
    d = w.x[..., _position_channels(role, n_predators)]  # [B, T, A, N, 2]
    m = w.mask
    if role == "prey" and n_predators:
        row = torch.zeros(m.shape[:3], dtype=torch.long, device=m.device)[:, :-1]  # [B, T-1, A]
    else:
        rng = (d[:, :-1] ** 2).sum(-1).masked_fill(~m[:, :-1], float("inf"))
        row = rng.argmin(dim=-1)
    idx = row[..., None, None].expand(*row.shape, 1, 2)
    d0 = d[:, :-1].gather(-2, idx)[..., 0, :]  # [B, T-1, A, 2]
    d1 = d[:, 1:].gather(-2, idx)[..., 0, :]
    r0 = row[..., None]
    valid = (m[:, :-1].gather(-1, r0)[..., 0] & m[:, 1:].gather(-1, r0)[..., 0]
             & w.agent_mask[:, :-1] & w.agent_mask[:, 1:])
    safe = torch.tensor([1.0, 0.0], dtype=d.dtype, device=d.device)
    v2 = valid[..., None]
    d0 = torch.where(v2, d0, safe)
    d1 = torch.where(v2, d1, safe)
    n0 = torch.sqrt((d0 ** 2).sum(-1) + 1e-12)
    n1 = torch.sqrt((d1 ** 2).sum(-1) + 1e-12)
    cross = d0[..., 0] * d1[..., 1] - d0[..., 1] * d1[..., 0]
    dot = (d0 * d1).sum(-1)
    feats = torch.stack([d0[..., 0] / n0, d0[..., 1] / n0, n0, rate_scale * (n0 - n1),
                         rate_scale * torch.atan2(cross, dot)], dim=-1)
    return feats.masked_fill(~v2, 0.0), valid


def school_order(w: Windows, role: str, n_predators: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``w.x [B, T, A, N, F]`` -> ``(order [B, T-1, A, 2], valid [B, T-1, A])``: the mean of the
    present prey rows' ``(vx, vy)`` (the neighbours' velocities in the focal frame, eq. 3) at
    each transition's first frame; the predator row of a prey is left out. ``valid``: the focal
    present at both frames and at least one prey neighbour present."""
    if w.x.dim() != 5 or w.x.shape[1] < 2:
        raise ValueError(f"windows must be [B, T, A, N, F] with T >= 2, got {tuple(w.x.shape)}")
    pos = _position_channels(role, n_predators)
    v = w.x[:, :-1, ..., pos.start + 2: pos.stop + 2]          # [B, T-1, A, N, 2]
    m = w.mask[:, :-1].clone()
    if role == "prey" and n_predators:
        m[..., 0] = False                                       # the predator row
    mf = m[..., None].to(v.dtype)
    n = mf.sum(-2)                                              # [B, T-1, A, 1]
    order = (v * mf).sum(-2) / n.clamp_min(1.0)
    valid = (n[..., 0] > 0) & w.agent_mask[:, :-1] & w.agent_mask[:, 1:]
    return order.masked_fill(~valid[..., None], 0.0), valid


def critic_input(mode: str, embedding: torch.Tensor | None, w: Windows, role: str,
                 n_predators: int, rate_scale: float = 20.0) -> tuple[torch.Tensor, torch.Tensor]:
    """``(input [B, T-1, A, critic_in_dim], valid [B, T-1, A])`` for ``critic.input=mode``.

    ``embedding``: the encoder's ``[B, T-1, A, 2z]`` (ignored, may be None, for
    ``features``). ``valid``: the encoder's transition mask for ``embedding``; for
    ``features``/``both`` also requires the target row (a prey whose predator is missing
    has no relational transition)."""
    check_critic_input(mode)
    tvalid = w.agent_mask[:, :-1] & w.agent_mask[:, 1:]
    if mode == "embedding":
        if embedding is None:
            raise ValueError("critic.input=embedding needs the encoder embedding")
        return embedding, tvalid
    if mode == "order":
        if embedding is None:
            raise ValueError("critic.input=order needs the encoder embedding")
        order, valid = school_order(w, role, n_predators)
        return torch.cat([embedding, order.to(embedding.dtype)], dim=-1), valid & tvalid
    feats, valid = relational_features(w, role, n_predators, rate_scale)
    if mode == "features":
        return feats, valid
    if embedding is None or embedding.shape[:-1] != feats.shape[:-1]:
        raise ValueError(f"critic.input=both needs an embedding of shape {tuple(feats.shape[:-1])} "
                         f"+ [2z], got {None if embedding is None else tuple(embedding.shape)}")
    return torch.cat([embedding, feats.to(embedding.dtype)], dim=-1), valid & tvalid


def critic_reward_fn(encoders: dict, critics: dict, n_predators: int, mode: str | dict = "embedding",
                     rate_scale: float = 20.0):
    """The per-agent GAIL reward for :mod:`ppgail.train.ppo` / :mod:`ppgail.train.bptt`
    (per-role critics, ``discriminator=per_role``): ``fn(windows) -> {role: (score
    [B, T-1, A_r], valid)}``, the critic score of each agent's own transition (higher =
    more expert-like, :mod:`ppgail.models.critic`) on ``critic.input=mode`` (one mode, or
    ``{role: mode}``). It keeps the
    autograd graph (frozen encoder and critic pass gradients to the windows), so BPTT can
    use it; PPO calls it under ``no_grad``."""
    modes = {r: per_role(mode, r, "embedding") for r in critics}
    for m in modes.values():
        check_critic_input(m)

    def fn(win: dict[str, Windows]) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        out = {}
        for r, w in win.items():
            emb = None if modes[r] == "features" else encoders[r](w.x, w.mask, w.agent_mask)
            h, valid = critic_input(modes[r], emb, w, r, n_predators, rate_scale)
            out[r] = (critics[r](h), valid)
        return out

    return fn
