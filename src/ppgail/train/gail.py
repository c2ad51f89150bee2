"""Co-evolutionary GAIL, thesis Algorithm 1 (§5), with the stabilisers of §4.5 and the
metrics of §4.6. ``run(cfg)`` is the job behind ``python train.py``.

Algorithm 1, line by line, as implemented here:

1. BC pretraining when ``stabiliser`` includes ``bc_pretrain`` (:func:`stabilisers.bc_pretrain`);
2. frozen transition encoders, one per role (loaded from ``paths.encoder`` or trained once
   with ``ppgail.train.vicreg``);
3. EMA policies (``ema``: initialised after ``start`` generations, updated every ``every``-th);
4. for each generation:
5.   the EMA policies (the online ones before the EMA starts, or without ``ema``) roll out
     ``train.init_steps`` steps from ``train.init_episodes`` expert initial states; the
     generated frames are cut into windows of ``windows.length`` with the expert's stride;
6-11. ``critic.<role>.balance`` WGAN-GP updates of each role's critic (RMSProp), predator
     first; with ``disc_noise`` Gaussian noise of std ``critic.<role>.noise`` (linearly decayed
     to 0 by ``until_fraction`` of training) on the state channels of both batches;
12-13. ES (``ppgail.train.es``): PIN and AN of every trained role are perturbed
     (``es.num_perturbations`` mirrored pairs each), ALL candidates are evaluated in one
     batched arena rollout of ``train.pert_steps`` steps from ``train.episodes`` shared expert
     initial states (``ppgail.train.rollout``), the fitness is the role's critic score
     (``reward=mean``) or the shaped reward (``reward=shaped``); the predator's step is
     applied first, then the prey's (``es_clip`` bounds each step);
14.  EMA update;
15.  ``param_decay``: ES lr and sigma times ``train.gamma``.

Prey-only experts have no predator: only the prey side exists and is trained.

``discriminator=per_role`` (default, the thesis): one encoder + critic per role, each role's
fitness is its own critic's score. ``discriminator=joint``: ONE critic on the concatenation,
per transition, of the predator's embedding and the mean of the prey embeddings
(``[z_t, dz_t]`` of each role's frozen encoder), trained with the ``critic.prey`` settings;
its score is the fitness of both roles (needs a predator-prey expert).

Metrics (to the tracker, step = generation; names in README "Training (GAIL)") are
buffered and flushed right after each checkpoint is written, so a killed run resumed with
``resume=true`` continues the same MLflow run with every generation logged exactly once.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from ppgail.config import active_stabilisers, setup_job, to_container
from ppgail.metrics import distribution as dist
from ppgail.metrics.swarm import swarm_metrics
from ppgail.sim.arena import Arena
from ppgail.train import es as es_mod
from ppgail.train import rewards as rw
from ppgail.train import stabilisers as stab
from ppgail.train.rollout import (
    Windows,
    collect,
    evaluate_population,
    initial_state,
    roles_of,
)

SUBMODULES = ("pin", "an")


class NonFiniteError(FloatingPointError):
    """A NaN/inf in rewards or losses: the run stops, the last good checkpoint is kept."""


# ------------------------------------------------------------------------------------------
# inputs: expert data, encoders
# ------------------------------------------------------------------------------------------
def ensure_expert(cfg: DictConfig, device: torch.device):
    """The expert dataset ``paths.tensors``; generated on first use through the simulate
    (Couzin experts) and tensors stages (the one implementation: ``ppgail.stages.inputs``)."""
    from ppgail.stages.inputs import expert_dataset

    return expert_dataset(cfg, device)


def ensure_encoders(cfg: DictConfig, ds, device: torch.device) -> dict:
    """Frozen per-role transition encoders (Algorithm 1 line 2): ``paths.encoder`` when it
    exists, else trained once with VICReg (``ppgail.train.vicreg``, which writes it)."""
    from ppgail.train import vicreg

    path = Path(cfg.paths.encoder)
    if path.exists():
        encoders = vicreg.load_encoders(path, ds=ds, device=device)
    else:
        ecfg = cfg
        epochs = cfg.train.get("encoder_epochs")
        if epochs is not None:  # the first-use budget of this job (the encoder stage uses encoder.epochs)
            ecfg = cfg.copy()
            OmegaConf.set_struct(ecfg, False)
            ecfg.encoder.epochs = int(epochs)
        print(f"[gail] no encoders at {path}: training them with VICReg first "
              f"({int(ecfg.encoder.epochs)} epochs, §4.2.2)")
        encoders = vicreg.train_encoders(ecfg, ds, device=device)
    return {r: e.to(device).freeze() for r, e in encoders.items()}


# ------------------------------------------------------------------------------------------
# small helpers
# ------------------------------------------------------------------------------------------
def _finite(name: str, value, generation: int) -> None:
    t = torch.as_tensor(value)
    if not bool(torch.isfinite(t).all()):
        raise NonFiniteError(f"non-finite {name} at generation {generation}")


def _valid(agent_mask: torch.Tensor) -> torch.Tensor:
    """Transitions ``[B, T-1, A]`` whose both frames have the focal agent present."""
    return agent_mask[:, 1:] & agent_mask[:, :-1]


def run_key(cfg: DictConfig) -> str:
    """Stable name of this run's directory: ``run_name`` or the expert plus a hash of the
    config (without resume/threads/device/tracker), so ``resume=true`` finds it again."""
    c = to_container(cfg)
    for k in ("resume", "threads", "device", "tracker", "paths", "evaluate", "run_id", "checkpoint"):
        c.pop(k, None)
    h = hashlib.sha1(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:10]
    if cfg.get("run_name"):
        return str(cfg.run_name)
    return f"{cfg.expert.name}-{h}"


def run_dir(cfg: DictConfig) -> Path:
    if cfg.train.get("run_dir"):
        return Path(cfg.train.run_dir)
    return Path(cfg.paths.gail) / run_key(cfg)


def _save(path: Path, state: dict, cfg: DictConfig, meta: dict) -> None:
    from ppgail.models.checkpoint import save_checkpoint

    save_checkpoint(path, state, to_container(cfg), meta)


def _load(path: Path) -> dict:
    from ppgail.models.checkpoint import load_checkpoint

    return load_checkpoint(path, None)


# ------------------------------------------------------------------------------------------
# the trainer
# ------------------------------------------------------------------------------------------
@dataclass
class Summary:
    """What a run ends with (also written as ``summary.json``)."""

    run_dir: str
    run_id: str | None
    generations: int
    final: dict = field(default_factory=dict)
    best: dict = field(default_factory=dict)
    baseline: dict = field(default_factory=dict)
    within_band: dict = field(default_factory=dict)
    best_generation: int | None = None

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class GailTrainer:
    """State and steps of Algorithm 1 (see the module docstring)."""

    def __init__(self, cfg: DictConfig, ds, encoders: dict, device: torch.device):
        from ppgail.models.critic import Critic
        from ppgail.models.policy import ModularPolicy

        self.cfg, self.ds, self.device = cfg, ds, device
        self.roles = roles_of(int(ds.n_predators))
        self.stab = stab.Stabilisers.from_cfg(cfg)
        self.mode = str(cfg.discriminator.mode)
        if self.mode not in ("per_role", "joint"):
            raise ValueError(f"discriminator.mode must be per_role or joint, got {self.mode!r}")
        if self.mode == "joint" and "predator" not in self.roles:
            raise ValueError("discriminator=joint needs a predator-prey expert (the prey-only expert has one role)")
        self.T = int(ds.roles[self.roles[0]].x.shape[1])
        self.M = int(cfg.train.num_generations)
        self.arena = Arena.from_cfg(cfg.env, int(ds.n_prey), int(ds.n_predators), device)
        self.encoders = encoders
        from ppgail.train.vicreg import flag_channel

        self.flag = {r: flag_channel(ds.roles[r].channels[: ds.roles[r].x.shape[-1] - 1]) for r in self.roles}
        self.policies = {
            r: ModularPolicy.from_cfg(cfg.policy, int(ds.roles[r].x.shape[-1]) - 1).to(device)
            for r in self.roles
        }
        if "bc_pretrain" in self.stab:
            stab.bc_pretrain(cfg, ds, self.policies, device)
        for p in self.policies.values():
            p.requires_grad_(False)
        # critics: one per role, or one joint critic keyed "joint"
        self.critic_keys = self.roles if self.mode == "per_role" else ("joint",)
        self.critics, self.optims = {}, {}
        for k in self.critic_keys:
            in_dim = self._critic_in_dim(k)
            c = Critic(in_dim, tuple(cfg.critic.hidden)).to(device)
            self.critics[k] = c
            self.optims[k] = torch.optim.RMSprop(c.parameters(), lr=float(self._critic_cfg(k).lr))
        self.es = {
            f"{r}/{m}": es_mod.init_state(
                self.policies[r].get_flat(m).to(device),
                float(cfg.es[r].lr),
                float(cfg.es[r].sigma),
                int(cfg.es.num_perturbations),
                bool(cfg.es.get("rank_normalise", True)),
            )
            for r in self.roles
            for m in SUBMODULES
        }
        self.emas = (
            {r: stab.make_ema(self.policies[r], self.stab.ema_beta) for r in self.roles}
            if "ema" in self.stab
            else {}
        )
        self.g_cpu = torch.Generator().manual_seed(int(cfg.seed))
        self.g_dev = torch.Generator(device=device).manual_seed(int(cfg.seed) + 1)
        self.generation = 0
        self.best = {"score": math.inf, "generation": None, "values": {}}
        self.baseline: dict = {}
        self.mmd_bw: dict[str, float] = {}
        self.pending: list[tuple[int, dict]] = []
        self.last: dict = {}
        # evaluation batch size: as large as train.eval_batch allows with disjoint expert halves
        self.n_expert = int(ds.roles[self.roles[0]].x.shape[0])
        init_eps = int(cfg.train.get("init_episodes", cfg.train.episodes))
        stride = int(cfg.windows.get("stride", 1))
        n_pol = init_eps * ((int(cfg.train.init_steps) - self.T) // stride + 1)
        self.n_eval = min(int(cfg.train.eval_batch), n_pol, self.n_expert // 2)
        if self.n_eval < 2:
            raise ValueError(
                f"the distribution metrics need >= 2 windows per batch, got {self.n_eval} "
                f"(expert windows: {self.n_expert}, policy windows per generation: {n_pol}); "
                "generate more expert data or raise train.init_steps / train.init_episodes"
            )

    # -- configuration per critic ---------------------------------------------------------
    def _critic_cfg(self, key: str):
        return self.cfg.critic["prey" if key == "joint" else key]

    def _critic_in_dim(self, key: str) -> int:
        if key == "joint":
            return sum(self._embed_dim(r) for r in self.roles)
        return self._embed_dim(key)

    def _embed_dim(self, role: str) -> int:
        return int(self.encoders[role].out_dim)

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

    def critic_input(self, key: str, h: dict, am: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Critic input and validity for critic ``key`` from per-role embeddings ``h`` and
        agent masks ``am``: per role ``[B, T-1, A_r, 2z]``; joint ``[B, T-1, 1, 2z_pred + 2z_prey]``."""
        if key != "joint":
            return h[key], _valid(am[key])
        vy = _valid(am["prey"]).float()[..., None]
        prey = (h["prey"] * vy).sum(2, keepdim=True) / vy.sum(2, keepdim=True).clamp_min(1.0)
        valid = _valid(am["predator"]) & (vy.sum(2) > 0)
        return torch.cat([h["predator"], prey], -1), valid

    def scores(self, win: dict[str, Windows], noise: dict | None = None) -> dict:
        """Critic scores ``{key: (score [B, T-1, A'], valid)}`` of windows of every role."""
        noise = noise or {}
        h = {r: self.encode(r, win[r], noise.get(r, 0.0)) for r in self.roles}
        am = {r: win[r].agent_mask for r in self.roles}
        out = {}
        with torch.no_grad():
            for k in self.critic_keys:
                x, v = self.critic_input(k, h, am)
                out[k] = (self.critics[k](x), v)
        return out

    # -- Algorithm 1 line 5 ---------------------------------------------------------------
    def rollout_policies(self) -> dict:
        """The EMA policies once the EMA holds weights, else the online policies."""
        return {
            r: (self.emas[r].ema_model if stab.ema_ready(self.emas.get(r)) else self.policies[r])
            for r in self.roles
        }

    def expert_windows(self, role: str, idx: torch.Tensor) -> Windows:
        w = self.ds.roles[role]
        idx = idx.to(w.x.device)
        return Windows(
            w.x[idx][..., :-1].to(self.device).float(),
            w.mask[idx].to(self.device),
            w.agent_mask[idx].to(self.device),
        )

    def collect_policy(self):
        c = self.cfg.train
        idx = self.ds.sample("train", int(c.get("init_episodes", c.episodes)), generator=self.g_cpu)
        init = initial_state(self.ds, idx, self.device)
        return collect(
            self.arena, self.rollout_policies(), init, int(c.init_steps), self.T,
            int(self.cfg.windows.get("stride", 1)), self.g_dev,
        )

    # -- Algorithm 1 lines 6-11 ----------------------------------------------------------
    def update_critics(self, policy_win: dict[str, Windows], gen: int) -> dict:
        from ppgail.models.critic import critic_loss

        metrics = {}
        bs = int(self.cfg.critic.batch_size)
        for k in self.critic_keys:  # predator first (roles are ordered predator, prey)
            ccfg = self._critic_cfg(k)
            std = (
                stab.disc_noise_std(float(ccfg.noise), gen, self.M, self.stab.noise_until_fraction)
                if "disc_noise" in self.stab
                else 0.0
            )
            critic, opt = self.critics[k], self.optims[k]
            rows = []
            for _ in range(int(ccfg.balance)):
                e_idx = self.ds.sample("train", bs, generator=self.g_cpu)
                p_idx = torch.randint(len(policy_win[self.roles[0]]), (bs,), generator=self.g_cpu)
                roles = self.roles if k == "joint" else (k,)
                he, hp, ame, amp = {}, {}, {}, {}
                for r in roles:
                    ew = self.expert_windows(r, e_idx)
                    pw = policy_win[r].index(p_idx.to(policy_win[r].x.device))
                    he[r], ame[r] = self.encode(r, ew, std), ew.agent_mask
                    hp[r], amp[r] = self.encode(r, pw, std), pw.agent_mask
                xe, ve = self.critic_input(k, he, ame)
                xp, vp = self.critic_input(k, hp, amp)
                # eq. 13: the critic minimises E[D(policy)] - E[D(expert)] + lambda_gp * GP (eq. 12)
                loss, st = critic_loss(critic, xe, xp, float(ccfg.lambda_gp), ve, vp, self.g_dev)
                _finite(f"critic/{k} loss", loss.detach(), gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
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
            })
        return metrics

    # -- Algorithm 1 lines 12-13 ---------------------------------------------------------
    def ask_population(self) -> tuple[dict, dict, list, int]:
        """ES ``ask`` for every submodule: population parameters ``{role: (pin [P, Dp],
        an [P, Da])}`` where block ``b`` (rows ``2n*b .. 2n*(b+1)``) perturbs submodule
        ``blocks[b]`` and every other submodule keeps its current parameters; also the
        members perturbing each role and ``P``."""
        n = int(self.cfg.es.num_perturbations)
        blocks = [(r, m) for r in self.roles for m in SUBMODULES]
        pop = 2 * n * len(blocks)
        params = {}
        for r in self.roles:
            params[r] = [self.es[f"{r}/{m}"].theta.expand(pop, -1).clone() for m in SUBMODULES]
        members = {r: [] for r in self.roles}
        for b, (r, m) in enumerate(blocks):
            key = f"{r}/{m}"
            self.es[key], cand = es_mod.ask(self.es[key], self.g_dev)
            params[r][SUBMODULES.index(m)][b * 2 * n : (b + 1) * 2 * n] = cand
            members[r].append(torch.arange(b * 2 * n, (b + 1) * 2 * n, device=self.device))
        member_idx = {r: torch.cat(v) for r, v in members.items()}
        return {r: tuple(v) for r, v in params.items()}, member_idx, blocks, pop

    def es_step(self, gen: int) -> dict:
        c = self.cfg.train
        n = int(self.cfg.es.num_perturbations)
        params, member_idx, blocks, pop = self.ask_population()
        idx = self.ds.sample("train", int(c.episodes), generator=self.g_cpu)
        init = initial_state(self.ds, idx, self.device)
        E = init.pos.shape[0]

        def score_fn(win: dict[str, Windows], p: int):
            # score each role only on the members that perturb that role (joint: all roles')
            out = {}
            for k in self.critic_keys:
                mem = member_idx[k] if k != "joint" else torch.arange(p, device=self.device)
                rows = (mem[:, None] * E + torch.arange(E, device=self.device)).reshape(-1)
                sub = {r: win[r].index(rows) for r in self.roles}
                s, v = self.scores(sub)[k]
                ssum = (s * v).reshape(len(mem), -1).sum(1)
                cnt = v.reshape(len(mem), -1).sum(1).float()
                full_s = torch.zeros(p, device=self.device)
                full_c = torch.zeros(p, device=self.device)
                full_s[mem], full_c[mem] = ssum, cnt
                for r in (self.roles if k == "joint" else (k,)):
                    out[r] = (full_s, full_c)
            return out

        res = evaluate_population(
            self.arena, self.policies, params, init,
            int(c.pert_steps), self.T, score_fn, pop, self.g_dev,
        )
        metrics = {}
        clip = (
            (lambda s, t: stab.es_clip(s, t, self.stab.clip_alpha)) if "es_clip" in self.stab else None
        )
        for r in self.roles:  # predator first, then prey (Algorithm 1 lines 12-13)
            mean = res.mean(r)
            fit_all = rw.role_reward(
                self.cfg.reward, r, mean[:, None], None, res.pos, res.present,
                int(self.ds.n_predators), self.arena.dist_scale,
            )
            _finite(f"{r} ES reward", fit_all[member_idx[r]], gen)
            for b, (rr, m) in enumerate(blocks):
                if rr != r:
                    continue
                key = f"{r}/{m}"
                fit = fit_all[b * 2 * n : (b + 1) * 2 * n]
                self.es[key], info = es_mod.tell(self.es[key], fit, clip=clip)
                self.policies[r].set_flat(m, self.es[key].theta)
                metrics[f"es/{key}/step_norm"] = info.step_norm
                metrics[f"es/{key}/raw_step_norm"] = info.raw_step_norm
                metrics[f"es/{key}/reward_diff_std"] = info.reward_diff_std
                metrics[f"es/{key}/sigma"] = self.es[key].sigma
                metrics[f"es/{key}/lr"] = self.es[key].lr
            metrics[f"es/{r}/reward_mean"] = float(fit_all[member_idx[r]].mean())
        return metrics

    # -- §4.6 metrics --------------------------------------------------------------------
    def _metric_pair(self, role: str, ew: Windows, pw: Windows, g: torch.Generator) -> dict:
        a_e = dist.pick_agents(ew.agent_mask, g)
        a_p = dist.pick_agents(pw.agent_mask, g)
        xe = dist.window_samples(ew.x, ew.mask, a_e)
        xp = dist.window_samples(pw.x, pw.mask, a_p)
        if role not in self.mmd_bw:  # fixed for the whole run, so every value uses one kernel
            bw = self.cfg.train.get("mmd_bandwidth")
            self.mmd_bw[role] = dist.median_bandwidth(xe, xe) if bw is None else float(bw)
        mmd = dist.mmd_rbf(xe, xp, self.mmd_bw[role])
        blur = float(self.cfg.train.get("sinkhorn_blur", 0.05))
        sk = dist.sinkhorn(
            dist.embedding_samples(self.encode(role, ew), a_e),
            dist.embedding_samples(self.encode(role, pw), a_p),
            blur,
        )
        return {"mmd": mmd, "sinkhorn": sk}

    def compute_baseline(self) -> dict:
        """§4.6: the metrics between two disjoint random expert batches of the policy batch's
        size, ``train.baseline_mc`` times; ``{role: {metric: Baseline}}``. The MMD bandwidth
        (median heuristic on the first expert batch, or ``train.mmd_bandwidth``) is fixed here
        for the whole run."""
        g = torch.Generator().manual_seed(int(self.cfg.seed) + 7)
        out = {}
        for r in self.roles:
            def metric(a, b, r=r):
                return self._metric_pair(r, self.expert_windows(r, a), self.expert_windows(r, b), g)

            out[r] = dist.mc_baseline(metric, self.n_expert, self.n_eval, int(self.cfg.train.baseline_mc), g)
        return out

    def evaluate(self, policy_win: dict[str, Windows]) -> dict:
        metrics = {}
        worst = 0.0
        for r in self.roles:
            e_idx = torch.randperm(self.n_expert, generator=self.g_cpu)[: self.n_eval]
            p_idx = torch.randperm(len(policy_win[r]), generator=self.g_cpu)[: self.n_eval]
            vals = self._metric_pair(r, self.expert_windows(r, e_idx), policy_win[r].index(p_idx.to(policy_win[r].x.device)), self.g_cpu)
            for k, v in vals.items():
                metrics[f"eval/{r}/{k}"] = v
            up = self.baseline[r]["sinkhorn"].upper
            worst = max(worst, vals["sinkhorn"] / up if up > 0 else math.inf)
        metrics["eval/sinkhorn_band_ratio"] = worst
        return metrics

    # -- one generation ------------------------------------------------------------------
    def generation_step(self) -> dict:
        gen = self.generation
        t0 = time.perf_counter()
        col = self.collect_policy()                                  # line 5
        metrics = self.update_critics(col.windows, gen)              # lines 6-11
        metrics.update(self.es_step(gen))                            # lines 12-13
        for e in self.emas.values():                                 # line 14
            stab.ema_update(e, gen, self.stab.ema_start, self.stab.ema_every)
        if "param_decay" in self.stab:                               # line 15
            self.es = stab.param_decay(self.es, float(self.cfg.train.gamma))
        sw = swarm_metrics(col.pos[:, 1:], col.heading[:, 1:], col.present[:, 1:], int(self.ds.n_predators))
        for k, v in sw.items():
            v = torch.nanmean(v.double())
            if torch.isfinite(v):
                metrics[f"rollout/{k}"] = float(v)
        pe = int(self.cfg.train.performance_eval)
        if gen % pe == 0 or gen == self.M - 1:
            metrics.update(self.evaluate(col.windows))
        metrics["perf/gen_seconds"] = time.perf_counter() - t0
        metrics["ema/active"] = float(any(stab.ema_ready(e) for e in self.emas.values()))
        return metrics

    # -- checkpoints ---------------------------------------------------------------------
    def state_dict(self, run_id: str | None) -> dict:
        return {
            "generation": self.generation,
            "run_id": run_id,
            "policies": {r: p.state_dict() for r, p in self.policies.items()},
            "emas": {r: e.state_dict() for r, e in self.emas.items()},
            "critics": {k: c.state_dict() for k, c in self.critics.items()},
            "optims": {k: o.state_dict() for k, o in self.optims.items()},
            "es": {k: s.state_dict() for k, s in self.es.items()},
            "rng": {
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
                "g_cpu": self.g_cpu.get_state(),
                "g_dev": self.g_dev.get_state(),
                "python": random.getstate(),
                "numpy": np.random.get_state(),
            },
            "best": self.best,
            "baseline": {r: {k: b.__dict__ for k, b in d.items()} for r, d in self.baseline.items()},
            "pending": self.pending,
            "last": self.last,
            "mmd_bandwidth": self.mmd_bw,
        }

    def load_state_dict(self, s: dict) -> None:
        self.generation = int(s["generation"])
        for r, p in self.policies.items():
            p.load_state_dict(s["policies"][r])
        for r, e in self.emas.items():
            if r in s["emas"]:
                st = s["emas"][r]
                if bool(st.get("initted", False)) and getattr(e, "ema_model", None) is None:
                    e.init_ema()
                e.load_state_dict(st, strict=False)
        for k, c in self.critics.items():
            c.load_state_dict(s["critics"][k])
        for k, o in self.optims.items():
            o.load_state_dict(s["optims"][k])
        self.es = {k: es_mod.ESState.from_state_dict(v, self.device) for k, v in s["es"].items()}
        rng = s["rng"]
        torch.set_rng_state(rng["torch"])
        if rng.get("cuda") is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda"])
        self.g_cpu.set_state(rng["g_cpu"])
        self.g_dev.set_state(rng["g_dev"])
        random.setstate(rng["python"])
        np.random.set_state(rng["numpy"])
        self.best = s["best"]
        self.baseline = {r: {k: dist.Baseline(**b) for k, b in d.items()} for r, d in s["baseline"].items()}
        self.pending = list(s.get("pending", []))
        self.mmd_bw = dict(s.get("mmd_bandwidth", {}))
        self.last = dict(s.get("last", {}))


# ------------------------------------------------------------------------------------------
# the job
# ------------------------------------------------------------------------------------------
def _flush(tracker, trainer: GailTrainer) -> None:
    for step, m in trainer.pending:
        tracker.log_metrics(m, step=step)
    trainer.pending = []


def _checkpoint(trainer: GailTrainer, rdir: Path, run_id, cfg, tracker) -> Path:
    """Atomically write ``last.pt`` (with the pending metrics in it), then flush the metrics."""
    path = rdir / "last.pt"
    _save(path, trainer.state_dict(run_id), cfg, {"kind": "gail", "generation": trainer.generation})
    _flush(tracker, trainer)
    st = trainer.state_dict(run_id)  # pending now empty: rewrite so a resume does not re-log
    _save(path, st, cfg, {"kind": "gail", "generation": trainer.generation})
    return path


def _save_best(trainer: GailTrainer, rdir: Path, cfg) -> Path:
    path = rdir / "best.pt"
    state = {
        "generation": trainer.generation,
        "policies": {r: p.state_dict() for r, p in trainer.rollout_policies().items()},
        "policy_kwargs": {r: p.init_kwargs() for r, p in trainer.policies.items()},
        "values": trainer.best["values"],
    }
    _save(path, state, cfg, {"kind": "gail_best", "generation": trainer.generation})
    return path


def _sweep_name(cfg: DictConfig) -> str | None:
    """``cfg.sweep`` or, inside a Hydra multirun, the sweep directory (one tag per sweep)."""
    if cfg.get("sweep"):
        return str(cfg.sweep)
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        if str(hc.mode) == "RunMode.MULTIRUN":
            return str(hc.sweep.dir)
    except (ValueError, AttributeError):
        pass
    return None


def _band_text(summary: Summary) -> str:
    lines = [f"  values at the best checkpoint (generation {summary.best_generation}, chosen by "
             "Sinkhorn relative to its band) and at the final generation:"]
    for r, vals in summary.best.items():
        b = summary.baseline.get(r, {})
        for k in ("sinkhorn", "mmd"):
            if k not in vals or k not in b:
                continue
            ok = "WITHIN" if vals[k] <= b[k]["mean"] + 2 * b[k]["std"] else "outside"
            lines.append(
                f"  {r:8s} {k:8s} final {summary.final.get(r, {}).get(k, float('nan')):.4g}  "
                f"best-ckpt {vals[k]:.4g}  expert band mean {b[k]['mean']:.4g} +/- 2x{b[k]['std']:.3g} "
                f"(<= {b[k]['mean'] + 2 * b[k]['std']:.4g}): {ok}"
            )
    return "\n".join(lines)


def run(cfg: DictConfig, callback=None) -> Summary:
    """Train co-evolutionary GAIL per ``cfg`` (Algorithm 1). ``callback(trainer, metrics)``
    runs after every generation (tests use it to simulate a kill)."""
    from tqdm.auto import tqdm

    from ppgail.data.schema import atomic_path
    from ppgail.tracking import make_tracker

    device = setup_job(cfg)
    ds = ensure_expert(cfg, device)
    encoders = ensure_encoders(cfg, ds, device)
    trainer = GailTrainer(cfg, ds, encoders, device)
    rdir = run_dir(cfg)
    rdir.mkdir(parents=True, exist_ok=True)
    last_path = rdir / "last.pt"
    run_id = None
    if bool(cfg.get("resume", False)):
        if last_path.exists():
            state = _load(last_path)["state"]
            trainer.load_state_dict(state)
            run_id = state["run_id"]
            print(f"[gail] resuming {rdir} at generation {trainer.generation} (MLflow run {run_id})")
        else:
            print(f"[gail] resume=true but no checkpoint at {last_path}: starting a new run")
    tracker = make_tracker(cfg)
    tags = {"run_dir": str(rdir), "stabilisers": ",".join(active_stabilisers(cfg)) or "none"}
    sweep = _sweep_name(cfg)
    if sweep:
        tags["sweep"] = sweep
    with tracker.start_run(cfg, stage="gail", run_id=run_id, tags=tags):
        run_id = tracker.run_id
        if trainer.pending:  # metrics written into the checkpoint but maybe not yet logged
            have = set(tracker.logged_steps("perf/gen_seconds"))
            trainer.pending = [(s, m) for s, m in trainer.pending if s not in have]
            _flush(tracker, trainer)
        if not trainer.baseline:
            trainer.baseline = trainer.compute_baseline()
            base = {}
            for r, d in trainer.baseline.items():
                for k, b in d.items():
                    base[f"baseline/{r}/{k}_mean"] = b.mean
                    base[f"baseline/{r}/{k}_std"] = b.std
            tracker.log_metrics(base, step=0)
            print("[gail] expert baseline (MC, disjoint expert batches of "
                  f"{trainer.n_eval} windows): " + ", ".join(f"{k}={v:.4g}" for k, v in base.items()))
        M = trainer.M
        bar = tqdm(total=M, initial=trainer.generation, desc=f"gail {cfg.expert.name}", unit="gen")
        try:
            while trainer.generation < M:
                gen = trainer.generation
                try:
                    m = trainer.generation_step()
                except NonFiniteError as e:
                    good = last_path if last_path.exists() else None
                    tracker.set_tags({"stopped": f"non-finite at generation {gen}"})
                    raise NonFiniteError(
                        f"{e}: stopping the run. The last good checkpoint is kept "
                        f"({good or 'none yet'}); lower es.<role>.lr / critic.<role>.lr or enable "
                        "stabilisers (es_clip, disc_noise), then resume=true"
                    ) from None
                trainer.pending.append((gen, m))
                trainer.last.update(m)
                if "eval/sinkhorn_band_ratio" in m and m["eval/sinkhorn_band_ratio"] < trainer.best["score"]:
                    trainer.best = {
                        "score": m["eval/sinkhorn_band_ratio"], "generation": gen,
                        "values": {k: v for k, v in m.items() if k.startswith("eval/")},
                    }
                    _save_best(trainer, rdir, cfg)
                trainer.generation = gen + 1
                if trainer.generation % int(cfg.train.checkpoint_every) == 0 or trainer.generation == M:
                    _checkpoint(trainer, rdir, run_id, cfg, tracker)
                post = {}
                for r in trainer.roles:
                    if f"eval/{r}/sinkhorn" in trainer.last:
                        post[f"{r[:4]}_sk"] = f"{trainer.last[f'eval/{r}/sinkhorn']:.3g}"
                    k = r if trainer.mode == "per_role" else "joint"
                    post[f"{k[:4]}_gap"] = f"{trainer.last.get(f'critic/{k}/gap', float('nan')):.3g}"
                post["s/gen"] = f"{m['perf/gen_seconds']:.1f}"
                bar.set_postfix(post)
                bar.update(1)
                if callback is not None:
                    callback(trainer, m)
        finally:
            bar.close()
        summary = _summarise(trainer, rdir, run_id)
        with atomic_path(rdir / "summary.json") as tmp:
            tmp.write_text(json.dumps(summary.to_dict(), indent=2, default=str))
        tracker.log_artifact(rdir / "summary.json")
        if (rdir / "best.pt").exists():
            tracker.log_artifact(rdir / "best.pt", artifact_path="checkpoints")
        for r, ok in summary.within_band.items():
            tracker.set_tags({f"within_band/{r}": str(ok)})
    print(f"\n[gail] done: {summary.generations} generations, run dir {rdir}")
    print(_band_text(summary))
    if str(cfg.tracker.get("_target_", "")).endswith("MlflowTracker"):
        uri = str(cfg.tracker.uri)
        how = "`make ui` -> http://127.0.0.1:5000"
        if Path(uri.removeprefix("sqlite:///")).resolve() != (Path.cwd() / "outputs/mlflow.db").resolve():
            how += f" (this store: `.venv/bin/mlflow ui --backend-store-uri {uri}`)"
        print(f"[gail] browse the run (MLflow run {run_id}): {how}")
    return summary


def _summarise(trainer: GailTrainer, rdir: Path, run_id) -> Summary:
    final = {r: {k: trainer.last[f"eval/{r}/{k}"] for k in ("mmd", "sinkhorn") if f"eval/{r}/{k}" in trainer.last}
             for r in trainer.roles}
    best = {r: {k: trainer.best["values"].get(f"eval/{r}/{k}") for k in ("mmd", "sinkhorn")
                if f"eval/{r}/{k}" in trainer.best["values"]} for r in trainer.roles}
    base = {r: {k: {"mean": b.mean, "std": b.std} for k, b in d.items()} for r, d in trainer.baseline.items()}
    within = {
        r: bool(best[r].get("sinkhorn", math.inf) <= trainer.baseline[r]["sinkhorn"].upper)
        for r in trainer.roles
    }
    return Summary(str(rdir), run_id, trainer.generation, final, best, base, within, trainer.best["generation"])


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg)
