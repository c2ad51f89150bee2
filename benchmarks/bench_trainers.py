"""Policy-update throughput of the GAIL trainers at thesis scale (1 predator + 32 prey).

For each trainer and thread count this measures one iteration of the trainer's policy
update with the per-agent reward of a frozen encoder + critic (random weights of the
configured widths: timing only):

* ``ppo``: :meth:`ppgail.train.ppo.PPOTrainer.step` (collect ``worlds x horizon`` steps,
  score, TorchRL GAE, ``epochs`` of clipped-PPO minibatches) with ``conf/trainer/ppo.yaml``;
* ``bptt``: :meth:`ppgail.train.bptt.BPTTTrainer.step` (``worlds x horizon`` steps with an
  update every ``bptt_steps``) with ``conf/trainer/bptt.yaml``;
* ``es``: the batched population rollout + scoring of one ES generation
  (:func:`ppgail.sim.rollout.evaluate_population` with ``P = 4 x num_perturbations``
  members, ``train.episodes`` episodes, ``train.pert_steps`` steps), *not* the EMA rollout,
  critic updates and ES tell (see ``bench_gail.py`` for a whole generation).

``s_per_iter`` is the best wall time of ``--iters`` timed iterations after one warm-up,
``cpu_s_per_iter`` the process CPU time of that iteration (all threads; on a shared machine
wall >> CPU means the process waited for a core). ``agent_transitions_per_s`` counts every agent's transition that the iteration generated
(``worlds x horizon x 33``, for ES ``P x episodes x steps x 33``). The critic update of the
GAIL core is not included for any trainer. Start states are random (square of side 20).

    PYTHONPATH=src .venv/bin/python benchmarks/bench_trainers.py [--trainers ppo bptt es]
        [--threads 1 2] [--device cpu|cuda] [--iters 3] [--policy-hidden 64 32 16]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch

from ppgail.config import compose
from ppgail.models.critic import Critic
from ppgail.models.encoder import TransitionEncoder
from ppgail.models.policy import ModularPolicy
from ppgail.seeding import generator
from ppgail.sim.arena import Arena
from ppgail.sim.rollout import Windows, evaluate_population

N_PREY = 32


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _setup(trainer: str, device: torch.device, hidden):
    ov = ["tracker=none", "expert=couzin_predator_prey"]
    with tempfile.TemporaryDirectory() as root:
        try:  # the trainer group is in the defaults list once the GAIL core has it
            cfg = compose([f"trainer={trainer}", *ov], root=root)
        except Exception:  # noqa: BLE001 - hydra raises several types here
            cfg = compose([f"+trainer={trainer}", *ov], root=root)
    arena = Arena.from_cfg(cfg.env, N_PREY, 1, device=device)
    torch.manual_seed(0)  # benchmark script: module init only
    h = tuple(hidden) if hidden else tuple(cfg.policy.hidden)
    pols = {"predator": ModularPolicy(4, h).to(device), "prey": ModularPolicy(5, h).to(device)}
    enc = {r: TransitionEncoder.from_cfg(cfg.encoder, f).to(device).freeze()
           for r, f in (("predator", 4), ("prey", 5))}
    crit = {r: Critic(e.out_dim, tuple(cfg.critic.hidden)).to(device) for r, e in enc.items()}
    for c in crit.values():
        c.requires_grad_(False)

    def reward_fn(win: dict[str, Windows]):
        return {r: (crit[r](enc[r](w.x, w.mask, w.agent_mask)),
                    w.agent_mask[:, 1:] & w.agent_mask[:, :-1]) for r, w in win.items()}

    def init_fn(n, g):
        return arena.random_state((n,), 20.0, g)

    return cfg, arena, pols, reward_fn, init_fn


def bench(trainer: str, threads: int, device: torch.device, iters: int, hidden) -> dict:
    torch.set_num_threads(threads)
    cfg, arena, pols, reward_fn, init_fn = _setup(trainer, device, hidden)
    g = generator(0, f"bench/{trainer}", device)
    if trainer == "ppo":
        from ppgail.train.ppo import PPOTrainer

        tr = PPOTrainer(arena, pols, reward_fn, init_fn, cfg.trainer, g)
        work = int(cfg.trainer.worlds) * int(cfg.trainer.horizon) * arena.n_agents
        run = tr.step
        shape = {k: cfg.trainer[k] for k in ("worlds", "horizon", "epochs", "minibatch")}
    elif trainer == "bptt":
        from ppgail.train.bptt import BPTTTrainer

        tr = BPTTTrainer(arena, pols, reward_fn, init_fn, cfg.trainer, g)
        work = int(cfg.trainer.worlds) * int(cfg.trainer.horizon) * arena.n_agents
        run = tr.step
        shape = {k: cfg.trainer[k] for k in ("worlds", "horizon", "bptt_steps")}
    else:
        p = 4 * int(cfg.es.num_perturbations)
        e, steps, length = int(cfg.train.episodes), int(cfg.train.pert_steps), int(cfg.windows.length)
        init = init_fn(e, g)

        def score_fn(win, pp):
            with torch.no_grad():
                out = reward_fn(win)
            return {r: (s.view(pp, -1).sum(1), v.view(pp, -1).sum(1).float())
                    for r, (s, v) in out.items()}

        def run():
            evaluate_population(arena, pols, {}, init, steps, length, score_fn, p, g)

        work = p * e * steps * arena.n_agents
        shape = {"population": p, "episodes": e, "pert_steps": steps}
    run()  # warm-up (and torchrl's first-call setup)
    _sync(device)
    times, cpu = [], []
    for _ in range(iters):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        _sync(device)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    sec = min(times)
    return {"trainer": trainer, "threads": threads, "device": str(device), **shape,
            "policy_hidden": list(pols["prey"].hidden), "s_per_iter": round(sec, 4),
            "s_per_iter_median": round(sorted(times)[len(times) // 2], 4),
            "cpu_s_per_iter": round(min(cpu), 4),  # process CPU time (all threads)
            "agent_transitions": work, "agent_transitions_per_s": round(work / sec, 1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trainers", nargs="+", default=["ppo", "bptt", "es"])
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--policy-hidden", nargs="+", type=int, default=None)
    a = ap.parse_args(argv)
    dev = torch.device(a.device)
    rows = []
    for t in a.trainers:
        for th in a.threads:
            row = bench(t, th, dev, a.iters, a.policy_hidden)
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


if __name__ == "__main__":
    main()
