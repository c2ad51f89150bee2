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
   into faint fish where they can be (a pale individual, ``ppgail.video.detectors.pieces``);
   the rest may join a neighbour along its axis and are dropped otherwise.

Sizes (prey area, length and width, predator area and width) are calibrated from the
sampled frames unless given in the config.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ppgail.video.detectors.calibrate import (
    Calibration,
    fish_threshold,
    polarity_score,
    rough_length,
)
from ppgail.video.detectors.gmm import _axes, gmm_split, merge_fragments, shape_of
from ppgail.video.detectors.pieces import grow_faint
from ppgail.video.io import VideoError, probe, read_frames
from ppgail.video.roi import Roi, find_tank


class ThresholdError(ValueError):
    """Calibration of the threshold detector failed; the message says on what."""


MIN_TANK_BL = 25   # detector.roi=auto looks for the tank only if the frame spans this many fish


class ThresholdDetector:
    """Detect prey and the predator head in grey frames of one video (see module docstring)."""

    def __init__(self, background: np.ndarray, cal: Calibration, opts: dict):
        self.bg = background
        self.cal = cal
        self.o = opts
        self.roi, self.mask = None, None       # set by fit (detector.roi): the tank mask
        Wp = cal.prey_width
        self.min_area = float(opts.get("min_area_frac", 0.3)) * cal.prey_area
        self.kernel = None
        if cal.predator_area is not None:
            # wider than a prey's body, clearly narrower than the predator's
            pw = cal.predator_width or 3 * Wp
            size = int(round(min(float(opts.get("predator_kernel", 1.3)) * Wp, 0.6 * pw)))
            size = max(3, size | 1)
            self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (call between videos)."""
        self._pred_hist: list[np.ndarray] = []
        self._prev = np.zeros((0, 2))

    # ------------------------------------------------------------------ calibration
    @classmethod
    def fit(cls, video: str, opts: dict, progress: bool = False) -> ThresholdDetector:
        """Background model and sizes from frames sampled across ``video``."""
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
        det = cls(bg, cal, opts)
        det.roi, det.mask = roi, mask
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
        floor = float(o.get("piece_min_frac", 0.1)) * cal.prey_area if o.get("merge_fragments", True) else self.min_area
        pred_min = None
        if cal.predator_area is not None and self.kernel is not None:
            pred_min = max(float(o.get("predator_min_ratio", 4.0)) * cal.prey_area, 0.45 * cal.predator_area)
        pred_cands, blobs, pieces = [], [], []  # blobs, pieces: (bool crop mask, x, y)
        for c in contours:
            x, y, w, h = cv2.boundingRect(c)
            if w * h < floor:
                continue
            sub = np.zeros((h, w), np.uint8)
            cv2.drawContours(sub, [c], -1, 1, -1, offset=(-x, -y))
            sub &= mask[y:y + h, x:x + w]
            a = int(cv2.countNonZero(sub))
            if a < self.min_area:
                if a >= floor:      # too small to be a fish alone; maybe a piece of one (step 6)
                    pieces.append((sub, x, y))
                continue
            if pred_min is not None and a >= pred_min:
                found = self._split_predator(sub, x, y, d, blobs)
                if found is not None:
                    pred_cands.append(found)
                    continue
            blobs.append((sub, x, y))
        for sub, x, y in blobs:
            self._prey(out, sub, x, y, d[y:y + sub.shape[0], x:x + sub.shape[1]])
        if pieces:
            low = max(float(o.get("faint_fraction", 0.5)) * cal.threshold, 1.5 * (cal.shadow_level or 0.0))
            faint, pieces = grow_faint(d, mask, pieces, low, cal.prey_area, cal.prey_length, self.min_area,
                                       float(o.get("min_elongation", 1.3)))
            for c, ang, ln, a, box in faint:
                self._add(out, 0, c, ang, ln, a, 0.5, box)
        for sub, x, y in pieces:
            ys, xs = np.nonzero(sub)
            c, ang, ln, _ = shape_of(np.stack([xs + x, ys + y], 1).astype(float), d[y + ys, x + xs].astype(float))
            self._add(out, 0, c, ang, ln, float(sub.sum()), 0.5, (x + xs.min(), y + ys.min(), x + xs.max() + 1,
                                                                   y + ys.max() + 1), piece=True)
        if pred_cands:
            self._predator(out, pred_cands)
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

    def _split_predator(self, sub, x, y, d, blobs):
        """Open a large blob with a disc wider than a prey: the survivor is the predator's body;
        pieces outside it are prey, except thin pieces continuing the body axis (its tail)."""
        cal = self.cal
        body = cv2.morphologyEx(sub, cv2.MORPH_OPEN, self.kernel)
        nb, blab, bst, _ = cv2.connectedComponentsWithStats(body, connectivity=8)
        if nb <= 1:
            return None
        bj = 1 + int(np.argmax(bst[1:, cv2.CC_STAT_AREA]))
        if bst[bj, cv2.CC_STAT_AREA] < 0.3 * cal.predator_area:
            return None
        core = (blab == bj).astype(np.uint8)
        min_el = float(self.o.get("predator_min_elongation", 2.0))
        if min_el > 0:        # a fish body, not a lump (a shaded corner, a shifted wall edge)
            cy_, cx_ = np.nonzero(core)
            _, _, ln0, wd0 = shape_of(np.stack([cx_, cy_], 1).astype(float), np.ones(len(cx_)))
            if ln0 < min_el * wd0:
                return None
        full = cv2.dilate(core, self.kernel) & sub
        rest = sub & (1 - cv2.dilate(full, np.ones((3, 3), np.uint8)))
        nr, rlab, rst, rcen = cv2.connectedComponentsWithStats(rest, connectivity=8)
        tips = []   # (mask, along): axial pieces; at the head end a prey-sized one is a prey
        if nr > 1:
            ys, xs = np.nonzero(core)
            c, ang, ln, _ = shape_of(np.stack([xs, ys], 1).astype(float), np.ones(len(xs)))
            u = np.array([math.cos(ang), math.sin(ang)])
            half_w = 0.5 * (cal.predator_width or 3 * cal.prey_width)
            for rj in range(1, nr):
                area = rst[rj, cv2.CC_STAT_AREA]
                r = rcen[rj] - c
                along, across = float(r @ u), abs(float(r[0] * u[1] - r[1] * u[0]))
                if across <= half_w and abs(along) >= 0.35 * ln:   # the tail (or snout) tip
                    piece = (rlab == rj).astype(np.uint8)
                    full |= piece
                    tips.append((piece, along * u))
                elif area >= self.min_area:
                    blobs.append(((rlab == rj).astype(np.uint8), x, y))
        return (full.astype(bool), x, y, d[y:y + sub.shape[0], x:x + sub.shape[1]], tips)

    def _prey(self, out, sub, x, y, dcrop) -> None:
        cal, o = self.cal, self.o
        wimg = dcrop * sub
        m = cv2.moments(wimg)
        if m["m00"] <= 0:
            return
        a = int(cv2.countNonZero(sub))
        c = np.array([m["m10"] / m["m00"] + x, m["m01"] / m["m00"] + y])
        cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
        ang, ln, wd = _axes(cov)
        ratio = a / cal.prey_area
        k, init = 1, None
        if o.get("split", True):
            k = int(round(ratio)) if ratio >= float(o.get("split_ratio", 1.5)) else 1
            if ln > float(o.get("split_length", 1.6)) * cal.prey_length:
                k = max(k, int(round(ln / cal.prey_length)), 2)
            # temporal prior: fish that were separate in the previous frame and now overlap
            # in this blob are still several fish (a blob of >= prior_ratio prey areas)
            if len(self._prev) and ratio >= float(o.get("prior_ratio", 1.2)):
                h, w = sub.shape
                px, py = self._prev[:, 0] - x, self._prev[:, 1] - y
                near = (px >= -2) & (py >= -2) & (px < w + 2) & (py < h + 2)
                if near.sum() > k:
                    grown = cv2.dilate(sub, np.ones((5, 5), np.uint8))
                    ix = np.clip(np.round(px[near]).astype(int), 0, w - 1)
                    iy = np.clip(np.round(py[near]).astype(int), 0, h - 1)
                    inside = grown[iy, ix] > 0
                    n_prev = int(inside.sum())
                    cap = int(math.ceil(ratio + 0.5))
                    if n_prev > k and n_prev <= cap:
                        k = n_prev
                        init = self._prev[near][inside]
            k = min(k, int(o.get("max_split", 8)), max(1, a // 4))
        conf_single = float(min(1.0, m["m00"] / a / max(cal.contrast, 1.0) + 0.25))
        h, w = sub.shape
        if k <= 1:
            elong = ln / max(wd, 1e-6)
            if ratio < 1.5 and elong < float(o.get("min_elongation", 1.3)):
                return
            ys, xs = np.nonzero(sub)
            self._add(out, 0, c, ang, ln, a, conf_single, (x + xs.min(), y + ys.min(), x + xs.max() + 1, y + ys.max() + 1))
            return
        ys, xs = np.nonzero(sub)
        xy = np.stack([xs + x, ys + y], 1).astype(np.float64)
        wts = dcrop[ys, xs].astype(np.float64)
        mus, covs = gmm_split(xy, wts, k, cal.prey_length, init=init, width=cal.prey_width,
                              shape_prior=float(o.get("split_shape_prior", 0.0)))
        # assign pixels to components for per-fish boxes and areas
        dd = xy[:, None, :] - mus[None]
        inv = np.linalg.inv(covs)
        mah = np.einsum("nki,kij,nkj->nk", dd, inv, dd) + np.log(np.linalg.det(covs))[None]
        lab = np.argmin(mah, 1)
        for i in range(k):
            sel = lab == i
            if sel.sum() < 3:
                continue
            ang_i, ln_i, _ = _axes(covs[i])
            p = xy[sel]
            self._add(out, 0, mus[i], ang_i, ln_i, float(sel.sum()), 0.85 * conf_single,
                      (p[:, 0].min(), p[:, 1].min(), p[:, 0].max() + 1, p[:, 1].max() + 1))

    def _predator(self, out, cands) -> None:
        """The largest candidate is the predator; its head is the leading end of the body."""
        cal, o = self.cal, self.o
        full, x, y, dcrop, tips = max(cands, key=lambda c: c[0].sum())
        ys, xs = np.nonzero(full)
        xy = np.stack([xs + x, ys + y], 1).astype(np.float64)
        wts = dcrop[ys, xs].astype(np.float64)
        c, ang, ln, wd = shape_of(xy, wts)
        axis = np.array([math.cos(ang), math.sin(ang)])
        proj = (xy - c) @ axis
        self._drop_fragments(out, c, axis, proj.min(), proj.max())
        self._pred_hist.append(c)
        self._pred_hist = self._pred_hist[-6:]
        sign = 0.0
        if len(self._pred_hist) >= 3:
            v = self._pred_hist[-1] - self._pred_hist[0]
            if np.linalg.norm(v) / (len(self._pred_hist) - 1) > float(o.get("predator_min_speed", 0.5)):
                sign = float(np.sign(v @ axis))
        if sign == 0.0:  # too little motion yet: the head end is the darker one
            lo, hi = proj.min(), proj.max()
            span = hi - lo
            front = wts[proj > hi - 0.3 * span].mean()
            back = wts[proj < lo + 0.3 * span].mean()
            sign = 1.0 if front >= back else -1.0
        # a prey-sized piece cut off beyond the head end is a prey swimming just ahead of the
        # predator (the attack moment), not its snout: the predator's head is its wide end
        chased = [m for m, along in tips if sign * float(along @ axis) > 0
                  and m.sum() >= float(o.get("chased_min_area", 0.6)) * cal.prey_area]
        if chased and (full.sum() - sum(int(m.sum()) for m in chased)) >= 0.3 * (cal.predator_area or 0):
            for m in chased:
                full = full & ~m.astype(bool)
                self._prey(out, m, x, y, dcrop)
            ys, xs = np.nonzero(full)
            xy = np.stack([xs + x, ys + y], 1).astype(np.float64)
            wts = dcrop[ys, xs].astype(np.float64)
            c2, _, ln, _ = shape_of(xy, wts)
            proj = (xy - c2) @ axis
            self._pred_hist[-1] = c2
        proj = proj * sign
        span = proj.max() - proj.min()
        head = proj >= proj.max() - float(o.get("head_fraction", 0.3)) * span
        hxy = xy[head]
        x0, y0 = hxy.min(0)
        x1, y1 = hxy.max(0) + 1
        conf = float(min(1.0, full.sum() / cal.predator_area))
        out["cls"].append(1)
        out["box"].append([x0, y0, x1, y1])
        out["cx"].append((x0 + x1) / 2)
        out["cy"].append((y0 + y1) / 2)
        out["conf"].append(conf)
        out["angle"].append((ang + (0 if sign > 0 else math.pi)) % (2 * math.pi))
        out["length"].append(ln)
        out["area"].append(float(full.sum()))
        out["piece"].append(False)

    def _drop_fragments(self, out, c, axis, lo, hi) -> None:
        """Small 'prey' blobs continuing the predator's body axis beyond its ends are pieces of
        its faint tail or snout (thresholding cut them off), not fish."""
        cal = self.cal
        half_w = 0.5 * (cal.predator_width or 3 * cal.prey_width)
        keep = []
        for i, cls in enumerate(out["cls"]):
            if cls != 0 or out["area"][i] >= 0.8 * cal.prey_area:
                keep.append(i)
                continue
            r = np.array([out["cx"][i], out["cy"][i]]) - c
            along, across = float(r @ axis), abs(float(r[0] * axis[1] - r[1] * axis[0]))
            beyond = lo - cal.prey_length <= along <= lo or hi <= along <= hi + cal.prey_length
            if not (beyond and across <= half_w):
                keep.append(i)
        if len(keep) < len(out["cls"]):
            for k in out:
                out[k] = [out[k][i] for i in keep]

    @staticmethod
    def _add(out, cls, c, ang, ln, area, conf, box, piece=False) -> None:
        out["cls"].append(cls)
        out["box"].append(list(box))
        out["cx"].append(float(c[0]))
        out["cy"].append(float(c[1]))
        out["conf"].append(conf)
        out["angle"].append(ang)
        out["length"].append(ln)
        out["area"].append(area)
        out["piece"].append(piece)
