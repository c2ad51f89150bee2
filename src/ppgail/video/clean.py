"""Cleaning a tracks table (thesis §3.2.1, appendix B): manual corrections from a CSV (id
merges, deletions, attack intervals), splitting tracks at impossible jumps, linking fragments
of one fish, speed clipping, gap interpolation and short-fragment removal, each with counts in
a report (:func:`clean_tracks`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ppgail.video.deepsort import TrackError

# ----------------------------------------------------------------------------- cleaning
CORRECTION_COLUMNS = ("action", "recording", "track_id", "into_id", "start_frame", "end_frame")
ACTIONS = ("merge", "delete", "attack")


def read_corrections(path: str | Path) -> pd.DataFrame:
    """Manual corrections CSV: ``action,recording,track_id,into_id,start_frame,end_frame``.

    * ``merge``: rows of ``track_id`` (within ``[start_frame, end_frame]`` if given) get
      ``into_id`` (fixes an ID switch or joins fragments);
    * ``delete``: rows of ``track_id`` (in the frame range) are dropped;
    * ``attack``: ``[start_frame, end_frame]`` of ``recording`` is a labelled predator attack.
    Empty cells mean "all". Errors name the file, row and column.
    """
    path = Path(path)
    if not path.exists():
        raise TrackError(f"{path}: no such corrections CSV")
    try:
        df = pd.read_csv(path, dtype={"action": str, "recording": str})
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as e:
        raise TrackError(f"{path}: not a readable CSV ({e})") from e
    missing = [c for c in ("action", "recording") if c not in df.columns]
    if missing:
        raise TrackError(f"{path}: missing column(s) {missing}; expected {list(CORRECTION_COLUMNS)}")
    for c in CORRECTION_COLUMNS:
        if c not in df.columns:
            df[c] = np.nan
    for i, r in df.iterrows():
        a = str(r["action"]).strip()
        if a not in ACTIONS:
            raise TrackError(f"{path}: row {i + 2}: column 'action' is {a!r}; expected one of {list(ACTIONS)}")
        need = {"merge": ("track_id", "into_id"), "delete": ("track_id",), "attack": ("start_frame", "end_frame")}[a]
        for c in need:
            if pd.isna(r[c]):
                raise TrackError(f"{path}: row {i + 2}: action {a!r} needs column {c!r}")
    for c in ("track_id", "into_id", "start_frame", "end_frame"):
        try:
            df[c] = pd.to_numeric(df[c])
        except (TypeError, ValueError) as e:
            raise TrackError(f"{path}: column {c!r} must hold integers ({e})") from e
    df["action"] = df["action"].str.strip()
    return df[list(CORRECTION_COLUMNS)]


def _apply_corrections(df: pd.DataFrame, corr: pd.DataFrame, report: dict) -> tuple[pd.DataFrame, pd.DataFrame]:
    merged = deleted = 0
    attacks = []
    for _, r in corr.iterrows():
        rec = r["recording"]
        f0 = -np.inf if pd.isna(r["start_frame"]) else r["start_frame"]
        f1 = np.inf if pd.isna(r["end_frame"]) else r["end_frame"]
        if r["action"] == "attack":
            attacks.append({"recording": rec, "start_frame": int(f0), "end_frame": int(f1)})
            continue
        sel = (df["recording"] == rec) & (df["track_id"] == int(r["track_id"])) & df["frame"].between(f0, f1)
        if r["action"] == "merge":
            df.loc[sel, "track_id"] = int(r["into_id"])
            merged += int(sel.sum())
        else:
            df = df[~sel]
            deleted += int(sel.sum())
    dup = df.duplicated(["recording", "frame", "track_id"], keep=False)
    conflicts = 0
    if dup.any():  # a merge put two rows on one (frame, id): keep the more confident one
        df = df.sort_values("confidence", ascending=False, na_position="last")
        before = len(df)
        df = df.drop_duplicates(["recording", "frame", "track_id"], keep="first")
        conflicts = before - len(df)
    report["corrections"] = {"rows_relabelled": merged, "rows_deleted": deleted,
                             "merge_conflicts_dropped": conflicts, "attack_intervals": len(attacks)}
    return df, pd.DataFrame(attacks, columns=["recording", "start_frame", "end_frame"])


def link_fragments(df: pd.DataFrame, max_gap: int, max_dist: float, vel_frames: int = 5,
                   max_overlap: int = 3) -> tuple[pd.DataFrame, int]:
    """Join track fragments of one identity: a prey track that ends and one that starts
    ``-max_overlap .. max_gap`` frames later where the first one's constant-velocity
    extrapolation lands within ``max_dist`` px (scaled by ``1 + gap/10``) of the start.
    One Hungarian assignment of ends to starts per recording (chains allowed); on overlap the
    later fragment's rows win. Returns ``(table, links)``."""
    from scipy.optimize import linear_sum_assignment

    links = 0
    out = []
    for _, g in df.groupby("recording", sort=False):
        prey = g[g["role"].astype(str) == "prey"].sort_values(["track_id", "frame"])
        if prey["track_id"].nunique() < 2:
            out.append(g)
            continue
        grp = prey.groupby("track_id")
        first, last = grp["frame"].min(), grp["frame"].max()
        ids = first.index.to_numpy()
        head = grp.head(vel_frames + 1).groupby("track_id")
        tail = grp.tail(vel_frames + 1).groupby("track_id")
        ps = head[["x", "y"]].first().to_numpy()
        pe = tail[["x", "y"]].last().to_numpy()
        te = tail["frame"]
        ve = (pe - tail[["x", "y"]].first().to_numpy()) / np.maximum((te.last() - te.first()).to_numpy(), 1)[:, None]
        s, e = first.to_numpy(), last.to_numpy()
        gap = s[None, :] - e[:, None]                         # [ends, starts]
        pred = pe[:, None, :] + ve[:, None, :] * gap[..., None]
        cost = np.hypot(*(pred - ps[None]).transpose(2, 0, 1))
        ok = (gap >= -max_overlap) & (gap <= max_gap) & (e[:, None] < e[None, :]) & (s[:, None] < s[None, :])
        ok &= cost <= max_dist * (1 + np.maximum(gap, 0) / 10)
        np.fill_diagonal(ok, False)
        if not ok.any():
            out.append(g)
            continue
        big = 1e9
        r, c = linear_sum_assignment(np.where(ok, cost, big))
        sel = ok[r, c]
        parent = {int(b): int(a) for a, b in zip(ids[r[sel]], ids[c[sel]], strict=True)}

        def root(i, parent=parent):   # links go forward in time: no cycles
            while i in parent:
                i = parent[i]
            return i

        links += len(parent)
        g = g.copy()
        tid = g["track_id"].to_numpy().copy()
        is_prey = (g["role"].astype(str) == "prey").to_numpy()
        new = np.array([root(int(i)) if p else int(i) for i, p in zip(tid, is_prey, strict=True)])
        g["track_id"] = new
        # overlap: keep the later fragment's row on frames where both exist
        g["_late"] = tid != new
        g = g.sort_values("_late", ascending=False).drop_duplicates(["frame", "track_id"], keep="first")
        out.append(g.drop(columns="_late"))
    return pd.concat(out, ignore_index=True) if out else df, links


def _steps(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Per row: step length to the previous row of the same track and the frame gap."""
    same = (df["recording"].to_numpy()[1:] == df["recording"].to_numpy()[:-1]) & \
           (df["track_id"].to_numpy()[1:] == df["track_id"].to_numpy()[:-1])
    dx = np.diff(df["x"].to_numpy(float))
    dy = np.diff(df["y"].to_numpy(float))
    gap = np.diff(df["frame"].to_numpy())
    step = np.r_[np.nan, np.where(same, np.hypot(dx, dy), np.nan)]
    gaps = np.r_[0, np.where(same, gap, 0)]
    return step, gaps


def fill_gaps(df: pd.DataFrame, max_gap: int) -> tuple[pd.DataFrame, dict[str, int]]:
    """Interpolate linearly every gap of up to ``max_gap`` missing frames inside a track
    (``confidence`` NaN: not detected). ``df`` must be sorted by recording, track and frame;
    the new rows are appended at the end. Returns the table and ``{max_gap, gaps_filled,
    rows_added}``."""
    _, gaps = _steps(df)
    fill = np.flatnonzero((gaps > 1) & (gaps <= max_gap + 1))
    x, y, frame = df["x"].to_numpy(float), df["y"].to_numpy(float), df["frame"].to_numpy()
    new = []
    for i in fill:
        g = int(gaps[i])
        s = np.arange(1, g)[:, None] / g
        p = np.array([x[i - 1], y[i - 1]]) + s * np.array([x[i] - x[i - 1], y[i] - y[i - 1]])
        r = df.iloc[i]
        new.append(pd.DataFrame({"recording": r["recording"], "frame": int(frame[i - 1]) + np.arange(1, g),
                                 "track_id": r["track_id"], "role": r["role"], "x": p[:, 0], "y": p[:, 1],
                                 "confidence": np.nan}))
    if new:
        df = pd.concat([df, *new], ignore_index=True)
    return df, {"max_gap": int(max_gap), "gaps_filled": int(len(fill)),
                "rows_added": int(sum(int(gaps[i]) - 1 for i in fill))}


def clean_tracks(df: pd.DataFrame, opts: dict, corrections: pd.DataFrame | None = None,
                 body_length: float | None = None) -> tuple[pd.DataFrame, dict[str, Any], pd.DataFrame]:
    """Clean a tracks table; returns ``(tracks, report, attack_intervals)``.

    Steps (counts in ``report``), in order:

    1. manual ``corrections`` (merges, deletions, attack intervals);
    2. **split at jumps**: a step longer than ``split_speed`` px/frame (per frame of gap) is a
       faulty detection or an ID switch - the track continues under a new id;
    3. **speed clipping** (§3.2.1, appendix B): a step longer than ``max_speed`` px/frame
       (``auto``: ``speed_factor`` x the ``speed_quantile`` of all steps) is shortened to
       ``max_speed`` along its direction;
    4. **gap filling**: gaps of up to ``max_gap`` frames inside a track are interpolated
       linearly (``confidence`` NaN: not detected);
    5. **short fragments**: tracks with fewer than ``min_length`` rows are removed.
    The predator keeps its identity (never split or removed as a fragment).
    ``body_length`` (px, the median prey length of the detections) scales ``link_dist: auto``
    (``link_dist_bl`` body lengths), so linking behaves the same at any resolution.
    """
    report: dict[str, Any] = {"rows_in": int(len(df)), "tracks_in": int(df.groupby(["recording", "track_id"]).ngroups)}
    attacks = pd.DataFrame(columns=["recording", "start_frame", "end_frame"])
    df = df.copy()
    if corrections is not None and len(corrections):
        df, attacks = _apply_corrections(df, corrections, report)
    df = df.sort_values(["recording", "track_id", "frame"], kind="stable").reset_index(drop=True)
    is_pred = (df["role"].astype(str) == "predator").to_numpy()
    step, gaps = _steps(df)
    per_frame = step / np.maximum(gaps, 1)
    # 2. split at jumps
    split_speed = opts.get("split_speed")
    ms = opts.get("max_speed", "auto")
    if ms in (None, "auto"):
        valid = per_frame[np.isfinite(per_frame) & ~is_pred]
        ms = float(np.quantile(valid, float(opts.get("speed_quantile", 0.99))) * float(opts.get("speed_factor", 1.5))) if len(valid) else np.inf
    ms = float(ms)
    split_speed = float(split_speed) if split_speed is not None else 3.0 * ms
    jump = np.nan_to_num(per_frame) > split_speed
    jump &= ~is_pred
    if jump.any():
        seg = np.cumsum(jump | np.r_[True, (df["track_id"].to_numpy()[1:] != df["track_id"].to_numpy()[:-1])
                                      | (df["recording"].to_numpy()[1:] != df["recording"].to_numpy()[:-1])])
        start_id = int(df["track_id"].max()) + 1
        new_ids = df["track_id"].to_numpy().copy()
        first_seg = pd.Series(seg).groupby([df["recording"], df["track_id"]]).transform("min").to_numpy()
        relabel = seg != first_seg
        new_ids[relabel] = start_id + seg[relabel]
        df["track_id"] = new_ids
        df = df.sort_values(["recording", "track_id", "frame"], kind="stable").reset_index(drop=True)
        is_pred = (df["role"].astype(str) == "predator").to_numpy()
    report["split_at_jumps"] = {"split_speed_px_per_frame": split_speed, "splits": int(jump.sum())}
    # 2b. link fragments of one identity (lost during a merge or a wall bounce)
    if int(opts.get("link_gap", 0)) > 0:
        link_dist = opts.get("link_dist", "auto")
        if link_dist in (None, "auto"):
            if not body_length or not np.isfinite(body_length):
                raise TrackError("video.clean.link_dist=auto needs the prey body length in px "
                                 "(from the detections); set video.clean.link_dist in px instead")
            link_dist = float(opts.get("link_dist_bl", 0.6)) * float(body_length)
        link_dist = float(link_dist)
        df, n_links = link_fragments(df, int(opts["link_gap"]), link_dist)
        df = df.sort_values(["recording", "track_id", "frame"], kind="stable").reset_index(drop=True)
        is_pred = (df["role"].astype(str) == "predator").to_numpy()
        report["linking"] = {"link_gap": int(opts["link_gap"]), "link_dist_px": link_dist, "links": int(n_links)}
    # 3. speed clipping (sequential within a track: only rows above the limit are touched)
    step, gaps = _steps(df)
    over = np.flatnonzero(np.nan_to_num(step / np.maximum(gaps, 1)) > ms)
    x, y = df["x"].to_numpy(float).copy(), df["y"].to_numpy(float).copy()
    clipped = 0
    for i in over:   # in order, so a clipped outlier is not counted twice (the jump back is short)
        dx, dy = x[i] - x[i - 1], y[i] - y[i - 1]
        lim = ms * max(gaps[i], 1)
        d = math.hypot(dx, dy)
        if d > lim:
            x[i], y[i] = x[i - 1] + dx / d * lim, y[i - 1] + dy / d * lim
            clipped += 1
    df["x"], df["y"] = x, y
    report["speed_clipping"] = {"max_speed_px_per_frame": ms, "rows_clipped": clipped}
    # 4. gap filling
    max_gap = int(opts.get("max_gap", 5))
    df, report["gap_filling"] = fill_gaps(df, max_gap)
    # 5. short fragments
    min_len = int(opts.get("min_length", 10))
    n = df.groupby(["recording", "track_id"])["frame"].transform("size")
    short = (n < min_len) & (df["role"].astype(str) != "predator")
    report["short_fragments"] = {"min_length": min_len,
                                 "tracks_removed": int(df[short].groupby(["recording", "track_id"]).ngroups),
                                 "rows_removed": int(short.sum())}
    df = df[~short]
    df = df.sort_values(["recording", "frame", "track_id"], kind="stable").reset_index(drop=True)
    report["rows_out"] = int(len(df))
    report["tracks_out"] = int(df.groupby(["recording", "track_id"]).ngroups)
    return df, report, attacks
