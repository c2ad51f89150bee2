"""Co-evolutionary GAIL, thesis Algorithm 1 (§5), with the stabilisers of §4.5.

This module is the trainer only: it receives its inputs (expert dataset, frozen encoders,
optional BC policies) and imports nothing from ``ppgail.stages``. The job around it (inputs,
MLflow run, checkpoints, summary) is ``ppgail.stages.gail``; the metrics are
``ppgail.train.evaluation``; checkpoint state is ``ppgail.train.run_state``.

Algorithm 1, line by line, as implemented here:

1. BC pretraining when ``stabiliser`` includes ``bc_pretrain``: the job passes the BC
   policies (``ppgail.stages.inputs.bc_policies``) and the trainer starts from them;
2. frozen transition encoders, one per role (passed in);
3. EMA policies (``ema``: initialised after ``start`` generations, updated every ``every``-th);
4. for each generation:
5.   the EMA policies (the online ones before the EMA starts, or without ``ema``) roll out
     ``train.init_steps`` steps from ``train.init_episodes`` expert initial states; the
     generated frames are cut into windows of ``windows.length`` with the expert's stride;
6-11. ``critic.<role>.balance`` WGAN-GP updates of each role's critic (RMSProp), predator
     first; with ``disc_noise`` Gaussian noise of std ``critic.<role>.noise`` (linearly decayed
     to 0 by ``until_fraction`` of training) on the state channels of both batches;
12-13. the policy update of ``trainer`` (``ppo`` and ``bptt``: ``ppgail.train.ppo`` /
     ``ppgail.train.bptt`` with per-agent critic rewards, :meth:`GailTrainer.reward_fn`;
     they share everything else below); for ``es`` (the thesis), PIN and AN of every role are
     perturbed (``es.num_perturbations`` mirrored pairs each, the layout of
     ``ppgail.train.es.Population``), ALL candidates are evaluated in one batched arena rollout
     of ``train.pert_steps`` steps from ``train.episodes`` shared expert initial states
     (``ppgail.sim.rollout``; with ``train.policy_starts`` a share of them are states the
     rollout policies reached in line 5, :meth:`GailTrainer.es_starts`), the fitness is the role's critic score (``reward=mean``) or the
     shaped reward (``reward=shaped``); the predator's step is applied first, then the prey's
     (``es_clip`` bounds each step). With ``trainer.roles`` (ppo/bptt) the gradient trainer
     updates only those roles and this ES step the others (``trainer=ppo_predator``; a role
     in ``train.null_fitness`` gets noise as its fitness, the null control);
14.  EMA update;
15.  ``param_decay``: ES lr and sigma times ``train.gamma``.

Prey-only experts have no predator: only the prey side exists and is trained.

``discriminator=per_role`` (default, the thesis): one encoder + critic per role, each role's
fitness is its own critic's score. ``discriminator=joint``: ONE critic on the concatenation,
per transition, of the predator's embedding and the mean of the prey embeddings, trained with
the ``critic.prey`` settings; its score is the fitness of both roles (needs a predator).

Every random draw takes a generator from ``ppgail.seeding`` (``cfg.seed`` + component name);
network initialisation runs under ``torch.random.fork_rng`` with a named seed, so the
caller's global RNG is neither read nor changed.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from ppgail.config import per_role, per_role_ok, role_weights
from ppgail.metrics.swarm import swarm_means
from ppgail.seeding import generator, seeded
from ppgail.sim.arena import Arena, ArenaState
from ppgail.sim.rollout import (
    Collected,
    Windows,
    collect,
    evaluate_population,
    initial_state,
    roles_of,
)
from ppgail.train import es as es_mod
from ppgail.train import grad_update, relational
from ppgail.train import rewards as rw
from ppgail.train import stabilisers as stab
from ppgail.train.bc import AttackFrames
from ppgail.train.bc_noise import start_scale
from ppgail.train.gradcommon import trained_roles
from ppgail.train.replay import CriticReplay, policy_batch
from ppgail.train.stratify import (
    StratifiedSampler,
    attack_transitions,
    sampler_from_cfg,
    window_attack_mask,
    window_attack_transitions,
)

TRAINERS = ("es", "ppo", "bptt")

SUBMODULES = ("pin", "an")


class NonFiniteError(FloatingPointError):
    """A NaN/inf in rewards or losses: the run stops, the last good checkpoint is kept."""


def finite(name: str, value, generation: int) -> None:
    t = torch.as_tensor(value)
    if not bool(torch.isfinite(t).all()):
        raise NonFiniteError(f"non-finite {name} at generation {generation}")


def valid_transitions(agent_mask: torch.Tensor) -> torch.Tensor:
    """Transitions ``[B, T-1, A]`` whose both frames have the focal agent present."""
    return agent_mask[:, 1:] & agent_mask[:, :-1]


class GailTrainer:
    """State and steps of Algorithm 1 (see the module docstring).

    ``bc``: ``{role: state_dict | ModularPolicy}`` to start from (``bc_pretrain``)."""

    def __init__(self, cfg: DictConfig, ds, encoders: dict, device: torch.device, bc: dict | None = None):
        from ppgail.models.critic import Critic
        from ppgail.models.policy import ModularPolicy
        from ppgail.train.vicreg import flag_channel

        self.cfg, self.ds, self.device = cfg, ds, device
        seed = int(cfg.seed)
        self.roles = roles_of(int(ds.n_predators))
        self.stab = stab.Stabilisers.from_cfg(cfg)
        self.mode = str(cfg.discriminator.mode)
        if self.mode not in ("per_role", "joint"):
            raise ValueError(f"discriminator.mode must be per_role or joint, got {self.mode!r}")
        if self.mode == "joint" and "predator" not in self.roles:
            raise ValueError("discriminator=joint needs a predator-prey expert (the prey-only expert has one role)")
        missing = [r for r in self.roles if r not in encoders]
        if missing:
            raise ValueError(f"no frozen encoder for role(s) {missing} (have {sorted(encoders)})")
        self.trainer_name = str((cfg.get("trainer") or {}).get("name", "es"))
        if self.trainer_name not in TRAINERS:
            raise ValueError(f"trainer.name must be one of {list(TRAINERS)}, got {self.trainer_name!r}")
        # critic.input: one mode for every role, or per role ({predator: both, prey: embedding})
        raw_mode = cfg.critic.get("input", "embedding")
        self.critic_modes = {r: str(per_role(raw_mode, r, "embedding")) for r in self.roles}
        # train.bc_weight per role: ES fitness minus this x the member's BC MSE (lever bc_kept)
        self.bc_w = role_weights(cfg.train.get("bc_weight"), self.roles, "train.bc_weight")
        for r, m in self.critic_modes.items():
            if m not in relational.CRITIC_INPUTS:
                raise ValueError(f"critic.input for {r} must be one of {list(relational.CRITIC_INPUTS)}, got {m!r}")
        modes = set(self.critic_modes.values())
        self.critic_mode = modes.pop() if len(modes) == 1 else dict(self.critic_modes)   # what runs log
        if self.mode == "joint" and self.critic_mode != "embedding":
            raise ValueError(f"critic.input={self.critic_mode} does not combine with discriminator=joint "
                             "(the joint critic reads pooled embeddings); use discriminator=per_role")
        if self.mode == "joint" and self.trainer_name != "es":
            raise ValueError(f"trainer={self.trainer_name} does not combine with discriminator=joint: "
                             "its per-agent rewards come from each role's own critic; use discriminator=per_role, "
                             "or trainer=es")
        self.T = int(ds.roles[self.roles[0]].x.shape[1])
        self.M = int(cfg.train.num_generations)
        self.arena = Arena.from_cfg(cfg.env, int(ds.n_prey), int(ds.n_predators), device)
        self.encoders = encoders
        self.flag = {r: flag_channel(ds.roles[r].channels[: ds.roles[r].x.shape[-1] - 1]) for r in self.roles}
        self.policies = {
            r: seeded(seed, f"policy/{r}", lambda r=r: ModularPolicy.from_cfg(
                cfg.policy, int(ds.roles[r].x.shape[-1]) - 1, r)).to(device)
            for r in self.roles
        }
        if "bc_pretrain" in self.stab:
            if bc is None:
                raise ValueError("stabiliser bc_pretrain is on but no BC policies were given to the trainer")
            for r, pol in self.policies.items():
                if r not in bc:
                    raise KeyError(f"the BC policies have no '{r}' policy (have {sorted(bc)})")
                src = bc[r]
                pol.load_state_dict(src.state_dict() if isinstance(src, torch.nn.Module) else src)
        self.start_scale = start_scale(self.policies, ds, cfg.train.get("start_scale"), seed)
        for p in self.policies.values():
            p.requires_grad_(False)
        self.critic_keys = self.roles if self.mode == "per_role" else ("joint",)
        self.critics, self.optims = {}, {}
        for k in self.critic_keys:
            in_dim = self._critic_in_dim(k)
            c = seeded(seed, f"critic/{k}", lambda d=in_dim: Critic(d, tuple(cfg.critic.hidden))).to(device)
            self.critics[k] = c
            self.optims[k] = torch.optim.RMSprop(c.parameters(), lr=float(self.critic_cfg(k).lr))
        self.standardised = self._standardise_critics(cfg.critic.get("standardise", False))
        # critic.replay: past generations' policy windows in the critics' batches (replay.py)
        self.replay = CriticReplay.from_cfg(cfg.critic.get("replay"))
        self.es = {
            f"{r}/{m}": es_mod.init_state(
                self.policies[r].get_flat(m).to(device),
                float(cfg.es[r].lr), float(cfg.es[r].sigma),
                int(cfg.es.num_perturbations), bool(cfg.es.get("rank_normalise", True)),
            )
            for r in self.roles
            for m in SUBMODULES
        }
        self.emas = (
            {r: stab.make_ema(self.policies[r], self.stab.ema_beta) for r in self.roles}
            if "ema" in self.stab
            else {}
        )
        self.g_cpu = generator(seed, "gail/sampling")
        self.g_dev = generator(seed, "gail/noise", device)
        self.sampler = sampler_from_cfg(ds, (cfg.get("trainer") or {}).get("stratify"))
        # trainer.roles (ppo/bptt): the roles the gradient trainer updates; ES updates the rest
        tnode = cfg.get("trainer") or {}
        if self.trainer_name == "es":
            if tnode.get("roles") is not None:
                raise ValueError(f"trainer.roles={list(tnode.roles)} does not combine with trainer=es "
                                 "(ES updates every role); use trainer=ppo or trainer=bptt with trainer.roles")
            self.grad_roles: tuple[str, ...] = ()
        else:
            self.grad_roles = trained_roles(tnode.get("roles"), self.roles)
        self.es_roles = tuple(r for r in self.roles if r not in self.grad_roles)
        # train.null_fitness: the null control, ES of these roles on noise instead of the critic
        self.null_fitness = tuple(str(r) for r in (cfg.train.get("null_fitness") or ()))
        bad = [r for r in self.null_fitness if r not in self.es_roles]
        if bad:
            raise ValueError(f"train.null_fitness={list(self.null_fitness)}: {bad} not among the roles ES "
                             f"updates in this run {list(self.es_roles)}")
        # trainer.stratify.fitness_share: ES fitness stratified over attack transitions
        snode = tnode.get("stratify") or {}
        fs = snode.get("fitness_share")
        self.fitness_share = None if fs is None else float(fs)
        self.attack_radius = float(snode.get("radius", 8.0))
        if self.fitness_share is not None:
            why = ("must be in [0, 1]" if not 0.0 <= self.fitness_share <= 1.0 else
                   "needs a predator-prey expert" if not int(ds.n_predators) else
                   "needs a role on ES (trainer=es, or trainer.roles leaving one to ES)"
                   if not self.es_roles else
                   "does not combine with discriminator=joint (one score for both roles)"
                   if "joint" in self.critic_keys else
                   f"needs trainer.stratify.radius > 0 (got {self.attack_radius})"
                   if not self.attack_radius > 0 else "")
            if why:
                raise ValueError(f"trainer.stratify.fitness_share={self.fitness_share} {why}")
        # trainer.stratify.critic_share: each critic's loss stratified over attack transitions
        self.critic_share = self._role_share("critic_share", snode.get("critic_share"), int(ds.n_predators))
        # trainer.stratify.bc_share: the kept BC terms (trainer.bc_weight, train.bc_weight)
        # stratified over attack frames
        self.bc_share = self._role_share("bc_share", snode.get("bc_share"), int(ds.n_predators))
        # what runs are tagged with: "ppo", or "ppo(predator)+es(prey)" for per-role trainers
        self.trainer_label = (self.trainer_name if not (self.grad_roles and self.es_roles) else
                              f"{self.trainer_name}({'+'.join(self.grad_roles)})+es({'+'.join(self.es_roles)})")
        self.updater = self._make_updater() if self.grad_roles else None
        # critic.school: one critic of the whole prey school per frame, added to ES fitness
        self.school = self._make_school_critic(seed)
        # train.policy_starts: share of the ES start states taken from the policies' own rollout
        self.policy_starts = float(cfg.train.get("policy_starts", 0.0) or 0.0)
        if not 0.0 <= self.policy_starts <= 1.0:
            raise ValueError(f"train.policy_starts must be in [0, 1] (a share of train.episodes), "
                             f"got {self.policy_starts}")
        if self.policy_starts and not self.es_roles:
            raise ValueError(f"train.policy_starts={self.policy_starts} sets where ES rollouts start, but "
                             f"trainer={self.trainer_name} updates every role ({list(self.grad_roles)}) "
                             "without ES; set it to 0 or leave a role to ES with trainer.roles")
        self.generation = 0
        # train.long_eval.freeze_ratio: {role: generation it was stopped at}, and the streaks
        self.frozen: dict[str, int] = {}
        self.freeze_streak: dict[str, int] = {}
        # evaluation batch size: as large as train.eval_batch allows with disjoint expert halves
        self.n_expert = int(ds.split["train"].numel())
        init_eps = int(cfg.train.get("init_episodes", cfg.train.episodes))
        stride = int(cfg.windows.get("stride", 1))
        n_pol = init_eps * ((int(cfg.train.init_steps) - self.T) // stride + 1)
        self.n_eval = min(int(cfg.train.eval_batch), n_pol, self.n_expert // 2)
        if self.n_eval < 2:
            raise ValueError(
                f"the distribution metrics need >= 2 windows per batch, got {self.n_eval} "
                f"(expert training windows: {self.n_expert}, policy windows per generation: {n_pol}); "
                "generate more expert data or raise train.init_steps / train.init_episodes"
            )

    def _role_share(self, name: str, value, n_predators: int) -> dict[str, float]:
        """``{role: share}`` of ``trainer.stratify.<name>`` (``critic_share``, ``bc_share``: one
        number or per role; roles without one are left out), checked with the field named."""
        if value is None:
            return {}
        key = f"trainer.stratify.{name} = {value!r}"
        if not per_role_ok(value, lambda v: v is None or 0.0 <= float(v) <= 1.0):
            raise ValueError(f"{key}: expected a number in [0, 1], or one per role ({{predator: a, prey: b}})")
        out = {r: float(v) for r in self.roles if (v := per_role(value, r, None)) is not None}
        why = ("needs a predator-prey expert with one predator" if out and n_predators != 1 else
               "does not combine with discriminator=joint (one score for both roles)"
               if out and name == "critic_share" and "joint" in self.critic_keys else
               f"needs trainer.stratify.radius > 0 (got {self.attack_radius})"
               if out and not self.attack_radius > 0 else "")
        if why:
            raise ValueError(f"{key} {why}")
        return out

    def _make_school_critic(self, seed: int):
        from ppgail.train.school import SchoolCritic

        node = self.cfg.critic.get("school")
        if node is None or not float(node.get("weight", 0.0) or 0.0):
            return None
        roles = [str(r) for r in node.roles]
        bad = [r for r in roles if r not in self.es_roles]
        if bad:
            raise ValueError(f"critic.school.roles={roles}: {bad} not among the roles ES updates in this run "
                             f"{list(self.es_roles)} (the school score is added to ES fitness only)")
        return seeded(seed, "critic/school", lambda: SchoolCritic(
            node, self.ds, self.cfg.critic.hidden, self.arena.dist_scale, self.device))

    # -- configuration per critic ---------------------------------------------------------
    def _standardise_critics(self, value) -> tuple[str, ...]:
        """``critic.standardise`` (a bool, or per role ``{predator: true}``): fix each named
        critic's input standardisation to the per-channel mean / sd of its inputs on up to
        ``critic.standardise_windows`` expert train windows, evenly spaced (no random draw,
        so every other stream is unchanged), without ``disc_noise``. The WGAN-GP bound is then
        in expert standard deviations (:class:`ppgail.models.critic.Critic`). Returns the keys set."""
        from ppgail.models.critic import input_standardisation

        value = False if value is None else value
        value = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
        if not per_role_ok(value, lambda v: isinstance(v, bool)):
            raise ValueError(f"critic.standardise = {value!r}: expected true / false, or one per role "
                             "({predator: true, prey: false})")
        keys = tuple(k for k in self.critic_keys if per_role(value, "prey" if k == "joint" else k, False))
        if not keys:
            return ()
        n_win = int(self.cfg.critic.get("standardise_windows", 512))
        if n_win < 2:
            raise ValueError(f"critic.standardise_windows = {n_win}: expected an integer >= 2")
        train = self.ds.split["train"]
        idx = train[torch.linspace(0, train.numel() - 1, min(n_win, train.numel())).round().long().unique()]
        for k in keys:
            roles = self.key_roles(k)
            h, wn = self.embed(roles, {r: self.expert_windows(r, idx) for r in roles})
            with torch.no_grad():
                x, v = self.critic_input(k, h, wn)
                self.critics[k].set_standardisation(*input_standardisation(x, v))
        return keys

    def critic_cfg(self, key: str):
        return self.cfg.critic["prey" if key == "joint" else key]

    def _critic_in_dim(self, key: str) -> int:
        from ppgail.models.critic import critic_in_dim

        if key == "joint":
            return sum(int(self.encoders[r].out_dim) for r in self.roles)
        return critic_in_dim(self.critic_modes[key], int(self.encoders[key].out_dim))

    # -- encoder / critic evaluation ----------------------------------------------------
    def encode(self, role: str, w: Windows, noise_std: float = 0.0, chunk: int | None = None) -> torch.Tensor:
        """Frozen-encoder transition embeddings ``[B, T-1, A, 2z]`` (noise on the state channels)."""
        chunk = chunk or int(self.cfg.train.get("score_chunk", 256))
        out = []
        with torch.no_grad():
            for s in range(0, len(w), chunk):
                m = w.mask[s : s + chunk]
                x = stab.add_state_noise(w.x[s : s + chunk].float(), noise_std, m, self.flag[role], self.g_dev)
                out.append(self.encoders[role](x, m, w.agent_mask[s : s + chunk]))
        return torch.cat(out)

    def noisy(self, role: str, w: Windows, std: float) -> Windows:
        """``w`` with ``disc_noise`` on its state channels (the critic's view of it)."""
        if std <= 0:
            return w
        return Windows(stab.add_state_noise(w.x.float(), std, w.mask, self.flag[role], self.g_dev),
                       w.mask, w.agent_mask)

    def critic_input(self, key: str, h: dict, win: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Critic input and validity for critic ``key`` from per-role embeddings ``h`` (None
        for ``critic.input=features``) and windows ``win``: per role ``[B, T-1, A_r, d]``
        (``critic.input``, ``ppgail.train.relational``); joint ``[B, T-1, 1, 2z_pred + 2z_prey]``."""
        if key != "joint":
            return relational.critic_input(self.critic_modes[key], h.get(key), win[key], key,
                                           int(self.ds.n_predators))
        am = {r: win[r].agent_mask for r in self.roles}
        vy = valid_transitions(am["prey"]).float()[..., None]
        prey = (h["prey"] * vy).sum(2, keepdim=True) / vy.sum(2, keepdim=True).clamp_min(1.0)
        valid = valid_transitions(am["predator"]) & (vy.sum(2) > 0)
        return torch.cat([h["predator"], prey], -1), valid

    def embed(self, roles, win: dict, std: float = 0.0) -> tuple[dict, dict]:
        """Noisy windows and their embeddings (skipped for ``critic.input=features``)."""
        wn = {r: self.noisy(r, win[r], std) for r in roles}
        h = {r: self.encode(r, wn[r]) for r in roles if self.critic_modes[r] != "features"}
        return h, wn

    def key_roles(self, key: str) -> tuple[str, ...]:
        """The roles whose windows critic ``key`` reads (all of them for the joint critic)."""
        return self.roles if key == "joint" else (key,)

    def scores(self, win: dict[str, Windows], keys: tuple[str, ...] | None = None) -> dict:
        """Critic scores ``{key: (score [B, T-1, A'], valid)}`` of the critics ``keys``
        (default: all). Only the roles those critics read are encoded."""
        keys = self.critic_keys if keys is None else tuple(keys)
        roles = tuple(r for r in self.roles if any(r in self.key_roles(k) for k in keys))
        out = {}
        h, wn = self.embed(roles, {r: win[r] for r in roles})
        with torch.no_grad():
            for k in keys:
                x, v = self.critic_input(k, h, wn)
                out[k] = (self.critics[k](x), v)
        return out

    # -- the gradient trainers (ppgail.train.grad_update) -----------------------------------
    def reward_fn(self):
        """Per-agent critic rewards of ``trainer=ppo|bptt`` (:func:`grad_update.reward_fn`)."""
        return grad_update.reward_fn(self)

    def start_indices(self, n: int, split: str = "train", g: torch.Generator | None = None) -> torch.Tensor:
        """Expert windows whose frame 0 starts rollouts: stratified by ``trainer.stratify``."""
        g = g or self.g_cpu
        if self.sampler is not None and split == "train":
            return self.sampler.sample(n, g)
        return self.ds.sample(split, n, generator=g)

    def _make_updater(self):
        return grad_update.make_updater(self)

    def freeze(self, role: str, generation: int) -> None:
        """Stop updating ``role`` (``train.long_eval.freeze_ratio``): the rollout weights just
        evaluated (the EMA's once it holds weights) become the online weights too, and from now
        on neither ES, the gradient trainer, the EMA nor the role's own critic change them, so
        ``last.pt`` holds what the long-horizon evaluation judged."""
        src = self.rollout_policies()[role]
        if src is not self.policies[role]:
            self.policies[role].load_state_dict(copy.deepcopy(src.state_dict()))
        self.frozen[role] = int(generation)
        self.apply_frozen()

    def apply_frozen(self) -> None:
        """Tell the gradient trainer which roles are stopped (after :meth:`freeze` and resume)."""
        if self.updater is not None:
            self.updater.frozen = set(self.frozen)

    # -- Algorithm 1 line 5 ---------------------------------------------------------------
    def rollout_policies(self) -> dict:
        """The EMA policies once the EMA holds weights, else the online policies."""
        return {
            r: (self.emas[r].ema_model if stab.ema_ready(self.emas.get(r)) else self.policies[r])
            for r in self.roles
        }

    def snapshot(self) -> dict:
        """Copies of the rollout policies' weights (what a generation is scored with)."""
        return {r: copy.deepcopy(p.state_dict()) for r, p in self.rollout_policies().items()}

    def expert_windows(self, role: str, idx: torch.Tensor) -> Windows:
        w = self.ds.roles[role]
        idx = idx.to(w.x.device)
        return Windows(
            w.x[idx][..., :-1].to(self.device).float(),
            w.mask[idx].to(self.device),
            w.agent_mask[idx].to(self.device),
        )

    def collect_policy(self, policies: dict | None = None, split: str = "train",
                       g_cpu: torch.Generator | None = None, g_dev: torch.Generator | None = None) -> Collected:
        """Line 5: roll ``policies`` (default: :meth:`rollout_policies`) from expert initial
        states of ``split`` and cut the frames into windows."""
        c = self.cfg.train
        idx = self.start_indices(int(c.get("init_episodes", c.episodes)), split, g_cpu)
        init = initial_state(self.ds, idx, self.device)
        return collect(
            self.arena, policies or self.rollout_policies(), init, int(c.init_steps), self.T,
            int(self.cfg.windows.get("stride", 1)), g_dev or self.g_dev,
        )

    # -- Algorithm 1 lines 6-11 ----------------------------------------------------------
    def update_school(self, col: Collected, gen: int) -> dict:
        """``critic.school.balance`` WGAN-GP steps of the school critic: expert training windows
        against windows of line 5's rollout ``col`` (:mod:`ppgail.train.school`)."""
        from ppgail.train.school import cut_windows

        sc, bs, rows = self.school, int(self.cfg.critic.batch_size), []
        for _ in range(sc.balance):
            e_idx = self.start_indices(bs).to(self.ds.pos.device)
            ex = tuple(t[e_idx].to(self.device) for t in (self.ds.pos, self.ds.heading, self.ds.present))
            pol = cut_windows(col.pos, col.heading, col.present, self.T, bs, self.g_cpu)
            st = sc.update(ex, pol, self.g_dev)
            finite("critic/school loss", st["critic/loss"], gen)
            rows.append(st)
        return {f"critic/school/{k.split('/')[1]}": float(np.mean([r[k] for r in rows]))
                for k in ("critic/loss", "critic/gap", "critic/gp")}

    def policy_sampler(self, policy_win: dict[str, Windows]):
        """With ``trainer.stratify.attack_share``, the sampler that stratifies the critics'
        policy windows as the expert's are (attack windows found from the predator's rows,
        :func:`~ppgail.train.stratify.window_attack_mask`; a rollout without attack windows,
        or with nothing else, falls back to the other stratum). None otherwise."""
        if self.sampler is None or "predator" not in policy_win:
            return None
        w = policy_win["predator"]
        att = window_attack_mask(w.x, w.mask, self.attack_radius, self.arena.dist_scale)
        return StratifiedSampler.from_mask(att, self.sampler.share, strict=False)

    def update_critics(self, policy_win: dict[str, Windows], gen: int) -> dict:
        from ppgail.models.critic import critic_loss

        metrics = {}
        bs = int(self.cfg.critic.batch_size)
        max_gap = self.cfg.critic.get("max_gap")
        max_gap = None if max_gap is None else float(max_gap)
        pol_sampler = self.policy_sampler(policy_win)
        if pol_sampler is not None:
            metrics["critic/policy_attack_share"] = pol_sampler.observed_share
        for k in self.critic_keys:  # predator first (roles are ordered predator, prey)
            if k in self.frozen:  # a stopped role's own critic no longer rewards anybody
                continue
            ccfg = self.critic_cfg(k)
            std = (
                stab.disc_noise_std(float(ccfg.noise), gen, self.M, self.stab.noise_until_fraction)
                if "disc_noise" in self.stab
                else 0.0
            )
            critic, opt = self.critics[k], self.optims[k]
            rows = []
            for _ in range(int(ccfg.balance)):
                e_idx = self.start_indices(bs)  # attack-stratified with trainer.stratify
                roles = self.key_roles(k)
                ew = {r: self.expert_windows(r, e_idx) for r in roles}
                pw = policy_batch({r: policy_win[r] for r in roles}, bs, self.g_cpu,
                                  pol_sampler, self.replay)
                he, ewn = self.embed(roles, ew, std)
                hp, pwn = self.embed(roles, pw, std)
                xe, ve = self.critic_input(k, he, ewn)
                xp, vp = self.critic_input(k, hp, pwn)
                ae = ap = None
                if k in self.critic_share:  # trainer.stratify.critic_share, on the noise-free windows
                    ae, ap = (window_attack_transitions(w[k], k, int(self.ds.n_predators),
                                                        self.attack_radius, self.arena.dist_scale)
                              for w in (ew, pw))
                # eq. 13: the critic minimises E[D(policy)] - E[D(expert)] + lambda_gp * GP (eq. 12)
                loss, st = critic_loss(critic, xe, xp, float(ccfg.lambda_gp), ve, vp, self.g_dev,
                                       ae, ap, self.critic_share.get(k))
                if ae is not None:
                    st["critic/attack_expert"] = float((ae & ve).sum() / ve.sum().clamp_min(1))
                    st["critic/attack_policy"] = float((ap & vp).sum() / vp.sum().clamp_min(1))
                finite(f"critic/{k} loss", loss.detach(), gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                st["critic/grad_norm"] = float(torch.nn.utils.clip_grad_norm_(critic.parameters(), math.inf))
                # critic balance: a critic already ahead by more than max_gap skips its step,
                # so the policy can catch up instead of the gap running away
                st["critic/updates"] = float(max_gap is None or st["critic/gap"] <= max_gap)
                if st["critic/updates"]:
                    opt.step()
                rows.append(st)
            mean = {key: float(np.mean([r_[key] for r_ in rows])) for key in rows[0]}
            metrics.update({
                f"critic/{k}/loss": mean["critic/loss"],
                f"critic/{k}/expert_score": mean["critic/real"],
                f"critic/{k}/policy_score": mean["critic/fake"],
                f"critic/{k}/gap": mean["critic/gap"],
                f"critic/{k}/gp": mean["critic/gp"],
                f"critic/{k}/input_noise": std,
                f"critic/{k}/grad_norm": mean["critic/grad_norm"],
                f"critic/{k}/updates": mean["critic/updates"] * int(ccfg.balance),
                f"critic/{k}/weight_norm": float(torch.cat([q.detach().flatten() for q in critic.parameters()]).norm()),
            })
            if k in self.critic_share:  # observed shares of attack transitions before the reweighting
                metrics[f"critic/{k}/attack_transitions_expert"] = mean["critic/attack_expert"]
                metrics[f"critic/{k}/attack_transitions_policy"] = mean["critic/attack_policy"]
        if self.replay is not None:  # after the steps: this generation's windows count as past from now on
            self.replay.add({r: policy_win[r] for r in self.roles}, self.g_cpu)
            metrics["critic/replay/windows"] = float(len(self.replay))
        return metrics

    # -- Algorithm 1 lines 12-13 ---------------------------------------------------------
    def score_population(self, params: dict, pop, init, generator: torch.Generator | None = None):
        """Roll the population ``params`` (layout ``pop``, :func:`es_mod.ask_population`) from
        the shared initial states ``init [E, A]`` for ``train.pert_steps`` steps and score each
        role's critic only on the members that perturb that role (``joint``: every member).
        Returns the :class:`~ppgail.sim.rollout.PopulationResult` and the seconds spent scoring."""
        roles = tuple(dict.fromkeys(r for r, _ in pop.blocks))
        member_idx = {r: pop.members(r, self.device) for r in roles}
        keys = tuple(k for k in self.critic_keys if k == "joint" or k in roles)
        E = init.pos.shape[0]
        score_s = [0.0]

        def member_sums(s, v, mem, p):
            full_s = torch.zeros(p, device=self.device)
            full_c = torch.zeros(p, device=self.device)
            full_s[mem] = (s * v).reshape(len(mem), -1).sum(1)
            full_c[mem] = v.reshape(len(mem), -1).sum(1).float()
            return full_s, full_c

        def score_fn(win: dict[str, Windows], p: int, block):
            ts = time.perf_counter()
            out = {}
            for k in keys:
                mem = member_idx[k] if k != "joint" else torch.arange(p, device=self.device)
                rows = (mem[:, None] * E + torch.arange(E, device=self.device)).reshape(-1)
                sub = {r: win[r].index(rows) for r in self.key_roles(k)}
                s, v = self.scores(sub, (k,))[k]
                for r in self.key_roles(k):
                    out[r] = member_sums(s, v, mem, p)
                if self.fitness_share is not None and k != "joint":
                    att = attack_transitions(block.pos[rows], block.present[rows],
                                             int(self.ds.n_predators), self.attack_radius)[k]
                    out[f"{k}/attack"] = member_sums(s, v & att, mem, p)
            score_s[0] += time.perf_counter() - ts
            return out

        res = evaluate_population(self.arena, self.policies, params, init, int(self.cfg.train.pert_steps),
                                  self.T, score_fn, pop.size, generator)
        return res, score_s[0]

    def es_starts(self, n: int, col: Collected | None = None) -> tuple[ArenaState, int]:
        """The ``n`` shared start states of this generation's ES rollouts and how many of them
        are the policies' own. Without ``train.policy_starts``: frame 0 of expert windows
        (§4.4, Algorithm 1). With a share ``s > 0``: ``round(s * n)`` of them are states the
        rollout policies reached themselves, each a random episode and frame ``1..S`` of the
        rollout ``col`` that line 5 just collected; the rest are expert starts. A 20-step
        perturbation from expert starts never sees where the school drifts over 200 steps;
        from the policies' own states it does (DAgger's state distribution, Ross et al. 2011)."""
        k = int(round(self.policy_starts * n))
        if k and col is None:
            raise ValueError("train.policy_starts > 0 needs this generation's collected rollout")
        parts = []
        if n - k:
            parts.append(initial_state(self.ds, self.start_indices(n - k), self.device))
        if k:
            E, S1 = col.pos.shape[:2]
            e = torch.randint(E, (k,), generator=self.g_cpu).to(col.pos.device)
            f = torch.randint(1, S1, (k,), generator=self.g_cpu).to(col.pos.device)
            parts.append(ArenaState(col.pos[e, f].float(), col.heading[e, f].float(), col.present[e, f].bool()))
        if len(parts) == 1:
            return parts[0], k
        return ArenaState(*(torch.cat([getattr(p, a) for p in parts]) for a in ("pos", "heading", "present"))), k

    def es_step(self, gen: int, col: Collected | None = None) -> dict:
        c = self.cfg.train
        roles = tuple(r for r in self.es_roles if r not in self.frozen)
        self.es, params, pop = es_mod.ask_population(self.es, roles, SUBMODULES, self.g_dev)
        member_idx = {r: pop.members(r, self.device) for r in roles}
        init, own = self.es_starts(int(c.episodes), col)
        res, score_s = self.score_population(params, pop, init, self.g_dev)
        metrics = {"perf/score_seconds": score_s}
        if own:
            metrics["es/own_starts"] = float(own)
        clip = (lambda s, t: stab.es_clip(s, t, self.stab.clip_alpha)) if "es_clip" in self.stab else None
        bc_w = self.bc_w
        bc_idx = (self.ds.sample("train", int(c.get("bc_batch", 16)), generator=self.g_cpu)
                  if any(bc_w[r] > 0 for r in roles) else None)
        for r in roles:  # predator first, then prey (Algorithm 1 lines 12-13)
            score = res.mean(r)
            if self.fitness_share is not None:  # trainer.stratify.fitness_share
                a, ca = res.score_sum[f"{r}/attack"], res.count[f"{r}/attack"]
                score = rw.stratified_mean(res.score_sum[r], res.count[r], a, ca, self.fitness_share)
                metrics[f"es/{r}/attack_transitions"] = float(
                    (ca[member_idx[r]] / res.count[r][member_idx[r]].clamp_min(1)).mean())
            fit = rw.role_reward(
                self.cfg.reward, r, score[:, None], None, res.pos, res.present,
                int(self.ds.n_predators), self.arena.dist_scale,
            )
            if self.school is not None and r in self.school.roles:  # critic.school: the school as a whole
                school = self.school.member_score(res.pos, res.heading, res.present).to(fit)
                metrics[f"es/{r}/school_score"] = float(school[member_idx[r]].mean())
                fit = fit + self.school.weight * school
            if r in self.null_fitness:  # null control: what ES does with no signal (a random walk)
                fit = torch.randn(fit.shape, generator=self.g_cpu).to(fit)
            # which term ranks the members: the spread of the critic's part and of the BC term
            metrics[f"es/{r}/critic_fitness_std"] = float(fit[member_idx[r]].std())
            if bc_w[r] > 0:  # the BC loss kept during training (issue "Learn the chase", lever 5)
                mse = self.population_bc_mse(r, params[r], bc_idx)
                metrics[f"es/{r}/bc_mse"] = float(mse[member_idx[r]].mean())
                metrics[f"es/{r}/bc_fitness_std"] = float((bc_w[r] * mse[member_idx[r]]).std())
                fit = fit - bc_w[r] * mse
            finite(f"{r} ES reward", fit[member_idx[r]], gen)
            self.es, infos = es_mod.tell_population(self.es, pop, {r: fit}, clip=clip, roles=(r,))
            for key, info in infos.items():
                self.policies[r].set_flat(key.split("/")[1], self.es[key].theta)
                metrics[f"es/{key}/step_norm"] = info.step_norm
                metrics[f"es/{key}/raw_step_norm"] = info.raw_step_norm
                metrics[f"es/{key}/reward_diff_std"] = info.reward_diff_std
                metrics[f"es/{key}/sigma"] = self.es[key].sigma
                metrics[f"es/{key}/lr"] = self.es[key].lr
            metrics[f"es/{r}/reward_mean"] = float(fit[member_idx[r]].mean())
        return metrics

    def population_bc_mse(self, role: str, params: tuple, idx: torch.Tensor) -> torch.Tensor:
        """BC mean squared error ``[P]`` of every population member (:func:`grad_update.population_bc_mse`)."""
        share = self.bc_share.get(role)  # trainer.stratify.bc_share
        att = (None if share is None else
               AttackFrames(share, self.attack_radius, float(self.arena.dist_scale), role))
        return grad_update.population_bc_mse(self.policies[role], params, self.ds.roles[role], idx,
                                             self.device, att)

    # -- one generation ------------------------------------------------------------------
    def generation_step(self, evaluator=None) -> tuple[dict, dict]:
        """One generation. Returns its metrics and the snapshot of the rollout policies taken
        at its start: the weights that collected (and so were scored on) this generation's
        windows — the weights ``best.pt`` must hold (issue "scored = saved")."""
        gen = self.generation
        t0 = t_gen = time.perf_counter()
        snap = {"policies": self.snapshot(), "g_cpu": self.g_cpu.get_state(), "g_dev": self.g_dev.get_state()}
        metrics = {}
        long = getattr(evaluator, "long", None)
        if long is not None and long.due(gen, self.M - 1):
            # the snapshot's weights, own random streams: training is the same with it on or off
            metrics.update(long.evaluate(self.rollout_policies()))
            for r in long.to_freeze(metrics, self.freeze_streak, self.frozen):
                self.freeze(r, gen)
                print(f"[gail] generation {gen}: {r} stopped (train.long_eval.freeze_ratio="
                      f"{long.freeze_ratio}: long-horizon ratio "
                      f"{metrics[f'long/{r}/feat_sinkhorn_band_ratio']:.3f}, "
                      f"{long.freeze_after} evaluation(s) in a row)")
            if long.freezing:
                metrics.update({f"long/{r}/frozen": float(r in self.frozen) for r in self.roles})
            t0 = time.perf_counter()
            metrics["perf/long_eval_seconds"] = t0 - t_gen
        col = self.collect_policy()                                  # line 5
        t1 = time.perf_counter()
        metrics.update(self.update_critics(col.windows, gen))        # lines 6-11
        if self.school is not None:
            metrics.update(self.update_school(col, gen))
        t2 = time.perf_counter()
        if self.updater is not None and set(self.grad_roles) - set(self.frozen):  # lines 12-13
            metrics.update(self.updater.step())                      # trainer.roles (ppo/bptt)
        if set(self.es_roles) - set(self.frozen):
            metrics.update(self.es_step(gen, col))                   # the other roles: ES
        t3 = time.perf_counter()
        # where a generation's time goes (benchmarks/README.md "ES generation phases")
        metrics.update({"perf/collect_seconds": t1 - t0, "perf/critic_seconds": t2 - t1,
                        "perf/update_seconds": t3 - t2})
        for r, e in self.emas.items():                               # line 14
            if r not in self.frozen:
                stab.ema_update(e, gen, self.stab.ema_start, self.stab.ema_every)
        if "param_decay" in self.stab and self.es_roles:             # line 15
            self.es = stab.param_decay(self.es, float(self.cfg.train.gamma))
        sw = swarm_means(col.pos[:, 1:], col.heading[:, 1:], col.present[:, 1:], int(self.ds.n_predators))
        metrics.update({f"rollout/{k}": v for k, v in sw.items()})
        if evaluator is not None:
            metrics.update(evaluator.rollout_metrics(col))
        pe = int(self.cfg.train.performance_eval)
        if evaluator is not None and (gen % pe == 0 or gen == self.M - 1):
            # its own stream per generation, so re-scoring best.pt reproduces the value
            metrics.update(evaluator.evaluate(col, generator(int(self.cfg.seed), f"eval/gen{gen}")))
        t4 = time.perf_counter()
        metrics["perf/gen_seconds"] = t4 - t_gen
        metrics["perf/metrics_seconds"] = t4 - t3
        metrics["ema/active"] = float(any(stab.ema_ready(e) for e in self.emas.values()))
        return metrics, snap

    def best_key(self, metrics: dict) -> float:
        """Selection score of a generation (lower is better): the worst role's
        ``train.select_on`` metric relative to its band, ``inf`` when not evaluated. A bare
        name (``feat_sinkhorn``) is the in-run ``eval/`` curve; ``long/feat_sinkhorn`` the
        long-horizon one (:mod:`ppgail.train.long_eval`)."""
        key = str(self.cfg.train.get("select_on", "feat_sinkhorn"))
        name = key if "/" in key else f"eval/{key}"
        return float(metrics.get(f"{name}_band_ratio", math.inf))
