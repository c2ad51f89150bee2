"""Reading videos robustly (OpenCV).

A missing, unreadable or truncated video and a video without frames each raise one
:class:`VideoError` naming the file and the problem; a corrupt frame in the middle of a video
is skipped and counted (``reader.skipped``), not a crash.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# frames the container may over-report at the end without the file being truncated
_TAIL_TOLERANCE = 2
# consecutive unreadable frames after which the rest of the file counts as missing
_MAX_CONSECUTIVE_BAD = 25


class VideoError(ValueError):
    """A video cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class VideoInfo:
    path: str
    width: int
    height: int
    fps: float
    n_frames: int   # as reported by the container (checked while reading)


def _open(path: Path) -> cv2.VideoCapture:
    if not path.exists():
        raise VideoError(f"{path}: no such video file")
    if path.is_dir():
        raise VideoError(f"{path}: is a directory, expected a video file")
    if path.stat().st_size == 0:
        raise VideoError(f"{path}: the file is empty (0 bytes); the video has no frames")
    if not os.access(path, os.R_OK):
        raise VideoError(f"{path}: the video file is not readable (permissions)")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        why = _diagnose_mp4(path) or (
            "not a video file, truncated, or a codec OpenCV cannot decode")
        raise VideoError(f"{path}: cannot be opened as a video: {why}")
    return cap


def _diagnose_mp4(path: Path) -> str | None:
    """Why an ISO-media (mp4/mov) file does not open: top-level boxes ``ftyp``/``moov``/``mdat``."""
    boxes: dict[str, int] = {}
    size_total = path.stat().st_size
    with open(path, "rb") as f:
        pos = 0
        while pos + 8 <= size_total and len(boxes) < 64:
            f.seek(pos)
            head = f.read(8)
            size, kind = int.from_bytes(head[:4], "big"), head[4:8].decode("latin-1")
            if size == 1:
                size = int.from_bytes(f.read(8), "big")
            elif size == 0:
                size = size_total - pos
            if size < 8 or not kind.isprintable():
                break
            boxes[kind] = boxes.get(kind, 0) + size
            pos += size
        truncated = pos > size_total
    if "ftyp" not in boxes:
        return None
    if "moov" not in boxes or truncated:
        return ("truncated mp4: the index box 'moov' is missing or cut off (an interrupted "
                "recording or copy)")
    if boxes.get("mdat", 0) <= 16:
        return "the video has no frames (the mp4 holds no media data)"
    return None


def probe(path: str | os.PathLike) -> VideoInfo:
    """Open ``path``, read its first frame and return its size, fps and frame count."""
    path = Path(path)
    cap = _open(path)
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        ok, frame = cap.read()
        if not ok or frame is None:
            if n <= 0:
                raise VideoError(f"{path}: the video has no frames")
            raise VideoError(f"{path}: the first frame cannot be decoded (reported {n} frames); "
                             "the file is truncated or corrupt")
        h, w = frame.shape[:2]
        if n <= 0:
            raise VideoError(f"{path}: the container reports no frames (frame count {n}); "
                             "re-encode the video (e.g. ffmpeg -i in -c:v libx264 out.mp4)")
    finally:
        cap.release()
    if not fps > 0:
        fps = 30.0
    return VideoInfo(str(path), int(w), int(h), fps, n)


class VideoReader:
    """Iterate ``(frame_index, frame)`` over ``[start, stop)`` of a video.

    Frames are BGR (or grey with ``gray=True``). Unreadable frames inside the video are
    skipped and counted in ``skipped`` (their indices in ``skipped_frames``); if the video ends
    more than a couple of frames before the frame count its container reports, the file is
    truncated and :class:`VideoError` is raised naming how many frames were read.
    """

    def __init__(self, path: str | os.PathLike, start: int = 0, stop: int | None = None,
                 gray: bool = False):
        self.path = Path(path)
        self.info = probe(self.path)
        n = self.info.n_frames
        self.start = max(0, int(start))
        self.stop = n if stop is None else min(int(stop), n)
        if self.start >= self.stop:
            raise VideoError(f"{self.path}: frame range [{start}, {stop}) is empty "
                             f"(the video has {n} frames)")
        self.gray = gray
        self.skipped = 0
        self.skipped_frames: list[int] = []

    def __len__(self) -> int:
        return self.stop - self.start

    def _valid(self, frame) -> bool:
        return (frame is not None and frame.ndim >= 2 and frame.shape[0] == self.info.height
                and frame.shape[1] == self.info.width)

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        cap = _open(self.path)
        self.skipped, self.skipped_frames = 0, []
        bad: list[int] = []
        try:
            if self.start:
                cap.set(cv2.CAP_PROP_POS_FRAMES, self.start)
            i = end = self.start
            bad_run = 0
            while i < self.stop:
                ok, frame = cap.read()
                if ok and self._valid(frame):
                    if self.gray and frame.ndim == 3:
                        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                    yield i, frame
                    i += 1
                    end, bad_run = i, 0
                    continue
                bad.append(i)        # unreadable frame: skip it, try to resume after it
                i += 1
                bad_run += 1
                if bad_run >= _MAX_CONSECUTIVE_BAD:
                    break
                if not ok:
                    cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        finally:
            cap.release()
        self.skipped_frames = [f for f in bad if f < end]
        self.skipped = len(self.skipped_frames)
        tail = self.stop - end
        if tail > _TAIL_TOLERANCE:
            raise VideoError(
                f"{self.path}: truncated video: the stream ends after frame {end - 1} although "
                f"the container reports {self.info.n_frames} frames ({tail} frames missing at "
                "the end); re-copy or re-encode the file"
            )


def read_frames(path: str | os.PathLike, indices, gray: bool = False) -> dict[int, np.ndarray]:
    """Selected frames by index (seeking); unreadable ones are left out of the result."""
    path = Path(path)
    info = probe(path)
    cap = _open(path)
    out: dict[int, np.ndarray] = {}
    try:
        for i in sorted({int(i) for i in indices if 0 <= int(i) < info.n_frames}):
            cap.set(cv2.CAP_PROP_POS_FRAMES, i)
            ok, frame = cap.read()
            if ok and frame is not None and frame.shape[:2] == (info.height, info.width):
                out[i] = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if gray and frame.ndim == 3 else frame
    finally:
        cap.release()
    if not out:
        raise VideoError(f"{path}: none of the {len(list(indices))} requested frames could be decoded")
    return out


__all__ = ["VideoError", "VideoInfo", "VideoReader", "probe", "read_frames"]
