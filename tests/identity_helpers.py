"""Scenes for the identity tests: individuals that differ in shade, and a bounce that the
tracker's constant-velocity prediction gets wrong.

The renderer draws every prey alike; :func:`shade_fish` post-processes a rendered video so
each prey keeps its own shade (its darkness scaled by a per-fish factor), the way real fish of
one school differ subtly."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ppgail.video.io import VideoReader


def shade_fish(video: Path, gt_path: Path, factors: dict[int, float], radius: float, out: Path | None = None) -> Path:
    """Scale the darkness of each prey's pixels (within ``radius`` px of its ground-truth
    centre; a pixel near two fish goes to the nearer) by ``factors[track_id]``."""
    gt = pd.read_parquet(gt_path)
    gt = gt[gt["role"].astype(str) == "prey"]
    by = {f: g for f, g in gt.groupby("frame")}
    reader = VideoReader(video)
    out = Path(out or video.with_name(video.stem + "_shaded.mp4"))
    W, H = reader.info.width, reader.info.height
    vw = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), reader.info.fps, (W, H), True)
    r = int(np.ceil(radius))
    oy, ox = np.mgrid[-r:r + 1, -r:r + 1]
    for t, frame in reader:
        img = frame.astype(np.float32)
        g = by.get(t)
        if g is not None and len(g):
            bg = np.median(img[::8, ::8], axis=(0, 1))
            p = g[["x", "y"]].to_numpy(float)
            fac = np.array([factors.get(int(i), 1.0) for i in g["track_id"]], np.float32)
            src = img.copy()
            for j, (x, y) in enumerate(p):       # a local window per fish; a pixel goes to the nearest fish
                cx, cy = int(round(x)), int(round(y))
                yy, xx = cy + oy, cx + ox
                ok = (yy >= 0) & (yy < H) & (xx >= 0) & (xx < W)
                near = np.flatnonzero(np.hypot(*(p - p[j]).T) < 2 * radius)
                d = np.hypot(xx[..., None] - p[near, 0], yy[..., None] - p[near, 1])
                mine = ok & (d.argmin(-1) == np.flatnonzero(near == j)[0]) & (d.min(-1) <= radius)
                ys, xs = yy[mine], xx[mine]
                img[ys, xs] = np.clip(bg - (bg - src[ys, xs]) * fac[j], 0, 255)
        vw.write(img.astype(np.uint8))
    vw.release()
    return out


def bounce_paths(frames: int = 80, speed: float = 1.0, meet: float = 50.0, gap: float = 5.0, dwell: int = 0):
    """Prey 1 and 2 swim at each other along y = 50, touch (``gap`` apart, for ``dwell``
    frames) and turn back (a bounce); prey 3 and 4 swim slowly on their own lines far away.
    Arena units (100 x 100)."""
    half = (frames - dwell) // 2
    t = np.arange(frames)
    dist = np.clip(np.minimum(t, frames - 1 - t), 0, half) * speed      # out, dwell, back
    x1 = meet - gap / 2 - (half * speed) + dist
    x2 = meet + gap / 2 + (half * speed) - dist
    slow = 20 + 0.5 * t
    return {1: np.stack([x1, np.full(frames, 50.0)], 1), 2: np.stack([x2, np.full(frames, 50.0)], 1),
            3: np.stack([slow, np.full(frames, 12.0)], 1), 4: np.stack([100 - slow, np.full(frames, 88.0)], 1)}
