"""State features of a scene, thesis §3.2.2 eq. 2-5. The only implementation.

Used for the expert tensors (``ppgail.data.tensors``) and for the arena's observations
during rollouts (``ppgail.sim.arena``), so training never sees another encoding.

Agent layout: agents ``0 .. n_predators-1`` are predators (0 or 1 of them), the rest prey.

* predator focal: one row per prey, ``(dx, dy, vx, vy)``;
* prey focal with a predator: the predator first, then the other prey in index order,
  ``(flag, dx, dy, vx, vy)`` with ``flag = 1`` for the predator row (eq. 4);
* prey focal, prey-only scene: the other prey, ``(dx, dy, vx, vy)``.

``dx, dy`` (eq. 2) and the neighbour velocity (eq. 3) are rotated into the focal frame
(heading along +x), so the features are invariant to rotating and translating the whole
scene. Distances are divided by ``dist_scale`` (the arena diagonal, so they lie in
[-1, 1] for any pair inside the arena); velocities by ``max_speed`` and clipped to [-1, 1].
Neighbours that are missing (``present`` False) get all-zero features and mask False.
The action channel is *not* added here: ``ppgail.data.tensors`` appends it for the expert.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

STATE_CHANNELS = {"predator": ("dx", "dy", "vx", "vy"), "prey": ("flag", "dx", "dy", "vx", "vy")}
PREY_ONLY_CHANNELS = ("dx", "dy", "vx", "vy")


def arena_dist_scale(width: float, height: float) -> float:
    """The distance scale: the arena diagonal."""
    return math.hypot(width, height)


def channel_names(role: str, n_predators: int) -> tuple[str, ...]:
    """Names of the state channels of ``role`` (without the action channel)."""
    if role == "prey" and n_predators == 0:
        return PREY_ONLY_CHANNELS
    return STATE_CHANNELS[role]


@dataclass
class RoleFeatures:
    """Features of one role: ``x [..., A_r, N_r, F_r]``, neighbour mask ``mask [..., A_r, N_r]``
    (True = neighbour present) and focal mask ``agent_mask [..., A_r]``."""

    x: torch.Tensor
    mask: torch.Tensor
    agent_mask: torch.Tensor


def neighbour_index(n_agents: int, n_predators: int, device=None) -> dict[str, torch.Tensor]:
    """Index tables ``[A_r, N_r]`` of the neighbours of each focal agent, per role."""
    if n_predators not in (0, 1):
        raise ValueError(f"n_predators must be 0 or 1, got {n_predators}")
    n_prey = n_agents - n_predators
    if n_prey < (1 if n_predators else 2):
        raise ValueError(
            f"need at least {'1 prey' if n_predators else '2 prey'}, got {n_prey} prey"
        )
    prey = torch.arange(n_predators, n_agents, device=device)
    out = {}
    if n_predators:
        out["predator"] = prey[None, :]  # [1, n_prey]
    # other prey of prey i, in index order, skipping i
    eye = torch.eye(n_prey, dtype=torch.bool, device=device)
    others = prey[None, :].expand(n_prey, n_prey)[~eye].reshape(n_prey, n_prey - 1)
    if n_predators:
        pred = torch.zeros(n_prey, 1, dtype=torch.long, device=device)
        others = torch.cat([pred, others], dim=1)
    out["prey"] = others
    return out


def scene_features(
    pos: torch.Tensor,
    vel: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None,
    n_predators: int,
    dist_scale: float,
    max_speed: float,
) -> dict[str, RoleFeatures]:
    """Features of every focal agent of a scene (eq. 2-4).

    Args:
        pos: ``[..., A, 2]`` positions.
        vel: ``[..., A, 2]`` velocities (distance per unit time).
        heading: ``[..., A]`` headings in radians (the focal frame's +x axis).
        present: ``[..., A]`` bool, or None for all present.
        n_predators: 0 (prey-only) or 1; agent 0 is the predator when 1.
        dist_scale: divides relative positions (use :func:`arena_dist_scale`).
        max_speed: divides neighbour velocities; the result is clipped to [-1, 1].

    Returns:
        ``{"predator": RoleFeatures, "prey": RoleFeatures}`` (no predator key for
        prey-only scenes).
    """
    if pos.shape[-1] != 2 or vel.shape != pos.shape or heading.shape != pos.shape[:-1]:
        raise ValueError(
            f"expected pos/vel [..., A, 2] and heading [..., A]; got {tuple(pos.shape)}, "
            f"{tuple(vel.shape)}, {tuple(heading.shape)}"
        )
    if dist_scale <= 0 or max_speed <= 0:
        raise ValueError(f"dist_scale and max_speed must be > 0, got {dist_scale}, {max_speed}")
    n_agents = pos.shape[-2]
    if present is None:
        present = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
    idx = neighbour_index(n_agents, n_predators, device=pos.device)
    c = torch.cos(heading)[..., :, None]  # [..., A, 1]
    s = torch.sin(heading)[..., :, None]
    out: dict[str, RoleFeatures] = {}
    for role, nb in idx.items():
        focal = torch.arange(n_predators) if role == "predator" else torch.arange(
            n_predators, n_agents
        )
        focal = focal.to(pos.device)
        p_f = pos[..., focal, None, :]  # [..., A_r, 1, 2]
        p_n = pos[..., nb, :]  # [..., A_r, N_r, 2]
        v_n = vel[..., nb, :]
        c_f, s_f = c[..., focal, :], s[..., focal, :]  # [..., A_r, 1]
        d = p_n - p_f
        # rotation by -theta_focal (eq. 3), applied to positions and velocities alike
        dx = (c_f * d[..., 0] + s_f * d[..., 1]) / dist_scale
        dy = (-s_f * d[..., 0] + c_f * d[..., 1]) / dist_scale
        vx = ((c_f * v_n[..., 0] + s_f * v_n[..., 1]) / max_speed).clamp(-1.0, 1.0)
        vy = ((-s_f * v_n[..., 0] + c_f * v_n[..., 1]) / max_speed).clamp(-1.0, 1.0)
        chans = [dx, dy, vx, vy]
        if role == "prey" and n_predators:
            flag = torch.zeros_like(dx)
            flag[..., 0] = 1.0
            chans = [flag, *chans]
        x = torch.stack(chans, dim=-1)
        agent_mask = present[..., focal]
        mask = present[..., nb] & agent_mask[..., None]
        x = torch.where(mask[..., None], x, torch.zeros((), dtype=x.dtype, device=x.device))
        out[role] = RoleFeatures(x=x, mask=mask, agent_mask=agent_mask)
    return out


def heading_from_velocity(vel: torch.Tensor) -> torch.Tensor:
    """Heading (radians, (-pi, pi]) of a velocity ``[..., 2]``."""
    return torch.atan2(vel[..., 1], vel[..., 0])


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def action_from_turn(dtheta: torch.Tensor, max_turn: float) -> torch.Tensor:
    """Scale a heading change to the action in [0, 1]: ``0.5 + 0.5 * dtheta / max_turn``, clipped."""
    return (0.5 + 0.5 * dtheta / max_turn).clamp(0.0, 1.0)


def turn_from_action(action: torch.Tensor, max_turn: float) -> torch.Tensor:
    """Inverse of :func:`action_from_turn`: ``(2a - 1) * max_turn``."""
    return (2.0 * action - 1.0) * max_turn
