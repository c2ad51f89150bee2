"""Calibration decisions of the threshold detector: fish polarity, shadow rejection, tank mask.

* **Polarity** (``detector.polarity: auto``): fish are either darker than the tank floor
  (dark-on-light, the thesis' look) or lighter (light-on-dark). Both differences from the
  background are scored over the sampled frames: the summed peak contrast, above the noise
  floor, of the compact blobs each one contains. Fish are sharp and high-contrast; a shadow
  of a light fish (it lies on the other side of the background) and glare are soft and weak,
  so the polarity of the fish scores higher. The report gives both scores.
* **Shadows**: a fish's shadow has the fish's polarity on a light floor but is blurred and
  weaker. The blob peaks of the sampled frames then fall in two groups (a 1-D two-class
  split of the log peaks, Otsu's criterion); when the groups are clearly apart, the fish are
  the high group, the threshold stays above the shadows' typical peak and the report says
  how many shadow blobs it rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Calibration:
    """What the threshold detector calibrated and decided on the sampled frames (reported)."""

    threshold: float
    prey_area: float
    prey_length: float
    prey_width: float
    predator_area: float | None
    predator_width: float | None
    contrast: float
    polarity: str = "dark"                 # dark-on-light or light-on-dark fish (decided, or set)
    polarity_scores: dict | None = None    # summed blob contrast of each polarity
    noise: float | None = None             # robust sd of the frame - background, grey levels
    shadow_level: float | None = None      # typical peak of the blobs rejected as shadows
    blobs_rejected_as_shadow: int = 0      # of the sampled frames' blobs

    def to_dict(self) -> dict:
        return {k: (v if isinstance(v, (str, dict, int)) or v is None else float(v)) for k, v in self.__dict__.items()}


def blob_peaks(diffs: list[np.ndarray], floor: float, max_area: float) -> tuple[np.ndarray, np.ndarray]:
    """Peak difference and area of each blob above ``floor`` (>= 4 px, <= ``max_area``)."""
    peaks, sizes = [], []
    for d in diffs:
        n, lab = cv2.connectedComponents((d > floor).astype(np.uint8), connectivity=4)
        if n > 1:
            on = lab > 0
            li, dv = lab[on], d[on]
            size = np.bincount(li, minlength=n)[1:].astype(float)
            mx = np.zeros(n, dv.dtype)
            np.maximum.at(mx, li, dv)
            mx = mx[1:].astype(float)
            ok = (size >= 4) & (size <= max_area)
            peaks.extend(mx[ok].tolist())
            sizes.extend(size[ok].tolist())
    return np.asarray(peaks, float), np.asarray(sizes, float)


def polarity_score(diffs: list[np.ndarray], floor: float, max_area: float) -> float:
    """Summed (peak - floor) of the compact blobs, per sampled frame (see module docstring)."""
    p, _ = blob_peaks(diffs, floor, max_area)
    return float((p - floor).sum() / max(len(diffs), 1))


def two_groups(peaks: np.ndarray, min_ratio: float = 1.6, min_share: float = 0.1,
               few: int = 8, far_ratio: float = 4.0) -> float | None:
    """The split value between a low (shadow/noise) and a high (fish) group of blob peaks, or
    ``None`` when the peaks do not form two clearly separate groups (Otsu on log peaks): each
    group must hold ``min_share`` of the blobs with medians ``min_ratio`` apart, or, when one
    group is smaller (a few fish among many noise specks), at least ``few`` blobs with medians
    ``far_ratio`` apart (tuning look 1001 at 8 prey: 125 fish blobs, 7.5 %, 12.7x apart)."""
    if len(peaks) < 8:
        return None
    lp = np.sort(np.log(np.maximum(peaks, 1e-3)))
    n = len(lp)
    c = np.cumsum(lp)
    k = np.arange(1, n)
    m0, m1 = c[:-1] / k, (c[-1] - c[:-1]) / (n - k)
    between = k * (n - k) * (m1 - m0) ** 2
    i = int(np.argmax(between))
    lo, hi = lp[: i + 1], lp[i + 1:]
    small, ratio = min(len(lo), len(hi)), float(np.exp(np.median(hi) - np.median(lo)))
    if not ((small >= min_share * n and ratio >= min_ratio) or (small >= few and ratio >= far_ratio)):
        return None
    return float(np.exp(0.5 * (lo[-1] + hi[0])))


def fish_threshold(diffs: list[np.ndarray], floor: float, fraction: float, max_area: float) -> dict:
    """Automatic threshold: ``fraction`` x the typical fish peak (area-weighted median of the
    fish blobs' peaks), kept above the shadows' peaks when a shadow group exists."""
    peaks, sizes = blob_peaks(diffs, floor, max_area)
    if len(peaks) < 3:
        return {"threshold": None, "n_blobs": int(len(peaks))}
    split = two_groups(peaks)
    fish = peaks >= split if split is not None else np.ones(len(peaks), bool)
    order = np.argsort(peaks[fish])
    cum = np.cumsum(sizes[fish][order])
    typical = float(peaks[fish][order][np.searchsorted(cum, cum[-1] / 2)])
    thr = max(floor, fraction * typical)
    shadow_level = None
    if split is not None:
        low = peaks[~fish]
        shadow_level = float(np.median(low))
        thr = max(thr, min(1.1 * float(np.quantile(low, 0.9)), 0.8 * typical))
    return {"threshold": float(thr), "typical_peak": typical, "shadow_level": shadow_level,
            "n_blobs": int(len(peaks)), "blobs_rejected_as_shadow": int((~fish).sum()) if split is not None else 0}


def rough_length(stack: np.ndarray, med: np.ndarray) -> float | None:
    """A first guess of the fish length in px (for the tank finder, before calibration): the
    median longer side of the boxes of blobs differing from the median background by > 6
    noise levels (either polarity) in 4 sampled frames; ``None`` when there are too few."""
    noise = 1.4826 * float(np.median(cv2.absdiff(stack[0], med))) + 0.5
    lens = []
    for f in stack[:: max(1, len(stack) // 4)][:4]:
        n, _, st, _ = cv2.connectedComponentsWithStats((cv2.absdiff(f, med) > max(6 * noise, 10)).astype(np.uint8), 8)
        ok = st[1:, cv2.CC_STAT_AREA] >= 6
        lens.extend(np.maximum(st[1:, 2], st[1:, 3])[ok].tolist())
    return float(np.median(lens)) if len(lens) >= 3 else None
