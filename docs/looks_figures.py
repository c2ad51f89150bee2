"""Figures of docs/looks.md: detection overlays on the thesis' real frames, and style samples.

    PYTHONPATH=src python docs/looks_figures.py FRAMES_DIR [--out docs/img] [--before BEFORE.parquet]

``FRAMES_DIR`` holds the real 2048^2 grey JPEGs (2160^2 ones are shrunk to 2048^2). They are
written as a 1-fps video (a temporary file), run through the threshold detector with
``detector.roi=auto`` (the default) and drawn: the arena (green), compartments (orange),
prey (cyan dots), the predator head (red box). Prints per-frame prey counts.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np
from omegaconf import OmegaConf


def frames_video(frames_dir: Path, out: Path, size: int = 2048) -> list[str]:
    files = sorted(frames_dir.glob("*.jpg"))
    vw = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), 1.0, (size, size), True)
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if g.shape != (size, size):
            g = cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA)
        vw.write(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR))
    vw.release()
    return [f.name for f in files]


def draw(gray: np.ndarray, det, roi_report: dict | None, scale: float) -> np.ndarray:
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    if roi_report:
        cv2.polylines(img, [np.round(np.array(roi_report["arena"]) * scale).astype(np.int32)], True, (60, 200, 60), 2)
        for c in roi_report.get("compartments", []):
            cv2.polylines(img, [np.round(np.array(c["polygon"]) * scale).astype(np.int32)], True, (0, 140, 255), 2)
    for r in det.itertuples():
        if r[3] == "prey":
            cv2.circle(img, (int(r.cx * scale), int(r.cy * scale)), 4, (255, 255, 0), -1)
        else:
            cv2.rectangle(img, (int(r.x0 * scale), int(r.y0 * scale)), (int(r.x1 * scale), int(r.y1 * scale)),
                          (0, 0, 255), 2)
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("frames_dir", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--size", type=int, default=640, help="thumbnail width")
    ap.add_argument("--ext", default="jpg", help="thumbnail format (jpg or png)")
    ap.add_argument("--before", default=None, help="a detections parquet of an earlier detector: "
                    "also draw it (real_<frame>_before.<ext>) and print its counts")
    ap.add_argument("--only", default=None, help="comma-separated frame indices to draw (default all)")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. detector.roi=null")
    a = ap.parse_intermixed_args()
    from ppgail.config import compose
    from ppgail.video.detect import detect_video
    from ppgail.video.io import read_frames

    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "thesis_frames.mp4"
        names = frames_video(a.frames_dir, video)
        cfg = compose(["tracker=none", *a.overrides], root=tmp)
        opts = OmegaConf.to_container(cfg.detector, resolve=True)
        det, meta = detect_video(video, opts, progress=False)
        frames = read_frames(video, range(len(names)), gray=True)
    counts = det[det["class"] == "prey"].groupby("frame").size().reindex(range(len(names)), fill_value=0)
    print(json.dumps({"calibration": meta.get("calibration"), "roi": meta.get("roi_report", {}).get("source"),
                      "compartments": len(meta.get("roi_report", {}).get("compartments", []))}, indent=1))
    a.out.mkdir(parents=True, exist_ok=True)
    before = None
    if a.before:
        import pandas as pd

        before = pd.read_parquet(a.before)
        bc = before[before["class"] == "prey"].groupby("frame").size().reindex(range(len(names)), fill_value=0)
    for i, n in enumerate(names):
        npred = int(((det["frame"] == i) & (det["class"] == "predator")).sum())
        extra = f"  (before: prey {int(bc[i])})" if before is not None else ""
        print(f"{n}: prey {int(counts[i])}, predator {npred}{extra}")
        if a.only is None or i in {int(v) for v in a.only.split(",")}:
            img = draw(frames[i], det[det["frame"] == i], meta.get("roi_report"), a.size / frames[i].shape[1])
            cv2.imwrite(str(a.out / f"real_{Path(n).stem}.{a.ext}"), img, [cv2.IMWRITE_JPEG_QUALITY, 80])
            if before is not None:
                b = before[before["frame"] == i]
                cv2.imwrite(str(a.out / f"real_{Path(n).stem}_before.{a.ext}"),
                            draw(frames[i], b, None, a.size / frames[i].shape[1]), [cv2.IMWRITE_JPEG_QUALITY, 80])


if __name__ == "__main__":
    main()
