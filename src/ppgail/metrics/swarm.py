"""Swarm metrics (thesis §6.1, figures 23-24), vectorised over any leading batch/time dims.

Inputs are ``pos [..., A, 2]``, ``heading [..., A]`` (radians) and an optional
``present [..., A]`` bool mask; agents outside the mask are ignored. A leading time axis is
just another batch axis: ``polarization(pos[:, t], ...)`` and ``polarization(pos, ...)`` agree.
Agent 0 is the predator in the predator metrics. Where no agent qualifies the value is NaN.

* polarization  ``|(1/N) sum_i v̂_i|`` in [0, 1] (Couzin et al. 2002, ``p_group``);
* milling       ``|(1/N) sum_i r̂_ic x v̂_i|`` in [0, 1], ``r̂_ic`` the unit vector from the
  centre of mass (Couzin et al. 2002, ``m_group``, "angular momentum");
* angular momentum (thesis §6.1) ``|(1/N) sum_i r_ic x v̂_i|`` in arena units (pixels for video;
  bounded by the largest radius, e.g. 2160/2 = 1080 px); ``individual=True`` gives
  ``(1/N) sum_i |r_ic x v̂_i|`` instead (rotation of each agent about the centre, whatever its
  sense);
* sparsity      mean distance to the centre of mass (Li et al. 2023), arena units;
* mean predator-prey distance, predator -> nearest-prey distance, arena units;
* escape alignment (Bartashevich et al. 2024): mean over prey of
  ``cos(heading_i, pos_i - pos_pred)``: +1 all swim straight away, -1 straight towards.

``largest_cluster`` gives the members of the largest connected cluster (links between agents
closer than a linking distance), used for the Couzin 2002 order parameters.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "polarization",
    "milling",
    "angular_momentum",
    "sparsity",
    "predator_prey_distance",
    "nearest_prey_distance",
    "escape_alignment",
    "largest_cluster",
    "swarm_metrics",
]


def _present(heading: torch.Tensor, present: torch.Tensor | None) -> torch.Tensor:
    if present is None:
        return torch.ones(heading.shape, dtype=torch.bool, device=heading.device)
    if present.shape != heading.shape:
        raise ValueError(
            f"present must have the shape of heading {tuple(heading.shape)}, got {tuple(present.shape)}"
        )
    return present.bool()


def _masked_mean(x: torch.Tensor, m: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Mean of ``x`` over ``dim`` where ``m``; NaN when nothing is selected."""
    mf = m.to(x.dtype)
    n = mf.sum(dim)
    s = (torch.where(m, x, torch.zeros_like(x))).sum(dim)
    return torch.where(n > 0, s / n.clamp_min(1), torch.full_like(s, math.nan))


def _unit(heading: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)


def _centre(pos: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Centre of mass ``[..., 2]`` of the selected agents."""
    return torch.stack([_masked_mean(pos[..., 0], m), _masked_mean(pos[..., 1], m)], dim=-1)


def _prey_mask(heading, present, n_predators: int) -> torch.Tensor:
    m = _present(heading, present).clone()
    if n_predators:
        m[..., :n_predators] = False
    return m


def polarization(
    heading: torch.Tensor, present: torch.Tensor | None = None, n_predators: int = 0
) -> torch.Tensor:
    """``|mean_i v̂_i|`` over present prey (predators excluded), ``[...]``."""
    m = _prey_mask(heading, present, n_predators)
    u = _unit(heading)
    mean = torch.stack([_masked_mean(u[..., 0], m), _masked_mean(u[..., 1], m)], dim=-1)
    return torch.linalg.vector_norm(mean, dim=-1)


def _cross_about_centre(pos, heading, m, unit_radius: bool):
    r = pos - _centre(pos, m)[..., None, :]
    if unit_radius:
        r = r / torch.linalg.vector_norm(r, dim=-1, keepdim=True).clamp_min(1e-12)
    u = _unit(heading)
    return r[..., 0] * u[..., 1] - r[..., 1] * u[..., 0]  # z of r x v̂, [..., A]


def milling(
    pos: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None = None,
    n_predators: int = 0,
) -> torch.Tensor:
    """Normalised milling order parameter ``|mean_i r̂_ic x v̂_i|`` in [0, 1], ``[...]``."""
    m = _prey_mask(heading, present, n_predators)
    return _masked_mean(_cross_about_centre(pos, heading, m, True), m).abs()


def angular_momentum(
    pos: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None = None,
    n_predators: int = 0,
    individual: bool = False,
) -> torch.Tensor:
    """Thesis §6.1 angular momentum in arena units: ``|mean_i r_ic x v̂_i|`` (``individual``:
    ``mean_i |r_ic x v̂_i|``), ``r_ic`` relative to the prey's centre of mass."""
    m = _prey_mask(heading, present, n_predators)
    c = _cross_about_centre(pos, heading, m, False)
    return _masked_mean(c.abs(), m) if individual else _masked_mean(c, m).abs()


def sparsity(
    pos: torch.Tensor, present: torch.Tensor | None = None, n_predators: int = 0
) -> torch.Tensor:
    """Degree of sparsity: mean distance of the prey to their centre of mass, ``[...]``."""
    m = _prey_mask(pos[..., 0], present, n_predators)
    r = torch.linalg.vector_norm(pos - _centre(pos, m)[..., None, :], dim=-1)
    return _masked_mean(r, m)


def _to_predator(pos, heading, present, n_predators):
    if n_predators != 1:
        raise ValueError(f"predator metrics need n_predators=1 (agent 0), got {n_predators}")
    m = _prey_mask(heading, present, 1)
    pred_ok = _present(heading, present)[..., 0]
    away = pos - pos[..., :1, :]  # prey - predator
    dist = torch.linalg.vector_norm(away, dim=-1)
    return away, dist, m & pred_ok[..., None]


def predator_prey_distance(
    pos: torch.Tensor, present: torch.Tensor | None = None, n_predators: int = 1
) -> torch.Tensor:
    """Mean distance of the present prey to the predator (agent 0), ``[...]``."""
    _, dist, m = _to_predator(pos, pos[..., 0], present, n_predators)
    return _masked_mean(dist, m)


def nearest_prey_distance(
    pos: torch.Tensor, present: torch.Tensor | None = None, n_predators: int = 1
) -> torch.Tensor:
    """Distance from the predator to its nearest present prey, ``[...]``."""
    _, dist, m = _to_predator(pos, pos[..., 0], present, n_predators)
    out = torch.where(m, dist, torch.full_like(dist, math.inf)).amin(-1)
    return torch.where(torch.isinf(out), torch.full_like(out, math.nan), out)


def escape_alignment(
    pos: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None = None,
    n_predators: int = 1,
) -> torch.Tensor:
    """Mean over prey of ``cos`` between the prey heading and the direction away from the
    predator (Bartashevich et al. 2024): +1 away, -1 towards, ``[...]``."""
    away, dist, m = _to_predator(pos, heading, present, n_predators)
    cos = (away * _unit(heading)).sum(-1) / dist.clamp_min(1e-12)
    return _masked_mean(cos, m & (dist > 0))


def largest_cluster(
    pos: torch.Tensor, link_distance: float, present: torch.Tensor | None = None
) -> torch.Tensor:
    """Members ``[..., A]`` bool of the largest connected cluster (agents linked when closer
    than ``link_distance``; ties go to the cluster holding the lowest agent index).

    Reachability by repeated squaring of the adjacency matrix: ``ceil(log2 A)`` batched
    boolean matmuls, no loop over agents."""
    present = _present(pos[..., 0], present)
    n = pos.shape[-2]
    d = torch.cdist(pos, pos)
    adj = (d < link_distance) & present[..., :, None] & present[..., None, :]
    reach = adj | torch.eye(n, dtype=torch.bool, device=pos.device) & present[..., :, None]
    for _ in range(max(1, math.ceil(math.log2(max(n, 2))))):
        r = reach.to(pos.dtype)
        reach = (r @ r) > 0
    size = reach.sum(-1)  # component size of each agent (0 for absent ones)
    best = size.argmax(-1, keepdim=True)  # first agent of a largest component
    idx = best[..., None].expand(*best.shape, n)
    return torch.gather(reach, -2, idx)[..., 0, :] & present


def swarm_metrics(
    pos: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None = None,
    n_predators: int = 0,
) -> dict[str, torch.Tensor]:
    """Every metric of §6.1 (the predator ones only when ``n_predators == 1``), ``[...]`` each."""
    out = {
        "polarization": polarization(heading, present, n_predators),
        "milling": milling(pos, heading, present, n_predators),
        "angular_momentum": angular_momentum(pos, heading, present, n_predators),
        "sparsity": sparsity(pos, present, n_predators),
    }
    if n_predators:
        out["predator_prey_distance"] = predator_prey_distance(pos, present, n_predators)
        out["nearest_prey_distance"] = nearest_prey_distance(pos, present, n_predators)
        out["escape_alignment"] = escape_alignment(pos, heading, present, n_predators)
    return out


def swarm_means(
    pos: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None = None,
    n_predators: int = 0,
) -> dict[str, float]:
    """:func:`swarm_metrics` averaged over every leading axis (NaN-aware); metrics with no
    finite value are left out."""
    out = {}
    for k, v in swarm_metrics(pos, heading, present, n_predators).items():
        v = torch.nanmean(v.double())
        if torch.isfinite(v):
            out[k] = float(v)
    return out

