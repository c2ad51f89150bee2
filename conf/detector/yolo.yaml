# ultralytics YOLO (thesis §3.2.1: YOLOv11); weights from a local .pt (yours, or trained by
# `python -m ppgail.stages.detector_train`). Classes prey, predator, predator_head.
kind: yolo
weights: ${paths.data}/detector/best.pt
model_yaml: yolo11n.yaml    # architecture that detector_train builds offline (no weights download)
conf: 0.25
iou: 0.5
imgsz: 640                  # inference size (multiple of 32); match detector.train.imgsz, or `native`
                            # (the frame size rounded up to 32) for a model trained with train.tile
batch: 8                    # frames per predict call
max_det: 300
roi: null                   # [x0, y0, x1, y1] or [[x, y], ...] in pixels
train:                      # python -m ppgail.stages.detector_train
  data: ${paths.video}/labels/data.yaml   # YOLO-format labels (Label Studio export or the renderer's)
  epochs: 5                 # few: CPU training is slow
  imgsz: 640
  batch: 8
  workers: 0
  patience: 50
  project: ${paths.data}/detector/runs
  name: train
  pretrained: null          # optional local .pt to fine-tune from; null = from model_yaml
  tile: null                # e.g. 320: train on native-resolution crops of this size (imgsz = tile);
                            # then detect at detector.imgsz = the frame size (1088 for 1080^2)
  tile_overlap: 0.25
