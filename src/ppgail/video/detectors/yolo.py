"""``detector=yolo``: an ultralytics YOLO model from a local ``.pt`` (thesis §3.2.1, YOLOv11).

Classes by name: ``prey``, ``predator``, ``predator_head`` (the thesis' three Label Studio
categories). Prey are their box centres; the predator is its **head** box centre (the body
box is only a fallback when no head is found). Weights come from a local file (yours, or
``python -m ppgail.stages.detector_train``); nothing is downloaded.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np


class YoloError(ValueError):
    """A YOLO model cannot be used; the message names the file and the problem."""


def load_yolo(weights: str | Path):
    """``ultralytics.YOLO`` from a local ``.pt`` or a model ``.yaml`` (built offline)."""
    from ppgail.env_setup import configure_ultralytics

    configure_ultralytics()
    from ultralytics import YOLO

    w = str(weights)
    if w.endswith((".yaml", ".yml")):
        return YOLO(w)
    p = Path(w)
    if not p.exists():
        raise YoloError(f"{p}: no such YOLO weights file (detector.weights); train one with "
                        "`python -m ppgail.stages.detector_train` or point detector.weights at your .pt")
    try:
        return YOLO(str(p))
    except Exception as e:  # ultralytics raises many kinds on a bad checkpoint
        raise YoloError(f"{p}: not a loadable ultralytics checkpoint ({type(e).__name__}: {e})") from e


def crop_shape(gray: np.ndarray, box: np.ndarray) -> tuple[float, float, float]:
    """Body-axis angle (mod pi), length and ink area of the dark fish inside ``box``."""
    h, w = gray.shape
    x0, y0 = max(0, int(box[0])), max(0, int(box[1]))
    x1, y1 = min(w, int(math.ceil(box[2]))), min(h, int(math.ceil(box[3])))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return math.nan, math.nan, math.nan
    crop = gray[y0:y1, x0:x1].astype(np.float32)
    ink = np.clip(np.percentile(crop, 90) - crop, 0, None)
    ink[ink < 0.3 * ink.max()] = 0
    m = cv2.moments(ink)
    if m["m00"] <= 0:
        return math.nan, math.nan, math.nan
    a, b, c = m["mu20"] / m["m00"], m["mu11"] / m["m00"], m["mu02"] / m["m00"]
    disc = math.sqrt(max((a - c) ** 2 / 4 + b * b, 0.0))
    l1 = (a + c) / 2 + disc
    return (0.5 * math.atan2(2 * b, a - c)) % math.pi, 4 * math.sqrt(max(l1, 1e-6)) + 1, float((ink > 0).sum())


class YoloDetector:
    """Batched YOLO inference; ``detect_batch(bgr_frames) -> [arrays per frame]``."""

    def __init__(self, weights: str | Path, conf: float = 0.25, imgsz: int = 1088, iou: float = 0.5,
                 device: str = "cpu", max_det: int = 300):
        self.model = load_yolo(weights)
        names = {int(k): str(v) for k, v in dict(self.model.names).items()}
        inv = {v: k for k, v in names.items()}
        if "prey" not in inv:
            raise YoloError(f"{weights}: the model's classes {names} have no 'prey'; expected "
                            "prey, predator, predator_head (the renderer's / a Label Studio export)")
        self.prey, self.pred, self.head = inv.get("prey"), inv.get("predator"), inv.get("predator_head")
        self.kw = {"conf": float(conf), "imgsz": int(imgsz), "iou": float(iou), "max_det": int(max_det),
                   "device": device, "verbose": False}

    def detect_batch(self, frames: list[np.ndarray]) -> list[dict[str, np.ndarray]]:
        res = self.model.predict(frames, **self.kw)
        out = []
        for frame, r in zip(frames, res, strict=True):
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
            b = r.boxes
            xyxy = b.xyxy.cpu().numpy().astype(float) if len(b) else np.zeros((0, 4))
            cls = b.cls.cpu().numpy().astype(int) if len(b) else np.zeros(0, int)
            cf = b.conf.cpu().numpy().astype(float) if len(b) else np.zeros(0)
            prey = np.flatnonzero(cls == self.prey)
            heads = np.flatnonzero(cls == self.head) if self.head is not None else np.zeros(0, int)
            if len(heads) == 0 and self.pred is not None:
                heads = np.flatnonzero(cls == self.pred)
            sel = list(prey) + ([int(heads[np.argmax(cf[heads])])] if len(heads) else [])
            sel = np.asarray(sel, dtype=int)
            shapes = np.array([crop_shape(gray, xyxy[i]) for i in sel]).reshape(-1, 3)
            bx = xyxy[sel].reshape(-1, 4)
            out.append({"cls": np.r_[np.zeros(len(prey), int), np.ones(len(sel) - len(prey), int)],
                        "box": bx, "cx": (bx[:, 0] + bx[:, 2]) / 2, "cy": (bx[:, 1] + bx[:, 3]) / 2,
                        "conf": cf[sel], "angle": shapes[:, 0], "length": shapes[:, 1], "area": shapes[:, 2]})
        return out
