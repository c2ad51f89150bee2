"""``detector=threshold``: background model + threshold + blob analysis (fast CPU default).

For top-down footage of fish on a tank floor (thesis §3.1), dark-on-light or light-on-dark:

0. **Tank and polarity** (``ppgail.video.detectors.calibrate``, ``ppgail.video.roi``):
   ``detector.roi: auto`` finds the arena and its compartments in the median background and
   masks the difference image to them; ``detector.polarity: auto`` decides whether fish are
   darker or lighter than the floor. Both are in the calibration report.
1. **Background**: per-pixel percentile over ``n_background`` frames sampled across the
   video (``background_percentile`` for dark fish, 100 minus it for light fish), so
   ``d = background - frame`` (dark) or ``frame - background`` (light), clipped at 0, is the
   fish "ink". Static tank walls, the partition and floor texture cancel.
2. **Threshold**: ``d > threshold`` (``auto``: ``threshold_fraction`` x the typical fish blob
   peak, kept above a group of weaker shadow blobs when the peaks form two groups).
3. **Blobs**: connected components; tiny ones (noise) are dropped, and single-fish-sized
   blobs that are not elongated (``min_elongation``) are rejected.
4. **Predator by size**: a blob much larger than a prey is opened with a disc wider than a
   prey's body but narrower than the predator's; what survives is the predator's body and
   the rest (prey touching it) goes back to the prey blobs. The predator is represented by its
   **head** (§3.2.1): the leading end along its body axis (the end it moves towards; while it
   has not moved enough yet, the darker end), a box around the front ``head_fraction`` of the body.
5. **Touching fish are split**: a prey blob whose area is ``k`` >= 2 times the median prey area
   (or that is much longer than a prey) is split into ``k`` fish by a weighted Gaussian mixture
   fit (EM on pixel coordinates weighted by ink, best of previous-frame / k-means / major- and
   minor-axis starts) - each fish is an elongated Gaussian, MAP-shrunk towards a prey's
   length x width at its own orientation (``split_shape_prior``), so side-by-side,
   end-to-end and crossing pairs all separate.

6. **Pieces of one fish are joined** (``merge_fragments``): two small detections along each
   other's axis within 0.75 prey lengths (a body cut by a lighter marking) are one prey, and
   so are two halves under one prey area each within 0.6 prey lengths along the body (a large
   individual that step 5 split in two). Specks below the noise floor are grown by hysteresis
   into faint fish where they can be (a pale individual, ``ppgail.video.detectors.pieces``),
   down to a single pixel above the threshold; those of at least ``piece_min_frac`` prey areas
   that grow no fish may join a neighbour along its axis, and the rest are dropped.

Sizes (prey area, length and width, predator area and width) are calibrated from the
sampled frames unless given in the config.

Where each step lives: 0-2 and the sizes in ``fit`` (with ``calibrate``), 4 in ``predator``,
5 in ``prey`` (with ``gmm``), 6 in ``gmm.merge_fragments`` and ``pieces``; this module runs
them on each frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from ppgail.video.detectors.calibrate import Calibration
from ppgail.video.detectors.fit import MIN_TANK_BL, ThresholdError, fit_video
from ppgail.video.detectors.gmm import _axes, gmm_split, merge_fragments, shape_of
from ppgail.video.detectors.pieces import grow_faint
from ppgail.video.detectors.predator import add_predator, predator_kernel, split_predator
from ppgail.video.detectors.prey import add_detection, add_prey


class ThresholdDetector:
    """Detect prey and the predator head in grey frames of one video (see module docstring)."""

    def __init__(self, background: np.ndarray, cal: Calibration, opts: dict):
        self.bg = background
        self.cal = cal
        self.o = opts
        self.roi, self.mask = None, None       # set by fit (detector.roi): the tank mask
        self.min_area = float(opts.get("min_area_frac", 0.3)) * cal.prey_area
        self.kernel = predator_kernel(cal, opts)
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (call between videos)."""
        self._pred_hist: list[np.ndarray] = []
        self._prev = np.zeros((0, 2))

    @classmethod
    def fit(cls, video: str, opts: dict, progress: bool = False) -> ThresholdDetector:
        """Background model and sizes from frames sampled across ``video`` (``fit.fit_video``)."""
        f = fit_video(video, opts)
        det = cls(f.background, f.cal, opts)
        det.roi, det.mask = f.roi, f.mask
        return det

    # ------------------------------------------------------------------ per frame
    def detect(self, gray: np.ndarray) -> dict[str, np.ndarray]:
        """Detections of one grey frame as arrays (see ``ppgail.video.detections``)."""
        cal, o = self.cal, self.o
        d = cv2.subtract(self.bg, gray) if self.cal.polarity == "dark" else cv2.subtract(gray, self.bg)
        if self.mask is not None:
            d *= self.mask
        _, mask = cv2.threshold(d, cal.threshold, 1, cv2.THRESH_BINARY)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        out = {k: [] for k in ("cls", "box", "cx", "cy", "conf", "angle", "length", "area", "piece")}
        grow = bool(o.get("merge_fragments", True))
        floor = float(o.get("piece_min_frac", 0.1)) * cal.prey_area if grow else self.min_area
        pred_min = None
        if cal.predator_area is not None and self.kernel is not None:
            pred_min = max(float(o.get("predator_min_ratio", 4.0)) * cal.prey_area, 0.45 * cal.predator_area)
        pred_cands, blobs, pieces, seeds = [], [], [], []  # (bool crop mask, x, y)
        for c in contours:
            x, y, w, h = cv2.boundingRect(c)
            if not grow and w * h < floor:
                continue
            sub = np.zeros((h, w), np.uint8)
            cv2.drawContours(sub, [c], -1, 1, -1, offset=(-x, -y))
            sub &= mask[y:y + h, x:x + w]
            a = int(cv2.countNonZero(sub))
            if a < self.min_area:
                if a >= floor:      # too small to be a fish alone; maybe a piece of one (step 6)
                    pieces.append((sub, x, y))
                elif a > 0 and grow:   # below a piece: only a seed a faint fish may grow from
                    seeds.append((sub, x, y))
                continue
            if pred_min is not None and a >= pred_min:
                found = split_predator(sub, x, y, d, blobs, cal, o, self.kernel, self.min_area)
                if found is not None:
                    pred_cands.append(found)
                    continue
            blobs.append((sub, x, y))
        for sub, x, y in blobs:
            add_prey(out, sub, x, y, d[y:y + sub.shape[0], x:x + sub.shape[1]], cal, o, self._prev)
        if pieces or seeds:
            low = max(float(o.get("faint_fraction", 0.5)) * cal.threshold, 1.5 * (cal.shadow_level or 0.0))
            faint, rest = grow_faint(d, mask, pieces + seeds, low, cal.prey_area, cal.prey_length, self.min_area,
                                     float(o.get("min_elongation", 1.3)))
            for c, ang, ln, a, box in faint:
                add_detection(out, 0, c, ang, ln, a, 0.5, box)
            pieces = [p for p in rest if int(p[0].sum()) >= floor]   # a seed that grew nothing is noise
        for sub, x, y in pieces:
            ys, xs = np.nonzero(sub)
            c, ang, ln, _ = shape_of(np.stack([xs + x, ys + y], 1).astype(float), d[y + ys, x + xs].astype(float))
            add_detection(out, 0, c, ang, ln, float(sub.sum()), 0.5, (x + xs.min(), y + ys.min(), x + xs.max() + 1,
                                                                   y + ys.max() + 1), piece=True)
        if pred_cands:
            add_predator(out, pred_cands, cal, o, self._pred_hist, self._prev)
        if o.get("merge_fragments", True):
            merge_fragments(out, cal.prey_area, cal.prey_length, prev=self._prev)
        lone = [i for i, (pc, a) in enumerate(zip(out.pop("piece"), out["area"], strict=True)) if pc and a < self.min_area]
        if lone:            # pieces that joined nothing (or only each other, still too small): noise
            keep = np.setdiff1d(np.arange(len(out["cls"])), lone)
            for k in out:
                out[k] = [out[k][i] for i in keep]
        self._prev = np.stack([np.asarray(out["cx"]), np.asarray(out["cy"])], 1).reshape(-1, 2)[
            np.asarray(out["cls"], dtype=int) == 0]
        return {k: np.asarray(v, dtype=np.float64 if k != "cls" else np.int64).reshape((-1, 4) if k == "box" else (-1,))
                for k, v in out.items()}


__all__ = ["MIN_TANK_BL", "ThresholdDetector", "ThresholdError", "_axes", "gmm_split", "shape_of"]
