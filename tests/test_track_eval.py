"""Tracking metrics against ground truth, and the video stages end to end at tiny size."""

import json

import numpy as np
import pandas as pd
import pytest

from ppgail.data.schema import read_tracks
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
                   "video.overlay.stop=10", "video.clean.min_length=5")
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
    ident = json.loads(t.identity.report.read_text())["recordings"]["demo"]
    assert ident["n_prey"] == 4 and sorted(tracks.loc[tracks["role"] == "prey", "track_id"].unique()) == [1, 2, 3, 4]
    raw, _ = read_tracks(cfg.identity.input)               # the cleaned tracks before identities
    gt, _ = read_tracks(cfg.video.ground_truth)
    e_raw = evaluate_tracks(raw, gt, threshold=14.4)["mean"]["prey"]
    assert e.metrics["prey"]["mota"] > 0.9 and e.metrics["prey"]["count_mae"] < 0.5
    # Identity bar (issue 14): the tracker alone reaches prey IDF1 0.877 on this 60-frame scene
    # (4 prey beside a predator 4 body lengths long: one swap next to it costs ~0.12); the
    # identity stage (motion-only here: 60 frames give fewer than 20 crops per identity) brings
    # it to 0.996. Over seeds 0/1/2 the tracker gives 0.877/0.720/0.859 and identify
    # 0.996/0.782/0.966 (2026-12-15), so 0.9 holds for this seed, not for every scene this short.
    assert e.metrics["prey"]["idf1"] > 0.9
    assert e.metrics["prey"]["idf1"] > e_raw["idf1"] + 0.05        # fails if identify is bypassed
    assert json.loads(e.report.read_text())["body_length_px"] == pytest.approx(14.4)
    o = overlay.run(cfg)
    assert o.video.exists() and o.recording == "demo"
