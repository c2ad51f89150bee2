"""Simulation throughput: agent-steps per second (worlds x agents x steps / wall time).

* Couzin predator-prey expert (``expert=couzin_predator_prey``: 1 predator + 32 prey), 256 worlds;
* the arena with a uniform random policy, same sizes: ``step`` alone, and ``observe + step``
  (what an ES rollout does before the policy forward pass).

On 1 and 2 CPU threads, and on CUDA when torch sees one.

    .venv/bin/python benchmarks/bench_sim.py [--worlds 256] [--steps 200] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import time

import torch

from ppgail.config import compose
from ppgail.sim.arena import Arena
from ppgail.sim.couzin import CouzinModel


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench(kind: str, worlds: int, steps: int, device: torch.device, warmup: int = 10) -> float:
    cfg = compose(["expert=couzin_predator_prey", "tracker=none"])
    n_prey, n_pred = int(cfg.expert.n_prey), int(cfg.expert.n_predators)
    g = torch.Generator(device=device).manual_seed(0)
    if kind == "couzin":
        model = CouzinModel.from_cfg(cfg.expert, cfg.env, device=device)
        state = model.initial_state((worlds,), side=20.0, generator=g)

        def one(s):
            return model.step(s, g)[0]
    else:
        arena = Arena.from_cfg(cfg.env, n_prey, n_pred, device=device)
        state = arena.random_state((worlds,), side=20.0, generator=g)
        observe = kind == "arena+observe"

        def one(s):
            if observe:
                arena.observe(s)
            return arena.step(s, torch.rand(s.heading.shape, generator=g, device=device))

    with torch.inference_mode():
        for _ in range(warmup):
            state = one(state)
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            state = one(state)
        _sync(device)
        secs = time.perf_counter() - t0
    return worlds * (n_prey + n_pred) * steps / secs


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--no-cuda", action="store_true")
    args = ap.parse_args(argv)
    runs = [(torch.device("cpu"), t) for t in args.threads]
    if torch.cuda.is_available() and not args.no_cuda:
        runs.append((torch.device("cuda"), 1))
    kinds = ("couzin", "arena", "arena+observe")
    print(f"agent-steps/s, 33 agents x {args.worlds} worlds, {args.steps} timed steps "
          f"(torch {torch.__version__})")
    print(f"| {'model':14s} | {'device':6s} | threads | agent-steps/s | steps/s (all worlds) |")
    print(f"|{'-' * 16}|{'-' * 8}|---------|---------------|----------------------|")
    for device, threads in runs:
        torch.set_num_threads(threads)
        for kind in kinds:
            rate = bench(kind, args.worlds, args.steps, device)
            print(f"| {kind:14s} | {device.type:6s} | {threads:7d} | {rate:13.3e} | "
                  f"{rate / (33 * args.worlds):20.1f} |")


if __name__ == "__main__":
    main()
