"""Detect fish in videos: ``detector=threshold`` or ``detector=yolo`` -> the detections table.

Shared by both detectors (thesis §3.2.1): the arena region of interest drops detections
outside the tank (``detector.roi``), the predator is represented by its head box centre, and
only the highest-confidence predator per frame is kept.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from ppgail.video.detections import CLASSES, COLUMNS, coerce_detections
from ppgail.video.io import VideoError, VideoReader, probe
from ppgail.video.roi import Roi, background_of

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg")


def list_videos(spec: str | os.PathLike | Iterable) -> list[Path]:
    """Videos named by ``spec``: a file, a folder (its videos, sorted), a glob, or a list."""
    if isinstance(spec, (list, tuple)) or (not isinstance(spec, (str, os.PathLike)) and isinstance(spec, Iterable)):
        out = []
        for s in spec:
            out.extend(list_videos(s))
        return out
    p = Path(spec)
    if any(ch in str(spec) for ch in "*?["):
        hits = sorted(Path(p.anchor or ".").glob(str(p.relative_to(p.anchor))) if p.is_absolute() else Path(".").glob(str(p)))
        if not hits:
            raise VideoError(f"{spec}: the glob matches no video")
        return [h for h in hits if h.suffix.lower() in VIDEO_SUFFIXES]
    if p.is_dir():
        vids = sorted(q for q in p.iterdir() if q.suffix.lower() in VIDEO_SUFFIXES)
        if not vids:
            raise VideoError(f"{p}: the folder holds no video ({', '.join(VIDEO_SUFFIXES)})")
        return vids
    if not p.exists():
        raise VideoError(f"{p}: no such video file")
    return [p]


def keep_best_predator(det: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Only the highest-confidence predator of a frame survives (§3.2.1)."""
    pred = np.flatnonzero(det["cls"] == 1)
    if len(pred) <= 1:
        return det
    drop = np.setdiff1d(pred, pred[np.argmax(det["conf"][pred])])
    keep = np.setdiff1d(np.arange(len(det["cls"])), drop)
    return {k: v[keep] for k, v in det.items()}


def apply_roi(det: dict[str, np.ndarray], roi: Roi, compartment_classes=(1,)) -> tuple[dict[str, np.ndarray], int]:
    """Drop detections whose point (cx, cy) is outside the region of interest; in a compartment
    (ROI label >= 2, e.g. the predator's corner) only ``compartment_classes`` are kept."""
    reg = roi.region(det["cx"], det["cy"])
    keep = (reg == 1) | ((reg >= 2) & np.isin(det["cls"], list(compartment_classes)))
    return {k: v[keep] for k, v in det.items()}, int((~keep).sum())


def _options(node) -> dict:
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node or {})


def make_detector(opts: dict, video: Path, device: str = "cpu"):
    kind = opts.get("kind", "threshold")
    if kind == "threshold":
        from ppgail.video.detectors.threshold import ThresholdDetector

        return ThresholdDetector.fit(str(video), opts)
    if kind == "yolo":
        from ppgail.video.detectors.yolo import YoloDetector

        imgsz = opts.get("imgsz", 1088)
        if imgsz == "native":          # the frame's own size (a model trained on native-resolution tiles)
            info = probe(video)
            imgsz = int(math.ceil(max(info.width, info.height) / 32) * 32)
        return YoloDetector(opts["weights"], conf=opts.get("conf", 0.25), imgsz=int(imgsz),
                            iou=opts.get("iou", 0.5), device=device, max_det=opts.get("max_det", 300))
    raise ValueError(f"detector.kind must be 'threshold' or 'yolo', got {kind!r}")


def detect_video(
    video: str | os.PathLike,
    detector_cfg,
    recording: str | None = None,
    device: str = "cpu",
    start: int = 0,
    stop: int | None = None,
    progress: bool = True,
    detector=None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Detections of one video as a table, plus that recording's metadata.

    ``detector`` (optional) reuses a built detector (e.g. one YOLO model for many videos).
    """
    video = Path(video)
    opts = _options(detector_cfg)
    info = probe(video)
    det = detector if detector is not None else make_detector(opts, video, device)
    roi = getattr(det, "roi", None)       # the threshold detector's own (fitted on this video)
    if roi is None:
        spec = opts.get("roi")
        bg = background_of(video, int(opts.get("n_background", 40))) if spec == "auto" else None
        roi = Roi.from_cfg(spec, info.width, info.height, background=bg)
    comp_cls = [CLASSES.index(c) for c in opts.get("compartment_classes", ["predator"])]
    kind = opts.get("kind", "threshold")
    recording = recording or video.stem
    reader = VideoReader(video, start=start, stop=stop, gray=(kind == "threshold"))
    parts: dict[str, list] = {k: [] for k in ("frame", "cls", "box", "cx", "cy", "conf", "angle", "length", "area")}
    dropped_roi = 0
    n_pred_frames = 0

    def _collect(t, d):
        nonlocal dropped_roi, n_pred_frames
        d = keep_best_predator(d)
        d, nd = apply_roi(d, roi, comp_cls)
        dropped_roi += nd
        n_pred_frames += int((d["cls"] == 1).any())
        parts["frame"].append(np.full(len(d["cls"]), t, np.int64))
        for k in ("cls", "box", "cx", "cy", "conf", "angle", "length", "area"):
            parts[k].append(d[k])

    it = tqdm(reader, total=len(reader), desc=f"detect {recording}", disable=not progress, leave=False, unit="frame")
    if kind == "threshold":
        if hasattr(det, "reset"):
            det.reset()
        for t, gray in it:
            _collect(t, det.detect(gray))
    else:
        batch, idx = [], []
        bs = int(opts.get("batch", 8))
        for t, frame in it:
            batch.append(frame)
            idx.append(t)
            if len(batch) == bs:
                for ti, d in zip(idx, det.detect_batch(batch), strict=True):
                    _collect(ti, d)
                batch, idx = [], []
        if batch:
            for ti, d in zip(idx, det.detect_batch(batch), strict=True):
                _collect(ti, d)
    cat = {k: (np.concatenate(v) if v else np.zeros((0, 4) if k == "box" else 0)) for k, v in parts.items()}
    box = cat["box"].reshape(-1, 4)
    df = pd.DataFrame({
        "recording": recording, "frame": cat["frame"].astype(np.int64),
        "class": np.asarray(CLASSES, dtype=object)[cat["cls"].astype(int)] if len(cat["cls"]) else np.array([], object),
        "x0": box[:, 0], "y0": box[:, 1], "x1": box[:, 2], "y1": box[:, 3],
        "cx": cat["cx"], "cy": cat["cy"], "confidence": cat["conf"],
        "angle": cat["angle"], "length": cat["length"], "area": cat["area"],
    })[list(COLUMNS)]
    df = coerce_detections(df)
    meta = {"video": str(video), "fps": info.fps, "width": info.width, "height": info.height,
            "n_frames": info.n_frames, "frames_read": len(reader) - reader.skipped,
            "skipped_frames": reader.skipped, "skipped_frame_indices": reader.skipped_frames[:100],
            "detector": kind, "roi": roi.to_list(), "roi_report": roi.report(), "dropped_outside_roi": dropped_roi,
            "predator_frames": n_pred_frames}
    if hasattr(det, "cal"):
        meta["calibration"] = det.cal.to_dict()
    return df, meta
