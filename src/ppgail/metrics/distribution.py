"""Distribution metrics of thesis §4.6: MMD, Sinkhorn and the Monte-Carlo expert baseline.

* **MMD** (RBF kernel, unbiased U-statistic) "directly on sampled expert and policy batches":
  each sample is one focal agent's observed window, the state channels ``x[b, :, a]`` of a
  window flattened to ``[T * N * F]`` (missing neighbours are zero), one random present agent
  per sampled window (:func:`window_samples`). Bandwidth: a configured value, else the median
  heuristic (:func:`median_bandwidth`); the trainer fixes it once per run on an expert batch
  so the baseline and every evaluation use the same kernel.
* **Sinkhorn** (geomloss ``SamplesLoss("sinkhorn", backend="tensorized")``, debiased, so the
  divergence of a set with itself is 0) "on the encoder transition embeddings": the point
  clouds are the ``[z_t, dz_t]`` vectors ``[T-1, 2z]`` of the same sampled (window, agent)
  pairs (:func:`embedding_samples`).
* **Baseline**: both metrics between two *disjoint* random expert batches of the same size as
  the policy batch, repeated ``n_repeats`` times (Monte-Carlo); mean and std define the expert
  band. A policy is expert-like when its distance is within the band (``<= mean + 2 std``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch


def _sq_dists(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    d = (x * x).sum(-1)[:, None] + (y * y).sum(-1)[None, :] - 2.0 * x @ y.T
    return d.clamp_min_(0.0)


def median_bandwidth(x: torch.Tensor, y: torch.Tensor) -> float:
    """Median heuristic: the median pairwise Euclidean distance of the pooled samples."""
    z = torch.cat([x, y], 0)
    d = _sq_dists(z, z)
    iu = torch.triu_indices(z.shape[0], z.shape[0], 1, device=z.device)
    med = d[iu[0], iu[1]].median().sqrt()
    return float(med) if float(med) > 0 else 1.0


def mmd_rbf(x: torch.Tensor, y: torch.Tensor, bandwidth: float | None = None) -> float:
    """Unbiased MMD^2 with the RBF kernel ``k(a,b) = exp(-||a-b||^2 / (2 h^2))`` between samples
    ``x [n, d]`` and ``y [m, d]`` (``h`` = median heuristic when ``bandwidth`` is None)."""
    x, y = x.reshape(x.shape[0], -1).double(), y.reshape(y.shape[0], -1).double()
    n, m = x.shape[0], y.shape[0]
    if n < 2 or m < 2:
        raise ValueError(f"MMD needs at least 2 samples per set, got {n} and {m}")
    h = median_bandwidth(x, y) if bandwidth is None else float(bandwidth)
    g = 1.0 / (2.0 * h * h)
    kxx, kyy, kxy = (torch.exp(-g * _sq_dists(a, b)) for a, b in ((x, x), (y, y), (x, y)))
    sxx = (kxx.sum() - kxx.diagonal().sum()) / (n * (n - 1))
    syy = (kyy.sum() - kyy.diagonal().sum()) / (m * (m - 1))
    return float(sxx + syy - 2.0 * kxy.mean())


_SINKHORN: dict = {}


def sinkhorn(x: torch.Tensor, y: torch.Tensor, blur: float = 0.05, p: int = 2) -> float:
    """Debiased Sinkhorn divergence (geomloss, tensorized backend) between point clouds
    ``x [n, d]`` and ``y [m, d]`` with uniform weights."""
    from geomloss import SamplesLoss

    key = (blur, p)
    if key not in _SINKHORN:
        _SINKHORN[key] = SamplesLoss("sinkhorn", p=p, blur=blur, backend="tensorized", debias=True)
    x = x.reshape(-1, x.shape[-1]).float().contiguous()
    y = y.reshape(-1, y.shape[-1]).float().contiguous()
    with torch.no_grad():
        return float(_SINKHORN[key](x, y))


def pick_agents(agent_mask: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """One random agent index per window ``[B]`` among those present in every frame
    (``agent_mask [B, T, A]``); windows without one fall back to agent 0."""
    ok = agent_mask.all(1).float() + 1e-6  # [B, A]
    return torch.multinomial(ok.cpu(), 1, generator=generator).squeeze(1).to(agent_mask.device)


def window_samples(x: torch.Tensor, mask: torch.Tensor, agent: torch.Tensor) -> torch.Tensor:
    """MMD samples ``[B, T*N*F]``: the state windows ``x [B, T, A, N, F]`` of agent ``agent[b]``,
    missing neighbours (``mask`` False) zeroed."""
    b = torch.arange(x.shape[0], device=x.device)
    xs = x[b, :, agent] * mask[b, :, agent][..., None]  # [B, T, N, F]
    return xs.reshape(x.shape[0], -1)


def embedding_samples(h: torch.Tensor, agent: torch.Tensor) -> torch.Tensor:
    """Sinkhorn point cloud ``[B*(T-1), 2z]``: transition embeddings ``h [B, T-1, A, 2z]`` of
    agent ``agent[b]``."""
    b = torch.arange(h.shape[0], device=h.device)
    return h[b, :, agent].reshape(-1, h.shape[-1])


@dataclass
class Baseline:
    """Monte-Carlo expert-vs-expert band of one metric."""

    mean: float
    std: float
    values: list[float]

    @property
    def upper(self) -> float:
        """The band's upper edge ``mean + 2 std``."""
        return self.mean + 2.0 * self.std

    def within(self, value: float) -> bool:
        return value <= self.upper


def disjoint_batches(n_total: int, size: int, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Two disjoint random index sets of ``size`` from ``range(n_total)``."""
    if 2 * size > n_total:
        raise ValueError(
            f"the expert baseline needs two disjoint batches of {size} windows, but the expert dataset "
            f"has only {n_total}; lower train.eval_batch or generate more expert data"
        )
    perm = torch.randperm(n_total, generator=generator)
    return perm[:size], perm[size : 2 * size]


def mc_baseline(
    metric: Callable[[torch.Tensor, torch.Tensor], dict[str, float]],
    n_total: int,
    size: int,
    n_repeats: int,
    generator: torch.Generator | None = None,
) -> dict[str, Baseline]:
    """§4.6 baseline: ``metric(idx_a, idx_b) -> {name: value}`` on ``n_repeats`` pairs of
    disjoint random expert batches of ``size``; returns ``{name: Baseline(mean, std)}``."""
    if n_repeats < 2:
        raise ValueError(f"train.baseline_mc must be >= 2 to estimate a std, got {n_repeats}")
    values: dict[str, list[float]] = {}
    for _ in range(n_repeats):
        a, b = disjoint_batches(n_total, size, generator)
        for k, v in metric(a, b).items():
            values.setdefault(k, []).append(float(v))
    out = {}
    for k, vs in values.items():
        t = torch.tensor(vs, dtype=torch.float64)
        out[k] = Baseline(float(t.mean()), float(t.std(unbiased=True)), vs)
    return out
