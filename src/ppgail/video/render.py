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

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from tqdm import tqdm

from ppgail.data.schema import atomic_path, make_recording_meta, write_tracks
from ppgail.video.render_scene import Scene, frames_per_step_for, scene_from_tracks
from ppgail.video.render_style import Individuals, RenderError, Style, bent

CLASS_NAMES = ("prey", "predator", "predator_head")
_SHIFT = 3  # sub-pixel bits of cv2.fillPoly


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


def _place_each(templates: np.ndarray, pos: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Rotate and translate one template per fish ([A, K, 2]) at once: [A, K, 2]."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    tx, ty = templates[:, :, 0], templates[:, :, 1]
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
        if style.gradient:
            ramp = ((xx - W / 2) * np.cos(style.gradient_angle) + (yy - H / 2) * np.sin(style.gradient_angle)) / max(W, H)
            bg = bg * (1 + style.gradient * ramp)
        # static texture of the floor (low-frequency unevenness)
        tex = cv2.GaussianBlur(self.rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0),
                               max(2.0, style.texture_scale * L))
        bg = bg + style.texture * tex / (tex.std() + 1e-6)
        if style.walls:
            x0, y0, x1, y1 = style.arena_px
            wall = (xx < x0) | (xx > x1) | (yy < y0) | (yy > y1)
            bg = np.where(wall, np.minimum(bg * style.wall_gain, 255.0), bg)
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
        self.ind: Individuals | None = None
        self.plain = style.appearance == "identical" and style.bend == 0
        n = style.glare_spots if style.glare else 0
        self.glare_xy = self.rng.uniform(0.15, 0.85, (n, 2)) * [W, H]
        self.glare_v = self.rng.normal(0, 0.0008, (n, 2)) * [W, H]
        self.glare_r = self.rng.uniform(3, 7, n) * L
        self.glare_phase = self.rng.uniform(0, 2 * np.pi, n)

    # -- geometry shared by drawing and labels
    def individuals(self, n: int) -> Individuals:
        if self.ind is None or len(self.ind.size) != n:
            self.ind = Individuals.draw(self.s, n)
        return self.ind

    def polygons(self, pos: np.ndarray, heading: np.ndarray, present: np.ndarray,
                 is_pred: np.ndarray, t: int = 0) -> dict[str, np.ndarray]:
        prey = present & ~is_pred
        pred = present & is_pred
        out = {"prey_idx": np.flatnonzero(prey), "pred_idx": np.flatnonzero(pred)}
        if self.plain:
            out.update(prey=_place(self.prey_tpl, pos[prey], heading[prey]),
                       predator=_place(self.pred_tpl, pos[pred], heading[pred]),
                       predator_head=_place(self.head_tpl, pos[pred], heading[pred]))
            return out
        ind = self.individuals(len(is_pred))
        s = self.s
        i = out["prey_idx"]
        amp = s.bend * np.sin(ind.freq[i] * t + ind.phase[i])
        tpl = bent(self.prey_tpl, s.prey_length_px, amp) * ind.size[i][:, None, None]
        out["prey"] = _place_each(tpl, pos[prey], heading[prey])
        j = out["pred_idx"]
        pamp = 0.6 * s.bend * np.sin(0.5 * ind.freq[j] * t + ind.phase[j])
        Lp = s.predator_length_px
        out["predator"] = _place_each(bent(self.pred_tpl, Lp, pamp), pos[pred], heading[pred])
        out["predator_head"] = _place_each(bent(self.head_tpl, Lp, pamp), pos[pred], heading[pred])
        return out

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
            polys = self.polygons(p, heading, present, is_pred, t)
            if self.plain:
                _fill(self.ink, polys["prey"], 255 * s.prey_darkness)
            else:
                self._fill_individuals(polys, p, heading)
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
        if s.polarity == "dark":
            img *= 1.0 - ink
        else:                                   # light fish: the ink brightens towards white
            img += (255.0 - img) * ink
        self.last_ink = ink
        if s.glare and len(self.glare_xy):
            self._glare(img, t, pos, present, is_pred, vel)
        if s.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), s.blur)
        img += self.noise[t % len(self.noise)] if t % 2 == 0 else self.noise[t % len(self.noise)][::-1]
        return np.clip(img, 0, 255).astype(np.uint8)

    def _fill_individuals(self, polys, pos, heading) -> None:
        """Prey of individual shade (binned into 16 levels, one fill each) and their markings."""
        s = self.s
        ind = self.individuals(len(pos))
        i = polys["prey_idx"]
        if not len(i):
            return
        level = np.clip(s.prey_darkness * ind.shade[i], 0.05, 0.97)
        q = np.round(level * 255 / 8) * 8
        for v in np.unique(q):
            _fill(self.ink, polys["prey"][q == v], v)
        g = ind.mark_gain[i]
        sel = np.abs(g) > 0.02
        if sel.any():
            L, W = s.prey_length_px, s.prey_length_px * s.prey_aspect
            ii = i[sel]
            u = ind.mark_pos[ii] * L * ind.size[ii]
            c = pos[ii] + np.stack([np.cos(heading[ii]), np.sin(heading[ii])], 1) * u[:, None]
            rad = 0.5 * W * ind.mark_size[ii] * ind.size[ii]
            ang = np.linspace(0, 2 * np.pi, 10, endpoint=False)
            circ = c[:, None, :] + rad[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], 1)[None]
            mv = np.clip(level[sel] * (1 + g[sel]), 0.05, 0.99)
            mq = np.round(mv * 255 / 8) * 8
            for v in np.unique(mq):
                _fill(self.ink, circ[mq == v], v)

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

    def to_bgr(self, gray: np.ndarray) -> np.ndarray:
        """Three-channel frame for the (colour) mp4 container: the floor and fish tints
        (the fish part of a pixel ~ its ink over the prey contrast), then JPEG compression."""
        s = self.s
        if s.tint_floor == (1.0, 1.0, 1.0) and s.tint_fish == (1.0, 1.0, 1.0):
            bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
        else:
            g = gray.astype(np.float32)
            fish = np.minimum(self.last_ink / max(s.prey_darkness, 1e-3), 1.0)[..., None]
            tf, tb = np.asarray(s.tint_fish, np.float32), np.asarray(s.tint_floor, np.float32)
            bgr = np.clip(g[..., None] * (tb + fish * (tf - tb)), 0, 255).astype(np.uint8)
        if s.jpeg_quality:
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(s.jpeg_quality)])
            bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return bgr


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
        if renderer.plain:
            head = _place(renderer.head_tpl, np.nan_to_num(scene.pos[:, j]), scene.heading[:, j])
        else:   # bent bodies: the head box of the polygon drawn in each frame
            head = np.stack([renderer.polygons(np.nan_to_num(scene.pos[t]), scene.heading[t],
                                               np.arange(A) == j, scene.is_predator, t)["predator_head"][0]
                             for t in range(T)])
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
        lines = yolo_lines(r.polygons(pos[t], scene.heading[t], scene.present[t], scene.is_predator, int(t)),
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


__all__ = ["Style", "Scene", "Individuals", "AquariumRenderer", "RenderError", "scene_from_tracks",
           "frames_per_step_for", "render_video", "render_labels", "ground_truth", "yolo_lines", "label_frames",
           "write_data_yaml", "body_length_px", "CLASS_NAMES"]
