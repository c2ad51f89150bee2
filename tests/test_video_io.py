"""Reading videos robustly, label-format checks and the offline YOLO path."""

import cv2
import numpy as np
import pytest

from ppgail.video.io import VideoError, VideoReader, probe
from ppgail.video.labels import LabelError, check_label_file, validate_dataset


def _write(path, n, fourcc="mp4v", size=(48, 48)):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, size, True)
    for i in range(n):
        f = np.full((size[1], size[0], 3), 200, np.uint8)
        cv2.putText(f, str(i), (4, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2)
        w.write(f)
    w.release()
    return path


def test_reads_every_frame(tmp_path):
    p = _write(tmp_path / "ok.mp4", 12)
    info = probe(p)
    assert (info.width, info.height, info.n_frames, info.fps) == (48, 48, 12, 10.0)
    r = VideoReader(p, gray=True)
    got = [i for i, f in r]
    assert got == list(range(12)) and r.skipped == 0
    assert [i for i, _ in VideoReader(p, start=3, stop=7)] == [3, 4, 5, 6]


def test_missing_unreadable_zero_frame_and_truncated(tmp_path):
    with pytest.raises(VideoError, match="no such video file"):
        probe(tmp_path / "nope.mp4")
    (tmp_path / "junk.mp4").write_text("not a video")
    with pytest.raises(VideoError, match=r"junk\.mp4: cannot be opened as a video"):
        probe(tmp_path / "junk.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(VideoError, match="empty.*no frames"):
        probe(tmp_path / "empty.mp4")
    z = _write(tmp_path / "zero.mp4", 0)
    with pytest.raises(VideoError, match="zero.mp4: .*no frames"):
        probe(z)
    ok = _write(tmp_path / "full.mp4", 30).read_bytes()
    (tmp_path / "cut.mp4").write_bytes(ok[: len(ok) // 2])
    with pytest.raises(VideoError, match="cut.mp4: .*truncated"):
        probe(tmp_path / "cut.mp4")
    avi = _write(tmp_path / "full.avi", 30, "MJPG").read_bytes()
    (tmp_path / "cut.avi").write_bytes(avi[: len(avi) // 2])
    with pytest.raises(VideoError, match=r"cut\.avi: truncated video: .*frames missing"):
        list(VideoReader(tmp_path / "cut.avi"))


def test_corrupt_frame_mid_video_is_skipped_and_counted(tmp_path):
    b = bytearray(_write(tmp_path / "ok.avi", 20, "MJPG", size=(64, 64)).read_bytes())
    soi = [i for i in range(len(b) - 1) if b[i] == 0xFF and b[i + 1] == 0xD8]
    assert len(soi) == 20
    b[soi[9]: soi[9] + 200] = bytes(200)          # wipe the JPEG header of frame 9
    (tmp_path / "bad.avi").write_bytes(bytes(b))
    r = VideoReader(tmp_path / "bad.avi")
    got = [i for i, _ in r]
    assert r.skipped == 1 and r.skipped_frames == [9]
    assert got == [i for i in range(20) if i != 9]


def _labels(root, lines, names="[prey, predator, predator_head]"):
    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
        cv2.imwrite(str(root / "images" / split / "a.jpg"), np.full((32, 32, 3), 200, np.uint8))
        (root / "labels" / split / "a.txt").write_text(lines)
    (root / "data.yaml").write_text(f"path: {root}\ntrain: images/train\nval: images/val\nnames: {names}\n")
    return root / "data.yaml"


def test_label_format_checks(tmp_path):
    good = _labels(tmp_path / "good", "0 0.5 0.5 0.1 0.05\n2 0.2 0.2 0.05 0.05\n")
    assert validate_dataset(good)["train"] == {"images": 1, "boxes": 2}
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0.5 0.5 0.1\n")
    with pytest.raises(LabelError, match=r"bad\.txt:1: expected 5 fields"):
        check_label_file(bad, 3)
    bad.write_text("0 0.5 0.5 0.1 0.1\n7 0.5 0.5 0.1 0.1\n")
    with pytest.raises(LabelError, match=r"bad\.txt:2: class 7 is outside 0\.\.2"):
        check_label_file(bad, 3)
    bad.write_text("0 540 540 16 4\n")
    with pytest.raises(LabelError, match="not normalised"):
        check_label_file(bad, 3)
    with pytest.raises(LabelError, match="lack \\['prey'\\]"):
        validate_dataset(_labels(tmp_path / "names", "0 0.5 0.5 0.1 0.1\n", names="[fish]"))
    with pytest.raises(LabelError, match="not a YOLO label folder"):
        validate_dataset(tmp_path)


def test_yolo_builds_offline_and_predicts(tmp_path):
    from ppgail.video.detectors.yolo import YoloDetector, YoloError, load_yolo

    model = load_yolo("yolo11n.yaml")              # architecture only: no download
    res = model.predict(np.full((64, 64, 3), 220, np.uint8), imgsz=64, verbose=False, device="cpu")
    assert len(res) == 1 and res[0].boxes.xyxy.shape[1] == 4
    with pytest.raises(YoloError, match="no such YOLO weights file"):
        load_yolo(tmp_path / "missing.pt")
    with pytest.raises(YoloError, match="have no 'prey'"):
        YoloDetector("yolo11n.yaml")                 # COCO class names


def test_yolo_boxes_to_detections():
    """Class mapping of YOLO outputs: prey centres, the most confident predator head only."""
    import torch

    from ppgail.video.detectors.yolo import YoloDetector

    class Boxes:
        def __init__(self, xyxy, cls, conf):
            self.xyxy, self.cls, self.conf = torch.tensor(xyxy), torch.tensor(cls), torch.tensor(conf)

        def __len__(self):
            return len(self.cls)

    class Result:
        def __init__(self, boxes):
            self.boxes = boxes

    class Model:
        names = {0: "prey", 1: "predator", 2: "predator_head"}

        def predict(self, frames, **kw):
            return [Result(Boxes([[10., 10., 26., 14.], [40., 40., 44., 56.], [60., 60., 120., 70.],
                                  [100., 60., 120., 70.], [62., 60., 80., 70.]],
                                 [0., 0., 1., 2., 2.], [0.9, 0.8, 0.95, 0.7, 0.4])) for _ in frames]

    det = YoloDetector.__new__(YoloDetector)
    det.model, det.prey, det.pred, det.head, det.kw = Model(), 0, 1, 2, {}
    frame = np.full((128, 128, 3), 220, np.uint8)
    cv2.rectangle(frame, (10, 11), (26, 13), (40, 40, 40), -1)      # a horizontal dark prey
    (d,) = det.detect_batch([frame])
    assert d["cls"].tolist() == [0, 0, 1]
    np.testing.assert_allclose(d["cx"], [18, 42, 110])
    np.testing.assert_allclose(d["cy"], [12, 48, 65])
    assert d["conf"][2] == pytest.approx(0.7)                      # the best head, not the body box
    assert d["angle"][0] == pytest.approx(0.0, abs=0.05) and d["length"][0] > 10


def test_tile_dataset_keeps_boxes_at_native_pixels(tmp_path):
    """Tiles of a 100 x 60 labelled image at 48 px: every box fully inside a tile reappears
    there with the same pixel size and position; boxes mostly outside a tile are dropped."""
    import yaml

    from ppgail.video.labels import tile_dataset

    root = tmp_path / "src"
    boxes = [(0, 20.0, 15.0, 8.0, 4.0), (1, 75.0, 40.0, 12.0, 6.0), (2, 47.0, 30.0, 10.0, 10.0)]  # class, cx, cy, w, h px
    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
        img = np.full((60, 100, 3), 200, np.uint8)
        cv2.imwrite(str(root / "images" / split / "f.png"), img)
        (root / "labels" / split / "f.txt").write_text(
            "".join(f"{c} {x / 100} {y / 60} {w / 100} {h / 60}\n" for c, x, y, w, h in boxes))
    (root / "data.yaml").write_text(yaml.safe_dump({"path": str(root), "train": "images/train", "val": "images/val",
                                                    "names": ["prey", "predator", "predator_head"]}))
    y = tile_dataset(root / "data.yaml", tmp_path / "tiles", tile=48, overlap=0.25)
    rep = validate_dataset(y)
    tiles = sorted((tmp_path / "tiles" / "images" / "train").glob("*.png"))
    # x starts 0, 36, 52; y starts 0, 12 -> 6 tiles of 48 x 48
    assert rep["train"]["images"] == 6 and len(tiles) == 6
    assert all(cv2.imread(str(t)).shape[:2] == (48, 48) for t in tiles)
    seen = set()
    for t in tiles:
        _, tx, ty = t.stem.rsplit("_", 2)
        for line in (tmp_path / "tiles" / "labels" / "train" / f"{t.stem}.txt").read_text().splitlines():
            c, x, yy, w, h = (float(v) for v in line.split())
            px, py = x * 48 + int(tx), yy * 48 + int(ty)
            match = [b for b in boxes if b[0] == c and abs(b[1] - px) < 1e-3 and abs(b[2] - py) < 1e-3]
            if match:                                      # an uncut box: same place, same size
                assert (w * 48, h * 48) == pytest.approx(match[0][3:], abs=1e-3)
                seen.add(int(c))
            else:                                          # a cut box keeps >= half its area
                assert w * h * 48 * 48 >= 0.5 * min(b[3] * b[4] for b in boxes if b[0] == c) - 1e-6
    assert seen == {0, 1, 2}
    with pytest.raises(LabelError, match="tile size must be >= 32"):
        tile_dataset(root / "data.yaml", tmp_path / "t2", tile=16)
