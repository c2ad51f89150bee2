"""Windows of T contiguous frames with consistent track ids (thesis §3.2.1, appendix A table 1).

A window ``[s, s + T - 1]`` (frame indices of a recording's dense arrays, see
``ppgail.data.kinematics``) uses the raw frames ``s - 1 .. s + T`` (its *footprint*: the frame
before gives the first velocity, the frame after the last action). An agent is present in a
window frame when it is ``usable`` there (state and action defined).

* ``mode=strict`` (the thesis rule): every frame of the window has exactly ``n_predators``
  predator(s) and exactly ``N`` prey (no other prey row), all of them usable, and it is the
  same set of slots in every frame (so the same track ids). ``N = windows.n_prey``, else ``expert.n_prey``, else the
  largest prey group of the dataset.
* ``mode=masked``: in every frame the predator is usable (``windows.require_predator``, for
  predator-prey experts) and at least ``ceil(min_present * S)`` of the recording's ``S`` prey
  slots (its largest group) and at least one prey are usable; individuals that are missing
  are masked. Every slot holds one track id over the window (a slot whose track ends and is
  replaced by another track inside the window makes the window invalid). Group sizes are
  padded to the largest group of the dataset.

Windows start every ``stride`` frames (greedily: the next valid start at least ``stride``
after the last one taken). Attack windows (``expert.attacks_csv``) overlap a labelled
interval; the split keeps train and validation footprints disjoint.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ppgail.data.kinematics import RecordingKinematics
from ppgail.data.schema import TracksError, atomic_path
from ppgail.seeding import numpy_rng

MODES = ("strict", "masked")
SPLITS = ("recording", "time")


@dataclass(frozen=True)
class WindowRule:
    """What makes a window valid (module docstring)."""

    mode: str
    length: int
    stride: int = 1
    min_present: float = 0.8
    n_prey: int | None = None  # strict: exactly this many prey
    require_predator: bool = True

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"windows.mode must be one of {list(MODES)}, got {self.mode!r}")
        if int(self.length) < 1:
            raise ValueError(f"windows.length must be >= 1, got {self.length}")
        if int(self.stride) < 1:
            raise ValueError(f"windows.stride must be >= 1, got {self.stride}")
        if not 0.0 <= float(self.min_present) <= 1.0:
            raise ValueError(f"windows.min_present must be in [0, 1], got {self.min_present}")
        if self.mode == "strict" and (self.n_prey is None or int(self.n_prey) < 1):
            raise ValueError(f"strict windows need n_prey >= 1, got {self.n_prey}")

    def with_length(self, length: int) -> WindowRule:
        return WindowRule(self.mode, int(length), self.stride, self.min_present, self.n_prey,
                          self.require_predator)

    def with_mode(self, mode: str) -> WindowRule:
        return WindowRule(mode, self.length, self.stride, self.min_present, self.n_prey,
                          self.require_predator)


def frame_rule(rec: RecordingKinematics, rule: WindowRule) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame conditions of ``rule``: ``ok [F]`` (the frame may be in a window) and
    ``bad_start [F]`` (a window containing frame t must start after ``bad_start[t]``: this
    encodes id consistency)."""
    u = rec.usable
    npred = rec.n_predators
    prey = u[:, npred:]
    n_prey_ok = prey.sum(axis=1)
    pred_ok = u[:, :npred].all(axis=1) if npred else np.ones(rec.n_frames, bool)
    t = np.arange(rec.n_frames)
    if rule.mode == "strict":
        # exactly N prey in the frame (no other prey row) and all of them usable
        n_rows = rec.present[:, npred:].sum(axis=1)
        ok = pred_ok & (n_prey_ok == int(rule.n_prey)) & (n_rows == int(rule.n_prey))
        changed = np.zeros(rec.n_frames, bool)
        changed[1:] = (u[1:] != u[:-1]).any(axis=1)
        bad_start = np.where(changed, t - 1, -1)
        return ok, bad_start
    need = max(1, math.ceil(float(rule.min_present) * rec.n_prey_slots - 1e-9))
    ok = n_prey_ok >= need
    if npred and rule.require_predator:
        ok &= pred_ok
    # consistency: usable frame t of slot s conflicts with the last usable frame of an
    # earlier track of the same slot
    tt = t[:, None]
    last_usable = np.maximum.accumulate(np.where(u, tt, -1), axis=0)
    seg = rec.seg
    seg_change = np.zeros_like(u)
    seg_change[1:] = seg[1:] != seg[:-1]
    seg_change[0] = True
    seg_start = np.maximum.accumulate(np.where(seg_change, tt, 0), axis=0)
    cols = np.broadcast_to(np.arange(u.shape[1]), u.shape)
    before = np.where(seg_start > 0, last_usable[np.maximum(seg_start - 1, 0), cols], -1)
    bad_start = np.where(u, before, -1).max(axis=1)
    return ok, bad_start


def valid_starts(ok: np.ndarray, bad_start: np.ndarray, length: int) -> np.ndarray:
    """All starts ``s`` with ``ok`` on ``[s, s+T-1]`` and ``bad_start < s`` there (stride 1)."""
    n = len(ok) - length + 1
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    from numpy.lib.stride_tricks import sliding_window_view

    all_ok = sliding_window_view(ok, length).all(axis=1)
    worst = sliding_window_view(bad_start, length).max(axis=1)
    s = np.arange(n)
    return s[all_ok & (worst < s)].astype(np.int64)


def apply_stride(starts: np.ndarray, stride: int) -> np.ndarray:
    """Keep starts at least ``stride`` apart, greedily from the first."""
    if stride <= 1 or len(starts) == 0:
        return starts
    keep, last = [], -(10**18)
    for s in starts.tolist():
        if s >= last + stride:
            keep.append(s)
            last = s
    return np.asarray(keep, dtype=np.int64)


def find_windows(recs: list[RecordingKinematics], rule: WindowRule) -> pd.DataFrame:
    """Windows of every recording: ``rec`` (index into ``recs``), ``recording``, ``start``
    (dense frame index), ``start_frame``/``end_frame`` (table frames, inclusive)."""
    parts = []
    for i, rec in enumerate(recs):
        ok, bad = frame_rule(rec, rule)
        s = apply_stride(valid_starts(ok, bad, rule.length), rule.stride)
        parts.append(pd.DataFrame({
            "rec": np.full(len(s), i, dtype=np.int64),
            "recording": rec.name,
            "start": s,
            "start_frame": s + rec.frame0,
            "end_frame": s + rec.frame0 + rule.length - 1,
        }))
    if not parts:
        return pd.DataFrame(columns=["rec", "recording", "start", "start_frame", "end_frame"])
    return pd.concat(parts, ignore_index=True)


def count_windows(
    recs: list[RecordingKinematics], rule: WindowRule, lengths=range(1, 16)
) -> pd.DataFrame:
    """Appendix A table 1 for both modes: windows (stride 1) per window length."""
    rows = []
    frames = {m: [frame_rule(r, rule.with_mode(m)) for r in recs] for m in MODES}
    for t in lengths:
        row = {"length": int(t)}
        for m in MODES:
            row[m] = int(sum(len(valid_starts(ok, bad, int(t))) for ok, bad in frames[m]))
        rows.append(row)
    return pd.DataFrame(rows)


def write_window_counts(counts: pd.DataFrame, out_dir: str | os.PathLike, chosen: int) -> dict:
    """``window_counts.csv`` and ``window_counts.png`` (log scale, both modes)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import seaborn as sns

    out = Path(out_dir)
    paths = {"csv": out / "window_counts.csv", "figure": out / "window_counts.png"}
    with atomic_path(paths["csv"]) as tmp:
        counts.to_csv(tmp, index=False)
    long = counts.melt(id_vars="length", var_name="mode", value_name="windows")
    fig, ax = plt.subplots(figsize=(6, 4))
    sns.lineplot(long, x="length", y="windows", hue="mode", style="mode", markers=True,
                 dashes=True, ax=ax)
    if (long["windows"] > 0).any():
        ax.set_yscale("log")
    ax.axvline(chosen, color="k", ls="--", lw=1)
    ax.set_xlabel("window length T [frames]")
    ax.set_ylabel("windows (stride 1)")
    ax.set_title(f"available windows per length (dashed: windows.length = {chosen})")
    fig.tight_layout()
    with atomic_path(paths["figure"]) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return {"paths": paths, "figure": fig}


def cap_windows(windows: pd.DataFrame, max_windows: int | None, keep: np.ndarray | None = None
                ) -> np.ndarray:
    """Indices of at most ``max_windows`` windows, evenly spaced over the table (recording and
    time order); windows flagged in ``keep`` (attacks) are all kept. None: no cap."""
    n = len(windows)
    if max_windows is None or n <= int(max_windows):
        return np.arange(n)
    keep = np.zeros(n, bool) if keep is None else np.asarray(keep, bool)
    rest = np.flatnonzero(~keep)
    room = max(0, int(max_windows) - int(keep.sum()))
    take = rest[np.unique(np.linspace(0, len(rest) - 1, room).round().astype(int))] if room else []
    return np.sort(np.concatenate([np.flatnonzero(keep), np.asarray(take, dtype=int)]))


# --------------------------------------------------------------------------- agents


def select_agents(
    rec: RecordingKinematics, starts: np.ndarray, length: int, n_prey_agents: int
) -> np.ndarray:
    """Slots of each window's agents ``[W, n_predators + n_prey_agents]`` (-1 = padding):
    the predator slot first, then the prey slots usable in some frame of the window, in
    slot order."""
    npred = rec.n_predators
    w = len(starts)
    idx = starts[:, None] + np.arange(length)[None, :]  # [W, T]
    prey_any = rec.usable[idx][:, :, npred:].any(axis=1)  # [W, S_prey]
    order = np.argsort(~prey_any, axis=1, kind="stable")
    k = prey_any.sum(axis=1)
    if (k > n_prey_agents).any():
        raise AssertionError(f"a window of {rec.name!r} has more prey than agents")  # unreachable
    take = min(n_prey_agents, order.shape[1])
    sel = order[:, :take] + npred
    sel = np.where(np.arange(take)[None, :] < k[:, None], sel, -1)
    if take < n_prey_agents:
        sel = np.concatenate([sel, np.full((w, n_prey_agents - take), -1)], axis=1)
    if npred:
        sel = np.concatenate([np.zeros((w, 1), dtype=sel.dtype), sel], axis=1)
    return sel.astype(np.int64)


# --------------------------------------------------------------------------- attacks


ATTACK_COLUMNS = ("recording", "start_frame", "end_frame")


def read_attacks(path: str | os.PathLike) -> pd.DataFrame:
    """Labelled attack intervals (``recording,start_frame,end_frame``, frames inclusive)."""
    path = Path(path)
    if not path.exists():
        raise TracksError(f"{path}: no such attacks file (expert.attacks_csv)")
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise TracksError(f"{path}: not a readable CSV ({e}); expected columns "
                          f"{list(ATTACK_COLUMNS)}") from e
    missing = [c for c in ATTACK_COLUMNS if c not in df.columns]
    if missing:
        raise TracksError(f"{path}: missing column(s) {missing}; expected columns "
                          f"{list(ATTACK_COLUMNS)} (frames inclusive)")
    out = {"recording": df["recording"].astype(str)}
    for c in ("start_frame", "end_frame"):
        v = pd.to_numeric(df[c], errors="coerce")
        bad = v.isna() | (v != np.round(v))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise TracksError(f"{path}: column {c!r} must hold integer frames; row {i + 2} has "
                              f"{df[c].iloc[i]!r}")
        out[c] = v.astype(np.int64)
    out = pd.DataFrame(out)
    rev = out["end_frame"] < out["start_frame"]
    if rev.any():
        i = int(np.flatnonzero(rev.to_numpy())[0])
        raise TracksError(f"{path}: row {i + 2}: column 'end_frame' ({out['end_frame'].iloc[i]}) "
                          f"< 'start_frame' ({out['start_frame'].iloc[i]})")
    return out


def mark_attacks(windows: pd.DataFrame, attacks: pd.DataFrame | None) -> np.ndarray:
    """True for windows whose frames overlap a labelled attack interval of their recording."""
    out = np.zeros(len(windows), bool)
    if attacks is None or len(attacks) == 0 or len(windows) == 0:
        return out
    for rec, iv in attacks.groupby("recording"):
        m = (windows["recording"] == rec).to_numpy()
        if not m.any():
            continue
        s = windows.loc[m, "start_frame"].to_numpy()[:, None]
        e = windows.loc[m, "end_frame"].to_numpy()[:, None]
        hit = (s <= iv["end_frame"].to_numpy()[None]) & (e >= iv["start_frame"].to_numpy()[None])
        out[m] |= hit.any(axis=1)
    return out


# --------------------------------------------------------------------------- split


def split_windows(
    windows: pd.DataFrame,
    recs: list[RecordingKinematics],
    *,
    split: str,
    val_fraction: float,
    length: int,
    block_frames: int | None,
    seed: int,
) -> tuple[np.ndarray, dict]:
    """Assign each window to ``train``/``val``/``drop`` so no two windows of different splits
    share a frame of their footprints ``[s-1, s+T]``.

    ``split=recording``: whole recordings (among those with windows) go to val, at least one
    when there are >= 2 and ``val_fraction > 0``, never all. With a single recording (or
    ``split=time``): time blocks of ``block_frames`` (default ``5 * (T + 2)``) per recording go
    to val at random; windows whose footprint straddles a train and a val block are dropped.
    Returns the assignment and an info dict (mode used, reason, blocks, dropped).
    """
    if split not in SPLITS:
        raise ValueError(f"windows.split must be one of {list(SPLITS)}, got {split!r}")
    if not 0.0 <= float(val_fraction) < 1.0:
        raise ValueError(f"windows.val_fraction must be in [0, 1), got {val_fraction}")
    rng = numpy_rng(int(seed), "windows/split")
    assign = np.full(len(windows), "train", dtype=object)
    rec_ids = np.unique(windows["rec"].to_numpy()) if len(windows) else np.zeros(0, int)
    info: dict = {"requested": split, "used": split, "reason": "", "dropped": 0}
    if split == "recording" and len(rec_ids) < 2:
        info["used"] = "time"
        info["reason"] = (f"only {len(rec_ids)} recording with windows: split by time blocks "
                          "instead of by recording")
    if val_fraction == 0 or len(windows) == 0:
        info["val_recordings"] = []
        return assign, info
    if info["used"] == "recording":
        n_val = min(len(rec_ids) - 1, max(1, round(val_fraction * len(rec_ids))))
        val = rng.choice(rec_ids, size=n_val, replace=False)
        assign[np.isin(windows["rec"].to_numpy(), val)] = "val"
        info["val_recordings"] = sorted(recs[i].name for i in val)
        return assign, info
    bf = int(block_frames) if block_frames else 5 * (length + 2)
    if bf < length + 2:
        raise ValueError(f"windows.block_frames={bf} must be >= windows.length + 2 = {length + 2} "
                         "(a window's footprint)")
    info["block_frames"] = bf
    starts = windows["start"].to_numpy()
    first_block = (starts - 1) // bf
    last_block = (starts + length) // bf
    n_val_blocks = 0
    n_blocks = 0
    for r in rec_ids:
        nb = max(1, -(-recs[r].n_frames // bf))  # blocks that hold frames (no empty tail)
        n_blocks += nb
        k = min(nb - 1, max(1, round(val_fraction * nb))) if nb > 1 else 0
        is_val = np.zeros(nb + 1, bool)
        if k:
            is_val[rng.choice(nb, size=k, replace=False)] = True
        n_val_blocks += k
        m = windows["rec"].to_numpy() == r
        a = is_val[np.clip(first_block[m], 0, nb)]
        b = is_val[np.clip(last_block[m], 0, nb)]
        assign[np.flatnonzero(m)[a & b]] = "val"
        assign[np.flatnonzero(m)[a != b]] = "drop"
    info["blocks"] = int(n_blocks)
    info["val_blocks"] = int(n_val_blocks)
    info["dropped"] = int((assign == "drop").sum())
    info["val_recordings"] = []
    return assign, info
