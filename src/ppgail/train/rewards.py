"""ES fitness of a rollout (thesis §4.1.3 eq. 8, table 3 ``update_mode``, §5.4).

* ``reward=mean``: the critic score ``D(E(tau))`` averaged over all transitions and focal
  agents of one population member's rollouts (all its episodes);
* ``reward=shaped``: the same plus ``lambda_avoid * (mean prey distance to the predator)`` for
  the prey and ``lambda_attack * (-(predator distance to its nearest prey))`` for the predator,
  distances in units of the arena diagonal (``ppgail.metrics.swarm``), averaged over steps.
"""

from __future__ import annotations

import torch

from ppgail.metrics.swarm import nearest_prey_distance, predator_prey_distance

MODES = ("mean", "shaped")


def mean_score(scores: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Critic scores ``[P, ...]`` averaged over everything but the leading population axis,
    counting only ``valid`` entries (``[P, ...]`` bool, None = all)."""
    s = scores.reshape(scores.shape[0], -1)
    if valid is None:
        return s.mean(1)
    v = valid.reshape(valid.shape[0], -1).to(s.dtype)
    return (s * v).sum(1) / v.sum(1).clamp_min(1.0)


def stratified_mean(total: torch.Tensor, count: torch.Tensor, attack: torch.Tensor,
                    attack_count: torch.Tensor, share: float) -> torch.Tensor:
    """``share * mean(attack) + (1 - share) * mean(rest)`` per member ``[P]`` from score sums
    and counts (``total``/``count`` over all transitions, ``attack``/``attack_count`` over the
    attack ones; ``trainer.stratify.fitness_share``). A member without attack transitions (or
    without others) gets the mean of what it has."""
    rest, rest_c = total - attack, count - attack_count
    ma = attack / attack_count.clamp_min(1.0)
    mr = rest / rest_c.clamp_min(1.0)
    mix = float(share) * ma + (1.0 - float(share)) * mr
    return torch.where(attack_count <= 0, mr, torch.where(rest_c <= 0, ma, mix))


def shaping(
    role: str, pos: torch.Tensor, present: torch.Tensor | None, dist_scale: float
) -> torch.Tensor:
    """The §5.4 shaping term of ``role`` for rollouts ``pos [P, ..., A, 2]`` (agent 0 the
    predator), averaged over every non-population axis: prey -> +distance to the predator
    (avoidance), predator -> -distance to the nearest prey (attack)."""
    if role == "prey":
        d = predator_prey_distance(pos, present, 1)
        sign = 1.0
    elif role == "predator":
        d = nearest_prey_distance(pos, present, 1)
        sign = -1.0
    else:
        raise ValueError(f"role must be 'predator' or 'prey', got {role!r}")
    d = d.reshape(d.shape[0], -1) / dist_scale
    ok = torch.isfinite(d)
    d = torch.where(ok, d, torch.zeros_like(d))
    return sign * d.sum(1) / ok.sum(1).clamp_min(1)


def role_reward(
    reward_cfg,
    role: str,
    scores: torch.Tensor,
    valid: torch.Tensor | None,
    pos: torch.Tensor | None = None,
    present: torch.Tensor | None = None,
    n_predators: int = 0,
    dist_scale: float = 1.0,
) -> torch.Tensor:
    """Fitness ``[P]`` of ``role`` under ``cfg.reward`` (``mode``, ``lambda_avoid``, ``lambda_attack``)."""
    mode = str(reward_cfg.get("mode", "mean"))
    if mode not in MODES:
        raise ValueError(f"reward.mode must be one of {list(MODES)}, got {mode!r}")
    r = mean_score(scores, valid)
    if mode == "shaped" and n_predators:
        lam = float(reward_cfg.get("lambda_avoid" if role == "prey" else "lambda_attack", 0.0))
        if lam:
            if pos is None:
                raise ValueError("reward=shaped needs the rollout positions")
            r = r + lam * shaping(role, pos, present, dist_scale).to(r)
    return r
