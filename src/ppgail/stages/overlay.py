"""Stage ``overlay``: detections, track ids and trails over the source video (§3.2.1 visual check).

    python -m ppgail.stages.overlay video.overlay.start=300 video.overlay.stop=600
    python -m ppgail.stages.overlay video.overlay.recording=trial_07 video.overlay.scale=0.5

Each identity keeps its colour; with tracks from the identity stage, the fragments its report
(``identity.report``) lists as low-confidence are drawn grey with ``id?``, and prey detections
without a track (unassigned fragments) get a grey ``?``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import read_tracks
from ppgail.video.detections import read_detections
from ppgail.video.overlay import overlay_video


@dataclass
class OverlayResult:
    video: Path
    recording: str


def run(cfg: DictConfig) -> OverlayResult:
    setup_job(cfg)
    o = cfg.video.overlay
    det, dmeta = read_detections(cfg.video.detections)
    tracks, meta = read_tracks(cfg.video.tracks)
    recs = list(dmeta["recordings"])
    rec = str(o.recording) if o.get("recording") else recs[0]
    if rec not in dmeta["recordings"]:
        raise ValueError(f"video.overlay.recording={rec!r} is not in {cfg.video.detections} (have {recs[:5]})")
    src = dmeta["recordings"][rec]["video"]
    uncertain = None
    rep = Path(cfg.identity.report)
    if meta.get("video", {}).get("identity") is not None and rep.exists():   # tracks from the identity stage
        uncertain = json.loads(rep.read_text()).get("recordings", {}).get(rec, {}).get("low_confidence", {}).get("list")
    out = overlay_video(src, Path(o.out), tracks[tracks["recording"] == rec], det[det["recording"] == rec],
                        start=int(o.start), stop=None if o.stop is None else int(o.stop), trail=int(o.trail),
                        scale=float(o.scale), uncertain=uncertain)
    return OverlayResult(video=out, recording=rec)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    print(f"overlay of {res.recording}: {res.video}")


if __name__ == "__main__":
    main()
