"""Derived kinematics of a tracks table (thesis §3.2.1-3.2.2, appendix B).

The long tracks table (one row per recording, frame, track) becomes dense per-recording
arrays ``[frames, slots]`` with a presence mask, from which velocity, heading and the
expert action are derived in one place (the convention shared with the arena, see
``ppgail.sim.arena``)::

    vel_t     = (pos_t - pos_{t-1}) / dt            backward difference, dt from the metadata
    heading_t = atan2(vel_t)                        carried forward while the fish stands still
    turn_t    = wrap(heading_{t+1} - heading_t)     the heading change Δθ, no jump at ±π
    action_t  = 0.5 + 0.5 * turn_t / max_turn       clipped to [0, 1] (``action_from_turn``)

Speeds above ``max_speed`` are clipped to ``max_speed`` (direction kept; thesis: 10 px/frame
for the videos) and counted per role; turns beyond ``±max_turn`` saturate the action and are
counted too.

**Which frames are usable.** For a slot ``s`` and frame ``t`` (frame indices of the dense
array, ``frame0 + t`` in the table):

* ``present[t, s]``: a row of the slot's track exists at ``t``;
* ``has_state[t, s]``: the same track is present at ``t - 1`` and ``t`` (velocity and heading
  exist; the first frame of a track, or the first after a gap, has none);
* ``usable[t, s]``: ``has_state`` at ``t`` and ``t + 1`` (so the action exists too; the last
  frame of a track, or the last before a gap, has none). Windows and the dataset's
  ``present`` mask use ``usable``: a window frame needs the raw frames ``t-1, t, t+1``.

**Slots.** Track ids map to slots per recording: the predator (``n_predators=1``) is slot 0,
whichever predator track is present (at most one per frame; a tracker id switch of the
predator stays in slot 0); prey tracks take slots ``n_predators ..`` by a greedy interval
colouring of their lifespans (first to last frame), tracks sorted by (first frame, track id).
A slot therefore holds one track at a time and never two tracks at once; the number of prey
slots is the largest number of prey tracks alive at once (for a simulation: ``n_prey``, slot
order = track id order). ``seg[t, s]`` numbers the successive tracks of a slot so windows can
require consistent ids.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import torch

from ppgail.data.features import action_from_turn
from ppgail.data.schema import TracksError

#: speeds within this relative tolerance of ``max_speed`` are not clipped or counted
#: (float32 positions of a constant-speed simulation give |v| = max_speed * (1 ± 1e-6)).
SPEED_TOL = 1e-4
QUANTILES = (0.95, 0.99, 0.999)


@dataclass
class RecordingKinematics:
    """Dense kinematics of one recording; arrays are ``[F, S]`` (frames x slots) unless noted.

    ``frame0`` is the table frame of row 0; ``slot_role`` ``[S]`` holds "predator"/"prey";
    ``tid`` the track id in each slot and frame (-1 when absent); ``pos``/``vel`` ``[F, S, 2]``
    (``pos`` NaN when absent, ``vel`` 0 where there is no state; ``vel`` is clipped to
    ``max_speed``); ``speed_raw`` unclipped speed (NaN without state); ``heading`` radians
    (0 without state); ``turn`` wrapped Δθ from t to t+1 (NaN unless usable); ``action`` in
    [0, 1] (0 unless usable); ``stationary`` marks states of runs without motion.
    """

    name: str
    frame0: int
    dt: float
    width: float
    height: float
    n_predators: int
    slot_role: np.ndarray
    tid: np.ndarray
    seg: np.ndarray
    pos: np.ndarray
    present: np.ndarray
    has_state: np.ndarray
    usable: np.ndarray
    vel: np.ndarray
    speed_raw: np.ndarray
    heading: np.ndarray
    turn: np.ndarray
    action: np.ndarray
    speed_clipped: np.ndarray
    turn_clipped: np.ndarray
    stationary: np.ndarray  # states of a run in which the fish never moved (heading 0)

    @property
    def n_frames(self) -> int:
        return int(self.tid.shape[0])

    @property
    def n_slots(self) -> int:
        return int(self.tid.shape[1])

    @property
    def n_prey_slots(self) -> int:
        return self.n_slots - self.n_predators


@dataclass
class Kinematics:
    """All recordings of a table plus the per-role counts and per-track table of the report."""

    recordings: list[RecordingKinematics]
    counts: dict[str, dict[str, int]]
    per_track: pd.DataFrame
    turns: dict[str, np.ndarray]
    max_speed: float
    max_turn: float
    extra: dict[str, Any] = field(default_factory=dict)

    def by_name(self, name: str) -> RecordingKinematics:
        for r in self.recordings:
            if r.name == name:
                return r
        raise KeyError(name)


# --------------------------------------------------------------------------- slots


def assign_slots(tracks: pd.DataFrame, recording: str, n_predators: int) -> dict[int, int]:
    """Map track ids of one recording to slots (module docstring, "Slots").

    ``tracks`` has one row per track: ``track_id, role, first, last`` plus ``frames`` (the
    track's frames, used to check that predators never overlap).
    """
    out: dict[int, int] = {}
    pred = tracks[tracks["role"] == "predator"]
    prey = tracks[tracks["role"] == "prey"].sort_values(["first", "track_id"], kind="stable")
    if n_predators == 1:
        if pred.empty:
            raise TracksError(
                f"recording {recording!r} has no predator rows (column 'role'), but the expert "
                "needs one (expert.n_predators=1); drop the recording or use a prey-only expert"
            )
        for tid in pred["track_id"]:
            out[int(tid)] = 0
    elif not pred.empty:
        raise TracksError(
            f"recording {recording!r} has {len(pred)} predator track(s) (column 'role', e.g. "
            f"track {int(pred['track_id'].iloc[0])}), but the expert is prey-only "
            "(expert.n_predators=0)"
        )
    if prey.empty:
        raise TracksError(f"recording {recording!r} has no prey rows (column 'role')")
    free: list[int] = []
    busy: list[tuple[int, int]] = []  # (last frame, slot)
    n = 0
    for tid, first, last in zip(prey["track_id"], prey["first"], prey["last"], strict=True):
        while busy and busy[0][0] < first:
            heapq.heappush(free, heapq.heappop(busy)[1])
        if free:
            slot = heapq.heappop(free)
        else:
            slot, n = n, n + 1
        heapq.heappush(busy, (int(last), slot))
        out[int(tid)] = n_predators + slot
    return out


# --------------------------------------------------------------------------- helpers


def _fill_in_runs(values: np.ndarray, defined: np.ndarray, run: np.ndarray) -> np.ndarray:
    """Fill ``values [F, S]`` where not ``defined`` inside runs of ``run`` (True frames,
    contiguous along axis 0): from the last defined frame of the run, else (the leading
    frames of a run) from its first defined frame; NaN where a run has no defined value."""
    f, s = values.shape
    t = np.arange(f)[:, None]
    cols = np.broadcast_to(np.arange(s), (f, s))
    none = np.zeros((1, s), bool)
    prev_run = np.vstack([none, run[:-1]])
    next_run = np.vstack([run[1:], none])
    start = np.maximum.accumulate(np.where(run & ~prev_run, t, -1), axis=0)
    end = np.minimum.accumulate(np.where(run & ~next_run, t, f)[::-1], axis=0)[::-1]
    last_def = np.maximum.accumulate(np.where(defined, t, -1), axis=0)
    next_def = np.minimum.accumulate(np.where(defined, t, f)[::-1], axis=0)[::-1]
    src = np.where(last_def >= start, last_def, np.where(next_def <= end, next_def, -1))
    ok = run & (src >= 0)
    out = np.full(values.shape, np.nan)
    out[ok] = values[src[ok], cols[ok]]
    return out


def _segments(tid: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Number the successive tracks of each slot: ``seg[t, s]`` increments whenever the
    present track differs from the last track present before ``t``."""
    t = np.arange(tid.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(present, t, -1), axis=0)
    prev_last = np.vstack([np.full((1, tid.shape[1]), -1), last[:-1]])
    cols = np.broadcast_to(np.arange(tid.shape[1]), tid.shape)
    prev_tid = np.where(prev_last >= 0, tid[np.maximum(prev_last, 0), cols], -1)
    change = present & (tid != prev_tid)
    return np.cumsum(change, axis=0)


# --------------------------------------------------------------------------- derive


def recording_kinematics(
    rows: pd.DataFrame,
    name: str,
    rec_meta: dict[str, Any],
    *,
    n_predators: int,
    max_speed: float,
    max_turn: float,
) -> RecordingKinematics:
    """Dense kinematics of one recording's rows of a validated tracks table."""
    dt = float(rec_meta["dt"])
    frame = rows["frame"].to_numpy(np.int64)
    track = rows["track_id"].to_numpy(np.int64)
    role = rows["role"].astype(str).to_numpy()
    g = pd.DataFrame({"track_id": track, "role": role, "frame": frame})
    tracks = g.groupby("track_id", sort=True).agg(
        role=("role", "first"), first=("frame", "min"), last=("frame", "max")
    ).reset_index()
    if n_predators == 1:
        pf = g[g["role"] == "predator"].groupby("frame")["track_id"]
        n_per_frame = pf.nunique()
        if (n_per_frame > 1).any():
            f_bad = int(n_per_frame.index[(n_per_frame > 1).to_numpy()][0])
            ids = sorted(int(i) for i in g[(g["role"] == "predator") & (g["frame"] == f_bad)]["track_id"])
            raise TracksError(
                f"recording {name!r}, frame {f_bad}: {len(ids)} predator rows (tracks {ids}, "
                "column 'role'); expert.n_predators=1 needs at most one predator per frame "
                "(keep the most confident detection when cleaning the tracks)"
            )
    slots = assign_slots(tracks, name, n_predators)
    n_slots = max(slots.values()) + 1
    f0 = int(frame.min())
    n_frames = int(frame.max()) - f0 + 1
    fi = frame - f0
    tid_sorted = np.array(sorted(slots), dtype=np.int64)
    slot_sorted = np.array([slots[t] for t in tid_sorted], dtype=np.int64)
    si = slot_sorted[np.searchsorted(tid_sorted, track)]

    pos = np.full((n_frames, n_slots, 2), np.nan)
    pos[fi, si, 0] = rows["x"].to_numpy(np.float64)
    pos[fi, si, 1] = rows["y"].to_numpy(np.float64)
    tid = np.full((n_frames, n_slots), -1, dtype=np.int64)
    tid[fi, si] = track
    present = tid >= 0
    prev_ok = np.vstack([np.zeros((1, n_slots), bool), present[:-1] & present[1:]])
    prev_tid = np.vstack([np.full((1, n_slots), -2), tid[:-1]])
    has_state = prev_ok & (tid == prev_tid)
    usable = has_state & np.vstack([has_state[1:], np.zeros((1, n_slots), bool)])

    disp = np.zeros_like(pos)
    disp[1:] = pos[1:] - pos[:-1]
    disp[~has_state] = 0.0
    vel_raw = disp / dt
    speed_raw = np.hypot(vel_raw[..., 0], vel_raw[..., 1])
    moving = has_state & (speed_raw > 0)
    heading_raw = np.arctan2(vel_raw[..., 1], vel_raw[..., 0])
    heading = _fill_in_runs(heading_raw, moving, has_state)
    stationary = has_state & np.isnan(heading)  # a run in which the fish never moved
    heading = np.where(has_state & ~np.isnan(heading), heading, 0.0)

    too_fast = has_state & (speed_raw > max_speed * (1 + SPEED_TOL))
    scale = np.where(too_fast, max_speed / np.where(too_fast, speed_raw, 1.0), 1.0)
    vel = vel_raw * scale[..., None]
    speed_raw = np.where(has_state, speed_raw, np.nan)

    nxt = np.vstack([heading[1:], np.zeros((1, n_slots))])
    turn = np.remainder(nxt - heading + math.pi, 2 * math.pi) - math.pi  # wrap_angle, float64
    turn = np.where(usable, turn, np.nan)
    action = action_from_turn(torch.from_numpy(np.nan_to_num(turn)), max_turn).numpy()
    action = np.where(usable, action, 0.0)
    turn_clipped = usable & (np.abs(np.nan_to_num(turn)) > max_turn * (1 + SPEED_TOL))

    slot_role = np.array(["predator"] * n_predators + ["prey"] * (n_slots - n_predators))
    rec = RecordingKinematics(
        name=name,
        frame0=f0,
        dt=dt,
        width=float(rec_meta["width"]),
        height=float(rec_meta["height"]),
        n_predators=n_predators,
        slot_role=slot_role,
        tid=tid,
        seg=_segments(tid, present),
        pos=pos,
        present=present,
        has_state=has_state,
        usable=usable,
        vel=vel,
        speed_raw=speed_raw,
        heading=heading,
        turn=turn,
        action=action,
        speed_clipped=too_fast,
        turn_clipped=turn_clipped,
        stationary=stationary,
    )
    return rec


def derive_kinematics(
    df: pd.DataFrame,
    recordings_meta: dict[str, dict[str, Any]],
    *,
    n_predators: int,
    max_speed: float,
    max_turn: float,
    progress: bool = False,
) -> Kinematics:
    """Kinematics of every recording of a validated, sorted tracks table.

    Returns dense per-recording arrays plus, per role, the counts reported by the tensors
    stage: ``states`` (frames with a velocity), ``speed_clipped``, ``actions`` (usable
    frames), ``turn_clipped`` (``|Δθ| > max_turn``) and ``stationary`` (states of runs
    in which the fish never moved: heading 0).
    """
    if n_predators not in (0, 1):
        raise ValueError(f"expert.n_predators must be 0 or 1, got {n_predators}")
    if not (max_speed > 0 and max_turn > 0):
        raise ValueError(f"env.max_speed and env.max_turn must be > 0, got {max_speed}, {max_turn}")
    missing = sorted(set(df["recording"].unique()) - set(recordings_meta))
    if missing:
        raise TracksError(f"recording(s) {missing} have no metadata (dt, width, height, ...)")
    recs: list[RecordingKinematics] = []
    names = list(pd.unique(df["recording"]))
    it = df.groupby("recording", sort=False)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(names), desc="kinematics", unit="rec")
    for name, rows in it:
        recs.append(
            recording_kinematics(
                rows, str(name), recordings_meta[str(name)], n_predators=n_predators,
                max_speed=max_speed, max_turn=max_turn,
            )
        )
    counts = {r: {"states": 0, "speed_clipped": 0, "actions": 0, "turn_clipped": 0,
                  "stationary": 0} for r in ("predator", "prey")[1 - n_predators:]}
    rows_pt = []
    turns: dict[str, list[np.ndarray]] = {r: [] for r in counts}
    for rec in recs:
        for role in counts:
            cols = rec.slot_role == role
            c = counts[role]
            c["states"] += int(rec.has_state[:, cols].sum())
            c["speed_clipped"] += int(rec.speed_clipped[:, cols].sum())
            c["actions"] += int(rec.usable[:, cols].sum())
            c["turn_clipped"] += int(rec.turn_clipped[:, cols].sum())
            c["stationary"] += int(rec.stationary[:, cols].sum())
            turns[role].append(rec.turn[:, cols][rec.usable[:, cols]])
        # max speed per track (over its frames with a velocity)
        ok = rec.has_state
        if ok.any():
            t = pd.DataFrame({
                "track_id": rec.tid[ok],
                "role": np.broadcast_to(rec.slot_role, rec.tid.shape)[ok],
                "speed": rec.speed_raw[ok],
            })
            agg = t.groupby(["track_id", "role"], sort=True)["speed"].agg(["max", "size"])
            agg = agg.reset_index().rename(columns={"max": "max_speed", "size": "n_states"})
            agg.insert(0, "recording", rec.name)
            rows_pt.append(agg)
    per_track = (pd.concat(rows_pt, ignore_index=True) if rows_pt else
                 pd.DataFrame(columns=["recording", "track_id", "role", "max_speed", "n_states"]))
    return Kinematics(
        recordings=recs,
        counts=counts,
        per_track=per_track,
        turns={r: np.concatenate(v) if v else np.zeros(0) for r, v in turns.items()},
        max_speed=float(max_speed),
        max_turn=float(max_turn),
    )
