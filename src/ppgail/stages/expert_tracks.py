"""The tracks table of the job's expert, made when missing: simulated (Couzin experts, a
fingerprinted cache) or by the video stages (``expert=video``: render the demo video when
``video.input`` is the default and missing, then detect and track).

Used by the tensors stage and by :mod:`ppgail.stages.inputs`; the helpers that decide whether a
cached artefact is current live here too (a file the user pointed at is checked, never
rebuilt silently).
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ppgail.config import nested_job
from ppgail.data.fingerprint import (
    check,
    expected,
    is_explicit,
    matches,
    simulated,
    tracks_file,
)

log = logging.getLogger("ppgail.stages.inputs")


def stale(path: Path, stored, kind: str, cfg: DictConfig, what: str) -> bool:
    """True when ``path`` must be (re)built: the check for an explicit path raises instead."""
    fp = expected(cfg, kind)
    if matches(stored, fp):
        return False
    if is_explicit(cfg, kind):
        check(path, stored, fp, f"paths.{kind}")
    log.warning("%s %s does not match this config: rebuilding it", what, path)
    return True


def unreadable(path: Path, err: Exception, cfg: DictConfig, kind: str) -> None:
    """A corrupt file: an error naming it when the user pointed at it, else a warning."""
    if is_explicit(cfg, kind):
        raise err
    log.warning("cached %s %s is unreadable (%s): rebuilding it", kind, path, err)


# ----------------------------------------------------------------------------- tracks
def _tracks_fingerprint(path: Path):
    """The fingerprint stored in a tracks file's schema metadata (None when absent)."""
    import json

    import pyarrow.parquet as pq

    from ppgail.data.schema import META_KEY, TracksError

    try:
        raw = (pq.read_schema(path).metadata or {}).get(META_KEY)
        meta = json.loads(raw) if raw else {}
    except (OSError, ValueError) as e:  # ArrowInvalid and JSONDecodeError are ValueErrors
        raise TracksError(f"{path}: not a readable tracks file ({e})") from e
    return meta.get("fingerprint") if isinstance(meta, dict) else None


def _video_tracks(cfg: DictConfig) -> None:
    """Run the video stages (render -> detect -> track) that make ``video.tracks``: the
    demo video is rendered first (at ``env.width x env.height`` px) when ``video.input`` is the
    default and missing."""
    import glob

    from ppgail.data.schema import TracksError

    video_in = OmegaConf.select(cfg, "video.input")
    demo_default = "demo.mp4" in str(
        OmegaConf.to_container(cfg.video, resolve=False).get("input"))
    inputs = video_in if isinstance(video_in, str) else None
    if inputs is not None and not Path(inputs).exists() and not glob.glob(inputs):
        if not demo_default:
            raise TracksError(f"video.input = {inputs!r}: no such video, folder or glob (the "
                              "video stages make the tracks of expert=video from it)")
        from ppgail.stages import render

        # the demo is rendered at the job's arena size (env.width x env.height px), so the
        # tracks match env; no YOLO labels (training needs none)
        rcfg = copy.deepcopy(cfg)
        OmegaConf.set_struct(rcfg, False)
        rcfg.video.render.width = int(round(float(cfg.env.width)))
        rcfg.video.render.height = int(round(float(cfg.env.height)))
        rcfg.video.labels.n_frames = 0
        log.info("no tracks and no demo video: rendering the demo video %s first (%d x %d px)",
                 inputs, rcfg.video.render.width, rcfg.video.render.height)
        with nested_job():
            render.run(rcfg)
    from ppgail.stages import detect, track

    log.info("no tracks at %s: running the video stages detect -> track on %s",
             tracks_file(cfg), video_in)
    with nested_job():
        detect.run(cfg)
        track.run(cfg)


def ensure_tracks(cfg: DictConfig) -> Path:
    """The tracks table of ``cfg.expert``, made first when missing: simulated for Couzin
    experts (a stale or corrupt cached table is re-simulated), by the video stages for
    ``expert=video``."""
    from ppgail.data.schema import TracksError

    path = tracks_file(cfg)
    couzin = simulated(cfg)
    if couzin and path.exists():
        try:
            stored = _tracks_fingerprint(path)
        except TracksError as e:
            unreadable(path, e, cfg, "tracks")
            stored, path_ok = None, False
        else:
            path_ok = True
        if path_ok and not stale(path, stored, "tracks", cfg, "tracks table"):
            return path
        from ppgail.stages import simulate

        with nested_job():
            simulate.run(cfg)
    elif not path.exists():
        if couzin:
            log.info("tracks %s missing: simulating the %s expert first", path, cfg.expert.name)
            from ppgail.stages import simulate

            with nested_job():
                simulate.run(cfg)
        elif str(cfg.expert.get("source")) == "video":
            _video_tracks(cfg)
    if not path.exists():
        raise TracksError(f"{path}: no tracks file for expert {cfg.expert.name!r} "
                          f"(source {cfg.expert.get('source')!r}); point expert.tracks at "
                          "your tracks table")
    return path
