"""The gradient trainers' side of the GAIL core (``trainer=ppo|bptt``): their per-agent
reward and how they are built from a :class:`ppgail.train.gail.GailTrainer` (``tr``), and the
BC error of a whole ES population (``train.bc_weight``)."""

from __future__ import annotations

import torch

from ppgail.config import role_weights
from ppgail.models.critic import stratum_weights
from ppgail.seeding import generator, seeded
from ppgail.sim.rollout import initial_state
from ppgail.train import relational


def reward_fn(tr):
    """``fn({role: Windows}) -> {role: (reward [B, T-1, A_r], valid)}``: each agent's
    critic score of its own transition (differentiable, for ``bptt``), plus for
    ``reward=shaped`` the per-agent §5.4 terms: ``lambda_avoid x`` the prey's range to
    the predator and ``-lambda_attack x`` the predator's range to its nearest prey (the
    relational range, in the feature scaling)."""
    base = relational.critic_reward_fn(tr.encoders, tr.critics, int(tr.ds.n_predators),
                                       tr.critic_modes)
    rcfg = tr.cfg.reward
    shaped = str(rcfg.get("mode", "mean")) == "shaped" and int(tr.ds.n_predators) > 0

    def fn(win):
        out = base(win)
        if not shaped:
            return out
        for r, (score, valid) in list(out.items()):
            lam = float(rcfg.get("lambda_avoid" if r == "prey" else "lambda_attack", 0.0))
            if lam:
                feats, fv = relational.relational_features(win[r], r, int(tr.ds.n_predators))
                sign = 1.0 if r == "prey" else -1.0
                out[r] = (score + sign * lam * feats[..., 2], valid & fv)
        return out

    return fn


def make_updater(tr):
    from ppgail.train.bc import tobit_scale
    from ppgail.train.bptt import BPTTTrainer, expert_bc_fn

    for r in tr.grad_roles:  # the ES roles (trainer.roles) keep their weights out of autograd
        tr.policies[r].requires_grad_(True)
    tcfg = tr.cfg.trainer
    bc_w = role_weights(tcfg.get("bc_weight"), tr.roles, "trainer.bc_weight")
    bc_fn = (expert_bc_fn(tr.ds, int(tcfg.get("bc_batch", 16)), share=tr.bc_share,
                          radius=tr.attack_radius, dist_scale=tr.arena.dist_scale,
                          loss=str(tr.cfg.bc.get("loss", "mse")),
                          scales={r: tobit_scale(tr.cfg, r) for r in tr.roles})
             if any(bc_w[r] > 0 for r in tr.grad_roles) else None)

    def init_fn(n: int, _g):
        return initial_state(tr.ds, tr.start_indices(n), tr.device)

    g = generator(int(tr.cfg.seed), f"trainer/{tr.trainer_name}", tr.device)
    if tr.trainer_name == "ppo":
        from ppgail.train.ppo import PPOTrainer

        cls = PPOTrainer
    else:
        cls = BPTTTrainer
    # value networks are initialised inside: under a named seed, not the global RNG
    return seeded(int(tr.cfg.seed), f"trainer/{tr.trainer_name}/init",
                  lambda: cls(tr.arena, tr.policies, tr.reward_fn(), init_fn, tcfg, g, bc_fn))


def population_bc_mse(policy, params: tuple, t, idx: torch.Tensor, device, attack=None) -> torch.Tensor:
    """BC mean squared error ``[P]`` of every population member's deterministic action
    (``params = (pin [P, D], an [P, D])``) against the expert action on the first frame of
    the expert windows ``idx`` of role tensors ``t``. ``attack`` (a
    :class:`ppgail.train.bc.AttackFrames`, ``trainer.stratify.bc_share``): the stratified mean
    over attack frames and the others (the plain mean when the batch holds one kind)."""
    from ppgail.train.bc import target_actions

    idx = idx.to(t.x.device)
    x = t.x[idx][:, :1].to(device).float()                      # [B, 1, A, N, F+1]
    m, am = t.mask[idx][:, :1].to(device), t.agent_mask[idx][:, :1].to(device)
    target, valid = target_actions(x, m, am)                      # [B, 1, A]
    p = params[0].shape[0]
    xs = x[..., :-1].unsqueeze(0).expand(p, *x[..., :-1].shape)
    ms = m.unsqueeze(0).expand(p, *m.shape)
    with torch.no_grad():
        pred = policy.population_forward(params[0], params[1], xs, ms, deterministic=True)
    se = ((pred - target.unsqueeze(0)) ** 2).flatten(1)
    if attack is not None:
        w = stratum_weights(valid, attack.frames(x[..., :-1], m), attack.share)
        if w is not None:
            return (se * w.flatten().to(se.dtype)).sum(1)
    v = valid.unsqueeze(0).float()
    return (se * v.flatten(1)).sum(1) / v.sum().clamp_min(1.0)
