"""Monte-Carlo trajectory prediction (thesis §6.3, figures 28-30, appendix E tables 6-9).

From the first state of one expert window, ``n_samples`` (thesis: 500) stochastic rollouts of
the policies run over the window length, all at once: the samples are the batch axis of ONE
arena rollout. At every step ``t``:

* position error: per-agent Euclidean distance to the expert position (arena units; pixels
  for video), averaged over the role's agents present in the expert frame;
* heading error: per-agent ``|wrap(theta - theta_expert)|`` in degrees (in [0, 180]),
  averaged the same way;

then mean ± std over the rollouts (the tables). Step 0 is the shared initial state (error 0).
With constant speed ``v`` and step size ``dt`` the position error can grow by at most
``2 v dt`` per step (policy and expert moving in opposite directions).

The baseline of appendix E is the same experiment with randomly initialised policies.
The fan plot (fig. 30) shows every rollout of one individual (grey) and the expert (red),
rotated so that the initial heading points up from the starting point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ppgail.analysis.compare import policy_rollout
from ppgail.analysis.style import ROLE_COLORS, source_color, use_style
from ppgail.data.features import wrap_angle
from ppgail.data.schema import atomic_path
from ppgail.sim.arena import Arena, ArenaState


@dataclass
class Prediction:
    """MC rollouts ``pos [S, T, A, 2]``, ``heading [S, T, A]`` and the per-rollout errors of
    each role ``pos_err[role]``, ``heading_err[role]`` ``[S, T]`` (arena units, degrees)."""

    pos: np.ndarray
    heading: np.ndarray
    pos_err: dict[str, np.ndarray]
    heading_err: dict[str, np.ndarray]


def role_agents(n_agents: int, n_predators: int) -> dict[str, np.ndarray]:
    """Agent indices of each role (agent 0 is the predator when there is one)."""
    out = {"prey": np.arange(n_predators, n_agents)}
    if n_predators:
        out = {"predator": np.arange(n_predators), **out}
    return out


def prediction_errors(
    pos: torch.Tensor,
    heading: torch.Tensor,
    expert_pos: torch.Tensor,
    expert_heading: torch.Tensor,
    expert_present: torch.Tensor,
    n_predators: int,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per-rollout position and heading errors ``{role: [S, T]}`` of rollouts ``pos [S, T, A, 2]``
    against one expert window ``expert_pos [T, A, 2]`` (module docstring)."""
    if pos.shape[1:] != expert_pos.shape:
        raise ValueError(
            f"rollouts {tuple(pos.shape)} and expert window {tuple(expert_pos.shape)} differ "
            "in steps or agents"
        )
    d = torch.linalg.vector_norm(pos - expert_pos, dim=-1)  # [S, T, A]
    h = wrap_angle(heading - expert_heading).abs() * (180.0 / math.pi)
    ok = (expert_present & expert_present[:1]).to(d.dtype)  # present now and at the start
    pe, he = {}, {}
    for role, idx in role_agents(pos.shape[-2], n_predators).items():
        w = ok[:, idx]  # [T, A_r]
        n = w.sum(-1).clamp_min(1.0)
        pe[role] = ((d[..., idx] * w).sum(-1) / n).cpu().double().numpy()
        he[role] = ((h[..., idx] * w).sum(-1) / n).cpu().double().numpy()
    return pe, he


@torch.no_grad()
def mc_prediction(
    arena: Arena,
    policies: Mapping[str, torch.nn.Module],
    expert_pos: torch.Tensor,
    expert_heading: torch.Tensor,
    expert_present: torch.Tensor | None = None,
    n_samples: int = 500,
    generator: torch.Generator | None = None,
    deterministic: bool = False,
) -> Prediction:
    """``n_samples`` rollouts from frame 0 of the expert window ``expert_pos [T, A, 2]``,
    ``expert_heading [T, A]`` over its ``T - 1`` steps, batched over the samples."""
    if expert_pos.dim() != 3 or expert_heading.shape != expert_pos.shape[:-1]:
        raise ValueError(
            f"expected one expert window pos [T, A, 2], heading [T, A]; got "
            f"{tuple(expert_pos.shape)}, {tuple(expert_heading.shape)}"
        )
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    dev = arena.device
    expert_pos = expert_pos.to(dev).float()
    expert_heading = expert_heading.to(dev).float()
    if expert_present is None:
        expert_present = torch.ones(expert_heading.shape, dtype=torch.bool, device=dev)
    expert_present = expert_present.to(dev).bool()
    t = expert_pos.shape[0]
    a = expert_pos.shape[1]
    init = ArenaState(
        pos=expert_pos[0].expand(n_samples, a, 2).contiguous(),
        heading=expert_heading[0].expand(n_samples, a).contiguous(),
        present=expert_present[0].expand(n_samples, a).contiguous(),
    )
    ro = policy_rollout(arena, policies, init, t - 1, generator, deterministic)
    pe, he = prediction_errors(ro.pos, ro.heading, expert_pos, expert_heading, expert_present,
                               arena.n_predators)
    return Prediction(ro.pos.cpu().numpy(), ro.heading.cpu().numpy(), pe, he)


def prediction_table(pos_err: np.ndarray, heading_err: np.ndarray) -> pd.DataFrame:
    """Appendix E tables 6-9: per step, mean and std over rollouts of both errors."""
    return pd.DataFrame({
        "step": np.arange(pos_err.shape[1]),
        "position_error_mean": pos_err.mean(0),
        "position_error_std": pos_err.std(0),
        "heading_error_mean_deg": heading_err.mean(0),
        "heading_error_std_deg": heading_err.std(0),
    })


def table_markdown(table: pd.DataFrame, units: str = "arena units") -> str:
    """The table in the thesis' layout: ``9.1741 ± 0.0005 | 14.92 ± 0.15``."""
    lines = [f"| Step | Position error ({units}) | Heading error (deg) |", "|---:|---:|---:|"]
    for r in table.itertuples():
        lines.append(
            f"| {r.step} | {r.position_error_mean:.4f} ± {r.position_error_std:.4f} | "
            f"{r.heading_error_mean_deg:.2f} ± {r.heading_error_std_deg:.2f} |"
        )
    return "\n".join(lines) + "\n"


def write_tables(tables: Mapping[str, pd.DataFrame], out_dir, units: str) -> list[Path]:
    """``prediction_<name>.csv`` and ``.md`` per table (names like ``gail_prey``)."""
    out_dir = Path(out_dir)
    paths = []
    for name, tab in tables.items():
        csv, md = out_dir / f"prediction_{name}.csv", out_dir / f"prediction_{name}.md"
        with atomic_path(csv) as tmp:
            tab.to_csv(tmp, index=False, float_format="%.6g")
        with atomic_path(md) as tmp:
            tmp.write_text(table_markdown(tab, units))
        paths += [csv, md]
    return paths


def plot_errors(
    results: Mapping[str, Prediction], role: str, units: str = "arena units",
    bound_per_step: float | None = None,
):
    """Position and heading error against the step for each policy (mean ± std band), one
    role; ``bound_per_step`` draws the worst case ``2 v dt`` per step."""
    import matplotlib.pyplot as plt

    use_style()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    for name, res in results.items():
        c = source_color(name)
        for ax, err in ((ax0, res.pos_err[role]), (ax1, res.heading_err[role])):
            mu, sd = err.mean(0), err.std(0)
            t = np.arange(mu.shape[0])
            ax.plot(t, mu, marker="o", ms=3.5, color=c, lw=1.8, label=f"{name} (mean)")
            ax.fill_between(t, mu - sd, mu + sd, color=c, alpha=0.2, lw=0, label=f"{name} ± std")
    if bound_per_step is not None:
        t = np.arange(next(iter(results.values())).pos_err[role].shape[1])
        ax0.plot(t, bound_per_step * t, color="k", ls=":", lw=1.2, label="worst case 2·v·dt·t")
    from matplotlib.ticker import MaxNLocator

    for ax in (ax0, ax1):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax0.set_title(f"{role}: position error")
    ax0.set_xlabel("step")
    ax0.set_ylabel(f"distance to expert [{units}]")
    ax1.set_title(f"{role}: heading error")
    ax1.set_xlabel("step")
    ax1.set_ylabel("|Δθ| to expert [deg]")
    ax0.legend(fontsize=9, loc="upper left")
    ax1.legend(fontsize=9, loc="upper left")
    fig.tight_layout()
    return fig


def rotated_tracks(
    pos: np.ndarray, start: np.ndarray, heading0: float
) -> np.ndarray:
    """``pos [..., T, 2]`` moved to start at the origin and rotated so that ``heading0``
    (radians) points up (+y)."""
    rot = math.pi / 2 - heading0
    c, s = math.cos(rot), math.sin(rot)
    d = pos - start
    return np.stack([c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1]], axis=-1)


def plot_fan(
    results: Mapping[str, Prediction],
    expert_pos: np.ndarray,
    expert_heading: np.ndarray,
    agents: Mapping[str, int],
    units: str = "arena units",
    max_lines: int = 500,
):
    """Fig. 30 / 42: rollouts of one individual per role (grey) and the expert (red), rotated
    so the initial heading points up; one column per role, one row per policy."""
    import matplotlib.pyplot as plt

    use_style()
    names = list(results)
    fig, axes = plt.subplots(len(names), len(agents), figsize=(4.6 * len(agents), 4.4 * len(names)),
                             squeeze=False)
    for i, name in enumerate(names):
        res = results[name]
        for j, (role, a) in enumerate(agents.items()):
            ax = axes[i, j]
            start, h0 = expert_pos[0, a], float(expert_heading[0, a])
            ro = rotated_tracks(res.pos[:max_lines, :, a], start, h0)  # [S, T, 2]
            ex = rotated_tracks(expert_pos[:, a], start, h0)
            for k in range(ro.shape[0]):
                ax.plot(ro[k, :, 0], ro[k, :, 1], color="0.45", alpha=0.08, lw=0.8)
            ax.plot([], [], color="0.45", lw=1.2, label="policy rollouts")
            ax.plot(ex[:, 0], ex[:, 1], color="#c0392b", lw=2.2, marker="o", ms=3, label="expert")
            ax.scatter([0], [0], color=ROLE_COLORS[role], s=50, zorder=5, edgecolors="k",
                       label="start")
            both = np.concatenate([ro.reshape(-1, 2), ex.reshape(-1, 2)])
            span = max(float(np.ptp(both[:, 1])), float(2 * np.abs(both[:, 0]).max()), 1e-6)
            pad = 0.08 * span
            ax.set_xlim(-span / 2 - pad, span / 2 + pad)
            ax.set_ylim(min(0.0, both[:, 1].min()) - pad, min(0.0, both[:, 1].min()) + span + pad)
            ax.set_aspect("equal")
            ax.set_title(f"{name}: {role} (agent {a})\n{ro.shape[0]} rollouts", fontsize=12)
            ax.set_xlabel(f"lateral offset [{units}]")
            ax.set_ylabel(f"offset along initial heading [{units}]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


# ----------------------------------------------------------------------------- section
def report(ctx, out, name: str = "gail") -> None:
    """Section "Monte-Carlo trajectory prediction (§6.3, appendix E)": ``evaluate.mc_samples``
    stochastic rollouts of the ``name`` policies and of random ones from one validation window."""
    from ppgail.models.checkpoint import random_policies

    cfg, ds, units = ctx.cfg, ctx.ds, ctx.units
    idx = ds.split.get("val")
    idx = idx if idx is not None and idx.numel() else torch.arange(ds.n_windows)
    w = int(idx[int(cfg.evaluate.mc_window) % idx.numel()])
    n = int(cfg.evaluate.mc_samples)
    g = ctx.generator("prediction")
    pols = ctx.named[name]
    base = ctx.sources.get("random") or random_policies(pols, ctx.generator("random", "cpu"))
    res = {name: mc_prediction(ctx.arena, pols, ds.pos[w], ds.heading[w], ds.present[w], n, g),
           "random": mc_prediction(ctx.arena, base, ds.pos[w], ds.heading[w], ds.present[w],
                                   n, g)}
    tables, md = {}, []
    for pol_name, r in res.items():
        for role in r.pos_err:
            tab = prediction_table(r.pos_err[role], r.heading_err[role])
            tables[f"{pol_name}_{role}"] = tab
            last = tab.iloc[-1]
            k = f"eval_final/prediction/{pol_name}/{role}"
            out.log({f"{k}/position_error_final": last.position_error_mean,
                     f"{k}/heading_error_final_deg": last.heading_error_mean_deg,
                     f"{k}/position_error_per_step": last.position_error_mean / max(1, last.step),
                     f"{k}/heading_error_per_step_deg":
                         last.heading_error_mean_deg / max(1, last.step)})
            md.append(f"**{pol_name}, {role}** ([csv](prediction_{pol_name}_{role}.csv))\n\n"
                      + table_markdown(tab, units))
    out.add(*write_tables(tables, out.dir, units))
    speed = max(ds.scaling["prey_speed"], ds.scaling["pred_speed"]) * ds.scaling["step_size"]
    figs = []
    for role in res[name].pos_err:
        out.fig(plot_errors(res, role, units, bound_per_step=2 * speed), f"prediction_{role}.png")
        figs.append(f"![prediction {role}](prediction_{role}.png)")
    present0 = ds.present[w, 0].cpu().numpy()
    agents = {}
    if ds.n_predators and present0[0]:
        agents["predator"] = 0
    prey = [a for a in range(int(ds.n_predators), ds.n_agents) if present0[a]]
    if prey:
        agents["prey"] = prey[0]
    out.fig(plot_fan(res, ds.pos[w].cpu().numpy(), ds.heading[w].cpu().numpy(), agents, units),
            "prediction_fan.png")
    out.section(
        "Monte-Carlo trajectory prediction (§6.3, appendix E)",
        f"Expert window {w} (frame 0 shared), {n} stochastic rollouts over {ds.length - 1} steps; "
        f"errors are mean ± std over rollouts; `random` = freshly initialised policies. Worst "
        f"case: {2 * speed:g} {units} per step.\n\n" + "\n\n".join(figs)
        + "\n\n![fan](prediction_fan.png)\n\n" + "\n\n".join(md),
    )
