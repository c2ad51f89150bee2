"""The chase goal (issue "Learn the chase"), judged on the held-out long-horizon rollouts.

The goal, per source, on the long-horizon section's held-out starts
(:mod:`ppgail.analysis.long_horizon`), each criterion with ``ratio`` (met at ``ratio <= 1``):

* ``pursuit_alignment_mean`` and ``threatened_escape_alignment_mean`` within
  ``evaluate.goal.tolerance`` (0.05) of the expert: ``ratio = |source - expert| / tolerance``;
* ``contact_rate`` and ``nearest_prey_distance_mean`` (``evaluate.goal.bands``) within the
  expert's band on these starts (``long_horizon_chase.csv``: mean + 2 sd of |half A - half B|
  over half splits of the expert's episodes): ``ratio = |source - expert| / band``;
* ``<role>/feat_sinkhorn`` for every role inside its band (``long_horizon_features.csv``:
  the expert-vs-expert mean + 2 sd): ``ratio = source mean / band upper edge``;
* ``goal``: all of these at once (``ratio`` = the worst one).

:func:`against` compares every source with a baseline (``bc_start``, GAIL's start): the goal
asks for "at least as good as BC on every one, strictly better where BC misses".

**Sustained** (:func:`sustained_table`): a run trained with ``train.snapshot_every = k``
keeps its rollout policies every k generations (``snapshots/g<gen>.pt``). The snapshots of
the last ``evaluate.goal.last_share`` (20 %) of its generations, and ``last.pt`` as the final
point, are rolled out from the same held-out starts with the same noise stream as every other
source and judged by the same criteria against the same bands; the share of those points
that meet each criterion is the held-out "sustained over the last 20 % of training".
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

GOAL = "goal"
COLUMNS = ["source", "criterion", "value", "expert", "limit", "ratio", "met"]


def settings(cfg) -> tuple[dict[str, float], list[str], float]:
    """``(tolerance, bands, last_share)`` of ``evaluate.goal``, checked."""
    node = cfg.evaluate.get("goal") or {}
    tol = {str(k): float(v) for k, v in (node.get("tolerance") or {}).items()}
    bands = [str(x) for x in (node.get("bands") or ())]
    share = float(node.get("last_share", 0.2))
    bad = {k: v for k, v in tol.items() if not v > 0}
    if bad:
        raise ValueError(f"evaluate.goal.tolerance: every tolerance must be > 0, got {bad}")
    if not 0 < share <= 1:
        raise ValueError(f"evaluate.goal.last_share must be in (0, 1], got {share}")
    return tol, bands, share


def goal_table(chase: pd.DataFrame, feat: pd.DataFrame, tolerance: dict, bands: list,
               roles, distance: str = "feat_sinkhorn") -> pd.DataFrame:
    """Rows (source, criterion) of the goal (module docstring) from the long-horizon
    section's chase table (``long_horizon_chase.csv``) and feature table
    (``long_horizon_features.csv``), for every source of either (but the reference)."""
    rows = []
    if "source" not in chase:  # no chase metrics at all (an empty table without columns)
        chase = pd.DataFrame(columns=["source", "metric", "value", "expert", "band", "ratio"])
    f = feat[(feat.distance == distance) & (feat.source != "expert")] if not feat.empty else feat
    sources = list(dict.fromkeys([*chase.get("source", []), *f.get("source", [])]))
    for src in sources:  # a prey-only expert has no chase rows: its goal is the Sinkhorn's
        ch = chase[chase.source == src].set_index("metric")
        own = []
        for m, tol in tolerance.items():
            if m in ch.index:
                v, e = float(ch.at[m, "value"]), float(ch.at[m, "expert"])
                own.append({"criterion": m, "value": v, "expert": e, "limit": tol,
                            "ratio": abs(v - e) / tol})
        for m in bands:
            if m in ch.index:
                own.append({"criterion": m, "value": float(ch.at[m, "value"]),
                            "expert": float(ch.at[m, "expert"]), "limit": float(ch.at[m, "band"]),
                            "ratio": float(ch.at[m, "ratio"])})
        for r in roles:
            hit = f[(f.source == src) & (f.role == r)] if not f.empty else f
            if len(hit):
                v, up = float(hit["mean"].iloc[0]), float(hit["band_upper"].iloc[0])
                own.append({"criterion": f"{r}/{distance}", "value": v, "expert": math.nan,
                            "limit": up, "ratio": v / up if up > 0 else math.nan})
        for o in own:
            o["met"] = bool(o["ratio"] <= 1.0)
        if own:
            worst = max((o["ratio"] for o in own), key=lambda x: -math.inf if math.isnan(x) else x)
            own.append({"criterion": GOAL, "value": math.nan, "expert": math.nan, "limit": 1.0,
                        "ratio": worst, "met": all(o["met"] for o in own)})
        rows += [{"source": src, **o} for o in own]
    return pd.DataFrame(rows, columns=COLUMNS)


def against(goal: pd.DataFrame, base: str | None) -> pd.DataFrame:
    """``goal`` with the baseline's verdict beside each row: ``base_met`` and ``verdict``
    (``better``: met where the baseline misses; ``worse``: missed where it meets; else
    ``same``). Without the baseline among the sources, the table unchanged."""
    if base is None or base not in set(goal.source):
        return goal
    b = goal[goal.source == base].set_index("criterion")["met"]
    out = goal.copy()
    out["base_met"] = [bool(b.get(c, False)) for c in out.criterion]
    out["verdict"] = np.where(out.met & ~out.base_met, "better",
                              np.where(~out.met & out.base_met, "worse", "same"))
    return out


def goal_text(goal: pd.DataFrame, base: str | None) -> str:
    """The summary's paragraph: met / missed per criterion and source, and against ``base``."""
    if goal.empty:
        return ""
    from ppgail.analysis.report import markdown_table

    cell = goal.assign(cell=[f"{'met' if m else 'MISSED'} ({r:.2f})"
                             for m, r in zip(goal.met, goal.ratio, strict=True)])
    order = list(dict.fromkeys(goal.criterion))
    t = cell.pivot(index="criterion", columns="source", values="cell").reindex(order).reset_index()
    text = ("\n\nThe chase goal on these starts (`ratio` <= 1 is met: pursuit and escape "
            "|source − expert| / tolerance, contact and distance / the expert's band, the "
            "feature Sinkhorns / their band's upper edge; [csv](long_horizon_goal.csv)):\n\n"
            + markdown_table(t, ""))
    if "verdict" in goal:
        lines = []
        for src, g in goal[goal.source != base].groupby("source", sort=False):
            worse = list(g.criterion[g.verdict == "worse"])
            better = list(g.criterion[g.verdict == "better"])
            lines.append(f"- {src}: better than {base} on {better or 'none'}; worse on "
                         f"{worse or 'none'}")
        text += f"\n\nAgainst {base} (met where it misses / missed where it meets):\n\n" + "\n".join(lines)
    return text


def last_points(snapshots: dict[int, object], final: int, share: float) -> list[int]:
    """The snapshot generations in the last ``share`` of ``final`` generations (``g >=
    (1 - share) * final``, ``g < final``; the final point is ``last.pt`` itself)."""
    lo = (1.0 - share) * final
    return sorted(g for g in snapshots if lo <= g < final)


def snapshot_sources(ckpt: Path, ds, policy_cfg, device, share: float,
                     where: str) -> tuple[dict[int, dict], int | None]:
    """``({generation: policies}, final generation)``: the snapshots beside ``ckpt`` (in its
    run dir's ``snapshots/``) of the last ``share`` of the run's generations (the run's
    length is ``last.pt``'s generation). Empty without snapshots or ``last.pt``."""
    from ppgail.models.checkpoint import load_policies, read_checkpoint
    from ppgail.train.run_state import snapshot_paths

    rdir = Path(ckpt).parent
    paths = snapshot_paths(rdir)
    last = rdir / "last.pt"
    if not paths or not last.exists():
        return {}, None
    final = int(read_checkpoint(last)[2].get("generation", 0))
    keep = last_points(paths, final, share)
    return {g: load_policies(paths[g], ds, policy_cfg, device, where)[0] for g in keep}, final


def chase_bands(chase: pd.DataFrame) -> dict[str, tuple[float, float]]:
    """``{metric: (expert value, band)}`` of a chase table (``long_horizon_chase.csv``)."""
    first = chase.drop_duplicates("metric")
    return {str(m): (float(e), float(b))
            for m, e, b in zip(first.metric, first.expert, first.band, strict=True)}


def snapshot_goals(ctx, init, steps: int, ref: dict, ref_feats: list, stdz, chase: pd.DataFrame,
                   feat: pd.DataFrame, summarise, tolerance: dict, bands: list,
                   distance: str = "feat_sinkhorn") -> dict[int, pd.DataFrame]:
    """``{generation: goal table}`` of ``ctx.snapshots`` (``{generation: policies}``): each
    rolled out from ``init`` for ``steps`` with the long-horizon section's policy noise stream
    (common random numbers: a snapshot with ``last.pt``'s weights gives ``gail_last``'s
    rollout), its chase metrics against the bands of ``chase`` and its feature distances
    against the band edges of ``feat`` (the same splits: the same stream, the reference's own
    rows skipped), so a snapshot is judged exactly as the sources of that section.
    ``ref_feats``: the reference's :func:`~ppgail.analysis.long_horizon.episode_features`."""
    from ppgail.analysis.compare import policy_rollout
    from ppgail.analysis.long_horizon import chase_table, episode_features, feature_table

    if not ctx.snapshots:
        return {}
    ev = ctx.cfg.evaluate
    states, feats = {"expert": ref}, {"expert": ref_feats}
    for gen, pols in sorted(ctx.snapshots.items()):
        ro = policy_rollout(ctx.arena, pols, init, steps, ctx.generator("long_horizon/policy"))
        states[f"g{gen}"] = {"pos": ro.pos, "heading": ro.heading, "present": ro.present}
        feats.update(episode_features({f"g{gen}": states[f"g{gen}"]}, stdz))
    ch = chase_table(states, chase_bands(chase), summarise)
    exp = feat[feat.source == "expert"]
    upper = {(r, d): float(u) for r, d, u in zip(exp.role, exp.distance, exp.band_upper, strict=True)}
    ft = feature_table(states, "expert", stdz, int(ev.feature_repeats), int(ev.feature_points),
                       ctx.generator("long_horizon/features", "cpu"), band=upper, feats=feats)
    tab = goal_table(ch, ft, tolerance, bands, sorted(stdz.mean), distance)
    return {int(src[1:]): g.drop(columns="source") for src, g in tab.groupby("source", sort=False)}


def sustained_table(goals: dict[int, pd.DataFrame]) -> pd.DataFrame:
    """``{generation: goal table of one point}`` as one table with a ``generation`` column."""
    cols = ["generation", *[c for c in COLUMNS if c != "source"]]
    parts = [g.assign(generation=gen) for gen, g in sorted(goals.items())]
    if not parts:
        return pd.DataFrame(columns=cols)
    return pd.concat(parts, ignore_index=True)[cols]


def sustained_shares(table: pd.DataFrame) -> dict[str, float]:
    """``{criterion: share of the points that meet it}`` of :func:`sustained_table`."""
    return {c: float(g.met.mean()) for c, g in table.groupby("criterion", sort=False)}


def sustained_text(sus: pd.DataFrame, final) -> str:
    """The summary's paragraph of :func:`sustained_table` (``final``: ``last.pt``'s generation)."""
    if sus.empty:
        return ""
    from ppgail.analysis.report import markdown_table

    gens = sorted(sus.generation.unique())
    shares = pd.DataFrame([{"criterion": c, "share met": v}
                           for c, v in sustained_shares(sus).items()])
    return (f"\n\nSustained over the last part of training, on these starts: the run's "
            f"snapshots at generations {gens[:-1]} and last.pt (generation {final}), each judged "
            "as above ([csv](long_horizon_sustained.csv), ![sustained](long_sustained.png)):\n\n"
            + markdown_table(shares, ".2f"))


def seeds_plot(ratios: dict, spans: dict, sources: list[str]):
    """Over runs (``scripts/goal_seeds.py``): each source's goal ratio per run (``ratios``:
    ``{label: ratio by source}``; met at <= 1) and, beside it, the range of the run's last 20 %
    of snapshots (``spans``: ``{label: (min, max)}``, runs with snapshots only)."""
    import matplotlib.pyplot as plt

    from ppgail.analysis.style import use_style

    use_style()
    labels = list(ratios)
    fig, ax = plt.subplots(figsize=(1.2 * len(labels) + 3, 3.6))
    width = 0.7 / max(len(sources), 1)
    for k, src in enumerate(sources):
        xs = np.arange(len(labels)) + (k - (len(sources) - 1) / 2) * width
        ax.plot(xs, [float(ratios[lb].get(src, np.nan)) for lb in labels], "o", label=src)
    drawn = [lb for lb in labels if lb in spans]
    for lb in drawn:
        ax.vlines(labels.index(lb) + 0.45, *spans[lb], color="0.4", lw=4,
                  label="last 20 % (snapshots)" if lb == drawn[0] else None)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_xlabel("run")
    ax.set_ylabel("goal ratio (met at <= 1)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def sustained_plot(table: pd.DataFrame):
    """Each criterion's ratio against the generation (met below the line at 1)."""
    import matplotlib.pyplot as plt

    from ppgail.analysis.style import use_style

    use_style()
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    for c, g in table.groupby("criterion", sort=False):  # the goal (the worst) wide, beneath
        kw = dict(lw=6, alpha=0.3, color="k", zorder=1) if c == GOAL else dict(lw=1.2, ls="--", marker="o")
        ax.plot(g.generation, g.ratio, label=f"{c} (the worst)" if c == GOAL else c, **kw)
    ax.axhline(1.0, color="k", lw=0.8)
    top = float(np.nanmax(table.ratio.to_numpy(float), initial=1.0))
    ax.set_ylim(0, max(1.1, 1.05 * top))
    ax.set_xlabel("generation (snapshots of the last part of training; the last point is last.pt)")
    ax.set_ylabel("ratio to the goal's limit (met <= 1)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig
