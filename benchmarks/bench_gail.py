"""GAIL generation throughput: batched ES population rollout vs a naive per-perturbation loop.

For each configuration and thread count this measures, in one process:

* ``gen_s``: seconds of one full generation (``GailTrainer.generation_step``: EMA rollout,
  critic updates, ES ask + batched rollout + scoring + tell, swarm metrics; no MMD/Sinkhorn);
* ``rollout_s`` / ``rollout_gflops``: the batched population rollout alone
  (``ppgail.sim.rollout.evaluate_population`` with a zero score, i.e. arena + features +
  ``population_forward`` of both roles for all ``P`` members x ``E`` episodes), and its
  achieved GFLOP/s counting the PIN + AN matmul FLOPs (``ModularPolicy.matmul_flops``);
* ``naive_s``: the same rollout as a Python loop over the ``P`` members (``P = 1`` each, same
  code), timed on ``--naive-members`` members and scaled to ``P``; ``speedup = naive_s /
  rollout_s``.

Configurations:

* ``thesis``: Couzin predator-prey, 1 predator + 32 prey (33 agents), 64 perturbations per
  submodule (P = 4 submodules x 2 x 64 = 512), 100 perturbation steps (appendix C table 4),
  ``train.episodes`` episodes;
* ``default``: the embedded ``python train.py`` configuration (conf/train.yaml).

Weights are untrained (timing only); the expert data is a small simulated set in a temp dir.

    .venv/bin/python benchmarks/bench_gail.py [--configs thesis default] [--threads 1 2]
        [--device cpu|cuda] [--naive-members 16] [--pert-steps N (override, e.g. for a quick run)]
        [--episodes E] [--init-steps N] [--hidden 128 64 32 (the thesis' policy widths)]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch

from ppgail.config import compose
from ppgail.data.tensors import load_dataset
from ppgail.models.encoder import TransitionEncoder
from ppgail.sim.rollout import evaluate_population, initial_state
from ppgail.train.gail import GailTrainer

CONFIGS = {
    "thesis": ["experiment=thesis_couzin_predator_prey"],
    "default": ["lever=none", "trainer=es"],  # the ES default of sessions 1-29 (couzin_prey now picks PPO from BC)
}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _trainer(name: str, root: str, device: str, extra: list[str]) -> GailTrainer:
    from ppgail.stages import tensors

    ov = [*CONFIGS[name], "tracker=none", f"device={device}", "expert.episodes=2",
          "expert.max_steps=60", *extra]
    cfg = compose(ov, root=root)
    try:
        ds = load_dataset(cfg.paths.tensors, device)
    except Exception:  # noqa: BLE001 - not built yet
        tensors.run(cfg)
        ds = load_dataset(cfg.paths.tensors, device)
    enc = {r: TransitionEncoder.from_cfg(cfg.encoder, ds.roles[r].x.shape[-1] - 1).to(device).freeze()
           for r in ds.roles}
    return GailTrainer(cfg, ds, enc, torch.device(device))


def rollout_flops(tr: GailTrainer, pop: int, episodes: int, steps: int) -> int:
    n_agents = {"predator": tr.ds.n_predators, "prey": tr.ds.n_prey}
    total = 0
    for r in tr.roles:
        n_nb = tr.ds.roles[r].x.shape[3]
        total += tr.policies[r].matmul_flops(pop * episodes * n_agents[r] * n_nb)
    return total * steps


def bench(name: str, threads: int, device: str, root: str, naive_members: int, extra: list[str]) -> dict:
    torch.set_num_threads(threads)
    tr = _trainer(name, root, device, extra)
    dev = tr.device
    c = tr.cfg.train
    steps, T = int(c.pert_steps), tr.T
    from ppgail.train import es as es_mod

    tr.es, params, layout = es_mod.ask_population(tr.es, tr.roles, ('pin', 'an'), tr.g_dev)
    pop = layout.size
    init = initial_state(tr.ds, tr.ds.sample("train", int(c.episodes), generator=tr.g_cpu), dev)

    def zero_score(win, p):
        z = torch.zeros(p, device=dev)
        return {r: (z, z) for r in tr.roles}

    def batched():
        evaluate_population(tr.arena, tr.policies, params, init, steps, T, zero_score, pop, tr.g_dev)

    batched()  # warm-up
    _sync(dev)
    t0 = time.perf_counter()
    batched()
    _sync(dev)
    rollout_s = time.perf_counter() - t0

    k = min(naive_members, pop)
    _sync(dev)
    t0 = time.perf_counter()
    for p in range(k):
        one = {r: (pin[p : p + 1], an[p : p + 1]) for r, (pin, an) in params.items()}
        evaluate_population(tr.arena, tr.policies, one, init, steps, T, zero_score, 1, tr.g_dev)
    _sync(dev)
    naive_s = (time.perf_counter() - t0) * pop / k

    tr.generation = 1
    _sync(dev)
    t0 = time.perf_counter()
    m, _ = tr.generation_step(None)  # no evaluator: no MMD/Sinkhorn inside the timed generation
    _sync(dev)
    gen_s = time.perf_counter() - t0
    flops = rollout_flops(tr, pop, int(c.episodes), steps)
    return {
        "config": name, "device": device, "threads": threads, "agents": tr.ds.n_agents,
        "population": pop, "episodes": int(c.episodes), "pert_steps": steps,
        "gen_s": round(gen_s, 3), "rollout_s": round(rollout_s, 3),
        "rollout_gflops": round(flops / rollout_s / 1e9, 2),
        "naive_s": round(naive_s, 2), "naive_members_timed": k,
        "speedup": round(naive_s / rollout_s, 1),
        # the generation's phases (GailTrainer.generation_step's perf/* metrics): the ES
        # update is the population rollout + scoring; the rest is the "remainder"
        "score_s": round(m["perf/score_seconds"], 3), "collect_s": round(m["perf/collect_seconds"], 3),
        "critic_s": round(m["perf/critic_seconds"], 3),
        "remainder_s": round(gen_s - (m["perf/update_seconds"] - m["perf/score_seconds"]), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--configs", nargs="+", default=["thesis", "default"], choices=list(CONFIGS))
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--naive-members", type=int, default=16)
    ap.add_argument("--pert-steps", type=int, default=None)
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--init-steps", type=int, default=None, help="EMA rollout length override")
    ap.add_argument("--hidden", type=int, nargs="+", default=None,
                    help="policy.hidden override, e.g. the thesis widths 128 64 32")
    args = ap.parse_args()
    extra = []
    if args.init_steps:
        extra.append(f"train.init_steps={args.init_steps}")
    if args.hidden:
        extra.append(f"policy.hidden=[{','.join(map(str, args.hidden))}]")
    if args.pert_steps:
        extra.append(f"train.pert_steps={args.pert_steps}")
    if args.episodes:
        extra.append(f"train.episodes={args.episodes}")
    rows = []
    with tempfile.TemporaryDirectory() as root:
        for name in args.configs:
            for th in (args.threads if args.device == "cpu" else [args.threads[0]]):
                row = bench(name, th, args.device, root, args.naive_members, extra)
                rows.append(row)
                print(json.dumps(row), flush=True)
    print("\n| config | device | threads | agents | P | E | steps | s/generation | rollout s | rollout GFLOP/s | "
          "naive loop s | speed-up | scoring s | EMA rollout s | critics s | remainder s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['config']} | {r['device']} | {r['threads']} | {r['agents']} | {r['population']} | "
              f"{r['episodes']} | {r['pert_steps']} | {r['gen_s']} | {r['rollout_s']} | "
              f"{r['rollout_gflops']} | {r['naive_s']} | {r['speedup']}x | {r['score_s']} | "
              f"{r['collect_s']} | {r['critic_s']} | {r['remainder_s']} |")


if __name__ == "__main__":
    main()
