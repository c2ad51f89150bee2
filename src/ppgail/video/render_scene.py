"""Scenes to render: any tracks table scaled into the tank of a :class:`Style` (pixels)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ppgail.video.render_style import RenderError, Style


@dataclass
class Scene:
    """Positions in pixels of every agent in every frame of one recording."""

    recording: str
    pos: np.ndarray          # [T, A, 2] float
    heading: np.ndarray      # [T, A] rad, direction of motion
    present: np.ndarray      # [T, A] bool
    is_predator: np.ndarray  # [A] bool
    track_ids: np.ndarray    # [A] int
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.pos.shape[0]


def _headings(pos: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Heading of motion per frame: backward difference (the kinematics convention), the
    forward difference at frame 0, the previous heading while an agent stands still."""
    vel = np.zeros_like(pos)
    vel[1:] = pos[1:] - pos[:-1]
    vel[0] = vel[1] if len(pos) > 1 else 0.0
    speed = np.linalg.norm(vel, axis=-1)
    h = np.arctan2(vel[..., 1], vel[..., 0])
    still = (speed < 1e-6) | ~present
    for t in range(1, len(h)):  # carry forward over still frames (rare; loop over time only)
        if still[t].any():
            h[t] = np.where(still[t], h[t - 1], h[t])
    return h


def scene_from_tracks(
    df: pd.DataFrame,
    meta: dict,
    style: Style,
    recording: str | None = None,
    frames_per_step: int = 1,
    max_frames: int | None = None,
    start: int = 0,
) -> Scene:
    """Scale one recording of a tracks table into the arena of ``style`` (pixels).

    Arena units map linearly onto the pixel arena inside the tank walls (recording metadata
    ``width``/``height``), inset by ``style.wall_clearance`` prey lengths (``Style.swim_px``).
    ``frames_per_step`` > 1 renders each simulation step as that many video frames (cubic
    Catmull-Rom interpolation of the positions), so a coarse simulation step becomes realistic
    per-frame motion; ``start``/``max_frames`` cut a stretch.
    """
    recs = list(pd.unique(df["recording"]))
    if not recs:
        raise RenderError("tracks table is empty: nothing to render")
    recording = recording if recording is not None else recs[0]
    if recording not in recs:
        raise RenderError(f"recording {recording!r} not in the tracks table (have {recs[:5]})")
    rmeta = meta.get("recordings", {}).get(recording)
    if rmeta is None:
        raise RenderError(f"recording {recording!r} has no metadata (width/height) in the tracks file")
    d = df[df["recording"] == recording]
    ids = np.sort(d["track_id"].unique())
    f0, f1 = int(d["frame"].min()), int(d["frame"].max())
    T = f1 - f0 + 1
    col = {t: i for i, t in enumerate(ids)}
    pos = np.full((T, len(ids), 2), np.nan)
    ti = d["frame"].to_numpy() - f0
    ai = np.array([col[t] for t in d["track_id"].to_numpy()])
    pos[ti, ai, 0] = d["x"].to_numpy()
    pos[ti, ai, 1] = d["y"].to_numpy()
    roles = d.groupby("track_id", observed=True)["role"].first().reindex(ids).astype(str).to_numpy()
    is_pred = roles == "predator"
    if is_pred.sum() > 1:
        raise RenderError(f"recording {recording!r} has {is_pred.sum()} predator tracks; at most 1 is rendered")
    x0, y0, x1, y1 = style.swim_px
    sx = (x1 - x0) / float(rmeta["width"])
    sy = (y1 - y0) / float(rmeta["height"])
    pos = np.stack([x0 + pos[..., 0] * sx, y0 + pos[..., 1] * sy], -1)
    present = np.isfinite(pos).all(-1)
    if frames_per_step > 1:
        pos, present = _upsample(pos, present, int(frames_per_step))
    pos = np.where(present[..., None], pos, np.nan)
    pos[..., 0] = np.clip(pos[..., 0], x0, x1)
    pos[..., 1] = np.clip(pos[..., 1], y0, y1)
    pos, present = pos[start:], present[start:]
    if max_frames is not None:
        pos, present = pos[:max_frames], present[:max_frames]
    if len(pos) < 2:
        raise RenderError(f"recording {recording!r}: fewer than 2 frames to render")
    return Scene(recording=str(recording), pos=pos, heading=_headings(np.nan_to_num(pos), present),
                 present=present, is_predator=is_pred, track_ids=ids,
                 meta={"source": rmeta.get("source", "unknown"), "scale_px_per_unit": sx,
                       "frames_per_step": int(frames_per_step)})


def _upsample(pos: np.ndarray, present: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Catmull-Rom interpolation of [T, A, 2] positions to (T-1)*k+1 frames."""
    T = pos.shape[0]
    p = np.nan_to_num(pos)
    pm1 = np.concatenate([p[:1], p[:-1]])
    pp2 = np.concatenate([p[2:], p[-1:], p[-1:]])[: T]
    s = np.arange(k) / k
    s2, s3 = s * s, s * s * s
    # Catmull-Rom basis for segments [t, t+1]
    b = np.stack([-0.5 * s3 + s2 - 0.5 * s, 1.5 * s3 - 2.5 * s2 + 1,
                  -1.5 * s3 + 2 * s2 + 0.5 * s, 0.5 * s3 - 0.5 * s2], 0)  # [4, k]
    P = np.stack([pm1[:-1], p[:-1], p[1:], pp2[:-1]], 0)  # [4, T-1, A, 2]
    seg = np.einsum("ck,ctad->tkad", b, P).reshape((T - 1) * k, *p.shape[1:])
    out = np.concatenate([seg, p[-1:]])
    pres = present[:-1] & present[1:]
    pres = np.repeat(pres, k, axis=0)
    pres = np.concatenate([pres, present[-1:]])
    return out, pres


def frames_per_step_for(step_px: float, style: Style, prey_speed_bl: float) -> int:
    """Video frames per simulation step so prey move ``prey_speed_bl`` body lengths a frame
    (thesis: ~10 px/frame at 2160^2 with ~32 px prey, i.e. ~0.3 body lengths per frame)."""
    if prey_speed_bl <= 0:
        raise RenderError(f"video.prey_speed_bl must be > 0, got {prey_speed_bl}")
    return max(1, int(round(step_px / (prey_speed_bl * style.prey_length_px))))
