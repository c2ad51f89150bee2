"""How much signal is in one ES generation's fitness? A diagnostic, not a timing.

For one trainer state (a GAIL run's ``last.pt``, or the BC start with fresh critics), this
draws ``--asks`` sets of mirrored ES directions (``ppgail.train.es.ask_population``) and
scores every candidate twice, from two independent draws of the start states and the
action noise, exactly as ``GailTrainer.es_step`` scores them (the critic score of each
role's own windows, ``reward=mean``; no BC term). Per role it prints the correlation, over
the ``es.num_perturbations`` pairs of a submodule, between the two draws' mirrored
differences ``R+ - R-``: the differences that set the ES step (eq. 9). 1 means the step is
the same whichever start states are drawn; 0 means it is noise.

    .venv/bin/python benchmarks/es_signal.py paths.root=<root> seed=0 \\
        expert=couzin_predator_prey trainer=es --checkpoint <run dir>/last.pt --episodes 2 8 [--asks 6]

Any other argument is a Hydra override of the run's configuration (the one it was trained
with). docs/results.md "The predator's drift is a random walk" has the figures.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np
import torch

from ppgail.config import compose
from ppgail.sim.rollout import initial_state
from ppgail.stages import gail as job
from ppgail.train import es as es_mod
from ppgail.train import run_state
from ppgail.train.gail import SUBMODULES


def member_fitness(tr, params, pop, episodes: int, g: torch.Generator) -> dict:
    """Critic-score fitness ``{role: [P]}`` of the population ``params`` from ``episodes``
    start states drawn with ``g`` (``GailTrainer.score_population``, as ``es_step``; no BC)."""
    init = initial_state(tr.ds, tr.ds.sample("train", episodes, generator=g), tr.device)
    res, _ = tr.score_population(params, pop, init, g)
    return {r: res.mean(r) for r in tr.roles}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", help="last.pt of a GAIL run (default: the start of training)")
    ap.add_argument("--episodes", type=int, nargs="+", default=[2, 8])
    ap.add_argument("--asks", type=int, default=6)
    ap.add_argument("--threads", type=int, default=1)
    args, overrides = ap.parse_known_args()
    torch.set_num_threads(args.threads)
    cfg = compose(["tracker=none", *overrides])
    tr = job.build(cfg, torch.device("cpu"))
    if args.checkpoint:
        no_evaluator = SimpleNamespace(load_state_dict=lambda _s: None)
        run_state.load_trainer_state(tr, no_evaluator, run_state.load(args.checkpoint)["state"], args.checkpoint)
    steps = int(cfg.train.pert_steps)
    print(f"threads {args.threads}, pert_steps {steps}, {cfg.es.num_perturbations} pairs per submodule, "
          f"checkpoint {args.checkpoint or 'none (start of training)'}")
    for episodes in args.episodes:
        corr = {r: [] for r in tr.roles}
        t0 = time.perf_counter()
        for a in range(args.asks):
            _, params, pop = es_mod.ask_population(tr.es, tr.roles, SUBMODULES,
                                                   torch.Generator().manual_seed(100 + a))
            fa = member_fitness(tr, params, pop, episodes, torch.Generator().manual_seed(1000 + a))
            fb = member_fitness(tr, params, pop, episodes, torch.Generator().manual_seed(2000 + a))
            for b, (r, _m) in enumerate(pop.blocks):
                rows, n = pop.rows(b), pop.n
                da = (fa[r][rows][:n] - fa[r][rows][n:]).cpu().numpy()
                db = (fb[r][rows][:n] - fb[r][rows][n:]).cpu().numpy()
                corr[r].append(float(np.corrcoef(da, db)[0, 1]))
        cells = "  ".join(f"{r}: {np.mean(c):+.2f} (sd {np.std(c):.2f})" for r, c in corr.items())
        print(f"episodes {episodes:3d}: corr(R+ - R-, draw A vs B) {cells}   [{time.perf_counter() - t0:.0f} s]")


if __name__ == "__main__":
    main()
