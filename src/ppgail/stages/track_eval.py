"""Stage ``track_eval``: tracking quality against ground truth (py-motmetrics).

    python -m ppgail.stages.track_eval                      # video.tracks vs the demo's ground truth
    python -m ppgail.stages.track_eval video.eval.threshold_bl=0.5

Centroid-distance matching within ``video.eval.threshold_bl`` prey body lengths (the body
length comes from the renderer's metadata in the ground truth, or
``video.eval.body_length_px``): MOTA, MOTP, IDF1, ID switches, per-class count MAE per frame.
Writes ``reports/track_eval.json`` and logs ``track_eval/<class>/<metric>`` to MLflow.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ppgail.cli import user_errors
from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import atomic_path, read_tracks
from ppgail.video.evaluate import EvalError, evaluate_tracks
from ppgail.video.render import body_length_px


@dataclass
class TrackEvalResult:
    report: Path
    metrics: dict


def run(cfg: DictConfig) -> TrackEvalResult:
    setup_job(cfg)
    tracks, _ = read_tracks(cfg.video.tracks)
    gt, gmeta = read_tracks(cfg.video.ground_truth)
    bl = cfg.video.eval.get("body_length_px") or body_length_px(gmeta)
    if not bl:
        raise EvalError(f"{cfg.video.ground_truth}: no prey body length in its metadata; set "
                        "video.eval.body_length_px")
    thr = float(cfg.video.eval.threshold_bl) * float(bl)
    res = evaluate_tracks(tracks, gt, thr)
    res.update(threshold_bl=float(cfg.video.eval.threshold_bl), body_length_px=float(bl),
               tracks=str(cfg.video.tracks), ground_truth=str(cfg.video.ground_truth))
    path = Path(cfg.video.reports) / "track_eval.json"
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(res, indent=2))
    from ppgail.tracking import make_tracker

    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="track_eval"):
        tracker.log_metrics({f"track_eval/{c}/{k}": v for c, m in res["mean"].items() for k, v in m.items()})
        tracker.log_dict(res, "track_eval.json")
    return TrackEvalResult(report=path, metrics=res["mean"])


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
@user_errors
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    for c, m in res.metrics.items():
        print(f"{c:9s} IDF1 {m['idf1']:.3f}  MOTA {m['mota']:.3f}  ID switches {m['num_switches']:.0f}  "
              f"count MAE {m['count_mae']:.3f}")
    print(f"report: {res.report}")


if __name__ == "__main__":
    main()
