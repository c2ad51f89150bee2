"""The predator of the threshold detector (step 4): found by size, represented by its head.

A blob much larger than a prey is opened with a disc wider than a prey's body but narrower
than the predator's (:func:`predator_kernel`); what survives is the predator's body, the rest
(prey touching it) goes back to the prey blobs (:func:`split_predator`). The predator is its
**head** (thesis §3.2.1): the leading end along its body axis (the end it moves towards; while
it has not moved enough yet, the darker end), a box around the front ``head_fraction`` of the
body (:func:`add_predator`). Small "prey" continuing its axis beyond its ends are pieces of its
faint tail or snout (:func:`drop_axial_fragments`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ppgail.video.detectors.calibrate import Calibration
from ppgail.video.detectors.gmm import shape_of
from ppgail.video.detectors.prey import add_prey


def predator_kernel(cal: Calibration, o: dict) -> np.ndarray | None:
    """The disc that opens a large blob: wider than a prey's body, clearly narrower than the
    predator's (None when no predator was calibrated)."""
    if cal.predator_area is None:
        return None
    pw = cal.predator_width or 3 * cal.prey_width
    size = int(round(min(float(o.get("predator_kernel", 1.3)) * cal.prey_width, 0.6 * pw)))
    size = max(3, size | 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def split_predator(sub: np.ndarray, x: int, y: int, d: np.ndarray, blobs: list, cal: Calibration, o: dict,
                   kernel: np.ndarray, min_area: float):
    """Open a large blob with a disc wider than a prey: the survivor is the predator's body;
    pieces outside it are prey (appended to ``blobs``), except thin pieces continuing the body
    axis (its tail). Returns the candidate ``(body mask, x, y, ink crop, tips)``, or None when
    the blob is no predator (no body survives, too small, or not elongated)."""
    body = cv2.morphologyEx(sub, cv2.MORPH_OPEN, kernel)
    nb, blab, bst, _ = cv2.connectedComponentsWithStats(body, connectivity=8)
    if nb <= 1:
        return None
    bj = 1 + int(np.argmax(bst[1:, cv2.CC_STAT_AREA]))
    if bst[bj, cv2.CC_STAT_AREA] < 0.3 * cal.predator_area:
        return None
    core = (blab == bj).astype(np.uint8)
    min_el = float(o.get("predator_min_elongation", 2.0))
    if min_el > 0:        # a fish body, not a lump (a shaded corner, a shifted wall edge)
        cy_, cx_ = np.nonzero(core)
        _, _, ln0, wd0 = shape_of(np.stack([cx_, cy_], 1).astype(float), np.ones(len(cx_)))
        if ln0 < min_el * wd0:
            return None
    full = cv2.dilate(core, kernel) & sub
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
            elif area >= min_area:
                blobs.append(((rlab == rj).astype(np.uint8), x, y))
    return (full.astype(bool), x, y, d[y:y + sub.shape[0], x:x + sub.shape[1]], tips)


def add_predator(out: dict, cands: list, cal: Calibration, o: dict, hist: list, prev: np.ndarray) -> None:
    """The largest candidate is the predator; its head is the leading end of the body. ``hist``:
    the predator's recent centres (updated in place, the last 6); ``prev``: the previous
    frame's prey centres (for a prey cut off ahead of the head)."""
    full, x, y, dcrop, tips = max(cands, key=lambda c: c[0].sum())
    ys, xs = np.nonzero(full)
    xy = np.stack([xs + x, ys + y], 1).astype(np.float64)
    wts = dcrop[ys, xs].astype(np.float64)
    c, ang, ln, wd = shape_of(xy, wts)
    axis = np.array([math.cos(ang), math.sin(ang)])
    proj = (xy - c) @ axis
    drop_axial_fragments(out, c, axis, proj.min(), proj.max(), cal)
    hist.append(c)
    del hist[:-6]
    sign = 0.0
    if len(hist) >= 3:
        v = hist[-1] - hist[0]
        if np.linalg.norm(v) / (len(hist) - 1) > float(o.get("predator_min_speed", 0.5)):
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
            add_prey(out, m, x, y, dcrop, cal, o, prev)
        ys, xs = np.nonzero(full)
        xy = np.stack([xs + x, ys + y], 1).astype(np.float64)
        wts = dcrop[ys, xs].astype(np.float64)
        c2, _, ln, _ = shape_of(xy, wts)
        proj = (xy - c2) @ axis
        hist[-1] = c2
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


def drop_axial_fragments(out: dict, c: np.ndarray, axis: np.ndarray, lo: float, hi: float,
                         cal: Calibration) -> None:
    """Small 'prey' blobs continuing the predator's body axis beyond its ends are pieces of
    its faint tail or snout (thresholding cut them off), not fish."""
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


__all__ = ["add_predator", "drop_axial_fragments", "predator_kernel", "split_predator"]
