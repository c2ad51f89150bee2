"""The tracks table: the one seam between data sources (simulation, video) and learning.

Columns (DESIGN.md, "The one seam that matters")::

    recording  str       which video / simulation episode
    frame      int64     frame index, contiguous within a recording
    track_id   int64     identity, stable within a recording
    role       category  "predator" or "prey"
    x, y       float32   position in arena units (pixels for video)
    confidence float32   detector confidence; NaN for simulation

Per-recording metadata lives in the Parquet schema metadata under the key ``ppgail``
as JSON: ``{"recordings": {name: {fps, dt, width, height, source, units}}, ...}``.
``dt`` is the time between two frames in the units that speeds are expressed in
(simulation: the step size; video: 1, i.e. speeds in px/frame as in the thesis).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

ROLES = ("predator", "prey")
COLUMNS: dict[str, str] = {
    "recording": "str",
    "frame": "int64",
    "track_id": "int64",
    "role": "category",
    "x": "float32",
    "y": "float32",
    "confidence": "float32",
}
META_KEY = b"ppgail"
RECORDING_META_KEYS = ("fps", "dt", "width", "height", "source", "units")


class TracksError(ValueError):
    """A tracks table (or its file) does not match the schema; the message says where."""


def _where(source: str | os.PathLike | None) -> str:
    return f"{source}: " if source is not None else ""


def empty_tracks() -> pd.DataFrame:
    """An empty, correctly typed tracks table."""
    return coerce_tracks(pd.DataFrame({c: [] for c in COLUMNS}))


def coerce_tracks(df: pd.DataFrame, source: str | os.PathLike | None = None) -> pd.DataFrame:
    """Return ``df`` with exactly the schema's columns, in order, with the schema's dtypes.

    Raises :class:`TracksError` naming the missing column or the column that cannot be
    converted.
    """
    missing = [c for c in COLUMNS if c not in df.columns]
    if "confidence" in missing:  # simulations may omit it
        df = df.assign(confidence=np.float32("nan"))
        missing.remove("confidence")
    if missing:
        raise TracksError(
            f"{_where(source)}missing column(s) {missing}; a tracks table needs "
            f"{list(COLUMNS)} (see DESIGN.md)"
        )
    out = {}
    for col, dtype in COLUMNS.items():
        s = df[col]
        try:
            if col == "recording":
                out[col] = s.astype(str).to_numpy(dtype=object)
            elif col == "role":
                out[col] = pd.Categorical(s.astype(str), categories=list(ROLES))
                bad = s[~s.astype(str).isin(ROLES)]
                if len(bad):
                    i = bad.index[0]
                    raise TracksError(
                        f"{_where(source)}column 'role' has value {bad.iloc[0]!r} at row {i} "
                        f"(recording {df['recording'].iloc[df.index.get_loc(i)]!r}, frame "
                        f"{df['frame'].iloc[df.index.get_loc(i)]}); expected one of {list(ROLES)}"
                    )
            elif dtype == "int64":
                if s.isna().any():
                    i = s.index[s.isna().to_numpy()][0]
                    raise TracksError(f"{_where(source)}column {col!r} is empty at row {i}")
                vals = pd.to_numeric(s)
                if not np.all(np.asarray(vals) == np.round(np.asarray(vals, dtype=float))):
                    raise TracksError(f"{_where(source)}column {col!r} must hold integers")
                out[col] = np.asarray(vals).astype(np.int64)
            else:
                out[col] = pd.to_numeric(s).to_numpy(dtype=np.float32)
        except TracksError:
            raise
        except (TypeError, ValueError) as e:
            raise TracksError(
                f"{_where(source)}column {col!r} cannot be read as {dtype}: {e}"
            ) from e
    return pd.DataFrame(out).reset_index(drop=True)


def validate_tracks(
    df: pd.DataFrame,
    source: str | os.PathLike | None = None,
    allow_nan_positions: bool = False,
) -> pd.DataFrame:
    """Coerce and check a tracks table; return it sorted by (recording, frame, track_id).

    Checks: the schema (columns, dtypes, role values), finite positions, no duplicate
    (recording, frame, track_id) rows, a track keeps one role. Each error names the
    recording, frame and column involved.
    """
    df = coerce_tracks(df, source)
    if not allow_nan_positions:
        for col in ("x", "y"):
            bad = ~np.isfinite(df[col].to_numpy())
            if bad.any():
                r = df[bad].iloc[0]
                raise TracksError(
                    f"{_where(source)}column {col!r} is NaN/inf in {int(bad.sum())} row(s), "
                    f"first at recording {r.recording!r}, frame {r.frame}, track {r.track_id}; "
                    "drop or interpolate those rows"
                )
    dup = df.duplicated(["recording", "frame", "track_id"], keep=False)
    if dup.any():
        r = df[dup].iloc[0]
        raise TracksError(
            f"{_where(source)}{int(dup.sum())} duplicate (recording, frame, track_id) rows, "
            f"first at recording {r.recording!r}, frame {r.frame}, track {r.track_id}"
        )
    roles = df.groupby(["recording", "track_id"], observed=True)["role"].nunique()
    if (roles > 1).any():
        rec, tid = roles[roles > 1].index[0]
        raise TracksError(
            f"{_where(source)}track {tid} of recording {rec!r} changes column 'role'; "
            "a track must keep one role"
        )
    if (df["frame"] < 0).any():
        r = df[df["frame"] < 0].iloc[0]
        raise TracksError(
            f"{_where(source)}column 'frame' is negative ({r.frame}) in recording {r.recording!r}"
        )
    return df.sort_values(["recording", "frame", "track_id"], kind="stable").reset_index(drop=True)


def make_recording_meta(
    *, fps: float, dt: float, width: float, height: float, source: str, units: str
) -> dict[str, Any]:
    """Metadata of one recording; validated so an impossible arena fails here."""
    if not (width > 0 and height > 0):
        raise TracksError(f"arena width/height must be > 0, got {width} x {height}")
    if not (fps > 0 and dt > 0):
        raise TracksError(f"fps and dt must be > 0, got fps={fps}, dt={dt}")
    return {
        "fps": float(fps),
        "dt": float(dt),
        "width": float(width),
        "height": float(height),
        "source": str(source),
        "units": str(units),
    }


def atomic_path(path: str | os.PathLike, suffix: str | None = None):
    """Context manager yielding a temporary path beside ``path``; renamed onto it on success.

    An interrupted writer leaves no file at ``path`` (DVC and the next stage never see a
    half-written output).
    """
    return _AtomicPath(Path(path), suffix)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class _AtomicPath:
    def __init__(self, path: Path, suffix: str | None):
        self.path = path
        self.suffix = suffix if suffix is not None else path.suffix

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=f".tmp{self.suffix}", dir=self.path.parent
        )
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            os.chmod(self.tmp, 0o666 & ~_umask())  # mkstemp creates 0600; use the usual mode
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
        return False


def write_tracks(
    df: pd.DataFrame,
    path: str | os.PathLike,
    recordings: dict[str, dict[str, Any]],
    extra: dict[str, Any] | None = None,
) -> Path:
    """Validate and write a tracks table as Parquet (atomically), metadata in the schema.

    ``recordings`` maps every recording name in ``df`` to :func:`make_recording_meta`.
    """
    df = validate_tracks(df, source=path)
    names = set(df["recording"].unique())
    missing = sorted(names - set(recordings))
    if missing:
        raise TracksError(f"{path}: no metadata for recording(s) {missing}")
    for name, meta in recordings.items():
        check_recording_meta(meta, name, path)
    return write_parquet_with_meta(df, path, {"recordings": recordings, **(extra or {})})


def write_parquet_with_meta(df: pd.DataFrame, path: str | os.PathLike, meta: dict) -> Path:
    """Write ``df`` as Parquet (atomically) with ``meta`` as JSON in the schema metadata."""
    table = pa.Table.from_pandas(df.reset_index(drop=True), preserve_index=False)
    table = table.replace_schema_metadata(
        {**(table.schema.metadata or {}), META_KEY: json.dumps(meta).encode()}
    )
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_parquet_with_meta(
    path: str | os.PathLike, error: type[Exception], what: str, hint: str = ""
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a Parquet file written by :func:`write_parquet_with_meta`: ``(frame, meta)``.

    A missing or unreadable file raises ``error`` naming the file."""
    path = Path(path)
    if not path.exists():
        raise error(f"{path}: no such {what} file{hint}")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise error(f"{path}: not a readable Parquet file ({e})") from e
    raw = (table.schema.metadata or {}).get(META_KEY)
    try:
        meta = json.loads(raw) if raw else {"recordings": {}}
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise error(f"{path}: the {what} metadata (Parquet schema key "
                    f"{META_KEY.decode()!r}) is not JSON ({e})") from e
    if not isinstance(meta, dict):
        raise error(f"{path}: the {what} metadata is a {type(meta).__name__}, expected a JSON "
                    "object")
    return table.to_pandas(), meta


def check_recording_meta(meta: Any, name: str, source: str | os.PathLike | None = None
                         ) -> dict[str, Any]:
    """Check one recording's metadata (:data:`RECORDING_META_KEYS`; ``fps``, ``dt``,
    ``width``, ``height`` finite numbers > 0); return it with those as floats."""
    where = f"{_where(source)}metadata of recording {name!r}"
    if not isinstance(meta, dict):
        raise TracksError(f"{where} is a {type(meta).__name__}, expected an object with "
                          f"{list(RECORDING_META_KEYS)}")
    absent = [k for k in RECORDING_META_KEYS if k not in meta]
    if absent:
        raise TracksError(f"{where} lacks {absent} (expected {list(RECORDING_META_KEYS)})")
    out = dict(meta)
    for k in ("fps", "dt", "width", "height"):
        v = meta[k]
        try:
            f = float(v)
            ok = not isinstance(v, bool) and np.isfinite(f) and f > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise TracksError(f"{where}: {k} = {v!r}, expected a finite number > 0")
        out[k] = f
    return out


def read_tracks(path: str | os.PathLike, keep_order: bool = False
                ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read and validate a tracks Parquet file (rows and every recording's metadata); return
    ``(table, metadata)``, the table sorted by (recording, frame, track_id) unless
    ``keep_order`` (the file's row order, e.g. to count rows out of order)."""
    path = Path(path)
    raw, meta = read_parquet_with_meta(path, TracksError, "tracks")
    df = validate_tracks(raw, source=path)
    recs = meta.get("recordings", {})
    if not isinstance(recs, dict):
        raise TracksError(f"{path}: metadata 'recordings' is a {type(recs).__name__}, expected "
                          "an object {recording: {fps, dt, width, height, source, units}}")
    missing = sorted(set(df["recording"].unique()) - set(recs))
    if missing:
        raise TracksError(
            f"{path}: recording(s) {missing} have no metadata (fps, dt, width, height, "
            "source, units) in the Parquet schema; write the file with ppgail.data.schema"
            ".write_tracks"
        )
    meta = {**meta, "recordings": {n: check_recording_meta(m, n, path) for n, m in recs.items()}}
    if keep_order:
        return coerce_tracks(raw, path), meta
    return df, meta
