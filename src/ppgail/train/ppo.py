"""``trainer=ppo``: GAIL with per-agent rewards and clipped PPO (issue 12).

One iteration (:meth:`PPOTrainer.step`):

1. **Collect.** ``trainer.worlds`` arena worlds start from ``init_fn`` and run for
   ``trainer.horizon`` steps. With ``trainer.world_steps`` (a multiple of the horizon) a
   world lives on across iterations and restarts from a fresh expert state after a lifetime
   drawn uniformly from ``horizon, 2 horizon, ..., world_steps`` steps, so the batch holds
   states up to ``world_steps`` steps deep, as the long-horizon judge does (200 steps),
   instead of only the first ``horizon`` steps after an expert state. A world only restarts
   between iterations, so every trajectory is still one truncated piece. Every agent
   samples its pre-squash turn ``a ~ N(loc, scale)`` from its role's policy
   (:meth:`ModularPolicy.distribution`, the exact law of eq. 6-7 in either ``policy.noise``
   mode) and acts with ``squash(a)`` (``policy.squash``: the sigmoid, or a clamp; the
   log-probabilities are those of ``a`` either way, as for an action clipped by the env).
   Parameters are shared within a role; every agent is its own trajectory.
2. **Reward.** ``reward_fn`` scores each agent's own transition ``t -> t+1`` (the critic
   score of its transition embedding): ``reward [W, H, A_r]``. There is no member-averaged
   fitness: the threatened prey keep their own signal.
3. **Advantage.** TorchRL's :class:`~torchrl.objectives.value.GAE` over the time axis of
   ``[W * A_r, H]`` trajectories, with a per-role value network (:class:`ValueNet`). The
   horizon end is a truncation (``done``, not ``terminated``), so GAE bootstraps from
   the value of the last frame.
4. **Update.** TorchRL's :class:`~torchrl.objectives.ClipPPOLoss` (clipped surrogate +
   value loss + entropy bonus) on shuffled minibatches of the valid transitions for
   ``trainer.epochs`` epochs, Adam per role (with ``trainer.max_transitions``, a fresh random
   subset of at most that many transitions per role and iteration, after GAE saw them all),
   gradient norm clipped to ``trainer.max_grad_norm``. With ``trainer.target_kl`` a role's
   epochs stop, before the Adam step, at the first minibatch whose approximate KL to the
   collecting policy (TorchRL's ``kl_approx``, ``mean(log pi_old - log pi)``) exceeds 1.5
   times the target (the early stop of Stable-Baselines3 and
   cleanrl's PPO; Schulman et al. 2017 §4 use the KL as an adaptive penalty instead).
   A non-finite reward, loss or gradient raises
   :class:`~ppgail.train.gradcommon.NonFiniteError` naming the quantity. With
   ``trainer.bc_weight > 0`` each minibatch loss adds that weight times the BC error on
   expert windows (:func:`ppgail.train.bptt.expert_bc_fn`). With ``trainer.anchor_kl > 0``
   it adds that weight times ``KL(pi(.|s) || pi_0(.|s))``, the analytic KL of the two
   Gaussians of the pre-sigmoid action, averaged over the minibatch's states, where ``pi_0``
   is the role's policy when the trainer was built (the BC policy with ``bc_pretrain``),
   frozen. The BC term anchors the mean action on expert states; the KL anchors the whole
   action law, noise included, on the states the policies visit (the KL-to-reference
   penalty of KL-regularised RL). Without it PPO narrows the prey's noise all run long
   (``ppo/<role>/action_scale``, docs/results.md session 16).

``torchrl`` is imported lazily (about 1.5 s), only when a :class:`PPOTrainer` is built.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from ppgail.config import per_role, per_role_ok, role_weights
from ppgail.models.mlp import MLP
from ppgail.models.policy import attention
from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.rollout import roles_of
from ppgail.train.gradcommon import (
    FrameBuffer,
    InitFn,
    RewardFn,
    check_finite,
    clip_checked,
    decide,
    load_optim_state,
    optim_state,
    trained_roles,
)


@dataclass
class PPOConfig:
    """``trainer.*`` of ``conf/trainer/ppo.yaml`` (see docs/trainers.md)."""

    worlds: int = 32
    horizon: int = 32
    epochs: int = 4
    minibatch: int | dict = 1024   # one size, or {predator: a, prey: b}
    clip: float = 0.2
    gamma: float = 0.99
    lmbda: float = 0.95
    lr: float | dict = 3e-4   # one rate, or {predator: a, prey: b}
    entropy_coef: float | dict = 0.0   # one coefficient, or {predator: a, prey: b}
    value_coef: float = 0.5
    value_hidden: tuple[int, ...] = (32, 32)
    max_grad_norm: float = 0.5
    normalize_advantage: bool = True
    bc_weight: float | dict = 0.0   # one weight, or {predator: a, prey: b}
    roles: tuple[str, ...] | None = None   # roles this trainer updates (None: every role)
    world_steps: int | None = None  # lifetime bound of a world across iterations (None: horizon)
    max_transitions: int | dict | None = None  # per role: random subset the PPO epochs use
    target_kl: float | dict | None = None  # per role: stop the epochs past 1.5 x this KL
    anchor_kl: float | dict = 0.0  # per role: weight of KL(pi || pi_start) on the minibatch's states

    @classmethod
    def from_cfg(cls, node) -> PPOConfig:
        kw = {}
        for k in cls.__dataclass_fields__:
            if node is not None and k in node:
                v = node[k]
                if k == "value_hidden":
                    v = tuple(int(h) for h in v)
                elif k == "roles" and v is not None:
                    v = tuple(str(r) for r in v)
                kw[k] = v
        c = cls(**kw)
        for k in ("worlds", "horizon", "epochs"):
            if int(getattr(c, k)) < 1:
                raise ValueError(f"trainer.{k} must be >= 1, got {getattr(c, k)}")
        if not per_role_ok(c.minibatch, lambda v: isinstance(v, int) and not isinstance(v, bool)
                           and v >= 1):
            raise ValueError(f"trainer.minibatch = {c.minibatch!r}: expected an integer >= 1, "
                             "or one per role ({predator: a, prey: b})")
        if not float(c.clip) >= 0:
            raise ValueError(f"trainer.clip must be >= 0, got {c.clip}")
        if not per_role_ok(c.lr, lambda v: isinstance(v, (int, float)) and v >= 0):
            raise ValueError(f"trainer.lr = {c.lr!r}: expected a number >= 0, or one per role "
                             "({predator: a, prey: b})")
        if not per_role_ok(c.entropy_coef, lambda v: isinstance(v, (int, float))
                           and not isinstance(v, bool) and v >= 0):
            raise ValueError(f"trainer.entropy_coef = {c.entropy_coef!r}: expected a number >= 0, "
                             "or one per role ({predator: a, prey: b})")
        for k in ("gamma", "lmbda"):
            if not 0.0 <= float(getattr(c, k)) <= 1.0:
                raise ValueError(f"trainer.{k} must be in [0, 1], got {getattr(c, k)}")
        if c.max_transitions is not None:
            if not per_role_ok(c.max_transitions,
                               lambda v: v is None or (isinstance(v, int) and v >= 1)):
                raise ValueError(f"trainer.max_transitions = {c.max_transitions!r}: expected an "
                                 "integer >= 1, one per role ({predator: a, prey: b}), or null")
        if c.target_kl is not None:
            if not per_role_ok(c.target_kl, lambda v: v is None or (
                    isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0)):
                raise ValueError(f"trainer.target_kl = {c.target_kl!r}: expected a number > 0, "
                                 "one per role ({predator: a, prey: b}), or null")
        if not per_role_ok(c.anchor_kl, lambda v: isinstance(v, (int, float))
                           and not isinstance(v, bool) and v >= 0):
            raise ValueError(f"trainer.anchor_kl = {c.anchor_kl!r}: expected a number >= 0, "
                             "or one per role ({predator: a, prey: b})")
        if len(c.value_hidden) < 1:
            raise ValueError("trainer.value_hidden needs at least one width")
        if c.world_steps is not None:
            c.world_steps = int(c.world_steps)
            if c.world_steps < c.horizon or c.world_steps % c.horizon:
                raise ValueError(f"trainer.world_steps must be a multiple of trainer.horizon="
                                 f"{c.horizon} (worlds restart between iterations), got "
                                 f"{c.world_steps}; null restarts every world every iteration")
        return c


class ValueNet(nn.Module):
    """State value of a focal agent from its neighbour rows ``x [..., N, F]``, ``mask [..., N]``:
    attention pooling of per-neighbour embeddings (as the policy's AN, §4.1.2) -> MLP ->
    ``[..., 1]``. Widths: ``hidden[0]`` for the embedding, ``hidden[1:]`` for the head."""

    def __init__(self, in_features: int, hidden: Sequence[int] = (32, 32)):
        super().__init__()
        hidden = tuple(int(h) for h in hidden)
        self.in_features, self.hidden = int(in_features), hidden
        self.attn = MLP(self.in_features, (hidden[0],), 1)
        self.embed = MLP(self.in_features, (hidden[0],), hidden[0])
        self.head = MLP(hidden[0], hidden[1:], 1)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = x.masked_fill(~mask[..., None], 0.0)
        w = attention(self.attn(x)[..., 0], mask)
        pooled = torch.matmul(w.unsqueeze(-2), self.embed(x)).squeeze(-2)
        return self.head(pooled)


class _Gaussian(nn.Module):
    """TensorDict adapter: ``(x, mask) -> (loc [..., 1], scale [..., 1])`` of a policy."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy
        self.last = None  # (loc, scale) of the last call, for the KL anchor (PPOTrainer._anchor_kl)

    def forward(self, x, mask):
        loc, scale = self.policy.distribution(x, mask)
        self.last = (loc[..., None], scale[..., None])
        return self.last


class PPOTrainer:
    """Clipped-PPO GAIL policy update for every role (module docstring).

    Args:
        arena: the batched arena (its device is the trainer's).
        policies: ``{role: ModularPolicy}`` (updated in place).
        reward_fn, init_fn: see :mod:`ppgail.train.gradcommon`.
        cfg: the ``trainer`` config node (:class:`PPOConfig`).
        generator: draws actions, start states and minibatch orders (on the arena's device).
        bc_fn: optional ``fn(policies, generator) -> {role: loss}`` for ``trainer.bc_weight``.

    ``trainer.roles`` (default: every role) names the roles PPO updates; the other roles
    still act in the rollouts with their current policies (sampled actions) and are updated
    by the caller (the GAIL core's ES step, ``ppgail.train.gail``).
    """

    def __init__(self, arena: Arena, policies: dict, reward_fn: RewardFn, init_fn: InitFn,
                 cfg, generator: torch.Generator, bc_fn=None):
        from tensordict.nn import TensorDictModule
        from torchrl.modules import ProbabilisticActor, ValueOperator
        from torchrl.objectives import ClipPPOLoss
        from torchrl.objectives.value import GAE

        self.arena, self.policies = arena, policies
        self.reward_fn, self.init_fn, self.g = reward_fn, init_fn, generator
        self.cfg = cfg if isinstance(cfg, PPOConfig) else PPOConfig.from_cfg(cfg)
        self.bc_fn = bc_fn
        self.roles = roles_of(arena.n_predators)
        self.train_roles = trained_roles(self.cfg.roles, self.roles)
        self.frozen: set[str] = set()  # roles the caller stopped (train.long_eval.freeze_ratio)
        self.bc_w = role_weights(self.cfg.bc_weight, self.roles, "trainer.bc_weight")
        if any(self.bc_w[r] > 0 for r in self.train_roles) and bc_fn is None:
            raise ValueError("trainer.bc_weight > 0 needs expert windows: pass bc_fn "
                             "(ppgail.train.bptt.expert_bc_fn)")
        missing = [r for r in self.roles if r not in policies]
        if missing:
            raise ValueError(f"PPOTrainer needs a policy for every role {self.roles}, missing {missing}")
        c = self.cfg
        self.minibatch = {r: per_role(c.minibatch, r, None) for r in self.train_roles}
        unsized = [r for r, v in self.minibatch.items() if v is None]
        if unsized:
            raise ValueError(f"trainer.minibatch = {c.minibatch!r} names no size for {unsized}: give "
                             "one number, or a size for every role this trainer updates")
        self.iteration = 0
        self.last_windows: list = []  # {role: Windows [W, H+1, ...]} of the last step
        self.worlds = None  # trainer.world_steps: the live worlds and their iterations left
        self.values, self.losses, self.gae, self.opts, self.gaussians = {}, {}, {}, {}, {}
        self.anchor_w = role_weights(c.anchor_kl, self.roles, "trainer.anchor_kl")
        self.anchors = {}  # trainer.anchor_kl: the frozen starting policies
        for r in self.train_roles:
            pol = policies[r]
            if self.anchor_w[r] > 0:
                self.anchors[r] = copy.deepcopy(pol).requires_grad_(False).eval()
            value = ValueNet(pol.in_features, c.value_hidden).to(arena.device)
            self.gaussians[r] = _Gaussian(pol)
            actor = ProbabilisticActor(
                TensorDictModule(self.gaussians[r], in_keys=["x", "mask"], out_keys=["loc", "scale"]),
                in_keys=["loc", "scale"], distribution_class=torch.distributions.Normal,
                return_log_prob=True)
            critic = ValueOperator(value, in_keys=["x", "mask"])
            ent = float(per_role(c.entropy_coef, r, 0.0))
            loss = ClipPPOLoss(actor, critic, clip_epsilon=float(c.clip),
                               entropy_bonus=ent > 0,
                               entropy_coeff=ent, critic_coeff=float(c.value_coef),
                               loss_critic_type="l2", normalize_advantage=bool(c.normalize_advantage),
                               functional=False)
            loss.set_keys(sample_log_prob="sample_log_prob")
            self.values[r], self.losses[r] = value, loss
            # shifted: one value-net call on frames 0..H (the next frame of t is frame t+1)
            self.gae[r] = GAE(gamma=float(c.gamma), lmbda=float(c.lmbda), value_network=critic,
                              average_gae=False, shifted=True)
            self.opts[r] = torch.optim.Adam(list(pol.parameters()) + list(value.parameters()),
                                            lr=float(per_role(c.lr, r, 3e-4)))

    # -- collection ------------------------------------------------------------------------
    def collect(self):
        """Roll ``worlds x horizon`` steps: per role ``(windows, a [W, H, A_r], logp)``."""
        c, arena = self.cfg, self.arena
        state = self.init_fn(int(c.worlds), self.g)
        if c.world_steps is not None:
            state = self._live_worlds(state)
        buf = FrameBuffer(self.roles)
        acts = {r: ([], [], []) for r in self.roles}
        with torch.no_grad():
            obs = arena.observe(state)
            buf.add(obs)
            for _ in range(int(c.horizon)):
                action, parts = decide(arena, obs, self.policies, generator=self.g)
                for r, (a, loc, scale) in parts.items():
                    acts[r][0].append(a)
                    acts[r][1].append(torch.distributions.Normal(loc, scale).log_prob(a))
                    acts[r][2].append(scale)
                state = arena.step(state, action)
                obs = arena.observe(state)
                buf.add(obs)
        if c.world_steps is not None:
            self.worlds["state"] = state
            self.worlds["left"] = self.worlds["left"] - 1
        win = buf.windows()
        return win, {r: tuple(torch.stack(t, 1) for t in v) for r, v in acts.items()}

    def _live_worlds(self, fresh):
        """``trainer.world_steps``: the worlds that live on, the others replaced by ``fresh``
        (an expert state each) with a new lifetime of 1..world_steps/horizon iterations."""
        w, k = int(self.cfg.worlds), int(self.cfg.world_steps) // int(self.cfg.horizon)
        dev = fresh.pos.device
        life = torch.randint(1, k + 1, (w,), generator=self.g, device=self.g.device).to(dev)
        if self.worlds is None:
            self.worlds = {"left": life}
            return fresh
        old, restart = self.worlds["state"], self.worlds["left"] <= 0
        self.worlds["left"] = torch.where(restart, life, self.worlds["left"])

        def pick(a, b):
            m = restart.view(-1, *([1] * (a.dim() - 1)))
            return torch.where(m, a, b)

        return ArenaState(pick(fresh.pos, old.pos), pick(fresh.heading, old.heading),
                          pick(fresh.present, old.present))

    def _tensordict(self, role: str, w, a, logp, reward, valid):
        """``[W * A_r, H]`` trajectories of one role (agents folded into the batch)."""
        from tensordict import TensorDict

        def fold(t):  # [W, T, A, ...] -> [W * A, T, ...]
            return t.transpose(1, 2).flatten(0, 1)

        x, m = fold(w.x), fold(w.mask)
        h = a.shape[1]
        b = x.shape[0]
        reward = torch.where(valid, reward, torch.zeros((), device=reward.device, dtype=reward.dtype))
        done = torch.zeros(b, h, 1, dtype=torch.bool, device=x.device)
        done[:, -1] = True  # the horizon truncates every trajectory
        return TensorDict({
            "x": x[:, :-1], "mask": m[:, :-1],
            "action": fold(a)[..., None], "sample_log_prob": fold(logp)[..., None],
            "valid": fold(valid),
            "next": {"x": x[:, 1:], "mask": m[:, 1:], "reward": fold(reward)[..., None].float(),
                     "done": done, "terminated": torch.zeros_like(done)},
        }, batch_size=[b, h])

    # -- update ----------------------------------------------------------------------------
    def update(self, batches: dict) -> dict[str, float]:
        """Clipped PPO epochs on ``{role: TensorDict [W * A_r, H]}``; returns mean losses."""
        c, it = self.cfg, self.iteration
        stats: dict[str, float] = {}
        for r, td in batches.items():
            td.refine_names(None, "time")  # [W * A_r, H]: GAE runs along the named time axis
            with torch.no_grad():
                self.gae[r](td)
            td.names = None
            flat = td.reshape(-1)
            flat = flat[flat["valid"]]
            check_finite(f"{r} advantage", flat["advantage"], it)
            n = flat.shape[0]
            if n == 0:
                continue
            cap = per_role(c.max_transitions, r, None)
            if cap is not None and n > int(cap):  # GAE saw every transition; the epochs see a subset
                keep = torch.randperm(n, generator=self.g, device=self.g.device)[:int(cap)]
                flat, n = flat[keep.to(flat.device)], int(cap)
            if r in self.anchors:  # the frozen start's law, once per transition (not per epoch)
                flat["anchor_loc"], flat["anchor_scale"] = self._anchor_law(r, flat)
            mb = min(int(self.minibatch[r]), n)
            sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0}
            steps, gnorm, stopped = 0, 0.0, False
            params = [p for g in self.opts[r].param_groups for p in g["params"]]
            kl_stop = per_role(c.target_kl, r, None)
            for _ in range(int(c.epochs)):
                if stopped:
                    break
                perm = torch.randperm(n, generator=self.g, device=self.g.device).to(flat.device)
                for s in range(0, n - mb + 1, mb):
                    batch = flat[perm[s:s + mb]]
                    out = self.losses[r](batch)
                    if kl_stop is not None and float(out["kl_approx"]) > 1.5 * float(kl_stop):
                        stopped = True  # this minibatch's step is not taken
                        stats[f"ppo/{r}/kl_at_stop"] = float(out["kl_approx"])
                        break
                    loss = sum(out[k] for k in sums if k in out.keys())
                    if r in self.anchors:
                        kl = self._anchor_kl(r, batch)
                        loss = loss + self.anchor_w[r] * kl
                        sums["anchor_kl"] = sums.get("anchor_kl", 0.0) + float(kl.detach())
                    if self.bc_w[r] > 0:
                        bc = self.bc_fn({r: self.policies[r]}, self.g)[r]
                        loss = loss + self.bc_w[r] * bc
                        sums["bc"] = sums.get("bc", 0.0) + float(bc.detach())
                    check_finite(f"{r} PPO loss", loss, it)
                    self.opts[r].zero_grad(set_to_none=True)
                    loss.backward()
                    gnorm += clip_checked(params, float(c.max_grad_norm), f"{r} PPO", it)
                    self.opts[r].step()
                    for k in ("loss_objective", "loss_critic", "loss_entropy", "kl_approx",
                              "clip_fraction"):
                        if k in out.keys():  # the last two: how far the step moved the policy
                            sums[k] = sums.get(k, 0.0) + float(out[k].detach())
                    steps += 1
            for k, v in sums.items():
                stats[f"ppo/{r}/{k}"] = v / max(steps, 1)
            stats[f"ppo/{r}/grad_norm"] = gnorm / max(steps, 1)
            stats[f"ppo/{r}/transitions"] = float(n)
            stats[f"ppo/{r}/adam_steps"] = float(steps)
            if kl_stop is not None:
                stats[f"ppo/{r}/stopped_early"] = float(stopped)
            stats[f"ppo/{r}/value_target"] = float(flat["value_target"].mean())
        return stats

    @torch.no_grad()
    def _anchor_law(self, role: str, flat, chunk: int = 8192) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc_0, scale_0) [n, 1]`` of the frozen starting policy on the states of ``flat``."""
        out = [self.anchors[role].distribution(flat["x"][s:s + chunk], flat["mask"][s:s + chunk])
               for s in range(0, flat.shape[0], chunk)]
        return (torch.cat([o[0] for o in out])[..., None], torch.cat([o[1] for o in out])[..., None])

    def _anchor_kl(self, role: str, td) -> torch.Tensor:
        """Mean ``KL(pi || pi_0)`` over the states of minibatch ``td`` (``trainer.anchor_kl``).

        ``pi`` is the law the PPO loss just computed on ``td`` (its actor's last call, so the
        policy runs once per minibatch and the gradient flows through one graph); ``pi_0`` was
        computed once per iteration (:meth:`_anchor_law`)."""
        last, self.gaussians[role].last = self.gaussians[role].last, None  # read once: never stale
        if last is None or last[0].shape != td["anchor_loc"].shape:
            raise RuntimeError(f"the {role} PPO loss did not run its actor on this minibatch "
                               f"(expected loc of shape {tuple(td['anchor_loc'].shape)})")
        normal = torch.distributions.Normal
        return torch.distributions.kl_divergence(
            normal(*last), normal(td["anchor_loc"], td["anchor_scale"])).mean()

    def step(self) -> dict[str, float]:
        """One iteration: collect, reward, GAE, PPO epochs. Returns scalar stats."""
        win, acts = self.collect()
        self.last_windows = [win]  # for the GAIL core's critic update (cut_windows)
        active = [r for r in self.train_roles if r not in self.frozen]
        with torch.no_grad():
            rewards = self.reward_fn({r: win[r] for r in active})
        batches, stats = {}, {}
        for r in active:
            reward, valid = rewards[r]
            a, logp, scale = acts[r]
            if reward.shape != a.shape or valid.shape != a.shape:
                raise ValueError(f"reward_fn must give {r} reward and valid of shape "
                                 f"{tuple(a.shape)} [worlds, horizon, agents], got "
                                 f"{tuple(reward.shape)} and {tuple(valid.shape)}")
            check_finite(f"{r} reward", reward[valid], self.iteration)
            stats[f"ppo/{r}/reward"] = float(reward[valid].mean()) if valid.any() else float("nan")
            # the std of the pre-sigmoid action the rollout sampled from (how noisy the role acts)
            stats[f"ppo/{r}/action_scale"] = float(scale[valid].mean()) if valid.any() else float("nan")
            batches[r] = self._tensordict(r, win[r], a, logp, reward, valid.bool())
        stats.update(self.update(batches))
        self.iteration += 1
        stats["ppo/agent_transitions"] = float(int(self.cfg.worlds) * int(self.cfg.horizon)
                                               * self.arena.n_agents)
        return stats

    # -- resume ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Value nets, optimisers, generator state and iteration (the policies are the
        caller's and are checkpointed with it)."""
        out = optim_state(self.iteration, self.opts, self.g, values=self.values)
        if self.anchors:  # trainer.anchor_kl: a resumed run keeps the policies it started from
            out["anchors"] = {r: p.state_dict() for r, p in self.anchors.items()}
        if self.worlds is not None:  # trainer.world_steps: the live worlds resume where they were
            st = self.worlds["state"]
            out["worlds"] = {"pos": st.pos, "heading": st.heading, "present": st.present,
                             "left": self.worlds["left"]}
        return out

    def load_state_dict(self, s: dict) -> None:
        self.iteration = load_optim_state(s, self.train_roles, self.opts, self.g, "PPO", values=self.values)
        for r, sd in (s.get("anchors") or {}).items():
            if r in self.anchors:
                self.anchors[r].load_state_dict(sd)
        w = s.get("worlds")
        self.worlds = None if w is None else {
            "state": ArenaState(w["pos"], w["heading"], w["present"]), "left": w["left"]}
