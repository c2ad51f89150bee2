"""Frames per second of detect + track on CPU (thesis §3.2.1 pipeline), 1 predator + 32 prey.

    .venv/bin/python benchmarks/bench_video.py                      # 1080^2 and 2160^2, both detectors
    .venv/bin/python benchmarks/bench_video.py --sizes 1080 --frames 150 --detectors threshold

Renders a demo video per size (the render stage's Couzin predator-prey scene, outside the
timing), then times ``detect_video`` (decode + detection) and ``track_recording`` (DeepSORT,
cheap embedder) separately. ``detector=yolo`` uses ``--weights`` (default
``data/detector/best.pt``; without it an untrained ``yolo11n.yaml`` model: timing only) at
the config's ``imgsz``. Prints a markdown table for benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1080, 2160])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--detectors", nargs="+", default=["threshold", "yolo"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", default=str(ROOT / "data" / "detector" / "best.pt"))
    ap.add_argument("--imgsz", default=None, help="YOLO inference size (default: the config's; 'native')")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import cv2
    import torch
    from omegaconf import OmegaConf

    from ppgail.config import compose
    from ppgail.stages.render import demo_scene
    from ppgail.video.deepsort import track_recording
    from ppgail.video.detect import detect_video
    from ppgail.video.render import render_video

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            cfg = compose(["tracker=none", f"video.render.width={size}", f"video.render.height={size}",
                           f"video.demo.frames={args.frames}"], root=tmp)
            scene, style, _ = demo_scene(cfg, 0, "bench", torch.device("cpu"))
            video = Path(tmp) / f"bench_{size}.mp4"
            render_video(scene, video, style, progress=False)
            mot = OmegaConf.to_container(cfg.mot, resolve=True)
            for kind in args.detectors:
                opts = OmegaConf.to_container(compose([f"detector={kind}"], root=tmp).detector, resolve=True)
                detector = None
                note = ""
                if kind == "yolo":
                    from ppgail.video.detectors.yolo import YoloDetector

                    if args.imgsz:
                        opts["imgsz"] = args.imgsz if args.imgsz == "native" else int(args.imgsz)
                    if Path(args.weights).exists():
                        opts["weights"] = args.weights
                    else:  # timing only: an untrained model with the project's class names
                        det = YoloDetector.__new__(YoloDetector)
                        from ppgail.video.detectors.yolo import load_yolo

                        det.model = load_yolo("yolo11n.yaml")
                        det.prey, det.pred, det.head = 0, 1, 2
                        sz = int(-(-size // 32) * 32) if opts["imgsz"] == "native" else int(opts["imgsz"])
                        det.kw = {"conf": 0.25, "imgsz": sz, "iou": 0.5, "max_det": 300,
                                  "device": "cpu", "verbose": False}
                        detector = det
                        note = " (untrained yolo11n.yaml, timing only)"
                t0 = time.perf_counter()
                df, meta = detect_video(video, opts, recording="bench", progress=False, detector=detector)
                t1 = time.perf_counter()
                track_recording(df, mot, n_frames=args.frames, progress=False)
                t2 = time.perf_counter()
                n = args.frames
                rows.append((size, kind + note, n / (t1 - t0), n / (t2 - t1), n / (t2 - t0),
                             len(df) / n))
                print(f"{size}^2 {kind}{note}: detect {n / (t1 - t0):.1f} fps, track {n / (t2 - t1):.1f} fps, "
                      f"detect+track {n / (t2 - t0):.1f} fps, {len(df) / n:.1f} detections/frame", flush=True)
    print(f"\nMachine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"threads={args.threads}, frames={args.frames}, torch {torch.__version__}, opencv {cv2.__version__}")
    print("\n| frame | detector | detect fps | track fps | detect + track fps | detections/frame |")
    print("|---|---|---|---|---|---|")
    for size, kind, fd, ft, fa, nd in rows:
        print(f"| {size}² | {kind} | {fd:.1f} | {ft:.1f} | **{fa:.1f}** | {nd:.1f} |")


if __name__ == "__main__":
    main()
