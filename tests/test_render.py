"""The synthetic aquarium renderer: video, ground truth in pixels, YOLO labels."""

import numpy as np
import pytest
from video_helpers import TINY, lines, render, tracks_from_paths

from ppgail.data.schema import read_tracks
from ppgail.video.io import VideoReader, probe
from ppgail.video.labels import validate_dataset
from ppgail.video.render import (
    RenderError,
    Style,
    frames_per_step_for,
    label_frames,
    render_labels,
    scene_from_tracks,
)


def test_video_and_ground_truth(tmp_path):
    video, gt, st, scene = render(tmp_path, lines(4, 20))
    info = probe(video)
    assert (info.width, info.height, info.n_frames, info.fps) == (160, 160, 20, 10.0)
    df, meta = read_tracks(gt)
    m = meta["recordings"]["rec"]
    assert (m["units"], m["dt"], m["width"], m["height"], m["fps"]) == ("px", 1.0, 160.0, 160.0, 10.0)
    assert meta["render"]["prey_length_px"] == pytest.approx(16.0)
    assert len(df) == 80 and set(df["role"]) == {"prey"}
    # every fish is drawn dark at its ground-truth position, the tank floor is light
    for t, frame in VideoReader(video, gray=True):
        g = df[df["frame"] == t]
        vals = frame[g["y"].round().astype(int), g["x"].round().astype(int)]
        assert vals.max() < 150 and np.median(frame) > 180


def test_arena_units_map_inside_the_tank_and_upsampling():
    st = Style.from_cfg(TINY)
    df, meta = tracks_from_paths({1: np.array([[0.0, 0.0], [100.0, 100.0], [50.0, 50.0]])})
    sc = scene_from_tracks(df, meta, st)
    x0, y0, x1, y1 = st.swim_px
    np.testing.assert_allclose(sc.pos[:, 0, 0], [x0, x1, (x0 + x1) / 2], atol=1e-6)
    # a fish at the arena boundary touches the tank wall, its body does not lie over it
    assert x0 - st.arena_px[0] == pytest.approx(st.wall_clearance * st.prey_length_px)
    up = scene_from_tracks(df, meta, st, frames_per_step=4)
    assert up.n_frames == 9                          # (3 - 1) * 4 + 1
    np.testing.assert_allclose(up.pos[::4, 0], sc.pos[:, 0], atol=1e-6)   # knots kept
    assert frames_per_step_for(step_px=48.0, style=st, prey_speed_bl=0.3) == 10  # 48 / (0.3 * 16)
    with pytest.raises(RenderError, match="prey_length"):
        Style.from_cfg({**TINY, "prey_length": 2.0})
    with pytest.raises(RenderError, match="unknown option"):
        Style.from_cfg({**TINY, "colour": "red"})


def test_predator_ground_truth_is_its_head_and_labels(tmp_path):
    paths = lines(3, 12)
    paths[0] = np.stack([30 + 2 * np.arange(12), np.full(12, 80.0)], 1)   # predator swims +x
    video, gt, st, scene = render(tmp_path, paths, predator=0)
    df, _ = read_tracks(gt)
    p = df[df["role"] == "predator"].sort_values("frame")
    body = scene.pos[:, list(scene.track_ids).index(0)]
    ahead = p["x"].to_numpy() - body[:, 0]
    assert np.all(ahead > 0.25 * st.predator_length_px)    # the head leads the body centre
    frames = label_frames(scene.n_frames, 4, seed=0)
    out = render_labels(scene, tmp_path / "labels", st, frames, val_fraction=0.25)
    assert out["images"] == 4 and out["val_images"] == 1 and out["boxes"] == 4 * (3 + 2)
    rep = validate_dataset(tmp_path / "labels")
    assert rep["names"] == ["prey", "predator", "predator_head"]
    txt = sorted((tmp_path / "labels" / "labels" / "train").glob("*.txt"))[0].read_text().split("\n")
    classes = sorted(int(line.split()[0]) for line in txt if line)
    assert classes == [0, 0, 0, 1, 2]
