"""Tracking quality against ground truth (py-motmetrics; thesis §3.2.1 reports count MAE).

Tracks and ground truth are matched per frame by centroid distance (Hungarian, within
``threshold`` pixels - the stage sets it in prey body lengths); a predator is only ever matched
to the predator. Reported per class and overall: MOTA, MOTP (px), IDF1, IDP, IDR, ID switches,
fragmentations, misses, false positives, and the per-frame count MAE of each class (the
thesis' detection-quality measure: |#tracked - #true| averaged over frames).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

METRICS = ["mota", "motp", "idf1", "idp", "idr", "num_switches", "num_fragmentations",
           "num_misses", "num_false_positives", "precision", "recall", "mostly_tracked",
           "num_unique_objects"]


class EvalError(ValueError):
    """Tracks and ground truth cannot be compared; the message says why."""


def _accumulate(gt: pd.DataFrame, hyp: pd.DataFrame, threshold: float, frames: np.ndarray):
    import motmetrics as mm

    acc = mm.MOTAccumulator(auto_id=False)
    g_by = {f: g for f, g in gt.groupby("frame")}
    h_by = {f: h for f, h in hyp.groupby("frame")}
    empty = gt.iloc[:0]
    for f in frames:
        g = g_by.get(f, empty)
        h = h_by.get(f, empty)
        gp = g[["x", "y"]].to_numpy(float)
        hp = h[["x", "y"]].to_numpy(float)
        d = np.hypot(gp[:, None, 0] - hp[None, :, 0], gp[:, None, 1] - hp[None, :, 1]) if len(gp) and len(hp) \
            else np.zeros((len(gp), len(hp)))
        same_role = g["role"].astype(str).to_numpy()[:, None] == h["role"].astype(str).to_numpy()[None, :]
        d = np.where((d <= threshold) & same_role, d, np.nan)
        acc.update(g["key"].to_numpy(), h["key"].to_numpy(), d, frameid=int(f))
    return acc


def evaluate_tracks(tracks: pd.DataFrame, gt: pd.DataFrame, threshold: float) -> dict[str, Any]:
    """Metrics per recording and class (``prey``, ``predator``, ``all``) + count MAE.

    ``tracks`` and ``gt`` are tracks tables in the same pixel frame.
    """
    import motmetrics as mm

    if threshold <= 0:
        raise EvalError(f"the matching threshold must be > 0 px, got {threshold}")
    out: dict[str, Any] = {"threshold_px": float(threshold), "recordings": {}}
    recs = sorted(set(gt["recording"].unique()))
    missing = sorted(set(tracks["recording"].unique()) - set(recs))
    if not recs:
        raise EvalError("the ground truth is empty")
    mh = mm.metrics.create()
    for rec in recs:
        g = gt[gt["recording"] == rec].copy()
        h = tracks[tracks["recording"] == rec].copy()
        if h.empty:
            raise EvalError(f"recording {rec!r} of the ground truth has no tracks "
                            f"(tracks hold {sorted(tracks['recording'].unique())[:5]})")
        # numeric keys (motmetrics wants numbers); the role keeps predator and prey ids apart
        g["key"] = (g["role"].astype(str) == "predator").astype(np.int64) * 10**12 + g["track_id"]
        h["key"] = (h["role"].astype(str) == "predator").astype(np.int64) * 10**12 + h["track_id"]
        frames = np.arange(int(g["frame"].min()), int(g["frame"].max()) + 1)
        res: dict[str, Any] = {}
        for cls in ("all", "prey", "predator"):
            gc = g if cls == "all" else g[g["role"].astype(str) == cls]
            hc = h if cls == "all" else h[h["role"].astype(str) == cls]
            if gc.empty:
                continue
            acc = _accumulate(gc, hc, threshold, frames)
            summ = mh.compute(acc, metrics=METRICS, name=cls)
            r = {k: float(summ[k].iloc[0]) for k in METRICS}
            ng = gc.groupby("frame").size().reindex(frames, fill_value=0)
            nh = hc.groupby("frame").size().reindex(frames, fill_value=0)
            r["count_mae"] = float(np.abs(nh - ng).mean())
            r["count_bias"] = float((nh - ng).mean())
            res[cls] = r
        out["recordings"][rec] = res
    # totals: frame-weighted means over recordings
    tot: dict[str, dict[str, float]] = {}
    for cls in ("all", "prey", "predator"):
        rows = [r[cls] for r in out["recordings"].values() if cls in r]
        if rows:
            tot[cls] = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    out["mean"] = tot
    if missing:
        out["tracks_without_ground_truth"] = missing
    return out
