"""Inter-group (predator-prey) metrics, vectorised over worlds and steps (issue 11, item 4).

Inputs are raw states ``pos [..., S, A, 2]``, ``heading [..., S, A]`` (radians) and
``present [..., S, A]``; agent 0 is the predator, agents 1.. the prey. Distances are plain
Euclidean (no wrap-around). Per step ``t`` with ``j*`` the nearest present prey of the
predator and ``d_i = |p_i - p_0|``:

* pursuit alignment ``cos(h_0, p_{j*} - p_0)`` in [-1, 1] (+1 heading straight at the
  nearest prey; the thesis' follow-up: Couzin expert 0.85, its GAIL predator 0.02);
* escape alignment of *threatened* prey ``mean_{i: d_i < radius} cos(h_i, p_i - p_0)`` and
  the number of such prey; NaN with a count of 0 where no prey is threatened (never 0);
* contact ``d_{j*} < contact_distance`` (bool); contact rate = fraction of steps in contact;
  time to first contact = the first step ``t`` in contact (0 = already at the start), NaN
  where a world never makes contact (the summary also gives the fraction that do);
* predator-to-nearest-prey distance ``d_{j*}``; predator turn rate
  ``|wrap(h_0(t+1) - h_0(t))|`` (deg per step, ``S-1`` values); prey nearest-neighbour distance
  ``min_{j != i} |p_i - p_j|`` averaged over present prey (and as a distribution over prey).

Undefined values (predator absent, no prey present) are NaN. :func:`expert_radii` derives the
defaults of the threat radius and the contact distance from the expert's predator-nearest-prey
distance (quantiles ``threat_q`` = 0.5 and ``contact_q`` = 0.05 by default); a radius or contact
distance <= 0 raises naming the config field.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ppgail.sim.arena import check_positive

QUANTILES = (0.1, 0.5, 0.9)
SERIES = ("pursuit_alignment", "threatened_escape_alignment", "threatened_count",
          "nearest_prey_distance", "contact", "predator_turn_rate", "prey_nn_distance")


def _mask(pos, heading, present):
    if pos.shape[-1] != 2 or heading.shape != pos.shape[:-1]:
        raise ValueError(f"expected pos [..., A, 2] and heading [..., A], got "
                         f"{tuple(pos.shape)} and {tuple(heading.shape)}")
    if present is None:
        return torch.ones(heading.shape, dtype=torch.bool, device=pos.device)
    if present.shape != heading.shape:
        raise ValueError(f"present must be {tuple(heading.shape)}, got {tuple(present.shape)}")
    return present.bool()


def _nan(x: torch.Tensor) -> torch.Tensor:
    return torch.full_like(x, math.nan)


def _to_prey(pos, present):
    """Prey - predator vectors ``[..., A, 2]``, distances ``[..., A]``, valid prey ``[..., A]``."""
    if pos.shape[-2] < 2:
        raise ValueError(f"inter-group metrics need a predator (agent 0) and prey, got "
                         f"{pos.shape[-2]} agent(s)")
    away = pos - pos[..., :1, :]
    dist = torch.linalg.vector_norm(away, dim=-1)
    prey = present.clone()
    prey[..., 0] = False
    prey = prey & present[..., :1]
    return away, dist, prey


def nearest_prey(pos, present=None):
    """``(distance [...], index [...])`` of the predator's nearest present prey (NaN / 0 when
    none or the predator is absent)."""
    present = _mask(pos, pos[..., 0], present)
    _, dist, prey = _to_prey(pos, present)
    dd = torch.where(prey, dist, torch.full_like(dist, math.inf))
    d, j = dd.min(-1)
    return torch.where(torch.isfinite(d), d, _nan(d)), j


def pursuit_alignment(pos, heading, present=None) -> torch.Tensor:
    """``cos(h_0, bearing to the nearest prey)`` ``[...]`` (NaN without prey)."""
    present = _mask(pos, heading, present)
    d, j = nearest_prey(pos, present)
    away, _, _ = _to_prey(pos, present)
    v = torch.gather(away, -2, j[..., None, None].expand(*j.shape, 1, 2))[..., 0, :]
    cos = (v[..., 0] * torch.cos(heading[..., 0]) + v[..., 1] * torch.sin(heading[..., 0]))
    cos = cos / d.clamp_min(1e-12)
    return torch.where(torch.isfinite(d) & (d > 0), cos, _nan(cos))


def threatened_escape(pos, heading, present=None, radius: float = 1.0):
    """``(alignment [...], count [...])``: mean ``cos(h_i, p_i - p_0)`` over prey within
    ``radius`` of the predator, and their number (alignment NaN where the count is 0)."""
    radius = check_positive("evaluate.threat_radius", radius)
    present = _mask(pos, heading, present)
    away, dist, prey = _to_prey(pos, present)
    thr = prey & (dist < radius) & (dist > 0)
    cos = (away[..., 0] * torch.cos(heading) + away[..., 1] * torch.sin(heading))
    cos = cos / dist.clamp_min(1e-12)
    n = thr.sum(-1)
    s = torch.where(thr, cos, torch.zeros_like(cos)).sum(-1)
    val = torch.where(n > 0, s / n.clamp_min(1).to(s.dtype), _nan(s))
    return val, n


def contact(pos, present=None, contact_distance: float = 1.0) -> torch.Tensor:
    """Bool ``[...]``: a prey closer than ``contact_distance`` to the predator."""
    cd = check_positive("evaluate.contact_distance", contact_distance)
    d, _ = nearest_prey(pos, present)
    return torch.nan_to_num(d, nan=math.inf) < cd


def contact_rate(pos, present=None, contact_distance: float = 1.0) -> torch.Tensor:
    """Fraction of steps (axis ``-3`` of ``pos [..., S, A, 2]``) in contact, ``[...]``."""
    return contact(pos, present, contact_distance).double().mean(-1)


def time_to_first_contact(pos, present=None, contact_distance: float = 1.0) -> torch.Tensor:
    """First step in contact, ``[...]`` over the leading dims of ``pos [..., S, A, 2]``;
    NaN for a world that never makes contact."""
    c = contact(pos, present, contact_distance)
    s = c.shape[-1]
    steps = torch.arange(s, device=c.device, dtype=torch.float64)
    first = torch.where(c, steps, torch.full_like(steps, math.inf)).amin(-1)
    return torch.where(torch.isfinite(first), first, _nan(first))


def predator_turn_rate(heading, present=None) -> torch.Tensor:
    """``|wrap(h_0(t+1) - h_0(t))|`` in degrees per step, ``[..., S-1]`` (NaN where the
    predator is absent at either step)."""
    h = heading[..., 0].double()
    dh = torch.remainder(h[..., 1:] - h[..., :-1] + math.pi, 2 * math.pi) - math.pi
    out = torch.rad2deg(dh.abs())
    if present is not None:
        ok = present[..., 1:, 0].bool() & present[..., :-1, 0].bool()
        out = torch.where(ok, out, _nan(out))
    return out


def prey_nn_distances(pos, present=None, n_predators: int = 1) -> torch.Tensor:
    """Each prey's distance to its nearest other present prey ``[..., A]`` (NaN for
    predators, absent prey, or a prey alone)."""
    present = _mask(pos, pos[..., 0], present)
    a = pos.shape[-2]
    prey = present.clone()
    prey[..., :n_predators] = False
    d = torch.cdist(pos.double(), pos.double())
    ok = prey[..., None, :] & ~torch.eye(a, dtype=torch.bool, device=pos.device)
    nn = torch.where(ok, d, torch.full_like(d, math.inf)).amin(-1)
    return torch.where(prey & torch.isfinite(nn), nn, _nan(nn))


def prey_nn_distance(pos, present=None, n_predators: int = 1) -> torch.Tensor:
    """Mean over present prey of :func:`prey_nn_distances`, ``[...]``."""
    return torch.nanmean(prey_nn_distances(pos, present, n_predators), -1)


def intergroup_series(pos, heading, present=None, n_predators: int = 1, radius: float = 1.0,
                      contact_distance: float = 1.0) -> dict[str, np.ndarray]:
    """Per-step series ``{name: [E, S]}`` of ``pos [E, S, A, 2]`` (float64 numpy; the turn rate
    is padded with NaN at the last step). Prey-only (``n_predators == 0``): only
    ``prey_nn_distance``."""
    if pos.dim() != 4:
        raise ValueError(f"expected pos [E, S, A, 2], got {tuple(pos.shape)}")
    pos, heading = pos.double(), heading.double()
    present = _mask(pos, heading, present)
    out = {"prey_nn_distance": prey_nn_distance(pos, present, n_predators)}
    if n_predators:
        esc, n = threatened_escape(pos, heading, present, radius)
        turn = predator_turn_rate(heading, present)
        out.update({
            "pursuit_alignment": pursuit_alignment(pos, heading, present),
            "threatened_escape_alignment": esc,
            "threatened_count": n.double(),
            "nearest_prey_distance": nearest_prey(pos, present)[0],
            "contact": contact(pos, present, contact_distance).double(),
            "predator_turn_rate": torch.cat([turn, _nan(turn[..., :1])], -1),
        })
    return {k: v.detach().cpu().numpy() for k, v in out.items()}


def _quantiles(v: np.ndarray, name: str) -> dict[str, float]:
    v = v[np.isfinite(v)]
    return {f"{name}_q{int(q * 100):02d}": (float(np.quantile(v, q)) if v.size else math.nan)
            for q in QUANTILES}


def intergroup_summary(pos, heading, present=None, n_predators: int = 1, radius: float = 1.0,
                       contact_distance: float = 1.0) -> dict[str, float]:
    """Scalars of ``pos [E, S, A, 2]``: mean pursuit and threatened escape alignment (over
    steps where defined), mean threatened count, contact rate, time to first contact (mean
    over the worlds that make contact; ``contact_worlds`` = their fraction), quantiles
    (10/50/90 %) of the nearest-prey distance, the predator turn rate and the per-prey
    nearest-neighbour distance."""
    s = intergroup_series(pos, heading, present, n_predators, radius, contact_distance)

    def mean(v):
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else math.nan

    nn = prey_nn_distances(pos.double(), present, n_predators).cpu().numpy()
    out = {"prey_nn_distance_mean": mean(nn), **_quantiles(nn, "prey_nn_distance")}
    if n_predators:
        ttc = time_to_first_contact(pos, present, contact_distance).cpu().numpy()
        out.update({
            "pursuit_alignment_mean": mean(s["pursuit_alignment"]),
            "threatened_escape_alignment_mean": mean(s["threatened_escape_alignment"]),
            "threatened_count_mean": mean(s["threatened_count"]),
            "contact_rate": mean(s["contact"]),
            "time_to_first_contact_mean": mean(ttc),
            "contact_worlds": float(np.isfinite(ttc).mean()) if ttc.size else math.nan,
            "nearest_prey_distance_mean": mean(s["nearest_prey_distance"]),
            **_quantiles(s["nearest_prey_distance"], "nearest_prey_distance"),
            "predator_turn_rate_mean": mean(s["predator_turn_rate"]),
            **_quantiles(s["predator_turn_rate"], "predator_turn_rate"),
        })
    return out


def expert_radii(pos, present=None, threat_q: float = 0.5, contact_q: float = 0.05,
                 threat_radius=None, contact_distance=None) -> tuple[float, float]:
    """``(threat radius, contact distance)``: the given values (checked > 0), else the
    ``threat_q`` / ``contact_q`` quantiles of the expert's predator-nearest-prey distance."""
    d = None
    if threat_radius is None or contact_distance is None:
        d = nearest_prey(pos.double(), present)[0].cpu().numpy().ravel()
        d = d[np.isfinite(d) & (d > 0)]
        if not d.size:
            raise ValueError("cannot derive evaluate.threat_radius / evaluate.contact_distance: "
                             "the expert has no predator-prey distances; set them explicitly")
    r = (check_positive("evaluate.threat_radius", threat_radius) if threat_radius is not None
         else float(np.quantile(d, threat_q)))
    c = (check_positive("evaluate.contact_distance", contact_distance)
         if contact_distance is not None else float(np.quantile(d, contact_q)))
    return r, c


def configured_radii(cfg, ds) -> tuple[float, float]:
    """``(threat radius, contact distance)`` of the inter-group metrics: ``evaluate.*`` when
    set, else the Couzin expert's own ``threat_radius`` for the threat radius, else quantiles
    of the expert training split's predator-to-nearest-prey distance."""
    ev = cfg.evaluate
    if not int(ds.n_predators):
        return 1.0, 1.0
    threat = ev.get("threat_radius")
    if threat is None:
        threat = (cfg.expert.get("predator") or {}).get("threat_radius")
    tr = ds.split["train"].to(ds.pos.device)
    return expert_radii(ds.pos[tr], ds.present[tr], float(ev.threat_quantile),
                                   float(ev.contact_quantile), threat, ev.get("contact_distance"))
