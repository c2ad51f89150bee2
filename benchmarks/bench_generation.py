"""Seconds per GAIL generation of a configured run, by phase, on a root whose inputs exist.

``bench_trainers.py`` times one trainer iteration with random weights; this script times what
a user's run does: ``ppgail.stages.gail.build`` resolves the expert, encoders and BC policies
of the composed config (built first when missing, as ``train.py`` would), then
``GailTrainer.generation_step`` runs ``--gens`` times after ``--warmup`` untimed ones. The
phases are the run's own ``perf/*`` metrics (collect = the EMA rollout for the critics,
critic = the critic updates, update = the trainer's policy update with its own rollout,
metrics = swarm and in-run metrics); no checkpoint, tracker or held-out verdict is included.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_generation.py --root <paths.root> \
        --threads 2 --gens 3 -- expert=couzin_predator_prey seed=32

Everything after ``--`` is a Hydra override of ``conf/train.yaml``. Use a root that already
holds the run's inputs (a finished run's), or the first call also times their training.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import torch

from ppgail.config import compose

PHASES = ("collect", "critic", "update", "metrics", "gen")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", required=True, help="paths.root of the run (its data/ holds the inputs)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--gens", type=int, default=3, help="timed generations")
    ap.add_argument("--warmup", type=int, default=1, help="untimed generations first")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    a = ap.parse_args(argv)
    if a.gens < 1 or a.warmup < 0:
        raise SystemExit(f"--gens must be >= 1 and --warmup >= 0, got {a.gens} and {a.warmup}")
    torch.set_num_threads(a.threads)
    from ppgail.stages.gail import build

    cfg = compose([*a.overrides, "tracker=none", f"threads={a.threads}"], root=a.root)
    t = time.perf_counter()
    trainer = build(cfg, torch.device(a.device))
    built = time.perf_counter() - t
    for _ in range(a.warmup):
        trainer.generation_step()
    rows = []
    for _ in range(a.gens):
        m, _ = trainer.generation_step()
        rows.append({p: float(m.get(f"perf/{p}_seconds", float("nan"))) for p in PHASES})
    out = {"overrides": a.overrides, "threads": a.threads, "device": a.device,
           "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
           "build_s": round(built, 1), "gens": a.gens,
           **{f"{p}_s": round(statistics.mean(r[p] for r in rows), 2) for p in PHASES}}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
