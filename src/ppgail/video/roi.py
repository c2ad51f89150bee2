"""Arena region of interest: detections outside the tank are dropped (thesis §3.2.1).

Config (``detector.roi``): ``null`` (whole frame), a rectangle ``[x0, y0, x1, y1]`` or a
polygon ``[[x, y], ...]`` (>= 3 vertices), in pixels (every vertex inside the frame);
``auto`` (the tank floor and its compartments found in the video's background image,
:func:`find_tank`), or the path of a mask PNG (0 outside, 255 the arena, 1-254 compartments;
written once from one frame by ``python -m ppgail.video.roi VIDEO --out roi.png``).

A :class:`Roi` may carry a label mask: label 1 is the arena (the open tank floor), labels
2, 3, ... are compartments (e.g. the predator's corner compartment behind a transparent
barrier). ``region(x, y)`` gives the label at points; the detectors keep prey only in the
arena and the predator in the arena or a compartment.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np


class RoiError(ValueError):
    """A region of interest that cannot be used; the message names the problem."""


class Roi:
    """A polygon in pixel coordinates; ``contains(x, y)`` is vectorised."""

    def __init__(self, vertices: np.ndarray, width: int, height: int, labels: np.ndarray | None = None,
                 info: dict | None = None):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.width, self.height = int(width), int(height)
        self.labels = labels            # uint8 [H, W]: 0 outside, 1 arena, 2.. compartments
        self.info = dict(info or {"source": "config"})

    @classmethod
    def from_cfg(cls, spec, width: int, height: int, where: str = "detector.roi",
                 background: np.ndarray | None = None, body_length: float | None = None) -> Roi:
        """Parse and validate ``spec`` against a ``width`` x ``height`` frame (``auto`` needs the
        video's ``background`` image)."""
        if isinstance(spec, str) and spec == "auto":
            if background is None:
                raise RoiError(f"{where}=auto needs a background image of the video")
            return find_tank(background, body_length=body_length)
        if isinstance(spec, (str, Path)):
            return read_mask(spec, width, height, where)
        if spec is None:
            return cls(np.array([[0, 0], [width, 0], [width, height], [0, height]]), width, height)
        try:
            raw = [list(p) if isinstance(p, Sequence) and not isinstance(p, str) else p
                   for p in list(spec)]
        except TypeError as e:
            raise RoiError(f"{where}: expected [x0, y0, x1, y1] or [[x, y], ...], got {spec!r}") from e
        if len(raw) == 4 and all(np.isscalar(v) for v in raw):
            x0, y0, x1, y1 = (float(v) for v in raw)
            if not (x1 > x0 and y1 > y0):
                raise RoiError(f"{where}: rectangle [x0, y0, x1, y1] needs x1 > x0 and y1 > y0, "
                               f"got {[x0, y0, x1, y1]}")
            verts = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        else:
            try:
                verts = np.array(raw, dtype=np.float64)
            except (TypeError, ValueError) as e:
                raise RoiError(f"{where}: polygon must be [[x, y], ...], got {spec!r}") from e
            if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 3:
                raise RoiError(f"{where}: polygon needs >= 3 [x, y] vertices, got {spec!r}")
        if not np.isfinite(verts).all():
            raise RoiError(f"{where}: vertices must be finite numbers, got {spec!r}")
        out = (verts[:, 0] < 0) | (verts[:, 0] > width) | (verts[:, 1] < 0) | (verts[:, 1] > height)
        if out.any():
            v = verts[out][0].tolist()
            raise RoiError(f"{where}: vertex {v} lies outside the {width}x{height} frame; the region "
                           f"of interest must be inside the frame (0 <= x <= {width}, 0 <= y <= {height})")
        area = 0.5 * abs(np.dot(verts[:, 0], np.roll(verts[:, 1], -1))
                         - np.dot(verts[:, 1], np.roll(verts[:, 0], -1)))
        if area < 1.0:
            raise RoiError(f"{where}: the region of interest has no area: {spec!r}")
        return cls(verts, width, height)

    def region(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Label at points: 0 outside, 1 the arena, 2.. compartments (polygon ROIs: 0/1)."""
        if self.labels is None:
            return self.contains(x, y).astype(np.int64)
        xi = np.clip(np.round(np.asarray(x, dtype=np.float64)).astype(np.int64), 0, self.width - 1)
        yi = np.clip(np.round(np.asarray(y, dtype=np.float64)).astype(np.int64), 0, self.height - 1)
        return self.labels[yi, xi].astype(np.int64)

    def mask(self, margin: float = 0.0) -> np.ndarray:
        """uint8 [H, W] 1 inside the arena or a compartment, each region shrunk by ``margin`` px."""
        if self.labels is None:
            m = np.zeros((self.height, self.width), np.uint8)
            cv2.fillPoly(m, [np.round(self.vertices).astype(np.int32)], 1)
            regions = [m]
        else:
            regions = [(self.labels == k).astype(np.uint8) for k in np.unique(self.labels) if k > 0]
        out = np.zeros((self.height, self.width), np.uint8)
        r = int(round(margin))
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)) if r > 0 else None
        for m in regions:
            out |= cv2.erode(m, ker) if ker is not None else m
        return out

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Even-odd point-in-polygon test for arrays of points (boundary counts as inside);
        with a label mask, whether the points lie in the arena or a compartment."""
        if self.labels is not None:
            return self.region(x, y) > 0
        x = np.asarray(x, dtype=np.float64)[..., None]
        y = np.asarray(y, dtype=np.float64)[..., None]
        xa, ya = self.vertices[:, 0], self.vertices[:, 1]
        xb, yb = np.roll(xa, -1), np.roll(ya, -1)
        straddle = (ya > y) != (yb > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside = (straddle & (x < xc)).sum(-1) % 2 == 1
        x0, y0 = self.vertices.min(0)
        x1, y1 = self.vertices.max(0)
        if len(self.vertices) == 4 and self.is_rectangle:
            return ((x[..., 0] >= x0) & (x[..., 0] <= x1) & (y[..., 0] >= y0) & (y[..., 0] <= y1))
        return inside

    @property
    def is_rectangle(self) -> bool:
        v = self.vertices
        return len(v) == 4 and len(np.unique(v[:, 0])) == 2 and len(np.unique(v[:, 1])) == 2

    def to_list(self) -> list[list[float]]:
        return self.vertices.tolist()

    def report(self) -> dict:
        """What the ROI is, for the calibration report: source, arena polygon, compartments."""
        out = {"source": self.info.get("source", "config"), "arena": [[round(v, 1) for v in p] for p in self.to_list()]}
        for k in ("compartments", "joined_to_arena", "arena_area_fraction", "edge_threshold"):
            if k in self.info:
                out[k] = self.info[k]
        return out

    def draw(self, bgr: np.ndarray, thickness: int = 2) -> np.ndarray:
        """Draw the arena (green) and compartments (orange) outlines onto a BGR image (in place)."""
        cv2.polylines(bgr, [np.round(self.vertices).astype(np.int32)], True, (60, 200, 60), thickness)
        for c in self.info.get("compartments", []):
            cv2.polylines(bgr, [np.round(np.array(c["polygon"])).astype(np.int32)], True, (0, 140, 255), thickness)
        return bgr


# ----------------------------------------------------------------------------- automatic tank
def _polygon(region: np.ndarray, eps_frac: float = 0.004) -> np.ndarray:
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    c = max(contours, key=cv2.contourArea)
    poly = cv2.approxPolyDP(c, eps_frac * cv2.arcLength(c, True), True)[:, 0, :].astype(np.float64)
    return poly if len(poly) >= 3 else c[:, 0, :].astype(np.float64)


def _across(lab: np.ndarray, j: int, arena_j: int, to_arena: np.ndarray, box, reach: float):
    """The strips of component ``j`` and of the arena facing each other across the structure
    between them: each one's pixels within the gap plus ``reach`` px of the other
    (``to_arena``: every pixel's distance to the arena; ``box``: ``j``'s x, y, w, h)."""
    mine = lab == j
    gap = float(to_arena[mine].min())
    near = mine & (to_arena <= gap + reach)
    pad = int(np.ceil(gap + reach)) + 1
    x, y, w, h = (int(v) for v in box)
    y0, x0 = max(0, y - pad), max(0, x - pad)
    sub = lab[y0: y + h + pad, x0: x + w + pad]
    to_j = cv2.distanceTransform((sub != j).astype(np.uint8), cv2.DIST_L2, 3)
    theirs = np.zeros_like(mine)
    theirs[y0: y + h + pad, x0: x + w + pad] = (sub == arena_j) & (to_j <= gap + reach)
    return near, theirs


def find_tank(background: np.ndarray, body_length: float | None = None, min_compartment: float = 0.002,
              edge_k: float = 8.0, same_floor: float = 0.06, spread: np.ndarray | None = None,
              spread_min: float = 25.0, wall_reach: float = 2.0) -> Roi:
    """The tank floor and its compartments in a grey background image (fish removed).

    Walls, barriers and partitions are sharp structures, bright (lit walls, a barrier's edge)
    or dark (a drawn partition); the floor is smooth, with slow gradients and vignetting.
    A pixel is *structure* where the image departs from its local mean (box of ~2 body
    lengths) by more than ``edge_k`` robust noise levels (MAD) of that departure. The
    floor regions are the connected components of the rest (structure dilated by half a
    body length): the **arena** is the largest one; a **compartment** is another one of at
    least ``min_compartment`` of the arena's area that does not touch the frame border
    (beyond-the-wall strips do) and lies near the arena's bounding box. Each region is the
    convex hull of its component grown back to the edge itself (the dilation plus the box's
    half width), shrunk by 0.15 body lengths (compartments: half a body length), so a wall
    or barrier edge is never inside (static structure inside a region, a
    line on the floor, cancels in the background difference). ``spread`` (optional: the
    per-pixel spread of the sampled frames, e.g. 75th minus 25th percentile) marks walls
    and barriers that move between frames (camera shake, several recordings): near the
    structure and within ``wall_reach`` body lengths of a region's edge, pixels spreading by
    more than ``spread_min`` grey levels stay outside too. Further in, such structure is the
    ghost of a fish that stayed in place for many of the sampled frames (a slow predator),
    not a wall: it stays inside, or the fish that swim over it later would be masked out.
    A compartment whose floor is
    as bright as the arena's just across the structure between them (within
    ``same_floor``; the medians of the two strips within one body length beyond the gap, so
    that vignetting and a gradient cancel: a line drawn on the floor, not a barrier one looks
    through) is joined to the arena
    (``joined_to_arena`` in the report).
    """
    g = np.asarray(background)
    if g.ndim == 3:
        g = cv2.cvtColor(g, cv2.COLOR_BGR2GRAY)
    H, W = g.shape
    L = float(body_length) if body_length else max(8.0, W / 70.0)
    f = cv2.GaussianBlur(g.astype(np.float32), (0, 0), max(1.0, 0.08 * L))
    k = int(round(L)) | 1
    dev = np.abs(f - cv2.blur(f, (k, k)))
    mad = float(np.median(dev)) + 1e-3
    thr = max(edge_k * 1.4826 * mad, 3.0)
    raw = (dev > thr).astype(np.uint8)
    r = max(1, int(round(0.5 * L)))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    free = (1 - cv2.dilate(raw, disc)).astype(np.uint8)
    n, lab, st, _ = cv2.connectedComponentsWithStats(free, connectivity=4)
    if n <= 1:
        raise RoiError("detector.roi=auto: the background image is all structure; no tank floor found "
                       "(set detector.roi to a rectangle, polygon or mask PNG)")
    areas = st[1:, cv2.CC_STAT_AREA]
    arena_j = 1 + int(np.argmax(areas))
    # a region grown back over the dilation (to the structure's edge), as its convex hull,
    # shrunk by 0.15 body lengths: static structure inside cancels in the background
    # difference, the edges of walls and barriers stay outside
    rq = max(1, int(round(0.15 * L)))
    rb = r + k // 2          # the dilation plus the box's half width: back to the edge itself
    back = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rb + 1, 2 * rb + 1))
    shrink = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rq + 1, 2 * rq + 1))

    def region(j, grow=back, inset=shrink):
        m = cv2.dilate((lab == j).astype(np.uint8), grow)
        hull = cv2.convexHull(cv2.findNonZero(m))
        out = np.zeros_like(m)
        cv2.fillPoly(out, [hull], 1)
        return cv2.erode(out, inset), hull[:, 0, :].astype(np.float64)

    grow2 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * (rb + r) + 1, 2 * (rb + r) + 1))
    labels = np.zeros((H, W), np.uint8)
    arena, arena_poly = region(arena_j)
    labels[arena > 0] = 1
    ax, ay, aw, ah = st[arena_j, :4]
    to_arena = cv2.distanceTransform((lab != arena_j).astype(np.uint8), cv2.DIST_L2, 3)
    comps, merged = [], []
    for j in np.argsort(-areas) + 1:
        small = st[j, cv2.CC_STAT_AREA] < min_compartment * st[arena_j, cv2.CC_STAT_AREA]
        if j == arena_j or st[j, cv2.CC_STAT_AREA] < 4:
            continue
        x, y, w, h = st[j, :4]
        if x == 0 or y == 0 or x + w >= W or y + h >= H:
            continue                                    # beyond the walls (touches the frame border)
        # near the arena's box; both boxes end at the dilated structure, a few px either way
        if x < ax - r or y < ay - r or x + w > ax + 1.25 * aw or y + h > ay + 1.25 * ah:
            continue
        if small and st[j, cv2.CC_STAT_AREA] < L * L:
            continue                 # no fish fits in it (a sliver along a wall's edge)
        # its floor against the arena's just across the line or barrier between them, so that
        # vignetting and a gradient cancel (a corner can be 10-15 % darker than the arena's
        # median on such looks)
        mine, theirs = _across(lab, j, arena_j, to_arena, (x, y, w, h), L)
        if not (mine.any() and theirs.any()):   # no arena within reach: the whole regions
            mine, theirs = lab == j, lab == arena_j
        level, ref = float(np.median(g[mine])), float(np.median(g[theirs]))
        same = abs(level - ref) < same_floor * ref
        if small and not same:
            continue                 # too small for a compartment (a small one of the same floor:
        m, poly = region(j, grow2, disc)   # a corner cut off by a line, at a small frame size)
        m &= (labels == 0)
        if len(comps) >= 253 or not m.any():
            continue
        if same:
            # the same floor behind a mere line (a drawn partition): part of the arena
            labels[m > 0] = 1
            merged.append(poly.round(1).tolist())
            continue
        labels[m > 0] = 2 + len(comps)
        comps.append({"label": 2 + len(comps), "polygon": poly.round(1).tolist(),
                      "area_fraction": round(float(m.sum()) / (H * W), 4)})
    if merged:   # the arena is the convex hull of itself and the joined corners (the line cancels)
        hull = cv2.convexHull(cv2.findNonZero((labels == 1).astype(np.uint8)))
        full = np.zeros((H, W), np.uint8)
        cv2.fillPoly(full, [hull], 1)
        labels[(full > 0) & (labels == 0)] = 1     # both parts are inset already: the hull is too
        arena_poly = hull[:, 0, :].astype(np.float64)
        arena = (labels == 1).astype(np.uint8)
    if spread is not None:
        # the structure itself (walls, not fish passing beside them), and only near the regions'
        # edge: a fish that lingered in the open floor (a slow predator, a still clump) is
        # structure in the median background too, and spreads as much as a moving wall, but
        # cutting it out would hide every fish that swims there later
        inside = np.pad((labels > 0).astype(np.uint8), 1)       # the frame's border is an edge too
        wall = cv2.distanceTransform(inside, cv2.DIST_L2, 3)[1:-1, 1:-1] <= wall_reach * L
        moving = ((np.asarray(spread) > spread_min) & (raw > 0) & wall).astype(np.uint8)
        labels[cv2.dilate(moving, disc) > 0] = 0
        arena = (labels == 1).astype(np.uint8)
    info = {"source": "auto", "compartments": comps, "joined_to_arena": merged, "arena_area_fraction": round(float(arena.sum()) / (H * W), 4),
            "edge_threshold": round(thr, 2)}
    return Roi(arena_poly, W, H, labels=labels, info=info)


# ----------------------------------------------------------------------------- mask files
def write_mask(roi: Roi, path: str | Path) -> Path:
    """A mask PNG of ``roi``: 255 the arena, 128, 127, ... its compartments, 0 outside."""
    lab = roi.labels if roi.labels is not None else roi.mask()
    img = np.zeros(lab.shape, np.uint8)
    img[lab == 1] = 255
    for k in np.unique(lab):
        if k >= 2:
            img[lab == k] = 130 - int(k)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise RoiError(f"{path}: cannot write the mask PNG")
    return path


def read_mask(path: str | Path, width: int, height: int, where: str = "detector.roi") -> Roi:
    """A :class:`Roi` from a mask PNG (255 arena, 1-254 compartments, 0 outside)."""
    p = Path(path)
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) if p.exists() else None
    if img is None:
        raise RoiError(f"{where}={path}: not a readable mask image (expected a PNG, 255 = arena, 0 = outside)")
    if img.shape != (height, width):
        raise RoiError(f"{where}={path}: mask is {img.shape[1]}x{img.shape[0]}, the video is {width}x{height}")
    labels = np.zeros(img.shape, np.uint8)
    labels[img == 255] = 1
    comps = []
    for v in sorted(set(np.unique(img).tolist()) - {0, 255}, reverse=True):
        m = (img == v).astype(np.uint8)
        labels[m > 0] = 2 + len(comps)
        comps.append({"label": 2 + len(comps), "polygon": _polygon(m).round(1).tolist(),
                      "area_fraction": round(float(m.sum()) / m.size, 4)})
    if not (labels == 1).any():
        raise RoiError(f"{where}={path}: the mask has no arena pixels (value 255)")
    return Roi(_polygon((labels == 1).astype(np.uint8)), width, height, labels=labels,
               info={"source": f"mask:{p.name}", "compartments": comps})


def background_of(video: str | Path, n: int = 40, percentile: float = 50.0) -> np.ndarray:
    """Per-pixel percentile of ``n`` grey frames sampled across ``video`` (fish removed)."""
    from ppgail.video.io import VideoError, probe, read_frames

    info = probe(video)
    idx = np.unique(np.linspace(0, info.n_frames - 1, min(n, info.n_frames)).round().astype(int))
    frames = list(read_frames(video, idx, gray=True).values())
    if not frames:
        raise VideoError(f"{video}: no decodable frame for the background image")
    return np.percentile(np.stack(frames), percentile, axis=0).astype(np.uint8)


def main(argv: list[str] | None = None) -> None:
    """``python -m ppgail.video.roi VIDEO --out roi.png [--overlay roi_drawn.png]``: find the
    tank once (from the background of sampled frames, or ``--frame N`` alone), write the mask
    PNG to pass as ``detector.roi=roi.png``; edit the PNG by hand if the automatic one is off."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("video")
    ap.add_argument("--out", required=True, help="mask PNG to write")
    ap.add_argument("--frame", type=int, default=None, help="use this one frame instead of a background")
    ap.add_argument("--overlay", default=None, help="also write the frame with the ROI drawn")
    ap.add_argument("--body-length", type=float, default=None, help="fish length in px (default W/70)")
    a = ap.parse_args(argv)
    if a.frame is not None:
        from ppgail.video.io import read_frames

        got = read_frames(a.video, [a.frame], gray=True)
        if not got:
            raise RoiError(f"{a.video}: frame {a.frame} cannot be decoded")
        bg = next(iter(got.values()))
    else:
        bg = background_of(a.video)
    roi = find_tank(bg, body_length=a.body_length)
    write_mask(roi, a.out)
    if a.overlay:
        cv2.imwrite(a.overlay, roi.draw(cv2.cvtColor(bg, cv2.COLOR_GRAY2BGR), max(2, bg.shape[1] // 500)))
    print(json.dumps(roi.report()["compartments"] and roi.report() or roi.report(), indent=1)[:2000])
    print(f"mask: {a.out}  (detector.roi={a.out})")


if __name__ == "__main__":
    main()
