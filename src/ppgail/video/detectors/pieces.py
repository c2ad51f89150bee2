"""Blobs too small to be a fish on their own (threshold detector, step 6): faint fish and pieces.

A pale individual, or a body cut by a lighter marking, clears the detector's threshold only in
a few pixels: specks below the noise floor ``min_area_frac``. Before this step they were
dropped, and the fish was lost (on the tuning looks in ``individual`` mode this, not extra
detections, was what kept the count below N: benchmarks/README.md).

:func:`grow_faint` grows each speck by **hysteresis**: the connected region of the ink above a
lower level (``faint_fraction`` x the threshold, kept above the shadows' level) around it. A
region of fish size (``min_area_frac`` .. 1.5 prey areas) and fish shape (``min_elongation``)
that touches no blob already above the threshold is one faint fish. The other specks are
returned as **pieces**: they may still be joined to a neighbour along its body axis
(``ppgail.video.detectors.gmm.merge_fragments``), and are dropped if they join nothing.
"""

from __future__ import annotations

import cv2
import numpy as np

from ppgail.video.detectors.gmm import shape_of


def grow_faint(d: np.ndarray, above: np.ndarray, specks: list, low: float, prey_area: float,
               prey_length: float, min_area: float, min_elongation: float) -> tuple[list, list]:
    """Faint fish grown from ``specks`` (``(mask, x, y)`` crops of blobs above the threshold
    but below ``min_area``) on the ink image ``d``; ``above`` is the whole frame's 0/1 mask
    above the threshold. Returns ``(fish, pieces)``: fish as ``(centroid, angle, length, area,
    box)``, pieces as the specks that did not grow into a fish."""
    H, W = d.shape
    pad = int(np.ceil(prey_length))
    fish, pieces, done = [], [], np.zeros((0, 2), int)
    for sub, x, y in specks:
        ys, xs = np.nonzero(sub)
        sx, sy = int(xs[0]) + x, int(ys[0]) + y
        if len(done) and ((done[:, 0] == sx) & (done[:, 1] == sy)).any():
            continue                                   # inside a faint fish grown already
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(W, x + sub.shape[1] + pad), min(H, y + sub.shape[0] + pad)
        win = (d[y0:y1, x0:x1] > low).astype(np.uint8)
        _, lab = cv2.connectedComponents(win, connectivity=8)
        region = lab == lab[sy - y0, sx - x0]
        rys, rxs = np.nonzero(region)
        a = len(rxs)
        touches_edge = rys.min() == 0 or rxs.min() == 0 or rys.max() == win.shape[0] - 1 or rxs.max() == win.shape[1] - 1
        # the region reaches a blob that is a fish by itself (above the threshold, >= min_area):
        # it is that fish's fringe, and the speck is a piece of it (for the joining)
        nb, blab, bst, _ = cv2.connectedComponentsWithStats(above[y0:y1, x0:x1].astype(np.uint8), connectivity=8)
        big = np.flatnonzero(bst[:, cv2.CC_STAT_AREA] >= min_area)
        foreign = bool(np.isin(blab[region], big[big > 0]).any())
        ok = not touches_edge and min_area <= a <= 1.5 * prey_area and not foreign
        if ok:
            xy = np.stack([rxs + x0, rys + y0], 1).astype(float)
            c, ang, ln, wd = shape_of(xy, d[rys + y0, rxs + x0].astype(float))
            ok = ln >= min_elongation * wd
        if not ok:
            pieces.append((sub, x, y))
            continue
        fish.append((c, ang, ln, float(a), (xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max() + 1, xy[:, 1].max() + 1)))
        done = np.concatenate([done, np.stack([rxs + x0, rys + y0], 1)])
    return fish, pieces


__all__ = ["grow_faint"]
