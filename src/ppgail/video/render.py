"""Synthetic aquarium videos: render any tracks table as a top-down mp4 (thesis §3.1, fig. 1).

The look follows the real recordings: a featureless light tank with gentle vignetting and
sensor noise, tank walls and a partitioned corner outside the arena, small elongated dark prey
oriented along their heading, one much larger predator with a darker, distinguishable head,
soft shadows, motion blur and drifting surface glare (stronger in the predator's wake).

Alongside the video the renderer writes

* the ground truth as a tracks table in pixels (``units="px"``, ``dt=1``): prey at their body
  centroid, the predator at the centre of its head box (the thesis represents the predator by
  its head, §3.2.1), and
* YOLO-format labels (classes 0 prey, 1 predator, 2 predator_head) for a sample of frames,
  as ``images/{train,val}``, ``labels/{train,val}`` and a ``data.yaml`` (the layout a Label
  Studio "YOLO" export and ultralytics expect).

Fish are drawn as polygons from one template per role, rotated and translated for all fish of
a frame at once (numpy), and filled with sub-pixel, anti-aliased ``cv2.fillPoly`` calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from tqdm import tqdm

from ppgail.data.schema import atomic_path, make_recording_meta, write_tracks

CLASS_NAMES = ("prey", "predator", "predator_head")
_SHIFT = 3  # sub-pixel bits of cv2.fillPoly


class RenderError(ValueError):
    """Bad input to the renderer (tracks table, sizes); the message names the field."""


@dataclass
class Style:
    """Look of the rendered tank. Sizes are fractions of the frame width (resolution-free)."""

    width: int = 1080
    height: int = 1080
    fps: float = 30.0
    margin: float = 0.04            # tank wall band between the arena and the frame edge
    prey_length: float = 0.015      # thesis: ~30 px in 2048^2 frames -> 16 px at 1080^2
    prey_aspect: float = 0.24       # body width / length
    predator_length: float = 0.075
    predator_aspect: float = 0.14
    head_fraction: float = 0.3      # front part of the predator labelled predator_head
    background: float = 228.0       # grey level of the tank floor
    vignette: float = 0.12          # relative darkening at the frame corners
    noise_std: float = 2.5          # grey levels
    prey_darkness: float = 0.62     # fraction of the light a prey body absorbs
    predator_darkness: float = 0.58
    head_darkness: float = 0.75
    shadow: bool = True
    shadow_strength: float = 0.22
    shadow_offset: tuple[float, float] = (0.35, 0.45)   # in prey lengths (x, y)
    shadow_blur: float = 0.25                            # Gaussian sigma in prey lengths
    motion_blur: bool = True
    blur_samples: int = 3
    exposure: float = 0.6           # fraction of a frame's displacement smeared
    glare: bool = True
    glare_spots: int = 4
    glare_strength: float = 18.0    # grey levels added at a spot's centre
    walls: bool = True
    wall_clearance: float = 0.5     # fish centres stay this many prey lengths inside the walls
    seed: int = 0

    @classmethod
    def from_cfg(cls, node: Any, **over) -> Style:
        d = dict(node or {})
        d.update(over)
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(d) - known)
        if unknown:
            raise RenderError(f"video.render: unknown option(s) {unknown}; known: {sorted(known)}")
        if "shadow_offset" in d:
            d["shadow_offset"] = tuple(d["shadow_offset"])
        s = cls(**d)
        if s.width < 32 or s.height < 32:
            raise RenderError(f"video.render: width/height must be >= 32 px, got {s.width}x{s.height}")
        if not (0 < s.prey_length < 0.5 and 0 < s.predator_length < 0.5):
            raise RenderError("video.render: prey_length/predator_length are fractions of the "
                              f"frame width in (0, 0.5), got {s.prey_length}, {s.predator_length}")
        if s.fps <= 0:
            raise RenderError(f"video.render.fps must be > 0, got {s.fps}")
        return s

    @property
    def prey_length_px(self) -> float:
        return self.prey_length * self.width

    @property
    def predator_length_px(self) -> float:
        return self.predator_length * self.width

    @property
    def arena_px(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the arena (inside the tank walls) in pixels."""
        m = self.margin * min(self.width, self.height)
        return (m, m, self.width - m, self.height - m)

    @property
    def swim_px(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) that the simulated arena maps onto: the tank interior inset by
        ``wall_clearance`` prey lengths, so a fish at the simulation's boundary touches the
        wall instead of lying half over it (a body cannot enter the wall)."""
        c = self.wall_clearance * self.prey_length_px
        x0, y0, x1, y1 = self.arena_px
        return (x0 + c, y0 + c, x1 - c, y1 - c)


# ----------------------------------------------------------------------------- scene
@dataclass
class Scene:
    """Positions in pixels of every agent in every frame of one recording."""

    recording: str
    pos: np.ndarray          # [T, A, 2] float
    heading: np.ndarray      # [T, A] rad, direction of motion
    present: np.ndarray      # [T, A] bool
    is_predator: np.ndarray  # [A] bool
    track_ids: np.ndarray    # [A] int
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.pos.shape[0]


def _headings(pos: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Heading of motion per frame: backward difference (the kinematics convention), the
    forward difference at frame 0, the previous heading while an agent stands still."""
    vel = np.zeros_like(pos)
    vel[1:] = pos[1:] - pos[:-1]
    vel[0] = vel[1] if len(pos) > 1 else 0.0
    speed = np.linalg.norm(vel, axis=-1)
    h = np.arctan2(vel[..., 1], vel[..., 0])
    still = (speed < 1e-6) | ~present
    for t in range(1, len(h)):  # carry forward over still frames (rare; loop over time only)
        if still[t].any():
            h[t] = np.where(still[t], h[t - 1], h[t])
    return h


def scene_from_tracks(
    df: pd.DataFrame,
    meta: dict,
    style: Style,
    recording: str | None = None,
    frames_per_step: int = 1,
    max_frames: int | None = None,
    start: int = 0,
) -> Scene:
    """Scale one recording of a tracks table into the arena of ``style`` (pixels).

    Arena units map linearly onto the pixel arena inside the tank walls (recording metadata
    ``width``/``height``), inset by ``style.wall_clearance`` prey lengths (``Style.swim_px``).
    ``frames_per_step`` > 1 renders each simulation step as that many video frames (cubic
    Catmull-Rom interpolation of the positions), so a coarse simulation step becomes realistic
    per-frame motion; ``start``/``max_frames`` cut a stretch.
    """
    recs = list(pd.unique(df["recording"]))
    if not recs:
        raise RenderError("tracks table is empty: nothing to render")
    recording = recording if recording is not None else recs[0]
    if recording not in recs:
        raise RenderError(f"recording {recording!r} not in the tracks table (have {recs[:5]})")
    rmeta = meta.get("recordings", {}).get(recording)
    if rmeta is None:
        raise RenderError(f"recording {recording!r} has no metadata (width/height) in the tracks file")
    d = df[df["recording"] == recording]
    ids = np.sort(d["track_id"].unique())
    f0, f1 = int(d["frame"].min()), int(d["frame"].max())
    T = f1 - f0 + 1
    col = {t: i for i, t in enumerate(ids)}
    pos = np.full((T, len(ids), 2), np.nan)
    ti = d["frame"].to_numpy() - f0
    ai = np.array([col[t] for t in d["track_id"].to_numpy()])
    pos[ti, ai, 0] = d["x"].to_numpy()
    pos[ti, ai, 1] = d["y"].to_numpy()
    roles = d.groupby("track_id", observed=True)["role"].first().reindex(ids).astype(str).to_numpy()
    is_pred = roles == "predator"
    if is_pred.sum() > 1:
        raise RenderError(f"recording {recording!r} has {is_pred.sum()} predator tracks; at most 1 is rendered")
    x0, y0, x1, y1 = style.swim_px
    sx = (x1 - x0) / float(rmeta["width"])
    sy = (y1 - y0) / float(rmeta["height"])
    pos = np.stack([x0 + pos[..., 0] * sx, y0 + pos[..., 1] * sy], -1)
    present = np.isfinite(pos).all(-1)
    if frames_per_step > 1:
        pos, present = _upsample(pos, present, int(frames_per_step))
    pos = np.where(present[..., None], pos, np.nan)
    pos[..., 0] = np.clip(pos[..., 0], x0, x1)
    pos[..., 1] = np.clip(pos[..., 1], y0, y1)
    pos, present = pos[start:], present[start:]
    if max_frames is not None:
        pos, present = pos[:max_frames], present[:max_frames]
    if len(pos) < 2:
        raise RenderError(f"recording {recording!r}: fewer than 2 frames to render")
    return Scene(recording=str(recording), pos=pos, heading=_headings(np.nan_to_num(pos), present),
                 present=present, is_predator=is_pred, track_ids=ids,
                 meta={"source": rmeta.get("source", "unknown"), "scale_px_per_unit": sx,
                       "frames_per_step": int(frames_per_step)})


def _upsample(pos: np.ndarray, present: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Catmull-Rom interpolation of [T, A, 2] positions to (T-1)*k+1 frames."""
    T = pos.shape[0]
    p = np.nan_to_num(pos)
    pm1 = np.concatenate([p[:1], p[:-1]])
    pp2 = np.concatenate([p[2:], p[-1:], p[-1:]])[: T]
    s = np.arange(k) / k
    s2, s3 = s * s, s * s * s
    # Catmull-Rom basis for segments [t, t+1]
    b = np.stack([-0.5 * s3 + s2 - 0.5 * s, 1.5 * s3 - 2.5 * s2 + 1,
                  -1.5 * s3 + 2 * s2 + 0.5 * s, 0.5 * s3 - 0.5 * s2], 0)  # [4, k]
    P = np.stack([pm1[:-1], p[:-1], p[1:], pp2[:-1]], 0)  # [4, T-1, A, 2]
    seg = np.einsum("ck,ctad->tkad", b, P).reshape((T - 1) * k, *p.shape[1:])
    out = np.concatenate([seg, p[-1:]])
    pres = present[:-1] & present[1:]
    pres = np.repeat(pres, k, axis=0)
    pres = np.concatenate([pres, present[-1:]])
    return out, pres


def frames_per_step_for(step_px: float, style: Style, prey_speed_bl: float) -> int:
    """Video frames per simulation step so prey move ``prey_speed_bl`` body lengths a frame
    (thesis: ~10 px/frame at 2160^2 with ~32 px prey, i.e. ~0.3 body lengths per frame)."""
    if prey_speed_bl <= 0:
        raise RenderError(f"video.prey_speed_bl must be > 0, got {prey_speed_bl}")
    return max(1, int(round(step_px / (prey_speed_bl * style.prey_length_px))))


# ----------------------------------------------------------------------------- shapes
def _outline(n: int = 24, head_round: float = 0.35, tail_fin: float = 0.14) -> np.ndarray:
    """Unit fish outline [2n, 2]: x along the body (head at +0.5), y lateral (half-width 0.5)."""
    s = np.linspace(0.0, 1.0, n)  # tail tip -> head tip
    c = 1.0 - head_round
    body = np.where(s > c, np.sqrt(np.clip(1 - ((s - c) / head_round) ** 2, 0, 1)),
                    (np.clip(s, 0, c) / c) ** 0.8)
    fin = np.where(s < tail_fin, 0.6 * (1 - s / tail_fin), 0.0)
    half = 0.5 * np.maximum(body, fin)
    x = s - 0.5
    pts = np.concatenate([np.stack([x, half], 1), np.stack([x[::-1], -half[::-1]], 1)])
    return pts


def _template(length: float, aspect: float) -> np.ndarray:
    """Outline scaled to pixels and shifted so its area centroid is at the origin."""
    pts = _outline() * np.array([length, length * aspect])
    x, y = pts[:, 0], pts[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    cx = ((x + np.roll(x, -1)) * cross).sum() / (6 * area)
    return pts - np.array([cx, 0.0])


def _place(template: np.ndarray, pos: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Rotate and translate a template for all fish at once: [A, K, 2]."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    tx, ty = template[None, :, 0], template[None, :, 1]
    return np.stack([pos[:, None, 0] + c * tx - s * ty, pos[:, None, 1] + s * tx + c * ty], -1)


def _fill(mask: np.ndarray, polys: np.ndarray, value: int) -> None:
    if len(polys):
        pts = np.round(polys * (1 << _SHIFT)).astype(np.int32)
        cv2.fillPoly(mask, list(pts[:, :, None, :]), int(value), lineType=cv2.LINE_AA, shift=_SHIFT)


def _boxes(polys: np.ndarray, w: int, h: int) -> np.ndarray:
    """Axis-aligned boxes [A, 4] (x0, y0, x1, y1) of polygons, clipped to the frame."""
    b = np.concatenate([polys.min(1), polys.max(1)], -1)
    return np.clip(b, 0, [w, h, w, h])


# ----------------------------------------------------------------------------- renderer
class AquariumRenderer:
    """Draws frames of one tank; static layers (background, noise bank) are built once."""

    def __init__(self, style: Style):
        self.s = style
        self.rng = np.random.default_rng(style.seed)
        W, H = style.width, style.height
        L = style.prey_length_px
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        bg = style.background * (1 - style.vignette * r2)
        # static texture of the floor (low-frequency unevenness)
        tex = cv2.GaussianBlur(self.rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), max(2.0, 2 * L))
        bg = bg + 2.0 * tex / (tex.std() + 1e-6)
        if style.walls:
            x0, y0, x1, y1 = style.arena_px
            wall = (xx < x0) | (xx > x1) | (yy < y0) | (yy > y1)
            bg = np.where(wall, bg * 0.78, bg)
            t = max(1, int(round(0.15 * L)))
            cv2.rectangle(bg, (int(x0), int(y0)), (int(x1), int(y1)), float(style.background * 0.55), t)
            # the partitioned corner (the predator's start compartment, §3.1)
            c = int(0.18 * (x1 - x0))
            cv2.line(bg, (int(x0), int(y0 + c)), (int(x0 + c), int(y0)), float(style.background * 0.7), t)
        self.bg = bg.astype(np.float32)
        self.noise = [self.rng.normal(0, style.noise_std, (H, W)).astype(np.float32) for _ in range(4)]
        self.prey_tpl = _template(L, style.prey_aspect)
        Lp = style.predator_length_px
        self.pred_tpl = _template(Lp, style.predator_aspect)
        # head region: outline points in the front head_fraction of the body
        front = self.pred_tpl[:, 0] >= self.pred_tpl[:, 0].max() - style.head_fraction * Lp
        self.head_tpl = self.pred_tpl[front]
        self.ink = np.zeros((H, W), np.uint8)
        self.acc = np.zeros((H, W), np.float32)
        n = style.glare_spots if style.glare else 0
        self.glare_xy = self.rng.uniform(0.15, 0.85, (n, 2)) * [W, H]
        self.glare_v = self.rng.normal(0, 0.0008, (n, 2)) * [W, H]
        self.glare_r = self.rng.uniform(3, 7, n) * L
        self.glare_phase = self.rng.uniform(0, 2 * np.pi, n)

    # -- geometry shared by drawing and labels
    def polygons(self, pos: np.ndarray, heading: np.ndarray, present: np.ndarray,
                 is_pred: np.ndarray) -> dict[str, np.ndarray]:
        prey = present & ~is_pred
        pred = present & is_pred
        return {
            "prey": _place(self.prey_tpl, pos[prey], heading[prey]),
            "predator": _place(self.pred_tpl, pos[pred], heading[pred]),
            "predator_head": _place(self.head_tpl, pos[pred], heading[pred]),
            "prey_idx": np.flatnonzero(prey),
            "pred_idx": np.flatnonzero(pred),
        }

    def frame(self, t: int, pos: np.ndarray, heading: np.ndarray, present: np.ndarray,
              is_pred: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """One grey frame (uint8 [H, W])."""
        s = self.s
        n = s.blur_samples if s.motion_blur else 1
        self.acc.fill(0)
        for k in range(n):
            f = (k / (n - 1) - 0.5) * s.exposure if n > 1 else 0.0  # centred on the frame time
            p = pos - vel * f
            self.ink.fill(0)
            polys = self.polygons(p, heading, present, is_pred)
            _fill(self.ink, polys["prey"], 255 * s.prey_darkness)
            _fill(self.ink, polys["predator"], 255 * s.predator_darkness)
            _fill(self.ink, polys["predator_head"], 255 * s.head_darkness)
            self.acc += self.ink
        ink = self.acc * (1.0 / (255.0 * n))
        img = self.bg.copy()
        if s.shadow:
            L = s.prey_length_px
            small = cv2.resize(ink, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
            small = cv2.GaussianBlur(small, (0, 0), max(0.5, 0.5 * s.shadow_blur * L))
            sh = cv2.resize(small, (s.width, s.height), interpolation=cv2.INTER_LINEAR)
            dx, dy = (int(round(o * L)) for o in s.shadow_offset)
            sh = np.roll(sh, (dy, dx), axis=(0, 1))
            img *= 1.0 - s.shadow_strength * np.minimum(sh * 2.0, 1.0)
        img *= 1.0 - ink
        if s.glare and len(self.glare_xy):
            self._glare(img, t, pos, present, is_pred, vel)
        img += self.noise[t % len(self.noise)] if t % 2 == 0 else self.noise[t % len(self.noise)][::-1]
        return np.clip(img, 0, 255).astype(np.uint8)

    def _glare(self, img, t, pos, present, is_pred, vel) -> None:
        s = self.s
        H, W = img.shape
        xy = self.glare_xy + self.glare_v * t
        xy = np.abs(np.mod(xy, 2 * np.array([W, H])) - np.array([W, H]))  # bounce off edges
        amp = s.glare_strength * (0.6 + 0.4 * np.sin(0.05 * t + self.glare_phase))
        spots = [(xy[i], self.glare_r[i], amp[i]) for i in range(len(xy))]
        pred = np.flatnonzero(present & is_pred)
        for j in pred:  # waves in the predator's wake, stronger when it moves fast
            sp = float(np.linalg.norm(vel[j]))
            if sp > 0:
                back = pos[j] - vel[j] / sp * 0.6 * s.predator_length_px
                spots.append((back, 0.35 * s.predator_length_px, min(1.0, sp / (0.3 * s.prey_length_px)) * s.glare_strength))
        for (cx, cy), r, a in spots:
            x0, x1 = int(max(0, cx - 2.5 * r)), int(min(W, cx + 2.5 * r))
            y0, y1 = int(max(0, cy - 2.5 * r)), int(min(H, cy + 2.5 * r))
            if x1 <= x0 or y1 <= y0:
                continue
            gx = np.exp(-0.5 * ((np.arange(x0, x1) - cx) / r) ** 2).astype(np.float32)
            gy = np.exp(-0.5 * ((np.arange(y0, y1) - cy) / (0.6 * r)) ** 2).astype(np.float32)
            img[y0:y1, x0:x1] += a * gy[:, None] * gx[None, :]

    @staticmethod
    def to_bgr(gray: np.ndarray) -> np.ndarray:
        """Three-channel frame for the (colour) mp4 container."""
        return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


# ----------------------------------------------------------------------------- labels
def yolo_lines(polys: dict[str, np.ndarray], w: int, h: int) -> list[str]:
    """YOLO label lines ``class cx cy w h`` (normalised) of one frame."""
    lines = []
    for cls, key in enumerate(CLASS_NAMES):
        if len(polys[key]) == 0:
            continue
        b = _boxes(polys[key], w, h)
        for x0, y0, x1, y1 in b:
            if x1 - x0 < 1 or y1 - y0 < 1:
                continue
            lines.append(f"{cls} {(x0 + x1) / 2 / w:.6f} {(y0 + y1) / 2 / h:.6f} "
                         f"{(x1 - x0) / w:.6f} {(y1 - y0) / h:.6f}")
    return lines


def write_data_yaml(root: Path) -> Path:
    """The ultralytics dataset file of a YOLO-format folder (images/ + labels/)."""
    text = (f"path: {root.resolve().as_posix()}\ntrain: images/train\nval: images/val\n"
            "names:\n" + "".join(f"  {i}: {n}\n" for i, n in enumerate(CLASS_NAMES)))
    p = root / "data.yaml"
    with atomic_path(p) as tmp:
        tmp.write_text(text)
    return p


def label_frames(n_frames: int, n_labels: int, seed: int) -> np.ndarray:
    """A sorted random sample of frame indices to label (thesis: 100 random frames)."""
    n = min(int(n_labels), n_frames)
    return np.sort(np.random.default_rng(seed).choice(n_frames, size=n, replace=False))


# ----------------------------------------------------------------------------- driver
def ground_truth(scene: Scene, renderer: AquariumRenderer) -> pd.DataFrame:
    """The ground-truth tracks table in pixels: prey centroids, predator head-box centres."""
    T, A = scene.present.shape
    x = scene.pos[..., 0].copy()
    y = scene.pos[..., 1].copy()
    if scene.is_predator.any():
        j = int(np.flatnonzero(scene.is_predator)[0])
        ok = scene.present[:, j]
        head = _place(renderer.head_tpl, np.nan_to_num(scene.pos[:, j]), scene.heading[:, j])
        b = np.concatenate([head.min(1), head.max(1)], -1)
        x[ok, j] = (b[ok, 0] + b[ok, 2]) / 2
        y[ok, j] = (b[ok, 1] + b[ok, 3]) / 2
    t, a = np.nonzero(scene.present)
    return pd.DataFrame({
        "recording": scene.recording, "frame": t.astype(np.int64),
        "track_id": scene.track_ids[a].astype(np.int64),
        "role": np.where(scene.is_predator[a], "predator", "prey"),
        "x": x[t, a], "y": y[t, a], "confidence": np.float32(1.0),
    })


def render_video(
    scene: Scene,
    video_path: str | Path,
    style: Style,
    gt_path: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Render ``scene`` as an mp4 (``mp4v``) and write its ground truth (tracks table, px).

    Returns a summary dict (paths, frame count, sizes). Files are written atomically.
    """
    video_path = Path(video_path)
    r = AquariumRenderer(style)
    W, H = style.width, style.height
    pos, vel = _kinematics(scene)
    with atomic_path(video_path) as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(style.fps), (W, H), True)
        if not vw.isOpened():
            raise RenderError(f"{video_path}: OpenCV cannot open an mp4v writer here")
        try:
            for t in tqdm(range(scene.n_frames), desc=f"render {scene.recording}", disable=not progress,
                          leave=False, unit="frame"):
                gray = r.frame(t, pos[t], scene.heading[t], scene.present[t], scene.is_predator, vel[t])
                vw.write(r.to_bgr(gray))
        finally:
            vw.release()
    out: dict[str, Any] = {"video": str(video_path), "frames": scene.n_frames, "width": W,
                           "height": H, "fps": style.fps, "prey_length_px": style.prey_length_px,
                           "predator_length_px": style.predator_length_px}
    if gt_path is not None:
        gt = ground_truth(scene, r)
        write_tracks(gt, gt_path, {scene.recording: make_recording_meta(
            fps=style.fps, dt=1.0, width=W, height=H, source=f"render:{scene.meta.get('source', 'tracks')}",
            units="px")}, extra={"render": {"prey_length_px": style.prey_length_px,
                                            "predator_length_px": style.predator_length_px,
                                            "video": video_path.name}})
        out["ground_truth"] = str(gt_path)
    return out


def _kinematics(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    pos = np.nan_to_num(scene.pos)
    vel = np.zeros_like(pos)
    vel[1:] = pos[1:] - pos[:-1]
    vel[~scene.present] = 0
    vel[1:][~scene.present[:-1]] = 0
    return pos, vel


def render_labels(
    scene: Scene,
    labels_dir: str | Path,
    style: Style,
    frames: np.ndarray,
    val_fraction: float = 0.2,
) -> dict[str, Any]:
    """Render only ``frames`` of ``scene`` as JPEG images with YOLO labels (classes 0 prey,
    1 predator, 2 predator_head) under ``images/{train,val}``, ``labels/{train,val}``, plus
    ``data.yaml``: the layout of a Label Studio YOLO export, ready for ultralytics."""
    labels_dir = Path(labels_dir)
    frames = np.asarray(frames, dtype=int)
    if len(frames) == 0:
        raise RenderError("no frames to label (video.labels.n_frames must be >= 1)")
    r = AquariumRenderer(style)
    pos, vel = _kinematics(scene)
    n_val = int(round(val_fraction * len(frames))) if len(frames) > 1 else 0
    val = set(frames[np.linspace(0, len(frames) - 1, n_val).round().astype(int)].tolist()) if n_val else set()
    for sub in ("images/train", "images/val", "labels/train", "labels/val"):
        (labels_dir / sub).mkdir(parents=True, exist_ok=True)
    n_boxes = 0
    for t in frames:
        gray = r.frame(int(t), pos[t], scene.heading[t], scene.present[t], scene.is_predator, vel[t])
        split = "val" if t in val else "train"
        stem = f"{scene.recording}_{int(t):06d}"
        lines = yolo_lines(r.polygons(pos[t], scene.heading[t], scene.present[t], scene.is_predator),
                           style.width, style.height)
        n_boxes += len(lines)
        with atomic_path(labels_dir / "images" / split / f"{stem}.jpg") as tmp:
            if not cv2.imwrite(str(tmp), r.to_bgr(gray), [cv2.IMWRITE_JPEG_QUALITY, 95]):
                raise RenderError(f"{tmp}: cannot write a JPEG image")
        with atomic_path(labels_dir / "labels" / split / f"{stem}.txt") as tmp:
            tmp.write_text("\n".join(lines) + "\n")
    return {"data_yaml": str(write_data_yaml(labels_dir)), "images": int(len(frames)),
            "val_images": len(val), "boxes": n_boxes}


def body_length_px(meta: dict) -> float | None:
    """The prey length recorded by the renderer in a ground-truth file's metadata."""
    return (meta.get("render") or {}).get("prey_length_px")


__all__ = ["Style", "Scene", "AquariumRenderer", "RenderError", "scene_from_tracks",
           "frames_per_step_for", "render_video", "render_labels", "ground_truth", "yolo_lines", "label_frames",
           "write_data_yaml", "body_length_px", "CLASS_NAMES"]
