"""Pieces shared by the gradient-based GAIL trainers (:mod:`ppgail.train.ppo`,
:mod:`ppgail.train.bptt`): the stochastic decision of every agent from the policies'
pre-sigmoid Gaussians (thesis eq. 6-7, :meth:`ModularPolicy.distribution`), the per-role
window buffers in the expert layout, and the typed non-finite guard.

Interfaces the GAIL core provides (explicit inputs, nothing read from globals):

* ``reward_fn(windows: {role: Windows}) -> {role: (reward [B, T-1, A_r], valid [B, T-1, A_r])}``:
  per-agent, per-transition reward (the critic score of the agent's own transition
  embedding, higher = more expert-like). PPO calls it under ``torch.no_grad``; BPTT calls it
  with autograd on, so it must not detach (critic and encoder frozen, gradients reach the
  windows' features).
* ``init_fn(n: int, generator) -> ArenaState [n, A]``: start states (e.g. frame 0 of expert
  windows, :func:`ppgail.sim.rollout.initial_state` of a (stratified) sample).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch

from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.rollout import Windows, roles_of

RewardFn = Callable[[dict[str, Windows]], dict[str, tuple[torch.Tensor, torch.Tensor]]]
InitFn = Callable[[int, torch.Generator], ArenaState]


class NonFiniteError(FloatingPointError):
    """A NaN/inf in a loss, reward or gradient: names the quantity and the iteration.
    (Same base class as ``ppgail.train.gail.NonFiniteError``, so one ``except
    FloatingPointError`` keeps the last good checkpoint for every trainer.)"""

    def __init__(self, quantity: str, iteration: int):
        self.quantity, self.iteration = quantity, int(iteration)
        super().__init__(f"non-finite {quantity} at iteration {iteration}")


def check_finite(quantity: str, value: torch.Tensor, iteration: int) -> None:
    if not bool(torch.isfinite(torch.as_tensor(value)).all()):
        raise NonFiniteError(quantity, iteration)


def clip_checked(params: Iterable[torch.nn.Parameter], max_norm: float, quantity: str,
                 iteration: int) -> float:
    """Clip the gradient norm to ``max_norm`` (``<= 0``: no clipping) and raise
    :class:`NonFiniteError` when the total norm is not finite. Returns the pre-clip norm."""
    params = [p for p in params if p.grad is not None]
    if not params:
        return 0.0
    if max_norm and max_norm > 0:
        norm = torch.nn.utils.clip_grad_norm_(params, float(max_norm))
    else:
        norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in params]))
    check_finite(f"{quantity} gradient norm", norm, iteration)
    return float(norm)


def role_slices(arena: Arena) -> dict[str, slice]:
    """Agent columns of each role (agent 0 is the predator when there is one)."""
    if arena.n_predators:
        return {"predator": slice(0, 1), "prey": slice(1, arena.n_agents)}
    return {"prey": slice(0, arena.n_agents)}


def decide(arena: Arena, obs: dict, policies: dict, eps: dict[str, torch.Tensor] | None = None,
           generator: torch.Generator | None = None, deterministic: bool = False):
    """Pre-squash actions of every role from ``obs`` (``arena.observe``): returns
    ``(action [..., A] in [0, 1], {role: (a, loc, scale)})`` (each role's ``policy.squash``)
    with ``a = loc + scale * eps`` (reparameterised; ``eps`` drawn from ``generator`` unless
    given, 0 when deterministic)."""
    parts, acts = {}, []
    for role in roles_of(arena.n_predators):
        f = obs[role]
        loc, scale = policies[role].distribution(f.x, f.mask)
        if deterministic:
            a = loc
        else:
            e = eps[role] if eps is not None else torch.randn(
                loc.shape, generator=generator, device=loc.device, dtype=loc.dtype)
            a = loc + scale * e
        parts[role] = (a, loc, scale)
        acts.append(policies[role].squash_action(a))
    return torch.cat(acts, dim=-1), parts


class FrameBuffer:
    """Per-role observations of consecutive frames, stacked into :class:`Windows`
    ``x [W, T, A_r, N_r, F]`` (the expert layout the encoders and critics consume)."""

    def __init__(self, roles: Iterable[str]):
        self.frames = {r: ([], [], []) for r in roles}

    def add(self, obs: dict) -> None:
        for r, (x, m, am) in self.frames.items():
            x.append(obs[r].x)
            m.append(obs[r].mask)
            am.append(obs[r].agent_mask)

    def __len__(self) -> int:
        return len(next(iter(self.frames.values()))[0])

    def windows(self) -> dict[str, Windows]:
        return {r: Windows(*(torch.stack(v, dim=1) for v in vals))
                for r, vals in self.frames.items()}


def cut_windows(w: Windows, length: int, stride: int = 1) -> Windows:
    """Cut ``[B, S, ...]`` rollout frames into ``[B * n, length, ...]`` windows starting every
    ``stride`` frames (the expert's layout, for the critic updates and metrics)."""
    s = w.x.shape[1]
    if s < length:
        raise ValueError(f"rollout of {s} frames is shorter than windows.length={length}")
    starts = torch.arange(0, s - length + 1, int(stride), device=w.x.device)
    offs = starts[:, None] + torch.arange(int(length), device=w.x.device)
    return Windows(*(t[:, offs].flatten(0, 1) for t in (w.x, w.mask, w.agent_mask)))


def detached(win: dict[str, Windows]) -> dict[str, Windows]:
    return {r: Windows(w.x.detach(), w.mask, w.agent_mask) for r, w in win.items()}


def generator_state(g: torch.Generator) -> torch.Tensor:
    return g.get_state().clone()


def set_generator_state(g: torch.Generator, state: torch.Tensor) -> None:
    g.set_state(state.to(torch.uint8).cpu())  # CPU and CUDA generators both take a CPU byte tensor


def trained_roles(names, roles: tuple[str, ...]) -> tuple[str, ...]:
    """``trainer.roles`` resolved against the expert's ``roles``: every role when ``names`` is
    None, else those names in role order. An unknown or empty list is refused naming
    ``trainer.roles`` and the roles there are."""
    if names is None:
        return tuple(roles)
    names = [str(n) for n in names]
    bad = [n for n in names if n not in roles]
    if bad or not names:
        raise ValueError(f"trainer.roles={names}: each must be one of this expert's roles {list(roles)}"
                         + (f" (unknown: {bad})" if bad else " and the list must not be empty"))
    return tuple(r for r in roles if r in names)


def optim_state(iteration: int, opts: dict, g: torch.Generator, **extra) -> dict:
    """Resume state of a gradient trainer: iteration, per-role optimisers, generator, and
    ``extra`` ``{name: {role: module}}`` (e.g. PPO's value nets); the policies are the caller's."""
    out = {"iteration": int(iteration), "opts": {r: o.state_dict() for r, o in opts.items()},
           "generator": generator_state(g)}
    out.update({k: {r: m.state_dict() for r, m in d.items()} for k, d in extra.items()})
    return out


def load_optim_state(s: dict, roles, opts: dict, g: torch.Generator, name: str, **extra) -> int:
    """Restore :func:`optim_state` into ``opts``/``g``/``extra``; a state of other roles is
    refused naming both. Returns the iteration."""
    if set(s["opts"]) != set(roles):
        raise ValueError(f"{name} state has roles {sorted(s['opts'])}, this run {list(roles)}")
    for r in roles:
        opts[r].load_state_dict(s["opts"][r])
        for k, d in extra.items():
            d[r].load_state_dict(s[k][r])
    set_generator_state(g, s["generator"])
    return int(s["iteration"])
