"""Stage ``detector_train``: train the YOLO detector from YOLO-format labels (§3.2.1).

    python -m ppgail.stages.detector_train                         # the renderer's labels, 5 epochs, CPU
    python -m ppgail.stages.detector_train detector.train.data=/exports/label_studio detector.train.epochs=50
    python -m ppgail.stages.detector_train device=cuda detector.train.imgsz=1088
    python -m ppgail.stages.detector_train detector.train.tile=320 detector.train.epochs=30   # then detector.imgsz=1088

``detector.train.tile``: train on native-resolution crops of the labelled frames
(``ppgail.video.labels.tile_dataset``) instead of frames shrunk to ``imgsz``: small fish keep
their pixel size and a training step costs a crop; detect with ``detector.imgsz`` = the frame size.

Starts from a model built from ``detector.model_yaml`` (``yolo11n.yaml``: no weights
download) or from a local ``detector.train.pretrained`` .pt; offline, its runs under
``detector.train.project``. With ``tracker=mlflow`` ultralytics' own MLflow callback logs the
per-epoch losses, learning rates and validation metrics (``metrics/mAP50B``, ...) and the
weights into this stage's run of the project's store (``stage=detector_train``). The best weights are copied
(atomically) to ``detector.weights``, which ``detector=yolo`` loads.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from ppgail.config import CONF_DIR, setup_job
from ppgail.data.schema import atomic_path
from ppgail.video.labels import tile_dataset, validate_dataset


@dataclass
class DetectorTrainResult:
    weights: Path
    metrics: dict
    dataset: dict


def _detector_node(cfg: DictConfig) -> DictConfig:
    """The yolo detector config (also when the job's detector group is threshold)."""
    if str(cfg.detector.get("kind")) == "yolo":
        return cfg.detector
    node = OmegaConf.load(CONF_DIR / "detector" / "yolo.yaml")
    merged = OmegaConf.merge({"paths": cfg.paths}, {"d": node})
    return merged.d


def run(cfg: DictConfig) -> DetectorTrainResult:
    device = setup_job(cfg)
    det = _detector_node(cfg)
    tr = det.train
    dataset = validate_dataset(tr.data)
    data_yaml = dataset["data_yaml"]
    if tr.get("tile"):
        tiles = Path(tr.project) / f"{tr.name}_tiles{int(tr.tile)}"
        if tiles.exists():
            shutil.rmtree(tiles)
        data_yaml = str(tile_dataset(data_yaml, tiles, int(tr.tile), float(tr.get("tile_overlap", 0.25))))
        dataset["tiles"] = validate_dataset(data_yaml)
    start = tr.get("pretrained") or det.model_yaml
    if str(start).endswith(".pt") and not Path(start).exists():
        raise FileNotFoundError(f"detector.train.pretrained={start}: no such file (nothing is downloaded)")
    from ppgail.tracking import MlflowTracker, make_tracker

    tracker = make_tracker(cfg)
    with tracker.start_run(cfg, stage="detector_train"):
        with _ultralytics_mlflow(tracker if isinstance(tracker, MlflowTracker) else None):
            from ultralytics import YOLO

            model = YOLO(str(start))
            project = Path(tr.project).resolve()
            dev = "cpu" if device.type == "cpu" else str(device.index or 0)
            model.train(data=data_yaml, epochs=int(tr.epochs), imgsz=int(tr.tile or tr.imgsz),
                        batch=int(tr.batch), workers=int(tr.workers), patience=int(tr.patience),
                        device=dev, project=str(project), name=str(tr.name), exist_ok=True,
                        plots=False, amp=False, seed=int(cfg.seed), deterministic=True, verbose=False,
                        pretrained=False)
        best = Path(model.trainer.best if Path(model.trainer.best).exists() else model.trainer.last)
        weights = Path(det.weights)
        with atomic_path(weights) as tmp:
            shutil.copyfile(best, tmp)
        metrics = {k: float(v) for k, v in (model.trainer.metrics or {}).items()}
        report = weights.with_suffix(".json")
        with atomic_path(report) as tmp:
            tmp.write_text(json.dumps({"dataset": dataset, "metrics": metrics, "start": str(start),
                                       "epochs": int(tr.epochs), "imgsz": int(tr.tile or tr.imgsz),
                                       "tile": tr.get("tile")}, indent=2))
        tracker.log_metrics({"detector/" + k.replace("(B)", "").replace("metrics/", ""): v
                             for k, v in metrics.items()}, step=int(tr.epochs))
        tracker.log_artifact(report)
    return DetectorTrainResult(weights=weights, metrics=metrics, dataset=dataset)


@contextlib.contextmanager
def _ultralytics_mlflow(tracker):
    """Ultralytics' own MLflow callback, logging into this stage's run of the project store.

    The callback logs to the *active* fluent MLflow run (per-epoch losses, learning rates,
    validation mAP; the weights and result files at the end) and only closes runs it opened,
    so the stage's run is made active around ``train`` and closed by the stage's tracker.
    With ``tracker=none`` the callback stays off (it would write ``./mlruns``).
    """
    from ppgail.env_setup import configure_ultralytics

    configure_ultralytics(mlflow=tracker is not None)
    if tracker is None:
        yield
        return
    import mlflow

    keys = ("MLFLOW_TRACKING_URI", "MLFLOW_EXPERIMENT_NAME", "MLFLOW_RUN")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update(MLFLOW_TRACKING_URI=tracker.uri, MLFLOW_EXPERIMENT_NAME=tracker.experiment,
                      MLFLOW_RUN=tracker.run_id)
    mlflow.set_tracking_uri(tracker.uri)
    try:
        with mlflow.start_run(run_id=tracker.run_id):
            yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        configure_ultralytics(mlflow=False)


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    res = run(cfg)
    print(f"weights: {res.weights}")
    for k, v in res.metrics.items():
        print(f"  {k}: {v:.4f}")


if __name__ == "__main__":
    main()
