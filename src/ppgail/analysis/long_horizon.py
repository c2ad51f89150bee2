"""Long-horizon comparison from held-out initial states (issue 11, item 5).

Every source is rolled out for ``evaluate.horizon`` steps (default 200) from the frame-0
states of ``evaluate.horizon_episodes`` distinct VALIDATION windows:

* ``expert``: the reference. For a Couzin expert, the Couzin model of the expert's own config
  rolled out from the same states for the same horizon. For a video expert, the expert tracks
  themselves (windows of the same recording and identities chained from each initial window);
  when the tracks do not provide ``horizon`` frames after enough initial windows the horizon
  is truncated to what they provide and the section says so (fewer than 2 steps: an error);
* ``gail_best`` / ``gail_last``: the run's ``best.pt`` / ``last.pt``; ``bc``: ``paths.bc`` when
  it exists; ``random``: freshly initialised policies of the same architecture;
* with ``evaluate.role_swap``, ``bc_predator_gail_prey`` and ``gail_predator_bc_prey``: one
  role from ``last.pt``, the other from BC (:func:`role_swaps`);
* with ``evaluate.expert_swap`` (a Couzin expert), ``expert_predator_gail_prey`` and
  ``gail_predator_expert_prey``: one role from ``last.pt``, the other the expert's own Couzin
  rule (:func:`expert_swaps`, :mod:`ppgail.sim.mixed`).

Metrics: the swarm metrics of §6.1 and the inter-group series of
:mod:`ppgail.metrics.intergroup` (threat radius / contact distance from ``evaluate.*`` or
quantiles of the expert's predator-nearest-prey distance over the train windows), per step.
The band of a metric at step ``t`` is the reference's mean ± sd over episodes at ``t``;
``in_band`` is the fraction of a source's (episode, step) values inside it (so the reference
itself scores about 0.68 for a normal spread: that is the yardstick, not 1). The encoder-free
feature distances (:mod:`ppgail.metrics.transition_features`, standardised on the expert
train split) compare a random half of the reference episodes with the complementary half
of each source's episodes (same initial states, same sizes), ``evaluate.feature_repeats``
times; ``expert`` is the reference half against the other reference half (the band),
``in_band`` means the source's mean is within the band's mean + 2 sd. Per feature channel,
:mod:`ppgail.analysis.marginals` says where each source is furthest off (1-D Wasserstein of
the standardised channel against the whole reference; ``long_horizon_marginals.csv``, a heat
map and the turn histograms).

Every policy source draws its action noise from the same stream (``evaluate/long_horizon/
policy``: common random numbers), so sources with equal weights give equal rollouts and a
difference between two sources is not the noise of two draws. Paired against a baseline
(``evaluate.paired_base``; null: ``bc_start``, else ``bc``), :mod:`ppgail.analysis.paired`
says per metric whether a source is closer to the expert than the baseline by more than a
paired bootstrap over the initial states allows (``long_horizon_paired.csv``,
``long_paired.png``, metrics ``final/long/<source>/<metric>_gain|_gain_lo|_gain_hi|_delta``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ppgail.analysis import goal, paired
from ppgail.analysis.compare import couzin_rollout, metric_names, metric_series, policy_rollout
from ppgail.metrics import intergroup
from ppgail.metrics.transition_features import distances, fit_standardiser
from ppgail.seeding import numpy_rng

PLOT_SERIES = ("pursuit_alignment", "threatened_escape_alignment", "threatened_count",
               "contact", "predator_turn_rate", "prey_nn_distance")


class HorizonError(ValueError):
    """The expert reference cannot provide the requested horizon."""


TABLES = ("long_horizon.csv", "long_horizon_summary.csv", "long_horizon_features.csv",
          "long_horizon_paired.csv", "long_horizon_chase.csv", "long_horizon_goal.csv",
          "long_horizon_sustained.csv")


def table_metrics(tables: dict[str, pd.DataFrame]) -> dict[str, float]:
    """The metrics :func:`report` logs (``final/long/<source>/...``, ``final/goal/...``,
    ``final/sustained/...``) from its tables, keyed by the file each is written to
    (:data:`TABLES`; a missing or empty table adds nothing). One function for both ways in:
    the evaluate stage logging into MLflow, and :func:`read_metrics` reading an evaluate
    output directory back (``ppgail.analysis.ablation --evaluated``)."""
    def t(name):
        df = tables.get(name)
        return df if df is not None else pd.DataFrame()

    m = {}
    for r in t("long_horizon.csv").itertuples():
        for f in ("mean", "std", "in_band", "se"):
            m[f"final/long/{r.source}/{r.metric}_{f}"] = float(getattr(r, f))
    for r in t("long_horizon_summary.csv").to_dict("records"):
        m.update({f"final/long/{r['source']}/{k}": float(v) for k, v in r.items() if k != "source"})
    for r in t("long_horizon_features.csv").itertuples():
        for f in ("mean", "std", "in_band"):
            m[f"final/long/{r.source}/{r.role}/{r.distance}_{f}"] = float(getattr(r, f))
    for r in t("long_horizon_paired.csv").itertuples():
        for f in ("gain", "gain_lo", "gain_hi", "delta"):
            m[f"final/long/{r.source}/{r.metric}_{f}"] = float(getattr(r, f))
    for r in t("long_horizon_chase.csv").itertuples():
        m[f"final/long/{r.source}/{r.metric}_band_ratio"] = float(r.ratio)
    for r in t("long_horizon_goal.csv").itertuples():
        m[f"final/goal/{r.source}/{r.criterion}_met"] = float(r.met)
        m[f"final/goal/{r.source}/{r.criterion}_ratio"] = float(r.ratio)
    sus = t("long_horizon_sustained.csv")
    if not sus.empty:
        m["final/sustained/points"] = float(sus.generation.nunique())
        m.update({f"final/sustained/{c}_share": v for c, v in goal.sustained_shares(sus).items()})
    return m


def read_metrics(directory) -> dict[str, float]:
    """:func:`table_metrics` of the tables an evaluate stage wrote to ``directory``
    (``paths.evaluate``), for runs evaluated without MLflow (``tracker=none``): the finite
    values, as :class:`ppgail.analysis.report.Outputs` logs them. An error names the directory
    when it holds no ``long_horizon.csv``."""
    d = Path(directory)
    if not (d / "long_horizon.csv").is_file():
        raise FileNotFoundError(f"{d}: no long_horizon.csv (run the evaluate stage with its "
                                f"long_horizon section and paths.evaluate={d})")
    m = table_metrics({n: pd.read_csv(d / n) for n in TABLES if (d / n).is_file()})
    return {k: v for k, v in m.items() if math.isfinite(v)}  # as logged (Outputs.log)


def role_swaps(sources: dict, gail: str = "gail_last") -> dict:
    """The two mixed sources of ``evaluate.role_swap``: ``bc_predator_gail_prey`` (the GAIL
    prey against the BC predator) and ``gail_predator_bc_prey``, from ``sources[gail]`` and
    ``sources["bc"]``. They say which role's training moves a chase metric away from BC
    (an empty dict without a BC source, a GAIL source or a predator)."""
    g, b = sources.get(gail), sources.get("bc")
    if g is None or b is None or "predator" not in g or "predator" not in b:
        return {}
    return {"bc_predator_gail_prey": {**g, "predator": b["predator"]},
            "gail_predator_bc_prey": {**b, "predator": g["predator"]}}


def expert_swaps(ctx, init, steps: int, gail: str = "gail_last") -> tuple[dict, str]:
    """``({source: states}, reason)`` of ``evaluate.expert_swap``: ``expert_predator_gail_prey``
    (the Couzin predator against ``gail``'s prey) and ``gail_predator_expert_prey``, rolled out
    from ``init`` with :func:`ppgail.sim.mixed.mixed_rollout`. Empty, with the reason, where
    there is no Couzin expert with a predator or no ``gail`` source."""
    from ppgail.analysis.runs import couzin_model
    from ppgail.sim.mixed import mixed_rollout

    cfg, ds = ctx.cfg, ctx.ds
    pols = ctx.sources.get(gail)
    if str(cfg.expert.get("source", "")) != "couzin" or not cfg.expert.get("couzin"):
        return {}, "evaluate.expert_swap needs a Couzin expert (the rule stands in for a role)"
    if not int(ds.n_predators) or pols is None:
        return {}, f"evaluate.expert_swap needs a predator and {gail} ({gail[5:]}.pt)"
    model = couzin_model(cfg, ds, ctx.device)
    out = {}
    for name, rule in (("expert_predator_gail_prey", ("predator",)),
                       ("gail_predator_expert_prey", ("prey",))):
        ro = mixed_rollout(ctx.arena, model, pols, init, steps, rule,
                           ctx.generator(f"long_horizon/{name}"))
        out[name] = {"pos": ro.pos, "heading": ro.heading, "present": ro.present}
    return out, ""


def video_reference(ds, idx: torch.Tensor, horizon: int, n: int):
    """``(windows, states [E, S, A], steps)``: the chained expert tracks from up to ``n`` of the
    windows ``idx``, preferring those that reach ``horizon`` steps; ``steps`` < ``horizon``
    when the tracks are shorter (a stated truncation)."""
    from ppgail.analysis.movies import expert_sequence

    seqs = {int(w): expert_sequence(ds, horizon + 1, window=int(w)) for w in idx.tolist()}
    order = sorted(seqs, key=lambda w: -seqs[w]["pos"].shape[0])[:n]
    frames = min(seqs[w]["pos"].shape[0] for w in order)
    if frames < 3:
        raise HorizonError(f"the expert tracks give at most {frames} consecutive frames from the "
                           f"validation windows; evaluate.horizon={horizon} needs >= 2 steps")
    st = {k: torch.stack([seqs[w][k][:frames] for w in order]) for k in ("pos", "heading",
                                                                          "present")}
    return torch.tensor(order), st, frames - 1


def reference_from(cfg, ds, pool: torch.Tensor, horizon: int, n: int, device,
                   generator: torch.Generator):
    """``(init windows, expert states, steps, note)`` from the shuffled window ``pool``: the
    Couzin model of the expert config from the first ``n`` windows' states, or the chained
    expert tracks of up to ``4 n`` of them (:func:`video_reference`). Shared by the evaluate
    stage (validation windows) and the in-run ``ppgail.train.long_eval`` (training windows)."""
    from ppgail.analysis.runs import couzin_model
    from ppgail.sim.rollout import initial_state

    if str(cfg.expert.get("source", "")) == "couzin" and cfg.expert.get("couzin"):
        idx = pool[:n]
        ro = couzin_rollout(couzin_model(cfg, ds, device), initial_state(ds, idx, device),
                            horizon, generator)
        st = {"pos": ro.pos, "heading": ro.heading, "present": ro.present}
        return idx, st, horizon, "the Couzin model of the expert config from the same states"
    idx, st, steps = video_reference(ds, pool[:max(4 * n, n)], horizon, n)
    note = "the expert tracks chained from each initial window"
    if steps < horizon:
        note += (f"; TRUNCATED to {steps} steps (the tracks provide no longer consecutive "
                 f"clips from {len(idx)} windows)")
    return idx, st, steps, note


def reference(ctx, horizon: int, n: int):
    """``(init windows, expert states, steps, note)`` per the module docstring, from
    validation windows (:func:`reference_from`)."""
    idx, st, steps, note = reference_from(ctx.cfg, ctx.ds, ctx.windows(4 * n, "long_horizon"),
                                          horizon, n, ctx.device,
                                          ctx.generator("long_horizon/couzin"))
    if steps < horizon:
        note = note.replace("windows)", f"validation windows; evaluate.horizon={horizon})")
    return idx, st, steps, note


def all_series(st: dict, npred: int, radius: float, contact: float) -> dict[str, np.ndarray]:
    """Swarm and inter-group series ``{metric: [E, S]}`` of states ``pos [E, S, A, 2]`` etc."""
    out = metric_series(st["pos"], st["heading"], st["present"], npred)
    ig = intergroup.intergroup_series(st["pos"], st["heading"], st["present"], npred, radius,
                                      contact)
    out.update({k: v for k, v in ig.items() if k not in out})
    return out


def band_of(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step reference mean and sd over episodes (NaN-aware), ``[S]`` each."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(ref, 0), np.nanstd(ref, 0)


def metric_table(series: dict, ref_key: str = "expert") -> pd.DataFrame:
    """Rows (source, metric): pooled ``mean``/``std``, ``in_band`` (fraction of finite
    (episode, step) values inside the reference's per-step mean ± sd), ``n`` (values), and
    ``se``, the standard error of the mean over episodes: the sd of the per-episode means over
    the square root of the episodes with a value. The steps of one episode are not independent
    (``std`` pools them), the episodes are; two measurements of the same policies from the same
    starts with other noise streams differ by about ``se * sqrt(2)`` (docs/evaluation-metrics.md)."""
    rows = []
    for source, by in series.items():
        for metric, v in by.items():
            m, s = band_of(series[ref_key][metric])
            ok = np.isfinite(v) & np.isfinite(m)[None]
            inside = ok & (v >= (m - s)[None]) & (v <= (m + s)[None])
            fin = v[np.isfinite(v)]
            ep = band_of(v.T)[0]  # per-episode means (NaN-aware; NaN for an empty episode)
            ep = ep[np.isfinite(ep)]
            rows.append({"source": source, "metric": metric,
                         "mean": float(fin.mean()) if fin.size else math.nan,
                         "std": float(fin.std()) if fin.size else math.nan,
                         "in_band": float(inside.sum() / ok.sum()) if ok.any() else math.nan,
                         "n": int(fin.size),
                         "se": float(ep.std(ddof=1) / math.sqrt(ep.size)) if ep.size > 1 else math.nan})
    return pd.DataFrame(rows)


def episode_features(states: dict, standardiser) -> dict[str, list[dict[str, torch.Tensor]]]:
    """``{source: [{role: standardised features [M, F]} per episode]}`` of states
    ``{source: {"pos", "heading", "present"}}`` (one entry per initial state)."""
    return {src: [standardiser.features({k: v[i:i + 1] for k, v in st.items()})
                  for i in range(st["pos"].shape[0])] for src, st in states.items()}


def half_split(e: int, generator: torch.Generator) -> tuple[list[int], list[int]]:
    """Two disjoint random halves of ``e`` episodes (``e // 2`` each; an odd one left out):
    the split of every band here and in the in-run judge (``ppgail.train.long_eval``)."""
    perm = torch.randperm(e, generator=generator).tolist()
    return perm[: e // 2], perm[e // 2: 2 * (e // 2)]


def scalar_bands(st: dict, summarise, names, splits: int,
                 generator: torch.Generator) -> dict[str, tuple[float, float]]:
    """``{metric: (reference value, band)}`` of the scalar metrics ``names`` of the reference
    states ``st`` (``summarise(states) -> {metric: value}``). The band is mean + 2 sd, over
    ``splits`` random half splits of the reference episodes (:func:`half_split`), of
    ``|metric(half A) - metric(half B)|``: how far two expert samples of half the size lie
    apart, the scalar twin of the feature Sinkhorn's band. Shared by the in-run judge
    (``ppgail.train.long_eval``, training states) and the evaluate stage (held-out states).
    A metric ``summarise`` does not give is left out."""
    full = summarise(st)
    names = [m for m in names if m in full]
    diffs = {m: [] for m in names}
    for _ in range(int(splits) if names else 0):
        a, b = half_split(int(st["pos"].shape[0]), generator)
        sa = summarise({k: v[a] for k, v in st.items()})
        sb = summarise({k: v[b] for k, v in st.items()})
        for m in names:
            if m in sa and m in sb:
                diffs[m].append(abs(sa[m] - sb[m]))
    band = {}
    for m in names:
        d = torch.tensor(diffs[m], dtype=torch.float64)
        band[m] = (float(full[m]), float(d.mean() + 2 * d.std()) if d.numel() >= 2 else math.nan)
    return band


def chase_table(states: dict, bands: dict, summarise, ref_key: str = "expert") -> pd.DataFrame:
    """Rows (source, metric): the source's value, the reference's, the band of
    :func:`scalar_bands`, ``ratio = |value - reference| / band`` and ``in_band`` (ratio <= 1),
    for every source but the reference. The goal's "within the expert band" for a scalar
    chase metric (contact rate, distance to the nearest prey)."""
    rows = []
    for src, st in states.items():
        if src == ref_key:
            continue
        vals = summarise(st)
        for m, (ref, band) in bands.items():
            v = float(vals.get(m, math.nan))
            ratio = abs(v - ref) / band if band > 0 else math.nan
            rows.append({"source": src, "metric": m, "value": v, "expert": ref, "band": band,
                         "ratio": ratio, "in_band": bool(ratio <= 1.0)})
    return pd.DataFrame(rows)


def feature_table(states: dict, ref_key: str, standardiser, repeats: int, points: int,
                  generator: torch.Generator, band: dict | None = None,
                  feats: dict | None = None) -> pd.DataFrame:
    """Rows (source, role, distance): mean/sd over ``repeats`` half splits (module docstring).
    Within a repeat every source gets the same split and the same point subsamples (common
    random numbers), so equal states score equal distances.
    ``band`` (``{(role, distance): upper}``, from an earlier table of the same reference)
    skips the reference-against-itself rows and judges against those edges instead.
    ``feats``: :func:`episode_features` of ``states`` when the caller has them already."""
    e = states[ref_key]["pos"].shape[0]
    if e < 4:
        raise ValueError(f"the feature band needs >= 4 initial states, got {e} "
                         "(raise evaluate.horizon_episodes)")
    feats = episode_features(states, standardiser) if feats is None else feats
    vals: dict = {}
    for _ in range(int(repeats)):
        a, b = half_split(e, generator)
        for role in standardiser.mean:
            xa = torch.cat([feats[ref_key][i][role] for i in a])
            draws = generator.get_state()  # every source subsamples with the same draws
            for src in states:
                if band is not None and src == ref_key:
                    continue
                yb = torch.cat([feats[src][i][role] for i in b])
                if xa.shape[0] < 2 or yb.shape[0] < 2:
                    continue
                generator.set_state(draws)
                for name, v in distances(xa, yb, generator, points).items():
                    vals.setdefault((src, role, name), []).append(v)
    rows = []
    for (src, role, name), v in vals.items():
        rows.append({"source": src, "role": role, "distance": name,
                     "mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1
                     else math.nan, "repeats": len(v)})
    tab = pd.DataFrame(rows)
    if not tab.empty:
        if band is None:
            ref = tab[tab.source == ref_key].set_index(["role", "distance"])
            upper = ref["mean"] + 2 * ref["std"]
        else:
            upper = band
        tab["band_upper"] = [float(upper.get((r, d), math.nan))
                             for r, d in zip(tab.role, tab.distance, strict=True)]
        tab["in_band"] = (tab["mean"] <= tab["band_upper"]).astype(float)
    return tab


def chase_summariser(npred: int, radius: float, contact: float):
    """``summarise(states) -> {metric: value}`` of the chase tables (the in-run judge's)."""
    from ppgail.train.long_eval import summary

    def summarise(st):
        return summary(st, npred, radius, contact)

    return summarise


def held_out_chase(ctx, states: dict, npred: int, radius: float, contact: float) -> pd.DataFrame:
    """:func:`chase_table` of ``train.long_eval.chase_metrics`` on these (held-out) states,
    with the bands of the expert's own episodes (``train.long_eval.chase_splits`` half
    splits, stream ``evaluate/long_horizon/chase_band``). Empty without a predator."""
    node = ctx.cfg.train.get("long_eval") or {}
    names = [str(x) for x in (node.get("chase_metrics") or ())]
    if not npred or not names:
        return pd.DataFrame(columns=["source", "metric", "value", "expert", "band", "ratio", "in_band"])
    summarise = chase_summariser(npred, radius, contact)
    bands = scalar_bands(states["expert"], summarise, names, int(node.get("chase_splits", 20)),
                         ctx.generator("long_horizon/chase_band", "cpu"))
    return chase_table(states, bands, summarise)


def chase_text(chase: pd.DataFrame) -> str:
    if chase.empty:
        return ""
    from ppgail.analysis.report import markdown_table

    ratio = chase.pivot(index="metric", columns="source", values="ratio").reset_index()
    band = chase.drop_duplicates("metric")[["metric", "expert", "band"]]
    return ("\n\nThe chase metrics against the expert's band on these starts (`ratio` = |source − "
            "expert| / band, inside at <= 1; the band is mean + 2 sd of |half A − half B| over "
            "half splits of the expert's own episodes, as the in-run judge's; "
            "[csv](long_horizon_chase.csv)):\n\n" + markdown_table(band, ".3g") + "\n\n"
            + markdown_table(ratio, ".2f"))


def paired_base(ev, sources) -> str | None:
    """The baseline of the paired table among the policy ``sources``: ``evaluate.paired_base``,
    or (null) ``bc_start`` (GAIL's starting point) if it is a source, else ``bc``, else None. A
    named base that is not a policy source is an error naming the field and the sources."""
    want = ev.get("paired_base")
    if want is not None:
        if str(want) not in sources:
            raise ValueError(f"evaluate.paired_base={want!r} is not a policy source of this "
                             f"evaluation; policy sources: {list(sources)}")
        return str(want)
    return next((b for b in ("bc_start", "bc") if b in sources), None)


def paired_text(pair: pd.DataFrame, base: str | None, shown: list[str]) -> str:
    """The paired-comparison part of the section (empty without a base or a shown source)."""
    from ppgail.analysis.report import markdown_table

    if not base or not shown:
        return ""
    t = pair[pair.source.isin(shown)].copy()
    t["cell"] = [f"{g:+.3g} [{lo:+.3g}, {hi:+.3g}] {v}" for g, lo, hi, v in
                 zip(t.gain, t.gain_lo, t.gain_hi, t.verdict, strict=True)]
    cells = t.pivot(index="metric", columns="source", values="cell").reindex(
        list(dict.fromkeys(t.metric))).reset_index()
    counts = ", ".join(f"{src}: " + " / ".join(f"{(t[t.source == src].verdict == v).sum()} {v}"
                                                for v in paired.VERDICTS) for src in shown)
    return (f"\n\nPaired against `{base}` ([csv](long_horizon_paired.csv), "
            "![paired](long_paired.png)): the gain `|base - expert| - |source - expert|` of "
            "each metric's mean (> 0: closer to the expert than the base) with its 95 % paired "
            "bootstrap interval over the initial states; the policy sources share their noise "
            "draws, so equal weights give equal rollouts. `closer` / `further`: the interval "
            f"excludes 0; `tie`: these episodes do not tell them apart. Verdicts: {counts}.\n\n"
            + markdown_table(cells, ".3g"))


def tracks_frame(st: dict, names: list[str], npred: int) -> pd.DataFrame:
    """The tracks table of states ``pos [E, S, A, 2]`` (track_id = agent index, present rows)."""
    pos = st["pos"].detach().cpu().numpy()
    present = st["present"].detach().cpu().numpy().reshape(-1).astype(bool)
    e, s, a, _ = pos.shape
    ee, tt, aa = np.meshgrid(np.arange(e), np.arange(s), np.arange(a), indexing="ij")
    df = pd.DataFrame({
        "recording": np.asarray(names, dtype=object)[ee.reshape(-1)],
        "frame": tt.reshape(-1).astype(np.int64),
        "track_id": aa.reshape(-1).astype(np.int64),
        "role": np.where(aa.reshape(-1) < npred, "predator", "prey"),
        "x": pos[..., 0].reshape(-1).astype(np.float32),
        "y": pos[..., 1].reshape(-1).astype(np.float32),
        "confidence": np.float32("nan"),
    })
    return df[present].reset_index(drop=True)


def write_source_tracks(path, st: dict, source: str, ctx, windows: list[int], steps: int):
    """One tracks Parquet per source (``ppgail.data.schema``): a recording per initial state,
    ``source`` in every recording's metadata and in ``evaluate`` (with horizon, windows)."""
    from ppgail.data.schema import make_recording_meta, write_tracks

    ds, cfg = ctx.ds, ctx.cfg
    sc = ds.scaling
    dt = float(sc.get("dt", 1.0)) or 1.0
    recs = (ds.meta or {}).get("recordings") or {}
    first = next(iter(recs.values()), {}) if isinstance(recs, dict) else {}
    fps = float(first.get("fps", 1.0 / dt)) if isinstance(first, dict) else 1.0 / dt
    names = [f"{source}_{i:03d}" for i in range(st["pos"].shape[0])]
    meta = {n: make_recording_meta(fps=fps, dt=dt, width=float(sc["width"]),
                                   height=float(sc["height"]), source=source,
                                   units="px" if ctx.units == "px" else "arena")
            for n in names}
    extra = {"evaluate": {"source": source, "expert": str(cfg.expert.name), "horizon": steps,
                          "initial_windows": [int(w) for w in windows]}}
    return write_tracks(tracks_frame(st, names, int(ds.n_predators)), path, meta, extra)


def report(ctx, out) -> None:
    """Section "Long-horizon comparison" of ``summary.md`` (module docstring)."""
    from ppgail.analysis import long_horizon_plots as plots
    from ppgail.analysis import marginals
    from ppgail.analysis.report import markdown_table
    from ppgail.sim.rollout import initial_state

    cfg, ds = ctx.cfg, ctx.ds
    ev = cfg.evaluate
    horizon, n = int(ev.horizon), int(ev.horizon_episodes)
    if horizon < 1 or n < 1:
        raise ValueError(f"evaluate.horizon and evaluate.horizon_episodes must be >= 1, got "
                         f"{horizon} and {n}")
    npred = int(ds.n_predators)
    base = paired_base(ev, ctx.sources)  # before the rollouts: a bad name fails at once
    idx, ref, steps, note = reference(ctx, horizon, n)
    init = initial_state(ds, idx, ctx.device)
    states = {"expert": ref}
    for name, pols in ctx.sources.items():  # one noise stream for all: common random numbers
        ro = policy_rollout(ctx.arena, pols, init, steps, ctx.generator("long_horizon/policy"))
        states[name] = {"pos": ro.pos, "heading": ro.heading, "present": ro.present}
    if ev.get("expert_swap", False):
        swaps, why = expert_swaps(ctx, init, steps)
        states.update(swaps)
        if why:
            out.skipped["expert_swap"] = why
    radius, contact = intergroup.configured_radii(ctx.cfg, ds)
    series = {s: all_series(st, npred, radius, contact) for s, st in states.items()}
    tab = metric_table(series)
    summ = pd.DataFrame([{"source": s, **intergroup.intergroup_summary(
        st["pos"], st["heading"], st["present"], npred, radius, contact)}
        for s, st in states.items()])
    stdz = fit_standardiser(ds, int(ev.feature_k), bool(ev.get("feature_headings", False)))
    per_episode = episode_features(states, stdz)
    feat = feature_table(states, "expert", stdz, int(ev.feature_repeats), int(ev.feature_points),
                         ctx.generator("long_horizon/features", "cpu"), feats=per_episode)
    per_source = {s: {r: torch.cat([ep[r] for ep in eps]) for r in eps[0]}
                  for s, eps in per_episode.items()}
    marg = marginals.marginal_table(per_source, stdz)
    chase = held_out_chase(ctx, states, npred, radius, contact)
    tol, goal_bands, _ = goal.settings(cfg)
    goals = goal.against(goal.goal_table(chase, feat, tol, goal_bands, sorted(stdz.mean)), base)
    tables = {"long_horizon.csv": tab, "long_horizon_summary.csv": summ,
              "long_horizon_features.csv": feat, "long_horizon_marginals.csv": marg,
              "long_horizon_chase.csv": chase, "long_horizon_goal.csv": goals}   # name -> written
    for name, df in tables.items():
        out.csv(df, name)
    sus = pd.DataFrame()
    if ctx.snapshots and "gail_last" in states:
        per = goal.snapshot_goals(ctx, init, steps, ref, per_episode["expert"], stdz, chase, feat,
                                  chase_summariser(npred, radius, contact), tol, goal_bands)
        final = goals[goals.source == "gail_last"][goal.COLUMNS].drop(columns="source")
        per[int(ctx.final_generation)] = final  # last.pt: the final point
        sus = tables["long_horizon_sustained.csv"] = goal.sustained_table(per)
        out.csv(sus, "long_horizon_sustained.csv")
        out.fig(goal.sustained_plot(sus), "long_sustained.png")
    elif ctx.snapshots:
        out.skipped["sustained"] = "the snapshots need gail_last (last.pt beside them)"
    pair = pd.DataFrame()
    if base:
        pair = paired.paired_table(series, base, resamples=int(ev.get("paired_resamples", 2000)),
                                   rng=numpy_rng(int(cfg.seed), "evaluate/long_horizon/paired"))
        tables["long_horizon_paired.csv"] = pair
        out.csv(pair, "long_horizon_paired.csv")
    else:
        out.skipped["paired"] = "no bc_start or bc source to pair against (evaluate.paired_base)"
    m = {"final/long/horizon": float(steps), "final/long/threat_radius": radius,
         "final/long/contact_distance": contact}
    m.update(table_metrics(tables))
    out.log(m)
    metrics = [k for k in metric_names(npred) + PLOT_SERIES if k in series["expert"]]
    links = []
    for k in metrics:
        out.fig(plots.metric_over_time(series, k, ctx.units, steps), f"long_{k}.png")
        links.append(f"![{k}](long_{k}.png)")
    gail = "gail_best" if "gail_best" in series else next(iter(ctx.sources), None)
    if npred and gail:
        out.fig(plots.pursuit_panels(series, ("expert", gail), ctx.units), "long_pursuit.png")
        links.insert(0, "![pursuit](long_pursuit.png)")
    out.fig(marginals.heatmap(marg), "long_marginals.png")
    shown = [x for x in ("gail_best", "gail_last") if base and x in states and x != base]
    if shown:
        out.fig(paired.gain_plot(pair, shown, list(series["expert"])), "long_paired.png")
    out.fig(marginals.turn_histograms(per_source, stdz, float(ctx.arena.max_turn)), "long_turns.png")
    off = []
    for src in (s for s in states if s != "expert"):
        worst = marginals.largest(marg, src)
        off.append(f"- {src}: " + "; ".join(
            f"{role} " + ", ".join(f"`{f}` {w:.2f}" for f, w in top)
            for role, top in worst.items()))
    files = []
    for s, st in states.items():
        p = write_source_tracks(out.dir / "tracks" / f"{s}.parquet", st, s, ctx,
                                idx.tolist(), steps)
        out.add(p)
        files.append(f"[{s}](tracks/{s}.parquet)")
    pivot = tab.pivot(index="metric", columns="source", values="mean").reindex(
        [k for k in tab.metric.unique()])
    inb = tab.pivot(index="metric", columns="source", values="in_band").reindex(pivot.index)
    se = tab.pivot(index="metric", columns="source", values="se").reindex(pivot.index)
    cols = ["source"] + [c for c in summ.columns if c != "source"]
    feat_show = (feat.pivot_table(index=["role", "distance"], columns="source", values="mean")
                 .reset_index() if not feat.empty else feat)
    out.section(
        f"Long-horizon comparison ({steps} steps, held-out initial states)",
        f"{len(idx)} validation initial states (windows {idx.tolist()}), horizon **{steps} "
        f"steps**; expert reference: {note}. Sources: {', '.join(states)}. Threat radius "
        f"{radius:.3g} {ctx.units}, contact distance {contact:.3g} {ctx.units}"
        f"{'' if npred == 0 else ' (evaluate.threat_radius / contact_distance, else expert quantiles)'}."
        "\n\nMean over episodes and steps ([csv](long_horizon.csv)):\n\n" + markdown_table(pivot.reset_index(), ".3g")
        + "\n\nIts standard error over episodes (`se`: the sd of the per-episode means / "
        "sqrt(episodes); the same policies measured again with another noise stream land "
        "about `se * sqrt(2)` away):\n\n" + markdown_table(se.reset_index(), ".2g")
        + "\n\n`in_band` (fraction of a source's values inside the expert's per-step mean ± sd; "
        "the expert's own value is the yardstick):\n\n" + markdown_table(inb.reset_index(), ".2f")
        + "\n\nInter-group summary ([csv](long_horizon_summary.csv); time to first contact in "
        "steps over the worlds that make contact, `contact_worlds` their fraction; NaN = never):"
        "\n\n" + markdown_table(summ[cols], ".3g")
        + chase_text(chase)
        + goal.goal_text(goals, base)
        + goal.sustained_text(sus, ctx.final_generation)
        + "\n\nEncoder-free feature distances (mean over half splits; `expert` = the band; "
        "[csv](long_horizon_features.csv)):\n\n" + markdown_table(feat_show, ".3g")
        + paired_text(pair, base, shown)
        + "\n\nWhere each source is furthest from the expert, per feature channel (1-D "
        "Wasserstein of the standardised channel, in expert sd; [csv](long_horizon_marginals.csv), "
        "![marginals](long_marginals.png), ![turns](long_turns.png)):\n\n" + "\n".join(off)
        + "\n\nTracks tables: " + ", ".join(files) + "\n\n" + "\n\n".join(links),
    )
