"""The per-video appearance model of the identity stage: body-aligned crops and a tiny CNN.

Crops are cut from the grey frames around each fish, rotated so the body axis (the heading
of the track) is horizontal - top-down, a fish looks the same in any orientation - and scaled
so ``crop_bl`` body lengths fill ``crop_px`` pixels. Each crop is divided by its median (the
local background) - ``2 (c / median - 1)`` - so the vignetting and lighting gradient of the
tank (multiplicative) drop out while a fish's own shade (the fraction of light it absorbs) and
size stay.

:class:`IdNet` (three 3x3 conv blocks + a linear layer) is trained on the crops of the global
fragments (all N fish visible and separate, labelled by which fragment they belong to;
idtracker.ai, Romero-Ferrero et al. 2019), with augmentation: a half turn (head/tail of the
heading are ambiguous), a mirror across the body axis, a small rotation and shift, brightness
gain and noise. The last ``holdout`` fraction of each fragment's crops (in time, so
neighbouring frames do not leak) is held out to report the model's identification accuracy.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from torch import nn

from ppgail.video.io import VideoReader


def headings(rows: pd.DataFrame, span: int = 2) -> np.ndarray:
    """Per row of a track-sorted table: the direction of motion (rad) from the positions
    ``span`` rows before and after in the same track (0 where the fish stands still)."""
    tid = rows["track_id"].to_numpy()
    xy = rows[["x", "y"]].to_numpy(float)
    n = len(rows)
    idx = np.arange(n)
    lo = np.clip(idx - span, 0, n - 1)
    hi = np.clip(idx + span, 0, n - 1)
    # stay within the track
    while True:
        bad = tid[lo] != tid
        if not bad.any():
            break
        lo[bad] += 1
    while True:
        bad = tid[hi] != tid
        if not bad.any():
            break
        hi[bad] -= 1
    d = xy[hi] - xy[lo]
    return np.arctan2(d[:, 1], d[:, 0])


def extract_crops(video: str | Path, req: pd.DataFrame, body_length: float, crop_px: int = 24,
                  crop_bl: float = 1.2) -> np.ndarray:
    """Crops ``[len(req), crop_px, crop_px]`` float32 for rows ``frame, x, y, angle`` (one
    sequential pass over the video; frames without a request are decoded but not converted)."""
    out = np.zeros((len(req), crop_px, crop_px), np.float32)
    if not len(req):
        return out
    order = np.argsort(req["frame"].to_numpy(), kind="stable")
    fr = req["frame"].to_numpy()[order]
    xs, ys = req["x"].to_numpy(float)[order], req["y"].to_numpy(float)[order]
    ang = np.degrees(req["angle"].to_numpy(float)[order])
    scale = crop_px / (crop_bl * body_length)
    want = set(fr.tolist())
    k = 0
    stop = int(fr[-1]) + 1
    for t, frame in VideoReader(video, start=int(fr[0]), stop=stop):
        if t not in want:
            continue
        while k < len(fr) and fr[k] < t:   # a skipped (corrupt) frame: its crops stay blank
            k += 1
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
        while k < len(fr) and fr[k] == t:
            M = cv2.getRotationMatrix2D((float(xs[k]), float(ys[k])), float(ang[k]), scale)
            M[:, 2] += (crop_px / 2 - xs[k], crop_px / 2 - ys[k])
            c = cv2.warpAffine(gray, M, (crop_px, crop_px), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
            med = max(float(np.median(c)), 1.0)
            out[order[k]] = 2.0 * (c / med - 1.0)
            k += 1
    return out


class IdNet(nn.Module):
    """``[B, 1, S, S]`` crops -> ``[B, n]`` identity logits."""

    def __init__(self, n: int, width: int = 16):
        super().__init__()
        w = int(width)
        self.features = nn.Sequential(
            nn.Conv2d(1, w, 3, padding=1), nn.BatchNorm2d(w), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(w, 2 * w, 3, padding=1), nn.BatchNorm2d(2 * w), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(2 * w, 2 * w, 3, padding=1), nn.BatchNorm2d(2 * w), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.head = nn.Linear(2 * w, n)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


def augment(x: torch.Tensor, g: torch.Generator, rot: float = 0.25, shift: float = 0.06,
            gain: float = 0.03, noise: float = 0.03) -> torch.Tensor:
    """Random half turn, mirror across the body axis, small rotation/shift, gain and noise.
    The gain stays small: shade is what tells individuals apart (crops are already divided by
    their background), so a large brightness jitter would teach the model to ignore it."""
    b = x.shape[0]
    half = torch.rand(b, generator=g) < 0.5
    x = torch.where(half[:, None, None, None], x.flip(-1, -2), x)
    mirror = torch.rand(b, generator=g) < 0.5
    x = torch.where(mirror[:, None, None, None], x.flip(-2), x)
    a = (torch.rand(b, generator=g) * 2 - 1) * rot
    t = (torch.rand(b, 2, generator=g) * 2 - 1) * shift
    theta = torch.stack([torch.stack([a.cos(), -a.sin(), t[:, 0]], 1),
                         torch.stack([a.sin(), a.cos(), t[:, 1]], 1)], 1)
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    x = F.grid_sample(x, grid, padding_mode="border", align_corners=False)
    x = x * (1 + (torch.rand(b, 1, 1, 1, generator=g) * 2 - 1) * gain)
    return x + torch.randn(x.shape, generator=g) * noise


def holdout_mask(groups: np.ndarray, order: np.ndarray, fraction: float) -> np.ndarray:
    """True for the last ``fraction`` of each group's items by ``order`` (time)."""
    mask = np.zeros(len(groups), bool)
    if fraction <= 0:
        return mask
    df = pd.DataFrame({"g": groups, "o": order, "i": np.arange(len(groups))}).sort_values(["g", "o"])
    rank = df.groupby("g").cumcount().to_numpy()
    size = df.groupby("g")["i"].transform("size").to_numpy()
    held = rank >= np.ceil(size * (1 - fraction))
    mask[df["i"].to_numpy()[held]] = True
    return mask


def new_idnet(n: int, width: int, g: torch.Generator) -> IdNet:
    """An :class:`IdNet` initialised from ``g`` (He-uniform weights, zero biases): built on
    the meta device, so constructing it draws nothing from the global RNG."""
    with torch.device("meta"):
        model = IdNet(n, width)
    model = model.to_empty(device="cpu")
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.Conv2d | nn.Linear):
                bound = math.sqrt(6.0 / m.weight[0].numel())
                m.weight.copy_((torch.rand(m.weight.shape, generator=g) * 2 - 1) * bound)
                m.bias.zero_()
            elif isinstance(m, nn.BatchNorm2d):
                m.reset_parameters()
    return model


def train_idnet(crops: np.ndarray, labels: np.ndarray, n: int, g: torch.Generator, epochs: int = 12,
                batch: int = 128, lr: float = 3e-3, width: int = 16, model: IdNet | None = None) -> IdNet:
    """Train (or go on training ``model``) with cross-entropy on augmented crops; ``epochs=0``
    returns the untrained network (the test that training matters)."""
    if model is None:
        model = new_idnet(n, width, g)
    X = torch.as_tensor(crops, dtype=torch.float32)[:, None]
    y = torch.as_tensor(labels, dtype=torch.long)
    if epochs <= 0 or not len(X):
        return model.eval()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    steps = epochs * max(1, math.ceil(len(X) / batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps)
    model.train()
    for _ in range(int(epochs)):
        perm = torch.randperm(len(X), generator=g)
        for i in range(0, len(X), batch):
            j = perm[i:i + batch]
            if len(j) < 2:
                continue
            loss = F.cross_entropy(model(augment(X[j], g)), y[j])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    return model.eval()


@torch.no_grad()
def predict_logits(model: IdNet, crops: np.ndarray, batch: int = 2048) -> np.ndarray:
    """``[M, n]`` identity logits per crop."""
    model.eval()
    X = torch.as_tensor(crops, dtype=torch.float32)[:, None]
    outs = [model(X[i:i + batch]) for i in range(0, len(X), batch)]
    return torch.cat(outs).numpy() if outs else np.zeros((0, model.head.out_features), np.float32)


def log_softmax(z: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    z = z / temperature
    z = z - z.max(-1, keepdims=True)
    return z - np.log(np.exp(z).sum(-1, keepdims=True))


def calibrate_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """Temperature scaling (Guo et al. 2017): the ``T`` in a log-spaced grid minimising the
    held-out negative log-likelihood of ``softmax(logits / T)``, so that a weak model's
    probabilities are flat instead of overconfident."""
    if not len(labels):
        return 1.0
    grid = np.geomspace(0.25, 64.0, 49)
    nll = [-log_softmax(logits, t)[np.arange(len(labels)), labels].mean() for t in grid]
    return float(grid[int(np.argmin(nll))])
