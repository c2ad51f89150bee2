"""Stage ``detect``: videos -> the detections table (``detector=threshold`` or ``detector=yolo``).

    python -m ppgail.stages.detect                          # the demo video, threshold detector
    python -m ppgail.stages.detect video.input=/data/videos detector=yolo detector.weights=my.pt
    python -m ppgail.stages.detect 'detector.roi=[40,40,1040,1040]'

``video.input`` is a video, a folder of videos or a glob; each video is one recording (its
file stem). Writes ``video.detections`` (Parquet, atomically) with per-recording metadata
(fps, size, skipped corrupt frames, ROI drops, calibration) and ``reports/detect.json``: per
recording, what the detector decided (the threshold detector's calibration: fish polarity
and both scores, threshold, shadow level and blobs rejected as shadow, sizes) and the tank
ROI (``detector.roi=auto``: the arena polygon and the compartments found).

    python -m ppgail.video.roi VIDEO --out roi.png    # the tank mask once, to edit by hand
    python -m ppgail.stages.detect detector.roi=roi.png
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import hydra
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import atomic_path
from ppgail.video.detect import detect_video, list_videos, make_detector
from ppgail.video.detections import write_detections


@dataclass
class DetectResult:
    detections: Path
    report: Path
    n_detections: int
    recordings: dict


def run(cfg: DictConfig) -> DetectResult:
    device = setup_job(cfg)
    import cv2

    cv2.setNumThreads(int(cfg.threads))
    opts = OmegaConf.to_container(cfg.detector, resolve=True)
    videos = list_videos(OmegaConf.to_container(cfg.video.input, resolve=True)
                         if OmegaConf.is_config(cfg.video.input) else cfg.video.input)
    names = [v.stem for v in videos]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"video.input: several videos share the recording name(s) {dup}; rename them")
    shared = make_detector(opts, videos[0], str(device)) if opts.get("kind") == "yolo" else None
    parts, metas = [], {}
    for v in videos:
        df, meta = detect_video(v, opts, recording=v.stem, device=str(device), detector=shared)
        parts.append(df)
        metas[v.stem] = meta
    det = pd.concat(parts, ignore_index=True)
    out = write_detections(det, Path(cfg.video.detections), metas,
                           extra={"detector": {k: v for k, v in opts.items() if k != "train"}})
    report = Path(cfg.video.reports) / "detect.json"
    summary = {n: {"frames_read": m["frames_read"], "skipped_frames": m["skipped_frames"],
                   "detections": int((det["recording"] == n).sum()),
                   "prey_per_frame": float((det[(det["recording"] == n) & (det["class"] == "prey")]
                                            .groupby("frame").size().sum()) / max(m["frames_read"], 1)),
                   "predator_frames": m["predator_frames"], "dropped_outside_roi": m["dropped_outside_roi"],
                   "calibration": m.get("calibration"), "roi": m.get("roi_report")}
               for n, m in metas.items()}
    with atomic_path(report) as tmp:
        tmp.write_text(json.dumps({"detector": opts.get("kind"), "recordings": summary}, indent=2))
    from ppgail.tracking import make_tracker

    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="detect"):
        tracker.log_metrics({"detect/detections": float(len(det)),
                             "detect/skipped_frames": float(sum(m["skipped_frames"] for m in metas.values()))})
        tracker.log_artifact(report)
    return DetectResult(detections=out, report=report, n_detections=len(det), recordings=summary)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    print(f"detections: {res.detections} ({res.n_detections} rows)")
    for n, s in res.recordings.items():
        print(f"  {n}: {s}")


if __name__ == "__main__":
    main()
