"""Stage ``track``: detections -> the tracks table of the video expert (DeepSORT + cleaning).

    python -m ppgail.stages.track                           # writes video.tracks (= paths.tracks of expert=video)
    python -m ppgail.stages.track mot.max_age=60 video.clean.min_length=30
    python -m ppgail.stages.track video.corrections=fixes.csv
    python -m ppgail.stages.track identity.enabled=false    # no identity stage: video.tracks = cleaned tracks

Per recording: DeepSORT on the prey, the best predator head per frame as one identity
(``ppgail.video.deepsort``), then cleaning (corrections, jump splits, fragment linking, speed
clipping, gap filling, short fragments) with counts in ``reports/track.json``. The tracks
table has ``units="px"``, ``dt=1`` (speeds in px/frame), ``width``/``height`` of the frame and
the video's fps. Labelled attack intervals from the corrections go to ``video.attacks``.

The cleaned tracks are always written to ``identity.input``; with ``identity.enabled`` (the
default) the identity stage (``ppgail.stages.identify``) then runs inline and ``video.tracks``
holds exactly N prey identities + the predator, otherwise ``video.tracks`` is the cleaned table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import atomic_path, make_recording_meta, write_tracks
from ppgail.video.clean import clean_tracks, read_corrections
from ppgail.video.deepsort import track_recording
from ppgail.video.detections import read_detections


@dataclass
class TrackResult:
    tracks: Path
    report: Path
    attacks: Path | None
    stats: dict
    identity: object | None = None   # stages.identify.IdentifyResult when identity.enabled


def run(cfg: DictConfig) -> TrackResult:
    device = setup_job(cfg)
    det, meta = read_detections(cfg.video.detections)
    mot = OmegaConf.to_container(cfg.mot, resolve=True)
    clean = OmegaConf.to_container(cfg.video.clean, resolve=True)
    corr = read_corrections(cfg.video.corrections) if cfg.video.get("corrections") else None
    parts, stats, recs = [], {}, {}
    for name, m in meta["recordings"].items():
        d = det[det["recording"] == name]
        tr, st = track_recording(d.assign(recording=name), mot, n_frames=int(m.get("n_frames") or 0),
                                 video=m.get("video"), device=str(device))
        parts.append(tr)
        stats[name] = st
        recs[name] = make_recording_meta(fps=float(m["fps"]), dt=1.0, width=float(m["width"]),
                                         height=float(m["height"]), source="video", units="px")
    raw = pd.concat(parts, ignore_index=True)
    prey_len = det.loc[det["class"] == "prey", "length"]
    body_length = float(np.nanmedian(prey_len)) if prey_len.notna().any() else None
    tracks, report, attacks = clean_tracks(raw, clean, corr, body_length=body_length)
    report["body_length_px"] = body_length
    report["tracking"] = stats
    extra = {"video": {"detections": str(cfg.video.detections), "mot": mot, "clean": clean}}
    raw_path = write_tracks(tracks, Path(cfg.identity.input), recs, extra=extra)
    identity = None
    if cfg.identity.get("enabled", False):       # identities over the whole video (stages.identify)
        from ppgail.stages import identify

        identity = identify.run(cfg, raw=tracks, recordings=recs)
        out = identity.tracks
        report["identity_report"] = str(identity.report)
    else:
        out = write_tracks(tracks, Path(cfg.video.tracks), recs, extra=extra)
    report["raw_tracks"] = str(raw_path)
    attacks_path = None
    if len(attacks):
        attacks_path = Path(cfg.video.attacks)
        with atomic_path(attacks_path) as tmp:
            attacks.to_csv(tmp, index=False)
    rep_path = Path(cfg.video.reports) / "track.json"
    with atomic_path(rep_path) as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=float))
    from ppgail.tracking import make_tracker

    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="track"):
        tracker.log_metrics({"track/tracks_out": float(report["tracks_out"]), "track/rows_out": float(report["rows_out"]),
                             "track/short_fragments_removed": float(report["short_fragments"]["tracks_removed"]),
                             "track/rows_clipped": float(report["speed_clipping"]["rows_clipped"])})
        tracker.log_artifact(rep_path)
    return TrackResult(tracks=out, report=rep_path, attacks=attacks_path, stats=report, identity=identity)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    r = res.stats
    print(f"tracks: {res.tracks} ({r['tracks_out']} tracks, {r['rows_out']} rows)")
    print(f"cleaning report: {res.report}")


if __name__ == "__main__":
    main()
