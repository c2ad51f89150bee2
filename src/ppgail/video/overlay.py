"""The QA overlay video (thesis §3.2.1 "visual validation"): detections, ids and short trails
drawn over any stretch of the source video, to check ID switches by eye. Each identity keeps
one colour; rows the identity stage could not assign confidently are drawn grey with "?", and
interpolated rows (``confidence`` NaN: the fish was not detected there) get a ring.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from tqdm import tqdm

from ppgail.data.schema import atomic_path
from ppgail.video.deepsort import PREDATOR_ID

GREY = (150, 150, 150)


def uncertain_mask(tracks: pd.DataFrame, uncertain: list[dict] | None) -> pd.Series:
    """Per row of ``tracks``: inside one of the ``uncertain`` (identity, frame range) entries."""
    m = pd.Series(False, index=tracks.index)
    for u in uncertain or []:
        a, b = u["frames"]
        m |= (tracks["track_id"] == int(u["identity"])) & tracks["frame"].between(int(a), int(b))
    return m


def _track_colour(tid: int, unsure: bool) -> tuple[int, int, int]:
    """Grey for a flagged row, red for the predator, else the identity's own colour."""
    return GREY if unsure else (0, 0, 255) if tid == PREDATOR_ID else _colour(tid)


def _colour(i: int) -> tuple[int, int, int]:
    h = (i * 0.61803398875) % 1.0
    hsv = np.uint8([[[int(h * 179), 220, 230]]])
    b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def overlay_video(video: str | Path, out_path: str | Path, tracks: pd.DataFrame,
                  detections: pd.DataFrame | None = None, start: int = 0, stop: int | None = None,
                  trail: int = 15, scale: float = 1.0, progress: bool = True,
                  uncertain: list[dict] | None = None) -> Path:
    """Draw detections (thin boxes), track ids and ``trail``-frame trails over
    ``[start, stop)`` of ``video`` (one recording's rows); mp4 written atomically.

    Every id keeps one colour over the whole video. ``uncertain``: the identity report's
    low-confidence fragments (``{"identity", "frames": [first, last]}``): those rows are
    drawn grey with ``id?``. Interpolated rows (``confidence`` NaN) get a ring in their
    identity's colour. A prey detection with no track row within its box gets a grey
    ``?`` (a fragment left without identity, or a fish the tracker dropped)."""
    from ppgail.video.io import VideoReader

    reader = VideoReader(video, start=start, stop=stop)
    W, H = int(reader.info.width * scale), int(reader.info.height * scale)
    tracks = tracks.reset_index(drop=True)
    by_frame = {f: g for f, g in tracks.groupby("frame")}
    det_by = {f: g for f, g in detections.groupby("frame")} if detections is not None else {}
    trails: dict[int, deque] = {}
    doubt = uncertain_mask(tracks, uncertain)
    out_path = Path(out_path)
    th = max(1, int(round(scale * reader.info.width / 800)))
    with atomic_path(out_path) as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), reader.info.fps, (W, H), True)
        try:
            for t, frame in tqdm(reader, total=len(reader), desc="overlay", disable=not progress, leave=False):
                img = cv2.resize(frame, (W, H)) if scale != 1.0 else frame.copy()
                cur = by_frame.get(t)
                if t in det_by:
                    pts_t = cur[["x", "y"]].to_numpy(float) if cur is not None else np.zeros((0, 2))
                    for r in det_by[t].itertuples():
                        p0, p1 = (int(r.x0 * scale), int(r.y0 * scale)), (int(r.x1 * scale), int(r.y1 * scale))
                        cv2.rectangle(img, p0, p1, (0, 0, 255) if r._3 == "predator" else (90, 90, 90), 1)
                        inside = ((pts_t[:, 0] >= r.x0 - 1) & (pts_t[:, 0] <= r.x1 + 1)
                                  & (pts_t[:, 1] >= r.y0 - 1) & (pts_t[:, 1] <= r.y1 + 1))
                        if r._3 == "prey" and not inside.any():
                            cv2.putText(img, "?", (p1[0] + 2, p0[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.35 * th, GREY, th,
                                        cv2.LINE_AA)
                if cur is not None:
                    for r, d in zip(cur.itertuples(), doubt[cur.index], strict=True):
                        q = trails.setdefault(int(r.track_id), deque(maxlen=trail))
                        q.append((int(r.x * scale), int(r.y * scale), t, bool(d)))
                        if not np.isfinite(r.confidence):   # interpolated, not detected: a ring
                            cv2.circle(img, q[-1][:2], 5 * th, _track_colour(int(r.track_id), bool(d)), th,
                                       cv2.LINE_AA)
                for tid, q in list(trails.items()):
                    if not q or t - q[-1][2] > trail:
                        trails.pop(tid)
                        continue
                    unsure = q[-1][3]
                    col = _track_colour(tid, unsure)
                    pts = np.array([(a, b) for a, b, _, _ in q], np.int32)
                    cv2.polylines(img, [pts[:, None, :]], False, col, th, cv2.LINE_AA)
                    if q[-1][2] == t:
                        cv2.putText(img, f"{tid}?" if unsure else str(tid), (pts[-1, 0] + 4, pts[-1, 1] - 4),
                                    cv2.FONT_HERSHEY_SIMPLEX, 0.35 * th, col, th, cv2.LINE_AA)
                cv2.putText(img, f"frame {t}", (8, 20 * th), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * th, (0, 0, 0), th, cv2.LINE_AA)
                vw.write(img)
        finally:
            vw.release()
    return out_path
