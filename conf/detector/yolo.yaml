# ultralytics YOLO (thesis §3.2.1: YOLOv11); weights from a local .pt (yours, or trained by
# `python -m ppgail.stages.detector_train`). Classes prey, predator, predator_head.
kind: yolo
weights: ${paths.data}/detector/best.pt
model_yaml: yolo11n.yaml    # architecture that detector_train builds offline (no weights download)
conf: 0.25
iou: 0.5
imgsz: native               # inference size: `native` = the frame size rounded up to 32 (for weights
                            # trained on tiles, the default), or a multiple of 32 = detector.train.imgsz
batch: 8                    # frames per predict call
max_det: 300
roi: null                   # [x0, y0, x1, y1] or [[x, y], ...] in pixels; auto (the tank found in the median
                            # of 40 sampled frames) or a mask PNG, as for detector=threshold
train:                      # python -m ppgail.stages.detector_train
  data: ${paths.video}/labels/data.yaml   # YOLO-format labels (Label Studio export or the renderer's)
  epochs: 8                 # 8 x 2000 tiles: 35 min on 2 CPU cores, val mAP50 0.81 (docs/results.md)
  imgsz: 640
  batch: 16
  workers: 0
  patience: 50
  project: ${paths.data}/detector/runs
  name: train
  pretrained: null          # optional local .pt to fine-tune from; null = from model_yaml
  tile: 320                 # train on native-resolution crops of this size (imgsz = tile); null =
                            # whole frames shrunk to imgsz (then set detector.imgsz to the same)
  tile_overlap: 0.25
