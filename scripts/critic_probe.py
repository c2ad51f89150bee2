"""What a trained relational critic rewards: its score against each feature of a role.

    PYTHONPATH=src python scripts/critic_probe.py --out docs/img/critic_range.png \
        LABEL=<GAIL run dir> [LABEL=<GAIL run dir> ...] [--bc <BC checkpoint>]

For each GAIL run directory (``last.pt``: its critics and rollout policies; the config stored in
it names the expert dataset) and a role whose critic reads the relational features
(``critic.input=features``, ``ppgail.train.relational``), this prints:

* the critic's mean score on the expert's training windows, and on the windows of 200-step
  rollouts of ``last.pt`` (and of ``--bc``, with the run's ``train.start_scale`` noise set, as
  the evaluate stage's ``bc_start``) from 16 training starts;
* the mean gradient of the score with respect to each feature on each of those sets;
* the partial dependence on one feature (``--feature``, default ``range``): the mean score over
  the expert's transitions with that feature set to each grid value.

The figure puts the partial dependence of every run over the feature's histograms (expert and
rollouts). A critic whose curve is flat in the range does not reward a closer predator; a
rising one rewards a predator further away (docs/results.md, session 28).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from ppgail.analysis.style import save_figure
from ppgail.config import per_role
from ppgail.data.tensors import load_dataset
from ppgail.models.checkpoint import load_policies
from ppgail.models.critic import Critic
from ppgail.sim.arena import Arena
from ppgail.sim.rollout import Windows, collect
from ppgail.sim.rollout import initial_state as start_states
from ppgail.train.bc_noise import start_scale
from ppgail.train.relational import FEATURE_NAMES, relational_features


def load_run(run: Path, role: str):
    """``(cfg, ds, critic)`` of a GAIL run directory's ``last.pt``."""
    path = run / "last.pt"
    if not path.exists():
        raise SystemExit(f"{path}: no last.pt in this GAIL run directory")
    blob = torch.load(path, weights_only=False, map_location="cpu")
    cfg = OmegaConf.create(blob["config"])
    mode = per_role(cfg.critic.get("input", "embedding"), role, "embedding")
    if mode != "features":
        raise SystemExit(f"{path}: the {role} critic reads critic.input={mode}; this probe needs 'features'")
    ds = load_dataset(cfg.paths.tensors, "cpu")
    critic = Critic.for_input("features", 0, list(cfg.critic.hidden))
    critic.load_state_dict(blob["state"]["critics"][role])
    return cfg, ds, critic.eval()


def feature_sets(cfg, ds, run: Path, role: str, bc: Path | None, starts: int = 16, steps: int = 200):
    """``{name: valid features [M, 5]}``: the expert's training windows and the rollouts."""
    tr = ds.split["train"]
    rt = ds.roles[role]
    sets = {"expert": Windows(rt.state[tr], rt.mask[tr], rt.agent_mask[tr])}
    pols = {"last": load_policies(run / "last.pt", ds, cfg.policy, "cpu", str(run))[0]}
    if bc is not None:
        pols["bc_start"] = load_policies(bc, ds, cfg.policy, "cpu", str(bc))[0]
        start_scale(pols["bc_start"], ds, cfg.train.get("start_scale"), int(cfg.seed))
    arena = Arena.from_cfg(cfg.env, int(ds.n_prey), int(ds.n_predators), "cpu")
    idx = ds.sample("train", starts, torch.Generator().manual_seed(0))
    for name, p in pols.items():
        col = collect(arena, p, start_states(ds, idx, "cpu"), steps, ds.length, ds.length,
                      torch.Generator().manual_seed(1))
        sets[name] = col.windows[role]
    out = {}
    for name, w in sets.items():
        f, v = relational_features(w, role, int(ds.n_predators))
        out[name] = f[v]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="LABEL=DIR: a GAIL run directory")
    ap.add_argument("--role", default="predator")
    ap.add_argument("--feature", default="range", choices=FEATURE_NAMES)
    ap.add_argument("--bc", type=Path, default=None, help="BC checkpoint for a bc_start row")
    ap.add_argument("--out", type=Path, default=None, help="figure path (png)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    j = FEATURE_NAMES.index(a.feature)
    curves, hist = {}, None
    for spec in a.runs:
        label, sep, d = spec.partition("=")
        if not sep:
            ap.error(f"{spec!r}: expected LABEL=DIR")
        cfg, ds, critic = load_run(Path(d), a.role)
        sets = feature_sets(cfg, ds, Path(d), a.role, a.bc)
        hist = hist or sets
        lo, hi = torch.quantile(sets["expert"][:, j], torch.tensor([0.01, 0.99])).tolist()
        grid = torch.linspace(lo, hi, 25)
        with torch.no_grad():
            pd_ = [float(critic(_set(sets["expert"], j, float(g))).mean()) for g in grid]
        curves[label] = (grid, pd_)
        print(f"== {label} ({d})")
        for name, f in sets.items():
            x = f.clone().requires_grad_(True)
            score = critic(x)
            (g,) = torch.autograd.grad(score.sum(), x)
            grads = " ".join(f"{n} {float(g[:, i].mean()):+.3g}" for i, n in enumerate(FEATURE_NAMES))
            print(f"  {name:9s} n={f.shape[0]:6d} score {float(score.detach().mean()):+.3f} "
                  f"{a.feature} mean {float(f[:, j].mean()):.4g}; d score / d feature: {grads}")
        print(f"  partial dependence on {a.feature}: {pd_[0]:+.3f} at {float(grid[0]):.4g} -> "
              f"{pd_[-1]:+.3f} at {float(grid[-1]):.4g}")
    if a.out is not None:
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        for label, (grid, y) in curves.items():
            ax.plot(grid.numpy(), [v - y[0] for v in y], label=f"{label}: score − score at the left end")
        ax.set_xlabel(f"{a.feature} (the critic's raw input)")
        ax.set_ylabel("partial dependence of the score")
        tw = ax.twinx()
        for name, f in hist.items():
            tw.hist(f[:, j].numpy(), bins=50, histtype="step", density=True, label=name, alpha=0.6)
        tw.set_yticks([])
        ax.set_xlim(float(grid[0]), float(grid[-1]))
        ax.legend(loc="upper left", fontsize=8)
        tw.legend(loc="upper right", fontsize=8, title=f"histograms ({next(iter(curves))})")
        ax.set_title(f"What the {a.role} critic rewards in the {a.feature}")
        save_figure(fig, a.out)
        print(f"figure: {a.out}")
    return 0


def _set(f: torch.Tensor, j: int, value: float) -> torch.Tensor:
    g = f.clone()
    g[:, j] = value
    return g


if __name__ == "__main__":
    sys.exit(main())
