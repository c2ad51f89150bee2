"""Couzin et al. (2002) collective states in 2-D, from the config (``expert=couzin_2002``).

N = 100, r_r = 1, Δr_a = 14, speed 3, turn 40°/s, blind angle 90°, noise 0.05 rad, τ = 0.1 s,
unbounded space, start in a square of side 2√N with random headings, 3000 steps. Order
parameters (polarization, milling) are averaged over the second half of the run, every
``--every`` steps, on the largest connected cluster (linking distance r_r + Δr_o + Δr_a).

Expected: Δr_o = 0 swarm (both < 0.35), Δr_o = 2 torus (milling > 0.65, polarization < 0.35),
Δr_o = 20 highly parallel (polarization > 0.9), in at least 9 of 10 seeds each.

    .venv/bin/python benchmarks/bench_couzin_states.py [--seeds 10] [--steps 3000] [--threads 1]

Seeds are the worlds of one batched run (world k's start and noise come from the generator
seeded with ``--seed``; worlds are independent draws). Exit status 1 if a state fails.
"""

from __future__ import annotations

import argparse
import sys
import time

import torch

from ppgail.config import compose
from ppgail.metrics.swarm import largest_cluster, milling, polarization
from ppgail.sim.couzin import CouzinModel

STATES = {  # name: (Δr_o, check on (polarization, milling))
    "swarm": (0.0, lambda p, m: p < 0.35 and m < 0.35),
    "torus": (2.0, lambda p, m: m > 0.65 and p < 0.35),
    "parallel": (20.0, lambda p, m: p > 0.9),
}
CRITERIA = {
    "swarm": "P < 0.35 and M < 0.35",
    "torus": "M > 0.65 and P < 0.35",
    "parallel": "P > 0.9",
}


def order_parameters(
    d_ro: float,
    n: int = 100,
    steps: int = 3000,
    worlds: int = 10,
    seed: int = 0,
    every: int = 10,
    delta_ra: float = 14.0,
    device: str = "cpu",
    progress: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-world (polarization, milling, mean largest-cluster size) over the second half."""
    r_r = 1.0
    r_o, r_a = r_r + d_ro, r_r + d_ro + delta_ra
    cfg = compose(
        [
            "expert=couzin_2002",
            f"expert.n_prey={n}",
            f"expert.couzin.r_orientation={r_o}",
            f"expert.couzin.r_attraction={r_a}",
            f"expert.couzin.init_side={2 * n ** 0.5}",
        ]
    )
    model = CouzinModel.from_cfg(cfg.expert, cfg.env, device=device)
    g = torch.Generator(device=device).manual_seed(seed)
    state = model.initial_state((worlds,), side=float(cfg.expert.couzin.init_side), generator=g)
    ro = model.simulate(state, steps, g, progress=progress, record_every=every)
    half = ro.pos.shape[1] // 2
    pos, heading = ro.pos[:, half:], ro.heading[:, half:]
    members = largest_cluster(pos, r_a)
    return (
        polarization(heading, members).mean(-1),
        milling(pos, heading, members).mean(-1),
        members.sum(-1).float().mean(-1),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--states", nargs="*", default=list(STATES))
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    ok_all = True
    print(
        f"Couzin 2002 states, 2-D: N={args.n}, {args.steps} steps, {args.seeds} seeds, "
        f"device={args.device}, threads={args.threads}"
    )
    print(f"{'state':9s} {'Δr_o':>5s} {'seed':>4s} {'polar.':>7s} {'milling':>7s} {'cluster':>7s}  ok")
    summary = []
    for name in args.states:
        d_ro, check = STATES[name]
        t0 = time.perf_counter()
        p, m, size = order_parameters(
            d_ro, args.n, args.steps, args.seeds, args.seed, args.every, device=args.device
        )
        secs = time.perf_counter() - t0
        passed = 0
        for k in range(args.seeds):
            ok = check(float(p[k]), float(m[k]))
            passed += ok
            print(
                f"{name:9s} {d_ro:5.1f} {k:4d} {float(p[k]):7.3f} {float(m[k]):7.3f} "
                f"{float(size[k]):7.1f}  {'yes' if ok else 'NO'}"
            )
        need = -(-9 * args.seeds // 10)  # at least 9 of 10
        state_ok = passed >= need
        ok_all &= state_ok
        summary.append(
            f"{name:9s} ({CRITERIA[name]}): {passed}/{args.seeds} seeds "
            f"(need {need}) -> {'PASS' if state_ok else 'FAIL'}  [{secs:.1f} s]"
        )
    print("\nsummary")
    print("\n".join(summary))
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
