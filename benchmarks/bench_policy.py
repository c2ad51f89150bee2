"""Population-batched policy forward: throughput against the machine's matmul peak.

Evaluates ``ModularPolicy.population_forward`` (PIN + AN, thesis §4.1) for ``P`` ES
population members at once, each on ``worlds`` worlds of ``agents`` focal agents x
``neighbours`` neighbours (defaults: P = 128, 4 worlds, 33 x 32, prey features F = 5,
hidden 64/32/16), under ``torch.no_grad`` as in an ES rollout step. Reports

* agent-steps/s: focal actions produced per second (P x worlds x agents / time);
* achieved GFLOP/s: the matmul FLOPs of PIN + AN (2 per multiply-add, biases and the
  element-wise aggregation not counted) / time;
* the peak: a 2048 x 2048 fp32 matmul in the same process and thread count;
* the ratio achieved / peak (goal on CPU: >= 0.30), from wall time and, less sensitive to
  other processes on a shared machine, from process CPU time (both policy and peak),

for every thread count in ``--threads``, for the default cache-blocked evaluation and for
one unblocked call over the whole population (``block = P``) for comparison.

    .venv/bin/python benchmarks/bench_policy.py [--threads 1 2] [--population 128]
        [--worlds 4] [--agents 33] [--neighbours 32] [--repeats 5] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from ppgail.models.mlp import batched_layers
from ppgail.models.policy import ModularPolicy, aggregate


def _timeit(fn, repeats: int, device: torch.device) -> tuple[float, float]:
    """Best wall-clock and best process-CPU seconds of ``fn`` over ``repeats`` calls.

    CPU time is what the work cost this process (all its threads); on a shared machine it
    is far less disturbed by other processes than wall time, so both are reported."""
    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    fn()
    sync()
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        sync()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def matmul_peak(device: torch.device, n: int = 2048, repeats: int = 5) -> tuple[float, float]:
    """GFLOP/s of an ``n x n`` fp32 matmul (the reference peak): per wall second and per
    CPU second (the latter divided by the thread count, i.e. per core)."""
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    c = torch.empty(n, n, device=device)
    wall, cpu = _timeit(lambda: torch.mm(a, b, out=c), repeats, device)
    return 2 * n**3 / wall / 1e9, 2 * n**3 / cpu / 1e9


def rowmajor_forward(pol, pin, an, x, mask, block, deterministic, generator):
    """Reference layout (for the README comparison only): row-major activations
    ``[p, R, width]``, one ``baddbmm`` (broadcast bias) + ReLU per layer, same blocks."""
    p, feat = x.shape[0], x.shape[-1]
    lead = x.shape[:-1]
    xr = x.reshape(p, -1, feat)
    outs = []
    for flat, mod in ((pin, pol.pin), (an, pol.an)):
        layers = [(w.transpose(1, 2), b.transpose(1, 2))
                  for w, b in batched_layers(flat, mod.shapes)]
        res = []
        for s in range(0, p, block):
            h = xr[s:s + block]
            for k, (w, b) in enumerate(layers):
                h = torch.baddbmm(b[s:s + block], h, w[s:s + block])
                if k < len(layers) - 1:
                    h.relu_()
            res.append(h)
        outs.append(torch.cat(res))
    return aggregate(outs[0][..., 0].reshape(lead), outs[0][..., 1].reshape(lead),
                     outs[1][..., 0].reshape(lead), mask, pol.sigma_min, deterministic,
                     generator)


def policy_throughput(
    population: int = 128,
    worlds: int = 4,
    agents: int = 33,
    neighbours: int = 32,
    features: int = 5,
    hidden=(64, 32, 16),
    repeats: int = 5,
    device: str = "cpu",
    block: int | None = None,
    deterministic: bool = False,
    seed: int = 0,
    layout: str = "feature-major",
) -> dict:
    dev = torch.device(device)
    gen = torch.Generator(device=dev).manual_seed(seed)
    pol = ModularPolicy(features, hidden).to(dev)
    pin = pol.get_flat("pin") + 0.1 * torch.randn(population, pol.flat_dim("pin"), device=dev,
                                                  generator=gen)
    an = pol.get_flat("an") + 0.1 * torch.randn(population, pol.flat_dim("an"), device=dev,
                                                generator=gen)
    x = torch.rand(population, worlds, agents, neighbours, features, device=dev, generator=gen)
    x = x * 2 - 1
    mask = torch.rand(population, worlds, agents, neighbours, device=dev, generator=gen) > 0.05

    used_block = block if block is not None else pol.block_size(worlds * agents * neighbours, dev)

    def step():
        with torch.no_grad():
            if layout == "row-major":
                rowmajor_forward(pol, pin, an, x, mask, min(used_block, population),
                                 deterministic, gen)
            else:
                pol.population_forward(pin, an, x, mask, deterministic=deterministic,
                                       generator=gen, block=block)

    t, cpu = _timeit(step, repeats, dev)
    rows = population * worlds * agents * neighbours
    flops = pol.matmul_flops(rows)
    return {
        "seconds": t,
        "agent_steps_per_s": population * worlds * agents / t,
        "gflops": flops / t / 1e9,
        "cpu_seconds": cpu,
        "gflops_per_cpu_s": flops / cpu / 1e9,
        "gflop_per_call": flops / 1e9,
        "block": min(used_block, population),
    }


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--population", type=int, default=128)
    ap.add_argument("--worlds", type=int, default=4)
    ap.add_argument("--agents", type=int, default=33)
    ap.add_argument("--neighbours", type=int, default=32)
    ap.add_argument("--features", type=int, default=5)
    ap.add_argument("--hidden", type=int, nargs="+", default=[64, 32, 16])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--deterministic", action="store_true")
    ap.add_argument("--blocks", type=int, nargs="*", default=[],
                    help="extra fixed block sizes (members per matmul block) to measure")
    ap.add_argument("--row-major", action="store_true",
                    help="also time the row-major baddbmm reference layout")
    ap.add_argument("--json", default=None, help="also write the results to this file")
    args = ap.parse_args(argv)
    dev = torch.device(args.device)
    results = []
    threads = args.threads if dev.type == "cpu" else [torch.get_num_threads()]
    for th in threads:
        torch.set_num_threads(th)
        peak, peak_cpu = matmul_peak(dev, repeats=args.repeats)
        variants = [("blocked", None, "feature-major"), ("unblocked", args.population,
                                                         "feature-major")]
        variants += [(f"block={b}", b, "feature-major") for b in args.blocks]
        if args.row_major:
            variants += [("row-major", None, "row-major"),
                         ("row-major unblocked", args.population, "row-major")]
        for label, block, layout in variants:
            r = policy_throughput(args.population, args.worlds, args.agents, args.neighbours,
                                  args.features, tuple(args.hidden), args.repeats, args.device,
                                  block, args.deterministic, layout=layout)
            r.update(threads=th, layout=layout, peak_gflops=peak, ratio=r["gflops"] / peak, variant=label,
                     peak_gflops_per_cpu_s=peak_cpu,
                     ratio_cpu=r["gflops_per_cpu_s"] / peak_cpu, device=args.device)
            results.append(r)
            print(f"threads={th} {label:19s} block={r['block']:3d}  "
                  f"{r['seconds'] * 1e3:7.1f} ms/step  "
                  f"{r['agent_steps_per_s'] / 1e6:6.2f} M agent-steps/s  "
                  f"{r['gflops']:6.1f} GFLOP/s  peak {peak:6.1f} GFLOP/s  "
                  f"ratio {r['ratio']:.2f} (CPU-time ratio {r['ratio_cpu']:.2f})", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main()
