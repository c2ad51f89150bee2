"""Which way each policy turns where the chase is decided, on the expert's own validation frames.

The long-horizon escape alignment (``ppgail.metrics.intergroup``) is a property of a whole
rollout: a tight school that the predator follows from behind is "escaping" although no prey
turns away (docs/results.md, session 14). This section asks each policy the per-frame question
on the expert's states, where the expert's answer is known:

* **prey turn away**: on frames where the focal prey's predator row (row 0) is present and
  closer than ``r`` arena units, the share of frames on which the deterministic action turns
  away from the predator, ``sign(a - 0.5) == -sign(dy)`` (``dy``: the predator's lateral offset
  in the focal frame, +y = left; ``a > 0.5`` turns left, ``ppgail.data.features``). The Couzin
  prey turn straight away inside their threat radius (8), so the expert's own share is high;
* **predator turns toward**: on frames where some prey is closer than ``r``, the share on
  which the predator turns toward its nearest present prey, ``sign(a - 0.5) == sign(dy)``.

Frames without a turn (``a == 0.5``) or with the target dead ahead (``dy == 0``) count as
not turning the expert's way. The expert's share is read from the dataset's action channel on
the same frames. ``evaluate.flee_radii`` (arena units) sets the radii.
"""

from __future__ import annotations

import pandas as pd
import torch

from ppgail.analysis.report import markdown_table
from ppgail.analysis.style import source_color, use_style
from ppgail.train.bc import target_actions, window_chunks
from ppgail.train.stratify import window_attack_frames


def _frames(x: torch.Tensor, mask: torch.Tensor, role: str, radius: float, dist_scale: float):
    """``(near [B, T, A], dy [B, T, A])``: the attack frames of ``role`` within ``radius``
    (:func:`ppgail.train.stratify.window_attack_frames`) and the target's lateral offset (prey:
    the predator row; predator: the nearest present row)."""
    near = window_attack_frames(x, mask, role, 1, radius, dist_scale)
    if role == "prey":
        return near, x[..., 0, 2]
    rng = torch.hypot(x[..., 0], x[..., 1]).masked_fill(~mask, float("inf"))
    return near, x[..., 1].gather(-1, rng.argmin(-1, keepdim=True))[..., 0]


def turn_rates(policies: dict, ds, idx: torch.Tensor, radii, per_chunk: int = 16,
               roles=("predator", "prey")) -> pd.DataFrame:
    """One row per (source, role, radius): ``frames`` (the number of frames near the target)
    and ``share`` (turning the expert's way: away from the predator for prey, toward the nearest
    prey for the predator). ``policies``: ``{source: {role: policy}}``; the source ``expert``
    (the dataset's actions) is added first. ``roles``: the roles asked."""
    if int(ds.n_predators) != 1:
        raise ValueError("the flee section needs a predator-prey expert with one predator "
                         f"(this one has {int(ds.n_predators)})")
    scale = float(ds.scaling["dist_scale"])
    counts: dict[tuple, list[int]] = {}
    for role in roles:
        t = ds.roles[role]
        sign = -1.0 if role == "prey" else 1.0
        for b in window_chunks(idx.to(t.x.device), per_chunk):
            x, m = t.x[b], t.mask[b]
            target, valid = target_actions(x, m, t.agent_mask[b])
            acts = {"expert": target}
            with torch.no_grad():
                for src, pols in policies.items():
                    acts[src] = pols[role](x[..., :-1], m, deterministic=True)
            for r in radii:
                near, dy = _frames(x, m, role, float(r), scale)
                near = near & valid
                want = torch.sign(dy) * sign
                for src, a in acts.items():
                    c = counts.setdefault((src, role, float(r)), [0, 0])
                    c[0] += int(near.sum())
                    c[1] += int(((torch.sign(a - 0.5) == want) & (want != 0) & near).sum())
    rows = [{"source": s, "role": role, "radius": r, "frames": n,
             "share": (k / n) if n else float("nan")} for (s, role, r), (n, k) in counts.items()]
    return pd.DataFrame(rows)


def check_windows(ds, windows: int = 256, seed: int = 0) -> torch.Tensor:
    """The windows :func:`flee_check` reads: up to ``windows`` of the validation split (the
    training split when there is none), drawn with the named stream ``bc/turn_check``."""
    from ppgail.seeding import generator

    pool = ds.split.get("val")
    if pool is None or not len(pool):
        pool = ds.split["train"]
    pool = pool.cpu()
    return pool[torch.randperm(pool.numel(), generator=generator(int(seed), "bc/turn_check"))[:int(windows)]]


def epoch_share(ds, role: str, radius: float = 8.0, windows: int = 256, seed: int = 0):
    """``policy -> {"val_turn_share", "expert_turn_share"}`` of ``role`` on :func:`check_windows`,
    for BC's per-epoch history (``ppgail.train.bc.fit_bc``'s ``epoch_metrics``); None without
    exactly one predator."""
    if int(ds.n_predators) != 1:
        return None
    idx = check_windows(ds, windows, seed)
    ref = turn_rates({}, ds, idx, [float(radius)], roles=(role,)).set_index(["source", "role"])
    expert = float(ref.loc[("expert", role), "share"])

    def share(policy) -> dict[str, float]:
        tab = turn_rates({"policy": {role: policy}}, ds, idx, [float(radius)],
                         roles=(role,)).set_index(["source", "role"])
        return {"val_turn_share": float(tab.loc[("policy", role), "share"]), "expert_turn_share": expert}

    return share


def turn_learned(share: float, expert: float) -> bool:
    """The turn check's rule: False when the expert turns its way more often than chance and
    ``share`` is nearer chance (0.5) than the expert's share, i.e. below ``(0.5 + expert) / 2``."""
    return not (expert > 0.5 and share < 0.5 * (0.5 + expert))


def row_learned(row: dict) -> bool:
    """:func:`turn_learned` of a BC history row (``val_turn_share``, ``expert_turn_share``;
    :func:`epoch_share`): the ``bc.turn_wait`` test."""
    return turn_learned(float(row["val_turn_share"]), float(row["expert_turn_share"]))


def flee_check(policies: dict, ds, radius: float = 8.0, windows: int = 256, seed: int = 0) -> dict[str, dict]:
    """Does each role of ``policies`` (``{role: policy}``) turn the expert's way near its
    target? ``{role: {"share", "expert", "frames", "radius", "learned"}}`` on up to ``windows`` validation
    windows (the training split when there is none), drawn with the named stream
    ``bc/turn_check`` of ``seed``, at ``radius`` arena units (:func:`turn_rates`).

    ``learned`` is False when the share is nearer chance (0.5) than the expert's, i.e. below
    ``(0.5 + expert) / 2``, and the expert's own share is above chance. Such a BC prey has not
    learned the flee, and GAIL started from it did not find it either (docs/results.md, session
    20: seed 7's BC prey turned away on 49 % of the frames, the expert on 89 %). ``{}`` without
    exactly one predator."""
    if int(ds.n_predators) != 1:
        return {}
    tab = turn_rates({"policy": policies}, ds, check_windows(ds, windows, seed),
                     [float(radius)]).set_index(["source", "role"])
    out = {}
    for role in policies:
        share, expert = float(tab.loc[("policy", role), "share"]), float(tab.loc[("expert", role), "share"])
        out[role] = {"share": share, "expert": expert, "frames": int(tab.loc[("policy", role), "frames"]),
                     "radius": float(radius),
                     "learned": turn_learned(share, expert)}
    return out


def flee_warnings(check: dict[str, dict], what: str = "BC") -> list[str]:
    """One line per role of :func:`flee_check` that has not learned its turn, naming the
    role, both shares and the radius."""
    verb = {"prey": "turn away from the predator", "predator": "turns toward its nearest prey"}
    return [f"{what} {role} {verb.get(role, 'turns the expert way')} on {c['share']:.0%} of the "
            f"{c['frames']} validation frames with its target within {c['radius']:g} units, the "
            f"expert on {c['expert']:.0%} (chance: 50 %): nearer chance than the expert"
            + (". GAIL from such a BC prey did not learn the flee in the run measured; there the "
               "prey's BC learned it suddenly a few epochs after the 30-epoch cap, so try a larger "
               "bc.turn_wait or bc.max_epochs for the prey (docs/results.md, session 20)"
               if role == "prey" else "")
            for role, c in check.items() if not c["learned"]]


def plot_rates(tab: pd.DataFrame):
    """Bars of :func:`turn_rates` per source, one panel per (role, radius), with the share a
    policy that ignores the target would reach (0.5) dashed."""
    import matplotlib.pyplot as plt

    use_style()
    panels = list(tab[["role", "radius"]].drop_duplicates().itertuples(index=False))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.4), squeeze=False)
    for ax, (role, radius) in zip(axes[0], panels, strict=True):
        t = tab[(tab.role == role) & (tab.radius == radius)]
        ax.bar(t.source, t.share, color=[source_color(str(s).split("_")[0]) for s in t.source])
        ax.axhline(0.5, ls="--", lw=1, color="0.4")
        ax.set_ylim(0, 1)
        what = "turns away from the predator" if role == "prey" else "turns toward the nearest prey"
        ax.set_title(f"{role} {what}\n(within {radius:g} units)", fontsize=10)
        ax.tick_params(axis="x", rotation=35)
    axes[0][0].set_ylabel("share of frames")
    fig.tight_layout()
    return fig


def report(ctx, out) -> None:
    """Section "Turning where the chase is decided": :func:`turn_rates` of the expert, BC, the
    GAIL policies and random ones on the validation windows."""
    ds = ctx.ds
    if int(ds.n_predators) != 1:
        out.skipped["flee"] = "needs a predator-prey expert with one predator"
        return
    idx = ctx.windows(int(ctx.cfg.evaluate.get("flee_windows", 256)), "flee")
    radii = [float(r) for r in ctx.cfg.evaluate.get("flee_radii", [3.0, 8.0])]
    keep = [s for s in ("bc", "gail_best", "gail_last", "random") if s in ctx.sources]
    tab = turn_rates({s: ctx.sources[s] for s in keep}, ds, idx, radii)
    out.csv(tab, "flee.csv")
    out.fig(plot_rates(tab), "flee.png")
    for row in tab.itertuples():
        out.log({f"eval_final/flee/{row.source}/{row.role}/share_r{row.radius:g}": row.share})
    wide = tab.pivot_table(index=["role", "radius", "frames"], columns="source", values="share",
                           sort=False)
    wide = wide[["expert", *keep]].reset_index()
    out.section(
        "Turning where the chase is decided",
        f"{idx.numel()} validation windows. Share of frames on which the deterministic action turns "
        "the expert's way: prey away from the predator, when it is within `radius` arena units; "
        "the predator toward its nearest prey, when one is within `radius`. `expert`: the "
        "dataset's own actions on the same frames; a policy that ignores the target turns its way "
        "on about half. ([csv](flee.csv))\n\n"
        + markdown_table(wide) + "\n![flee](flee.png)\n")
