"""Tiny synthetic scenes for the video tests (rendered in the test, a few frames of 160^2)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ppgail.video.render import Style, render_video, scene_from_tracks

TINY = dict(width=160, height=160, fps=10.0, prey_length=0.1, predator_length=0.4, predator_aspect=0.16, margin=0.04,
            glare=False, noise_std=1.5)


def tracks_from_paths(paths: dict[int, np.ndarray], predator: int | None = None, size: float = 100.0):
    """A tracks table (arena units, 100 x 100) from ``{track_id: [T, 2] positions}``."""
    rows = []
    for tid, p in paths.items():
        for t, (x, y) in enumerate(p):
            rows.append(("rec", t, tid, "predator" if tid == predator else "prey", x, y))
    df = pd.DataFrame(rows, columns=["recording", "frame", "track_id", "role", "x", "y"])
    meta = {"recordings": {"rec": {"fps": 10.0, "dt": 1.0, "width": size, "height": size,
                                   "source": "test", "units": "arena"}}}
    return df, meta


def lines(n_fish: int = 4, frames: int = 20, speed: float = 2.5, y0: float = 15.0, gap: float = 22.0):
    """``n_fish`` prey swimming right on parallel, well separated lines."""
    x = 10 + speed * np.arange(frames)
    return {i + 1: np.stack([x + 3 * i, np.full(frames, y0 + gap * i)], 1) for i in range(n_fish)}


def render(tmp_path, paths, predator=None, name="v", **style):
    st = Style.from_cfg({**TINY, **style})
    df, meta = tracks_from_paths(paths, predator)
    scene = scene_from_tracks(df, meta, st)
    video = tmp_path / f"{name}.mp4"
    gt = tmp_path / f"{name}_gt.parquet"
    render_video(scene, video, st, gt_path=gt, progress=False)
    return video, gt, st, scene
