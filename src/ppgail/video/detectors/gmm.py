"""Blob geometry and the weighted Gaussian-mixture split of touching fish (threshold detector)."""

from __future__ import annotations

import math

import cv2
import numpy as np


def shape_of(xy: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Weighted centroid, body-axis angle (mod pi), length and width (4 sd along/across)."""
    sw = w.sum()
    c = (xy * w[:, None]).sum(0) / sw
    d = xy - c
    cov = (d * w[:, None]).T @ d / sw
    return c, *_axes(cov)


def _axes(cov: np.ndarray) -> tuple[float, float, float]:
    a, b, cc = cov[0, 0], cov[0, 1], cov[1, 1]
    tr, det = a + cc, a * cc - b * b
    disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
    l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 1e-6)
    angle = 0.5 * math.atan2(2 * b, a - cc)
    return angle % math.pi, 4.0 * math.sqrt(max(l1, 1e-6)) + 1.0, 4.0 * math.sqrt(l2) + 1.0


def gmm_split(xy: np.ndarray, w: np.ndarray, k: int, length: float, iters: int = 25,
              seed: int = 0, init: np.ndarray | None = None, width: float | None = None,
              shape_prior: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Weighted EM fit of ``k`` 2-D Gaussians; returns means [k, 2] and covariances [k, 2, 2].

    Starts: ``init`` (e.g. where the fish were in the previous frame), k-means on the pixels,
    and k points spread along the blob's major and along its minor axis; the fit with the
    highest weighted log-likelihood wins.

    ``shape_prior`` > 0 makes it a MAP fit with a fish-shaped prior on each covariance (an
    inverse-Wishart-like shrinkage towards ``R(θ_k) diag((L/4)², (W/4)²) R(θ_k)ᵀ`` at the
    component's own orientation θ_k, with ``shape_prior`` times the component's pixel weight
    as prior weight): two fish overlapping side by side then split across the blob into two
    thin fish instead of along it into two round halves.
    """
    n = len(xy)
    w = w / w.sum()
    c = (xy * w[:, None]).sum(0)
    d0 = xy - c
    cov0 = (d0 * w[:, None]).T @ d0
    evals, evecs = np.linalg.eigh(cov0)
    starts = [np.asarray(init, dtype=np.float64)] if init is not None and len(init) == k else []
    for axis in (evecs[:, 1], evecs[:, 0]):
        proj = d0 @ axis
        qs = np.quantile(proj, (np.arange(k) + 0.5) / k)
        starts.append(c + qs[:, None] * axis[None])
    if n >= k:
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.1)
        cv2.setRNGSeed(seed)
        _, _, centres = cv2.kmeans(xy.astype(np.float32), k, None, crit, 2, cv2.KMEANS_PP_CENTERS)
        starts.append(centres.astype(np.float64))
    best = (-np.inf, None, None)
    x, y = xy[:, 0], xy[:, 1]
    wd = max(float(width) if width else length / 4, 1.5)
    for mu in starts:
        mx, my = mu[:, 0].copy(), mu[:, 1].copy()
        sxx = np.full(k, (length / 4) ** 2)
        syy, sxy = sxx.copy(), np.zeros(k)
        logpi = np.full(k, -math.log(k))
        prev = -np.inf
        for _ in range(iters):
            # E step (closed-form 2x2 inverses; arrays [n, k])
            det = sxx * syy - sxy * sxy
            dx, dy = x[:, None] - mx[None], y[:, None] - my[None]
            m = (syy * dx * dx - 2 * sxy * dx * dy + sxx * dy * dy) / det
            logp = logpi - 0.5 * np.log(det) - 0.5 * m
            top = logp.max(1, keepdims=True)
            lse = top[:, 0] + np.log(np.exp(logp - top).sum(1))
            r = np.exp(logp - lse[:, None]) * w[:, None]
            ll = float((w * lse).sum())
            # M step (+0.3 px^2 regularisation keeps thin fish non-degenerate)
            nk = r.sum(0) + 1e-12
            mx, my = (r * x[:, None]).sum(0) / nk, (r * y[:, None]).sum(0) / nk
            dx, dy = x[:, None] - mx[None], y[:, None] - my[None]
            sxx = (r * dx * dx).sum(0) / nk + 0.3
            syy = (r * dy * dy).sum(0) / nk + 0.3
            sxy = (r * dx * dy).sum(0) / nk
            if shape_prior > 0:
                th = 0.5 * np.arctan2(2 * sxy, sxx - syy)          # each component's body axis
                c2, s2 = np.cos(th) ** 2, np.sin(th) ** 2
                la, lb = ((length - 1) / 4) ** 2, ((wd - 1) / 4) ** 2   # length = 4 sd + 1 (_axes)
                px, py, pxy = la * c2 + lb * s2, la * s2 + lb * c2, (la - lb) * np.cos(th) * np.sin(th)
                a = shape_prior / (1 + shape_prior)
                sxx, syy, sxy = (1 - a) * sxx + a * px, (1 - a) * syy + a * py, (1 - a) * sxy + a * pxy
            logpi = np.log(nk / nk.sum())
            if ll - prev < 1e-4:
                break
            prev = ll
        if ll > best[0]:
            cov = np.stack([np.stack([sxx, sxy], -1), np.stack([sxy, syy], -1)], -2)
            best = (ll, np.stack([mx, my], -1), cov)
    return best[1], best[2]


def merge_fragments(out: dict, prey_area: float, prey_length: float, max_frac: float = 0.75,
                    max_dist: float = 0.75, min_align: float = 0.8, halves_dist: float = 0.6,
                    prev: np.ndarray | None = None) -> int:
    """Join pairs of prey detections that are two pieces of one fish, in place. Both pieces
    are smaller than 1.2 prey areas and together at most 1.8 (a large individual), and the
    line between their centroids runs along both pieces' axes (``|cos| >= min_align``). Two
    kinds of pair qualify:

    * a small piece (under ``max_frac`` prey areas) within ``max_dist`` prey lengths of the
      other: a body cut by a lighter marking, a glint or a thin waist, or a pale individual
      whose body only just clears the threshold and falls apart into specks;
    * two pieces each under one prey area whose centroids are within ``halves_dist`` prey
      lengths: the two halves of one large or dark individual that the touching-fish split
      (area >= 1.5 prey areas) cut in two. The halves of one body lie about half a body
      length apart; two whole fish in line lie about a body length apart. Two fish lying on
      top of each other look the same in one frame, so halves are not joined where the
      previous frame had two prey (``prev``, their positions) within half a body length
      plus half the pair's spacing of the pair's midpoint: fish that were apart are still two.

    A piece shorter than half a prey length has no reliable axis of its own; the alignment is
    then checked on the other piece only (at least one must be longer). Closest pairs first.
    Returns how many pairs were joined."""
    idx = [i for i, c in enumerate(out["cls"]) if c == 0 and out["area"][i] < 1.2 * prey_area]
    if len(idx) < 2:
        return 0
    xy = np.array([[out["cx"][i], out["cy"][i]] for i in idx])
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    cand = []
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            if d[a, b] > max_dist * prey_length or d[a, b] < 1e-6:
                continue
            aa, ab = out["area"][idx[a]], out["area"][idx[b]]
            if aa + ab > 1.8 * prey_area:
                continue
            piece = min(aa, ab) < max_frac * prey_area
            halves = max(aa, ab) < prey_area and d[a, b] <= halves_dist * prey_length
            if halves and not piece and prev is not None and len(prev):
                mid = 0.5 * (xy[a] + xy[b])
                halves = int((np.hypot(*(prev - mid).T) <= 0.5 * (prey_length + d[a, b])).sum()) < 2
            if not (piece or halves):
                continue
            u = (xy[b] - xy[a]) / d[a, b]
            # a piece shorter than half a body has no reliable axis: only the other one's counts
            al = [abs(math.cos(out["angle"][idx[k]]) * u[0] + math.sin(out["angle"][idx[k]]) * u[1]) for k in (a, b)
                  if out["length"][idx[k]] >= 0.5 * prey_length]
            if al and min(al) >= min_align:
                cand.append((d[a, b], a, b))
    used, drop = set(), []
    for _, a, b in sorted(cand):
        if a in used or b in used:
            continue
        used |= {a, b}
        i, j = idx[a], idx[b]
        wi, wj = out["area"][i], out["area"][j]
        w = wi + wj
        out["cx"][i] = (out["cx"][i] * wi + out["cx"][j] * wj) / w
        out["cy"][i] = (out["cy"][i] * wi + out["cy"][j] * wj) / w
        bi, bj = out["box"][i], out["box"][j]
        out["box"][i] = [min(bi[0], bj[0]), min(bi[1], bj[1]), max(bi[2], bj[2]), max(bi[3], bj[3])]
        u = (xy[b] - xy[a]) / d[a, b]
        out["angle"][i] = math.atan2(u[1], u[0]) % math.pi
        out["length"][i] = float(d[a, b] + 0.5 * (out["length"][i] + out["length"][j]))
        out["area"][i] = w
        out["conf"][i] = max(out["conf"][i], out["conf"][j])
        drop.append(j)
    if drop:
        keep = [k for k in range(len(out["cls"])) if k not in set(drop)]
        for k in out:
            out[k] = [out[k][m] for m in keep]
    return len(drop)


__all__ = ["shape_of", "gmm_split", "_axes", "merge_fragments"]
