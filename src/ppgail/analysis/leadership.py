"""Swarm leadership from attention weights (thesis §6.4, figures 31-32).

The attention network (AN) of every focal fish assigns a softmax weight to each of its
neighbours (eq. 7). Scattered into a matrix ``W[f, j]`` (focal ``f`` -> neighbour ``j``; zero
for ``f == j``, missing neighbours and missing focal fish), the **importance** of fish ``j`` in
a frame is the sum of its incoming weights, ``I_j = sum_f W[f, j]``, "an importance voting of
each fish based on all conspecifics". Each focal row with at least one neighbour sums to 1, so
the importances of a frame sum to the number of such focal fish. Restricting the sum to the
predator's row gives the predator's view (fig. 31-32, right).

For display the importances are power-scaled and renormalised, ``(I / max I) ** power``
(``power < 1`` lifts the small ones, "to reduce weight imbalance"), and encode the fish's
transparency and size; edges are drawn with transparency by weight; the leader is ringed. :func:`attention_movie` renders consecutive frames as an mp4.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from ppgail.analysis.style import ROLE_COLORS, figure_to_rgb, use_style
from ppgail.data.features import neighbour_index
from ppgail.data.schema import atomic_path

FOCAL_SETS = ("all", "predator", "prey")


@torch.no_grad()
def attention_matrix(
    policies: Mapping[str, torch.nn.Module], obs: Mapping, n_agents: int, n_predators: int
) -> torch.Tensor:
    """``W [..., A, A]``: the AN weight that focal ``f`` (row) gives neighbour ``j`` (column), from
    the observations ``obs = arena.observe(state)`` (``{role: RoleFeatures}``)."""
    idx = neighbour_index(n_agents, n_predators)
    w = None
    for role, nb in idx.items():
        f = obs[role]
        _, att = policies[role](f.x, f.mask, deterministic=True, return_attention=True)
        att = torch.where(f.mask, torch.nan_to_num(att, nan=0.0), torch.zeros_like(att))
        if w is None:
            w = att.new_zeros((*att.shape[:-2], n_agents, n_agents))
        focal = (torch.arange(nb.shape[0]) + (0 if role == "predator" else n_predators))
        nb = nb.to(att.device)
        w[..., focal.to(att.device)[:, None], nb] = att
    return w


def importance(w: torch.Tensor, focal: str = "all", n_predators: int = 0) -> torch.Tensor:
    """Incoming attention ``[..., A]`` summed over the focal rows of ``focal`` (all, predator,
    prey)."""
    if focal not in FOCAL_SETS:
        raise ValueError(f"focal must be one of {FOCAL_SETS}, got {focal!r}")
    rows = focal_rows(w.shape[-1], focal, n_predators)
    return w[..., rows, :].sum(-2)


def focal_rows(n_agents: int, focal: str, n_predators: int) -> np.ndarray:
    if focal == "predator":
        if not n_predators:
            raise ValueError("focal='predator' needs a predator (n_predators=1)")
        return np.arange(n_predators)
    if focal == "prey":
        return np.arange(n_predators, n_agents)
    return np.arange(n_agents)


def swarm_leader(imp: np.ndarray, n_predators: int) -> int:
    """Index of the prey with the largest importance (the swarm's leader; the predator is
    excluded), or 0 when there is no prey."""
    imp = np.asarray(imp, dtype=float)
    if imp.shape[-1] <= n_predators:
        return 0
    return int(n_predators + np.argmax(imp[n_predators:]))


def display_importance(imp: np.ndarray, power: float = 0.5) -> np.ndarray:
    """``(I / max I) ** power`` in [0, 1] per frame (last axis = agents)."""
    imp = np.clip(np.asarray(imp, dtype=float), 0.0, None)
    top = imp.max(-1, keepdims=True)
    return np.where(top > 0, (imp / np.where(top > 0, top, 1.0)) ** power, 0.0)


def draw_attention_graph(
    ax,
    pos: np.ndarray,
    heading: np.ndarray,
    w: np.ndarray,
    present: np.ndarray | None,
    n_predators: int,
    focal: str = "all",
    power: float = 0.5,
    limits: tuple[float, float, float, float] | None = None,
    units: str = "arena units",
    title: str | None = None,
    arena: tuple[float, float] | None = None,
) -> int:
    """Draw one frame (``pos [A, 2]``, ``heading [A]``, ``w [A, A]``) on ``ax``; returns the
    leader's index. Every edge is drawn faintly (alpha ~ (w / max w)^2), each focal fish's
    strongest edge boldly (whom it attends to most); ``arena = (W, H)`` draws the walls."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    a = pos.shape[0]
    present = np.ones(a, bool) if present is None else np.asarray(present, bool)
    rows = focal_rows(a, focal, n_predators)
    imp = w[rows].sum(0)
    imp = np.where(present, imp, 0.0)
    shown = display_importance(imp, power)
    leader = swarm_leader(imp, n_predators)
    wmax = max(float(w[rows].max()), 1e-12)
    segs, cols, top = [], [], []
    for f in rows:
        if not present[f] or w[f].max() <= 0:
            continue
        for j in np.nonzero(w[f] > 1e-3 * wmax)[0]:
            segs.append([pos[f], pos[j]])
            cols.append((0.25, 0.25, 0.35, 0.35 * (float(w[f, j]) / wmax) ** 2))
        j = int(np.argmax(w[f]))
        top.append([pos[f], pos[j]])
    if segs:
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=0.6, zorder=1))
    if top:
        ax.add_collection(LineCollection(top, colors=[(0.15, 0.15, 0.25, 0.85)],
                                         linewidths=1.3, zorder=1))
    if arena is not None:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((0, 0), arena[0], arena[1], fill=False, ls="--", lw=1.6,
                               ec="0.15", zorder=0))
    u = np.stack([np.cos(heading), np.sin(heading)], -1)
    span = (limits[1] - limits[0]) if limits else float(np.ptp(pos[:, 0]) + 1e-6)
    arrow = 0.035 * span
    for j in range(a):
        if not present[j]:
            continue
        role = "predator" if j < n_predators else "prey"
        alpha = 1.0 if (focal == "predator" and j < n_predators) else 0.15 + 0.85 * shown[j]
        size = (60 if role == "prey" else 150) * (0.4 + 1.2 * shown[j])
        ax.scatter(*pos[j], s=size, color=ROLE_COLORS[role], alpha=alpha,
                   marker="^" if role == "predator" else "o", edgecolors="k",
                   linewidths=0.4, zorder=3)
        ax.plot([pos[j, 0], pos[j, 0] + arrow * u[j, 0]], [pos[j, 1], pos[j, 1] + arrow * u[j, 1]],
                color=ROLE_COLORS[role], alpha=alpha, lw=1.4, zorder=2)
    ax.scatter(*pos[leader], s=420, facecolors="none", edgecolors="#f1c40f", linewidths=2.5,
               zorder=4)
    if limits:
        ax.set_xlim(limits[0], limits[1])
        ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{units}]")
    ax.set_ylabel(f"y [{units}]")
    if title:
        ax.set_title(title)
    handles = [
        Line2D([], [], marker="o", ls="", color=ROLE_COLORS["prey"], label="prey"),
        Line2D([], [], color=(0.25, 0.25, 0.35, 0.4), lw=0.8, label="attention (alpha ~ weight)"),
        Line2D([], [], color=(0.15, 0.15, 0.25), lw=1.3, label="strongest edge of each fish"),
        Line2D([], [], marker="o", ls="", mfc="none", mec="#f1c40f", mew=2, ms=12,
               label=f"leader (I = {imp[leader]:.2f})"),
    ]
    if n_predators:
        handles.insert(0, Line2D([], [], marker="^", ls="", color=ROLE_COLORS["predator"],
                                 label="predator"))
    if arena is not None:
        handles.append(Line2D([], [], color="0.15", ls="--", lw=1.6, label="arena wall"))
    ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13),
              ncol=3, frameon=False)
    return leader


def frame_limits(pos: np.ndarray, present: np.ndarray | None = None, margin: float = 0.12):
    """Square axis limits around every present fish of ``pos [..., A, 2]``."""
    p = pos.reshape(-1, 2)
    if present is not None:
        p = p[np.asarray(present, bool).reshape(-1)]
    lo, hi = p.min(0), p.max(0)
    c, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-6) * (1 + margin)
    return (c[0] - half, c[0] + half, c[1] - half, c[1] + half)


def plot_attention_graphs(
    frames: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]],
    n_predators: int,
    power: float = 0.5,
    units: str = "arena units",
    arena: tuple[float, float] | None = None,
):
    """Fig. 31-32: one row per policy (``{name: (pos, heading, w, present)}`` of one frame),
    columns "all focal fish" and (with a predator) "predator's attention"."""
    import matplotlib.pyplot as plt

    use_style()
    views = ["all"] + (["predator"] if n_predators else [])
    fig, axes = plt.subplots(len(frames), len(views), figsize=(6.2 * len(views), 7 * len(frames)),
                             squeeze=False)
    for i, (name, (pos, heading, w, present)) in enumerate(frames.items()):
        lim = frame_limits(pos, present)
        for j, view in enumerate(views):
            label = "all fish" if view == "all" else "predator only"
            draw_attention_graph(axes[i, j], pos, heading, w, present, n_predators, view, power,
                                 lim, units, f"{name}: attention of {label}", arena)
    fig.tight_layout()
    return fig


def attention_movie(
    pos: np.ndarray,
    heading: np.ndarray,
    w: np.ndarray,
    present: np.ndarray | None,
    n_predators: int,
    path: str | Path,
    fps: int = 5,
    power: float = 0.5,
    units: str = "arena units",
    title: str = "",
    focal: str = "all",
    arena: tuple[float, float] | None = None,
) -> Path:
    """mp4 (``cv2.VideoWriter``, mp4v) of consecutive frames ``pos [T, A, 2]``, ``w [T, A, A]``."""
    import cv2
    import matplotlib.pyplot as plt
    from tqdm.auto import tqdm

    use_style()
    path = Path(path)
    lim = frame_limits(pos, present)
    writer, size = None, None
    with atomic_path(path) as tmp:
        try:
            for t in tqdm(range(pos.shape[0]), desc=f"movie {path.name}", leave=False):
                fig, ax = plt.subplots(figsize=(6.4, 7.2))
                draw_attention_graph(ax, pos[t], heading[t], w[t],
                                     None if present is None else present[t], n_predators,
                                     focal, power, lim, units, f"{title} frame {t}".strip(),
                                     arena)
                fig.tight_layout()
                img = figure_to_rgb(fig)
                plt.close(fig)
                if writer is None:
                    size = (img.shape[1] // 2 * 2, img.shape[0] // 2 * 2)
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
                    if not writer.isOpened():
                        raise RuntimeError(f"cv2.VideoWriter could not open {tmp} (mp4v)")
                img = cv2.resize(img, size) if img.shape[1::-1] != size else img
                writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        finally:
            if writer is not None:
                writer.release()
    return path


def importance_series(w: torch.Tensor | np.ndarray, n_predators: int) -> dict[str, np.ndarray]:
    """Importances ``[..., A]`` for every focal set available."""
    w = torch.as_tensor(w)
    out = {"all": importance(w, "all", n_predators).cpu().numpy()}
    if n_predators:
        out["predator"] = importance(w, "predator", n_predators).cpu().numpy()
    return out


def stack_attention(
    policies: Mapping[str, torch.nn.Module], arena, states: Sequence
) -> torch.Tensor:
    """``W [T, ..., A, A]`` over a sequence of arena states."""
    return torch.stack([
        attention_matrix(policies, arena.observe(s), arena.n_agents, arena.n_predators)
        for s in states
    ])



# ----------------------------------------------------------------------------- section
def report(ctx, out) -> None:
    """Section "Leadership (§6.4)": attention graphs and movies of each policy set (GAIL, BC)
    over ``evaluate.leadership_steps`` steps from one validation state."""
    from ppgail.analysis.compare import policy_rollout
    from ppgail.sim.arena import ArenaState
    from ppgail.sim.rollout import initial_state

    cfg, ds = ctx.cfg, ctx.ds
    steps = int(cfg.evaluate.leadership_steps)
    init = initial_state(ds, ctx.windows(1, "leadership"), ctx.device)
    g = ctx.generator("leadership")
    frames, links = {}, []
    power = float(cfg.evaluate.importance_power)
    npred = int(ds.n_predators)
    walls = (ds.scaling["width"], ds.scaling["height"])
    for name, pols in ctx.named.items():
        ro = policy_rollout(ctx.arena, pols, init, steps, g)
        states = [ArenaState(ro.pos[:, t], ro.heading[:, t], ro.present[:, t])
                  for t in range(ro.pos.shape[1])]
        wts = stack_attention(pols, ctx.arena, states)[:, 0]  # [T, A, A]
        pos, hd = ro.pos[0].cpu().numpy(), ro.heading[0].cpu().numpy()
        pr, wn = ro.present[0].cpu().numpy(), wts.cpu().numpy()
        frames[name] = (pos[-1], hd[-1], wn[-1], pr[-1])
        mp4 = attention_movie(pos, hd, wn, pr, npred, out.dir / f"leadership_{name}.mp4",
                              fps=int(cfg.evaluate.fps) // 2 or 1, power=power,
                              units=ctx.units, title=f"{name}:", arena=walls)
        out.add(mp4)
        imp = importance(wts, "all", npred).cpu().numpy()
        top = imp[:, npred:].max(-1) / np.maximum(imp[:, npred:].sum(-1), 1e-12)
        out.log({f"eval_final/leadership/{name}/leader_share": float(top.mean())})
        links.append(f"[leadership_{name}.mp4](leadership_{name}.mp4) (mean share of the "
                     f"prey importance held by the leader: {top.mean():.2f})")
    out.fig(plot_attention_graphs(frames, npred, power, ctx.units, walls), "leadership.png")
    out.section(
        "Leadership (§6.4)",
        f"Last frame of a {steps}-step rollout of each policy set from the same expert state. "
        "Importance = sum of incoming attention weights (sums to the number of focal fish), "
        f"shown as (I / max I)^{power:g} by transparency and size; the leader (most important "
        "prey) is ringed in yellow; edge transparency ~ weight², each fish's strongest edge "
        "bold.\n\n![leadership](leadership.png)\n\n" + "\n\n".join(links),
    )
