"""Plausibility checks of a tracks table before it becomes an expert dataset.

A table can pass the schema (``ppgail.data.schema``) and still be nonsense for learning: an
arena that disagrees with ``env``, every position identical (nothing moves), or an agent far
outside the arena (a unit mix-up such as metres vs pixels). These fail here with the
recording and track named, instead of giving a complete-looking dataset.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


class DatasetError(ValueError):
    """The tracks cannot give a dataset, or a dataset file is not one; the message says why."""


# positions may lie up to this fraction of the arena size outside it: the check is for gross
# disagreements between positions and metadata (units, a width of another video), not for
# fish that touch or cross a wall
OUTSIDE_TOLERANCE = 0.5


def count_out_of_order(df: pd.DataFrame) -> int:
    """Rows whose frame is before the previous row of the same (recording, track):
    frames out of order (they are sorted; the count goes into the report)."""
    d = df.groupby(["recording", "track_id"], sort=False)["frame"].diff()
    return int((d < 0).sum())


def check_arena(meta_recs: dict[str, dict], names: list[str], env) -> dict[str, float]:
    """One arena for the dataset: every recording's width/height/dt agree and match ``env``."""
    vals = {k: {float(meta_recs[n][k]) for n in names} for k in ("width", "height", "dt")}
    for k, v in vals.items():
        if len(v) > 1:
            per = {n: meta_recs[n][k] for n in names}
            raise DatasetError(
                f"recordings disagree on metadata {k!r}: {per}; one dataset needs one arena "
                "(build one dataset per arena size)"
            )
    width, height, dt = (next(iter(vals[k])) for k in ("width", "height", "dt"))
    for key, val in (("width", width), ("height", height), ("step_size", dt)):
        if not math.isclose(float(env[key]), val, rel_tol=1e-6):
            what = "dt" if key == "step_size" else key
            raise DatasetError(
                f"the tracks' arena has {what}={val:g} (recording metadata) but env.{key}="
                f"{float(env[key]):g}; the arena of rollouts must match the expert data: set "
                f"env.{key}={val:g}"
            )
    return {"width": width, "height": height, "dt": dt}


def check_positions(df: pd.DataFrame, arena: dict[str, float], boundary: str,
                    source: str | None = None) -> None:
    """Every recording must move (not all positions identical) and, unless
    ``boundary == "none"``, every position must lie within the arena ``[0, width] x
    [0, height]`` up to :data:`OUTSIDE_TOLERANCE` of its size; the error names the recording,
    track, frame and the position."""
    where = f"{source}: " if source else ""
    for rec, g in df.groupby("recording", sort=False, observed=True):
        x, y = g["x"].to_numpy(np.float64), g["y"].to_numpy(np.float64)
        if len(g) > 1 and np.ptp(x) == 0 and np.ptp(y) == 0:
            raise DatasetError(
                f"{where}recording {rec!r}: all {len(g)} positions are identical "
                f"({x[0]:g}, {y[0]:g}); nothing moves, so there is no behaviour to learn "
                "(check the tracker's output or the x/y columns)"
            )
        if boundary == "none":
            continue
        w, h = float(arena["width"]), float(arena["height"])
        tol_x, tol_y = OUTSIDE_TOLERANCE * w, OUTSIDE_TOLERANCE * h
        bad = (x < -tol_x) | (x > w + tol_x) | (y < -tol_y) | (y > h + tol_y)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            r = g.iloc[i]
            raise DatasetError(
                f"{where}recording {rec!r}, track {int(r.track_id)} ({r.role}), frame "
                f"{int(r.frame)}: position ({x[i]:g}, {y[i]:g}) lies outside the {w:g} x {h:g} "
                f"arena of the recording metadata ({int(bad.sum())} such rows); the positions "
                "and the metadata's width/height must use the same units"
            )
