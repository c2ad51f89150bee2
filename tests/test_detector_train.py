"""``detector_train``: YOLO built from yaml, trained offline on the renderer's labels, with
ultralytics' own MLflow callback logging into the stage's run of the project store."""

from __future__ import annotations

import json

import numpy as np
import pytest
from video_helpers import lines, render

from ppgail.video.render import label_frames, render_labels


def _labels(tmp_path):
    paths = lines(3, 8)
    paths[0] = np.stack([30 + 2 * np.arange(8), np.full(8, 80.0)], 1)
    _, _, st, scene = render(tmp_path, paths, predator=0)
    render_labels(scene, tmp_path / "labels", st, label_frames(scene.n_frames, 4, seed=0), val_fraction=0.25)
    return tmp_path / "labels" / "data.yaml"


@pytest.mark.slow
def test_mlflow_callback_logs_yolo_training_into_the_stage_run(tmp_path, make_cfg):
    """One epoch at 64 px: weights + report written, and the epoch's losses and validation
    metrics (from ultralytics' callback) sit in the same MLflow run as the stage's summary."""
    from mlflow.tracking import MlflowClient

    from ppgail.stages import detector_train

    data = _labels(tmp_path)
    cfg = make_cfg("tracker=mlflow", "detector=yolo", f"detector.train.data={data}", "detector.train.tile=null",
                   "detector.train.epochs=1", "detector.train.imgsz=64", "detector.train.batch=2")
    res = detector_train.run(cfg)
    assert res.weights.exists() and res.weights.stat().st_size > 100_000
    report = json.loads(res.weights.with_suffix(".json").read_text())
    assert report["epochs"] == 1 and report["dataset"]["train"]["images"] == 3
    assert "metrics/mAP50(B)" in res.metrics
    client = MlflowClient(tracking_uri=cfg.tracker.uri)
    runs = client.search_runs([client.get_experiment_by_name(cfg.tracker.experiment).experiment_id])
    assert len(runs) == 1                                    # no second run opened by ultralytics
    run = runs[0]
    assert run.info.status == "FINISHED" and run.data.tags["stage"] == "detector_train"
    keys = set(run.data.metrics)
    assert {"train/box_loss", "metrics/mAP50B", "detector/mAP50"} <= keys, sorted(keys)
    arts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert "weights" in arts                                  # best.pt / last.pt from the callback


def test_missing_pretrained_weights_name_the_file(tmp_path, make_cfg):
    from ppgail.stages import detector_train

    data = _labels(tmp_path)
    cfg = make_cfg("detector=yolo", f"detector.train.data={data}",
                   f"detector.train.pretrained={tmp_path / 'nope.pt'}")
    with pytest.raises(FileNotFoundError, match="nope.pt: no such file"):
        detector_train.run(cfg)


def test_training_on_native_resolution_tiles(tmp_path, make_cfg):
    """detector.train.tile: the 160 px frames are cut into 64 px crops (3 x 3 per frame) and the
    model trains at imgsz 64 on them."""
    from ppgail.stages import detector_train

    data = _labels(tmp_path)
    cfg = make_cfg("detector=yolo", f"detector.train.data={data}", "detector.train.epochs=1",
                   "detector.train.batch=4", "detector.train.tile=64")
    res = detector_train.run(cfg)
    report = json.loads(res.weights.with_suffix(".json").read_text())
    assert report["tile"] == 64 and report["imgsz"] == 64
    assert res.dataset["tiles"]["train"]["images"] == 3 * 9 and res.dataset["tiles"]["val"]["images"] == 9
    # detect on whole frames at their native size with the tile-trained weights
    from ppgail.video.detect import detect_video, make_detector

    video = tmp_path / "v.mp4"
    opts = {"kind": "yolo", "weights": str(res.weights), "imgsz": "native", "conf": 0.001}
    assert make_detector(opts, video).kw["imgsz"] == 160
    det, meta = detect_video(video, opts, recording="v", progress=False)
    assert meta["frames_read"] == 8 and set(det["class"].unique()) <= {"prey", "predator"}


def test_labels_from_randomised_looks(tmp_path, make_cfg):
    """video.labels.styles shares the label frames out over one episode per style seed, each in
    its own look; the set validates as a YOLO dataset and tiles at native resolution."""
    import cv2
    import torch

    from ppgail.stages.render import write_label_set
    from ppgail.video.labels import tile_dataset, validate_dataset
    from ppgail.video.render_style import sample_style

    cfg = make_cfg("video.labels.styles=[1000,1001]", "video.labels.n_frames=10", "video.demo.frames=20",
                   "video.render.width=192", "video.render.height=192", "video.labels.appearance=individual",
                   f"video.labels.dir={tmp_path / 'labels'}")
    lab = write_label_set(cfg, 0, torch.device("cpu"))
    assert lab["images"] == 10 and lab["val_images"] == 2 and set(lab["styles"]) == {1000, 1001}
    assert {s["polarity"] for s in lab["styles"].values()} == {sample_style(1000)["polarity"],
                                                               sample_style(1001)["polarity"]}
    ds = validate_dataset(lab["data_yaml"])
    assert ds["train"]["images"] + ds["val"]["images"] == 10
    imgs = sorted((tmp_path / "labels" / "images").rglob("*.jpg"))
    means = {p.name.split("_labels_style")[1][:4]: cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).mean() for p in imgs}
    assert abs(means["1000"] - means["1001"]) > 5          # two different looks
    tiles = tile_dataset(lab["data_yaml"], tmp_path / "tiles", 96, 0.25)
    assert validate_dataset(tiles)["train"]["images"] > ds["train"]["images"]


def test_device_cuda_reaches_ultralytics(tmp_path, make_cfg, monkeypatch):
    """device=cuda is passed through to ultralytics' train (as its device index)."""
    import torch
    import ultralytics

    from ppgail.stages import detector_train

    seen = {}

    class Stop(Exception):
        pass

    class FakeYolo:
        def __init__(self, start):
            seen["start"] = start

        def train(self, **kw):
            seen.update(kw)
            raise Stop

    monkeypatch.setattr(detector_train, "setup_job", lambda cfg: torch.device("cuda", 0))
    monkeypatch.setattr(ultralytics, "YOLO", FakeYolo)
    data = _labels(tmp_path)
    cfg = make_cfg("tracker=none", "device=cuda", "detector=yolo", f"detector.train.data={data}",
                   "detector.train.tile=64")
    with pytest.raises(Stop):
        detector_train.run(cfg)
    assert seen["device"] == "0" and seen["imgsz"] == 64 and seen["data"].endswith("data.yaml")
