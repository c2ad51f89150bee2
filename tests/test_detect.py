"""Threshold detector on tiny rendered videos: counts, touching fish, ROI, predator head."""

import numpy as np
import pandas as pd
import pytest
from video_helpers import lines, render

from ppgail.video.detect import detect_video
from ppgail.video.detections import DetectionsError, read_detections, write_detections
from ppgail.video.roi import Roi, RoiError

OPTS = {"kind": "threshold", "n_background": 20}


def _match(det, gt, frame):
    d = det[(det["frame"] == frame) & (det["class"] == "prey")]
    g = gt[(gt["frame"] == frame) & (gt["role"] == "prey")]
    dist = np.hypot(d["cx"].to_numpy()[:, None] - g["x"].to_numpy()[None],
                    d["cy"].to_numpy()[:, None] - g["y"].to_numpy()[None])
    return d, g, dist


def test_finds_every_fish(tmp_path):
    video, gtp, st, _ = render(tmp_path, lines(4, 20))
    det, meta = detect_video(video, OPTS, recording="rec", progress=False)
    gt = pd.read_parquet(gtp)
    assert (det.groupby("frame").size() == 4).all() and det["frame"].nunique() == 20
    for f in (0, 10, 19):
        _, _, dist = _match(det, gt, f)
        assert dist.min(0).max() < 1.5                     # each fish found within 1.5 px
    assert meta["skipped_frames"] == 0 and meta["calibration"]["prey_area"] > 10


def test_touching_fish_are_split(tmp_path):
    paths = lines(3, 20, y0=15, gap=30)
    # two parallel fish side by side, bodies touching (3.8 px apart laterally at 160^2)
    x = 20 + 2.5 * np.arange(20)
    paths[10] = np.stack([x, np.full(20, 80.0)], 1)
    paths[11] = np.stack([x + 2.0, np.full(20, 82.6)], 1)
    video, gtp, st, _ = render(tmp_path, paths)
    from ppgail.video.io import read_frames

    gray = read_frames(video, [8], gray=True)[8]
    from ppgail.video.detectors.threshold import ThresholdDetector

    d = ThresholdDetector.fit(str(video), OPTS)
    mask = (np.clip(d.bg.astype(int) - gray, 0, 255) > d.cal.threshold).astype(np.uint8)
    import cv2

    n, lab, stats, cen = cv2.connectedComponentsWithStats(mask)
    assert n - 1 == 4                                    # the pair is ONE blob
    det, _ = detect_video(video, OPTS, recording="rec", progress=False)
    gt = pd.read_parquet(gtp)
    assert (det.groupby("frame").size() == 5).all()      # ... detected as two fish
    from scipy.optimize import linear_sum_assignment

    for f in (4, 8, 12):
        _, _, dist = _match(det, gt, f)
        r, c = linear_sum_assignment(dist)               # one detection per fish
        assert dist[r, c].max() < 0.3 * st.prey_length_px


def test_roi_drops_outside_and_rejects_outside_frame(tmp_path):
    video, gtp, st, _ = render(tmp_path, lines(4, 20))
    gt = pd.read_parquet(gtp)
    top = gt[gt["track_id"] == 1]["y"].max()              # fish 1 swims on the top line
    det, meta = detect_video(video, {**OPTS, "roi": [0, top + 8, 160, 160]}, recording="rec", progress=False)
    assert (det.groupby("frame").size() == 3).all() and meta["dropped_outside_roi"] == 20
    poly = [[0, top + 8], [160, top + 8], [160, 160], [0, 160]]
    det2, _ = detect_video(video, {**OPTS, "roi": poly}, recording="rec", progress=False)
    assert len(det2) == len(det)
    with pytest.raises(RoiError, match=r"vertex \[150.0, 170.0\] lies outside the 160x160 frame"):
        detect_video(video, {**OPTS, "roi": [0, 10, 150, 170]}, recording="rec", progress=False)
    with pytest.raises(RoiError, match="x1 > x0"):
        Roi.from_cfg([50, 50, 40, 60], 160, 160)
    assert Roi.from_cfg([[0, 0], [100, 0], [0, 100]], 160, 160).contains(np.array([10, 90]), np.array([10, 90])).tolist() == [True, False]


def test_predator_is_its_head_and_one_per_frame(tmp_path):
    paths = lines(3, 30, y0=12, gap=14, speed=2.0)
    paths[0] = np.stack([5 + 3.0 * np.arange(30), np.full(30, 75.0)], 1)  # a large, fast predator
    video, gtp, st, _ = render(tmp_path, paths, predator=0)
    det, meta = detect_video(video, OPTS, recording="rec", progress=False)
    gt = pd.read_parquet(gtp)
    pred = det[det["class"] == "predator"]
    assert pred["frame"].is_unique and len(pred) == 30
    assert (det[det["class"] == "prey"].groupby("frame").size() == 3).all()
    g = gt[gt["role"] == "predator"].set_index("frame")
    err = np.hypot(pred["cx"].to_numpy() - g.loc[pred["frame"], "x"].to_numpy(),
                   pred["cy"].to_numpy() - g.loc[pred["frame"], "y"].to_numpy())
    inside = g.loc[pred["frame"], "x"].to_numpy() < st.arena_px[2] - 0.1 * st.predator_length_px
    assert np.median(err) < 3.0 and err[3:][inside[3:]].max() < 5.0   # head box centre, leading end


def test_detections_table_round_trip(tmp_path):
    video, _, _, _ = render(tmp_path, lines(2, 6))
    det, meta = detect_video(video, OPTS, recording="rec", progress=False)
    p = write_detections(det, tmp_path / "d.parquet", {"rec": meta})
    back, m = read_detections(p)
    pd.testing.assert_frame_equal(back.reset_index(drop=True), det.reset_index(drop=True), check_categorical=False)
    assert m["recordings"]["rec"]["fps"] == 10.0
    with pytest.raises(DetectionsError, match="missing column"):
        write_detections(det.drop(columns=["cx"]), tmp_path / "e.parquet", {"rec": meta})
    with pytest.raises(DetectionsError, match="no such detections file"):
        read_detections(tmp_path / "none.parquet")


def _ink(centres, angle, length=16.0, width=4.0, size=64):
    """Pixels and ink weights of elongated fish (ellipses) drawn into one blob."""
    import cv2

    img = np.zeros((size, size), np.float32)
    for c in centres:
        one = np.zeros_like(img)
        centre = tuple(int(v) for v in np.round(np.asarray(c) * 16))     # shift=4: 1/16 px units
        cv2.ellipse(one, centre, (int(length * 8), int(width * 8)), float(np.degrees(angle)), 0, 360,
                    1.0, -1, cv2.LINE_AA, 4)
        img = np.maximum(img, one)
    ys, xs = np.nonzero(img > 0.5)
    return np.stack([xs, ys], 1).astype(float), img[ys, xs].astype(float)


@pytest.mark.parametrize("angle", [0.0, 0.7])
def test_side_by_side_fish_split_across_the_blob(angle):
    """Two fish overlapping side by side (3 px apart across their axes, one 16 x 7 px blob):
    the fish-shaped prior splits it into two thin fish at the true centres, not into a front
    and a back half."""
    from ppgail.video.detectors.threshold import _axes, gmm_split

    u = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-u[1], u[0]])
    truth = np.array([[32.0, 32.0] + 1.5 * n, [32.0, 32.0] - 1.5 * n])
    xy, w = _ink(truth, angle)
    mus, covs = gmm_split(xy, w, 2, length=16.0, width=4.0, shape_prior=1.0)
    err = np.hypot(*(mus[:, None] - truth[None]).transpose(2, 0, 1))
    assert err.min(1).max() < 1.0, mus
    for c in covs:                                        # each component is a thin fish along u
        ang, ln, wd = _axes(c)
        assert ln / wd > 2.0
        assert abs(np.cos(ang - angle)) > 0.95


def test_crossing_fish_keep_their_own_axes():
    """Two fish crossing at 60 deg through one point split into the two body axes."""
    from ppgail.video.detectors.threshold import _axes, gmm_split

    xy1, w1 = _ink([(32.0, 32.0)], 0.0)
    xy2, w2 = _ink([(33.0, 32.0)], np.pi / 3)
    xy, idx = np.unique(np.concatenate([xy1, xy2]), axis=0, return_index=True)
    w = np.concatenate([w1, w2])[idx]
    _, covs = gmm_split(xy, w, 2, length=16.0, width=4.0, shape_prior=1.0)
    angles = [_axes(c)[0] for c in covs]

    def off(a, b):  # angle between two body axes (an axis is defined modulo pi)
        return abs((a - b + np.pi / 2) % np.pi - np.pi / 2)

    # both axes found, one per fish (in either order)
    assert min(max(off(angles[0], 0.0), off(angles[1], np.pi / 3)),
               max(off(angles[1], 0.0), off(angles[0], np.pi / 3))) < 0.15, angles


def test_prey_just_ahead_of_the_predator_is_a_prey_not_its_snout(tmp_path):
    """The attack moment: a prey swimming right in front of the predator's head, touching it.
    It is detected as a prey, and the predator's head stays at the predator's head."""
    n = 48
    t = np.arange(n)
    paths = lines(3, n, speed=1.5, y0=10, gap=18)                    # a school away from them
    # predator + prey ahead of it: along y = 80 (+x), then back along y = 60 (-x), so neither
    # line is covered in most frames (the background model must see the floor)
    px = np.where(t < 16, 20 + 2.0 * t, 80 - 2.0 * (t - 16))
    py = np.where(t < 16, 80.0, 60.0)
    ahead = np.where(t < 16, 28.0, -28.0)
    paths[0] = np.stack([px, py], 1)                               # predator
    paths[9] = np.stack([px + ahead, py], 1)                       # prey touching its snout
    video, gtp, st, _ = render(tmp_path, paths, predator=0)
    gt = pd.read_parquet(gtp)
    frames = [f for f in range(4, 42) if not 16 <= f < 22]         # heading known, prey in the tank

    def errors(opts):
        det, _ = detect_video(video, {"kind": "threshold", **opts}, recording="rec", progress=False)
        prey_err, head_err = [], []
        for f in frames:
            g = gt[gt["frame"] == f].set_index("track_id")
            d = det[det["frame"] == f]
            p = d[d["class"] == "prey"][["cx", "cy"]].to_numpy()
            h = d[d["class"] == "predator"][["cx", "cy"]].to_numpy()
            prey_err.append(np.hypot(*(p - g.loc[9, ["x", "y"]].to_numpy(float)).T).min() if len(p) else np.inf)
            head_err.append(np.hypot(*(h[0] - g.loc[0, ["x", "y"]].to_numpy(float))) if len(h) else np.inf)
        return np.array(prey_err), np.array(head_err)

    L = st.prey_length_px
    prey_err, head_err = errors({})
    assert (prey_err < 0.3 * L).all(), prey_err.round(1)
    assert (head_err < 0.5 * L).all(), head_err.round(1)
    old_prey, old_head = errors({"chased_min_area": 1e9})          # absorbed as the snout
    assert (old_prey > 0.3 * L).mean() > 0.5 and (old_head > 0.5 * L).mean() > 0.5
