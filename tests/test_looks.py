"""Randomised looks and a detector that copes: style seeds, appearance modes, polarity,
shadows, the automatic tank ROI (issue 13, items 2-3)."""

import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from video_helpers import TINY, lines, render, tracks_from_paths

from ppgail.video.detect import detect_video
from ppgail.video.render import AquariumRenderer, Individuals, Style, scene_from_tracks
from ppgail.video.render_style import RenderError, sample_style
from ppgail.video.roi import Roi, RoiError, find_tank, read_mask, write_mask
from ppgail.video.roi import main as roi_main

OPTS = {"kind": "threshold", "n_background": 20}


def _frames(style: Style, paths, t=(0, 5)):
    df, meta = tracks_from_paths(paths)
    sc = scene_from_tracks(df, meta, style)
    r = AquariumRenderer(style)
    pos = np.nan_to_num(sc.pos)
    vel = np.zeros_like(pos)
    vel[1:] = pos[1:] - pos[:-1]
    return [r.to_bgr(r.frame(k, pos[k], sc.heading[k], sc.present[k], sc.is_predator, vel[k])) for k in t], r, sc


def test_style_is_determined_by_its_seed():
    a, b, c = sample_style(7), sample_style(7), sample_style(8)
    assert a == b and a != c
    s1 = Style.from_cfg({**TINY, "style": 7})
    assert s1.polarity == a["polarity"] and s1.background == pytest.approx(a["background"])
    assert s1.width == 160                                     # sizes of the frame are the config's
    f1, _, _ = _frames(s1, lines(3, 6))
    f2, _, _ = _frames(Style.from_cfg({**TINY, "style": 7}), lines(3, 6))
    f3, _, _ = _frames(Style.from_cfg({**TINY, "style": 8}), lines(3, 6))
    assert all(np.array_equal(x, y) for x, y in zip(f1, f2, strict=True))
    assert not np.array_equal(f1[0], f3[0])
    # the styles span both polarities, dark and bright floors, with and without JPEG
    draws = [sample_style(s) for s in range(40)]
    assert {d["polarity"] for d in draws} == {"dark", "light"}
    assert min(d["background"] for d in draws) < 90 and max(d["background"] for d in draws) > 200
    assert any(d["jpeg_quality"] for d in draws) and any(not d["jpeg_quality"] for d in draws)
    with pytest.raises(RenderError, match="video.render.style must be null or an integer"):
        Style.from_cfg({**TINY, "style": "pretty"})
    with pytest.raises(RenderError, match="appearance must be one of"):
        Style.from_cfg({**TINY, "appearance": "twins"})


def test_appearance_modes_identical_and_individual():
    same = Individuals.draw(Style.from_cfg({**TINY, "appearance": "identical"}), 6)
    assert np.all(same.size == 1) and np.all(same.shade == 1) and np.all(same.mark_gain == 0)
    ind = Individuals.draw(Style.from_cfg({**TINY, "appearance": "individual"}), 6)
    assert np.ptp(ind.size) > 0.02 and np.ptp(ind.shade) > 0.02 and np.abs(ind.mark_gain).max() > 0.05
    # rendered: the fish of the identical mode have equal ink, the individuals do not
    paths = {i + 1: np.stack([np.full(4, 20.0 + 20 * i), np.linspace(30, 33, 4)], 1) for i in range(4)}

    def inks(appearance):
        st = Style.from_cfg({**TINY, "appearance": appearance, "shadow": False, "motion_blur": False,
                             "noise_std": 0.0, "vignette": 0.0, "texture": 0.0})
        fr, r, sc = _frames(st, paths, t=(2,))
        g = 255.0 - fr[0][..., 0].astype(float)
        out = []
        for x, y in sc.pos[2]:
            x0, y0 = int(x), int(y)
            out.append(g[y0 - 10:y0 + 10, x0 - 10:x0 + 10].sum())
        return np.array(out)

    same_ink, ind_ink = inks("identical"), inks("individual")
    assert np.ptp(same_ink) / same_ink.mean() < 0.02
    assert np.ptp(ind_ink) / ind_ink.mean() > 0.05


@pytest.mark.parametrize("polarity", ["dark", "light"])
def test_both_polarities_found_and_reported(tmp_path, polarity):
    look = {"polarity": polarity, "background": 70.0 if polarity == "light" else 228.0, "prey_darkness": 0.6}
    video, gtp, _, _ = render(tmp_path, lines(4, 20), **look)
    det, meta = detect_video(video, OPTS, recording="rec", progress=False)
    cal = meta["calibration"]
    assert cal["polarity"] == polarity
    other = "dark" if polarity == "light" else "light"
    assert cal["polarity_scores"][polarity] > 2 * cal["polarity_scores"][other]
    assert (det.groupby("frame").size() == 4).all() and det["frame"].nunique() == 20
    gt = pd.read_parquet(gtp)
    for f in (0, 19):
        d, g = det[det["frame"] == f], gt[gt["frame"] == f]
        dist = np.hypot(d["cx"].to_numpy()[:, None] - g["x"].to_numpy()[None], d["cy"].to_numpy()[:, None] - g["y"].to_numpy()[None])
        assert dist.min(0).max() < 2.0


def test_strong_shadows_are_rejected(tmp_path):
    # shadows far enough to be separate blobs, and dark: a threshold at half the fish
    # contrast would pick them up; the fish/shadow split keeps the count right
    look = {"shadow_strength": 0.6, "shadow_offset": (0.0, 0.9), "shadow_blur": 0.2, "prey_darkness": 0.5}
    video, _, _, _ = render(tmp_path, lines(4, 20, gap=24), **look)
    det, meta = detect_video(video, OPTS, recording="rec", progress=False)
    cal = meta["calibration"]
    assert cal["shadow_level"] is not None and cal["blobs_rejected_as_shadow"] > 0
    assert cal["threshold"] > cal["shadow_level"]
    assert (det.groupby("frame").size() == 4).all() and det["frame"].nunique() == 20


def _tank_video(path: Path | None, n_frames: int = 12, size: int = 240, shift: bool = False,
                write: bool = True):
    """A real-looking tank: mid-grey floor, bright walls, a bright diagonal barrier cutting off
    a darker corner compartment; 5 dark fish swimming in the open. Returns fish positions."""
    floor = np.full((size, size), 180, np.uint8)
    floor[:12], floor[-12:], floor[:, :12], floor[:, -12:] = 250, 250, 250, 250
    comp = np.array([[size - 12, size - 100], [size - 12, size - 12], [size - 100, size - 12]], np.int32)
    cv2.fillPoly(floor, [comp], 120)
    cv2.line(floor, (size - 110, size - 12), (size - 12, size - 110), 250, 6)
    if not write:         # the static background only
        return floor, None
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (size, size), True)
    rng = np.random.default_rng(0)
    fish = []
    for t in range(n_frames):
        f = floor.copy()
        off = 4 * int(t % 2) if shift else 0      # the barrier moves (camera shake, refraction)
        cv2.line(f, (size - 110 + off, size - 12), (size - 12, size - 110 + off), 250, 6)
        pts = []
        for i in range(5):
            x, y = 40 + 25 * i + 3 * t, 50 + 22 * i
            cv2.ellipse(f, (x, y), (7, 2), 20, 0, 360, 60, -1)
            pts.append((x, y))
        fish.append(pts)
        f = np.clip(f + rng.normal(0, 1.5, f.shape), 0, 255).astype(np.uint8)
        vw.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    vw.release()
    return floor, np.array(fish, float)


def test_tank_roi_found_and_the_barrier_edge_is_no_fish(tmp_path):
    video = tmp_path / "tank.mp4"
    floor, fish = _tank_video(video, shift=True)
    # the detector looks for the tank only when the frame spans >= 25 fish: scaled up 2x
    big = tmp_path / "tank_big.mp4"
    _tank_video(big, shift=True, size=480)
    roi = find_tank(floor, body_length=14)
    rep = roi.report()
    assert rep["source"] == "auto" and len(rep["compartments"]) == 1
    assert roi.region(np.array([120.0]), np.array([120.0]))[0] == 1            # open floor: the arena
    assert roi.region(np.array([205.0]), np.array([205.0]))[0] == 2            # the corner compartment
    assert roi.region(np.array([5.0, 179.0]), np.array([120.0, 179.0])).tolist() == [0, 0]  # wall, barrier
    det, meta = detect_video(big, {**OPTS, "roi": "auto"}, recording="rec", progress=False)
    assert meta["roi_report"]["source"] == "auto" and len(meta["roi_report"]["compartments"]) == 1
    assert (det.groupby("frame").size() == 5).all() and det["frame"].nunique() == 12
    on_edge = np.abs(det["cx"] + det["cy"] - (2 * 480 - 122)) < 15           # near the diagonal line
    assert not on_edge.any()
    # without the ROI the jittering barrier edge is taken for fish
    raw, _ = detect_video(big, {**OPTS, "roi": None}, recording="rec", progress=False)
    assert len(raw) > len(det)
    # a frame only 17 fish lengths across: the whole frame, and the report says why
    _, small = detect_video(video, {**OPTS, "roi": "auto"}, recording="rec", progress=False)
    assert small["roi_report"]["source"].startswith("whole frame (auto needs >= 25 fish lengths")


def test_a_fish_that_lingered_in_the_open_is_no_moving_wall():
    """A slow predator covers the same floor in many of the sampled frames: its ghost in the
    median background is structure, and those pixels spread as widely as a moving wall's. Cut
    out of the arena, it hid every fish that swam there later (the tuning looks' prey lost
    beside the predator for 8-11 frames, benchmarks/README.md). Only structure near a region's
    edge is a wall that moves; the moving barrier is still cut out."""
    floor, _ = _tank_video(None, shift=False, write=False)
    bg = floor.copy()
    cv2.ellipse(bg, (100, 110), (30, 6), 30, 0, 360, 150, -1)        # the ghost, in the open
    spread = np.zeros_like(floor)
    cv2.ellipse(spread, (100, 110), (32, 8), 30, 0, 360, 60, -1)
    size = floor.shape[0]
    cv2.line(spread, (size - 110, size - 12), (size - 12, size - 110), 60, 10)   # the barrier moves
    roi = find_tank(bg, body_length=14, spread=spread)
    ghost = roi.region(np.array([100.0, 90.0, 113.0]), np.array([110.0, 104.0, 118.0]))
    assert ghost.tolist() == [1, 1, 1]
    assert roi.region(np.array([179.0]), np.array([179.0]))[0] == 0            # the barrier
    assert roi.region(np.array([120.0]), np.array([40.0]))[0] == 1             # open floor


def test_mask_png_round_trip_and_helper(tmp_path, monkeypatch, capsys):
    video = tmp_path / "tank.mp4"
    floor, _ = _tank_video(video)
    roi = find_tank(floor, body_length=14)
    p = write_mask(roi, tmp_path / "roi.png")
    back = read_mask(p, 240, 240)
    np.testing.assert_array_equal(back.labels > 0, roi.labels > 0)
    assert len(back.info["compartments"]) == 1 and back.region(np.array([120.0]), np.array([120.0]))[0] == 1
    with pytest.raises(RoiError, match="mask is 240x240, the video is 100x100"):
        read_mask(p, 100, 100)
    with pytest.raises(RoiError, match="not a readable mask image"):
        Roi.from_cfg(str(tmp_path / "nope.png"), 240, 240)
    roi_main([str(video), "--out", str(tmp_path / "helper.png"), "--overlay", str(tmp_path / "drawn.png")])
    assert (tmp_path / "helper.png").exists() and (tmp_path / "drawn.png").exists()
    assert "detector.roi=" in capsys.readouterr().out
    det, meta = detect_video(video, {**OPTS, "roi": str(tmp_path / "helper.png")}, recording="rec", progress=False)
    assert meta["roi_report"]["source"] == "mask:helper.png" and (det.groupby("frame").size() == 5).all()


def test_bench_tracking_episode_on_a_tiny_config(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_tracking as bt

    r = bt.episode(1000, 8, "individual", 16, 320, tmp_path / "ep", threads=1)
    assert r["frames"] == 16 and r["n_prey"] == 8 and r["detected_polarity"] in ("dark", "light")
    # the identity stage ran inline, told the true count: at most 8 prey identities, and what
    # it could not place is counted (nothing dropped silently)
    assert r["identity_n"] == 8 and r["identity_n_source"].startswith("given") and r["identities"] <= 8
    assert r["unassigned_rows"] >= 0 and r["frames_over_n"] >= 0
    for k in ("idf1", "mota", "count_mae", "id_switches", "fps"):
        assert np.isfinite(r[k])
    assert 0 <= r["idf1"] <= 1 and r["fps"] > 0
    s = bt.summarise([r, {**r, "idf1": 0.5, "style": 1001}])
    assert s[0]["episodes"] == 2 and s[0]["idf1_worst"] == 0.5
    assert s[0]["idf1_mean"] == pytest.approx((r["idf1"] + 0.5) / 2)
    assert "| 8 | individual | 2 |" in bt.table(s) and s[0]["unassigned_rows"] == 2 * r["unassigned_rows"]
    assert not set(bt.TUNE_SEEDS) & set(bt.HELD_OUT_SEEDS)


def test_two_pieces_of_one_fish_are_joined_but_neighbours_are_not():
    from ppgail.video.detectors.gmm import merge_fragments

    def dets(rows):   # (cx, cy, angle, area)
        return {"cls": [0] * len(rows), "box": [[x - 3, y - 2, x + 3, y + 2] for x, y, _, _ in rows],
                "cx": [r[0] for r in rows], "cy": [r[1] for r in rows], "conf": [0.9] * len(rows),
                "angle": [r[2] for r in rows], "length": [8.0] * len(rows), "area": [r[3] for r in rows]}

    # a fish of length 16 cut across its middle: two aligned pieces 7 px apart
    out = dets([(50, 50, 0.0, 30), (57, 50, 0.0, 45), (100, 100, 0.0, 60)])
    assert merge_fragments(out, prey_area=60, prey_length=16) == 1
    assert len(out["cx"]) == 2 and out["cx"][0] == pytest.approx((50 * 30 + 57 * 45) / 75) and out["area"][0] == 75
    assert out["box"][0] == [47, 48, 60, 52]
    # side by side (the line between them crosses their axes), or two whole fish: kept apart
    side = dets([(50, 50, 0.0, 30), (50, 56, 0.0, 30)])
    whole = dets([(50, 50, 0.0, 60), (60, 50, 0.0, 60)])
    far = dets([(50, 50, 0.0, 30), (64, 50, 0.0, 30)])
    assert merge_fragments(side, 60, 16) == 0 and merge_fragments(whole, 60, 16) == 0
    assert merge_fragments(far, 60, 16) == 0 and len(far["cx"]) == 2
    # a short speck (under half a body: no axis of its own) at the end of a fish, along its
    # axis, is joined whatever its own angle; the same speck beside the fish is not
    tip = dets([(50, 50, 0.0, 45), (58, 50, 1.5, 12)])
    tip["length"][1] = 5.0
    beside = dets([(50, 50, 0.0, 45), (52, 57, 1.5, 12)])
    beside["length"][1] = 5.0
    assert merge_fragments(tip, 60, 16) == 1 and merge_fragments(beside, 60, 16) == 0


def test_a_large_individual_split_in_halves_is_joined_but_two_fish_are_not():
    """A big or dark individual (area >= 1.5 prey areas) is cut into two halves by the
    touching-fish split; the halves lie about half a body length apart along the body and are
    joined into one detection. Two whole fish in line, side by side, or overlapping by half a
    body are still two."""
    from ppgail.video.detectors.calibrate import Calibration
    from ppgail.video.detectors.threshold import ThresholdDetector

    L, W = 16.0, 4.0

    def frame(fish):      # (x, y, angle in degrees, length and width factors), dark on light
        img = np.full((120, 200), 200, np.uint8)
        for x, y, ang, sl, sw in fish:
            cv2.ellipse(img, ((x, y), (sl * L, sw * W), ang), 80, -1)
        return img

    area = float((frame([(60, 60, 0, 1, 1)]) < 140).sum())
    cal = Calibration(threshold=40, prey_area=area, prey_length=L + 1, prey_width=W + 1, predator_area=None,
                      predator_width=None, contrast=120)

    def n_prey(fish):
        det = ThresholdDetector(np.full((120, 200), 200, np.uint8), cal, {})
        return len(det.detect(frame(fish))["cx"])

    for big in ((60, 60, 30, 1.25, 1.25), (60, 60, 30, 1.1, 1.6), (60, 60, 77, 1.1, 1.6)):
        assert n_prey([big]) == 1, big
    assert n_prey([(50, 60, 0, 1, 1), (50 + L, 60, 0, 1, 1)]) == 2                       # nose to tail
    assert n_prey([(60, 60, 0, 1, 1), (60, 60 + W, 0, 1, 1)]) == 2                       # side by side
    assert n_prey([(60, 60, 0, 1, 1), (60 + 0.6 * L, 60 + 0.5 * W, 0, 1, 1)]) == 2       # overlapping
    # two fish on top of each other look like one large individual in a single frame; when the
    # previous frame had them apart they stay two
    on_top = [(60, 60, 0, 1, 1), (60 + 0.4 * L, 61, 0, 1, 1)]
    assert n_prey(on_top) == 1
    det = ThresholdDetector(np.full((120, 200), 200, np.uint8), cal, {})
    det.detect(frame([(60 - 0.3 * L, 60, 0, 1, 1), (60 + 0.9 * L, 61, 0, 1, 1)]))
    assert len(det.detect(frame(on_top))["cx"]) == 2
def test_a_pale_individual_in_specks_is_one_fish_and_a_lone_speck_is_none():
    """A pale individual whose body clears the threshold only in two darker patches along it:
    each patch is smaller than the noise floor ``min_area_frac``, so alone neither is a fish.
    If the body is above the lower (hysteresis) level, the patches grow into one faint fish;
    if not, the two patches, aligned and half a body apart, are joined. A single speck, or one
    beside a fish rather than along it, is still dropped."""
    from ppgail.video.detectors.calibrate import Calibration
    from ppgail.video.detectors.threshold import ThresholdDetector

    L, W = 16.0, 4.0

    def frame(pale=(), whole=(), specks=(-0.3, 0.3), body=175):
        img = np.full((120, 200), 200, np.uint8)
        for x, y in whole:
            cv2.ellipse(img, ((x, y), (L, W), 0), 80, -1)
        for x, y in pale:       # a body under the threshold (ink 200 - body), darker patches along it
            cv2.ellipse(img, ((x, y), (L, W), 0), body, -1)
            for dx in specks:
                cv2.ellipse(img, ((x + dx * L, y), (0.5 * L, 0.3 * W), 0), 120, -1)
        return img

    area = float((frame(whole=[(60, 60)]) < 140).sum())
    cal = Calibration(threshold=40, prey_area=area, prey_length=L + 1, prey_width=W + 1, predator_area=None,
                      predator_width=None, contrast=120)     # hysteresis level: 0.5 x 40 = 20

    def detect(img, **opts):
        return ThresholdDetector(np.full((120, 200), 200, np.uint8), cal, opts).detect(img)

    for body in (175, 190):              # ink 25: grown from the specks; ink 10: specks joined
        one = detect(frame(pale=[(60, 60)], whole=[(140, 60)], body=body))
        assert sorted(one["cx"]) == pytest.approx([60, 140], abs=1), body
    assert detect(frame(pale=[(60, 60)], body=175))["area"][0] > 1.5 * detect(frame(pale=[(60, 60)], body=190))["area"][0]
    assert len(detect(frame(pale=[(60, 60)], specks=(0.3,), body=190))["cx"]) == 0          # a lone speck
    beside = detect(frame(pale=[(60, 60 + 1.5 * W)], whole=[(60, 60)], specks=(0.3,), body=190))   # across a fish
    assert len(beside["cx"]) == 1 and beside["area"][0] == area
    # without the joining (merge_fragments: false) the pale fish is not detected at all
    assert len(detect(frame(pale=[(60, 60)], body=175), merge_fragments=False)["cx"]) == 0


def test_a_pale_fish_that_clears_the_threshold_in_a_few_pixels_is_grown_from_them():
    """A pale individual whose darkest pixels clear the threshold in only 2-6 px, fewer than
    a piece (``piece_min_frac`` x a prey area): those specks used to be dropped before the
    faint-fish growth, and the fish was lost for as long as it stayed that pale (tuning look
    1005: a fish at 95 grey levels against a threshold of 86.5, 53 frames). They now seed the
    hysteresis; a speck with no fish-sized body around it is still nothing."""
    from ppgail.video.detectors.calibrate import Calibration
    from ppgail.video.detectors.threshold import ThresholdDetector

    L, W = 16.0, 4.0
    img = np.full((120, 200), 200, np.uint8)
    cv2.ellipse(img, ((60, 60), (L, W), 0), 175, -1)           # the pale body: ink 25
    img[60, 59:62] = 150                                          # its darkest 3 px: ink 50
    img[30, 150:152] = 150                                        # a lone 2-px speck in the open
    area = float(np.pi / 4 * L * W)
    cal = Calibration(threshold=40, prey_area=area, prey_length=L + 1, prey_width=W + 1, predator_area=None,
                      predator_width=None, contrast=120)     # hysteresis level 20; a piece >= 5 px
    d = ThresholdDetector(np.full((120, 200), 200, np.uint8), cal, {}).detect(img)
    assert len(d["cx"]) == 1 and d["cx"][0] == pytest.approx(60, abs=1) and d["cy"][0] == pytest.approx(60, abs=1)
    assert d["area"][0] > 0.5 * area


def test_detect_stage_reports_what_it_decided(tmp_path, make_cfg):
    """reports/detect.json says the polarity (with both scores), threshold, shadow rejection
    and the tank ROI the threshold detector found, per recording."""
    import json

    from ppgail.stages import detect

    video, _, _, _ = render(tmp_path, lines(4, 20), name="light", polarity="light", background=70.0,
                            width=480, height=480, prey_length=0.02)
    cfg = make_cfg(f"video.input={video}", f"video.detections={tmp_path / 'det.parquet'}",
                   f"video.reports={tmp_path / 'reports'}", "detector.n_background=20")
    res = detect.run(cfg)
    rep = json.loads(res.report.read_text())["recordings"]["light"]
    cal = rep["calibration"]
    assert cal["polarity"] == "light" and set(cal["polarity_scores"]) == {"dark", "light"}
    for k in ("threshold", "noise", "shadow_level", "blobs_rejected_as_shadow", "prey_area", "prey_length"):
        assert k in cal
    assert rep["roi"]["source"] == "auto" and len(rep["roi"]["arena"]) >= 3
    assert rep["prey_per_frame"] == pytest.approx(4.0)
def test_a_line_drawn_on_the_floor_is_no_compartment():
    """The renderer's partition is a line on the same floor (prey swim across it): its corner
    joins the arena, so prey there are kept; the real barrier compartment is darker."""
    st = Style.from_cfg({"width": 320, "height": 320, "glare": False})
    r = AquariumRenderer(st)
    roi = find_tank(np.clip(r.bg, 0, 255).astype(np.uint8), body_length=st.prey_length_px)
    rep = roi.report()
    assert rep["compartments"] == [] and len(rep["joined_to_arena"]) == 1
    x0, y0, _, _ = st.arena_px
    assert roi.region(np.array([x0 + 8.0]), np.array([y0 + 8.0]))[0] == 1     # inside the corner
    # the strip along the drawn line is arena too (a fish crossing it is not cut)
    c = 0.18 * (st.arena_px[2] - x0)
    assert roi.region(np.array([x0 + c / 2]), np.array([y0 + c / 2]))[0] == 1


def test_a_line_on_a_shaded_floor_is_no_compartment_either():
    """Vignetting and a gradient make the corner behind the renderer's line 10-15 % darker
    (or brighter) than the arena's median floor: compared with that median, the corner was
    taken for a barrier compartment or, a few px outside the arena's box, dropped, and with it
    every prey that swam there (tuning looks 1000, 1003, 1018, 1029: count MAE up to 0.8).
    Across the line the floor is the same, and the corner joins the arena."""
    st = Style.from_cfg({"width": 480, "height": 480, "glare": False, "vignette": 0.35,
                         "gradient": 0.2, "gradient_angle": 5 * np.pi / 4, "texture": 0.0})
    r = AquariumRenderer(st)
    bg = np.clip(r.bg, 0, 255).astype(np.uint8)
    x0, y0, x1, _ = st.arena_px
    corner = bg[int(y0) + 6: int(y0) + 20, int(x0) + 6: int(x0) + 20]
    inner = bg[int(y0) + 40: -int(y0) - 40, int(x0) + 40: -int(x0) - 40]
    assert abs(float(np.median(corner)) / float(np.median(inner)) - 1) > 0.06   # the shading is real
    roi = find_tank(bg, body_length=st.prey_length_px)
    rep = roi.report()
    assert rep["compartments"] == [] and len(rep["joined_to_arena"]) == 1
    assert roi.region(np.array([x0 + 8.0]), np.array([y0 + 8.0]))[0] == 1     # inside the corner


def test_a_few_fish_among_many_noise_specks_still_set_the_threshold():
    """Eight fish in 12 sampled frames give ~100 blobs; noise specks and glare give 1500. The
    fish were under the 10 % share the fish/noise split needed, so every blob counted as a
    fish and the threshold fell to the noise (tuning look 1001 at 8 prey: 14 against a fish
    peak of ~140, 22 detections per frame). A small group far apart is now a split; a small
    group that is not far apart is still none."""
    from ppgail.video.detectors.calibrate import fish_threshold, two_groups

    rng = np.random.default_rng(0)
    noise = rng.lognormal(np.log(10.0), 0.15, 1500)
    fish = rng.lognormal(np.log(140.0), 0.2, 100)
    split = two_groups(np.r_[noise, fish])
    assert split is not None and 20 < split < 100
    assert two_groups(np.r_[noise, rng.lognormal(np.log(18.0), 0.1, 100)]) is None   # 1.8x apart, 6 %
    assert two_groups(np.r_[noise, fish[:5]]) is None                                  # five blobs are no group
    # the threshold from frames: 8 fish of peak 140 (100 px) among specks of 10 (4 px) each frame
    frames = []
    for _ in range(12):
        d = np.zeros((400, 400), np.uint8)
        for x, y in rng.integers(10, 390, (130, 2)):
            d[y:y + 2, x:x + 2] = 10
        for x, y in rng.integers(20, 370, (8, 2)):
            cv2.ellipse(d, ((int(x), int(y)), (20, 6), 0), 140, -1)
        frames.append(d)
    res = fish_threshold(frames, 8.0, 0.5, 0.05 * 400 * 400)
    assert res["threshold"] == pytest.approx(70.0) and res["shadow_level"] == pytest.approx(10.0)
