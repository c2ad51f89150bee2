"""Tracks -> identity fragments, the known animal count and global fragments.

An **individual fragment** is a stretch of one track during which its identity is not in
doubt: the fish is detected (not interpolated) and no other prey is closer than
``split_distance`` body lengths. Tracks are cut wherever that stops holding - at merges
(interpolated rows: the detector saw one blob for two fish), at crossings and at close
encounters - and the ambiguous stretches become **crossing fragments** of their own
(idtracker.ai's "individual" vs "crossing" blobs, Romero-Ferrero et al. 2019).

A **global fragment** is a set of N individual fragments that coexist in one frame: all
animals visible and separate, so the N fragments are N different animals - labelled training
data for the appearance model (idtracker.ai's "global fragments").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree


@dataclass
class Fragments:
    """``rows``: the prey rows with a ``fragment`` column; ``table``: one row per fragment
    (``fragment, track_id, start, end, n, ambiguous`` and start/end position and velocity)."""

    rows: pd.DataFrame
    table: pd.DataFrame


def close_rows(prey: pd.DataFrame, radius: float) -> np.ndarray:
    """Per row: another prey of the same frame lies within ``radius`` px (one KD-tree per frame)."""
    close = np.zeros(len(prey), bool)
    xy = prey[["x", "y"]].to_numpy(float)
    fr = prey["frame"].to_numpy()
    order = np.argsort(fr, kind="stable")
    bounds = np.flatnonzero(np.diff(fr[order])) + 1
    for idx in np.split(order, bounds):
        if len(idx) < 2:
            continue
        pairs = cKDTree(xy[idx]).query_pairs(radius, output_type="ndarray")
        if len(pairs):
            close[idx[pairs.ravel()]] = True
    return close


def cut_fragments(prey: pd.DataFrame, body_length: float, split_distance: float = 1.0,
                  vel_frames: int = 5, cut_at=()) -> Fragments:
    """Cut the prey rows of one recording into individual and crossing fragments.

    A new fragment starts where the track id changes, a frame is skipped, or the row's
    ambiguity (close to another prey, or interpolated: ``confidence`` NaN) changes, and
    where a track enters or leaves a run of the frames ``cut_at`` (the frames with more
    prey than N: there only some of the fragments can get an identity, and a fish's track
    through them must not be left out whole for a few extra rows).
    """
    df = prey.sort_values(["track_id", "frame"], kind="stable").reset_index(drop=True)
    if df.empty:
        return Fragments(df.assign(fragment=np.int64(0)), _summary(df.assign(fragment=0, ambiguous=False), vel_frames))
    amb = close_rows(df, split_distance * body_length) | df["confidence"].isna().to_numpy()
    tid = df["track_id"].to_numpy()
    fr = df["frame"].to_numpy()
    cut = np.isin(fr, np.asarray(list(cut_at), dtype=fr.dtype))
    new = np.r_[True, (tid[1:] != tid[:-1]) | (fr[1:] != fr[:-1] + 1) | (amb[1:] != amb[:-1])
                | (cut[1:] != cut[:-1])]
    df["fragment"] = np.cumsum(new) - 1
    df["ambiguous"] = amb
    return Fragments(df, _summary(df, vel_frames))


def _summary(df: pd.DataFrame, vel_frames: int) -> pd.DataFrame:
    cols = ["fragment", "track_id", "start", "end", "n", "ambiguous", "x0", "y0", "x1", "y1",
            "vx0", "vy0", "vx1", "vy1"]
    if df.empty:
        return pd.DataFrame(columns=cols)
    g = df.groupby("fragment", sort=True)
    first, last = g.head(1).set_index("fragment"), g.tail(1).set_index("fragment")
    head = g.head(vel_frames + 1).groupby("fragment")
    tail = g.tail(vel_frames + 1).groupby("fragment")

    h0, h1 = head[["x", "y", "frame"]].first(), head[["x", "y", "frame"]].last()
    t0, t1 = tail[["x", "y", "frame"]].first(), tail[["x", "y", "frame"]].last()
    dh = np.maximum((h1["frame"] - h0["frame"]).to_numpy(), 1)[:, None]
    dt = np.maximum((t1["frame"] - t0["frame"]).to_numpy(), 1)[:, None]
    v0 = (h1[["x", "y"]].to_numpy() - h0[["x", "y"]].to_numpy()) / dh
    v1 = (t1[["x", "y"]].to_numpy() - t0[["x", "y"]].to_numpy()) / dt
    out = pd.DataFrame({
        "fragment": first.index.to_numpy(), "track_id": first["track_id"].to_numpy(),
        "start": first["frame"].to_numpy(), "end": last["frame"].to_numpy(), "n": g.size().to_numpy(),
        "ambiguous": first["ambiguous"].to_numpy(bool),
        "x0": first["x"].to_numpy(float), "y0": first["y"].to_numpy(float),
        "x1": last["x"].to_numpy(float), "y1": last["y"].to_numpy(float),
        "vx0": v0[:, 0], "vy0": v0[:, 1], "vx1": v1[:, 0], "vy1": v1[:, 1]})
    return out.reset_index(drop=True)


def estimate_count(prey: pd.DataFrame, n_frames: int | None = None) -> dict[str, Any]:
    """The stable modal number of detected prey per frame (interpolated rows not counted).

    Returns ``{"n": mode, "fraction_at_mode": share of frames with exactly that count,
    "frames_counted": ...}``. Frames with no detection count 0 when ``n_frames`` is given.
    """
    det = prey[prey["confidence"].notna()]
    counts = det.groupby("frame").size()
    if n_frames:
        counts = counts.reindex(range(int(n_frames)), fill_value=0)
    if counts.empty:
        return {"n": 0, "fraction_at_mode": 0.0, "frames_counted": 0}
    vc = counts.value_counts()
    top = vc.max()
    n = int(max(k for k, v in vc.items() if v == top))     # ties: the larger count (merges hide fish)
    return {"n": n, "fraction_at_mode": float(top / len(counts)), "frames_counted": int(len(counts))}


def global_fragments(frag: Fragments, n: int) -> list[dict[str, Any]]:
    """All distinct global fragments: sets of ``n`` individual fragments alive together in a
    frame with no crossing fragment alive then. Sorted best first by the length of their
    shortest member (idtracker.ai picks the global fragment whose shortest fragment is longest).
    Each entry: ``{"fragments": sorted ids, "frame": a frame where all coexist, "min_length"}``.
    """
    rows = frag.rows
    if rows.empty or n < 1:
        return []
    per_frame = rows.groupby("frame")
    n_ind = per_frame["ambiguous"].agg(lambda a: int((~a.to_numpy()).sum()))
    n_amb = per_frame["ambiguous"].sum()
    ok = n_ind[(n_ind == n) & (n_amb == 0)].index
    if not len(ok):
        return []
    sub = rows[rows["frame"].isin(ok)].sort_values(["frame", "fragment"])
    length = frag.table.set_index("fragment")["n"]
    seen: dict[tuple, dict] = {}
    for f, g in sub.groupby("frame", sort=True):
        key = tuple(int(i) for i in g["fragment"].to_numpy())
        if key not in seen:
            seen[key] = {"fragments": list(key), "frame": int(f), "min_length": int(length.loc[list(key)].min())}
    return sorted(seen.values(), key=lambda d: (-d["min_length"], d["frame"]))
