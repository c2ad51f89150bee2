"""Tracking metrics against ground truth, and the video stages end to end at tiny size."""

import json

import numpy as np
import pandas as pd
import pytest

from ppgail.data.schema import read_tracks
from ppgail.video.detections import read_detections
from ppgail.video.evaluate import EvalError, evaluate_tracks


def _gt(n=4, frames=40):
    t = np.arange(frames)
    rows = [("r", f, i, "predator" if i == 0 else "prey", 10.0 + 2 * f, 30.0 * i + 5, 1.0)
            for i in range(n) for f in t]
    return pd.DataFrame(rows, columns=["recording", "frame", "track_id", "role", "x", "y", "confidence"])


def test_ground_truth_against_itself_is_perfect():
    gt = _gt()
    r = evaluate_tracks(gt, gt, threshold=5.0)["mean"]
    for cls in ("all", "prey", "predator"):
        assert r[cls]["idf1"] == 1.0 and r[cls]["mota"] == 1.0 and r[cls]["num_switches"] == 0
        assert r[cls]["count_mae"] == 0.0
    assert r["all"]["num_unique_objects"] == 4


def test_an_id_switch_lowers_idf1_and_is_counted():
    gt = _gt()
    sw = gt.copy()
    late = sw["frame"] >= 30
    a, b = (sw["track_id"] == 1) & late, (sw["track_id"] == 2) & late
    sw.loc[a, "track_id"], sw.loc[b, "track_id"] = 2, 1          # prey 1 and 2 swap ids at frame 30
    r = evaluate_tracks(sw, gt, threshold=5.0)["mean"]
    assert r["prey"]["num_switches"] == 2
    assert r["prey"]["idf1"] == pytest.approx(1 - 2 * 10 / (3 * 40))   # 20 of 120 prey rows mis-identified
    assert r["prey"]["mota"] < 1.0 and r["predator"]["idf1"] == 1.0
    # a missing prey in 10 frames: count MAE 10/40 for prey; matching never crosses roles
    miss = gt[~((gt["track_id"] == 3) & (gt["frame"] < 10))]
    r2 = evaluate_tracks(miss, gt, threshold=5.0)["mean"]
    assert r2["prey"]["count_mae"] == pytest.approx(0.25) and r2["prey"]["count_bias"] == pytest.approx(-0.25)
    far = gt.assign(x=gt["x"] + 50)
    assert evaluate_tracks(far, gt, threshold=5.0)["mean"]["all"]["idf1"] == 0.0
    with pytest.raises(EvalError, match="has no tracks"):
        evaluate_tracks(gt.assign(recording="other"), gt, threshold=5.0)


def test_video_stages_end_to_end(make_cfg):
    from ppgail.stages import detect, overlay, render, track, track_eval

    cfg = make_cfg("expert=video", "video.render.width=240", "video.render.height=240",
                   "video.render.prey_length=0.06", "video.render.predator_length=0.25",
                   "video.demo.n_prey=4", "video.demo.frames=60", "video.labels.n_frames=3",
                   "video.overlay.stop=10", "video.clean.min_length=5",
                   "identity.n_prey=4")  # the known count (the modal count is 3: one prey hides in the predator's blob)
    r = render.run(cfg)
    assert r.frames == 60 and r.data_yaml.exists() and r.summary["n_prey"] == 4
    d = detect.run(cfg)
    assert d.recordings["demo"]["skipped_frames"] == 0 and d.recordings["demo"]["predator_frames"] >= 45
    t = track.run(cfg)
    tracks, meta = read_tracks(cfg.video.tracks)
    m = meta["recordings"]["demo"]
    assert (m["units"], m["dt"], m["width"], m["fps"]) == ("px", 1.0, 240.0, 30.0)
    assert str(cfg.video.tracks) == str(cfg.paths.tracks)               # expert=video reads it
    assert json.loads(t.report.read_text())["tracks_out"] >= 5
    e = track_eval.run(cfg)
    # The scene's ceiling is the detector's: 4 prey beside a predator 4 body lengths long, and
    # in this episode (seed 0 of the named stream simulate/couzin_predator_prey) one prey swims
    # inside the predator's blob from frame ~15 on, so the detector itself misses it in most
    # frames (its count error ~0.6 prey/frame). Tracking and cleaning must not lose more than
    # that: count MAE within 0.1 of the detector's, MOTA within 0.05 of the detection ceiling
    # 1 - (detector count error / prey). The tracker keeps every identity in this episode (IDF1
    # 0.905, 0 switches; the missed prey costs the rest); one swap next to the predator costs
    # ~0.12 IDF1, so the bar 0.8 allows no swap beyond it (other episodes of this 4-prey scene:
    # IDF1 0.60-0.90, docs/results.md has the 900-frame, 32-prey figures).
    det, _ = read_detections(cfg.video.detections)
    gt, _ = read_tracks(cfg.video.ground_truth)
    frames = range(int(gt.frame.max()) + 1)
    n_det = det[det["class"].astype(str) == "prey"].groupby("frame").size()
    n_gt = gt[gt.role == "prey"].groupby("frame").size()
    det_mae = float((n_det.reindex(frames, fill_value=0) - n_gt.reindex(frames, fill_value=0))
                    .abs().mean())
    prey = e.metrics["prey"]
    assert prey["count_mae"] <= det_mae + 0.1, (prey["count_mae"], det_mae)
    assert prey["mota"] >= 1 - det_mae / 4 - 0.05, (prey["mota"], det_mae)
    assert prey["idf1"] > 0.8
    ident = json.loads(t.identity.report.read_text())["recordings"]["demo"]
    assert ident["n_prey"] == 4 and ident["n_prey_source"].startswith("given") and sorted(tracks.loc[tracks["role"] == "prey", "track_id"].unique()) == [1, 2, 3, 4]
    raw, _ = read_tracks(cfg.identity.input)               # the cleaned tracks before identities
    e_raw = evaluate_tracks(raw, gt, threshold=14.4)["mean"]["prey"]
    # Identity stage: exactly the known 4 prey identities, never worse than the raw tracks. In
    # this episode the tracker already keeps 4 identities (0 switches), so identify has nothing
    # to repair here; tests/test_identity.py holds the scenes where bypassing it fails (a split
    # fish, an appearance swap).
    assert prey["idf1"] >= e_raw["idf1"] - 1e-9
    assert json.loads(e.report.read_text())["body_length_px"] == pytest.approx(14.4)
    o = overlay.run(cfg)
    assert o.video.exists() and o.recording == "demo"
