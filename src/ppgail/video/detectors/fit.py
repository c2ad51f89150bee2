"""Fitting the threshold detector to one video: background model, tank, polarity, threshold, sizes.

From ``n_background`` frames sampled across the video (steps 0-2 of
``ppgail.video.detectors.threshold``):

* the **background**: a per-pixel percentile (``background_percentile`` for dark fish, 100
  minus it for light ones) and the median;
* the **tank** (``detector.roi: auto``, ``ppgail.video.roi.find_tank`` on the median, with the
  frames' 25-75 % spread for walls that move), only when the frame spans ``MIN_TANK_BL`` fish;
* the **polarity** (``detector.polarity: auto``, ``calibrate.polarity_score``);
* the **threshold** (``auto``: ``calibrate.fish_threshold``, above the shadows);
* the **sizes**: prey area (median blob), length and width (single-sized blobs), predator area
  and width (the largest blob of a frame, when it is several prey areas), unless configured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ppgail.video.detectors.calibrate import (
    Calibration,
    fish_threshold,
    polarity_score,
    rough_length,
)
from ppgail.video.detectors.gmm import shape_of
from ppgail.video.io import VideoError, probe, read_frames
from ppgail.video.roi import Roi, find_tank


class ThresholdError(ValueError):
    """Calibration of the threshold detector failed; the message says on what."""


MIN_TANK_BL = 25   # detector.roi=auto looks for the tank only if the frame spans this many fish


@dataclass
class Fitted:
    """What :func:`fit_video` found: the background the frames are compared with, the
    calibration, and the tank (``roi``; ``mask``: the 0/1 image the difference is masked to,
    or None)."""

    background: np.ndarray
    cal: Calibration
    roi: Roi
    mask: np.ndarray | None


def fit_video(video: str, opts: dict) -> Fitted:
    """Background model and sizes from frames sampled across ``video`` (module docstring)."""
    info = probe(video)
    n_bg = int(opts.get("n_background", 40))
    idx = np.unique(np.linspace(0, info.n_frames - 1, min(n_bg, info.n_frames)).round().astype(int))
    frames = read_frames(video, idx, gray=True)
    stack = np.stack(list(frames.values()))
    if len(stack) < 3:
        raise VideoError(f"{video}: need >= 3 decodable frames for the background model, got {len(stack)}")
    pct = float(opts.get("background_percentile", 75))
    H, W = stack.shape[1:]
    n = len(stack)
    k_lo, k_mid = int(round((1 - pct / 100) * (n - 1))), (n - 1) // 2
    part = np.partition(stack, sorted({k_lo, k_mid}), axis=0)   # nearest-rank lower percentile, median
    med = part[k_mid]
    bg_hi = np.percentile(stack, pct, axis=0).astype(np.uint8) if pct != 50 else np.median(stack, 0).astype(np.uint8)
    bg_lo = part[k_lo] if pct != 50 else bg_hi
    del part
    if opts.get("roi") == "auto":   # moving walls: where the sampled frames spread widely
        guess = max(rough_length(stack, med) or 0.0, W / 70.0)   # small frames: the fish's own size
        if min(W, H) >= MIN_TANK_BL * guess:
            roi = find_tank(med, body_length=guess, spread=cv2.subtract(bg_hi, bg_lo))
        else:   # fish too large for the frame: walls and corners are no wider than a fish
            roi = Roi.from_cfg(None, W, H)
            roi.info = {"source": f"whole frame (auto needs >= {MIN_TANK_BL} fish lengths across, "
                                  f"got {min(W, H) / guess:.0f})"}
    else:
        roi = Roi.from_cfg(opts.get("roi"), W, H)
    mask = roi.mask() if roi.labels is not None else None   # auto / mask PNG: mask the difference
    sub = stack[:: max(1, len(stack) // 12)]
    dark = [cv2.subtract(bg_hi, f) for f in sub]     # fish darker than the floor
    light = [cv2.subtract(f, bg_lo) for f in sub]    # fish lighter than the floor
    if mask is not None:
        dark = [d * mask for d in dark]
        light = [d * mask for d in light]
    max_blob = 0.05 * H * W
    pol = str(opts.get("polarity", "auto"))
    # polarity scored against the median background: a fish covers a pixel in fewer than
    # half of the frames, while a low percentile would hold ghosts of passing dark fish
    nz = np.abs(stack[0].astype(np.int16) - med.astype(np.int16))
    floor_p = max(6 * (1.4826 * float(np.median(nz if mask is None else nz[mask > 0])) + 0.5), 8.0)
    scores = {}
    for name in ("dark", "light"):
        ds = [cv2.subtract(med, f) if name == "dark" else cv2.subtract(f, med) for f in sub]
        scores[name] = polarity_score([d * mask for d in ds] if mask is not None else ds, floor_p, max_blob)
    if pol == "auto":
        pol = "light" if scores["light"] > scores["dark"] else "dark"
    elif pol not in ("dark", "light"):
        raise ThresholdError(f"detector.polarity must be auto, dark or light, got {pol!r}")
    bg, diffs = (bg_hi, dark) if pol == "dark" else (bg_lo, light)
    d_all = np.concatenate([d.ravel() for d in diffs])
    nz = np.abs(stack[0].astype(np.int16) - bg.astype(np.int16))
    noise = 1.4826 * float(np.median(nz if mask is None else nz[mask > 0])) + 0.5
    thr = opts.get("threshold", "auto")
    shadow = {"shadow_level": None, "blobs_rejected_as_shadow": 0}
    if thr in (None, "auto"):
        # threshold_fraction x the typical fish peak (area-weighted median of the blob
        # peaks, so compression speckle and noise blobs do not count), above the shadows
        floor = max(6 * noise, 8.0)
        res = fish_threshold(diffs, floor, float(opts.get("threshold_fraction", 0.5)), max_blob)
        if res["threshold"] is None:
            raise ThresholdError(f"{video}: no blobs {'darker' if pol == 'dark' else 'lighter'} than the "
                                 f"background by > {floor:.0f} grey levels in the sampled frames: no fish "
                                 "to calibrate on (set detector.threshold and detector.prey_area by hand)")
        thr = res["threshold"]
        shadow = {k: res[k] for k in ("shadow_level", "blobs_rejected_as_shadow")}
    thr = float(thr)
    contrast = float(np.percentile(d_all[d_all > thr], 90)) if (d_all > thr).sum() > 10 else 2 * thr
    # blob statistics of the sampled frames
    areas, lengths, widths, big = [], [], [], []
    for d in diffs:
        m = (d > thr).astype(np.uint8)
        n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        a = st[1:, cv2.CC_STAT_AREA]
        if len(a) == 0:
            continue
        areas.extend(a.tolist())
        j = 1 + int(np.argmax(a))
        big.append((a[j - 1], lab, j, st[j]))
    if not areas:
        raise ThresholdError(f"{video}: no blobs above threshold {thr:.0f} in the sampled frames")
    areas = np.array(areas, float)
    areas = areas[areas >= 4]
    prey_area = float(opts.get("prey_area") or np.median(areas))
    # prey length/width from single-sized blobs of one sampled frame set
    for d in diffs[:4]:
        m = (d > thr).astype(np.uint8)
        n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        for j in range(1, n):
            a = st[j, cv2.CC_STAT_AREA]
            if 0.7 * prey_area <= a <= 1.3 * prey_area:
                x, y, w, h = st[j, :4]
                ys, xs = np.nonzero(lab[y:y + h, x:x + w] == j)
                _, _, ln, wd = shape_of(np.stack([xs, ys], 1).astype(float), np.ones(len(xs)))
                lengths.append(ln)
                widths.append(wd)
    prey_length = float(opts.get("prey_length") or (np.median(lengths) if lengths else 2 * math.sqrt(prey_area)))
    prey_width = float(np.median(widths)) if widths else prey_area / prey_length
    pred_ratio = float(opts.get("predator_min_ratio", 4.0))
    pa = opts.get("predator_area")
    pw = None
    cands = [b for b in big if b[0] >= pred_ratio * prey_area]
    if pa is None and len(cands) >= max(1, len(big) // 4):
        pa = float(np.median([c[0] for c in cands]))
    if pa is not None:
        ws = []
        for _a, lab, j, s in cands[:8]:
            x, y, w, h = s[:4]
            ys, xs = np.nonzero(lab[y:y + h, x:x + w] == j)
            ws.append(shape_of(np.stack([xs, ys], 1).astype(float), np.ones(len(xs)))[3])
        pw = float(np.median(ws)) if ws else 3 * prey_width
    cal = Calibration(threshold=thr, prey_area=prey_area, prey_length=prey_length, prey_width=prey_width,
                      predator_area=None if pa is None else float(pa), predator_width=pw, contrast=contrast,
                      polarity=pol, polarity_scores={k: round(v, 2) for k, v in scores.items()},
                      noise=noise, **shadow)
    return Fitted(bg, cal, roi, mask)


__all__ = ["Fitted", "MIN_TANK_BL", "ThresholdError", "fit_video"]
