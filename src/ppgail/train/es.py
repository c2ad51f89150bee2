"""Mirrored-sampling evolution strategy as ask/tell (thesis §4.1.3, eq. 9; Salimans et al. 2017).

One :class:`ESState` per optimised submodule (predator PIN, predator AN, prey PIN, prey AN).

* ``ask`` draws ``n`` Gaussian directions ``eps_i ~ N(0, I)`` and returns the ``2n`` mirrored
  candidates ``[theta + sigma*eps_1 .. theta + sigma*eps_n, theta - sigma*eps_1 .. theta - sigma*eps_n]``.
  The caller evaluates every candidate from the *same* initial states (the rollout module
  repeats each initial state over the whole population), so ``R_i^+`` and ``R_i^-`` differ
  only by the sign of the perturbation.
* ``tell`` turns the ``2n`` fitnesses into the eq. 9 step

      theta <- theta + lambda * 1/(2 sigma^2 n) * sum_i e_i (R_i^+ - R_i^-),   e_i = sigma * eps_i,

  i.e. ``lambda/(2 sigma n) * sum_i eps_i (R_i^+ - R_i^-)``. With ``rank_normalise`` the
  fitnesses are first replaced by their centred ranks in [-0.5, 0.5] (Salimans' fitness
  shaping) so the reward *differences* that enter eq. 9 are rank-normalised and bounded.
  An optional ``clip`` callable (the ``es_clip`` stabiliser) may rescale the raw step
  before it is applied; ``tell`` reports the applied step norm and the std of the raw
  reward differences ``R^+ - R^-`` (the thesis' "reward-difference std").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import torch


@dataclass
class ESState:
    """Search distribution of one submodule: mean ``theta [D]``, step size ``lr``, ``sigma``,
    and the directions of the pending ``ask`` (``eps [n, D]``, None when nothing is pending)."""

    theta: torch.Tensor
    lr: float
    sigma: float
    num_perturbations: int
    rank_normalise: bool = True
    eps: torch.Tensor | None = None

    def state_dict(self) -> dict:
        return {
            "theta": self.theta.detach().cpu(),
            "lr": float(self.lr),
            "sigma": float(self.sigma),
            "num_perturbations": int(self.num_perturbations),
            "rank_normalise": bool(self.rank_normalise),
            "eps": None if self.eps is None else self.eps.detach().cpu(),
        }

    @classmethod
    def from_state_dict(cls, d: dict, device: torch.device | str = "cpu") -> ESState:
        eps = d.get("eps")
        return cls(
            theta=d["theta"].to(device),
            lr=float(d["lr"]),
            sigma=float(d["sigma"]),
            num_perturbations=int(d["num_perturbations"]),
            rank_normalise=bool(d.get("rank_normalise", True)),
            eps=None if eps is None else eps.to(device),
        )


@dataclass
class ESInfo:
    """What one ``tell`` did: the applied step, its norm, the raw step norm (before clipping)
    and the std of the raw reward differences ``R^+ - R^-``."""

    step: torch.Tensor
    step_norm: float
    raw_step_norm: float
    reward_diff_std: float


def init_state(
    theta: torch.Tensor, lr: float, sigma: float, num_perturbations: int, rank_normalise: bool = True
) -> ESState:
    """A fresh search distribution centred on ``theta`` (a flat parameter vector)."""
    if theta.dim() != 1:
        raise ValueError(f"ES theta must be a flat vector [D], got shape {tuple(theta.shape)}")
    if num_perturbations < 1:
        raise ValueError(f"es.num_perturbations must be >= 1, got {num_perturbations}")
    if sigma <= 0:
        raise ValueError(f"ES sigma must be > 0, got {sigma}")
    return ESState(theta.detach().clone(), float(lr), float(sigma), int(num_perturbations), bool(rank_normalise))


def ask(state: ESState, generator: torch.Generator | None = None) -> tuple[ESState, torch.Tensor]:
    """Draw ``n`` directions; return the state (directions pending) and candidates ``[2n, D]``:
    rows ``i`` and ``i + n`` are the mirrored pair ``theta +/- sigma * eps_i``."""
    n, d = state.num_perturbations, state.theta.numel()
    eps = torch.randn(n, d, generator=generator, device=state.theta.device, dtype=state.theta.dtype)
    cand = torch.cat([state.theta + state.sigma * eps, state.theta - state.sigma * eps], dim=0)
    return replace(state, eps=eps), cand


def centred_ranks(x: torch.Tensor) -> torch.Tensor:
    """Centred ranks of ``x [M]`` in [-0.5, 0.5] (ties broken by position), as in Salimans et al."""
    m = x.numel()
    ranks = torch.empty_like(x)
    ranks[torch.argsort(x)] = torch.arange(m, device=x.device, dtype=x.dtype)
    return ranks / max(m - 1, 1) - 0.5


def tell(
    state: ESState,
    fitness: torch.Tensor,
    clip: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
) -> tuple[ESState, ESInfo]:
    """Apply eq. 9 with the fitnesses ``[2n]`` of the candidates returned by ``ask``.

    ``clip(step, theta) -> step`` (the ``es_clip`` stabiliser) rescales the raw step.
    A non-finite fitness raises ``FloatingPointError`` (the trainer stops the run)."""
    if state.eps is None:
        raise RuntimeError("ES tell() called without a pending ask()")
    n = state.num_perturbations
    fitness = fitness.reshape(-1).to(state.theta)
    if fitness.numel() != 2 * n:
        raise ValueError(f"ES tell() expects {2 * n} fitnesses (2 x num_perturbations), got {fitness.numel()}")
    if not torch.isfinite(fitness).all():
        raise FloatingPointError("non-finite ES fitness (NaN/inf reward)")
    raw_diff = fitness[:n] - fitness[n:]
    shaped = centred_ranks(fitness) if state.rank_normalise else fitness
    diff = shaped[:n] - shaped[n:]
    # eq. 9 with e_i = sigma * eps_i:  lr / (2 sigma^2 n) * sum_i sigma eps_i diff_i
    step = state.lr / (2.0 * state.sigma * n) * (diff @ state.eps)
    raw_norm = float(step.norm())
    if clip is not None:
        step = clip(step, state.theta)
    new = replace(state, theta=state.theta + step, eps=None)
    std = float(raw_diff.std(unbiased=False)) if n > 1 else 0.0
    return new, ESInfo(step=step, step_norm=float(step.norm()), raw_step_norm=raw_norm, reward_diff_std=std)


def decay(state: ESState, gamma: float) -> ESState:
    """Multiply ``lr`` and ``sigma`` by ``gamma`` (Algorithm 1 line 15, the ``param_decay`` stabiliser)."""
    return replace(state, lr=state.lr * gamma, sigma=state.sigma * gamma)


# --- the population block layout of one generation ------------------------------------------
@dataclass
class Population:
    """Layout of one generation's batched population (thesis §4.4): block ``b`` holds the
    ``2n`` mirrored candidates of submodule ``blocks[b] = (role, submodule)`` in rows
    ``2n*b .. 2n*(b+1)``; every other submodule of those rows keeps its current parameters, so
    one arena rollout evaluates every candidate of every submodule at once."""

    blocks: tuple[tuple[str, str], ...]
    n: int

    @property
    def size(self) -> int:
        return 2 * self.n * len(self.blocks)

    def rows(self, b: int) -> slice:
        return slice(2 * self.n * b, 2 * self.n * (b + 1))

    def members(self, role: str, device: torch.device | str = "cpu") -> torch.Tensor:
        """Rows whose candidates perturb one of ``role``'s submodules."""
        idx = [torch.arange(self.rows(b).start, self.rows(b).stop) for b, (r, _) in enumerate(self.blocks)
               if r == role]
        return torch.cat(idx).to(device) if idx else torch.zeros(0, dtype=torch.long, device=device)


def ask_population(
    states: dict[str, ESState],
    roles: tuple[str, ...],
    submodules: tuple[str, ...],
    generator: torch.Generator | None = None,
) -> tuple[dict[str, ESState], dict[str, tuple[torch.Tensor, ...]], Population]:
    """``ask`` for every ``states["<role>/<submodule>"]`` at once. Returns the states (with their
    directions pending), the population parameters ``{role: (flat [P, D_m] per submodule)}``
    in the :class:`Population` layout, and the layout."""
    n = {s.num_perturbations for s in states.values()}
    if len(n) != 1:
        raise ValueError(f"every submodule needs the same es.num_perturbations, got {sorted(n)}")
    pop = Population(tuple((r, m) for r in roles for m in submodules), n.pop())
    params = {r: [states[f"{r}/{m}"].theta.expand(pop.size, -1).clone() for m in submodules]
              for r in roles}
    states = dict(states)
    for b, (r, m) in enumerate(pop.blocks):
        key = f"{r}/{m}"
        states[key], cand = ask(states[key], generator)
        params[r][submodules.index(m)][pop.rows(b)] = cand
    return states, {r: tuple(v) for r, v in params.items()}, pop


def tell_population(
    states: dict[str, ESState],
    pop: Population,
    fitness: dict[str, torch.Tensor],
    clip: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    roles: tuple[str, ...] | None = None,
) -> tuple[dict[str, ESState], dict[str, ESInfo]]:
    """``tell`` every block of ``roles`` (default: all, in block order) the fitnesses of its
    rows, ``fitness = {role: [P]}``. Returns the new states and ``{"<role>/<submodule>": ESInfo}``."""
    states, infos = dict(states), {}
    for b, (r, m) in enumerate(pop.blocks):
        if roles is not None and r not in roles:
            continue
        key = f"{r}/{m}"
        states[key], infos[key] = tell(states[key], fitness[r][pop.rows(b)], clip=clip)
    return states, infos
