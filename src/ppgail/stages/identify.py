"""Stage ``identify``: cleaned tracks + video -> exactly N prey identities + the predator.

    python -m ppgail.stages.identify                         # identity.input -> video.tracks
    python -m ppgail.stages.identify identity.n_prey=32 identity.split_distance=1.5
    python -m ppgail.stages.track                            # runs it inline (identity.enabled)
    python -m ppgail.stages.track identity.enabled=false     # raw cleaned tracks only

Reads the track stage's cleaned tracks (``identity.input``), the detections (the video path
and prey body length of each recording) and the videos; writes the identified tracks to
``video.tracks`` (the tracks schema, ``ppgail.data.schema``) and a report
``identity.report`` (JSON) with a short ``.md`` beside it: N and how it was obtained, the
appearance model's held-out accuracy (or why the assignment fell back to motion only),
per-identity coverage, the fragments left unassigned or assigned with low confidence (with
their frames), animals entering or leaving. Method: ``ppgail.video.identity``, docs/identity.md.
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
from ppgail.data.schema import atomic_path, read_tracks, write_tracks
from ppgail.video.detections import read_detections
from ppgail.video.identity import IdentityError, identify_recording


@dataclass
class IdentifyResult:
    tracks: Path
    report: Path
    summary: Path
    stats: dict


def identify_tables(raw: pd.DataFrame, det: pd.DataFrame, det_meta: dict, cfg: DictConfig) -> tuple[pd.DataFrame, dict]:
    """Identify every recording of ``raw`` (cleaned tracks) with the videos named in the
    detections' metadata; returns ``(tracks, report)``."""
    opts = OmegaConf.to_container(cfg.identity, resolve=True)
    parts, report = [], {"recordings": {}}
    for rec in pd.unique(raw["recording"]):
        m = det_meta["recordings"].get(rec)
        if m is None or not m.get("video"):
            raise IdentityError(f"recording {rec!r} of the tracks has no video in {cfg.video.detections}")
        lengths = det.loc[(det["recording"] == rec) & (det["class"] == "prey"), "length"]
        bl = float(np.nanmedian(lengths)) if lengths.notna().any() else None
        out, rep = identify_recording(raw[raw["recording"] == rec], m["video"], opts, int(cfg.seed), bl,
                                      n_frames=int(m.get("n_frames") or 0) or None)
        rep["body_length_px"] = bl
        rep["video"] = str(m["video"])
        parts.append(out)
        report["recordings"][str(rec)] = rep
    tracks = pd.concat(parts, ignore_index=True) if parts else raw.iloc[:0]
    return tracks, report


def write_report(report: dict, path: Path) -> tuple[Path, Path]:
    """``identity.json`` and the markdown summary beside it."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=float))
    md = path.with_suffix(".md")
    lines = ["# Identity report", ""]
    for rec, r in report["recordings"].items():
        m = r["model"]
        acc = "n/a" if m.get("heldout_accuracy") is None else f"{m['heldout_accuracy']:.3f}"
        cov = [v["coverage"] for v in r["identities"].values()]
        lines += [f"## {rec}", "",
                  f"- prey identities: **{r['n_prey']}** ({r['n_prey_source']}; modal count "
                  f"{r['count_estimate']['n']} in {r['count_estimate']['fraction_at_mode']:.0%} of frames)",
                  f"- assignment: **{m['mode']}**" + (f" ({m['reason']})" if m.get("reason") else ""),
                  f"- appearance model held-out accuracy: {acc} (chance {m['chance']:.3f})",
                  f"- fragments: {r['fragments']['total']} ({r['fragments']['individual']} individual, "
                  f"{r['fragments']['crossing']} crossing); global fragments: {r['global_fragments']}",
                  f"- coverage per identity: min {min(cov):.3f}, mean {np.mean(cov):.3f}" if cov else "- no identities",
                  f"- low-confidence fragments: {r['low_confidence']['fragments']} ({r['low_confidence']['rows']} rows); "
                  f"unassigned: {r['unassigned']['fragments']} ({r['unassigned']['rows']} rows)",
                  f"- hidden by the predator, filled along its track (within {r['under_predator']['reach_bl']} "
                  f"body lengths, up to {r['under_predator']['max_gap']} frames): {r['under_predator']['gaps_filled']} "
                  f"({r['under_predator']['rows_added']} rows, confidence NaN)",
                  f"- gaps inside identities interpolated (up to {r['gap_filling']['max_gap']} frames): "
                  f"{r['gap_filling']['gaps_filled']} ({r['gap_filling']['rows_added']} rows, confidence NaN)",
                  f"- entering/leaving flagged: {r['entering_leaving']['flag']}",
                  f"- time: {r['seconds']:.1f} s", ""]
        lines += [f"- WARNING: {w}" for w in r["warnings"]] + ([""] if r["warnings"] else [])
    with atomic_path(md) as tmp:
        tmp.write_text("\n".join(lines))
    return path, md


def run(cfg: DictConfig, raw: pd.DataFrame | None = None, recordings: dict | None = None) -> IdentifyResult:
    """Identify ``identity.input`` (or the given cleaned ``raw`` tracks and their recording
    metadata, as the track stage passes them) into ``video.tracks``."""
    setup_job(cfg)
    if raw is None:
        if not Path(cfg.identity.input).exists():
            raise IdentityError(f"{cfg.identity.input}: no such tracks file (identity.input); run "
                                "`python -m ppgail.stages.track` first, it writes the cleaned tracks there")
        raw, meta = read_tracks(cfg.identity.input)
        recordings = meta["recordings"]
    det, det_meta = read_detections(cfg.video.detections)
    tracks, report = identify_tables(raw, det, det_meta, cfg)
    out = write_tracks(tracks, Path(cfg.video.tracks), {r: recordings[r] for r in report["recordings"]},
                       extra={"video": {"detections": str(cfg.video.detections),
                                        "identity": OmegaConf.to_container(cfg.identity, resolve=True)}})
    rep, md = write_report(report, Path(cfg.identity.report))
    from ppgail.tracking import make_tracker

    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="identify"):
        for rec, r in report["recordings"].items():
            if r["model"].get("heldout_accuracy") is not None:
                tracker.log_metrics({f"identify/{rec}/heldout_accuracy": float(r["model"]["heldout_accuracy"])})
            tracker.log_metrics({f"identify/{rec}/low_confidence_rows": float(r["low_confidence"]["rows"]),
                                 f"identify/{rec}/unassigned_rows": float(r["unassigned"]["rows"])})
        tracker.log_artifact(rep)
    return IdentifyResult(tracks=out, report=rep, summary=md, stats=report)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    for rec, r in res.stats["recordings"].items():
        acc = r["model"].get("heldout_accuracy")
        print(f"{rec}: {r['n_prey']} prey identities ({r['model']['mode']}"
              + (f", held-out accuracy {acc:.3f}" if acc is not None else "") + ")")
    print(f"tracks: {res.tracks}\nreport: {res.report} ({res.summary})")


if __name__ == "__main__":
    main()
