"""Encoder-free distance: fixed, interpretable transition features per focal agent (issue 11).

No trained network is involved, so the number is comparable across runs, encoders, trainers
and ablations. The features are computed from raw arena states ``pos [..., S, A, 2]``,
``heading [..., S, A]`` (radians), ``present [..., S, A]`` -- expert windows
(``ExpertDataset.pos/heading/present``) and rollouts alike. Agent 0 is the predator when
``n_predators == 1``. One sample per focal agent and transition ``t -> t+1`` (``t < S-1``);
distances are plain Euclidean (periodic or reflecting walls are not unwrapped; a reflecting
arena, the default, has no wrap-around). Bearings are relative to the focal heading:
``phi = atan2(d_y, d_x) - heading_t``, stored as ``(cos phi, sin phi)``.

* every role: ``speed = |p_{t+1} - p_t|`` (arena units per step) and
  ``turn = wrap(h_{t+1} - h_t)`` (rad per step);
* ``k`` nearest present same-role neighbours at ``t``, nearest first: ``nb{j}_dist``,
  ``nb{j}_cos``, ``nb{j}_sin`` (the lone predator has none);
* prey, with a predator present: ``pred_dist``, ``pred_cos``, ``pred_sin`` and the closing
  speed ``pred_closing = d_t - d_{t+1}`` (> 0 when prey and predator get closer);
* predator: the same four channels to its nearest present prey at ``t`` (``prey_*``; the
  closing speed follows that prey to ``t+1``);
* with ``headings=True`` (``evaluate.feature_headings``) every relation also carries the other
  agent's heading relative to the focal heading, ``(cos, sin)(h_other - h_focal)``:
  ``nb{j}_hcos``, ``nb{j}_hsin``, ``pred_hcos``, ``pred_hsin``, ``prey_hcos``, ``prey_hsin``.
  Without them the prey's cloud holds positions and bearings only and hardly sees alignment:
  while a run's long-horizon prey polarization went 0.68 -> 0.36 -> 0.59 (expert 0.65), its
  ratio to the band edge stayed at 1.01-1.09. With them it still hardly does (1.01-1.06 while
  another run went 0.67 -> 0.45 -> 0.63): they see the alignment of the k nearest neighbours,
  and a school that splits into aligned groups keeps that while its global polarization falls
  (results.md, session 9).

A sample needs the focal agent present at ``t`` and ``t+1``, ``k`` present same-role
neighbours and, where the role has them, a present partner (predator / prey) at both steps;
other samples are dropped, never zero-filled.

:class:`Standardiser` holds per-feature mean and std fitted on the expert TRAIN split
(a std below ``1e-8``, e.g. the constant speed of an arena agent away from walls, is replaced
by 1 so that feature is only centred). :func:`feature_distance` gives the debiased Sinkhorn
divergence (geomloss ``SamplesLoss("sinkhorn", backend="tensorized")``, ``p=2``,
``blur=0.05``) and the energy distance (geomloss ``"energy"``) between equal-size random
subsamples of the standardised point clouds; :func:`feature_band` the expert-vs-expert band
(disjoint random batches of VALIDATION windows of the same batch size, ``n_repeats`` times,
:func:`ppgail.metrics.distribution.mc_baseline`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import torch

from ppgail.metrics.distribution import Baseline, mc_baseline, sinkhorn

DISTANCES = ("feat_sinkhorn", "feat_energy")


def feature_names(role: str, n_predators: int, k: int, headings: bool = False) -> tuple[str, ...]:
    """Channel names of :func:`transition_features` for ``role``."""
    names = ["speed", "turn"]
    for j in range(k if role == "prey" else 0):
        names += [f"nb{j}_dist", f"nb{j}_cos", f"nb{j}_sin"]
        names += [f"nb{j}_hcos", f"nb{j}_hsin"] if headings else []
    if role == "prey" and n_predators:
        names += ["pred_dist", "pred_cos", "pred_sin", "pred_closing"]
        names += ["pred_hcos", "pred_hsin"] if headings else []
    if role == "predator":
        names += ["prey_dist", "prey_cos", "prey_sin", "prey_closing"]
        names += ["prey_hcos", "prey_hsin"] if headings else []
    return tuple(names)


def _flat(pos, heading, present):
    if pos.dim() < 3 or pos.shape[-1] != 2:
        raise ValueError(f"pos must be [..., S, A, 2], got {tuple(pos.shape)}")
    if heading.shape != pos.shape[:-1]:
        raise ValueError(f"heading must be {tuple(pos.shape[:-1])}, got {tuple(heading.shape)}")
    if present is None:
        present = torch.ones(heading.shape, dtype=torch.bool, device=pos.device)
    if present.shape != heading.shape:
        raise ValueError(f"present must be {tuple(heading.shape)}, got {tuple(present.shape)}")
    s, a = pos.shape[-3], pos.shape[-2]
    return (pos.reshape(-1, s, a, 2).double(), heading.reshape(-1, s, a).double(),
            present.reshape(-1, s, a).bool())


def _bearing(d: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(cos, sin)`` of the angle of vectors ``d [..., 2]`` relative to headings ``h [...]``."""
    phi = torch.atan2(d[..., 1], d[..., 0]) - h
    return torch.cos(phi), torch.sin(phi)


def transition_features(
    pos: torch.Tensor,
    heading: torch.Tensor,
    present: torch.Tensor | None,
    n_predators: int,
    k: int = 3,
    headings: bool = False,
) -> dict[str, torch.Tensor]:
    """``{role: features [M, F]}`` (float64; channel order :func:`feature_names`) of every
    valid (world, transition, focal agent) sample of the states (module docstring)."""
    if n_predators not in (0, 1):
        raise ValueError(f"transition features support 0 or 1 predator, got {n_predators}")
    if k < 0:
        raise ValueError(f"k (nearest same-role neighbours) must be >= 0, got {k}")
    p, h, m = _flat(pos, heading, present)
    if p.shape[1] < 2:
        raise ValueError(f"transition features need >= 2 steps, got {p.shape[1]}")
    p0, p1, h0, h1 = p[:, :-1], p[:, 1:], h[:, :-1], h[:, 1:]
    m0, m1 = m[:, :-1], m[:, 1:]
    both = m0 & m1  # [B, S-1, A]
    speed = torch.linalg.vector_norm(p1 - p0, dim=-1)
    turn = torch.remainder(h1 - h0 + math.pi, 2 * math.pi) - math.pi
    own = [speed, turn]
    n_agents = p.shape[2]
    out = {}
    prey = torch.arange(n_agents, device=p.device) >= n_predators
    if prey.any():
        d = p0[..., None, :, :] - p0[..., :, None, :]  # [B, S-1, focal, other, 2]: other - focal
        dist = torch.linalg.vector_norm(d, dim=-1)
        cand = m0[..., None, :] & prey[None, None, None, :] & ~torch.eye(
            n_agents, dtype=torch.bool, device=p.device)
        dist_c = torch.where(cand, dist, torch.full_like(dist, math.inf))
        ok = both & prey
        chans = list(own)
        if k:
            kk = min(k, n_agents)
            nd, ni = dist_c.topk(kk, dim=-1, largest=False)
            ok = ok & torch.isfinite(nd).all(-1) if kk == k else ok & False
            dv = torch.gather(d, -2, ni[..., None].expand(*ni.shape, 2))
            c, s_ = _bearing(dv, h0[..., None])
            rel = torch.gather(h0[..., None, :].expand(*ni.shape[:-1], n_agents), -1, ni) - h0[..., None]
            for j in range(kk):
                chans += [nd[..., j], c[..., j], s_[..., j]]
                chans += [torch.cos(rel[..., j]), torch.sin(rel[..., j])] if headings else []
        if n_predators:
            dp = p0[..., :1, :] - p0  # predator - focal
            c, s_ = _bearing(dp, h0)
            d0 = torch.linalg.vector_norm(dp, dim=-1)
            d1 = torch.linalg.vector_norm(p1[..., :1, :] - p1, dim=-1)
            chans += [d0, c, s_, d0 - d1]
            if headings:
                rel = h0[..., :1] - h0
                chans += [torch.cos(rel), torch.sin(rel)]
            ok = ok & both[..., :1]
        x = torch.stack(chans, -1)  # [B, S-1, A, F]
        out["prey"] = x[ok]
    if n_predators:
        d = p0 - p0[..., :1, :]  # prey - predator, [B, S-1, A, 2]
        dist = torch.linalg.vector_norm(d, dim=-1)
        valid = m0 & prey
        j = torch.where(valid, dist, torch.full_like(dist, math.inf)).argmin(-1)  # [B, S-1]
        idx = j[..., None]
        d0 = torch.gather(dist, -1, idx)[..., 0]
        dv = torch.gather(d, -2, idx[..., None].expand(*idx.shape, 2))[..., 0, :]
        c, s_ = _bearing(dv, h0[..., 0])
        d1 = torch.linalg.vector_norm(torch.gather(
            p1, -2, idx[..., None].expand(*idx.shape, 2))[..., 0, :] - p1[..., 0, :], dim=-1)
        partner = valid.any(-1) & torch.gather(m1, -1, idx)[..., 0]
        chans = [speed[..., 0], turn[..., 0], d0, c, s_, d0 - d1]
        if headings:
            rel = torch.gather(h0, -1, idx)[..., 0] - h0[..., 0]
            chans += [torch.cos(rel), torch.sin(rel)]
        x = torch.stack(chans, -1)
        out["predator"] = x[both[..., 0] & partner]
    return out


@dataclass
class Standardiser:
    """Per-role feature mean/std (fitted on the expert train split) and the feature settings."""

    n_predators: int
    k: int
    headings: bool = False
    mean: dict[str, torch.Tensor] = field(default_factory=dict)
    std: dict[str, torch.Tensor] = field(default_factory=dict)

    @classmethod
    def fit(cls, pos, heading, present, n_predators: int, k: int = 3,
            headings: bool = False) -> Standardiser:
        """Statistics of the transition features of ``pos/heading/present`` (the expert train
        windows); a role without a sample raises (nothing to standardise with)."""
        feats = transition_features(pos, heading, present, n_predators, k, headings)
        st = cls(int(n_predators), int(k), bool(headings))
        for role, x in feats.items():
            if x.shape[0] < 2:
                raise ValueError(
                    f"the expert train split gives {x.shape[0]} {role} transition samples "
                    f"(need >= 2 to fit the standardiser; k={k} neighbours required)")
            sd = x.std(0)
            st.mean[role] = x.mean(0)
            st.std[role] = torch.where(sd < 1e-8, torch.ones_like(sd), sd)
        return st

    def transform(self, role: str, x: torch.Tensor) -> torch.Tensor:
        if role not in self.mean:
            raise KeyError(f"the standardiser has no statistics for role {role!r} "
                           f"(has {sorted(self.mean)})")
        return (x - self.mean[role].to(x)) / self.std[role].to(x)

    def features(self, states: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Standardised features ``{role: [M, F]}`` of ``{"pos", "heading", "present"}``."""
        raw = transition_features(states["pos"], states["heading"], states.get("present"),
                                  self.n_predators, self.k, self.headings)
        return {r: self.transform(r, x) for r, x in raw.items() if r in self.mean}

    def to_dict(self) -> dict:
        return {"n_predators": self.n_predators, "k": self.k, "headings": self.headings,
                "names": {r: list(feature_names(r, self.n_predators, self.k, self.headings))
                          for r in self.mean},
                "mean": {r: v.tolist() for r, v in self.mean.items()},
                "std": {r: v.tolist() for r, v in self.std.items()}}

    @classmethod
    def from_dict(cls, d: Mapping) -> Standardiser:
        st = cls(int(d["n_predators"]), int(d["k"]), bool(d.get("headings", False)))
        for r in d["mean"]:
            want = len(feature_names(r, st.n_predators, st.k, st.headings))
            if len(d["mean"][r]) != want or len(d["std"][r]) != want:
                raise ValueError(f"standardiser entry {r!r} has {len(d['mean'][r])} features, "
                                 f"expected {want} for k={st.k}, headings={st.headings}")
            st.mean[r] = torch.tensor(d["mean"][r], dtype=torch.float64)
            st.std[r] = torch.tensor(d["std"][r], dtype=torch.float64)
        return st


def fit_standardiser(ds, k: int = 3, headings: bool = False) -> Standardiser:
    """:meth:`Standardiser.fit` on the TRAIN split windows of an ``ExpertDataset``."""
    idx = ds.split.get("train")
    if idx is None or idx.numel() == 0:
        raise ValueError("the expert dataset has no train split to fit the standardiser on")
    idx = idx.to(ds.pos.device)
    return Standardiser.fit(ds.pos[idx], ds.heading[idx], ds.present[idx],
                            int(ds.n_predators), k, headings)


_ENERGY: dict = {}


def energy_distance(x: torch.Tensor, y: torch.Tensor) -> float:
    """Energy distance (geomloss ``SamplesLoss("energy")``, tensorized) of ``x [n, d]``, ``y [m, d]``."""
    from geomloss import SamplesLoss

    if "e" not in _ENERGY:
        _ENERGY["e"] = SamplesLoss("energy", backend="tensorized")
    with torch.no_grad():
        return float(_ENERGY["e"](x.float().contiguous(), y.float().contiguous()))


def _subsample(x: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
    if x.shape[0] <= n:
        return x
    dev = generator.device if generator is not None else torch.device("cpu")
    pick = torch.randperm(x.shape[0], generator=generator, device=dev)[:n]
    return x[pick.to(x.device)]


def distances(x: torch.Tensor, y: torch.Tensor, generator: torch.Generator | None = None,
              max_points: int = 2000, blur: float = 0.05) -> dict[str, float]:
    """``{"feat_sinkhorn", "feat_energy"}`` between standardised clouds ``x`` and ``y``, both
    subsampled to ``min(len(x), len(y), max_points)`` points (equal sizes, so the numbers of
    different sources are comparable)."""
    n = min(x.shape[0], y.shape[0], int(max_points))
    if n < 2:
        raise ValueError(f"feature distance needs >= 2 samples per side, got {x.shape[0]} "
                         f"and {y.shape[0]}")
    xs, ys = _subsample(x, n, generator), _subsample(y, n, generator)
    return {"feat_sinkhorn": sinkhorn(xs, ys, blur=blur), "feat_energy": energy_distance(xs, ys)}


def feature_distance(
    role: str,
    expert_states: Mapping[str, torch.Tensor],
    policy_states: Mapping[str, torch.Tensor],
    standardiser: Standardiser,
    generator: torch.Generator | None = None,
    max_points: int = 2000,
) -> dict[str, float]:
    """Encoder-free distance of one role: ``{"feat_sinkhorn": float, "feat_energy": float}``
    between the standardised transition features of expert and policy states (each a dict
    ``pos [..., S, A, 2]``, ``heading``, ``present``)."""
    fx = standardiser.features(expert_states)
    fy = standardiser.features(policy_states)
    if role not in fx or role not in fy:
        raise KeyError(f"no {role} transition features (expert has {sorted(fx)}, "
                       f"policy has {sorted(fy)})")
    return distances(fx[role], fy[role], generator, max_points)


def feature_band(
    ds,
    standardiser: Standardiser,
    batch: int,
    n_repeats: int = 10,
    generator: torch.Generator | None = None,
    split: str = "val",
    max_points: int = 2000,
) -> dict[str, dict[str, Baseline]]:
    """Expert band ``{role: {"feat_sinkhorn"|"feat_energy": Baseline}}``: the distances between
    two disjoint random batches of ``batch`` windows of ``split``, ``n_repeats`` times."""
    idx = ds.split.get(split)
    if idx is None or idx.numel() == 0:
        raise ValueError(f"the expert dataset has no {split!r} windows for the feature band")
    idx = idx.to(ds.pos.device)
    if 2 * int(batch) > idx.numel():
        raise ValueError(
            f"the feature band needs two disjoint batches of {batch} {split!r} windows, but the "
            f"{split!r} split has only {idx.numel()}; lower the batch (train.eval_batch) or "
            "generate more expert data")

    def state(i):
        w = idx[i.to(idx.device)]
        return {"pos": ds.pos[w], "heading": ds.heading[w], "present": ds.present[w]}

    roles = sorted(standardiser.mean)

    def metric(a, b):
        fa, fb = standardiser.features(state(a)), standardiser.features(state(b))
        out = {}
        for r in roles:
            for name, v in distances(fa[r], fb[r], generator, max_points).items():
                out[f"{r}/{name}"] = v
        return out

    flat = mc_baseline(metric, int(idx.numel()), int(batch), int(n_repeats), generator)
    return {r: {n: flat[f"{r}/{n}"] for n in DISTANCES} for r in roles}
