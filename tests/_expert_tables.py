"""Hand-built tracks tables for the expert-tensor tests (no simulator needed)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ppgail.data.schema import make_recording_meta


def straight_track(recording, track_id, role, frames, start, heading, step):
    """Rows of a fish moving ``step`` per frame along ``heading`` from ``start``."""
    rows = []
    for k, f in enumerate(frames):
        rows.append({
            "recording": recording, "frame": int(f), "track_id": int(track_id), "role": role,
            "x": start[0] + k * step * math.cos(heading),
            "y": start[1] + k * step * math.sin(heading),
        })
    return rows


def path_track(recording, track_id, role, frames, points):
    """Rows of a fish at ``points[k]`` in ``frames[k]``."""
    return [{"recording": recording, "frame": int(f), "track_id": int(track_id), "role": role,
             "x": float(p[0]), "y": float(p[1])} for f, p in zip(frames, points, strict=True)]


def table(rows) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["recording", "frame", "track_id", "role", "x", "y"])


def meta_for(df, dt=0.5, width=50.0, height=50.0) -> dict:
    return {"recordings": {r: make_recording_meta(fps=1 / dt, dt=dt, width=width, height=height,
                                                  source="test", units="arena")
                           for r in df["recording"].unique()}}


def random_scene(recordings=("a", "b"), n_prey=4, n_predators=1, frames=24, seed=0,
                 speed=2.5, turn_sd=0.05, reflect=True):
    """Smooth random-walk tracks (step ``speed`` per frame) inside a 50 x 50 arena (reflected
    at the walls unless ``reflect=False``: then short walks only, they may cross a wall)."""
    rng = np.random.default_rng(seed)
    rows = []
    for rec in recordings:
        for tid in range(n_predators + n_prey):
            role = "predator" if tid < n_predators else "prey"
            h = rng.uniform(-math.pi, math.pi)
            p = rng.uniform(20, 30, 2)
            pts = []
            for _ in range(frames):
                pts.append(p.copy())
                h += rng.normal(0, turn_sd)
                p = p + speed * np.array([math.cos(h), math.sin(h)])
                if reflect and not 1.0 <= p[0] <= 49.0:  # reflect at the walls
                    h, p[0] = math.pi - h, min(max(p[0], 1.0), 49.0)
                if reflect and not 1.0 <= p[1] <= 49.0:
                    h, p[1] = -h, min(max(p[1], 1.0), 49.0)
            rows += path_track(rec, 10 + tid, role, range(frames), pts)
    return table(rows)
