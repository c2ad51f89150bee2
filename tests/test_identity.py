"""The identity stage: fragments, the known count, the appearance CNN, global assignment and
its report, on tiny rendered scenes whose prey differ in shade (tests/identity_helpers.py)."""

import json

import numpy as np
import pandas as pd
import pytest
from identity_helpers import bounce_paths, shade_fish
from video_helpers import render

from ppgail.data.schema import read_tracks
from ppgail.video.clean import clean_tracks
from ppgail.video.deepsort import track_recording
from ppgail.video.detect import detect_video
from ppgail.video.evaluate import evaluate_tracks
from ppgail.video.fragments import cut_fragments, estimate_count, global_fragments
from ppgail.video.identity import DEFAULTS, IdentityError, assign_fragments, identify_recording
from ppgail.video.io import VideoError

SHADES = {1: 0.45, 2: 1.0, 3: 0.7, 4: 0.85}
OPTS = {"min_crops_per_identity": 10}


def _table(rows):
    return pd.DataFrame(rows, columns=["recording", "frame", "track_id", "role", "x", "y", "confidence"])


def _swap(gt, a, b, at):
    sw = gt.copy()
    late = sw["frame"] >= at
    ia, ib = (sw["track_id"] == a) & late, (sw["track_id"] == b) & late
    sw.loc[ia, "track_id"], sw.loc[ib, "track_id"] = b, a
    return sw


@pytest.fixture(scope="module")
def bounce(tmp_path_factory):
    """Prey 1 and 2 meet head-on and turn back at frame 40 (motion says: they passed)."""
    tmp = tmp_path_factory.mktemp("bounce")
    video, gtp, st, _ = render(tmp, bounce_paths(80, speed=1.2, gap=3, dwell=0), name="b")
    shaded = shade_fish(video, gtp, SHADES, radius=0.7 * st.prey_length_px)
    return shaded, pd.read_parquet(gtp), st.prey_length_px


@pytest.fixture(scope="module")
def dwell(tmp_path_factory):
    """Prey 1 and 2 lie on top of each other for 40 frames: the tracker loses one (a new id)."""
    tmp = tmp_path_factory.mktemp("dwell")
    video, gtp, st, _ = render(tmp, bounce_paths(120, speed=1.0, gap=1, dwell=40), name="d")
    shaded = shade_fish(video, gtp, SHADES, radius=0.7 * st.prey_length_px)
    return shaded, pd.read_parquet(gtp), st.prey_length_px


# ----------------------------------------------------------------------------- fragments
def test_fragments_are_cut_at_a_crossing_and_at_merges():
    rows = [("r", t, 1, "prey", 2.0 * t, 2.0 * t, 1.0) for t in range(40)]          # diagonal down
    rows += [("r", t, 2, "prey", 2.0 * t, 78 - 2.0 * t, 1.0) for t in range(40)]    # diagonal up: X at t ~ 19.5
    rows += [("r", t, 3, "prey", 200.0, 5.0 + t, np.nan if 10 <= t < 13 else 1.0) for t in range(40)]   # a merge
    fr = cut_fragments(_table(rows), body_length=10.0, split_distance=1.0)
    T = fr.table
    for tid in (1, 2):
        f = T[T["track_id"] == tid].sort_values("start")
        assert f["ambiguous"].tolist() == [False, True, False]
        close = f.iloc[1]
        # |dy| = |78 - 4t| < 10 <=> 17 < t < 22
        assert (close["start"], close["end"]) == (17, 22)
    f3 = T[T["track_id"] == 3].sort_values("start")
    assert f3["ambiguous"].tolist() == [False, True, False] and (f3.iloc[1]["start"], f3.iloc[1]["end"]) == (10, 12)
    assert fr.rows.groupby("fragment")["track_id"].nunique().eq(1).all()      # a fragment is one track
    # velocities at the ends: track 1 moves (2, 2) px/frame
    f1 = T[T["track_id"] == 1].iloc[0]
    assert (f1["vx1"], f1["vy1"]) == pytest.approx((2.0, 2.0))
    # global fragments: frames with all 3 individual and no crossing alive
    gf = global_fragments(fr, 3)
    assert gf and all(len(g["fragments"]) == 3 for g in gf)
    assert gf[0]["min_length"] == max(g["min_length"] for g in gf)
    assert global_fragments(fr, 4) == []


def test_count_is_the_stable_mode_of_detections():
    rows = []
    for t in range(50):
        n = 5 if t < 40 else (4 if t < 47 else 6)           # merges hide one, a false detection adds one
        rows += [("r", t, i, "prey", 10.0 * i, 0.0, 1.0) for i in range(n)]
    rows += [("r", t, 9, "prey", 99.0, 0.0, np.nan) for t in range(50)]       # interpolated rows: not counted
    c = estimate_count(_table(rows))
    assert c == {"n": 5, "fraction_at_mode": 0.8, "frames_counted": 50}
    # frames with no detection count as 0 when the length of the video is known
    assert estimate_count(_table(rows), n_frames=100)["n"] == 0


def test_assignment_never_gives_one_identity_to_overlapping_fragments():
    rng = np.random.default_rng(0)
    F, n = 60, 5
    start = rng.integers(0, 200, F)
    T = pd.DataFrame({"start": start, "end": start + rng.integers(1, 40, F), "n": 1, "ambiguous": False,
                      "x0": rng.uniform(0, 50, F), "y0": 0.0, "x1": rng.uniform(0, 50, F), "y1": 0.0,
                      "vx0": 0.0, "vy0": 0.0, "vx1": 0.0, "vy1": 0.0})
    T["n"] = T["end"] - T["start"] + 1
    T["track_id"] = np.arange(F)
    anchor = (int(T["start"].iloc[0]), [0])
    app = np.log(rng.dirichlet(np.ones(n), F))           # appearance that would like collisions
    ident, conf = assign_fragments(T, anchor, app, DEFAULTS, 10.0, n)
    s, e = T["start"].to_numpy(), T["end"].to_numpy()
    for i in range(F):
        for j in range(i + 1, F):
            if ident[i] >= 0 and ident[i] == ident[j]:
                assert e[i] < s[j] or e[j] < s[i], (i, j)
    # every frame has at most n fragments, so a fragment lacks an identity only where > n overlap
    for i in np.flatnonzero(ident < 0):
        alive = ((s <= e[i]) & (e >= s[i]) & (ident >= 0)).sum()
        assert alive >= n
    assert ((conf >= 0) & (conf <= 1)).all() and (ident >= 0).sum() > F // 2


# ----------------------------------------------------------------------------- appearance
def test_the_cnn_learns_the_individuals_and_training_matters(bounce):
    video, gt, bl = bounce
    _, rep = identify_recording(gt, video, OPTS, 0, bl, 80)
    m = rep["model"]
    assert m["mode"] == "appearance+motion" and m["heldout_crops"] >= 20
    assert m["heldout_accuracy"] >= 0.7 and m["heldout_accuracy"] > 2.5 * m["chance"]
    _, rep0 = identify_recording(gt, video, {**OPTS, "epochs": 0}, 0, bl, 80)
    assert rep0["model"]["heldout_accuracy"] < m["heldout_accuracy"] - 0.3
    # a model below identity.min_accuracy is not used for the assignment, and the report says so
    assert rep0["model"]["mode"] == "motion_only" and "identity.min_accuracy=0.5" in rep0["model"]["reason"]
    # seeded: the same seed gives the same model
    _, rep_again = identify_recording(gt, video, OPTS, 0, bl, 80)
    assert rep_again["model"]["heldout_accuracy"] == m["heldout_accuracy"]


def test_appearance_undoes_a_swap_that_motion_accepts(bounce):
    """Tracks that swap prey 1 and 2 where they turn back: motion continuity alone keeps the
    swap (it looks like they swam through each other); the appearance model undoes it."""
    video, gt, bl = bounce
    sw = _swap(gt, 1, 2, 40)
    before = evaluate_tracks(sw, gt, threshold=bl)["mean"]["prey"]["idf1"]
    out, _ = identify_recording(sw, video, OPTS, 0, bl, 80)
    after = evaluate_tracks(out, gt, threshold=bl)["mean"]["prey"]
    assert before < 0.8 and after["idf1"] == pytest.approx(1.0) and after["num_switches"] == 0
    motion, rep_m = identify_recording(sw, video, {**OPTS, "appearance_weight": 0.0}, 0, bl, 80)
    assert evaluate_tracks(motion, gt, threshold=bl)["mean"]["prey"]["idf1"] < 0.8


def test_identify_restores_n_identities_that_tracking_split(dwell):
    """Real detection + DeepSORT + cleaning on a long merge: the tracker gives the reappearing
    fish a new id (5 identities for 4 fish); identify gives exactly 4 and a higher IDF1."""
    video, gt, bl = dwell
    det, _ = detect_video(video, {"kind": "threshold", "n_background": 60}, recording="rec", progress=False)
    tr, _ = track_recording(det, {"max_age": 30, "n_init": 1, "embedder": None}, n_frames=120, progress=False)
    body = float(np.nanmedian(det["length"]))
    raw, _, _ = clean_tracks(tr, {"link_gap": 10, "link_dist": "auto", "min_length": 5}, body_length=body)
    out, rep = identify_recording(raw, video, OPTS, 0, body, 120)
    e_raw = evaluate_tracks(raw, gt, threshold=bl)["mean"]["prey"]
    e_id = evaluate_tracks(out, gt, threshold=bl)["mean"]["prey"]
    assert raw.loc[raw["role"] == "prey", "track_id"].nunique() > 4           # the scene defeats the tracker
    assert sorted(out.loc[out["role"] == "prey", "track_id"].unique()) == [1, 2, 3, 4]
    assert e_id["idf1"] > e_raw["idf1"] + 0.05 and e_id["num_switches"] == 0
    assert rep["n_prey"] == 4 and "estimated" in rep["n_prey_source"]
    assert set(rep["identities"]) == {"1", "2", "3", "4"}
    assert all(v["coverage"] > 0.5 for v in rep["identities"].values())


# ----------------------------------------------------------------------------- bad input
def test_too_few_global_fragments_falls_back_to_motion_and_says_so(bounce):
    video, gt, bl = bounce
    out, rep = identify_recording(gt, video, {"min_crops_per_identity": 500}, 0, bl, 80)
    assert rep["model"]["mode"] == "motion_only" and "min_crops_per_identity=500" in rep["model"]["reason"]
    assert out.loc[out["role"] == "prey", "track_id"].nunique() == 4
    # n_prey larger than ever visible: no global fragment at all
    out5, rep5 = identify_recording(gt, video, {**OPTS, "n_prey": 5}, 0, bl, 80)
    assert rep5["global_fragments"] == 0 and "no global fragment" in rep5["model"]["reason"]
    assert rep5["identities"]["5"]["coverage"] == 0.0 and 5 in rep5["entering_leaving"]["start_late"]


def test_more_prey_than_n_prey_warns_with_frames_and_lists_what_is_left_out(bounce, caplog):
    video, gt, bl = bounce
    with caplog.at_level("WARNING"):
        out, rep = identify_recording(gt, video, {**OPTS, "n_prey": 3}, 0, bl, 80)
    assert "more prey visible than n_prey=3" in caplog.text
    assert rep["frames_with_more_prey_than_n"] == [[0, 79]] and rep["warnings"]
    assert sorted(out.loc[out["role"] == "prey", "track_id"].unique()) == [1, 2, 3]
    left = rep["unassigned"]
    assert left["rows"] > 0 and left["rows"] == (gt["role"] == "prey").sum() - (out["role"] == "prey").sum()
    assert all(len(u["frames"]) == 2 for u in left["list"])


def test_a_fish_detected_twice_for_two_frames_loses_only_the_extra_rows(bounce):
    """For two frames an extra "prey" is detected 1.5 body lengths from prey 3 (5 prey in
    4-prey frames); the tracker starts a new track on it at frame 50, ends prey 3's track at
    frame 51 and goes on with the new one as prey 3. The two tracks overlap by two frames, so
    they cannot share an identity; left whole, one of them lost every row (the tuning looks'
    under-count where a large individual was cut in two for a frame or two). Only the two
    extra rows of frames 50-51 are left out now."""
    video, gt, bl = bounce
    gt = gt.copy()
    p3 = (gt["track_id"] == 3) & (gt["frame"] >= 52)
    gt.loc[p3, "track_id"] = 7                           # the new track, from frame 52 on
    dup = gt[(gt["track_id"] == 3) & gt["frame"].between(50, 51)].copy()
    dup["track_id"], dup["x"] = 7, dup["x"] + 1.5 * bl   # ... and from frame 50, the extra one
    twice = pd.concat([gt, dup], ignore_index=True)
    out, rep = identify_recording(twice, video, {**OPTS, "n_prey": 4}, 0, bl, 80)
    assert rep["frames_with_more_prey_than_n"] == [[50, 51]]
    prey = out[out["role"] == "prey"]
    assert rep["unassigned"]["rows"] == 2 and len(prey) == (gt["role"] == "prey").sum()
    assert (prey.groupby("frame").size() == 4).all() and prey["track_id"].nunique() == 4


def test_a_fish_hidden_for_ten_frames_is_interpolated_inside_its_identity(bounce):
    """Prey 3 is not seen in frames 30-39 (under the predator, say) and comes back under a new
    track id: the identity joins the two fragments, and ``fill_gap`` puts the fish back where
    it was (on its straight line), marked as not detected; a gap longer than ``fill_gap``
    stays a gap."""
    video, gt, bl = bounce
    hidden = gt[~((gt["track_id"] == 3) & gt["frame"].between(30, 39))].copy()
    hidden.loc[(hidden["track_id"] == 3) & (hidden["frame"] >= 40), "track_id"] = 9
    motion = {"n_prey": 4, "min_crops_per_identity": 10**6}   # motion-only: no CNN to train here
    out, rep = identify_recording(hidden, video, motion, 0, bl, 80)
    prey = out[out["role"] == "prey"]
    assert (prey.groupby("frame").size() == 4).all() and prey["track_id"].nunique() == 4
    assert rep["gap_filling"] == {"max_gap": 15, "gaps_filled": 1, "rows_added": 10}
    filled = prey[prey["confidence"].isna()].sort_values("frame")
    truth = gt[(gt["track_id"] == 3) & gt["frame"].between(30, 39)].sort_values("frame")
    assert filled["frame"].tolist() == list(range(30, 40))
    err = np.hypot(filled["x"].to_numpy() - truth["x"].to_numpy(), filled["y"].to_numpy() - truth["y"].to_numpy())
    assert err.max() < 0.1 * bl
    assert evaluate_tracks(out, gt, threshold=bl)["mean"]["prey"]["count_mae"] == 0.0
    short, rep_s = identify_recording(hidden, video, {**motion, "fill_gap": 5}, 0, bl, 80)
    assert rep_s["gap_filling"]["rows_added"] == 0
    assert (short[short["role"] == "prey"].groupby("frame").size().loc[30:39] == 3).all()


def test_a_prey_hidden_by_the_predator_keeps_its_identity_and_rides_with_it(bounce):
    """Prey A swims beside the predator, is hidden by it for 50 frames (frames 30-79) and
    comes out beside it again under a new track id, far from where it went in. Prey C was
    lost at frame 49 right where A comes out: by free motion alone (a spread growing with the
    gap) C is the likelier owner. The predator is the carrier: A keeps its identity, and its
    hidden frames are filled along the predator's track (offset interpolated). With
    ``predator_reach_bl: 0`` the fragment goes to C and the 50 frames stay empty."""
    video, _, bl = bounce
    T = 120
    t = np.arange(T, dtype=float)
    pred = np.stack([20 + 1.5 * t, 40 + 0.5 * t], 1) * bl / 10
    w = np.clip((t - 29) / (80 - 29), 0, 1)[:, None]
    a_true = pred + (1 - w) * np.array([0.0, 1.0 * bl]) + w * np.array([0.0, 1.2 * bl])
    rows = [("r", f, 0, "predator", *pred[f], 1.0) for f in range(T)]
    rows += [("r", f, 1, "prey", *a_true[f], 1.0) for f in range(30)]
    rows += [("r", f, 10, "prey", *a_true[f], 1.0) for f in range(80, T)]
    rows += [("r", f, 2, "prey", 5.0 * bl, 30.0 * bl + 0.1 * f, 1.0) for f in range(T)]
    c_end = a_true[80] + np.array([0.5 * bl, 0.0])
    rows += [("r", f, 3, "prey", *(c_end + np.array([0.0, 0.05 * bl * (f - 49)])), 1.0) for f in range(50)]
    tracks = _table(rows)
    motion = {"n_prey": 3, "min_crops_per_identity": 10**6}
    out, rep = identify_recording(tracks, video, motion, 0, bl, T)
    prey = out[out["role"] == "prey"]
    def owner(tab, f, xy):
        r = tab[tab["frame"] == f]
        return int(r["track_id"].to_numpy()[np.argmin(np.hypot(r["x"] - xy[0], r["y"] - xy[1]))])

    first = owner(prey, 0, a_true[0])
    a_rows = prey[prey["track_id"] == first].sort_values("frame")
    assert a_rows["frame"].tolist() == list(range(T))                   # one identity, no gap
    assert rep["under_predator"]["gaps_filled"] == 1 and rep["under_predator"]["rows_added"] == 50
    hid = a_rows[a_rows["frame"].between(30, 79)]
    assert hid["confidence"].isna().all()
    err = np.hypot(hid["x"].to_numpy() - a_true[30:80, 0], hid["y"].to_numpy() - a_true[30:80, 1])
    assert err.max() < 0.05 * bl
    off, rep0 = identify_recording(tracks, video, {**motion, "predator_reach_bl": 0}, 0, bl, T)
    p0 = off[off["role"] == "prey"]
    assert owner(p0, 100, a_true[100]) != owner(p0, 0, a_true[0])      # A's late fragment went to C
    assert rep0["under_predator"]["rows_added"] == 0
    assert (p0.groupby("frame").size().loc[50:79] == 1).all()


def test_animals_entering_are_flagged_and_bad_input_is_named(bounce, tmp_path):
    video, gt, bl = bounce
    late = gt[~((gt["track_id"] == 4) & (gt["frame"] < 50))]       # prey 4 swims in at frame 50
    _, rep = identify_recording(late, video, {**OPTS, "n_prey": 4}, 0, bl, 80)
    el = rep["entering_leaving"]
    assert el["flag"] and len(el["start_late"]) == 1 and el["end_early"] == []
    first = rep["identities"][str(el["start_late"][0])]["first"]
    assert first == 50
    with pytest.raises(VideoError, match="missing.mp4: no such video file"):
        identify_recording(gt, tmp_path / "missing.mp4", OPTS, 0, bl, 80)
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(VideoError, match="empty.mp4: the file is empty"):      # also when motion-only
        identify_recording(gt, tmp_path / "empty.mp4", {"min_crops_per_identity": 10**6}, 0, bl, 80)
    with pytest.raises(IdentityError, match=r"identity: unknown option\(s\) \['epoch'\]"):
        identify_recording(gt, video, {"epoch": 3}, 0, bl, 80)
    with pytest.raises(IdentityError, match="identity.split_distance must be > 0"):
        identify_recording(gt, video, {"split_distance": 0}, 0, bl, 80)
    with pytest.raises(IdentityError, match="body length"):
        identify_recording(gt, video, OPTS, 0, float("nan"), 80)


# ----------------------------------------------------------------------------- stage
def test_identify_stage_writes_tracks_and_report(make_cfg, bounce, tmp_path):
    """``stages.identify.run`` on the track stage's output (``identity.input``), with the
    detections' metadata naming the video; the overlay marks what the report lists."""
    from ppgail.data.schema import make_recording_meta, write_tracks
    from ppgail.stages import identify, overlay
    from ppgail.video.detections import write_detections

    video, gt, bl = bounce
    cfg = make_cfg("expert=video", "identity.min_crops_per_identity=10", "video.overlay.stop=20")
    with pytest.raises(IdentityError, match=r"tracks_raw.parquet: no such tracks file \(identity.input\); run"):
        identify.run(cfg)
    det, dmeta = detect_video(video, {"kind": "threshold", "n_background": 40}, recording="rec", progress=False)
    write_detections(det, cfg.video.detections, {"rec": dmeta})
    rec = {"rec": make_recording_meta(fps=10.0, dt=1.0, width=160.0, height=160.0, source="video", units="px")}
    write_tracks(_swap(gt, 1, 2, 40), cfg.identity.input, rec)
    res = identify.run(cfg)
    tracks, meta = read_tracks(cfg.video.tracks)
    assert sorted(tracks.loc[tracks["role"] == "prey", "track_id"].unique()) == [1, 2, 3, 4]
    assert meta["video"]["identity"]["min_crops_per_identity"] == 10
    rep = json.loads(res.report.read_text())["recordings"]["rec"]
    assert rep["n_prey"] == 4 and rep["model"]["heldout_accuracy"] is not None
    md = res.summary.read_text()
    assert "prey identities: **4**" in md and "held-out accuracy" in md
    assert "gaps inside identities interpolated (up to 15 frames): 0 (0 rows" in md
    assert "hidden by the predator, filled along its track (within 3.0 body lengths, up to 300 frames): 0" in md
    # the stage takes the body length from the detections (a little off the render's): ~1 row off
    assert evaluate_tracks(tracks, gt, threshold=bl)["mean"]["prey"]["idf1"] > 0.99
    o = overlay.run(cfg)
    assert o.video.exists()


def test_overlay_greys_out_low_confidence_rows(tmp_path):
    """Identities keep their colour; the rows the report flags are drawn grey ("id?")."""
    import cv2
    from video_helpers import lines

    from ppgail.video.io import read_frames
    from ppgail.video.overlay import overlay_video, uncertain_mask

    video, gtp, st, _ = render(tmp_path, lines(2, 16, speed=2.5, gap=40))
    gt = pd.read_parquet(gtp)
    flags = [{"identity": 1, "frames": [5, 9]}]
    m = uncertain_mask(gt, flags)
    assert m.sum() == 5 and set(gt.loc[m, "frame"]) == set(range(5, 10)) and set(gt.loc[m, "track_id"]) == {1}
    out = overlay_video(video, tmp_path / "ov.mp4", gt, start=0, stop=16, progress=False, uncertain=flags)
    frames = read_frames(out, [3, 7, 13])

    def saturated_near(t, tid):
        r = gt[(gt["frame"] == t) & (gt["track_id"] == tid)].iloc[0]
        x, y, h = int(r["x"]), int(r["y"]), int(st.prey_length_px)
        hsv = cv2.cvtColor(frames[t][max(0, y - h):y + h, max(0, x - 2 * h):x + h], cv2.COLOR_BGR2HSV)
        return int((hsv[..., 1] > 120).sum())

    # flagged: grey "1?" (a few tinted pixels are mp4 chroma bleed); the other fish and the same
    # fish before/after the flagged frames keep their colour
    flagged = saturated_near(7, 1)
    assert flagged < 0.3 * saturated_near(7, 2)
    assert flagged < 0.3 * saturated_near(13, 1) and flagged < 0.5 * saturated_near(3, 1)


def test_overlay_rings_interpolated_rows(tmp_path):
    """Rows with confidence NaN (interpolated, not detected) get a ring around the fish."""
    import cv2
    from video_helpers import lines

    from ppgail.video.io import read_frames
    from ppgail.video.overlay import overlay_video

    video, gtp, st, _ = render(tmp_path, lines(2, 16, speed=2.5, gap=40))
    gt = pd.read_parquet(gtp)
    gt.loc[(gt["track_id"] == 1) & gt["frame"].between(5, 9), "confidence"] = np.nan
    out = overlay_video(video, tmp_path / "ov.mp4", gt, start=0, stop=16, progress=False)
    frames = read_frames(out, [3, 7])

    def saturated_below(t, tid):   # the trail runs along the fish's line: look 4-6 px below it
        r = gt[(gt["frame"] == t) & (gt["track_id"] == tid)].iloc[0]
        x, y = int(r["x"]), int(r["y"])
        hsv = cv2.cvtColor(frames[t][y + 3:y + 7, x - 3:x + 4], cv2.COLOR_BGR2HSV)
        return int((hsv[..., 1] > 120).sum())

    assert saturated_below(7, 1) >= 3
    assert saturated_below(3, 1) == 0 and saturated_below(7, 2) == 0


def test_appearance_probe_script_learns_and_names_bad_keys(bounce, tmp_path, capsys):
    """scripts/appearance_probe.py on a bench-style episode dir: a trained CNN beats an
    untrained one on held-out and other-frame crops; an unknown option is named."""
    import importlib.util
    import re
    import shutil
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "appearance_probe", Path(__file__).parents[1] / "scripts" / "appearance_probe.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    video, gt, bl = bounce
    ep = tmp_path / "1_4_individual"
    (ep / "s1_n4_individual_reports").mkdir(parents=True)
    shutil.copy(video, ep / "s1_n4_individual.mp4")
    gt.to_parquet(ep / "s1_n4_individual_gt.parquet")
    (ep / "s1_n4_individual_reports" / "identity.json").write_text(
        json.dumps({"recordings": {"s1_n4_individual": {"body_length_px": bl}}}))
    assert mod.main([str(ep), "--start", "0", "--window", "50", "--variant", "epochs=0",
                     "--variant", "epochs=30"]) == 0
    acc = [tuple(map(float, m)) for m in
           re.findall(r"held-out ([0-9.]+), other frames ([0-9.]+)", capsys.readouterr().out)]
    assert len(acc) == 2
    (h0, o0), (h1, o1) = acc
    assert h1 >= 0.7 and h1 > h0 + 0.3 and o1 > o0 + 0.2
    with pytest.raises(SystemExit, match="unknown key 'epoch'"):
        mod.main([str(ep), "--variant", "epoch=3"])
    with pytest.raises(SystemExit, match="no \\*_gt.parquet"):
        mod.main([str(tmp_path)])


def test_the_identity_config_group_states_the_library_defaults(tmp_path):
    """conf/identity/default.yaml and ppgail.video.identity.DEFAULTS give the same options, so a
    run and a direct call of identify_recording agree (n_prey comes from video.n_prey)."""
    from omegaconf import OmegaConf

    from ppgail.config import compose

    node = OmegaConf.to_container(compose([], root=tmp_path).identity, resolve=True)
    conf = {k: v for k, v in node.items() if k not in ("enabled", "input", "report", "n_prey")}
    assert conf == {k: v for k, v in DEFAULTS.items() if k != "n_prey"}
