"""Prey blobs of the threshold detector: one fish, or touching fish split apart (step 5).

A prey blob whose area is ``k`` >= 2 times the median prey area (``split_ratio``), or that is
much longer than a prey (``split_length``), is split into ``k`` fish by the weighted Gaussian
mixture fit of ``ppgail.video.detectors.gmm``. Fish that were separate in the previous frame
and now lie in one blob of at least ``prior_ratio`` prey areas are still that many fish, and
the fit starts from where they were.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ppgail.video.detectors.calibrate import Calibration
from ppgail.video.detectors.gmm import _axes, gmm_split


def add_detection(out: dict, cls: int, c, ang: float, ln: float, area: float, conf: float, box,
                  piece: bool = False) -> None:
    """Append one detection to the column lists of ``out``."""
    out["cls"].append(cls)
    out["box"].append(list(box))
    out["cx"].append(float(c[0]))
    out["cy"].append(float(c[1]))
    out["conf"].append(conf)
    out["angle"].append(ang)
    out["length"].append(ln)
    out["area"].append(area)
    out["piece"].append(piece)


def add_prey(out: dict, sub: np.ndarray, x: int, y: int, dcrop: np.ndarray, cal: Calibration, o: dict,
             prev: np.ndarray) -> None:
    """One prey blob (crop mask ``sub`` at ``x, y`` of the ink ``dcrop``) into ``out``: one fish,
    or ``k`` touching fish split by ``gmm_split`` (step 5 of ``ppgail.video.detectors.threshold``);
    ``prev``: the prey centres of the previous frame (the temporal prior). A single-sized blob
    that is not elongated (``min_elongation``) is no fish and adds nothing."""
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
        if len(prev) and ratio >= float(o.get("prior_ratio", 1.2)):
            h, w = sub.shape
            px, py = prev[:, 0] - x, prev[:, 1] - y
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
                    init = prev[near][inside]
        k = min(k, int(o.get("max_split", 8)), max(1, a // 4))
    conf_single = float(min(1.0, m["m00"] / a / max(cal.contrast, 1.0) + 0.25))
    h, w = sub.shape
    if k <= 1:
        elong = ln / max(wd, 1e-6)
        if ratio < 1.5 and elong < float(o.get("min_elongation", 1.3)):
            return
        ys, xs = np.nonzero(sub)
        add_detection(out, 0, c, ang, ln, a, conf_single, (x + xs.min(), y + ys.min(), x + xs.max() + 1, y + ys.max() + 1))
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
        add_detection(out, 0, mus[i], ang_i, ln_i, float(sel.sum()), 0.85 * conf_single,
                  (p[:, 0].min(), p[:, 1].min(), p[:, 0].max() + 1, p[:, 1].max() + 1))


__all__ = ["add_detection", "add_prey"]
