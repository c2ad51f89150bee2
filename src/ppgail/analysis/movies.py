"""Side-by-side movies: expert trajectories vs a policy rollout from the same initial state.

Frames are drawn directly with OpenCV (fast, no matplotlib per frame): the arena box, a
fading trail per fish, prey as blue dots with a heading tick, the predator as a larger red
triangle pointing along its heading, the panel title and the frame number. Written as mp4
(``cv2.VideoWriter``, ``mp4v``), atomically.

:func:`expert_sequence` chains consecutive windows of one recording of the expert dataset
(same track ids, start frames one apart or overlapping) into a longer expert clip.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from ppgail.data.schema import atomic_path

PREY_BGR = (180, 119, 31)  # matplotlib blue in BGR
PRED_BGR = (40, 39, 214)  # red
TRAIL_BGR = {"prey": (220, 190, 150), "predator": (110, 110, 235)}


def expert_sequence(ds, max_frames: int, window: int | None = None) -> dict[str, torch.Tensor]:
    """The longest clip (at most ``max_frames``) of consecutive frames of one recording,
    chained from windows with the same track ids; starts at window ``window`` (default: the
    first window of the recording with the most windows). Returns pos, heading, present."""
    rec = ds.recording.cpu()
    start = ds.start_frame.cpu()
    if window is None:
        counts = torch.bincount(rec)
        r = int(counts.argmax())
        cand = torch.nonzero(rec == r).flatten()
        window = int(cand[start[cand].argmin()])
    r = int(rec[window])
    ids = ds.track_ids[window].cpu()
    same = torch.nonzero((rec == r) & (ds.track_ids.cpu() == ids).all(-1)).flatten()
    t_len = ds.length
    f0 = int(start[window])
    frames = {}  # table frame -> (window, offset); windows in start order
    for i in same[torch.argsort(start[same])].tolist():
        for k in range(t_len):
            frames.setdefault(int(start[i]) + k, (i, k))
    order = []
    for f in range(f0, f0 + max_frames):
        if f not in frames:
            break
        order.append(frames[f])
    w = torch.tensor([o[0] for o in order])
    k = torch.tensor([o[1] for o in order])
    dev = ds.pos.device
    w, k = w.to(dev), k.to(dev)
    return {"pos": ds.pos[w, k], "heading": ds.heading[w, k], "present": ds.present[w, k]}


def _panel(pos, heading, present, t, n_predators, width, height, size, trail, title):
    import cv2

    img = np.full((size, size, 3), 255, np.uint8)
    margin = 28
    scale = (size - 2 * margin) / max(width, height)

    def px(p):
        return (int(round(margin + p[0] * scale)), int(round(size - margin - p[1] * scale)))

    cv2.rectangle(img, px((0, 0)), px((width, height)), (90, 90, 90), 1, cv2.LINE_AA)
    a = pos.shape[1]
    t0 = max(0, t - trail)
    for j in range(a):
        if not present[t, j]:
            continue
        role = "predator" if j < n_predators else "prey"
        for s in range(t0, t):
            if present[s, j] and present[s + 1, j]:
                fade = (s - t0 + 1) / max(1, t - t0)
                col = tuple(int(255 - (255 - c) * fade) for c in TRAIL_BGR[role])
                cv2.line(img, px(pos[s, j]), px(pos[s + 1, j]), col, 2 if role == "predator" else 1,
                         cv2.LINE_AA)
    for j in range(a):
        if not present[t, j]:
            continue
        c, s_ = math.cos(heading[t, j]), math.sin(heading[t, j])
        p = np.asarray(px(pos[t, j]), float)
        fwd = np.array([c, -s_])  # image y points down
        if j < n_predators:
            r = 9.0
            side = np.array([-fwd[1], fwd[0]])
            tri = np.stack([p + r * fwd, p - 0.7 * r * fwd + 0.6 * r * side,
                            p - 0.7 * r * fwd - 0.6 * r * side]).astype(np.int32)
            cv2.fillConvexPoly(img, tri, PRED_BGR, cv2.LINE_AA)
        else:
            cv2.circle(img, tuple(p.astype(int)), 3, PREY_BGR, -1, cv2.LINE_AA)
            q = (p + 7 * fwd).astype(int)
            cv2.line(img, tuple(p.astype(int)), tuple(q), PREY_BGR, 1, cv2.LINE_AA)
    cv2.putText(img, title, (margin, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1,
                cv2.LINE_AA)
    cv2.putText(img, f"t = {t}", (size - margin - 70, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (60, 60, 60), 1, cv2.LINE_AA)
    return img


def side_by_side_movie(
    panels: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]],
    n_predators: int,
    width: float,
    height: float,
    path: str | Path,
    fps: int = 10,
    size: int = 480,
    trail: int = 15,
) -> Path:
    """mp4 with one panel per entry ``{title: (pos [T, A, 2], heading [T, A], present)}``
    (e.g. expert, policy), all of the same length ``T``; returns the path."""
    import cv2

    if not panels:
        raise ValueError("side_by_side_movie needs at least one panel")
    seqs = []
    for title, (pos, heading, present) in panels.items():
        pos, heading = np.asarray(pos, float), np.asarray(heading, float)
        present = np.ones(heading.shape, bool) if present is None else np.asarray(present, bool)
        seqs.append((title, pos, heading, present))
    t_len = min(s[1].shape[0] for s in seqs)
    if t_len < 1:
        raise ValueError("side_by_side_movie got empty sequences")
    path = Path(path)
    frame_size = (size * len(seqs), size)
    with atomic_path(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, frame_size)
        if not writer.isOpened():
            raise RuntimeError(f"cv2.VideoWriter could not open {tmp} (mp4v)")
        try:
            for t in range(t_len):
                tiles = [_panel(p, h, m, t, n_predators, width, height, size, trail, title)
                         for title, p, h, m in seqs]
                writer.write(np.concatenate(tiles, axis=1))
        finally:
            writer.release()
    return path


def movie_still(
    panels: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]], n_predators: int,
    width: float, height: float, t: int, path: str | Path, size: int = 480, trail: int = 15,
) -> Path:
    """One frame ``t`` of :func:`side_by_side_movie` as PNG (to look at / embed in summaries)."""
    import cv2

    tiles = []
    for title, (pos, heading, present) in panels.items():
        present = np.ones(np.shape(heading), bool) if present is None else np.asarray(present, bool)
        tiles.append(_panel(np.asarray(pos, float), np.asarray(heading, float), present, t,
                            n_predators, width, height, size, trail, title))
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), np.concatenate(tiles, axis=1)):
            raise RuntimeError(f"cv2.imwrite failed for {path}")
    return path


# ----------------------------------------------------------------------------- section
def report(ctx, out, name: str = "gail") -> None:
    """Section "Movie": the chained expert clip (``evaluate.movie_steps`` + 1 frames at most)
    and the ``name`` policies from the clip's first state, side by side."""
    from ppgail.analysis.compare import policy_rollout
    from ppgail.sim.arena import ArenaState

    cfg, ds, device = ctx.cfg, ctx.ds, ctx.device
    seq = expert_sequence(ds, int(cfg.evaluate.movie_steps) + 1)
    t = seq["pos"].shape[0]
    init = ArenaState(seq["pos"][:1].to(device).float(), seq["heading"][:1].to(device).float(),
                      seq["present"][:1].to(device))
    ro = policy_rollout(ctx.arena, ctx.named[name], init, t - 1, ctx.generator("movie"))
    panels = {"expert": (seq["pos"].cpu().numpy(), seq["heading"].cpu().numpy(),
                         seq["present"].cpu().numpy()),
              name: (ro.pos[0].cpu().numpy(), ro.heading[0].cpu().numpy(),
                     ro.present[0].cpu().numpy())}
    sc = ds.scaling
    mp4 = side_by_side_movie(panels, int(ds.n_predators), sc["width"], sc["height"],
                             out.dir / "movie.mp4", fps=int(cfg.evaluate.fps))
    still = movie_still(panels, int(ds.n_predators), sc["width"], sc["height"], t - 1,
                        out.dir / "movie_still.png")
    out.add(mp4, still)
    out.section("Movie", f"[movie.mp4](movie.mp4): {t} frames, expert (left) and {name} (right) "
                "from the same first state; predator = red triangle, prey = blue, fading trails."
                "\n\n![last frame](movie_still.png)")
