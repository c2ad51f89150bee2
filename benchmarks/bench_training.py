"""Cost of one BC step and one VICReg step at thesis size (thesis §4.5, §4.2.2).

One minibatch of ``--windows`` prey windows (T = 10, 32 focal prey x 32 neighbours, F = 5
state channels, default widths), forward + backward + optimiser step:

* BC: ``ppgail.train.bc`` loss on the deterministic policy output, evaluated in chunks of
  ``chunk_rows`` neighbour rows with gradient accumulation (``--chunk-rows 0``: one pass);
* VICReg: two augmented views through the encoder and projector, the encoder's neighbour
  pooling checkpointed in chunks of ``TransitionEncoder.chunk_rows`` rows (0: one pass).

Prints best-of-``--repeats`` wall and process-CPU seconds per step.

    .venv/bin/python benchmarks/bench_training.py [--threads 1] [--windows 64]
"""

from __future__ import annotations

import argparse
import time

import torch
from omegaconf import OmegaConf

from ppgail.config import CONF_DIR
from ppgail.models.encoder import TransitionEncoder, transition_mask
from ppgail.models.policy import ModularPolicy
from ppgail.train.augment import augment_view
from ppgail.train.bc import target_actions, window_chunks
from ppgail.train.vicreg import build_projector, vicreg_loss


def _best(fn, repeats):
    fn()
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--windows", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunk-rows", type=int, default=16384)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    b, t, a, n, f = args.windows, 10, 32, 32, 5
    x = torch.rand(b, t, a, n, f + 1, generator=g)
    mask = torch.rand(b, t, a, n, generator=g) > 0.05
    am = torch.ones(b, t, a, dtype=torch.bool)
    chunk = args.chunk_rows or 10**12

    pcfg = OmegaConf.load(CONF_DIR / "policy" / "default.yaml")
    pol = ModularPolicy.from_cfg(pcfg, f)
    opt = torch.optim.Adam(pol.parameters(), lr=1e-3)
    per = max(1, chunk // (t * a * n))

    def bc_step():
        _, valid = target_actions(x, mask, am)
        nv = int(valid.sum())
        opt.zero_grad(set_to_none=True)
        for c in window_chunks(torch.arange(b), per):
            target, v = target_actions(x[c], mask[c], am[c])
            pred = pol(x[c, ..., :-1], mask[c], deterministic=True)
            (((pred - target)[v] ** 2).sum() / nv).backward()
        opt.step()

    ecfg = OmegaConf.load(CONF_DIR / "encoder" / "default.yaml")
    enc = TransitionEncoder.from_cfg(ecfg, f)
    enc.chunk_rows = chunk
    proj = build_projector(enc.out_dim, ecfg.projector)
    eopt = torch.optim.Adam([*enc.parameters(), *proj.parameters()], lr=1e-3)
    xs = x[..., :-1].contiguous()
    valid = transition_mask(am)

    def vicreg_step():
        aug = ecfg.augment
        v1 = augment_view(xs, mask, aug.state_noise, aug.neighbour_dropout, aug.feature_dropout, 0, g)
        v2 = augment_view(xs, mask, aug.state_noise, aug.neighbour_dropout, aug.feature_dropout, 0, g)
        z1, z2 = proj(enc(*v1)[valid]), proj(enc(*v2)[valid])
        loss, _ = vicreg_loss(z1, z2, ecfg.weights, ecfg.variance_target)
        eopt.zero_grad(set_to_none=True)
        loss.backward()
        eopt.step()

    for name, fn in (("BC step", bc_step), ("VICReg step", vicreg_step)):
        wall, cpu = _best(fn, args.repeats)
        print(f"{name:12s} {b} prey windows x {t} frames x {a} x {n}, threads={args.threads}, "
              f"chunk_rows={args.chunk_rows}: {wall:.2f} s wall, {cpu:.2f} s CPU", flush=True)


if __name__ == "__main__":
    main()
