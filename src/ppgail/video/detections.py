"""The detections table (Parquet): one row per detected fish per frame.

Columns::

    recording   str       which video
    frame       int64     frame index in the video
    class       category  "prey" or "predator" (the predator is its head box, §3.2.1)
    x0,y0,x1,y1 float32   axis-aligned box in pixels
    cx, cy      float32   the point that represents the fish (prey: body centre; predator:
                          centre of its head box)
    confidence  float32   detector confidence in [0, 1]
    angle       float32   body axis orientation in rad (mod pi; NaN if unknown)
    length      float32   body length in px along that axis (NaN if unknown)
    area        float32   pixel area of the fish's blob (NaN if unknown)

``angle``/``length``/``area`` are the cheap appearance cues the tracker uses when
``mot.embedder`` is null. Per-recording metadata (video path, fps, width, height, skipped
frames, detector settings) sits in the Parquet schema under ``ppgail``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ppgail.data.schema import read_parquet_with_meta, write_parquet_with_meta

CLASSES = ("prey", "predator")
FLOAT_COLUMNS = ("x0", "y0", "x1", "y1", "cx", "cy", "confidence", "angle", "length", "area")
COLUMNS = ("recording", "frame", "class", *FLOAT_COLUMNS)


class DetectionsError(ValueError):
    """A detections table does not match the schema; the message names file and column."""


def frame_table(recording: str, frame: int, det: dict[str, np.ndarray]) -> pd.DataFrame:
    """Rows of one frame from the detector's arrays (``cls`` 0 prey / 1 predator)."""
    n = len(det["cls"])
    b = det["box"].reshape(n, 4)
    return pd.DataFrame({
        "recording": [recording] * n, "frame": np.full(n, frame, np.int64),
        "class": np.asarray(CLASSES, dtype=object)[det["cls"].astype(int)],
        "x0": b[:, 0], "y0": b[:, 1], "x1": b[:, 2], "y1": b[:, 3],
        "cx": det["cx"], "cy": det["cy"], "confidence": det["conf"],
        "angle": det.get("angle", np.full(n, np.nan)), "length": det.get("length", np.full(n, np.nan)),
        "area": det.get("area", np.full(n, np.nan)),
    })


def coerce_detections(df: pd.DataFrame, source: str | os.PathLike | None = None) -> pd.DataFrame:
    where = f"{source}: " if source is not None else ""
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DetectionsError(f"{where}missing column(s) {missing}; a detections table needs {list(COLUMNS)}")
    out = {"recording": df["recording"].astype(str).to_numpy(dtype=object),
           "frame": pd.to_numeric(df["frame"]).to_numpy().astype(np.int64)}
    cls = df["class"].astype(str)
    bad = ~cls.isin(CLASSES)
    if bad.any():
        raise DetectionsError(f"{where}column 'class' has value {cls[bad].iloc[0]!r}; expected one of {list(CLASSES)}")
    out["class"] = pd.Categorical(cls, categories=list(CLASSES))
    for c in FLOAT_COLUMNS:
        try:
            out[c] = pd.to_numeric(df[c]).to_numpy(dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise DetectionsError(f"{where}column {c!r} cannot be read as float32: {e}") from e
    return pd.DataFrame(out)


def empty_detections() -> pd.DataFrame:
    return coerce_detections(pd.DataFrame({c: [] for c in COLUMNS}))


def write_detections(df: pd.DataFrame, path: str | os.PathLike, recordings: dict[str, dict[str, Any]],
                     extra: dict[str, Any] | None = None) -> Path:
    """Validate and write the table atomically; ``recordings`` maps names to metadata."""
    df = coerce_detections(df, path).sort_values(["recording", "frame"], kind="stable")
    missing = sorted(set(df["recording"].unique()) - set(recordings))
    if missing:
        raise DetectionsError(f"{path}: no metadata for recording(s) {missing}")
    return write_parquet_with_meta(df, path, {"recordings": recordings, **(extra or {})})


def read_detections(path: str | os.PathLike) -> tuple[pd.DataFrame, dict[str, Any]]:
    path = Path(path)
    raw, meta = read_parquet_with_meta(path, DetectionsError, "detections",
                                       " (run python -m ppgail.stages.detect)")
    df = coerce_detections(raw, path)
    missing = sorted(set(df["recording"].unique()) - set(meta.get("recordings", {})))
    if missing:
        raise DetectionsError(f"{path}: recording(s) {missing} have no metadata; write with write_detections")
    return df, meta
