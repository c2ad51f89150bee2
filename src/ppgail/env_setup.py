"""Keep tool state inside the project and offline (run once by ``make venv``, and on import
of the video/tracking modules).

* ultralytics: settings file under ``.cache/ultralytics`` (``YOLO_CONFIG_DIR``), offline; its
  own MLflow callback only on inside ``detector_train``, pointed at the project's store (left
  on by default it would write ``./mlflow.db`` and ``./mlruns``).
* matplotlib: ``MPLCONFIGDIR`` under ``.cache``; MLflow/DVC telemetry off.
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def configure_environment(root: Path | None = None) -> None:
    """Set the environment variables that keep caches in the project (idempotent)."""
    root = Path(root or ROOT)
    cache = root / ".cache"
    os.environ.setdefault("YOLO_CONFIG_DIR", str(cache / "ultralytics"))
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("MPLCONFIGDIR", str(cache / "matplotlib"))
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    os.environ.setdefault("DVC_NO_ANALYTICS", "1")
    os.environ.setdefault("TORCH_HOME", str(cache / "torch"))
    for key in ("YOLO_CONFIG_DIR", "MPLCONFIGDIR"):
        Path(os.environ[key]).mkdir(parents=True, exist_ok=True)


def configure_ultralytics(mlflow: bool = False) -> None:
    """Settings inside the project; hub sync and every other online/logging integration off.

    ``mlflow=True`` turns on ultralytics' own MLflow callback (``detector_train`` does, with the
    project's store and run set through ``MLFLOW_*`` variables); ultralytics reads the setting
    per trainer, so it applies to the next ``train`` call.
    """
    configure_environment()
    from ultralytics import settings

    off = ("mlflow", "sync", "clearml", "comet", "dvc", "raytune", "tensorboard", "wandb",
           "neptune", "hub", "vscode_msg", "openvino_msg")
    updates = {k: False for k in off if k in settings}
    if "mlflow" in settings:
        updates["mlflow"] = bool(mlflow)
    cache = Path(os.environ["YOLO_CONFIG_DIR"])
    updates.update(runs_dir=str(cache / "runs"), weights_dir=str(cache / "weights"),
                   datasets_dir=str(cache / "datasets"))
    settings.update(updates)


if __name__ == "__main__":
    configure_environment()
    configure_ultralytics()
    print("ppgail: tool state kept under", ROOT / ".cache")
