"""``trainer=bptt``: GAIL through differentiable rollouts of the arena (MGAIL-style, issue 12).

The arena's step (:func:`ppgail.sim.arena.advance`) and observation
(:func:`ppgail.data.features.scene_features`) are torch, so the critic's score of a
rollout is a differentiable function of the policy parameters:

* **Reparameterised turns.** Each agent's pre-squash action is ``a = loc + scale * eps``
  with ``eps ~ N(0, 1)`` from the trainer's generator (:meth:`ModularPolicy.distribution`,
  eq. 6-7 in either ``policy.noise`` mode), ``action = squash(a)``: the sigmoid of eq. 7, or
  with ``policy.squash=clip`` a clamp whose gradient is zero beyond a bound (a turn at the
  limit then passes no gradient to ``a``, as a wall passes none to the heading).
* **Differentiable reward.** ``reward_fn`` (frozen encoder + frozen critic, gradients
  flowing to their inputs) scores every agent's transition; role ``r`` maximises the mean
  score of its own valid transitions. Each role's loss is differentiated with respect to
  *its own* parameters only (``torch.autograd.grad``), so the predator is not trained on
  the prey's objective or vice versa, although the gradient of each flows through the
  other role's (fixed) reactions.
* **Truncated BPTT.** A rollout of ``trainer.horizon`` steps is cut into chunks of
  ``trainer.bptt_steps`` (10-30); after each chunk every role takes an Adam step and the
  state is detached. The chunk's first frame is the previous chunk's last, so every
  transition is scored exactly once.
* **Gradient clipping** to ``trainer.max_grad_norm``; a non-finite reward, loss or
  gradient norm raises :class:`~ppgail.train.gradcommon.NonFiniteError`.
* **BC loss** (optional): ``trainer.bc_weight * MSE`` between the deterministic policy
  action and the expert's on expert windows (:func:`expert_bc_fn`, the loss of
  :mod:`ppgail.train.bc`).

**Walls and gradients.** ``env.boundary=reflect`` (the thesis) is piecewise smooth: inside
the arena the step is smooth; at a wall the out-of-range coordinate is clamped (its
gradient is zero for that step: the position is pinned to the wall) and the heading is
mirrored (``pi - h`` or ``-h``, derivative -1, so heading gradients change sign). Which
branch is taken is not differentiated (the gradient ignores *when* the wall is hit), the
usual treatment of a piecewise map; such events are rare within a 10-30 step chunk.
``env.boundary=none`` is smooth. ``env.boundary=periodic`` wraps positions, and the
features use raw (not minimum-image) differences, so a neighbour crossing the seam makes
the observation and the reward jump by the arena size: the gradient through it is
meaningless. :class:`BPTTTrainer` refuses it with an error naming ``trainer=bptt`` and
``env.boundary=periodic`` (use ``env.boundary=reflect|none`` or ``trainer=ppo|es``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ppgail.config import role_weights
from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.rollout import roles_of
from ppgail.train.gradcommon import (
    FrameBuffer,
    InitFn,
    RewardFn,
    check_finite,
    clip_checked,
    decide,
    detached,
    load_optim_state,
    optim_state,
    trained_roles,
)

BCFn = Callable[[dict, torch.Generator], dict[str, torch.Tensor]]


@dataclass
class BPTTConfig:
    """``trainer.*`` of ``conf/trainer/bptt.yaml`` (see docs/trainers.md)."""

    worlds: int = 32
    horizon: int = 30
    bptt_steps: int = 10
    lr: float = 1e-3
    max_grad_norm: float = 1.0
    bc_weight: float | dict = 0.0   # one weight, or {predator: a, prey: b}
    roles: tuple[str, ...] | None = None   # roles this trainer updates (None: every role)

    @classmethod
    def from_cfg(cls, node) -> BPTTConfig:
        kw = {k: node[k] for k in cls.__dataclass_fields__ if node is not None and k in node}
        if kw.get("roles") is not None:
            kw["roles"] = tuple(str(r) for r in kw["roles"])
        c = cls(**kw)
        for k in ("worlds", "horizon", "bptt_steps"):
            if int(getattr(c, k)) < 1:
                raise ValueError(f"trainer.{k} must be >= 1, got {getattr(c, k)}")
        if not float(c.lr) >= 0:
            raise ValueError(f"trainer.lr must be >= 0, got {c.lr}")
        role_weights(c.bc_weight, ("predator", "prey"), "trainer.bc_weight")
        return c


def check_differentiable(arena: Arena) -> None:
    if arena.boundary == "periodic":
        raise ValueError(
            "trainer=bptt cannot differentiate env.boundary=periodic (the wrap makes the "
            "features jump by the arena size); use env.boundary=reflect or none, or "
            "trainer=ppo / trainer=es")


def expert_bc_fn(ds, batch: int, split: str = "train", share: dict | None = None,
                 radius: float = 8.0, dist_scale: float = 1.0, loss: str = "mse",
                 scales: dict | None = None) -> BCFn:
    """``fn(policies, generator) -> {role: loss}``: the BC loss of ``policies`` against the
    expert's actions on ``batch`` windows of ``split`` drawn with ``ds.sample`` (the loss of
    :mod:`ppgail.train.bc`, ``bc.loss``: the deterministic actions' mean squared error, or
    with ``loss="nll"`` the censored negative log-likelihood, with ``loss="tobit"`` the same at
    the fixed noise ``scales[role]``, :func:`ppgail.train.bc.frame_loss`; BC's training loss, so
    censored for ``policy.squash=clip``). Used by
    :class:`BPTTTrainer` and :class:`ppgail.train.ppo.PPOTrainer` for ``trainer.bc_weight``.
    ``share``: ``{role: s}`` of ``trainer.stratify.bc_share``; that role's error is the
    stratified mean over attack frames (predator within ``radius`` arena units,
    :func:`ppgail.train.stratify.window_attack_frames`) and the others."""
    from ppgail.models.critic import stratified_masked_mean
    from ppgail.train.bc import frame_loss, target_actions
    from ppgail.train.stratify import window_attack_frames

    share = dict(share or {})

    def batch_fn(policies: dict, generator: torch.Generator) -> dict[str, torch.Tensor]:
        idx = ds.sample(split, int(batch), generator)
        out = {}
        for r, pol in policies.items():
            t = ds.roles[r]
            x, m, am = t.x[idx], t.mask[idx], t.agent_mask[idx]
            target, valid = target_actions(x, m, am)
            err = frame_loss(pol, x[..., :-1], m, target, loss, censored=True,
                             scale=(scales or {}).get(r))
            if not valid.any():
                out[r] = err.sum() * 0.0
            elif r in share:
                att = window_attack_frames(x, m, r, int(ds.n_predators), radius, dist_scale)
                out[r] = stratified_masked_mean(err, valid, att, share[r])
            else:
                out[r] = err[valid].mean()
        return out

    return batch_fn


class BPTTTrainer:
    """Truncated-BPTT GAIL policy update for every role (module docstring).

    Args:
        arena: the batched arena (not ``boundary="periodic"``).
        policies: ``{role: ModularPolicy}`` (updated in place, Adam per role).
        reward_fn, init_fn: see :mod:`ppgail.train.gradcommon`; ``reward_fn`` must keep
            the autograd graph.
        cfg: the ``trainer`` node (:class:`BPTTConfig`).
        generator: draws the action noise and start states.
        bc_fn: optional ``fn(policies, generator) -> {role: loss}`` (:func:`expert_bc_fn`),
            weighted by ``trainer.bc_weight``.

    ``trainer.roles`` (default: every role) names the roles BPTT updates; the others act
    with their current policies (their reactions stay in the graph, their weights get no
    step) and are updated by the caller (the GAIL core's ES step).
    """

    def __init__(self, arena: Arena, policies: dict, reward_fn: RewardFn, init_fn: InitFn,
                 cfg, generator: torch.Generator, bc_fn: BCFn | None = None):
        check_differentiable(arena)
        self.arena, self.policies = arena, policies
        self.reward_fn, self.init_fn, self.g, self.bc_fn = reward_fn, init_fn, generator, bc_fn
        self.cfg = cfg if isinstance(cfg, BPTTConfig) else BPTTConfig.from_cfg(cfg)
        self.roles = roles_of(arena.n_predators)
        self.train_roles = trained_roles(self.cfg.roles, self.roles)
        self.frozen: set[str] = set()  # roles the caller stopped (train.long_eval.freeze_ratio)
        self.bc_w = role_weights(self.cfg.bc_weight, self.roles, "trainer.bc_weight")
        if any(self.bc_w[r] > 0 for r in self.train_roles) and bc_fn is None:
            raise ValueError("trainer.bc_weight > 0 needs expert windows: pass bc_fn "
                             "(ppgail.train.bptt.expert_bc_fn)")
        missing = [r for r in self.roles if r not in policies]
        if missing:
            raise ValueError(f"BPTTTrainer needs a policy for every role {self.roles}, missing {missing}")
        self.params = {r: [p for p in policies[r].parameters() if p.requires_grad] for r in self.train_roles}
        self.opts = {r: torch.optim.Adam(self.params[r], lr=float(self.cfg.lr)) for r in self.train_roles}
        self.iteration = 0
        self.last_windows: list = []  # detached {role: Windows [W, K+1, ...]} per chunk of the last step

    def _update(self, win: dict, stats: dict) -> None:
        it, c = self.iteration, self.cfg
        trained = [r for r in self.train_roles if r not in self.frozen]
        rewards = self.reward_fn({r: win[r] for r in trained})
        losses = {}
        bc = (self.bc_fn({r: self.policies[r] for r in trained}, self.g)
              if any(self.bc_w[r] > 0 for r in trained) else {})
        for r in trained:
            reward, valid = rewards[r]
            v = valid.to(reward.dtype)
            check_finite(f"{r} reward", reward.detach()[valid.bool()], it)
            j = (reward * v).sum() / v.sum().clamp_min(1.0)
            loss = -j + (self.bc_w[r] * bc[r] if self.bc_w[r] > 0 else 0.0)
            check_finite(f"{r} BPTT loss", loss.detach(), it)
            losses[r] = loss
            stats[f"bptt/{r}/reward"] = stats.get(f"bptt/{r}/reward", 0.0) + float(j.detach())
            if self.bc_w[r] > 0:
                stats[f"bptt/{r}/bc"] = stats.get(f"bptt/{r}/bc", 0.0) + float(bc[r].detach())
        grads = {}  # every role's gradient before any step: each graph holds both policies
        for k, r in enumerate(trained):
            if not losses[r].requires_grad:  # e.g. a reward that does not depend on the actions
                grads[r] = [None] * len(self.params[r])
            else:
                grads[r] = torch.autograd.grad(losses[r], self.params[r], allow_unused=True,
                                               retain_graph=k < len(trained) - 1)
        for r in trained:
            for p, gr in zip(self.params[r], grads[r], strict=True):
                p.grad = None if gr is None else gr.detach()
            n = clip_checked(self.params[r], float(c.max_grad_norm), f"{r} BPTT", it)
            stats[f"bptt/{r}/grad_norm"] = stats.get(f"bptt/{r}/grad_norm", 0.0) + n
            self.opts[r].step()
            self.opts[r].zero_grad(set_to_none=True)

    def step(self) -> dict[str, float]:
        """One iteration: ``worlds`` rollouts of ``horizon`` steps, an update every
        ``bptt_steps`` steps. Returns per-chunk means of rewards and gradient norms."""
        c, arena = self.cfg, self.arena
        with torch.no_grad():
            state = self.init_fn(int(c.worlds), self.g)
        obs = arena.observe(state)
        buf = FrameBuffer(self.roles)
        buf.add(obs)
        stats: dict[str, float] = {}
        chunks = 0
        self.last_windows = []
        for t in range(int(c.horizon)):
            action, _ = decide(arena, obs, self.policies, generator=self.g)
            state = arena.step(state, action)
            obs = arena.observe(state)
            buf.add(obs)
            if len(buf) - 1 == int(c.bptt_steps) or t == int(c.horizon) - 1:
                win = buf.windows()
                self.last_windows.append(detached(win))
                self._update(win, stats)
                chunks += 1
                state = ArenaState(state.pos.detach(), state.heading.detach(), state.present)
                obs = arena.observe(state)
                buf = FrameBuffer(self.roles)
                buf.add(obs)
        stats = {k: v / chunks for k, v in stats.items()}
        stats["bptt/agent_transitions"] = float(int(c.worlds) * int(c.horizon) * arena.n_agents)
        self.iteration += 1
        return stats

    def state_dict(self) -> dict:
        """Optimisers, generator state and iteration (policies are checkpointed by the caller)."""
        return optim_state(self.iteration, self.opts, self.g)

    def load_state_dict(self, s: dict) -> None:
        self.iteration = load_optim_state(s, self.train_roles, self.opts, self.g, "BPTT")
